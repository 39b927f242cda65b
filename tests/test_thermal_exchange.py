"""First-surface rays over the height field and the view operators built on them (real EGL compute shader).

Closed forms: an infinitely long street canyon (Hottel's crossed strings; Johnson & Watson 1984 for
the floor's sky view), a point's view of a wall from the canyon floor, an open plane.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from conftest import REAL_DATA
from scene_helpers import box, trees

from uhi_sim.render.engine import RenderSettings, SunViewEngine
from uhi_sim.scene.dsm import Dsm, read_dsm
from uhi_sim.scene.mesh import TOP, WALL, dsm_to_mesh
from uhi_sim.thermal import raytrace as rt
from uhi_sim.thermal.exchange import (
    build_face_operator,
    build_sensor_operators,
    direction_weights,
    irradiance,
    sphere_directions,
    sun_visibility,
)
from uhi_sim.validation.sky_closed_forms import canyon_floor, canyon_floor_mean

X0, Y0 = 500000.0, 6400000.0  # far from the origin: the tracer recentres before float32
SIGMA = 5.670374419e-8  # [W m-2 K-4] Stefan-Boltzmann (CODATA 2018)


def _blocky(rng, rows=24, cols=32, block=4, nodata=True):
    """Flat 4 x 4-cell blocks 0-15 m high in 5 m steps (every step a wall), a few nodata blocks."""
    h = np.kron(rng.integers(0, 4, (rows // block, cols // block)), np.ones((block, block))) * 5.0
    if nodata:
        h[np.kron(rng.random((rows // block, cols // block)) < 0.08, np.ones((block, block), bool))] = np.nan
    return Dsm.from_array(h, x0=X0, y0=Y0)


def _random_rays(rng, dsm, n):
    rows, cols = dsm.shape
    o = np.column_stack([rng.uniform(X0 - 5, X0 + cols + 5, n), rng.uniform(Y0 - rows - 5, Y0 + 5, n),
                         rng.uniform(0.2, 20.0, n)])
    d = rng.normal(size=(n, 3))
    return o, d / np.linalg.norm(d, axis=1, keepdims=True)


def test_shader_equals_the_numpy_reference(ctx):
    """Random rays (inside and outside the grid, inside columns too) over a random blocky DSM with
    canopy columns and nodata: the compute shader (float32, recentred) gives the reference's hits."""
    rng = np.random.default_rng(20)
    dsm = _blocky(rng)
    h0 = np.nan_to_num(dsm.heights)
    crown = rng.random(dsm.shape) < 0.1
    canopy = (np.where(crown, h0 + 2.0, np.nan), np.where(crown, h0 + 6.0, np.nan))
    hf = rt.HeightField.from_dsm(dsm, canopy)
    o, d = _random_rays(rng, dsm, 30000)
    ceil = rng.choice([rt.SKIP_START, rt.WHOLE_START, 3.0], size=len(o))
    with rt.RayTracer(ctx, hf, batch_rays=7000) as tracer:  # several batches
        for canopy_on in (True, False):
            ref = rt.trace_reference(hf, o, d, ceil, canopy_on)
            gpu = tracer.trace(o, d, ceil, canopy_on)
            same = (ref.kind == gpu.kind) & (ref.cell == gpu.cell) & (ref.side == gpu.side)
            assert (~same).sum() <= 10  # rays grazing an edge or a corner within float32 rounding
            hit = same & ((ref.kind == rt.DSM) | (ref.kind == rt.CANOPY))
            err = np.abs(gpu.t[hit] - ref.t[hit])  # [m] float32 of recentred coordinates; grazing rays amplify it
            assert np.quantile(err, 0.999) < 1e-4 and err.max() < 0.01
            assert set(np.unique(ref.kind)) == {rt.SKY, rt.DSM, rt.OUTSIDE} | ({rt.CANOPY} if canopy_on else set())
            assert set(np.unique(ref.side[ref.kind == rt.DSM])) == {rt.TOP, rt.WEST, rt.EAST, rt.NORTH, rt.SOUTH}
        # the product of origins and directions, culled to the pairs each normal faces
        dirs, moments = sphere_directions(16)
        normals = d[:300]
        culled = normals @ moments.T <= 0
        for a, b, hits in tracer.trace_product(o[:300], dirs, ceil[:300], normals, moments):
            ref = rt.trace_reference(hf, np.repeat(o[a:b], len(dirs), axis=0), np.tile(dirs, (b - a, 1)),
                                     np.repeat(ceil[a:b], len(dirs)))
            assert (hits.kind[culled[a:b].ravel()] == rt.NONE).all()
            traced = ~culled[a:b].ravel()
            assert (hits.kind[traced] != ref.kind[traced]).sum() <= 1
            assert (hits.cell[traced] != ref.cell[traced]).sum() <= 1


