"""Distributed runs (``uhi-sim run --workers N``): shards, results equal to one process's to the byte,
a failing worker that loses nothing, and one-line errors for bad options.

Real worker processes (a Dask ``LocalCluster``), each with its own EGL context; nothing is mocked.
"""

from __future__ import annotations

import contextlib
import shutil
from pathlib import Path

import pytest
import xarray as xr
from click.testing import CliRunner

from _builders import cli, one_error_line, small_project, snapshot, write_config
from uhi_sim.cli import cli as cli_group
from uhi_sim.config import load_config
from uhi_sim.errors import ConfigError
from uhi_sim.prepare import prepare
from uhi_sim.plan import make_plan
from uhi_sim.workers import WorkerError, Workers, compute_shard, parse_devices, shards

pytest.importorskip("distributed")

#: 2 days at 1 h: 32 sun-up hours per configuration
PERIOD = {"start": "2026-06-21T00:00:00Z", "end": "2026-06-23T00:00:00Z", "step": "1h"}


def _project(folder: Path, period: dict = PERIOD, **overrides) -> Path:
    """``small_project``'s 5 configurations plus ``c1_again``, whose tree is ``c1``'s (the same geometry:
    rendered once, for both)."""
    cfg_path = small_project(folder, configurations=5, period=period, **overrides)
    import yaml

    cfg = yaml.safe_load(cfg_path.read_text())
    cfg["configurations"].append({"name": "c1_again", "obj": ["t1.obj"]})
    return write_config(cfg_path, cfg)


def _outputs(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.suffix in (".nc", ".csv")}


# ------------------------------------------------------------------------------------------------
# shards


def test_shards_keep_shared_renders_together_cover_every_configuration_and_balance(tmp_path):
    cfg = load_config(_project(tmp_path))
    plan = make_plan(prepare(cfg))
    names = [c.name for c in cfg.configurations]
    assert not plan.recipes["c1_again"].new  # computed from c1's renders

    for n in (1, 2, 3, 4, 10):
        parts = shards(plan, n)
        assert 1 <= len(parts) <= min(n, 5)  # 5 groups: c0, {c1, c1_again}, c2, c3, c4
        assert sorted(sum(parts, [])) == sorted(names)  # each configuration exactly once
        assert all(part == [x for x in names if x in part] for part in parts)  # in config order
        assert any({"c1", "c1_again"} <= set(part) for part in parts)
    assert shards(plan, 1) == [names]
    assert len(shards(plan, 10)) == 5  # never an empty shard
    # balanced: the loads (renders x faces) differ by at most one group's (longest processing time first)
    def load(part):
        keys = {k for name in part for k in plan.recipes[name].keys}
        return sum(plan.renders(plan.geometries[k]) * (plan.n_static + plan.geometries[k].trees.n_faces)
                   for k in keys)

    for n in (2, 3, 4):
        loads = [load(p) for p in shards(plan, n)]
        assert len(loads) == n  # 5 groups: every worker gets one
        assert max(loads) - min(loads) <= max(load([name]) for name in names)


# ------------------------------------------------------------------------------------------------
# the same results as one process


@pytest.mark.parametrize("render, workers, started", [
    ({"pixel_size": 0.5}, 2, 2),  # orphan, configuration-major (the defaults)
    ({"pixel_size": 0.5, "order": "time-major", "share_static": True}, 8, 5),  # 5 shards: 5 processes started
], ids=["configuration-major", "time-major-shared"])
def test_workers_write_the_bytes_one_process_writes(tmp_path, render, workers, started):
    cfg = _project(tmp_path, render=render)
    serial = cli("run", cfg, "--no-progress")
    assert serial.returncode == 0, serial.stderr
    expected = _outputs(tmp_path / "out")
    assert {"c0.nc", "c1.nc", "c1_again.nc", "ranking.csv"} <= set(expected)
    shutil.rmtree(tmp_path / "out")

    r = cli("run", cfg, "--workers", str(workers), "--no-progress")
    assert r.returncode == 0, r.stderr
    assert f"distributing 6 configuration(s) over {started} local worker processes: [" in r.stdout
    assert f"workers: {started} processes rendered the configurations" in r.stdout
    assert "Traceback" not in r.stderr and "distributed." not in r.stderr  # no worker log lines
    if "llvmpipe" in next(ln for ln in r.stdout.splitlines() if ln.startswith("renderer:")):
        assert f"uhi-sim: warning: --workers {workers} on llvmpipe, a CPU renderer that already uses every core" in r.stderr
    assert _outputs(tmp_path / "out") == expected  # NetCDF and ranking, byte for byte


