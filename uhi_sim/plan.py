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

import contextlib
import hashlib
import json
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from uhi_sim import checks
from uhi_sim.config import Configuration, RunConfig
from uhi_sim.effects import THERMAL, EffectSet
from uhi_sim.effects import direct as direct_effect
from uhi_sim.effects import global_irradiation as global_effect
from uhi_sim.effects import sky as sky_effect
from uhi_sim.effects import transmission as transmission_effect
from uhi_sim.effects.direct import BEAM, BeamSteps, beam_steps
from uhi_sim.errors import ConfigError
from uhi_sim.prepare import Scene
from uhi_sim.render.projection import image_size
from uhi_sim.scene.mesh import TriangleMesh
from uhi_sim.scene.treeset import TreeSet
from uhi_sim.sun import SunBins, SunPath, bin_sun_directions, window_share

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
    trees : TreeSet
        The tree faces drawn on top of the DSM (what the store loads into its dynamic buffers, see
        ``render.strategy``); empty for :data:`TERRAIN`.
    sun : bool
        Render the plan's sun steps.
    beam_weights : dict of str -> (n_steps,) float64
        Step weightings of the direct sums (:data:`~uhi_sim.effects.direct.BEAM` = 1; one per
        transmissivity series).
    sky : bool
        Render the plan's hemisphere directions.
    users : list of str
        Configurations whose results need it.
    """

    key: str
    label: str
    trees: TreeSet
    sun: bool = False
    beam_weights: dict[str, np.ndarray] = field(default_factory=dict)
    sky: bool = False
    users: list[str] = field(default_factory=list)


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
    #: the run's :func:`plan_views` this plan was made with (None: a plan made without a scene)
    views: Views | None = None

    def __post_init__(self) -> None:
        #: (k,) int64: the rendered steps, in time order (``steps.indices``, computed once)
        self.rendered = self.steps.indices
        if self.bins is None:
            self.bins = bin_sun_directions(self.sun_directions[self.rendered], 0.0)
        if len(self.bins.index) != len(self.rendered):
            raise ValueError(f"bins: {len(self.bins.index)} steps binned, {len(self.rendered)} rendered")

    @property
    def hot_window_hours(self) -> float | None:
        """[h] the sunshine hours of the period inside the hot-hours window (``ranking.hot_hours``):
        ``sum_t hot_hours[t]``; None without a window (design-sun positions, no ``direct``)."""
        hot = self.steps.hot_hours
        return None if hot is None else float(hot.sum())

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
        dict of variable name -> (n_faces,) float64, the plan's shortwave variables only, in their order
        (the thermal effects' come from :func:`uhi_sim.heat.configuration_heat`).
        """
        r = self.recipes[name]
        whole = results[r.whole]
        opaque = results[r.opaque] if r.opaque else None
        out: dict[str, np.ndarray] = {}
        fx = self.effects
        if "direct" in fx:
            out.update(direct_effect.variables(whole.beam, self.hot_window_hours))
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
        return {k: out[k] for k in fx.variables if k in out}  # the thermal ones come from uhi_sim.heat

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
        if fx.effects & THERMAL:
            out.append(f"thermal: per configuration, view factors of the {self.n_static:,} DSM faces by ray casting "
                       f"({2 * len(self.sky_directions)} rays per face), then the march over the spin-up days and "
                       f"the period's {n_steps} steps (1 byte per face and sun render kept for it)")
        return out


def _key(*parts) -> str:
    return hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()[:16]


