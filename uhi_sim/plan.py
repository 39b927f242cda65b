"""The plan: which renders a run makes, derived from the config and the scene, before any GL work.

A run renders *geometries* (the DSM plus some tree faces). Each configuration needs

* its **whole scene** (DSM + all its tree faces, canopy opaque): the sun steps for ``direct``, the
  hemisphere directions for ``sky``;
* with ``transmission``, and only where it has canopy faces and some transmissivity is > 0, its
  **opaque parts** (DSM + trunks): the same renders again, from which the light that passes the
  canopy follows (:mod:`uhi_sim.effects.transmission`).

Geometries are keyed by their content, so a geometry is rendered once however many configurations
use it: configurations with identical trees share one, and every configuration without trees (and
the opaque parts of every canopy without trunks, e.g. a CDSM) shares the DSM-only geometry
``terrain``, rendered first. Only steps with the sun up (and, with a weather file, some beam) are
rendered; an effect not asked for adds no render and no variable. With ``render.sun_bin`` the sun steps
are grouped into sky bins (:func:`uhi_sim.sun.bin_sun_directions`) and each bin is rendered once, at
its steps' mean direction; every step still adds its own incidence cosine and weights.

Every render of a run uses one view box (the union of the terrain and every configuration's trees),
so a face is rasterised identically in every geometry it belongs to and removing faces can only
raise its lit fraction (exactly what the transmission difference needs).
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass, field

import numpy as np

from uhi_sim.config import Configuration
from uhi_sim.effects import EffectSet, resolve
from uhi_sim.effects import direct as direct_effect
from uhi_sim.effects import global_irradiation as global_effect
from uhi_sim.effects import sky as sky_effect
from uhi_sim.effects import transmission as transmission_effect
from uhi_sim.effects.direct import BEAM, BeamSteps, beam_steps
from uhi_sim.scene.mesh import TriangleMesh, empty_mesh
from uhi_sim.sun import SunBins, bin_sun_directions

#: key of the DSM-only geometry
TERRAIN = "terrain"


@dataclass
class Geometry:
    """One geometry to render and what to render with it.

    Attributes
    ----------
    key : str
        Content key (:data:`TERRAIN` for the DSM alone).
    label : str
        For people: ``terrain``, a configuration name, ``<name> (opaque parts)``.
    trees : TriangleMesh
        The tree faces drawn on top of the DSM (the dynamic buffers); empty for :data:`TERRAIN`.
    sun : bool
        Render the plan's sun steps.
    beam_weights : dict of str -> (n_steps,) float64
        Step weightings of the direct sums (:data:`~uhi_sim.effects.direct.BEAM` = 1; one per
        transmissivity series).
    sky : bool
        Render the plan's hemisphere directions.
    users : list of str
        Configurations whose results need it.
    source : TreeSet, optional
        What the store loads for it (a configuration's OBJ meshes + instanced trees, see
        ``render.strategy``); None: ``trees``.
    """

    key: str
    label: str
    trees: TriangleMesh
    sun: bool = False
    beam_weights: dict[str, np.ndarray] = field(default_factory=dict)
    sky: bool = False
    users: list[str] = field(default_factory=list)
    source: object = None

    @property
    def load(self):
        """What :meth:`~uhi_sim.render.engine.SunViewEngine.load` gets."""
        return self.source if self.source is not None else self.trees


@dataclass
class Recipe:
    """How one configuration's variables are assembled from geometry results.

    Attributes
    ----------
    name : str
    whole : str
        Key of its whole scene.
    opaque : str or None
        Key of its opaque parts (transmission with canopy and tau > 0), else None.
    opaque_index : (k,) int64 or None
        Faces of the opaque-parts geometry in the whole scene's face order.
    tau_key : str or None
        Beam weighting of its transmissivity series (when the beam passes canopy).
    tau_diffuse_wh : float
        [Wh m-2] ``sum_t tau[t] * DHI[t] * hours[t]`` (0 unless the sky passes canopy).
    new : bool
        It brings a geometry no earlier configuration of the plan needed (else it is computed from
        renders made for others).
    """

    name: str
    whole: str
    opaque: str | None = None
    opaque_index: np.ndarray | None = None
    tau_key: str | None = None
    tau_diffuse_wh: float = 0.0
    sky_through_canopy: bool = False
    new: bool = True

    @property
    def keys(self) -> list[str]:
        return [self.whole] + ([self.opaque] if self.opaque else [])


@dataclass
class Plan:
    """Every render of a run, in order, and how the results combine.

    Attributes
    ----------
    effects : EffectSet
    steps : BeamSteps
        Sun steps to render and their weights (none when ``direct`` is off).
    sky_directions, sky_moments : (n_dirs, 3) float64
        The sky quadrature (:func:`uhi_sim.effects.sky.hemisphere_directions`); (0, 3) without ``sky``.
    geometries : dict of str -> Geometry
        In render order (``terrain`` first).
    recipes : dict of str -> Recipe
        Per configuration, in the run's order.
    bounds : ((3,), (3,)) float64
        [m] the view box shared by every render (local frame).
    n_static : int
        DSM faces (the first faces of every geometry).
    diffuse_wh : float
        [Wh m-2] ``sum_t DHI[t] * hours[t]`` over all steps.
    sun_directions : (n_steps, 3) float64
        Toward the sun, grid frame.
    night_steps : int
        Steps with the sun down.
    bins : SunBins, optional
        The rendered steps (``steps.indices``, in that order) grouped into sun-direction bins
        (``render.sun_bin``); each bin is one sun render. Default: one bin per step, at its own
        direction.
    """

    effects: EffectSet
    steps: BeamSteps
    sky_directions: np.ndarray
    sky_moments: np.ndarray
    geometries: dict[str, Geometry]
    recipes: dict[str, Recipe]
    bounds: tuple[np.ndarray, np.ndarray]
    n_static: int
    diffuse_wh: float
    sun_directions: np.ndarray
    night_steps: int = 0
    bins: SunBins | None = None

    def __post_init__(self) -> None:
        #: (k,) int64: the rendered steps, in time order (``steps.indices``, computed once)
        self.rendered = self.steps.indices
        if self.bins is None:
            self.bins = bin_sun_directions(self.sun_directions[self.rendered], 0.0)
        if len(self.bins.index) != len(self.rendered):
            raise ValueError(f"bins: {len(self.bins.index)} steps binned, {len(self.rendered)} rendered")

    @property
    def sun_views(self) -> np.ndarray:
        """(n_bins, 3) float64: the direction of each sun render (grid frame), in render order."""
        return self.bins.directions

    # -- counts ------------------------------------------------------------------------------
    def renders(self, g: Geometry) -> int:
        """Renders of one geometry."""
        return (len(self.bins) if g.sun else 0) + (len(self.sky_directions) if g.sky else 0)

    @property
    def n_sun_renders(self) -> int:
        return sum(len(self.bins) for g in self.geometries.values() if g.sun)

    @property
    def n_sky_renders(self) -> int:
        return sum(len(self.sky_directions) for g in self.geometries.values() if g.sky)

    @property
    def n_renders(self) -> int:
        return self.n_sun_renders + self.n_sky_renders

    @property
    def n_uploads(self) -> int:
        """Tree geometries streamed into the dynamic buffers."""
        return sum(1 for g in self.geometries.values() if g.trees.n_faces and self.renders(g))

    def render_directions(self) -> list[np.ndarray]:
        """Every planned render's direction (grid frame), in render order."""
        out = []
        for g in self.geometries.values():
            if g.sun:
                out += list(self.sun_views)
            if g.sky:
                out += list(self.sky_directions)
        return out

    # -- results -----------------------------------------------------------------------------
    def assemble(self, name: str, results: dict) -> dict[str, np.ndarray]:
        """Per-face variables of configuration ``name`` from its geometries' results.

        Parameters
        ----------
        results : dict of str -> :class:`uhi_sim.passes.GeometryResult`
            At least the recipe's keys.

        Returns
        -------
        dict of variable name -> (n_faces,) float64, the plan's variables only, in their order.
        """
        r = self.recipes[name]
        whole = results[r.whole]
        opaque = results[r.opaque] if r.opaque else None
        out: dict[str, np.ndarray] = {}
        fx = self.effects
        if "direct" in fx:
            out.update(direct_effect.variables(whole.beam))
            if "transmission" in fx:
                if opaque is not None and r.tau_key is not None:
                    t = transmission_effect.through_canopy(whole.beam.direct[r.tau_key],
                                                           opaque.beam.direct[r.tau_key], r.opaque_index)
                else:
                    t = np.zeros_like(out["direct_irradiation"])
                out["transmitted_irradiation"] = t
                out["direct_irradiation"] = out["direct_irradiation"] + t
        if "sky" in fx:
            behind = None
            if opaque is not None and r.sky_through_canopy:
                behind = transmission_effect.through_canopy(whole.svf, opaque.svf, r.opaque_index)
            out.update(sky_effect.variables(whole.svf, self.diffuse_wh, behind, r.tau_diffuse_wh))
        if "global" in fx:
            out.update(global_effect.variables(out["direct_irradiation"], out["diffuse_irradiation"]))
        return {k: out[k] for k in fx.variables}

    # -- description -------------------------------------------------------------------------
    def lines(self, order: str = "configuration-major", share_static: bool = False) -> list[str]:
        """A human-readable description: effects, geometries in render order, counts; ``order`` and
        ``share_static`` (``render.order``, ``render.share_static``) say how the loop runs them."""
        fx = self.effects
        n_steps = len(self.steps.render)
        out = [f"effects: {', '.join(fx.ordered)}"
               + (f" (asked: {', '.join(fx.asked)})" if fx.asked != fx.ordered else ""),
               f"variables: {', '.join(fx.variables)}"]
        if "direct" in fx:
            k, b = len(self.rendered), self.bins
            skipped = (f"{self.night_steps} night steps and {n_steps - self.night_steps - k} without beam are not "
                       "rendered")
            if b.size > 0:
                out.append(f"sun steps: {n_steps}, rendered {len(b)} ({k} steps binned into {len(b)} directions of "
                           f"<= {b.max_deviation:.2f} deg, render.sun_bin: {b.size:g} deg; {skipped})")
            else:
                out.append(f"sun steps: {n_steps}, rendered {k} ({skipped})")
        else:
            out.append("sun steps: none rendered (effect 'direct' not asked)")
        if "sky" in fx:
            out.append(f"sky directions: {len(self.sky_directions)} (lowest elevation "
                       f"{np.degrees(np.arcsin(self.sky_directions[:, 2].min())):.1f} deg)")
        if order == "time-major":
            how = ("the DSM drawn once per sun view, each configuration over a copy of it (render.share_static)"
                   if share_static else "each sun view renders every geometry in turn")
            out.append(f"geometries (render.order: time-major, all uploaded first; {how}):")
        else:
            out.append("passes (render.order: configuration-major; one geometry upload each, then all its renders, "
                       "in this order):")
        for i, g in enumerate(self.geometries.values(), 1):
            what = []
            if g.sun:
                what.append(f"{len(self.bins)} sun")
            if g.sky:
                what.append(f"{len(self.sky_directions)} sky")
            faces = f"DSM + {g.trees.n_faces} tree faces" if g.trees.n_faces else "DSM only"
            out.append(f"  {i}. {g.label:<28s} {faces:<26s} renders: {' + '.join(what) or 'none'}"
                       f"  (for {', '.join(g.users)})")
        reused = [r.name for r in self.recipes.values() if not r.new]
        out.append(f"renders: {self.n_renders} ({self.n_sun_renders} sun + {self.n_sky_renders} sky), "
                   f"tree uploads: {self.n_uploads}"
                   + (f"; computed from others' renders: {', '.join(reused)}" if reused else ""))
        return out


