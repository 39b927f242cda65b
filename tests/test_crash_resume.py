"""A crashed run loses nothing: atomic NetCDF writes, SIGKILL + ``--resume``, the folder lock, input
hashes that keep old and new results apart, and the summary a run ends with."""

from __future__ import annotations

import hashlib
import os
import re
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import netCDF4
import numpy as np
import pandas as pd
import pytest
import rasterio
import xarray as xr
import yaml
from _builders import (
    REPO,
    X0,
    Y0,
    box_obj_text,
    cli,
    cli_command,
    cli_env,
    one_error_line,
    small_project,
    snapshot,
    write_config,
)
from click.testing import CliRunner

from uhi_sim import output, prepare, provenance, runfolder
from uhi_sim.cli import cli as cli_group
from uhi_sim.config import load_config, parse_config
from uhi_sim.effects import resolve

N_CONF = 6
#: 5 days at 1 h: 80 sun positions with the sun up per configuration (about 0.4 s each on llvmpipe)
HEAVY_PERIOD = {"start": "2026-06-21T00:00:00Z", "end": "2026-06-26T00:00:00Z", "step": "1h"}


def _dataset(value: float = 1.0) -> xr.Dataset:
    return xr.Dataset({"a": (("y", "x"), np.full((3, 4), value, np.float32))}, attrs={"input_hash": "h"})


# ------------------------------------------------------------------------------------------------
# atomic writes


def test_write_atomic_fsyncs_a_temporary_in_the_same_folder_then_renames(tmp_path, monkeypatch):
    calls = []
    real_fsync, real_replace = os.fsync, os.replace
    monkeypatch.setattr(os, "fsync", lambda fd: (calls.append(("fsync", os.readlink(f"/proc/self/fd/{fd}"))),
                                                 real_fsync(fd))[1])
    monkeypatch.setattr(os, "replace", lambda a, b: (calls.append(("replace", str(a), str(b))), real_replace(a, b))[1])
    target = tmp_path / "c.nc"
    output.write_atomic(_dataset(), target)
    (f1, tmp), (r, src, dst), (f2, folder) = calls
    assert (f1, r, f2) == ("fsync", "replace", "fsync")
    assert tmp == src and Path(src).parent == tmp_path and Path(src).name.startswith(".c.nc.")  # same file system
    assert dst == str(target) and folder == str(tmp_path)  # the rename itself is made durable
    assert list(tmp_path.iterdir()) == [target]
    mask = os.umask(0)
    os.umask(mask)
    assert target.stat().st_mode & 0o777 == 0o666 & ~mask  # readable like any file the user writes


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path, monkeypatch):
    target = tmp_path / "c.nc"
    output.write_atomic(_dataset(1.0), target)
    before = snapshot(tmp_path)

    def crash(a, b):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", crash)
    with pytest.raises(output.WriteError, match=r"c\.nc: cannot write result \(No space left on device\)"):
        output.write_atomic(_dataset(2.0), target)
    assert snapshot(tmp_path) == before


def test_sigkill_inside_the_write_leaves_the_old_file_intact(tmp_path):
    """A real SIGKILL between writing the temporary file and the rename."""
    target = tmp_path / "c.nc"
    output.write_atomic(_dataset(1.0), target)
    old = target.read_bytes()
    script = textwrap.dedent(f"""
        import os, signal, numpy as np, xarray as xr
        from uhi_sim import output
        os.replace = lambda a, b: os.kill(os.getpid(), signal.SIGKILL)
        ds = xr.Dataset({{"a": (("y", "x"), np.full((3, 4), 2.0, np.float32))}})
        output.write_atomic(ds, {str(target)!r})
    """)
    p = subprocess.run([sys.executable, "-c", script], cwd=REPO, env=cli_env(), capture_output=True, timeout=120)
    assert p.returncode == -signal.SIGKILL, p.stderr
    assert target.read_bytes() == old
    (tmp,) = [f for f in tmp_path.iterdir() if f != target]
    assert tmp.name.startswith(".c.nc.") and tmp.name.endswith(".tmp")
    # the next run (holding the lock) sweeps such leftovers away: those of files its manifest lists
    assert runfolder.remove_temporaries(tmp_path) == []  # c.nc is not (yet) uhi-sim's
    runfolder.claim(tmp_path, ["c.nc"])
    assert runfolder.remove_temporaries(tmp_path) == [tmp.name]
    assert sorted(p.name for p in tmp_path.iterdir()) == [runfolder.MANIFEST_NAME, target.name]