def test_known_hits():
    """Hand-checked rays over one 10 m block (cells 2..3 x 2..3 of a 6 x 6 grid)."""
    h = np.zeros((6, 6))
    h[2:4, 2:4] = 10.0
    hf = rt.HeightField.from_dsm(Dsm.from_array(h, x0=X0, y0=Y0))
    o = np.array([[X0 + 2.5, Y0 - 2.5, 20.0],    # straight down onto the roof
                  [X0 + 0.5, Y0 - 2.5, 4.0],     # east into the block's west side
                  [X0 + 0.5, Y0 - 0.5, 1.0],     # up: the sky
                  [X0 + 5.5, Y0 - 5.5, 1.0],     # down at 45 deg toward the south-east: leaves the grid
                  [X0 + 2.5, Y0 - 2.5, 10.0]])   # from its own roof (a TOP face's ray), straight up
    s = math.sqrt(0.5)
    d = np.array([[0, 0, -1.0], [1.0, 0, 0], [0, 0, 1.0], [s * s, -s * s, -s], [0, 0, 1.0]])
    hits = rt.trace_reference(hf, o, d, [rt.WHOLE_START] * 4 + [rt.SKIP_START])  # the last: a TOP face's
    assert hits.kind.tolist() == [rt.DSM, rt.DSM, rt.SKY, rt.OUTSIDE, rt.SKY]
    assert hits.side[:2].tolist() == [rt.TOP, rt.WEST]
    assert hits.cell[:2].tolist() == [2 * 6 + 2, 2 * 6 + 2]
    np.testing.assert_allclose(hits.t[:2], [10.0, 1.5])


def test_the_face_found_contains_the_hit_point(ctx):
    """On flat blocks the columns are the mesh exactly: each DSM hit's face (TOP, on the right side of
    the cell's diagonal, or WALL at the hit height) contains the hit point; skirts face nodata."""
    rng = np.random.default_rng(3)
    dsm = _blocky(rng)
    mesh, hf = dsm_to_mesh(dsm), rt.HeightField.from_dsm(dsm)
    o, d = _random_rays(rng, dsm, 30000)
    cell = hf.cell_of(o[:, :2])
    inside = (cell >= 0) & (o[:, 2] <= np.nan_to_num(hf.heights, nan=-np.inf).ravel()[np.maximum(cell, 0)])
    o, d = o[~inside], d[~inside]  # origins in the air
    with rt.RayTracer(ctx, hf) as tracer:
        hits = tracer.trace(o, d)
    face = rt.DsmFaceLookup(mesh, hf).faces(hits, o, d)
    dsm_hit = hits.kind == rt.DSM
    assert (face[~dsm_hit] == -1).all() and (face[dsm_hit] != -1).all()
    on = np.flatnonzero(face >= 0)
    p = o[on] + hits.t[on, None] * d[on]
    tri = mesh.vertices[mesh.faces[face[on]]]
    nrm = mesh.normals[face[on]]
    assert np.abs(np.einsum("ij,ij->i", p - tri[:, 0], nrm)).max() < 1e-3  # in the face's plane
    # inside the triangle: every edge's inward side
    for a, b in ((0, 1), (1, 2), (2, 0)):
        inward = np.einsum("ij,ij->i", np.cross(tri[:, b] - tri[:, a], p - tri[:, a]), nrm)
        assert inward.min() > -1e-3
    assert set(mesh.kind[face[on]]) == {TOP, WALL}
    assert (face == rt.SKIRT_HIT).sum() > 0


