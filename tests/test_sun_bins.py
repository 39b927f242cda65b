"""Sun-direction bins (``render.sun_bin``): the binning function, and runs that render one view per bin
(real EGL context)."""

from __future__ import annotations

import hashlib
import math

import numpy as np
import pytest
import xarray as xr
import yaml
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st

from _builders import X0, Y0, box_obj_text, dsm_file, small_project, write_config
from uhi_sim.cli import cli
from uhi_sim.config import Period, load_config, parse_config
from uhi_sim.errors import ConfigError
from uhi_sim.prepare import prepare
from uhi_sim.run import run
from uhi_sim.simulate import simulate
from uhi_sim.plan import make_plan
from uhi_sim.scene.dsm import Dsm
from uhi_sim.sun import SiteInfo, bin_sun_directions, sky_cell_diameter, sky_grid, solar_path, sun_vectors

JUNE = {"start": "2026-06-01T00:00:00Z", "end": "2026-07-01T00:00:00Z", "step": "1h"}


def _angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """[deg] angle between rows of unit vectors, by the cross and dot products (independent of the module)."""
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, axis=-1)))


# ----------------------------------------------------------------------------------------------
# the binning function


def _check_bins(dirs: np.ndarray, size: float, weights=None) -> None:
    b = bin_sun_directions(dirs, size, weights)
    n = len(dirs)
    assert len(b.index) == n and b.starts[0] == 0 and b.starts[-1] == n
    np.testing.assert_array_equal(np.sort(b.order), np.arange(n))  # every step in exactly one bin
    assert np.bincount(b.index, minlength=len(b)).sum() == n
    firsts = [b.members(k)[0] for k in range(len(b))]
    assert all(np.all(np.diff(b.members(k)) > 0) for k in range(len(b)))  # time order within a bin
    assert np.all(np.diff(firsts) > 0)  # bins ordered by their first step: chronological rendering
    for k in range(len(b)):
        assert np.all(b.index[b.members(k)] == k)
    np.testing.assert_allclose(np.linalg.norm(b.directions, axis=1), 1.0, rtol=1e-12)
    dev = _angle_deg(dirs, b.directions[b.index])
    assert dev.max() <= size + 1e-9, f"a step is {dev.max():.6f} deg from its representative (size {size})"
    np.testing.assert_allclose(b.deviation, dev, atol=1e-9)
    assert b.max_deviation == pytest.approx(dev.max(), abs=1e-9)
    w = np.ones(n) if weights is None else weights
    for k in range(len(b)):  # the representative is the normalised weighted mean
        m = b.members(k)
        mean = (w[m, None] * dirs[m]).sum(axis=0) if w[m].sum() > 0 else dirs[m].sum(axis=0)
        np.testing.assert_allclose(b.directions[k], mean / np.linalg.norm(mean), atol=1e-12)


_direction = st.tuples(st.floats(0.0, 360.0), st.floats(-89.9, 90.0))


@settings(max_examples=150, deadline=None)
@given(spread=st.lists(_direction, min_size=1, max_size=40),
       clusters=st.lists(st.tuples(_direction, st.lists(st.tuples(st.floats(-1, 1), st.floats(-1, 1)), min_size=1,
                                                        max_size=30)), max_size=4),
       size=st.floats(0.25, 5.0), weighted=st.booleans(), seed=st.integers(0, 2**16))
def test_every_step_is_within_the_bin_size_of_its_representative(spread, clusters, size, weighted, seed):
    """Random directions over the sphere plus dense clusters (many steps per bin, out to 2 bin sizes)."""
    az = [a for a, _ in spread]
    el = [e for _, e in spread]
    for (a0, e0), jitter in clusters:
        for da, de in jitter:
            az.append(a0 + 2 * size * da / max(math.cos(math.radians(e0)), 0.05))
            el.append(float(np.clip(e0 + 2 * size * de, -90.0, 90.0)))
    dirs = sun_vectors(np.array(az), np.array(el))
    weights = np.random.default_rng(seed).uniform(0.0, 2.0, len(dirs)) if weighted else None
    _check_bins(dirs, size, weights)