@dataclass(frozen=True)
class Views:
    """The directions a run renders and the one view box they are fitted to, computed once per run
    (:func:`plan_views`): every subset of its configurations (a resumed run, a worker's shard) is
    planned with the same ones, so every configuration sees the same pixels.

    Attributes
    ----------
    steps : BeamSteps
        Sun steps to render and their weights (none when ``direct`` is off).
    sun_directions : (n_steps, 3) float64
        Toward the sun at every step, grid frame.
    bins : SunBins
        The rendered steps grouped into sun-direction bins (``render.sun_bin``; one per step when 0).
    sky_directions, sky_moments : (n_dirs, 3) float64
        The sky quadrature (:func:`uhi_sim.effects.sky.hemisphere_directions`); (0, 3) without ``sky``.
    bounds : ((3,), (3,)) float64
        [m] the view box: the DSM and every configuration's trees, local frame.
    notes : list of str
        Warnings about the views (tiling, faces smaller than a pixel), for the caller to show.
    """

    steps: BeamSteps
    sun_directions: np.ndarray
    bins: SunBins
    sky_directions: np.ndarray
    sky_moments: np.ndarray
    bounds: tuple[np.ndarray, np.ndarray]
    notes: list[str] = field(default_factory=list)


def run_warnings(scene: Scene, views: Views) -> list[str]:
    """What a user should know before a run renders: the scene's warnings, then the views', each once."""
    return list(dict.fromkeys(scene.warnings + views.notes))


def plan_views(scene: Scene) -> Views:
    """The rendered directions and the view box of a prepared run, with its view checks.

    Raises
    ------
    ConfigError
        A view larger than ``render.max_pixels`` (config key ``render.pixel_size``), naming trees
        far outside the DSM first when they are what makes it so.
    """
    config, fx = scene.config, scene.effects
    rcfg = config.render
    steps, sun_dirs, bins, sky_dirs, sky_moments = view_directions(config, scene.sun, fx, scene.site)
    lo, hi = scene_box(scene.terrain, scene.trees, scene.origin)
    view_dirs = bins.directions
    extra = sky_dirs if "sky" in fx else None
    outside = [w for w in scene.warnings if "lie outside the DSM" in w]
    binned = rcfg.sun_bin > 0
    view = None
    if outside:  # trees far outside the DSM (a wrong CRS) make the view too large: if so, say that first
        with contextlib.suppress(OverflowError, ValueError):
            lo0, hi0 = scene_box(scene.terrain, {}, scene.origin)
            if not too_large(largest_view(lo0, hi0, view_dirs, extra, rcfg.pixel_size, binned), rcfg.max_pixels):
                view = largest_view(lo, hi, view_dirs, extra, rcfg.pixel_size, binned)
    if too_large(view, rcfg.max_pixels):
        w, h, deg, what = view
        raise ConfigError(f"{config.source}: {outside[0]}; with them the {what} ({deg:.1f} deg) would be {w} x {h} "
                          f"px at render.pixel_size {rcfg.pixel_size} m, over render.max_pixels = "
                          f"{rcfg.max_pixels:.3g}")
    try:
        check_view_size(lo, hi, view_dirs, extra, rcfg.pixel_size, rcfg.max_pixels, binned)
    except ConfigError as exc:
        raise ConfigError(f"{config.source}: {exc}" + (f" (note: {outside[0]})" if outside else "")) from None
    except (OverflowError, ValueError):
        raise ConfigError(f"{config.source}: render.pixel_size: {rcfg.pixel_size} m gives a sun view too "
                          "large to compute; use a larger pixel_size") from None
    # the trees' faces are counted (and can be too small for a value of their own) only with output.faces
    notes = checks.small_face_notes(scene.terrain, scene.trees if config.output.faces else {}, scene.geometry_keys,
                                    rcfg.pixel_size, rcfg.refine)
    all_dirs = np.concatenate([view_dirs, sky_dirs]) if extra is not None else view_dirs
    notes += checks.tile_notes(lo, hi, all_dirs, rcfg.pixel_size, rcfg.max_tile)
    return Views(steps, sun_dirs, bins, sky_dirs, sky_moments, (lo, hi), notes)


