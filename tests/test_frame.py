"""The per-sun-position frame: GPU counts, tiling, culling, and no per-frame allocation (real EGL context)."""

from __future__ import annotations

import tracemalloc
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uhi_sim.passes import FrameSums
from uhi_sim.render.context import gl_context
from uhi_sim.render.engine import RenderSettings, SunViewEngine
from uhi_sim.render.sunview import SunViewRenderer
from uhi_sim.scene.dsm import Dsm
from uhi_sim.scene.instances import TreeInstances, read_tree_model
from uhi_sim.scene.mesh import TOP, dsm_to_mesh, empty_mesh
from uhi_sim.scene.treeset import TreeSet

MODEL = "data/trees/kenney/tree.obj"
SUN = np.array([0.45, -0.55, 0.70]) / np.linalg.norm([0.45, -0.55, 0.70])


def block_scene(n: int = 160):
    """An n x n m DSM at 1 m with two blocks and five Kenney trees."""
    h = np.full((n, n), 10.0)
    h[20:50, 30:70] = 30.0
    h[90:120, 80:110] = 22.0
    dsm = Dsm(h, 1000.0, 2000.0 + n, 1.0)
    terrain = dsm_to_mesh(dsm)
    origin = np.array([*dsm.centre, 15.0])
    model = read_tree_model(MODEL)
    xy = np.array([[1020.0, 2020.0], [1040.0, 2030.0], [1060.0, 2025.0], [1120.0, 2100.0], [1130.0, 2060.0]])
    inst = TreeInstances(model, np.column_stack([xy, np.full(5, 10.0)]), np.full(5, 4.0), np.arange(5) * 70.0)
    return terrain, origin, TreeSet(empty_mesh(), inst, origin)


@pytest.fixture()
def ctx():
    with gl_context() as c:
        yield c
        assert c.error == "GL_NO_ERROR"


def _engine(ctx, terrain, origin, pixel_size=0.5, strategy="instanced", capacity=None, **settings):
    """An engine on the test's context (borrowed, not released)."""
    return SunViewEngine(terrain, origin, RenderSettings(pixel_size, **settings), strategy, capacity, ctx=ctx)


def _padded(box, lo=(0.0, 0.0, 0.0), hi=(0.0, 0.0, 20.0)):
    """``box`` grown by ``lo`` below and ``hi`` above [m]."""
    return box[0] - np.asarray(lo), box[1] + np.asarray(hi)


def test_gpu_visible_counts_equal_bincount_of_the_index_map(ctx):
    terrain, origin, trees = block_scene(60)
    with _engine(ctx, terrain, origin) as gl:
        renderer, store = gl.renderer, gl.store
        gl.load(trees)
        # no probes, duplicates left out: the probe and duplicate rules change ``visible`` after the count
        counts = gl.render(SUN, gl.geometry_box(trees), probes=False)
        assert not counts.view.tiled
        tile = counts.view.tiles[0]
        w, h = renderer._target.size
        ids = np.frombuffer(renderer._target.color.read(), np.uint32).reshape(h, w)[: tile.height, : tile.width]
        expect = np.bincount(ids.ravel(), minlength=store.n_ids)[: store.n_ids]
        keep = np.ones(store.n_ids, bool)
        keep[0] = False
        keep[store.faces.duplicates[0] + 1] = False
        np.testing.assert_array_equal(counts.visible[keep], expect[keep])
        assert counts.visible[1 + terrain.n_faces:].sum() > 0  # the trees are in the map


def test_tiled_view_counts_equal_one_tile():
    terrain, origin, trees = block_scene(60)
    out = []
    for max_tile in (4096, 64):
        # a context of its own, as in a run
        with SunViewEngine(terrain, origin, RenderSettings(0.5, max_tile), "instanced") as gl:
            gl.load(trees)
            c = gl.render(SUN, gl.geometry_box(trees))
            out.append((c.view.tiled, c.visible.copy(), c.total.copy(), c.probe.copy()))
            assert gl.ctx.error == "GL_NO_ERROR"
    assert not out[0][0] and out[1][0]
    # tiles cut the same pixel grid; only pixel centres within float32 rounding of an edge may change face
    for a, b in zip(out[0][1:], out[1][1:]):
        assert np.count_nonzero(a != b) <= 0.005 * len(a)
        assert abs(int(a.sum()) - int(b.sum())) <= 0.001 * a.sum() + 2


