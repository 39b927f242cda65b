"""The package holds no path into the repository, and a built wheel holds the package data it reads
(shaders, the Kenney tree) but none of the development benchmarks."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGE = REPO / "uhi_sim"


def test_the_package_reaches_into_no_repository_folder():
    """No ``parents[N]`` (data/, ../shared) and no repository folder by name in ``uhi_sim``'s code."""
    offenders = []
    for path in sorted(PACKAGE.rglob("*.py")):
        for i, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            code = line.split("#", 1)[0]
            if re.search(r"\.parents\[|\.parent\.parent|shared/real-data|\"real-data\"", code):
                offenders.append(f"{path.relative_to(REPO)}:{i}: {line.strip()}")
    assert not offenders, "\n".join(offenders)


def test_the_packaged_tree_is_the_repository_one():
    """uhi_sim/data/kenney/ ships the repository's data/trees/kenney/ files unchanged (the demo data's
    bytes depend on them)."""
    from uhi_sim import demo

    for name in ("tree.obj", "tree.mtl", "License.txt"):
        assert (PACKAGE / "data" / "kenney" / name).read_bytes() == (REPO / "data" / "trees" / "kenney" / name).read_bytes()
    assert demo.TREE_MODEL.read_bytes() == (REPO / "data" / "trees" / "kenney" / "tree.obj").read_bytes()


@pytest.mark.slow
def test_the_wheel_has_the_package_data_and_no_benchmarks(tmp_path):
    """``pip wheel --no-deps .`` (built from a copy, so the checkout gets no build/ folder)."""
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(REPO / name, src / name)
    shutil.copytree(PACKAGE, src / "uhi_sim", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(REPO / "benchmarks", src / "benchmarks", ignore=shutil.ignore_patterns("__pycache__", "results"))
    res = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", str(src), "-w", str(tmp_path / "w")],
                         capture_output=True, text=True, timeout=600)
    if res.returncode != 0 and ("No matching distribution" in res.stderr or "Could not find a version" in res.stderr):
        pytest.skip(f"no build backend to install (offline?): {res.stderr.strip().splitlines()[-1]}")
    assert res.returncode == 0, res.stderr
    (wheel,) = (tmp_path / "w").glob("uhi_sim-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    shaders = {n.rsplit("/", 1)[1] for n in names if n.startswith("uhi_sim/render/shaders/")}
    assert {"sunview.vert", "sunview.frag", "count.comp", "probe.comp"} <= shaders
    assert {"uhi_sim/data/kenney/tree.obj", "uhi_sim/data/kenney/tree.mtl", "uhi_sim/bench/accuracy.py",
            "uhi_sim/bench/results.py"} <= set(names)
    assert not [n for n in names if n.startswith("benchmarks/")]
    dev = ("throughput", "buffers", "frame", "workers", "gothenburg", "canopy_gothenburg", "sky_directions", "report")
    assert not [n for n in names if n.endswith(tuple(f"/{d}.py" for d in dev)) and "/bench" in n]
