"""The time estimate of a plan (``uhi-sim plan``): a few real renders of the DSM alone, fitted per
pixel, and, where the plan draws trees, a pilot of the run's own loop at a few sun views."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from uhi_sim.passes import execute, run_geometry
from uhi_sim.plan import TERRAIN, Geometry, Plan, subdata_capacity
from uhi_sim.prepare import Scene
from uhi_sim.render.engine import RenderSettings, SunViewEngine
from uhi_sim.render.projection import image_size
from uhi_sim.render.store import strategy_class
from uhi_sim.scene.mesh import empty_mesh
from uhi_sim.scene.treeset import TreeSet
from uhi_sim.thermal import balance, exchange, raytrace


@dataclass(frozen=True)
class Calibration:
    """Measured cost of the renders: ``seconds = fixed + per_pixel * pixels`` per render of the DSM
    alone (accumulation included), corrected, where the plan draws trees, by a pilot: the run's own
    loop over every geometry at a few sun views.

    Attributes
    ----------
    fixed, per_pixel : float
        [s], [s per pixel] the DSM-only fit.
    upload : float
        [s] estimated upload of the largest tree geometry (used without a pilot).
    renderer : str
    samples : int
        Sun views timed for the DSM-only fit.
    pilot_s : float or None
        [s] the pilot (``render.order``, ``render.strategy``, ``render.share_static``: every geometry
        drawn and summed, uploaded too where the run uploads per render) without the uploads the run
        makes once; None without tree faces.
    pilot_views : int
        Sun views the pilot rendered (the fewest pixels, the median and the 90th percentile).
    pilot_factor : float
        ``pilot_s`` over the DSM-only fit's prediction for the pilot's renders.
    pilot_upload_s : float
        [s] the uploads the run makes once (configuration-major, or the shared static scene).
    """

    fixed: float
    per_pixel: float
    upload: float
    renderer: str
    samples: int
    pilot_s: float | None = None
    pilot_views: int = 0
    pilot_factor: float = 1.0
    pilot_upload_s: float = 0.0
    #: [s] the thermal effects per configuration: view factors, march (:func:`thermal_pilot`); 0 without
    thermal_vf_s: float = 0.0
    thermal_march_s: float = 0.0
    thermal_sample: int = 0

    def estimate(self, plan: Plan, pixel_size: float) -> float:
        """[s] estimated render time of the whole plan, uploads included: the DSM-only fit over every
        render, times the pilot's factor where there was a pilot."""
        px = render_pixels(plan, pixel_size)
        model = float(len(px) * self.fixed + self.per_pixel * px.sum())
        if self.pilot_s is None:
            return model + self.upload * plan.n_uploads
        return self.pilot_factor * model + self.pilot_upload_s


def view_pixels(bounds, directions: np.ndarray, pixel_size: float) -> np.ndarray:
    """(n,) float64: pixels of the fitted view toward each direction (before tiling)."""
    lo, hi = bounds
    return np.array([np.prod(image_size(lo, hi, d, pixel_size)) for d in directions], dtype=np.float64)


def render_pixels(plan: Plan, pixel_size: float) -> np.ndarray:
    """(n_renders,) float64: pixels of each planned render (the fitted sun view, before tiling)."""
    return view_pixels(plan.bounds, plan.render_directions(), pixel_size)


def _directions_plan(plan: Plan, directions: np.ndarray, geometries) -> Plan:
    """A plan that renders ``directions`` (n, 3) for each of ``geometries``, through the sky pass
    (which takes any direction), with ``plan``'s steps and view box."""
    geoms = {g.key: Geometry(g.key, g.label, g.trees, sky=True, users=list(g.users))
             for g in geometries}
    return Plan(plan.effects, plan.steps, np.asarray(directions), np.zeros((len(directions), 3)), geoms, {},
                plan.bounds, plan.n_static, 0.0, plan.sun_directions)


