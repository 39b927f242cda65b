"""uhi-sim's development benchmarks (not installed with the package).

Run from the repository root, e.g. ``python -m benchmarks.throughput --quick``; ``--help`` lists each
one's options. Every benchmark prints a table and writes CSV/PNG files and one JSON result file
(machine, commit, date, parameters, numbers: :func:`uhi_sim.bench.results.write_result`) under
``outputs/bench/NAME/``. The result files under ``benchmarks/results/`` are the ones the docs quote:
``python -m benchmarks.report`` regenerates the tables of ``docs/performance.md`` and
``docs/accuracy.md`` from them.
"""