def test_unshaded_ground_is_exactly_lit(ctx):
    """A flat open DSM: every top face reads exactly 1 (back-face culling of the DSM changes nothing)."""
    dsm = Dsm(np.full((40, 40), 5.0), 0.0, 40.0, 1.0)
    terrain = dsm_to_mesh(dsm)
    origin = np.array([20.0, 20.0, 5.0])
    with _engine(ctx, terrain, origin, strategy="orphan") as gl:
        gl.load(TreeSet(empty_mesh()))
        sums = FrameSums(SimpleNamespace(terrain=terrain), empty_mesh())
        sums.add(gl.render(SUN, gl.geometry_box()), SUN, 1000.0, 1.0)
        top = terrain.kind == TOP
        np.testing.assert_array_equal(sums.beam.sun_hours[top], 1.0)


def test_no_per_frame_allocation(ctx):
    """After the first frame, a frame (render + per-face sums) allocates nothing that scales with the scene."""
    terrain, origin, trees = block_scene(160)
    with _engine(ctx, terrain, origin) as gl:
        gl.load(trees)
        box = gl.geometry_box(trees)
        sums = FrameSums(SimpleNamespace(terrain=terrain), trees.mesh)
        n = len(sums.normals)
        assert n > 50000
        sums.add(gl.render(SUN, box), SUN, 900.0, 1.0)  # warm-up: targets, counters, shaders
        tracemalloc.start()
        try:
            base = tracemalloc.get_traced_memory()[0]
            for k in range(3):
                s = SUN + np.array([0.02 * k, 0.0, 0.0])
                s /= np.linalg.norm(s)
                sums.add(gl.render(s, box), s, 900.0, 1.0)
            peak = tracemalloc.get_traced_memory()[1] - base
        finally:
            tracemalloc.stop()
        # bytes: below one float64 array of the faces (8 n); what remains are numpy's fixed-size ufunc
        # cast buffers (8192 elements), whatever the scene's size
        assert peak < 8 * n


@pytest.mark.parametrize("headers", [None, 3])
def test_shared_static_equals_one_render_per_configuration_tiled(ctx, monkeypatch, headers):
    """render_shared (DSM once, configurations over copies) == render of each configuration, over 36 tiles.

    The DSM's probe list is made once per tile and shared by the configurations; with ``headers`` 3
    the per-dispatch probe headers run out (and are reset) every few dispatches, in the middle of
    the tiles, and the shared list's own header must survive that."""
    from uhi_sim.render import sunview

    if headers is not None:
        monkeypatch.setattr(sunview, "STATIC_HEADER", headers)

    terrain, origin, trees = block_scene(60)
    inst = trees.instances
    other = TreeSet(empty_mesh(), TreeInstances(inst.model, inst.xyz[:2] + [5.0, -8.0, 0.0], inst.scale[:2],
                                                inst.rotation[:2]), origin)
    with _engine(ctx, terrain, origin, max_tile=64) as gl, gl.resident([trees, other]) as resident:
        box = _padded(gl.geometry_box())
        shared = [(c.visible.copy(), c.total.copy(), c.probe.copy()) for c in gl.render_shared(resident, SUN, box)]
        assert gl.renderer.view_for(box, SUN).tiled
        streamed = {}  # one configuration at a time through shared CPU arrays: the same counts
        assert gl.render_shared(resident, SUN, box, on_frame=lambda i, c: streamed.__setitem__(
            i, (c.visible.copy(), c.total.copy(), c.probe.copy()))) is None
        for i, got in enumerate(shared):
            for a, b in zip(got, streamed[i]):
                np.testing.assert_array_equal(a, b)
        n_dsm = 1 + terrain.n_faces
        for got in shared:  # DSM faces are probed (their list is the shared one) and some are shaded
            lit, probed = got[0][:n_dsm], got[2][:n_dsm]
            assert probed.sum() > 20 and (lit < got[1][:n_dsm]).sum() > 100
        for ts, got in zip((trees, other), shared):
            gl.load(ts)
            c = gl.render(SUN, box)
            for a, b in zip(got, (c.visible, c.total, c.probe)):
                np.testing.assert_array_equal(a, b)
        # without refinement a frame needs only the duplicate rows of a configuration's face table
        assert all(tb.faces is not None and not tb.faces.built for tb in resident)


