"""``render.strategy: persistent``: persistently mapped tree buffers (real EGL context).

The ring's regions hold what was written (read back through a GPU copy), configurations alternate
between the two regions and give the orphaned buffers' counts bit for bit in either region, and a
configuration larger than the rings re-allocates them (counted). The whole pipeline with
``persistent`` is in ``tests/test_strategies.py`` (same NetCDF as every other strategy).
"""

from __future__ import annotations

import numpy as np
import pytest

from uhi_sim.render.engine import RenderSettings, SunViewEngine
from uhi_sim.render.persistent import PersistentRing
from uhi_sim.scene.dsm import Dsm
from uhi_sim.scene.instances import TreeInstances, read_tree_model
from uhi_sim.scene.mesh import dsm_to_mesh, empty_mesh
from uhi_sim.scene.treeset import TreeSet

MODEL = "data/trees/kenney/tree.obj"
SUN = np.array([0.45, -0.55, 0.70]) / np.linalg.norm([0.45, -0.55, 0.70])


def _scene(n: int = 60):
    h = np.full((n, n), 10.0)
    h[20:35, 25:40] = 24.0
    dsm = Dsm(h, 1000.0, 2000.0 + n, 1.0)
    terrain = dsm_to_mesh(dsm)
    origin = np.array([*dsm.centre, 15.0])
    model = read_tree_model(MODEL)

    def trees(k: int, row: int = 0) -> TreeSet:  # k trees along row ``row``, merged (orphan / persistent path)
        xy = np.column_stack([1008.0 + 6.0 * np.arange(k), np.full(k, 2008.0 + 9.0 * row)])
        inst = TreeInstances(model, np.column_stack([xy, np.full(k, 10.0)]), np.full(k, 3.5), np.arange(k) * 50.0)
        return TreeSet(empty_mesh(), inst, origin)

    return terrain, origin, trees


def _gpu_bytes(ctx, buf, offset: int, size: int) -> bytes:
    tmp = ctx.buffer(reserve=size)
    try:
        ctx.copy_buffer(tmp, buf, size=size, read_offset=offset)
        return tmp.read()
    finally:
        tmp.release()


def test_ring_regions_hold_what_was_written(ctx):
    ring = PersistentRing(ctx, 4096)
    try:
        rng = np.random.default_rng(1)
        data = [rng.integers(0, 256, 4096, dtype=np.uint8) for _ in range(3)]
        for i, d in enumerate(data):
            k = i % 2
            if i:
                ring.retire(1 - k)
            ring.claim(k)[:] = d
            ctx.finish()
            assert _gpu_bytes(ctx, ring.buffer, k * 4096, 4096) == d.tobytes()
        # region 1 still holds the second write after region 0 was rewritten
        assert _gpu_bytes(ctx, ring.buffer, 4096, 4096) == data[1].tobytes()
        assert ring.waits == 0  # every frame had finished: no fence had to be waited for
    finally:
        ring.release()


#: [m] the view box of every render here (local frame)
BOX = (np.array([-40.0, -40.0, -20.0]), np.array([40.0, 40.0, 30.0]))


def _counts(gl):
    c = gl.render(SUN, BOX)
    return [a.copy() for a in (c.visible, c.total, c.probe)]


def test_both_regions_and_a_reallocation_give_the_orphaned_counts(ctx):
    terrain, origin, trees = _scene()
    settings = RenderSettings(0.5)
    with (SunViewEngine(terrain, origin, settings, "orphan", ctx=ctx) as orphan,
          SunViewEngine(terrain, origin, settings, "persistent", ctx=ctx) as mapped):  # no capacity: grows
        # 2 trees (region 0), 2 elsewhere (region 1), 5 (larger: the rings re-allocate), 2 (region 1 of the
        # new rings); every load's trees stand in another row, so a region read in place of another differs
        for i, k in enumerate((2, 2, 5, 2)):
            ts = trees(k, row=i)
            orphan.load(ts)
            mapped.load(ts)
            want, got = _counts(orphan), _counts(mapped)
            for a, b in zip(got, want):
                np.testing.assert_array_equal(a, b, err_msg=f"load {i} ({k} trees)")
            assert got[1][1 + terrain.n_faces:].sum() > 0  # the trees were drawn
        assert mapped.stats.reallocations == 1 and mapped.stats.orphans == 0
        assert mapped.store.buffers.trees._persistent.capacity[1] == trees(5).n_faces
        assert mapped.store.buffer_bytes > orphan.store.buffer_bytes  # two regions of c_max


def test_persistent_without_egl_is_one_clear_error(monkeypatch):
    """The entry points come from eglGetProcAddress: another backend is refused by name."""
    from uhi_sim.errors import GLUnavailableError
    from uhi_sim.render import persistent

    monkeypatch.setattr(persistent, "_GL", None)
    monkeypatch.setenv("UHI_SIM_GL_BACKEND", "x11")
    with pytest.raises(GLUnavailableError, match=r"render\.strategy: persistent needs the EGL backend.*'x11'"):
        persistent.gl_functions()
    monkeypatch.delenv("UHI_SIM_GL_BACKEND")
    assert "glNamedBufferStorage" in persistent.gl_functions()  # EGL: every entry point found


def test_released_ring_deletes_its_gl_buffer(ctx):
    """moderngl does not delete a buffer it did not create: the ring deletes its own GL name."""
    import ctypes

    egl = ctypes.CDLL("libEGL.so.1")
    egl.eglGetProcAddress.restype = ctypes.c_void_p
    egl.eglGetProcAddress.argtypes = [ctypes.c_char_p]
    is_buffer = ctypes.CFUNCTYPE(ctypes.c_ubyte, ctypes.c_uint)(egl.eglGetProcAddress(b"glIsBuffer"))
    ring = PersistentRing(ctx, 1 << 16)
    name = ring.name
    assert is_buffer(name)
    ring.release()
    assert not is_buffer(name)


def test_a_one_face_configuration_in_either_region_gives_the_orphaned_counts(ctx):
    """Regions of one face (12 B of indices) sit exactly where the draws look for them."""
    from uhi_sim.scene.obj import mesh_from_triangles

    terrain, origin, _ = _scene()
    settings = RenderSettings(0.5)
    with (SunViewEngine(terrain, origin, settings, "orphan", ctx=ctx) as orphan,
          SunViewEngine(terrain, origin, settings, "persistent", (3, 1), ctx=ctx) as mapped):
        for i, x in enumerate((1010.0, 1030.0)):  # region 0, then region 1
            tri = np.array([[[x, 2010.0, 20.0], [x + 4.0, 2010.0, 20.0], [x, 2014.0, 20.0]]])
            ts = TreeSet(mesh_from_triangles(tri))
            orphan.load(ts)
            mapped.load(ts)
            want, got = _counts(orphan), _counts(mapped)
            for a, b in zip(got, want):
                np.testing.assert_array_equal(a, b, err_msg=f"region {i}")
            assert got[1][-1] > 0  # the triangle was drawn
        assert mapped.stats.reallocations == 0