def _key(*parts) -> str:
    return hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()[:16]


def make_plan(scene, configurations: list[Configuration] | None = None) -> Plan:
    """The plan for ``configurations`` (default: all of the scene's config) of a prepared scene.

    Parameters
    ----------
    scene : uhi_sim.pipeline.Scene
    configurations : list of Configuration, optional
        The ones to compute (e.g. those a resumed run still lacks).
    """
    config = scene.config
    fx = resolve(config)
    sun = scene.sun
    n = len(sun)
    if "direct" in fx:
        steps = beam_steps(sun, config)
    else:
        steps = BeamSteps(np.zeros(n, bool), np.zeros(n), np.zeros(n))
    if "sky" in fx:
        sky_dirs, sky_moments = sky_effect.hemisphere_directions(config.sky.directions)
    else:
        sky_dirs, sky_moments = np.zeros((0, 3)), np.zeros((0, 3))
    dhi_wh = sun.dhi * sun.hours
    n_static = scene.terrain.n_faces
    geometries: dict[str, Geometry] = {}

    def geometry(key: str, label: str, trees: TriangleMesh) -> tuple[Geometry, bool]:
        if key in geometries:
            return geometries[key], False
        g = Geometry(key, label if key != TERRAIN else TERRAIN, trees)
        geometries[key] = g
        return g, True

    recipes: dict[str, Recipe] = {}
    for c in configurations if configurations is not None else config.configurations:
        trees = scene.trees[c.name]
        key = TERRAIN if trees.n_faces == 0 else "g:" + scene.geometry_keys[c.name]
        whole, new = geometry(key, c.name, trees)
        if new and key != TERRAIN:
            whole.source = getattr(scene, "tree_sets", {}).get(c.name)
        whole.users.append(c.name)
        r = Recipe(c.name, key, new=new)
        if "direct" in fx:
            whole.sun = True
            whole.beam_weights[BEAM] = np.ones(n)
        whole.sky = whole.sky or "sky" in fx
        if "transmission" in fx and trees.n_faces:
            s = transmission_effect.settings_for(config, c)
            canopy = transmission_effect.canopy_faces(trees, s)
            tau = transmission_effect.transmissivity_series(s, sun.times, n)
            beam_through = "direct" in fx and bool((tau[steps.render] > 0).any())
            sky_through = "sky" in fx and bool((tau * dhi_wh > 0).any())
            if canopy.any() and (beam_through or sky_through):
                part, index = transmission_effect.opaque_part(trees, canopy)
                okey = TERRAIN if part.n_faces == 0 else "o:" + _key(key, sorted(m.lower() for m in s.trunk_materials))
                opaque, onew = geometry(okey, f"{c.name} (opaque parts)", part)
                opaque.users.append(c.name)
                r.new = r.new or onew
                r.opaque = okey
                r.opaque_index = transmission_effect.opaque_in_full(n_static, index)
                if beam_through:
                    r.tau_key = "tau:" + _key(s.leaf_on, s.leaf_off, s.first_leaf_day, s.last_leaf_day, s.evergreen)
                    whole.beam_weights[r.tau_key] = tau
                    opaque.beam_weights[r.tau_key] = tau
                    opaque.sun = True
                if sky_through:
                    opaque.sky = True
                    r.sky_through_canopy = True
                    r.tau_diffuse_wh = float((tau * dhi_wh).sum())
        recipes[c.name] = r
    if TERRAIN in geometries:  # the shared DSM-only geometry goes first
        geometries = {TERRAIN: geometries[TERRAIN], **{k: g for k, g in geometries.items() if k != TERRAIN}}
    from uhi_sim.pipeline import scene_box

    bounds = scene_box(scene.terrain, scene.trees, scene.origin)
    dirs = sun.directions(scene.site.grid_north_offset)
    return Plan(fx, steps, sky_dirs, sky_moments, geometries, recipes, bounds, n_static,
                float(dhi_wh.sum()) if "sky" in fx else 0.0, dirs, int((~sun.up).sum()),
                sun_bins(sun, dirs, steps, config.render.sun_bin))