def test_shared_static_depth_is_bit_identical_after_a_larger_view(ctx):
    """The DSM's depth reaches each configuration exactly: after a low sun (a larger view, so the
    targets are larger than the next tile) a high sun's shared frame leaves the same depth buffer,
    bit for bit, as ``render`` does. A scissored depth blit rounds 24-bit depths through float on
    llvmpipe (a fifth of them one step off), which flipped probes that tie with the DSM."""
    terrain, origin, trees = block_scene(60)
    low = np.array([0.0, -np.cos(np.radians(12.0)), np.sin(np.radians(12.0))])
    with _engine(ctx, terrain, origin, 0.25) as gl, gl.resident([trees]) as resident:
        renderer = gl.renderer
        box = _padded(gl.geometry_box())
        big, small = (renderer.view_for(box, s).tiles[0] for s in (low, SUN))
        assert small.width * small.height < big.width * big.height
        gl.render_shared(resident, low, box)  # sizes the targets for the larger view
        gl.render_shared(resident, SUN, box)

        def depth():  # the tile's region of the renderer's target (what the probes read)
            w, h = renderer._target.size
            d = np.frombuffer(renderer._target.depth.read(), dtype=np.float32).reshape(h, w)
            return d[:small.height, :small.width].copy()

        shared = depth()
        gl.load(trees)
        gl.render(SUN, box)
        own = depth()
        assert (shared < 1.0).sum() > 10000  # the scene covers the view
        np.testing.assert_array_equal(shared, own)


def test_lazy_face_table_equals_its_parts_joined(ctx):
    """A joined face table builds its geometry on first access, equal to the parts' own, in order."""
    from uhi_sim.render.buffers import FaceTable

    terrain, origin, trees = block_scene(30)
    with _engine(ctx, terrain, origin) as gl:
        table = gl.store.faces_with(trees)
        assert not table.built and table.duplicates.shape[0] == 2
        static, own = FaceTable.of(terrain, origin), FaceTable.of_trees(trees, origin, terrain.n_faces)
        for k in ("centroids", "normals", "area", "edges", "kind"):
            np.testing.assert_array_equal(getattr(table, k), np.concatenate([getattr(static, k), getattr(own, k)]))
        assert table.built
        np.testing.assert_array_equal(table.duplicates, np.concatenate([static.duplicates, own.duplicates], axis=1))
        assert (table.duplicates[0] >= terrain.n_faces).any()  # the model's repeated faces, in every instance


@settings(max_examples=30, deadline=None)
@given(st.lists(st.integers(0, 40), min_size=1, max_size=4), st.integers(0, 2**31 - 1))
def test_face_normals_in_parts_equal_the_joined_array(sizes, seed):
    """FaceNormals.dot / take / component over parts == the same on the concatenated (n, 3) array."""
    from uhi_sim.exposure import FaceNormals

    rng = np.random.default_rng(seed)
    parts = [rng.normal(size=(k, 3)) for k in sizes]
    joined = np.concatenate(parts)
    fn = FaceNormals(parts)
    assert len(fn) == len(joined)
    v = rng.normal(size=3)
    out = np.full(len(joined), np.nan)
    np.testing.assert_allclose(fn.dot(v, out), joined @ v, rtol=1e-15, atol=1e-15)
    rows = np.flatnonzero(rng.uniform(size=len(joined)) < 0.4)
    np.testing.assert_array_equal(fn.take(rows), joined[rows])
    np.testing.assert_array_equal(fn.component(2), joined[:, 2])