def test_canopy_columns_from_tree_faces():
    """A box crown rasterises to its own bottom and top over the cells it covers, nothing elsewhere;
    a CDSM gives SOLWEIG's trunk zone."""
    dsm = Dsm.from_array(np.zeros((10, 10)), x0=X0, y0=Y0)
    crown = trees(box(X0 + 3.01, X0 + 5.99, Y0 - 6.99, Y0 - 4.01, 3.0, 8.0))
    lo, hi = rt.canopy_columns_from_mesh(crown, dsm)
    want = np.zeros((10, 10), bool)
    want[4:7, 3:6] = True
    assert (np.isfinite(lo) == want).all()
    np.testing.assert_allclose(lo[want], 3.0)
    np.testing.assert_allclose(hi[want], 8.0)
    lo2, hi2 = rt.canopy_columns_from_height(dsm, np.where(want, 8.0, 0.0))
    np.testing.assert_allclose(lo2[want], 2.0)
    np.testing.assert_allclose(hi2[want], 8.0)
    m_lo, m_hi = rt.merge_canopy((lo, hi), (lo2, hi2))
    np.testing.assert_allclose(m_lo[want], 2.0)
    assert np.isnan(m_lo[~want]).all()


def test_the_sphere_quadrature():
    """The mirrored sky quadrature: an open horizontal face weights the upper half alone, a wall both
    halves equally, and each receiver's weights sum to 1."""
    d, m = sphere_directions(145)
    assert d.shape == m.shape == (290, 3)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0)
    w = direction_weights(np.array([[0, 0, 1.0], [0, 0, -1.0], [1.0, 0, 0], [0, 0, 0]]), m)
    np.testing.assert_allclose(w.sum(axis=1), 1.0)
    np.testing.assert_allclose(w[0, 145:], 0.0)
    np.testing.assert_allclose(w[1, :145], 0.0)
    assert w[2, :145].sum() == pytest.approx(0.5)
    np.testing.assert_array_equal(w[3], w[0])  # a degenerate face faces up


# ------------------------------------------------------------------------------------------
# the street canyon: H = W = 10 m, 200 m long (north-south), roofs 15 m wide

H, W, ROOF, LENGTH = 10.0, 10, 15, 200


@pytest.fixture(scope="module")
def canyon(_session_ctx):
    h = np.zeros((LENGTH, 2 * ROOF + W))
    h[:, :ROOF] = H
    h[:, ROOF + W:] = H
    dsm = Dsm.from_array(h, x0=X0, y0=Y0)
    mesh, hf = dsm_to_mesh(dsm), rt.HeightField.from_dsm(dsm)
    with rt.RayTracer(_session_ctx, hf) as tracer:
        op = build_face_operator(tracer, mesh, hf, 145)
    c = mesh.centroids
    x = c[:, 0] - X0
    middle = np.abs(c[:, 1] - (Y0 - LENGTH / 2)) < LENGTH / 5  # far from the canyon's open ends
    return dict(dsm=dsm, mesh=mesh, hf=hf, op=op, x=x, middle=middle,
                floor=(mesh.kind == TOP) & (x > ROOF) & (x < ROOF + W),
                west_wall=(mesh.kind == WALL) & (mesh.normals[:, 0] > 0.5),   # faces east, x = 15
                east_wall=(mesh.kind == WALL) & (mesh.normals[:, 0] < -0.5),  # faces west, x = 25
                roofs=(mesh.kind == TOP) & ((x < ROOF) | (x > ROOF + W)))