def sun_bins(sun, directions: np.ndarray, steps: BeamSteps, size: float) -> SunBins:
    """The rendered steps of ``steps`` grouped into bins of ``size`` [deg] (``render.sun_bin``), each
    step's direction (``directions`` (n, 3) float64, grid frame) weighted by its duration [h]."""
    rendered = steps.indices
    return bin_sun_directions(directions[rendered], size, weights=sun.hours[rendered])


def direct_plan(sun, grid_north_offset: float, bounds, n_static: int, sun_bin: float = 0.0) -> Plan:
    """A plan of effect ``direct`` alone over every step with the sun up (no configuration needed);
    ``sun_bin`` [deg]: the steps' bin size (0: one render per step)."""
    n = len(sun)
    steps = BeamSteps(sun.up.copy(), np.where(sun.up, sun.hours, 0.0), np.where(sun.up, sun.dni * sun.hours, 0.0))
    fx = EffectSet(frozenset({"direct"}), direct_effect.VARIABLES, ("direct",))
    dirs = sun.directions(grid_north_offset)
    return Plan(fx, steps, np.zeros((0, 3)), np.zeros((0, 3)), {}, {}, bounds, n_static, 0.0,
                dirs, int(n - sun.up.sum()), sun_bins(sun, dirs, steps, sun_bin))


