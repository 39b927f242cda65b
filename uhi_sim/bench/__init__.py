"""The ``uhi-sim bench`` user command (:mod:`uhi_sim.bench.accuracy`: what accuracy costs in time) and
the result files every benchmark writes (:mod:`uhi_sim.bench.results`).

The development benchmarks (throughput, buffers, frame, workers, the Gothenburg validation) live
in the repository's top-level ``benchmarks/`` folder, which is not installed: run them from the
repository root as ``python -m benchmarks.NAME``.
"""
