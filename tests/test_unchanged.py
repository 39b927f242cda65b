"""Nothing changes for users: the demo, the instanced demo and the demo with every effect write the
NetCDF files they wrote before the restructure into stages (issue 19), variable for variable and
attribute for attribute (tests/data/run_digests.json, recorded with tests/digests.py; the version
and the machine's paths are left out)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from digests import folder_digests
from uhi_sim.config import parse_config
from uhi_sim.run import run

REPO = Path(__file__).resolve().parents[1]
RECORD = json.loads((Path(__file__).parent / "data" / "run_digests.json").read_text())

#: the demo with every effect, the faces, sun bins and another buffer strategy, over one day
ALL_EFFECTS = {"name": "demo-all-effects",
               "period": {"start": "2026-06-21T00:00:00Z", "end": "2026-06-22T00:00:00Z", "step": "2h"},
               "effects": ["direct", "transmission", "sky", "global"], "sky": {"directions": 17},
               "render": {"pixel_size": 0.5, "sun_bin": 3.0, "strategy": "subdata"},
               "output": {"dir": "../outputs/demo-all-effects", "faces": True}}


def _config(config_name: str, out: Path, **changes):
    data = yaml.safe_load((REPO / "configs" / f"{config_name}.yaml").read_text())
    data.update(changes)
    data["output"] = {**data.get("output", {}), "dir": str(out), "maps": False}  # maps are not compared
    return parse_config(data, base_dir=REPO / "configs", source=f"configs/{config_name}.yaml")


@pytest.mark.parametrize("config, changes, record", [
    ("demo", {}, "demo"),
    ("demo_instanced", {}, "demo-instanced"),
    ("demo", ALL_EFFECTS, "demo-all-effects"),
], ids=["demo", "demo-instanced", "all-effects"])
def test_a_run_writes_the_files_it_wrote_before(tmp_path, config, changes, record):
    out = tmp_path / record
    run(_config(config, out, **changes), progress=False, echo=lambda *a: None, warn=lambda *a: None)
    got = folder_digests(out)
    want = RECORD[record]
    assert sorted(got) == sorted(want)
    for name in want:
        assert got[name]["attrs"] == want[name]["attrs"], name
        assert got[name]["variables"] == want[name]["variables"], name