def test_bins_of_a_season_path():
    """June-August hourly at 52 N: chronological bins, every step within 1 deg, 3-4x fewer renders."""
    period = Period(start="2026-06-01T00:00:00Z", end="2026-09-01T00:00:00Z", step="1h")
    path = solar_path(period.start, period.end, period.step, SiteInfo(52.0, 0.0, 20.0))
    dirs = path.directions()[path.up]
    assert len(dirs) == 1425
    _check_bins(dirs, 1.0, path.hours[path.up])
    counts = {size: len(bin_sun_directions(dirs, size)) for size in (0.5, 1.0, 2.0, 4.0)}
    # the sun at one hour moves about 0.15 deg a day: each hour's track (about 15 deg over the
    # season) falls into a few dozen cells of 0.7 x 0.7 deg at 1 deg
    assert counts[4.0] < counts[2.0] < counts[1.0] < counts[0.5] < len(dirs)
    assert 3.0 <= len(dirs) / counts[1.0] <= 3.5  # measured 3.20
    assert 5.5 <= len(dirs) / counts[2.0] <= 6.5  # measured 5.91


def test_size_zero_is_the_identity():
    dirs = sun_vectors([10.0, 10.1, 10.2, 200.0], [30.0, 30.0, 30.05, 5.0])
    b = bin_sun_directions(dirs, 0.0)
    np.testing.assert_array_equal(b.index, np.arange(4))
    assert b.directions.tobytes() == dirs.tobytes() and b.max_deviation == 0.0 and b.exact.all()
    b1 = bin_sun_directions(dirs, 1.0)
    np.testing.assert_array_equal(b1.index, [0, 0, 0, 1])
    assert b1.directions[1].tobytes() == dirs[3].tobytes()  # a bin of one step: its own vector, bit for bit
    np.testing.assert_array_equal(b1.exact, [False, True])
    assert len(bin_sun_directions(np.zeros((0, 3)), 2.0)) == 0