# ------------------------------------------------------------------------------------------------
# SIGKILL a real run, then --resume


@pytest.fixture(scope="module")
def heavy(tmp_path_factory) -> Path:
    """Six configurations with distinct trees, 80 sun positions each, and their uninterrupted results in ref/."""
    folder = tmp_path_factory.mktemp("heavy")
    cfg = small_project(folder, configurations=N_CONF, period=HEAVY_PERIOD, render={"pixel_size": 0.2})
    ref = yaml.safe_load(cfg.read_text())
    ref["output"]["dir"] = "ref"
    write_config(folder / "ref.yaml", ref)
    p = cli("run", folder / "ref.yaml", "--no-progress")
    assert p.returncode == 0, p.stderr
    return folder


def _start(cfg: Path) -> subprocess.Popen:
    return subprocess.Popen(cli_command("run", cfg, "--no-progress"), cwd=REPO, env=cli_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for(condition, proc: subprocess.Popen, what: str, timeout: float = 120.0) -> None:
    end = time.monotonic() + timeout
    while not condition():
        if proc.poll() is not None:
            pytest.fail(f"the run ended (rc {proc.returncode}) before {what}; make the scene heavier\n"
                        f"{proc.stderr.read()}")
        assert time.monotonic() < end, f"timed out waiting for {what}"
        time.sleep(0.005)


def test_sigkill_mid_run_then_resume_keeps_finished_and_matches_an_uninterrupted_run(heavy: Path):
    cfg, out = heavy / "run.yaml", heavy / "out"
    proc = _start(cfg)
    try:
        _wait_for(lambda: any(out.glob("*.nc")), proc, "the first configuration was written")
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.kill()
        proc.communicate()
    assert proc.returncode == -signal.SIGKILL
    done = sorted(p.stem for p in out.glob("*.nc"))
    assert 1 <= len(done) < N_CONF, f"kill window missed: {done}"
    assert done == [f"c{i}" for i in range(len(done))]  # configurations are written in config order
    kept = {k: v for k, v in snapshot(out).items() if k.endswith(".nc") and not k.startswith(".")}

    r = cli("run", cfg, "--resume", "--no-progress")
    assert r.returncode == 0, r.stderr
    rest = [f"c{i}" for i in range(len(done), N_CONF)]
    assert (f"resuming: keeping {len(done)} finished configuration(s) ({', '.join(done)}), computing "
            f"{len(rest)} ({', '.join(rest)})") in r.stdout
    assert (f"configurations: {N_CONF} (computed {len(rest)}, identical geometry reused 0, kept from an earlier "
            f"run {len(done)})") in r.stdout
    assert f"renders: {len(rest) * 80} " in r.stdout  # only the rest was rendered
    after = snapshot(out)
    for name, (digest, mtime) in kept.items():
        assert after[name] == (digest, mtime), f"{name} was rewritten"  # same bytes, same mtime
    assert not [n for n in after if n.endswith(".tmp")]
    for i in range(N_CONF):
        with xr.open_dataset(out / f"c{i}.nc") as got, xr.open_dataset(heavy / "ref" / f"c{i}.nc") as want:
            xr.testing.assert_identical(got.load(), want.load())
    assert (out / "ranking.csv").read_text() == (heavy / "ref" / "ranking.csv").read_text()


def test_ctrl_c_says_what_is_kept_and_the_ranking_waits_for_a_complete_run(heavy: Path):
    cfg = yaml.safe_load((heavy / "run.yaml").read_text())
    cfg["output"]["dir"] = "interrupted"
    write_config(heavy / "int.yaml", cfg)
    out = heavy / "interrupted"
    out.mkdir()
    # an earlier uhi-sim's ranking (before manifests: recognised by its header)
    (out / "ranking.csv").write_text("rank,name,mean_sun_hours_h,mean_direct_irradiation_Wh_m2,delta_sun_hours_h,"
                                     "delta_direct_irradiation_Wh_m2,delta_direct_irradiation_pct\n"
                                     "1,from-an-older-run,1,1,,,\n")
    proc = _start(heavy / "int.yaml")
    try:
        _wait_for(lambda: any(out.glob("*.nc")), proc, "the first configuration was written")
        proc.send_signal(signal.SIGINT)
        _, stderr = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 130
    assert stderr.strip().splitlines()[-1] == ("uhi-sim: interrupted; finished configurations are kept, "
                                               "`uhi-sim run CONFIG --resume` computes the rest")
    assert "Traceback" not in stderr
    assert not (out / "ranking.csv").exists()  # no stale ranking next to a half-new set of results
    assert not [f for f in out.iterdir() if f.name.endswith(".tmp")]


def test_a_second_run_on_a_locked_folder_is_refused(heavy: Path):
    cfg = yaml.safe_load((heavy / "run.yaml").read_text())
    cfg["output"]["dir"] = "locked"
    cfg["period"] = dict(HEAVY_PERIOD, end="2026-07-05T00:00:00Z")  # long enough to outlive the second run
    write_config(heavy / "lock.yaml", cfg)
    lock = heavy / "locked" / runfolder.LOCK_NAME
    first = _start(heavy / "lock.yaml")
    try:
        _wait_for(lambda: lock.is_file() and lock.read_text().strip() == str(first.pid), first, "the lock was taken")
        second = cli("run", heavy / "lock.yaml", "--no-progress")
        assert first.poll() is None, "the first run ended before the second one was refused"
        assert second.returncode == 2
        line = one_error_line(second.stderr)
        assert line == (f"uhi-sim: error: {heavy / 'locked'}: another uhi-sim run (pid {first.pid}) is writing to this "
                        f"folder (lock {runfolder.LOCK_NAME}); wait for it to finish or choose another output.dir")
        assert second.stdout == ""
        assert lock.read_text().strip() == str(first.pid)
    finally:
        first.kill()
        first.communicate()


# ------------------------------------------------------------------------------------------------
# input hashes


def test_input_hash_covers_version_settings_dsm_obj_and_materials(tmp_path, monkeypatch):
    cfg_path = small_project(tmp_path, configurations=3)
    (tmp_path / "leaf.mtl").write_text("newmtl leaves\nKd 0.1 0.5 0.1\n")
    (tmp_path / "t1.obj").write_text(box_obj_text(X0 + 3, X0 + 6, Y0 - 30, Y0 - 26, 502, 506, mtllib="leaf.mtl"))
    data = yaml.safe_load(cfg_path.read_text())

    def hashes(**changes):
        d = yaml.safe_load(yaml.safe_dump(data))
        for key, value in changes.items():
            sect, _, k = key.partition("__")
            if k:
                d[sect][k] = value
            else:
                d[sect] = value
        cfg = parse_config(d, base_dir=tmp_path)
        return provenance.input_hashes(cfg, resolve(cfg.effects, cfg.output.variables))[0]

    base = hashes()
    assert len(set(base.values())) == 3
    # what does not change a result does not change the hash
    assert hashes(name="other") == base
    assert hashes(output__dir="elsewhere") == base and hashes(output__maps=True) == base
    # what does, does: settings, what the file holds, the software version
    assert all(hashes(render__pixel_size=0.4)[n] != base[n] for n in base)
    assert all(hashes(output__faces=True)[n] != base[n] for n in base)
    monkeypatch.setattr(provenance, "__version__", "99.0")
    assert all(hashes()[n] != base[n] for n in base)
    monkeypatch.undo()
    # the bytes of the DSM, of a configuration's OBJ and of its material library
    (tmp_path / "leaf.mtl").write_text("newmtl leaves\nKd 0.2 0.5 0.1\n")
    h = hashes()
    assert h["c1"] != base["c1"] and h["c0"] == base["c0"] and h["c2"] == base["c2"]
    (tmp_path / "t2.obj").write_text((tmp_path / "t2.obj").read_text() + "# a comment\n")
    h2 = hashes()
    assert h2["c2"] != h["c2"] and h2["c0"] == base["c0"]
    with open(tmp_path / "dsm.tif", "ab") as fh:
        fh.write(b"\0")
    assert all(hashes()[n] != h2[n] for n in base)


def _run(cfg: Path, *args: str):
    result = CliRunner().invoke(cli_group, ["run", str(cfg), "--no-progress", *args])
    assert result.exit_code == 0, (result.output, result.exception)
    return result


def test_resume_recomputes_exactly_what_changed_and_never_mixes(tmp_path):
    cfg = small_project(tmp_path, configurations=3)
    out = tmp_path / "out"
    _run(cfg)
    first = snapshot(out)
    # nothing changed: everything kept, nothing rendered
    r = _run(cfg, "--resume")
    assert "resuming: keeping 3 finished configuration(s) (c0, c1, c2), computing 0" in r.stdout
    assert "renders: 0 " in r.stdout
    assert {k: v for k, v in snapshot(out).items() if k.endswith(".nc")} == \
        {k: v for k, v in first.items() if k.endswith(".nc")}
    # one OBJ changed: only its configuration is recomputed, with a warning, and records the new hash
    (tmp_path / "t2.obj").write_text(box_obj_text(X0 + 20, X0 + 24, Y0 - 30, Y0 - 26, 502, 509))
    r = _run(cfg, "--resume")
    assert "resuming: keeping 2 finished configuration(s) (c0, c1), computing 1 (c2)" in r.stdout
    msg = ("uhi-sim: warning: configuration 'c2': c2.nc was made from other inputs (config, DSM, OBJ or uhi-sim "
           "version changed); recomputing it")
    assert r.stderr.count(msg) == 1
    now = snapshot(out)
    assert now["c0.nc"] == first["c0.nc"] and now["c1.nc"] == first["c1.nc"] and now["c2.nc"] != first["c2.nc"]
    want = prepare.prepare(load_config(cfg)).hashes
    for name in ("c0", "c1", "c2"):
        assert provenance.existing_hash(out / f"{name}.nc") == want[name]
    # a setting changed: every configuration is recomputed
    d = yaml.safe_load(cfg.read_text())
    d["render"]["pixel_size"] = 0.4
    write_config(cfg, d)
    r = _run(cfg, "--resume")
    assert "resuming: keeping 0 finished configuration(s), computing 3 (c0, c1, c2)" in r.stdout
    assert r.stderr.count("was made from other inputs") == 3
    # a damaged result file is recomputed, never trusted
    (out / "c1.nc").write_bytes((out / "c1.nc").read_bytes()[:500])
    r = _run(cfg, "--resume")
    assert "resuming: keeping 2 finished configuration(s) (c0, c2), computing 1 (c1)" in r.stdout
    assert re.search(r"configuration 'c1': c1\.nc is damaged \(cannot be read: .+\); recomputing it", r.stderr)
    with xr.open_dataset(out / "c1.nc") as ds:
        assert ds.attrs["input_hash"] == prepare.prepare(load_config(cfg)).hashes["c1"]
    # without --resume everything is recomputed, and the output says it overwrites
    r = _run(cfg)
    assert f"overwriting 3 earlier result(s) in {out} (--resume keeps finished ones)" in r.stdout
    assert "computed 3" in r.stdout


# ------------------------------------------------------------------------------------------------
# the summary


def test_run_ends_with_a_summary_and_shows_each_warning_once(tmp_path):
    cfg = small_project(tmp_path, configurations=2)
    d = yaml.safe_load(cfg.read_text())
    d["configurations"].append({"name": "same", "obj": ["t1.obj"]})  # identical geometry: computed once
    d["render"]["max_tile"] = 64  # tiled views: a warning
    write_config(cfg, d)
    p = cli("run", cfg, "--no-progress")
    assert p.returncode == 0, p.stderr
    warnings = [ln.removeprefix("uhi-sim: warning: ") for ln in p.stderr.splitlines() if ln.strip()]
    assert len(warnings) == 3 and all(ln.startswith("uhi-sim: warning: ") for ln in p.stderr.splitlines() if ln.strip())
    assert warnings[0].startswith("DSM: 1 nodata cells") and warnings[1].startswith("grid north differs")
    assert warnings[2].startswith("render: ") and "split into tiles" in warnings[2]
    for w in warnings:
        assert (p.stdout + p.stderr).count(w) == 1, f"shown more than once: {w}"
    lines = p.stdout.splitlines()
    i = lines.index("configurations: 3 (computed 2, identical geometry reused 1, kept from an earlier run 0)")
    m = re.fullmatch(r"sun positions: 12 \(8 with the sun up\), renders: 16 \((\d+) tiles\)", lines[i + 1])
    assert m and int(m[1]) > 16
    assert re.fullmatch(r"time \[s\]: prepare \d+\.\d\d, upload \d+\.\d\d, setup \d+\.\d\d, render \d+\.\d\d, "
                        r"probe \d+\.\d\d, count \d+\.\d\d, readback \d+\.\d\d, accumulate \d+\.\d\d, "
                        r"ranking\+maps \d+\.\d\d; wall \d+\.\d", lines[i + 2])
    assert lines[i + 3].startswith("renderer: ") and "OpenGL" in lines[i + 3]
    assert lines[i + 4] == "warnings: 3 (shown above as 'uhi-sim: warning:')"
    assert lines[i + 5] == f"results: {tmp_path / 'out'}"


# ------------------------------------------------------------------------------------------------
# issue 24: the data checksum, damaged results, the manifest, stale results, I/O errors


def _flip(path: Path, n: int = 64) -> None:
    """Flip ``n`` bytes in the data of a result file, its header left intact: the first offset (a
    multiple of 256 in the second half) where the flip damages the file as uhi-sim reads it."""
    good = path.read_bytes()
    for off in range(len(good) // 2, len(good) - n, 256):
        bad = bytearray(good)
        bad[off:off + n] = bytes(b ^ 0xFF for b in bad[off:off + n])
        path.write_bytes(bytes(bad))
        if runfolder.damage(path) is not None:
            return
    pytest.fail(f"no flip of {n} bytes damaged {path}")


def test_each_result_carries_a_checksum_of_its_data_that_a_changed_value_fails(tmp_path):
    target = tmp_path / "c.nc"
    output.write_atomic(_dataset(1.0), target)
    with xr.open_dataset(target) as ds:
        want = ds.attrs[runfolder.CHECKSUM_ATTR]
    assert len(want) == 64 and runfolder.damage(target) is None
    with netCDF4.Dataset(target, "r+") as nc:  # one value changed below xarray, the checksum left as it was
        nc.variables["a"][1, 2] = 7.0
    assert runfolder.damage(target) == "its data do not match the checksum it records (data_checksum)"
    with netCDF4.Dataset(target, "r+") as nc:
        nc.variables["a"][1, 2] = 1.0
    assert runfolder.damage(target) is None  # the same bytes again: the same checksum


def test_the_checksum_of_text_variables_is_of_their_text(tmp_path):
    """Point names are variable-length strings: the checksum covers their text (not the addresses of
    the objects that hold them), so a result with points reads back intact and a renamed point fails."""
    target = tmp_path / "p.nc"
    ds = _dataset(1.0).assign_coords(point_name=("point", np.array(["gate", "bench"], dtype=object)))
    output.write_atomic(ds, target)
    check = [sys.executable, "-c", f"from uhi_sim.runfolder import damage; print(damage({str(target)!r}))"]
    assert subprocess.run(check, capture_output=True, text=True, env=cli_env()).stdout.strip() == "None"  # another process
    assert runfolder.damage(target) is None
    with netCDF4.Dataset(target, "r+") as nc:
        nc.variables["point_name"][1] = "tree"
    assert runfolder.damage(target) == "its data do not match the checksum it records (data_checksum)"


def test_a_damaged_result_is_recomputed_by_resume_and_refused_by_rank(tmp_path):
    cfg = small_project(tmp_path, configurations=3)
    out = tmp_path / "out"
    _run(cfg)
    fresh = (out / "c1.nc").read_bytes()
    ranking = (out / "ranking.csv").read_bytes()
    _flip(out / "c1.nc")
    # rank: one line naming the file and what is wrong, exit 2, nothing written
    r = cli("rank", out)
    assert r.returncode == 2 and r.stdout == ""
    line = one_error_line(r.stderr)
    assert re.fullmatch(rf"uhi-sim: error: {re.escape(str(out / 'c1.nc'))}: a damaged result \((cannot be read: .+|its "
                        r"data do not match the checksum it records \(data_checksum\))\); recompute it with `uhi-sim "
                        r"run CONFIG --resume`, or move it out of the folder", line), line
    assert (out / "ranking.csv").read_bytes() == ranking
    # --resume: recomputed (not kept), with a warning, and the same bytes as an uninterrupted run's
    r = _run(cfg, "--resume")
    assert "resuming: keeping 2 finished configuration(s) (c0, c2), computing 1 (c1)" in r.stdout
    assert re.search(r"configuration 'c1': c1\.nc is damaged \(.+\); recomputing it", r.stderr)
    with xr.open_dataset(out / "c1.nc") as got:
        assert runfolder.damage(out / "c1.nc") is None
        got = got.load()
    (tmp_path / "fresh.nc").write_bytes(fresh)
    with xr.open_dataset(tmp_path / "fresh.nc") as want:
        xr.testing.assert_identical(got, want.load())
    assert (out / "ranking.csv").read_bytes() == ranking


def test_a_run_removes_and_replaces_only_what_it_wrote(tmp_path):
    cfg = small_project(tmp_path, configurations=2)
    out = tmp_path / "out"
    out.mkdir()
    mine = {"ranking_mine.csv": "my own area ranking\n", "notes.txt": "notes\n", ".notes.txt.ab12.tmp": "mine too\n"}
    for name, text in mine.items():
        (out / name).write_text(text)
    _run(cfg)
    listed = runfolder.read_manifest(out)
    assert sorted(listed) == ["c0.nc", "c1.nc", "ranking.csv", "report.html", "run.json"]
    for name, entry in listed.items():  # what the run wrote, with its size and sha256
        data = (out / name).read_bytes()
        assert entry == {"size": len(data), "sha256": hashlib.sha256(data).hexdigest()}
    # a killed run's temporary of a listed file is swept by the next run; the user's files are not
    (out / ".c0.nc.x7yz.tmp").write_bytes(b"half a result")
    r = _run(cfg)
    assert "removed 1 unfinished temporary file(s)" in r.stdout
    assert not (out / ".c0.nc.x7yz.tmp").exists()
    for name, text in mine.items():
        assert (out / name).read_text() == text, name
    # a file of the run's names that uhi-sim did not write: refused before anything is written
    (out / "ranking.csv").unlink()
    (out / "ranking.csv").write_text("my ranking\n")
    runfolder.forget(out, ["ranking.csv"])
    before = snapshot(out)
    p = cli("run", cfg, "--no-progress")
    assert p.returncode == 2
    assert "ranking.csv is a file uhi-sim did not write" in one_error_line(p.stderr)
    assert snapshot(out) == before


def _three_then_two(tmp_path: Path) -> tuple[Path, Path, Path]:
    """Run A (c0, c1, c2), then the DSM raised by 40 m and run B (c0, c1) into the same folder."""
    cfg_a = small_project(tmp_path, configurations=3)
    _run(cfg_a)
    d = yaml.safe_load(cfg_a.read_text())
    d["configurations"] = d["configurations"][:2]
    cfg_b = write_config(tmp_path / "b.yaml", d)
    with rasterio.open(tmp_path / "dsm.tif", "r+") as src:
        h = src.read(1)
        src.write(np.where(h == src.nodata, h, h + np.float32(40.0)), 1)
    return cfg_a, cfg_b, tmp_path / "out"


def test_rank_never_ranks_stale_results_of_another_scene(tmp_path):
    _, cfg_b, out = _three_then_two(tmp_path)
    _run(cfg_b)
    ranking = (out / "ranking.csv").read_bytes()
    assert sorted(pd.read_csv(out / "ranking.csv")["name"]) == ["c0", "c1"]  # the run ranks its own results
    with xr.open_dataset(out / "c0.nc") as new, xr.open_dataset(out / "c2.nc") as old:
        assert new.attrs["scene_digest"] != old.attrs["scene_digest"]
        alt = (float(old.attrs["site_altitude_m"]), float(new.attrs["site_altitude_m"]))
    # rank: refused, naming the two files and what differs; ranking.csv left as run B wrote it
    p = cli("rank", out)
    assert p.returncode == 2
    assert one_error_line(p.stderr) == (
        f"uhi-sim: error: {out}: c0.nc and c2.nc were not computed alike (site_altitude_m: {alt[1]!r} vs {alt[0]!r}); "
        "rank the results of one run together, move the others out of the folder, or leave them out with rank "
        "--keep-matching")
    assert (out / "ranking.csv").read_bytes() == ranking
    # --keep-matching: the majority's scene (run B's two files) is ranked; A's c2.nc is left out, with a warning
    p = cli("rank", out, "--keep-matching")
    assert p.returncode == 0, p.stderr
    warning = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert warning == [f"uhi-sim: warning: {out / 'c2.nc'}: left out of the ranking (--keep-matching): not computed "
                       f"like c0.nc and 1 other(s) (site_altitude_m: {alt[1]!r} vs {alt[0]!r})"]
    assert (out / "ranking.csv").read_bytes() == ranking


def test_rank_keeps_the_newest_scene_on_a_tie_and_only_the_scene_digest_may_differ(tmp_path):
    """An interrupted overwrite: c0.nc from the new scene, c1.nc still from the old one."""
    cfg_a, _, out = _three_then_two(tmp_path)
    (out / "c2.nc").unlink()
    d = yaml.safe_load(cfg_a.read_text())
    d["configurations"] = d["configurations"][:1]
    write_config(tmp_path / "only.yaml", d)
    _run(tmp_path / "only.yaml")
    # the site's altitude (the mean DSM height) set equal: the scene digest alone still tells the scenes apart
    with xr.open_dataset(out / "c1.nc") as ds:
        old = ds.load()
    with xr.open_dataset(out / "c0.nc") as ds:
        old.attrs["site_altitude_m"] = ds.attrs["site_altitude_m"]
    old.to_netcdf(tmp_path / "c1.nc")
    os.replace(tmp_path / "c1.nc", out / "c1.nc")
    os.utime(out / "c1.nc", ns=(1, 1))  # the old scene's file is the older one
    p = cli("rank", out)
    assert p.returncode == 2
    assert re.search(r"c0\.nc and c1\.nc were not computed alike \(scene_digest: [0-9a-f]{12} vs [0-9a-f]{12}: "
                     r"another DSM, site, period, effect or setting\)", one_error_line(p.stderr))
    p = cli("rank", out, "--keep-matching")
    assert p.returncode == 0, p.stderr
    assert "c1.nc: left out of the ranking (--keep-matching): not computed like c0.nc and 0 other(s)" in p.stderr
    assert list(pd.read_csv(out / "ranking.csv")["name"]) == ["c0"]


def test_rank_waits_for_the_run_lock(tmp_path):
    cfg = small_project(tmp_path, configurations=2)
    out = tmp_path / "out"
    _run(cfg)
    before = snapshot(out)
    with runfolder.run_lock(out):  # a run writing into the folder
        r = CliRunner().invoke(cli_group, ["rank", str(out)])
        assert r.exit_code == 2
        assert one_error_line(r.stderr) == (f"uhi-sim: error: {out}: another uhi-sim run (pid {os.getpid()}) is writing "
                                            f"to this folder (lock {runfolder.LOCK_NAME}); wait for it to finish or rank "
                                            "when it is done")
    assert {k: v for k, v in snapshot(out).items() if k != runfolder.LOCK_NAME} == \
        {k: v for k, v in before.items() if k != runfolder.LOCK_NAME}


def _error_after_warnings(stderr: str) -> str:
    """The one error line a run that failed part-way ends with (after the warnings it showed), no traceback."""
    assert "Traceback" not in stderr, stderr
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert all(ln.startswith("uhi-sim: warning: ") for ln in lines[:-1]), stderr
    return lines[-1]


def test_a_full_disk_mid_run_is_one_line_exit_1_and_keeps_what_is_finished(tmp_path, monkeypatch):
    """ENOSPC injected at the OS boundary (``os.replace`` of the second result, in-process): a tmpfs
    small enough to fill cannot be mounted here."""
    cfg = small_project(tmp_path, configurations=3)
    out = tmp_path / "out"
    real_replace = os.replace

    def full_disk(a, b):
        if str(b).endswith("c1.nc"):
            raise OSError(28, "No space left on device")
        return real_replace(a, b)

    monkeypatch.setattr(os, "replace", full_disk)
    r = CliRunner().invoke(cli_group, ["run", str(cfg), "--no-progress"])
    assert r.exit_code == 1, r.output
    assert _error_after_warnings(r.stderr) == (f"uhi-sim: error: {out / 'c1.nc'}: cannot write result (No space left "
                                               "on device)")
    assert runfolder.damage(out / "c0.nc") is None and not (out / "c1.nc").exists()
    assert not [f for f in out.iterdir() if f.name.endswith(".tmp")]
    monkeypatch.undo()
    r = _run(cfg, "--resume")
    assert "resuming: keeping 1 finished configuration(s) (c0), computing 2 (c1, c2)" in r.stdout


def test_a_result_path_that_becomes_a_folder_mid_run_is_one_line_exit_1(heavy: Path):
    """A real I/O error part-way through: the last configuration's result path is made a folder while
    the run renders the first ones (the rename over it fails with EISDIR)."""
    cfg = yaml.safe_load((heavy / "run.yaml").read_text())
    cfg["output"]["dir"] = "eisdir"
    write_config(heavy / "eisdir.yaml", cfg)
    out = heavy / "eisdir"
    proc = _start(heavy / "eisdir.yaml")
    try:
        _wait_for(lambda: (out / "c0.nc").exists(), proc, "the first configuration was written")
        (out / f"c{N_CONF - 1}.nc").mkdir()
        _, stderr = proc.communicate(timeout=120)
    finally:
        proc.kill()
    assert proc.returncode == 1, stderr
    assert _error_after_warnings(stderr) == (f"uhi-sim: error: {out / f'c{N_CONF - 1}.nc'}: cannot write result "
                                             "(Is a directory)")
    done = sorted(p.name for p in out.glob("*.nc") if p.is_file())
    assert done == [f"c{i}.nc" for i in range(N_CONF - 1)]
    assert all(runfolder.damage(out / n) is None for n in done)
    assert not [f for f in out.iterdir() if f.name.endswith(".tmp")]