def view_directions(config: RunConfig, sun: SunPath, fx: EffectSet, site
                    ) -> tuple[BeamSteps, np.ndarray, SunBins, np.ndarray, np.ndarray]:
    """What a run renders, from the config and the sun path alone (no geometry): the sun steps (with
    each step's share of the daily ``ranking.hot_hours`` in local solar time at ``site.longitude``),
    every step's direction (n, 3), their sun bins, and the sky directions and moments (k, 3) ((0, 3)
    without ``sky``); ``site.grid_north_offset`` [deg] turns azimuths into the grid's frame."""
    n = len(sun)
    grid_north_offset = site.grid_north_offset
    if "direct" in fx:
        weather = config.irradiance.model == "weather"
        hot = None if sun.times is None else window_share(sun.times, sun.hours, site.longitude,
                                                          *config.ranking.hot_hours)
        steps = beam_steps(sun, config.irradiance.sunshine_threshold if weather else None, hot)
    else:
        steps = BeamSteps(np.zeros(n, bool), np.zeros(n), np.zeros(n))
    if "sky" in fx:
        sky_dirs, sky_moments = sky_effect.hemisphere_directions(config.sky.directions)
    else:
        sky_dirs, sky_moments = np.zeros((0, 3)), np.zeros((0, 3))
    sun_dirs = sun.directions(grid_north_offset)
    return steps, sun_dirs, sun_bins(sun, sun_dirs, steps, config.render.sun_bin), sky_dirs, sky_moments


def scene_box(terrain: TriangleMesh, trees: dict[str, TreeSet], origin: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) (3,) float64 [m]: the box around the terrain and every configuration's trees, local frame."""
    boxes = [m.vertex_bounds() for m in [terrain, *(t for t in trees.values() if t.n_faces)]]
    lo = np.min([b[0] for b in boxes], axis=0) - origin
    hi = np.max([b[1] for b in boxes], axis=0) - origin
    return lo, hi



def largest_view(lo: np.ndarray, hi: np.ndarray, sun_dirs: np.ndarray, extra_dirs: np.ndarray | None,
                 pixel_size: float, binned: bool = False) -> tuple[int, int, float, str] | None:
    """The largest view a run renders: (width, height [px], elevation [deg], what it is), or None
    when it renders none.

    ``lo``, ``hi`` (3,) [m]: the scene's box (local frame). ``sun_dirs`` (n, 3): the sun directions
    rendered (with ``render.sun_bin``, ``binned``, the bins'). ``extra_dirs`` (n, 3): other render
    directions (the sky's hemisphere directions). ``pixel_size`` [m].
    """
    dirs = sun_dirs
    what = "sun view at the lowest sun" + (" bin" if binned else "")
    if extra_dirs is not None and len(extra_dirs) and (not len(dirs) or extra_dirs[:, 2].min() < dirs[:, 2].min()):
        dirs, what = extra_dirs, "sky view at the lowest sky direction"
    if not len(dirs):
        return None
    worst = dirs[np.argmin(dirs[:, 2])]
    w, h = image_size(lo, hi, worst, pixel_size)
    return w, h, float(np.degrees(np.arcsin(worst[2]))), what


def too_large(view: tuple[int, int, float, str] | None, max_pixels: float) -> bool:
    """Whether a :func:`largest_view` exceeds ``max_pixels`` (config key ``render.max_pixels``)."""
    return view is not None and view[0] * view[1] > max_pixels


def check_view_size(lo: np.ndarray, hi: np.ndarray, sun_dirs: np.ndarray, extra_dirs: np.ndarray | None,
                    pixel_size: float, max_pixels: float, binned: bool = False) -> None:
    """Refuse pixel sizes whose largest view (:func:`largest_view`) would not fit (config key
    ``render.pixel_size``)."""
    view = largest_view(lo, hi, sun_dirs, extra_dirs, pixel_size, binned)
    if too_large(view, max_pixels):
        w, h, deg, what = view
        raise ConfigError(
            f"render.pixel_size: {pixel_size} m makes a {w} x {h} px {what} "
            f"({deg:.1f} deg), over render.max_pixels = {max_pixels:.3g}; "
            "use a larger pixel_size" + (" or fewer sky.directions" if "sky" in what else ""))