# ----------------------------------------------------------------------------------------------
# time estimate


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
    from uhi_sim.render.projection import image_size

    lo, hi = bounds
    return np.array([np.prod(image_size(lo, hi, d, pixel_size)) for d in directions], dtype=np.float64)


def render_pixels(plan: Plan, pixel_size: float) -> np.ndarray:
    """(n_renders,) float64: pixels of each planned render (the fitted sun view, before tiling)."""
    return view_pixels(plan.bounds, plan.render_directions(), pixel_size)


def _directions_plan(plan: Plan, directions: np.ndarray, geometries) -> Plan:
    """A plan that renders ``directions`` (n, 3) for each of ``geometries``, through the sky pass
    (which takes any direction), with ``plan``'s steps and view box."""
    geoms = {g.key: Geometry(g.key, g.label, g.trees, sky=True, users=list(g.users), source=g.source)
             for g in geometries}
    return Plan(plan.effects, plan.steps, np.asarray(directions), np.zeros((len(directions), 3)), geoms, {},
                plan.bounds, plan.n_static, 0.0, plan.sun_directions)


def calibrate(scene, plan: Plan, samples: int = 3) -> Calibration | None:
    """Time a few real renders of the DSM alone (the planned directions with the fewest, median and
    most pixels) and fit the cost per render; then, where the plan draws trees, run the run's own loop
    over every geometry at a few sun views (:class:`Calibration`). One
    :class:`~uhi_sim.render.engine.SunViewEngine` (the run's strategy) for both. None when the plan
    renders nothing."""
    from uhi_sim.passes import run_geometry
    from uhi_sim.render.engine import RenderSettings, SunViewEngine
    from uhi_sim.render.store import strategy_class

    dirs = plan.render_directions()
    if not dirs:
        return None
    cfg = scene.config.render
    px = render_pixels(plan, cfg.pixel_size)
    order = np.argsort(px)
    pick = sorted({int(order[0]), int(order[len(order) // 2]), int(order[-1])})[:samples]
    probe = _directions_plan(plan, np.array([dirs[i] for i in pick]), [Geometry(TERRAIN, TERRAIN, empty_mesh())])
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
        from uhi_sim.pipeline import subdata_capacity

        capacity = subdata_capacity(scene.config, scene, [c.name for c in scene.config.configurations])
    settings = RenderSettings.from_render(cfg, all_faces=scene.config.output.faces)
    with SunViewEngine(scene.terrain, scene.origin, settings, cfg.strategy, capacity) as gl:
        upload = gl.static_upload_s
        run_geometry(gl, scene, probe, probe.geometries[TERRAIN])  # warm-up (shader compile)
        timings: list[float] = []
        run_geometry(gl, scene, probe, probe.geometries[TERRAIN], timings=timings)
        pilot = _pilot(gl, scene, _directions_plan(plan, plan.sun_views[views], geoms)) if views else None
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
    if pilot is None:
        return Calibration(a, float(b), per_upload, name, len(pick))
    pilot_s, upload_s = pilot
    model = len(geoms) * float(np.sum(a + b * sun_px[views]))
    return Calibration(a, float(b), per_upload, name, len(pick), pilot_s, len(views),
                       pilot_s / max(model, 1e-12), upload_s)


def _pilot(gl, scene, pilot: Plan) -> tuple[float, float]:
    """Run the run's loop (``render.order``, ``render.share_static``) over ``pilot`` through ``gl`` (a
    :class:`~uhi_sim.render.engine.SunViewEngine`; counts summed and dropped), after a warm-up draw of
    its first tree geometry. Returns ([s] its time without the uploads the run makes once, [s] those
    uploads)."""
    from uhi_sim.passes import execute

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