def test_sky_grid_cells():
    """Known values of the grid, and the cell diameters against brute-force sampling of the cells."""
    edges, sectors = sky_grid(1.0)
    assert len(sectors) == 256 and edges[129] - edges[128] == pytest.approx(90 / 128)  # 128 bands a hemisphere
    # the zenith cap of radius 90/128 deg: 2 or 3 wedges are wider than 1 deg across, 4 are not
    # (2 * 0.703 * sin(45 deg) = 0.994)
    assert sectors[-1] == 4 and sectors[0] == 4
    assert sky_cell_diameter(edges[-2], edges[-1], 3) > 1.0 >= sky_cell_diameter(edges[-2], edges[-1], 4)
    # equal-area-ish: the sphere's 41,253 deg2 in cells of about size**2 / 2
    assert 41253 / sectors.sum() == pytest.approx(0.5, rel=0.01)
    rng = np.random.default_rng(1)
    for size in (0.3, 1.0, 4.0):
        edges, sectors = sky_grid(size)
        for j in (0, 1, len(sectors) // 2 - 1, len(sectors) // 2, len(sectors) - 2, len(sectors) - 1):
            lo, hi, w = edges[j], edges[j + 1], 360.0 / sectors[j]
            pts = sun_vectors(np.r_[rng.uniform(0, w, 400), 0, 0, w, w], np.r_[rng.uniform(lo, hi, 400), lo, hi, lo, hi])
            far = _angle_deg(pts[:, None], pts[None, :]).max()
            assert far <= sky_cell_diameter(lo, hi, sectors[j]) + 1e-9 <= size + 1e-9


def test_binning_rejects_bad_input():
    with pytest.raises(ValueError, match="sun bin size"):
        bin_sun_directions(np.zeros((1, 3)), -1.0)
    with pytest.raises(ValueError, match="weights"):
        bin_sun_directions(sun_vectors([0.0], [10.0]), 1.0, weights=np.array([-1.0]))


# ----------------------------------------------------------------------------------------------
# config


@pytest.mark.parametrize("value, match", [
    (-1, r"^c\.yaml: render\.sun_bin: Input should be greater than or equal to 0 \(got -1\)$"),
    (12, r"^c\.yaml: render\.sun_bin: Input should be less than or equal to 10 \(got 12\)$"),
    ("1deg", r"^c\.yaml: render\.sun_bin: Input should be a valid number"),
])
def test_sun_bin_is_checked(tmp_path, value, match):
    data = yaml.safe_load(small_project(tmp_path).read_text())
    data["render"]["sun_bin"] = value
    with pytest.raises(ConfigError, match=match) as exc:
        parse_config(data, base_dir=tmp_path, source="c.yaml")
    assert "\n" not in str(exc.value)


def test_sun_bin_error_on_the_command_line(tmp_path):
    path = small_project(tmp_path)
    data = yaml.safe_load(path.read_text())
    data["render"]["sun_bin"] = -0.5
    write_config(path, data)
    res = CliRunner().invoke(cli, ["run", str(path), "--no-progress"])
    assert res.exit_code == 2
    assert res.output.strip() == (f"uhi-sim: error: {path}: render.sun_bin: Input should be greater than or equal "
                                  "to 0 (got -0.5)")


# ----------------------------------------------------------------------------------------------
# runs


def _run(path, **render) -> tuple:
    """Run ``path`` with ``render`` keys replaced; (summary, {configuration: Dataset}, output folder)."""
    data = yaml.safe_load(path.read_text())
    data["render"] = {**data["render"], **render}
    tag = "-".join(f"{k}{v}" for k, v in render.items()) or "default"
    data["output"]["dir"] = f"out-{tag}"
    cfg = load_config(write_config(path.parent / f"run-{tag}.yaml", data))
    summary = run(cfg, progress=False, echo=lambda *a: None, warn=lambda *a: None)
    names = [c.name for c in cfg.configurations]
    return summary, {n: xr.load_dataset(cfg.output_dir / f"{n}.nc") for n in names}, cfg.output_dir


def test_sun_bin_zero_is_bit_identical_to_no_key(tmp_path):
    path = small_project(tmp_path, configurations=3,
                         period={"start": "2026-06-20T00:00:00Z", "end": "2026-06-23T00:00:00Z", "step": "1h"})
    s0, _, out0 = _run(path)
    s1, _, out1 = _run(path, sun_bin=0)
    assert s0.renders == s1.renders == 3 * s0.sun_up and s1.sun_bins is None
    for name in ("c0", "c1", "c2"):
        a, b = (hashlib.sha256((o / f"{name}.nc").read_bytes()).hexdigest() for o in (out0, out1))
        assert a == b, f"{name}.nc differs"
    with xr.open_dataset(out1 / "c1.nc") as ds:
        assert ds.attrs["sun_bin_deg"] == 0.0 and "sun_bin_directions" not in ds.attrs


def test_bins_of_one_step_each_give_the_unbinned_values(tmp_path):
    """Design-sun positions far apart: every bin holds one step, rendered at its own direction."""
    sun = {"positions": [{"azimuth": 120.0, "elevation": 25.0}, {"azimuth": 180.0, "elevation": 55.0},
                         {"azimuth": 250.0, "elevation": 35.0, "dni": 700.0}]}
    path = small_project(tmp_path, configurations=2, sun=sun, period=None)
    data = yaml.safe_load(path.read_text())
    data.pop("period")
    write_config(path, data)
    _, ref, _ = _run(path)
    summary, binned, _ = _run(path, sun_bin=4)
    assert summary.renders == 2 * 3
    for name in ref:
        for var in ("sun_hours", "direct_irradiation"):
            np.testing.assert_array_equal(binned[name][var].values, ref[name][var].values)


def test_open_plane_binned_equals_unbinned(ctx):
    """No occluder: every top face is fully lit, so binning changes nothing but the renders; each step's
    own cosine keeps direct irradiation exact. (With the bin's cosine each step would be off by up to
    2 % and the sum by about 1e-7: the representative is the steps' mean, so the errors cancel to
    first order; 1e-9 tells the two apart.)"""
    period = Period(start="2026-06-01", end="2026-06-11", step="1h")
    sun = solar_path(period.start, period.end, period.step, SiteInfo(48.1, 11.6, 0.0))
    dsm = Dsm.from_array(np.zeros((12, 12)), x0=600000.0, y0=5300000.0)
    ref = simulate(dsm, sun, ctx=ctx)
    res = simulate(dsm, sun, ctx=ctx, sun_bin=2.0)
    bins = bin_sun_directions(sun.directions()[sun.up], 2.0, sun.hours[sun.up])
    assert ref["renders"] == int(sun.up.sum()) == 160
    assert res["renders"] == len(bins) < ref["renders"] / 4  # measured 32 bins of 160 steps
    assert bins.max_deviation > 0.5  # the views really are off the steps' own directions
    for var in ("sun_hours", "direct_irradiation"):
        np.testing.assert_allclose(res[var], ref[var], rtol=1e-9, atol=0)
    assert res["sun_hours"][5, 5] == pytest.approx(160.0)


@pytest.fixture(scope="module")
def trees_project(tmp_path_factory):
    """A 40 x 40 m scene at 48 N: a 12 m block, four box trees; June at 1 h steps, direct + transmission."""
    d = tmp_path_factory.mktemp("bins")
    h = np.full((40, 40), 500.0)
    h[8:14, 6:30] = 512.0
    dsm_file(d / "dsm.tif", h)
    objs = []
    for k, (x, y) in enumerate([(8, 20), (16, 24), (24, 20), (30, 30)]):
        (d / f"t{k}.obj").write_text(box_obj_text(X0 + x, X0 + x + 4, Y0 - y - 4, Y0 - y, 503.0, 508.0))
        objs.append(f"t{k}.obj")
    return write_config(d / "run.yaml", {
        "name": "bins", "dsm": "dsm.tif", "period": JUNE, "effects": ["direct", "transmission"],
        "configurations": [{"name": "bare"}, {"name": "trees", "obj": objs}],
        "render": {"pixel_size": 0.5}, "output": {"dir": "out", "maps": False}})


@pytest.fixture(scope="module")
def trees_runs(trees_project):
    return {"unbinned": _run(trees_project), "binned": _run(trees_project, sun_bin=1)}


def test_binning_a_month_changes_sun_hours_a_little(trees_runs, trees_project):
    """sun_bin: 1 over 30 days: about 6x fewer renders, per-cell sun hours within 1 % on average.

    Measured here: the mean absolute difference is 0.13 % (bare) and 0.31 % (trees) of the mean sun
    hours, the bias 0.01 %; direct irradiation 0.11 % and 0.33 %. The views are at most 0.45 deg off
    their steps, which moves a 12 m block's shadow edge by up to about 10 cm per step: only cells on
    a shadow edge change. The bounds leave a 3x margin.
    """
    (s0, ref, _), (s1, binned, _) = trees_runs["unbinned"], trees_runs["binned"]
    scene = prepare(load_config(trees_project))
    sun = scene.sun
    bins = bin_sun_directions(sun.directions(scene.site.grid_north_offset)[sun.up], 1.0, sun.hours[sun.up])
    assert s0.sun_up == 480 and len(bins) == 76  # 6.3x fewer sun views
    geometries = 2  # the DSM alone (bare, and the canopy's opaque parts: no trunks), the DSM with the trees
    assert s0.renders == geometries * 480 and s1.renders == geometries * len(bins)
    assert s1.sun_bins == (1.0, 480, 76, pytest.approx(bins.max_deviation))
    assert bins.max_deviation <= 1.0
    for name in ("bare", "trees"):
        for var in ("sun_hours", "direct_irradiation"):
            a, b = ref[name][var].values, binned[name][var].values
            ok = np.isfinite(a)
            mean = a[ok].mean()
            assert np.abs(b - a)[ok].mean() < 0.01 * mean, f"{name}.{var}"
            assert abs((b - a)[ok].mean()) < 0.002 * mean, f"{name}.{var}: biased"
        assert np.any(binned[name]["sun_hours"].values != ref[name]["sun_hours"].values)  # it did bin
    t0, t1 = ref["trees"]["transmitted_irradiation"].values, binned["trees"]["transmitted_irradiation"].values
    assert np.nansum(t1) == pytest.approx(np.nansum(t0), rel=0.01)  # the leaf-on weights per step
    attrs = binned["trees"].attrs
    assert attrs["sun_bin_deg"] == 1.0 and attrs["sun_bin_directions"] == 76
    assert attrs["input_hash"] != ref["trees"].attrs["input_hash"]  # other values: another hash


@pytest.mark.parametrize("order, share", [("time-major", False), ("time-major", True)])
def test_every_order_bins_the_same(trees_runs, trees_project, order, share):
    _, binned, _ = trees_runs["binned"]
    summary, other, _ = _run(trees_project, sun_bin=1, order=order, share_static=share)
    assert summary.renders == 2 * 76
    for name, ds in other.items():
        for var in ("sun_hours", "direct_irradiation", "transmitted_irradiation"):
            np.testing.assert_array_equal(ds[var].values, binned[name][var].values, err_msg=f"{name}.{var}")


def test_plan_prints_and_estimates_the_binned_renders(trees_project):
    data = yaml.safe_load(trees_project.read_text())
    data["render"]["sun_bin"] = 1
    path = write_config(trees_project.parent / "plan.yaml", data)
    plan = make_plan(prepare(load_config(path)))
    assert plan.n_sun_renders == 2 * 76 and len(plan.render_directions()) == 2 * 76
    res = CliRunner().invoke(cli, ["plan", str(path)])
    assert res.exit_code == 0, res.output
    assert (f"sun steps: 720, rendered 76 (480 steps binned into 76 directions of <= {plan.bins.max_deviation:.2f} "
            "deg, render.sun_bin: 1 deg; 240 night steps and 0 without beam are not rendered)") in res.output
    assert "renders: 152 (152 sun + 0 sky)" in res.output
    assert "estimated time:" in res.output and "for 152 renders" in res.output


def test_binned_frame_allocates_nothing_per_step():
    """A bin of many steps adds each step into preallocated arrays: nothing that scales with the scene."""
    import tracemalloc
    from types import SimpleNamespace

    from uhi_sim.effects.direct import BEAM
    from uhi_sim.passes import _Sums
    from uhi_sim.plan import Geometry, direct_plan
    from uhi_sim.scene.mesh import dsm_to_mesh, empty_mesh
    from uhi_sim.scene.treeset import TreeSet

    terrain = dsm_to_mesh(Dsm.from_array(np.zeros((160, 160))))
    n = terrain.n_faces
    sun = solar_path("2026-06-01T00:00Z", "2026-07-01T00:00Z", "1h", SiteInfo(48.0, 11.0, 0.0))
    plan = direct_plan(sun, 0.0, None, n, sun_bin=4.0)
    big = int(np.argmax(np.diff(plan.bins.starts)))
    assert np.diff(plan.bins.starts)[big] >= 10
    sums = _Sums(SimpleNamespace(terrain=terrain), plan,
                 Geometry("g", "g", TreeSet(empty_mesh()), sun=True, beam_weights={BEAM: np.ones(len(sun))}))
    counts = SimpleNamespace(visible=np.full(n + 1, 3, np.uint32), total=np.full(n + 1, 4, np.uint32),
                             probe=np.zeros(n + 1, np.uint8))
    sums.add("sun", big, counts, plan.sun_views[big])  # warm-up
    tracemalloc.start()
    try:
        base = tracemalloc.get_traced_memory()[0]
        sums.add("sun", big, counts, plan.sun_views[big])
        peak = tracemalloc.get_traced_memory()[1] - base
    finally:
        tracemalloc.stop()
    assert peak < 8 * n, f"{peak} bytes for {n} faces"
    steps = plan.rendered[plan.bins.members(big)]
    assert sums.beam.sun_hours[0] == pytest.approx(2 * 0.75 * len(steps))  # twice, lit 3/4, 1 h per step