def make_plan(scene: Scene, configurations: list[Configuration] | None = None, views: Views | None = None) -> Plan:
    """The plan for ``configurations`` (default: all of the scene's config) of a prepared scene.

    Parameters
    ----------
    scene : Scene
    configurations : list of Configuration, optional
        The ones to compute (e.g. those a resumed run still lacks).
    views : Views, optional
        The run's :func:`plan_views` (the same for every subset of its configurations); made here
        when not given.
    """
    config = scene.config
    views = views if views is not None else plan_views(scene)
    fx = scene.effects
    sun = scene.sun
    n = len(sun)
    steps = views.steps
    sky_dirs, sky_moments = views.sky_directions, views.sky_moments
    dhi_wh = sun.dhi * sun.hours
    n_static = scene.terrain.n_faces
    geometries: dict[str, Geometry] = {}

    def geometry(key: str, label: str, trees: TreeSet) -> tuple[Geometry, bool]:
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
        whole.users.append(c.name)
        r = Recipe(c.name, key, new=new)
        if "direct" in fx:
            whole.sun = True
            whole.beam_weights[BEAM] = np.ones(n)
        whole.sky = whole.sky or "sky" in fx
        if "transmission" in fx and trees.n_faces:
            s = config.transmissivity_for(c)
            canopy = transmission_effect.canopy_faces(trees.mesh, s.trunk_materials)
            tau = transmission_effect.transmissivity_series(sun.times, n, s.leaf_on, s.leaf_off, s.first_leaf_day,
                                                            s.last_leaf_day, s.evergreen)
            beam_through = "direct" in fx and bool((tau[steps.render] > 0).any())
            sky_through = "sky" in fx and bool((tau * dhi_wh > 0).any())
            if canopy.any() and (beam_through or sky_through):
                part, index = transmission_effect.opaque_part(trees.mesh, canopy)
                okey = TERRAIN if part.n_faces == 0 else "o:" + _key(key, sorted(m.lower() for m in s.trunk_materials))
                opaque, onew = geometry(okey, f"{c.name} (opaque parts)", TreeSet(part))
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
    return Plan(fx, steps, sky_dirs, sky_moments, geometries, recipes, views.bounds, n_static,
                float(dhi_wh.sum()) if "sky" in fx else 0.0, views.sun_directions, int((~sun.up).sum()), views.bins,
                views=views)


def sun_bins(sun: SunPath, directions: np.ndarray, steps: BeamSteps, size: float) -> SunBins:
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


def subdata_capacity(config: RunConfig, scene: Scene, names: list[str]) -> tuple[int, int]:
    """(vertices, faces) of the largest configuration ``c_max``, for ``render.strategy`` subdata or persistent.

    From the sidecar CSV ``render.capacity`` (columns name, vertices, faces) when given, else from a
    metadata pass over the configurations (already read by :func:`prepare`).
    """
    path = config.render.capacity
    if path is None:
        sizes = [(scene.trees[n].n_vertices, scene.trees[n].n_faces) for n in names]
        return (max(v for v, _ in sizes), max(f for _, f in sizes)) if sizes else (0, 0)
    try:
        table = pd.read_csv(path)
        rows = {str(r["name"]): (int(r["vertices"]), int(r["faces"])) for _, r in table.iterrows()}
    except (OSError, KeyError, ValueError, pd.errors.ParserError) as exc:
        raise ConfigError(f"render.capacity: {path}: cannot read the sidecar CSV (columns name, vertices, "
                          f"faces): {exc}") from None
    missing = [n for n in names if n not in rows]
    if missing:
        raise ConfigError(f"render.capacity: {path} has no row for configuration(s) {', '.join(missing)}")
    return max(rows[n][0] for n in names), max(rows[n][1] for n in names)