def _rows(op, mask):
    """Row positions of the mesh faces in ``mask``."""
    return np.flatnonzero(mask[op.rows])


def test_canyon_rows_sum_to_one(canyon):
    op, mesh = canyon["op"], canyon["mesh"]
    assert op.n == ((mesh.kind == TOP) | (mesh.kind == WALL)).sum()
    np.testing.assert_allclose(op.row_sums(), 1.0, atol=1e-12)
    assert (op.faces.data > 0).all() and op.faces.shape == (op.n, mesh.n_faces)
    np.testing.assert_allclose(op.canopy, 0.0)
    roof = _rows(op, canyon["roofs"] & canyon["middle"])
    np.testing.assert_allclose(op.sky[roof], 1.0, atol=1e-12)  # nothing above a roof


def test_canyon_floor_sky_view(canyon):
    """Floor: mean SVF sqrt(1 + (H/W)^2) - H/W, the centre line 1 / sqrt(1 + (2H/W)^2), each strip the
    closed form at its centroids' distance from the wall, at the default 145 directions."""
    op, x = canyon["op"], canyon["x"]
    floor = canyon["floor"] & canyon["middle"]
    r = _rows(op, floor)
    assert op.sky[r].mean() == pytest.approx(canyon_floor_mean(H, W), rel=0.03)
    xr = x[op.rows[r]] - ROOF
    centre = np.abs(xr - W / 2) < 0.5
    # a point-sampled line: 145 directions of about 1/145 of the weight each, +-2 cells around the rim
    assert op.sky[r][centre].mean() == pytest.approx(1 / math.sqrt(1 + (2 * H / W) ** 2), rel=0.05)
    np.testing.assert_allclose(op.sky[r], canyon_floor(xr, H, W), atol=0.035)
    # the rest is the two walls
    walls = np.flatnonzero(canyon["west_wall"] | canyon["east_wall"])
    seen = np.asarray(op.faces[r][:, walls].sum(axis=1)).ravel()
    np.testing.assert_allclose(seen + op.sky[r], 1.0, atol=1e-12)


def test_canyon_wall_view_factors(canyon):
    """A wall (height H) to the opposite wall, to the floor (width W) and to the sky, by Hottel's crossed
    strings: sqrt(1 + (W/H)^2) - W/H and (1 + W/H - sqrt(1 + (W/H)^2)) / 2 each. The first-surface rule:
    the wall sees the inner face of the opposite wall, never the roof above it nor its own roof."""
    op, mesh = canyon["op"], canyon["mesh"]
    r = _rows(op, canyon["east_wall"] & canyon["middle"])
    assert len(r) >= 2 * 80
    f = op.faces[r]
    a = W / H
    to_wall = np.asarray(f[:, np.flatnonzero(canyon["west_wall"])].sum(axis=1)).ravel()
    to_floor = np.asarray(f[:, np.flatnonzero(canyon["floor"])].sum(axis=1)).ravel()
    assert to_wall.mean() == pytest.approx(math.sqrt(1 + a * a) - a, rel=0.04)
    assert to_floor.mean() == pytest.approx((1 + a - math.sqrt(1 + a * a)) / 2, rel=0.04)
    assert op.sky[r].mean() == pytest.approx((1 + a - math.sqrt(1 + a * a)) / 2, rel=0.04)
    assert f[:, np.flatnonzero(canyon["roofs"])].nnz == 0
    assert f[:, np.flatnonzero(canyon["east_wall"])].nnz == 0  # a plane wall never sees itself
    np.testing.assert_allclose(to_wall + to_floor + op.sky[r], 1.0, atol=1e-12)
    assert mesh.n_faces == op.faces.shape[1]


