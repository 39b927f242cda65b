"""Benchmarks: commands that print a table and write CSV/JSON (and PNG plots) under outputs/bench/.

Each benchmark lives in its own module and registers a subcommand of ``uhi-sim bench`` in
:mod:`uhi_sim.cli`. Benchmarks measure ratios side by side in one process (the machine is noisy) and
split time by phase (upload, render, readback, accumulate).
"""