def test_refining_top_faces_never_joins_the_trees_table(ctx):
    """With only TOP faces refined (a run without output.faces) the refinement reads the DSM's own
    table: the joined table is never built, and the faces chosen are the TOP faces that refining every
    kind chooses."""
    terrain, origin, trees = block_scene(60)
    every = SunViewRenderer(ctx, 1.0, refine=4)
    with _engine(ctx, terrain, origin, 1.0, refine=4, refine_kinds=(TOP,)) as gl:
        renderer, store = gl.renderer, gl.store
        gl.load(trees)
        counts = gl.render(SUN, gl.geometry_box(trees))
        assert counts.refined is not None and counts.refined.size > 0
        assert not store.faces.built and store.static_faces.built
        top_only, _ = renderer._refine_plan(store.faces, counts.view, SUN, store.n_ids)
        assert not store.faces.built
        all_kinds, _ = every._refine_plan(store.faces, counts.view, SUN, store.n_ids)
        kind = np.concatenate([terrain.kind, np.full(trees.n_faces, 255)])
        np.testing.assert_array_equal(top_only, all_kinds[kind[all_kinds - 1] == TOP])
        assert all_kinds.size > top_only.size  # walls and tree faces are small too
    every.release()


def test_finer_view_counts_only_refined_faces_and_gives_their_unmasked_counts(ctx, monkeypatch):
    """In the finer view the draw and the count skip every face that is not refined (the mask in
    sunview*.frag and count.comp); the refined faces' counts, and so the whole frame, are those of a
    finer view that counts every face, and the faces left out really are not counted there."""
    terrain, origin, trees = block_scene(60)
    with _engine(ctx, terrain, origin, 1.0, refine=4) as gl:
        renderer, store = gl.renderer, gl.store
        gl.load(trees)
        box = gl.geometry_box(trees)
        masked = gl.render(SUN, box)
        refined = masked.refined
        assert refined.size > 0
        want = [a.copy() for a in (masked.visible, masked.total, masked.probe)]
        fine_total = renderer._fine_counters.read(store.n_ids)[1].copy()
        others = np.setdiff1d(np.arange(1, store.n_ids), refined)
        assert fine_total[refined].sum() > 0 and fine_total[others].sum() == 0

        orig = SunViewRenderer._set_wanted

        def draw_and_count_all(self, ids, n_ids=0):  # the mask kept for the probes only, as before it
            orig(self, ids, n_ids)
            for name in ("sunview", "sunview_instanced", "count"):
                self.programs[name]["u_use_wanted"].value = 0

        monkeypatch.setattr(SunViewRenderer, "_set_wanted", draw_and_count_all)
        unmasked = gl.render(SUN, box)
        np.testing.assert_array_equal(unmasked.refined, refined)
        assert renderer._fine_counters.read(store.n_ids)[1][others].sum() > 0  # the others counted now
        for got, exp in zip((unmasked.visible, unmasked.total, unmasked.probe), want):
            np.testing.assert_array_equal(got, exp)


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 2**31 - 1), st.sampled_from([0.0, 50.0, 500.0, 2000.0, 5000.0, 1e9]),
       st.sampled_from([64, 128, 512]))
