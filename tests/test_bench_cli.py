"""The accuracy benchmark (``uhi-sim bench accuracy``) and the Gothenburg one (``python -m
benchmarks.gothenburg``): their pieces and the clean skip without the data."""

from __future__ import annotations

import numpy as np
from click.testing import CliRunner

from benchmarks import gothenburg
from uhi_sim.bench import accuracy
from uhi_sim.cli import cli


def test_gothenburg_skips_cleanly_without_data(tmp_path):
    res = CliRunner().invoke(gothenburg.command, ["--data", str(tmp_path / "absent"), "--out", str(tmp_path / "out")])
    assert res.exit_code == 0
    assert "skipped" in res.output and "absent" in res.output
    assert not (tmp_path / "out").exists()
    assert gothenburg.find_data(tmp_path) is None


def test_accuracy_sweeps_one_knob_at_a_time():
    confs = accuracy.configurations(accuracy.QUICK)
    assert confs[0] == ("baseline", accuracy.BASELINE)
    assert sum(1 for _, c in confs if c == accuracy.BASELINE) == 1
    assert confs[-1] == ("recommended", accuracy.RECOMMENDED) and accuracy.RECOMMENDED["sun_bin"] > 0
    assert confs[-2] == ("rec_unbinned", {**accuracy.RECOMMENDED, "sun_bin": 0.0})
    for knob, c in confs[1:-2]:
        changed = [k for k in c if c[k] != accuracy.BASELINE[k]]
        assert changed == [knob]
    assert {c["step"] for k, c in confs if k == "step"} == set(accuracy.QUICK.step) - {accuracy.BASELINE["step"]}


def test_accuracy_score():
    ref = np.array([[8.0, 4.0], [0.0, np.nan]])
    ref_d = np.array([[4000.0, 2000.0], [0.0, np.nan]])
    s = accuracy.score(ref, ref_d, ref, ref_d)
    assert s["mae_sun_hours"] == 0 and s["cells_off_5pct"] == 0
    s = accuracy.score(ref * 1.1, ref_d, ref, ref_d)  # 10 % too much sun everywhere
    assert abs(s["mae_sun_hours"] - 1.2 / 3) < 1e-12  # (0.8 + 0.4 + 0) / 3 cells
    assert s["cells_off_5pct"] == 2 / 3  # the cell without sun stays right
    assert accuracy.season_positions("1h") > 92 * 12  # long summer days at 52 N


def test_accuracy_sun_bins_come_from_the_season():
    """The day's steps are rendered at their season bins' representatives; the season's renders are its bins."""
    from uhi_sim.sun import bin_sun_directions

    path = accuracy.day_path("30min")
    views, bins = accuracy.season_views(path, "30min", 2.0)
    dirs = path.directions()[path.up]
    assert views.shape == dirs.shape and len(np.unique(views, axis=0)) == len(dirs)  # one day: no step shares a bin
    season = accuracy.season_path("30min")
    assert len(bins) == len(bin_sun_directions(season.directions()[season.up], 2.0))
    assert accuracy.season_positions("30min") / len(bins) > 5  # measured 6.0
    angle = np.degrees(np.arccos(np.clip(np.sum(views * dirs, axis=1), -1, 1)))
    assert 0 < angle.max() <= 2.0
    assert {c["sun_bin"] for k, c in accuracy.configurations(accuracy.QUICK) if k == "sun_bin"} == {0.5, 1, 2, 4}


def test_bench_keeps_only_the_user_command():
    """`uhi-sim bench` offers accuracy; the development benchmarks are `python -m benchmarks.NAME`."""
    res = CliRunner().invoke(cli, ["bench", "--help"])
    assert res.exit_code == 0 and "accuracy" in res.output and "python -m benchmarks" in res.output
    for name in ("throughput", "buffers", "frame", "workers", "gothenburg"):
        res = CliRunner().invoke(cli, ["bench", name])
        assert res.exit_code == 2 and "No such command" in res.output, name
