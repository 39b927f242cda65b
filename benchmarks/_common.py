"""What the benchmarks share: the repository's paths, the command-line options, the result file."""

from __future__ import annotations

import shlex
import sys
from pathlib import Path

import click

from uhi_sim.bench.results import write_result
from uhi_sim.cli import reports_errors  # noqa: F401 - the benchmarks report errors as uhi-sim does

REPO = Path(__file__).resolve().parents[1]  #: the checkout (benchmarks/ is not installed)
RESULTS = REPO / "benchmarks" / "results"  #: the committed result files the docs are generated from
#: the 390-face Quaternius tree (CC0) the synthetic cities are planted with
QUATERNIUS = REPO / "data" / "trees" / "quaternius" / "Tree1_conv.obj"
#: the GPL real data beside the checkout (not shipped; the Gothenburg benchmarks skip without it)
REAL_DATA = REPO.parent / "shared" / "real-data"
GOTHENBURG = REAL_DATA / "gothenburg-kronenhuset"


def out_option(name: str):
    """``--out DIR``, by default ``outputs/bench/NAME``."""
    return click.option("--out", type=click.Path(path_type=Path), default=Path("outputs/bench") / name,
                        show_default=True, help="Folder for the CSV/PNG files and the JSON result file.")


def quick_option(what: str):
    """``--quick``: the small preset (what it is, in ``what``), the one the committed results use."""
    return click.option("--quick", is_flag=True, help=f"The small preset: {what}.")


def preset(values: dict, **given) -> dict:
    """A benchmark's preset sizes, with the options given on the command line (not None) instead."""
    return {**values, **{k: v for k, v in given.items() if v is not None}}


def command_line(module: str) -> str:
    """How this process was started, as ``python -m benchmarks.NAME ARGS`` (recorded in result files)."""
    return " ".join(["python -m", module, *map(shlex.quote, sys.argv[1:])])


def record(out_dir: Path, name: str, parameters: dict, results, gl_renderer: str | None = None,
           module: str | None = None) -> dict:
    """Write ``out_dir/NAME.json``, the benchmark's result file (:func:`~uhi_sim.bench.results.write_result`)."""
    return write_result(Path(out_dir) / f"{name}.json", name, parameters, results, gl_renderer=gl_renderer,
                        code=REPO, command=command_line(module or f"benchmarks.{name}"))