def test_canyon_walls_at_two_temperatures(canyon):
    """West wall at 40 degC, east wall at 10 degC, black, everything else cold: the floor's centre line
    receives the two walls' emission weighted by its view factors (each (1 - 1/sqrt(1 + (2H/W)^2)) / 2),
    and a strip 1.33 m from the west wall sees more of it, as the closed form (1 - x / sqrt(x^2 + H^2)) / 2."""
    op, x, mesh = canyon["op"], canyon["x"], canyon["mesh"]
    e_west, e_east = SIGMA * 313.15 ** 4, SIGMA * 283.15 ** 4
    j = np.zeros(mesh.n_faces)
    j[canyon["west_wall"]] = e_west
    j[canyon["east_wall"]] = e_east
    got = irradiance(op, j, sky=0.0)
    r = _rows(op, canyon["floor"] & canyon["middle"])
    xr = x[op.rows[r]] - ROOF
    centre = np.abs(xr - W / 2) < 0.5
    f_one = (1 - 1 / math.sqrt(1 + (2 * H / W) ** 2)) / 2
    assert got[r][centre].mean() == pytest.approx(f_one * (e_west + e_east), rel=0.04)
    near = np.abs(xr - 4 / 3) < 0.01
    f_west = np.asarray(op.faces[r[near]][:, np.flatnonzero(canyon["west_wall"])].sum(axis=1)).mean()
    f_east = np.asarray(op.faces[r[near]][:, np.flatnonzero(canyon["east_wall"])].sum(axis=1)).mean()
    xw = 4 / 3
    assert f_west == pytest.approx((1 - xw / math.hypot(xw, H)) / 2, abs=0.03)
    assert f_east == pytest.approx((1 - (W - xw) / math.hypot(W - xw, H)) / 2, abs=0.03)
    assert f_west > 2 * f_east
    assert got[r[near]].mean() == pytest.approx(f_west * e_west + f_east * e_east, rel=1e-9)
    # time series: one column per step
    both = irradiance(op, np.column_stack([j, 2 * j]), sky=np.array([0.0, 100.0]))
    np.testing.assert_allclose(both[:, 0], got)
    np.testing.assert_allclose(both[:, 1], 2 * got + 100.0 * op.sky)


# ------------------------------------------------------------------------------------------
# points: radiometers and the sun

def test_sensors_over_an_open_plane(ctx):
    """1.1 m above the middle of an open 60 m plane: the up sensor sees the sky alone, the down sensor
    the ground alone (every ray ends on a TOP face), and Ldown = the sky's irradiance."""
    dsm = Dsm.from_array(np.full((60, 60), 2.0), x0=X0, y0=Y0)
    mesh, hf = dsm_to_mesh(dsm), rt.HeightField.from_dsm(dsm)
    p = np.array([[X0 + 30.2, Y0 - 29.7, 3.1]])
    with rt.RayTracer(ctx, hf) as tracer:
        up, down = build_sensor_operators(tracer, mesh, hf, p, 145)
    assert up.sky[0] == pytest.approx(1.0, abs=1e-12) and up.faces.nnz == 0
    assert down.sky[0] == 0 and down.outside[0] == 0
    assert down.faces.sum() == pytest.approx(1.0, abs=1e-12)
    assert set(mesh.kind[down.faces.indices]) == {TOP}
    under = rt.DsmFaceLookup(mesh, hf).top_face_at(np.array([[X0 + 30.2, Y0 - 29.7], [X0 + 30.7, Y0 - 29.2],
                                                              [X0 - 1.0, Y0]]))
    assert under.tolist() == [2 * (29 * 60 + 30), 2 * (29 * 60 + 30) + 1, -1]  # SW half, NE half, off the grid
    assert down.faces[0, under[0]] > down.faces[0].max() / 2  # the ground right under it fills the most
    assert irradiance(up, np.zeros(mesh.n_faces), sky=320.0)[0] == pytest.approx(320.0)
    assert irradiance(down, np.full(mesh.n_faces, 400.0), sky=320.0)[0] == pytest.approx(400.0)