def test_a_failing_worker_loses_nothing_and_resume_computes_only_its_shard(tmp_path):
    cfg = _project(tmp_path)
    out = tmp_path / "out"
    r = cli("run", cfg, "--workers", "2", "--gl-devices", "0,99", "--no-progress")  # worker 1: no such device
    assert r.returncode == 2
    errors = [ln for ln in r.stderr.splitlines() if ln.strip() and not ln.startswith("uhi-sim: warning:")]
    assert "Traceback" not in r.stderr and len(errors) == 1, r.stderr
    line = errors[0]
    assert line.startswith("uhi-sim: error: 1 of 2 shard(s) failed (") and "EGL device 99" in line
    assert "`uhi-sim run CONFIG --resume` computes the rest" in line
    shard_line = next(ln for ln in r.stdout.splitlines() if ln.startswith("distributing"))
    parts = [p.split(", ") for p in shard_line.split(": ", 1)[1].strip("[]").split("]; [")]
    failed = next(p for p in parts if f"({', '.join(p)}: no usable OpenGL" in line)
    kept = next(p for p in parts if p is not failed)
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) == sorted(f"{n}.nc" for n in kept)
    assert not (out / "ranking.csv").exists()  # a ranking describes a complete run
    for n in kept:  # complete, readable results with their input hash
        with xr.open_dataset(out / f"{n}.nc") as ds:
            assert ds.attrs["input_hash"] and ds["sun_hours"].notnull().any()

    r = cli("run", cfg, "--resume", "--no-progress")
    assert r.returncode == 0, r.stderr
    assert f"computing {len(failed)} ({', '.join(n for n in [c.name for c in load_config(cfg).configurations] if n in failed)})" in r.stdout
    resumed = _outputs(out)
    shutil.rmtree(out)
    assert cli("run", cfg, "--no-progress").returncode == 0
    assert _outputs(out) == resumed  # as if nothing had failed


def test_a_worker_that_reads_other_inputs_refuses_to_write(tmp_path):
    from distributed import Client, LocalCluster

    cfg = load_config(_project(tmp_path))
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        fut = client.submit(compute_shard, cfg, ["c1"], {"c1": "0" * 64}, pure=False)
        with pytest.raises(WorkerError, match=r"configuration\(s\) c1: a worker read other inputs than the run did"):
            fut.result()
    assert not (tmp_path / "out").exists()


# ------------------------------------------------------------------------------------------------
# bad options: one line, exit status 2, nothing written


