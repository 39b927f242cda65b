"""The library entry point: one configuration over arrays (a DSM and a sun path), no files.

``simulate(dsm, sun, trees)`` returns per-cell and per-face sun hours and direct irradiation; it is
what the validation against analytic shadows and the accuracy benchmark call.
"""

from __future__ import annotations

import numpy as np

from uhi_sim.effects.direct import BEAM
from uhi_sim.exposure import FaceAccumulator, cell_values
from uhi_sim.passes import run_geometry
from uhi_sim.plan import Geometry, direct_plan
from uhi_sim.prepare import Scene
from uhi_sim.render.engine import RenderSettings, SunViewEngine
from uhi_sim.scene.dsm import Dsm
from uhi_sim.scene.mesh import TriangleMesh, dsm_to_mesh, empty_mesh
from uhi_sim.scene.treeset import TreeSet
from uhi_sim.sun import SiteInfo, SunPath


def simulate(dsm: Dsm, sun: SunPath, trees: TriangleMesh | None = None, pixel_size: float = 0.5,
             wall_angle: float = 75.0, grid_north_offset: float = 0.0, ctx=None,
             max_tile: int = 4096, refine: int = 4, refine_below: float = 1.0,
             sun_bin: float = 0.0) -> dict[str, np.ndarray]:
    """Library entry point: one configuration over arrays, no files.

    Parameters
    ----------
    dsm : Dsm
    sun : SunPath
        e.g. :func:`uhi_sim.sun.design_path` or :func:`uhi_sim.sun.solar_path`.
    trees : TriangleMesh, optional
        The configuration's trees (scene coordinates).
    pixel_size : float
        [m] sun-view pixel size.
    refine, refine_below
        The finer view for small faces (config keys ``render.refine``, ``render.refine_below``).
    sun_bin : float
        [deg] group the sun steps into sky bins of this size and render each bin once (config key
        ``render.sun_bin``, :func:`uhi_sim.sun.bin_sun_directions`); 0: one render per step.
    ctx : moderngl.Context, optional
        Reuse a context (tests); else one is created and released.

    Returns
    -------
    dict
        ``sun_hours``, ``direct_irradiation``: (rows, cols) float64 [h], [Wh m-2];
        ``face_sun_hours``, ``face_direct_irradiation``: (n_faces,) float64 (DSM faces, then trees);
        ``mesh``: the DSM's TriangleMesh; ``renders``: sun views rendered (int).
    """
    trees = TreeSet(trees if trees is not None else empty_mesh())
    terrain = dsm_to_mesh(dsm, wall_angle)
    cx, cy = dsm.centre
    origin = np.array([cx, cy, float(np.nanmean(dsm.heights))])
    site = SiteInfo(0.0, 0.0, 0.0, grid_north_offset)
    scene = Scene(None, dsm, terrain, site, sun, {"_": trees}, origin, {}, {})
    settings = RenderSettings(pixel_size, max_tile, refine=refine, refine_below=refine_below)
    with SunViewEngine(terrain, origin, settings, ctx=ctx) as gl:
        gl.load(trees)
        acc = compute_configuration(gl, scene, trees, sun_bin=sun_bin)
        renders = gl.times.frames
    return {"sun_hours": cell_values(terrain, acc.sun_hours, dsm.shape),
            "direct_irradiation": cell_values(terrain, acc.direct, dsm.shape),
            "face_sun_hours": acc.sun_hours, "face_direct_irradiation": acc.direct, "mesh": terrain,
            "renders": renders}


def compute_configuration(gl: SunViewEngine, scene: Scene, trees: TreeSet, progress=None,
                          sun_bin: float = 0.0) -> FaceAccumulator:
    """Effect ``direct`` only (trees opaque, every step with the sun up) for the trees now loaded in
    ``gl``, every view fitted to the box of the DSM and ``trees``; ``sun_bin`` [deg]: render one view
    per sun-direction bin of this size (0: one per step).

    Returns
    -------
    FaceAccumulator
        Per-face sums over all faces (DSM faces first, then this configuration's trees).
    """
    plan = direct_plan(scene.sun, scene.site.grid_north_offset, gl.geometry_box(trees), scene.terrain.n_faces,
                       sun_bin)
    g = Geometry("current", "current", trees, sun=True, beam_weights={BEAM: np.ones(len(scene.sun))})
    res = run_geometry(gl, scene, plan, g, progress)
    return FaceAccumulator(res.beam.sun_hours, res.beam.direct[BEAM])