def calibrate(scene: Scene, plan: Plan, samples: int = 3) -> Calibration | None:
    """Time a few real renders of the DSM alone (the planned directions with the fewest, median and
    most pixels) and fit the cost per render; then, where the plan draws trees, run the run's own loop
    over every geometry at a few sun views (:class:`Calibration`). One
    :class:`~uhi_sim.render.engine.SunViewEngine` (the run's strategy) for both. None when the plan
    renders nothing."""
    dirs = plan.render_directions()
    if not dirs:
        return None
    cfg = scene.config.render
    px = render_pixels(plan, cfg.pixel_size)
    order = np.argsort(px)
    pick = sorted({int(order[0]), int(order[len(order) // 2]), int(order[-1])})[:samples]
    probe = _directions_plan(plan, np.array([dirs[i] for i in pick]),
                             [Geometry(TERRAIN, TERRAIN, TreeSet(empty_mesh()))])
    # the pilot: the run's loop over every geometry, at the sun views with the fewest pixels, the median
    # and the 90th percentile (the largest, a grazing sun's, costs far more and extrapolates)
    geoms = [g for g in plan.geometries.values() if plan.renders(g)]
    sun_px = view_pixels(plan.bounds, plan.sun_views, cfg.pixel_size)
    views: list[int] = []
    if len(sun_px) and any(g.trees.n_faces for g in geoms):
        by = np.argsort(sun_px)
        views = sorted({int(by[0]), int(by[len(by) // 2]), int(by[int(0.9 * (len(by) - 1))])})
    capacity = None
    if views and strategy_class(cfg.strategy).needs_capacity:
        capacity = subdata_capacity(scene.config, scene, [c.name for c in scene.config.configurations])
    settings = RenderSettings.from_render(cfg, all_faces=scene.config.output.faces, walls=scene.heat is not None)
    with SunViewEngine(scene.terrain, scene.origin, settings, cfg.strategy, capacity) as gl:
        upload = gl.static_upload_s
        run_geometry(gl, scene, probe, probe.geometries[TERRAIN])  # warm-up (shader compile)
        timings: list[float] = []
        run_geometry(gl, scene, probe, probe.geometries[TERRAIN], timings=timings)
        pilot = _pilot(gl, scene, _directions_plan(plan, plan.sun_views[views], geoms)) if views else None
        thermal = thermal_pilot(gl, scene) if scene.heat is not None else None
        name = gl.describe()
    x, y = px[pick], np.array(timings)
    if len(pick) > 1 and np.ptp(x) > 0:
        b, a = np.polyfit(x, y, 1)
        if b < 0:
            a, b = float(y.mean()), 0.0
    else:
        a, b = float(y.mean()), 0.0
    tree_faces = max((g.trees.n_faces for g in plan.geometries.values()), default=0)
    per_upload = upload * tree_faces / max(scene.terrain.n_faces, 1)
    a = max(float(a), 0.0)
    heat = {}
    if thermal is not None:
        heat = dict(zip(("thermal_vf_s", "thermal_march_s", "thermal_sample"), thermal))
    if pilot is None:
        return Calibration(a, float(b), per_upload, name, len(pick), **heat)
    pilot_s, upload_s = pilot
    model = len(geoms) * float(np.sum(a + b * sun_px[views]))
    return Calibration(a, float(b), per_upload, name, len(pick), pilot_s, len(views),
                       pilot_s / max(model, 1e-12), upload_s, **heat)


#: a march step is about two balance solves (the predictor and the corrector share one elimination)
#: plus the exchange's matrix products (a quarter of a step): ``python -m benchmarks.thermal``'s
#: profile, docs/performance.md
MARCH_STEP_PER_BALANCE = 2.0


def thermal_pilot(gl: SunViewEngine, scene: Scene, sample: int = 2000) -> tuple[float, float, int]:
    """([s] view factors, [s] march) per configuration of the thermal effects, from ``sample`` balance
    faces: their rays traced now against the DSM (crowns add little), and a balance step of them timed."""
    h = scene.heat
    idx = np.unique(np.linspace(0, len(h.faces) - 1, min(sample, len(h.faces))).astype(np.int64))
    faces = h.faces[idx]
    hf = raytrace.HeightField.from_dsm(scene.dsm, None)
    n_dirs = scene.config.sky.directions
    with gl.ray_tracer(hf) as tracer:
        exchange.build_face_operator(tracer, scene.terrain, hf, n_dirs, faces[:16])  # warm-up: the shader compiles
        t0 = time.perf_counter()
        exchange.build_face_operator(tracer, scene.terrain, hf, n_dirs, faces)
        vf = (time.perf_counter() - t0) / len(faces)
    surfaces = balance.surfaces(h.materials, h.material_index[idx])
    state = balance.initial_state(surfaces, 15.0)
    t0 = time.perf_counter()
    for _ in range(3):
        balance.step(state, surfaces, np.full(len(idx), 300.0), np.full(len(idx), 350.0), 15.0, 2.0, 3600.0)
    step = (time.perf_counter() - t0) / 3 / len(idx)
    n = len(h.faces)
    return vf * n, step * n * len(h.forcing) * MARCH_STEP_PER_BALANCE, len(idx)


def _pilot(gl: SunViewEngine, scene: Scene, pilot: Plan) -> tuple[float, float]:
    """Run the run's loop (``render.order``, ``render.share_static``) over ``pilot`` through ``gl``
    (counts summed and dropped), after a warm-up draw of its first tree geometry. Returns ([s] its
    time without the uploads the run makes once, [s] those uploads)."""
    cfg = scene.config.render
    first = next(g for g in pilot.geometries.values() if g.trees.n_faces)
    warm = _directions_plan(pilot, pilot.sky_directions[:1], [first])
    # warm-up: the tree shaders' first draw compiles them
    execute(warm, gl, scene, lambda *_: None, order=cfg.order, share_static=cfg.share_static)
    gl.reset_times()
    t0 = time.perf_counter()
    execute(pilot, gl, scene, lambda *_: None, order=cfg.order, share_static=cfg.share_static)
    total = time.perf_counter() - t0
    once = cfg.order == "configuration-major" or cfg.share_static
    upload = gl.times.upload if once else 0.0
    return max(total - upload, 0.0), upload