def test_sun_at_points(ctx):
    """A point under a 5 x 5-cell crown (2-8 m) sees the sun through it; one in the open sees it; one 1.5 m
    north of a 10 m building, with the sun in the south at 60 or 30 deg, does not; the sun below the horizon
    never."""
    h = np.zeros((40, 40))
    h[20:24, 10:30] = 10.0  # building, rows 20-23 (y from Y0-24 to Y0-20)
    dsm = Dsm.from_array(h, x0=X0, y0=Y0)
    crown = np.zeros((40, 40), bool)
    crown[5:10, 5:10] = True
    hf = rt.HeightField.from_dsm(dsm, (np.where(crown, 2.0, np.nan), np.where(crown, 8.0, np.nan)))
    pts = np.array([[X0 + 7.5, Y0 - 7.5, 1.1], [X0 + 35.5, Y0 - 5.5, 1.1], [X0 + 20.5, Y0 - 18.5, 1.1]])
    el = np.radians([60.0, 30.0, -5.0])
    sun = np.column_stack([np.zeros(3), -np.cos(el), np.sin(el)])  # azimuth 180: south
    with rt.RayTracer(ctx, hf) as tracer:
        vis = sun_visibility(tracer, pts, sun)
    assert vis.open.shape == (3, 3)
    np.testing.assert_array_equal(vis.open, [[1, 1, 0], [1, 1, 0], [0, 0, 0]])
    np.testing.assert_array_equal(vis.through_canopy, [[True, False, False], [True, False, False],
                                                       [False, False, False]])
    np.testing.assert_allclose(vis.fraction(0.1)[:, 0], [0.1, 0.1, 0.0])


def test_the_engine_lends_its_context(ctx):
    """gl.ray_tracer(hf) works in the engine's context and is released when the engine closes."""
    dsm = Dsm.from_array(np.zeros((4, 4)), x0=X0, y0=Y0)
    mesh, hf = dsm_to_mesh(dsm), rt.HeightField.from_dsm(dsm)
    with SunViewEngine(mesh, hf.origin, RenderSettings(1.0, 64), ctx=ctx) as gl:
        tracer = gl.ray_tracer(hf)
        hits = tracer.trace(np.array([[X0 + 1.5, Y0 - 1.5, 5.0]]), np.array([[0.0, 0.0, -1.0]]))
        assert hits.kind[0] == rt.DSM and hits.t[0] == pytest.approx(5.0)
        tracer.release()  # early, as a caller may; the engine's own release is then a no-op
        again = gl.ray_tracer(hf)
    assert tracer._released and again._released and again.hf is None


@pytest.mark.slow
@pytest.mark.realdata
def test_kronenhuset_face_operator(ctx):
    """The Kronenhuset DSM (223 x 234 at 1 m) at 145 directions: every row sums to 1; prints the time and
    the operator's bytes (docs/performance quotes them)."""
    path = REAL_DATA / "gothenburg-kronenhuset" / "DSM_KRbig.tif"
    if not path.is_file():
        pytest.skip("needs ../shared/real-data/gothenburg-kronenhuset")
    dsm = read_dsm(path)
    mesh, hf = dsm_to_mesh(dsm), rt.HeightField.from_dsm(dsm)
    with rt.RayTracer(ctx, hf) as tracer:
        t0 = time.perf_counter()
        op = build_face_operator(tracer, mesh, hf, 145)
        seconds = time.perf_counter() - t0
    np.testing.assert_allclose(op.row_sums(), 1.0, atol=1e-9)
    print(f"\nKronenhuset face operator: {op.n} rows, {seconds:.1f} s, {op.nbytes / 2**20:.1f} MiB, "
          f"nnz {op.faces.nnz}")