@pytest.mark.parametrize("args, message", [
    (["--workers", "0"], "--workers: 0 is not a number of processes (1 or more)"),
    (["--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "--workers N and --scheduler ADDRESS: give one"),
    (["--gl-devices", "0"], "--gl-devices: only with --workers N"),
    (["--workers", "2", "--gl-devices", "0,x"], "--gl-devices: '0,x' is not a comma-separated list"),
    (["--workers", "2", "--gl-devices", "0,-1"], "--gl-devices: [0, -1] holds a negative EGL device index"),
    (["--scheduler", "tcp://127.0.0.1:1"], "--scheduler: cannot reach the Dask scheduler at tcp://127.0.0.1:1"),
], ids=["zero", "both", "devices-alone", "devices-text", "devices-negative", "unreachable"])
def test_bad_worker_options_are_one_line_and_write_nothing(tmp_path, args, message):
    cfg = small_project(tmp_path, configurations=2)
    before = snapshot(tmp_path)
    r = CliRunner().invoke(cli_group, ["run", str(cfg), "--no-progress", *args])
    assert r.exit_code == 2
    assert message in one_error_line(r.stderr)
    assert snapshot(tmp_path) == before


def test_a_cluster_without_workers_is_one_line_and_writes_nothing(tmp_path):
    from distributed import LocalCluster

    cfg = small_project(tmp_path, configurations=2)
    before = snapshot(tmp_path)
    with LocalCluster(n_workers=0, processes=True, dashboard_address=None) as cluster:
        r = cli("run", cfg, "--scheduler", cluster.scheduler_address, "--no-progress")
    assert r.returncode == 2
    assert f"--scheduler: the Dask cluster at {cluster.scheduler_address} has no workers" in one_error_line(r.stderr)
    assert snapshot(tmp_path) == before


def test_workers_dataclass_and_device_list():
    assert parse_devices(None) == () and parse_devices("") == () and parse_devices("0,1,3") == (0, 1, 3)
    assert Workers(n=2).local and not Workers(scheduler="tcp://h:8786").local
    with pytest.raises(ConfigError):
        Workers()


def test_plan_shows_the_shards_a_run_would_make(tmp_path):
    import re

    cfg_path = _project(tmp_path)
    r = CliRunner().invoke(cli_group, ["plan", str(cfg_path), "--no-calibrate", "--workers", "2"])
    assert r.exit_code == 0, r.output
    line = next(ln for ln in r.output.splitlines() if ln.startswith("--workers 2: "))
    plan = make_plan(prepare(load_config(cfg_path)))
    expected = shards(plan, 2)
    assert line.startswith("--workers 2: 2 shard(s): ")
    assert re.findall(r"\[([^\]]*)\]", line) == [", ".join(part) for part in expected]
    # only the bare DSM could be rendered by two shards, and only c0 needs it: no render is made twice
    assert sum(int(n) for n in re.findall(r"\] (\d+) renders", line)) == plan.n_renders
    assert not (tmp_path / "out").exists()


def test_interrupting_the_coordinator_stops_its_workers_quietly(tmp_path):
    """SIGINT to the ``uhi-sim run`` process alone (a batch system's ``kill -INT``): exit status 130, the
    one interrupt line, no traceback from the coordinator or a worker, and no worker process left."""
    import signal
    import subprocess
    import time

    from _builders import cli_command, cli_env
    from conftest import REPO

    cfg = _project(tmp_path, period={"start": "2026-06-01T00:00:00Z", "end": "2026-07-01T00:00:00Z", "step": "1h"})
    p = subprocess.Popen(cli_command("run", cfg, "--workers", "2", "--no-progress"), cwd=REPO, env=cli_env(),
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    for line in p.stdout:  # the workers have their shards
        if line.startswith("distributing"):
            break
    time.sleep(1.0)
    children = []  # the worker processes (and multiprocessing's resource tracker), from /proc: no procps needed
    for stat in Path("/proc").glob("[0-9]*/stat"):
        with contextlib.suppress(OSError):
            if int(stat.read_text().rsplit(") ", 1)[1].split()[1]) == p.pid:
                children.append(stat.parent.name)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("uhi-sim: warning:")]
    assert lines == ["uhi-sim: interrupted; finished configurations are kept, `uhi-sim run CONFIG --resume` "
                     "computes the rest"], err
    assert len(children) >= 2  # at least the two workers

    def alive() -> list[str]:  # not yet gone, and not a zombie awaiting its parent's end
        out = []
        for c in children:
            with contextlib.suppress(OSError):
                if Path(f"/proc/{c}/stat").read_text().rsplit(") ", 1)[1][0] != "Z":
                    out.append(c)
        return out

    deadline = time.monotonic() + 10  # multiprocessing's resource tracker leaves after its clients
    while alive() and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not alive()


def test_a_running_dask_cluster_renders_the_same_bytes(tmp_path):
    """``--scheduler ADDRESS``: the workers of a cluster started elsewhere (here by this test), reached
    from a separate ``uhi-sim run`` process; no shard is pinned to a worker."""
    from distributed import LocalCluster

    cfg = _project(tmp_path)
    assert cli("run", cfg, "--no-progress").returncode == 0
    expected = _outputs(tmp_path / "out")
    shutil.rmtree(tmp_path / "out")
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        r = cli("run", cfg, "--scheduler", cluster.scheduler_address, "--no-progress")
    assert r.returncode == 0, r.stderr
    assert f"over 2 workers of {cluster.scheduler_address}: [" in r.stdout
    assert _outputs(tmp_path / "out") == expected