def test_merged_refine_blocks_never_overlap_and_cover_every_block(seed, pass_px, max_tile):
    """_merge_blocks: rectangles inside max_tile, pairwise disjoint, covering every block's rectangle;
    with free draws (pass_px 0) only merges that add no pixel; with costly draws one rectangle per
    max_tile block."""
    from uhi_sim.render.tiling import merge_blocks as _merge_blocks

    rng = np.random.default_rng(seed)
    block, n = 32, 12
    rects = {}
    for bx, by in zip(*np.nonzero(rng.uniform(size=(n, n)) < 0.4)):
        x0, x1 = np.sort(rng.integers(0, block + 1, 2))
        y0, y1 = np.sort(rng.integers(0, block + 1, 2))
        if x1 > x0 and y1 > y0:
            rects[(int(bx), int(by))] = [int(bx * block + x0), int(by * block + y0), int(bx * block + x1),
                                         int(by * block + y1)]
    merged = _merge_blocks(rects, block, max_tile, pass_px)
    size = n * block
    cover = np.zeros((size, size), np.int64)
    for x0, y0, x1, y1 in merged:
        assert x1 - x0 <= max_tile and y1 - y0 <= max_tile
        assert x0 // max_tile == (x1 - 1) // max_tile and y0 // max_tile == (y1 - 1) // max_tile
        cover[x0:x1, y0:y1] += 1
    assert cover.max() <= 1  # disjoint
    for x0, y0, x1, y1 in rects.values():
        assert cover[x0:x1, y0:y1].all()  # every block's pixels drawn
    if pass_px == 0.0:
        assert cover.sum() == sum((r[2] - r[0]) * (r[3] - r[1]) for r in rects.values())
    if pass_px == 1e9:
        assert len(merged) == len({(bx * block // max_tile, by * block // max_tile) for bx, by in rects})


def test_a_block_group_kept_apart_is_never_covered_by_a_larger_merge():
    """Blocks 0-1 x 0-1 stay apart (two pixels at opposite corners: merging would add 4094 pixels for
    one draw of 3000); the three 64 px groups beside them would merge into a box over them, so they
    must stay apart too."""
    from uhi_sim.render.tiling import merge_blocks as _merge_blocks

    block = 32
    rects = {(0, 0): [0, 0, 1, 1], (1, 1): [63, 63, 64, 64]}
    for bx in range(4):
        for by in range(4):
            if bx >= 2 or by >= 2:
                rects[(bx, by)] = [bx * block, by * block, (bx + 1) * block, (by + 1) * block]
    merged = _merge_blocks(rects, block, 128, 3000.0)
    cover = np.zeros((128, 128), np.int64)
    for x0, y0, x1, y1 in merged:
        cover[x0:x1, y0:y1] += 1
    assert cover.max() == 1
    assert sorted(merged) == sorted([[0, 0, 1, 1], [63, 63, 64, 64], [64, 0, 128, 64], [0, 64, 64, 128],
                                     [64, 64, 128, 128]])


@settings(max_examples=150, deadline=None)
@given(st.integers(0, 2**31 - 1), st.sampled_from([8, 32, 100]), st.sampled_from([3.0, 0.1]))
def test_block_rects_equal_a_loop_over_the_blocks(seed, block, span):
    """_block_rects (vectorised) == for each block, the boxes touching it, their bounding box clipped.

    ``span`` 3: boxes up to three blocks wide, some over several blocks; 0.1: small boxes, often all
    inside one block each (the path that splits nothing)."""
    from uhi_sim.render.tiling import block_rects as _block_rects

    rng = np.random.default_rng(seed)
    n, size = int(rng.integers(1, 200)), 400
    x0 = rng.integers(0, size, n)
    y0 = rng.integers(0, size, n)
    w = max(2, int(span * block))
    x1 = np.minimum(x0 + rng.integers(0, w, n), size)  # some empty
    y1 = np.minimum(y0 + rng.integers(0, w, n), size)
    if span < 1 and seed % 2:  # boxes moved inside their blocks: no box crosses a block edge
        x0, y0 = np.minimum(x0, (x0 // block + 1) * block - w), np.minimum(y0, (y0 // block + 1) * block - w)
        x1, y1 = np.minimum(x1, (x0 // block + 1) * block), np.minimum(y1, (y0 // block + 1) * block)
    nbx = -(-size // block)
    got = _block_rects(x0, y0, x1, y1, block, nbx)
    ok = (x1 > x0) & (y1 > y0)
    want = {}
    for bx in range(nbx):
        for by in range(nbx):
            ax0, ay0, ax1, ay1 = bx * block, by * block, (bx + 1) * block, (by + 1) * block
            m = ok & (x0 < ax1) & (x1 > ax0) & (y0 < ay1) & (y1 > ay0)
            if m.any():
                want[(bx, by)] = [max(int(x0[m].min()), ax0), max(int(y0[m].min()), ay0),
                                  min(int(x1[m].max()), ax1), min(int(y1[m].max()), ay1)]
    assert got == want


def test_geometry_box_of_instanced_trees_without_their_merged_mesh(ctx, monkeypatch):
    """A view fitted to the geometry alone takes the box of the DSM and the configuration, found chunk
    by chunk, equal to the merged mesh's, which is never built for it; the box is the caller's, found
    once: a render does not look for it again."""
    from uhi_sim.scene.treeset import TreeSet

    terrain, origin, trees = block_scene(60)
    with _engine(ctx, terrain, origin, 1.0) as gl:
        gl.load(trees)
        box = gl.geometry_box(trees)
        monkeypatch.setattr(TreeSet, "vertex_bounds", lambda *_: pytest.fail("a render looked for a box"))
        gl.render(SUN, box)
        assert "mesh" not in trees.__dict__  # the TreeSet's merged mesh (a cached property) was not built
        lo, hi = box
        v = np.concatenate([terrain.vertices, TreeSet(trees.merged, trees.instances, origin).mesh.vertices])
        np.testing.assert_array_equal(lo, v.min(axis=0) - origin)
        np.testing.assert_array_equal(hi, v.max(axis=0) - origin)


def test_lit_fraction_known_values():
    from uhi_sim.exposure import lit_fraction

    visible = np.array([1, 3, 0, 0, 0, 2, 5], np.uint32)
    total = np.array([4, 3, 0, 0, 6, 2, 5], np.uint32)
    probe = np.array([0.9, 0.1, 3 / 7, 1.5, 0.7, 0.2, 0.3], np.float32)
    cos = np.array([0.5, 0.1, 0.2, 0.9, 0.3, 0.0, -0.4])
    got = lit_fraction(visible, total, probe, cos)
    # fragments: visible / total; none: the probe's fraction, at most 1; n.s <= 0: nothing
    np.testing.assert_array_equal(got, [0.25, 1.0, float(np.float32(3 / 7)), 1.0, 0.0, 0.0, 0.0])


@settings(max_examples=30, deadline=None, derandomize=True, database=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(1, 5000))
def test_lit_fraction_equals_its_formula_bit_for_bit(seed, n):
    """The in-place lit_fraction (preallocated out, mask) gives the bits of its formula written out
    with boolean indexing (uint32 counts, float32 probes, cosines of both signs and zeros)."""
    from uhi_sim.exposure import lit_fraction

    rng = np.random.default_rng(seed)
    total = rng.integers(0, 40, n).astype(np.uint32)
    visible = (total * rng.random(n)).astype(np.uint32)
    probe = (rng.integers(0, 9, n) / 7).astype(np.float32)
    cos = rng.normal(size=n)
    cos[rng.random(n) < 0.1] = 0.0
    want = np.empty(n)
    has = total > 0
    want[has] = visible[has] / total[has]
    want[~has] = np.minimum(probe[~has].astype(np.float64), 1.0)
    want[cos <= 0] = 0.0
    got = lit_fraction(visible, total, probe, cos, out=np.full(n, np.nan), mask=np.ones(n + 3, bool))
    assert np.array_equal(got.view(np.uint64), want.view(np.uint64))


def _open_trees(trees: TreeSet) -> TreeSet:
    """``trees`` merged, every third face dropped: an open mesh, drawn two-sided (no back-face culling)."""
    from uhi_sim.scene.mesh import TriangleMesh

    m = trees.mesh
    keep = np.arange(m.n_faces) % 3 != 0
    open_mesh = TriangleMesh(m.vertices, m.faces[keep], m.kind[keep], m.cell[keep], m.material[keep],
                             list(m.material_names))
    assert not open_mesh.closed_outward
    return TreeSet(open_mesh, None, trees.origin)


@pytest.mark.parametrize("strategy", ["instanced", "orphan", "subdata", "persistent"])
def test_trees_that_only_occlude_leave_the_dsm_counts_unchanged(ctx, strategy):
    """count_trees False (a run that writes cell values only): the DSM's three counts are the ones a
    renderer counting every face gives, to the bit, with refinement of top faces and 36 tiles, for
    closed instanced trees (culled) and an open merged mesh (two-sided), through render and
    render_shared; the counts stop at the DSM's ids and no tree id reaches the index map."""
    from uhi_sim.render.store import STRATEGIES

    terrain, origin, closed = block_scene(60)
    configurations = [closed, _open_trees(closed)]
    capacity = ((max(c.n_vertices for c in configurations) * 2, max(c.n_faces for c in configurations))
                if STRATEGIES[strategy].needs_capacity else None)
    # one renderer (a store's draws are bound to its programs), switched between the two
    engine = _engine(ctx, terrain, origin, 0.5, strategy, capacity, max_tile=64, refine=4, refine_below=4.0,
                     refine_kinds=(TOP,))
    n = 1 + terrain.n_faces
    resident = []
    with engine as gl:
        renderer, store = gl.renderer, gl.store
        box = _padded(gl.geometry_box(), (5.0, 5.0, 5.0), (5.0, 5.0, 20.0))

        def render(count_trees: bool):
            renderer.count_trees = count_trees
            return gl.render(SUN, box)

        assert renderer.view_for(box, SUN).tiled
        for ts in configurations:
            gl.load(ts)
            assert any(d.cull for d in store.dynamic_draws) == (ts is closed)
            ref = render(True)
            assert len(ref.total) == store.n_ids
            ref = [a[:n].copy() for a in (ref.visible, ref.total, ref.probe)]
            got = render(False)
            assert len(got.total) == n and got.refined.size > 0
            for a, b in zip((got.visible, got.total, got.probe), ref):
                np.testing.assert_array_equal(a, b)
            assert (ref[0] < ref[1]).sum() > 100  # the trees and blocks do shade DSM faces
            assert renderer.last_index_map(got.view.tiles[-1]).max() < n
            if strategy == "instanced":
                resident.append((ts, ref))
        if resident:
            renderer.count_trees = False
            with gl.resident([ts for ts, _ in resident]) as buffers:
                shared = gl.render_shared(buffers, SUN, box)
                for c, (_, ref) in zip(shared, resident):
                    assert len(c.total) == n
                    for a, b in zip((c.visible, c.total, c.probe), ref):
                        np.testing.assert_array_equal(a, b)
                assert all(tb.faces is None for tb in buffers)  # no tree face table is built for them


@pytest.fixture(scope="module")
def occluder_scene():
    """The block scene in one engine (both counting modes) and its view box, shared by the examples below."""
    terrain, origin, trees = block_scene(60)
    with SunViewEngine(terrain, origin, RenderSettings(0.5, 96, refine=4, refine_kinds=(TOP,)), "instanced") as gl:
        gl.load(trees)
        yield gl, _padded(gl.geometry_box(trees), (5.0, 5.0, 5.0), (5.0, 5.0, 20.0)), 1 + terrain.n_faces


@settings(max_examples=12, deadline=None, derandomize=True, database=None)
@given(azimuth=st.floats(0.0, 360.0), elevation=st.floats(2.0, 89.0))
def test_dsm_counts_do_not_depend_on_counting_the_trees_at_any_sun(occluder_scene, azimuth, elevation):
    """From grazing (2 deg: long, tiled views) to near-zenith suns, the DSM's counts with the trees only
    occluding are those of a renderer counting every face, to the bit."""
    gl, box, n = occluder_scene
    a, e = np.radians(azimuth), np.radians(elevation)
    sun = np.array([np.sin(a) * np.cos(e), np.cos(a) * np.cos(e), np.sin(e)])
    gl.renderer.count_trees = True
    ref = gl.render(sun, box)
    ref = [x[:n].copy() for x in (ref.visible, ref.total, ref.probe)]
    gl.renderer.count_trees = False
    got = gl.render(sun, box)
    for x, y in zip((got.visible, got.total, got.probe), ref):
        np.testing.assert_array_equal(x, y)
