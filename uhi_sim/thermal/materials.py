"""Materials of the DSM's faces: radiative and thermal properties per UMEP land-cover class.

Sources
-------
* Albedo, emissivity, conductivity and volumetric heat capacity of each class, and the walls:
  SOLWEIG parameters (Lindberg et al. 2008, 2016; Wallenberg et al. 2025), the defaults of UMEP's
  ``parametersforsolweig.json`` (``Albedo.Effective``, ``Emissivity``, ``Thermal_conductivity``,
  ``Heat capacity``; for the wall materials 100-102 ``Albedo.Material``, ``Density`` x
  ``Specific_heat`` and ``Wall_thickness``). SOLWEIG's table also gives a ``Thermal_diffusivity``
  that is not ``k / C`` (roofs: 5e-8 against 8e-7 m2 s-1); the conduction needs two of the three
  and uses ``k`` and ``C`` as given, so a diffusivity from this module is ``k / C``.
* What SOLWEIG's table lacks (it has no conduction model for the ground: its ground temperature is
  an empirical wave per class) is a documented default here:

  - ground classes (0, 1, 5, 6; 3 and 4, see below): a column of :data:`GROUND_DEPTH` = 1 m with zero
    heat flux at its foot. The diurnal damping depth ``d = sqrt(2 kappa / omega)`` of the table's
    classes is 0.10-0.18 m, so the foot lies 5.7-9.2 damping depths down, where the diurnal wave
    is below 0.4 % of its surface amplitude (``exp(-z/d)``); a zero-flux foot conserves energy and
    needs no deep temperature (a run of days to weeks; the annual wave is not modelled).
  - roofs (2) and walls (99): slabs of :data:`SLAB_THICKNESS` = 0.2 m (the table's concrete wall
    thickness, Wallenberg et al. 2025) whose inner face exchanges with indoor air at
    :data:`INDOOR_TEMPERATURE` = 20 degC (EN 16798-1:2019, the lower design operative temperature of
    category II in the heating season) through the inner surface resistance
    :data:`INNER_RESISTANCE` = 0.13 m2 K W-1 (ISO 6946:2017, horizontal heat flow; the same value is
    used for roofs). For scale: dense concrete has k = 1.51 W m-1 K-1 and C = 2.11e6 J m-3 K-1
    (Oke 1987, *Boundary Layer Climates*, table 2.1; Oke et al. 2017, *Urban Climates*, list the
    same materials), the order of the table's roofs and walls.
  - water (7): no conduction state; the surface is at the air temperature (SOLWEIG's table gives
    water ``Ts_deg`` = 0 and ``Tstart`` = 0: its ground temperature wave is zero, i.e. water at air
    temperature), or at a fixed ``inner_temperature`` [degC] when one is given.
* Classes 3 (evergreen trees) and 4 (deciduous trees) on the ground raster are the ground under a
  canopy. SOLWEIG's plugin refuses a land-cover grid holding them ("Ground cover information
  (underneath canopy) is required"); its Python ports map both to grass (5). Here they get the grass
  material (named "Grass under evergreen trees" / "... deciduous trees", overridable on their own);
  the canopy itself exchanges at air temperature (:func:`uhi_sim.thermal.balance.air_following`).

Every material has :data:`N_LAYERS` = 10 layers growing with depth
(:func:`uhi_sim.thermal.conduction.layer_thicknesses`) unless it gives its own ``layers``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from uhi_sim.errors import ConfigError, InputFileError

#: the inner boundary kinds
KINDS = ("deep", "indoor", "water")
#: ground column depth [m] (documented default, see the module docstring)
GROUND_DEPTH = 1.0
#: roof and wall thickness [m] (SOLWEIG's concrete wall, Wallenberg et al. 2025)
SLAB_THICKNESS = 0.2
#: indoor air temperature behind roofs and walls [degC] (EN 16798-1:2019, category II, heating season)
INDOOR_TEMPERATURE = 20.0
#: inner surface resistance of roofs and walls [m2 K W-1] (ISO 6946:2017, horizontal heat flow)
INNER_RESISTANCE = 0.13
#: layers per material (documented default)
N_LAYERS = 10
#: the land-cover code given to wall faces (SOLWEIG's ``Walls``)
WALL_CODE = 99
#: values at or below this are "missing" in SOLWEIG's table (it uses -9999 and -999)
_MISSING = -999.0


@dataclass(frozen=True)
class Material:
    """A face material.

    Attributes
    ----------
    name : str
    albedo : float
        Shortwave albedo [1].
    emissivity : float
        Longwave emissivity [1].
    conductivity : float
        Thermal conductivity [W m-1 K-1].
    heat_capacity : float
        Volumetric heat capacity [J m-3 K-1].
    depth : float
        Depth of a ground column or thickness of a roof or wall slab [m]; unused for water.
    n_layers : int
        Number of layers of the column (geometric spacing); ignored when ``layers`` is given.
    inner : str
        Inner boundary: ``'deep'`` (zero flux at ``depth``), ``'indoor'`` (indoor air at
        ``inner_temperature`` behind ``inner_resistance``), ``'water'`` (no conduction).
    inner_temperature : float or None
        ``'indoor'``: the indoor air temperature [degC]; ``'water'``: a fixed water temperature
        [degC], None for a surface at the air temperature; unused for ``'deep'``.
    inner_resistance : float
        Inner surface resistance of an ``'indoor'`` slab [m2 K W-1].
    layers : tuple of float or None
        Explicit layer thicknesses, top first [m]; their sum replaces ``depth``.
    """

    name: str
    albedo: float
    emissivity: float
    conductivity: float
    heat_capacity: float
    depth: float = GROUND_DEPTH
    n_layers: int = N_LAYERS
    inner: str = "deep"
    inner_temperature: float | None = None
    inner_resistance: float = INNER_RESISTANCE
    layers: tuple[float, ...] | None = None

    @property
    def diffusivity(self) -> float:
        """Thermal diffusivity ``k / C`` [m2 s-1]."""
        return self.conductivity / self.heat_capacity

    def damping_depth(self, period_s: float = 86400.0) -> float:
        """Damping depth ``sqrt(2 kappa / omega)`` of a wave of period ``period_s`` [s] [m]."""
        return math.sqrt(2.0 * self.diffusivity * period_s / (2.0 * math.pi))

    def problem(self) -> str | None:
        """What is wrong with this material (one phrase), or None."""
        if not 0.0 <= self.albedo <= 1.0:
            return f"albedo must be in [0, 1], got {self.albedo}"
        if not 0.0 < self.emissivity <= 1.0:
            return f"emissivity must be in (0, 1], got {self.emissivity}"
        if self.inner not in KINDS:
            return f"inner must be one of {', '.join(KINDS)}, got {self.inner!r}"
        if self.layers is not None and (len(self.layers) == 0 or not all(t > 0 for t in self.layers)):
            return f"layers must be a non-empty list of thicknesses > 0, got {list(self.layers)}"
        for key in ("conductivity", "heat_capacity", "depth", "inner_resistance"):
            value = getattr(self, key)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                return f"{key} must be a number > 0, got {value!r}"
        if not (isinstance(self.n_layers, int) and self.n_layers >= 1):
            return f"n_layers must be an integer >= 1, got {self.n_layers!r}"
        if self.inner == "indoor" and self.inner_temperature is None:
            return "an 'indoor' material needs inner_temperature (the indoor air) [degC]"
        return None


def _ground(name, albedo, emissivity, k, c) -> Material:
    return Material(name, albedo, emissivity, k, c)


def _slab(name, albedo, emissivity, k, c, thickness=SLAB_THICKNESS) -> Material:
    return Material(name, albedo, emissivity, k, c, depth=thickness, inner="indoor",
                    inner_temperature=INDOOR_TEMPERATURE)


def _water(name, albedo, emissivity, k, c) -> Material:
    return Material(name, albedo, emissivity, k, c, inner="water")


def _under_canopy(grass: Material, kind: str) -> Material:
    return replace(grass, name=f"Grass under {kind} trees")


def _table_defaults() -> dict[int, Material]:
    # SOLWEIG parameters (Lindberg et al. 2008, 2016; Wallenberg et al. 2025): albedo (effective),
    # emissivity, thermal conductivity [W m-1 K-1], heat capacity [J m-3 K-1]; wall materials 100-102:
    # heat capacity = density [kg m-3] x specific heat [J kg-1 K-1], thickness [m]
    grass = _ground("Grass_unmanaged", 0.16, 0.94, 1.5, 1.35e6)
    return {
        0: _ground("Cobble_stone_2014a", 0.20, 0.95, 2.0, 2.11e6),
        1: _ground("Dark_asphalt", 0.18, 0.95, 0.83, 1.94e6),
        2: _slab("Roofs(buildings)", 0.18, 0.95, 1.0, 1.25e6),
        3: _under_canopy(grass, "evergreen"),
        4: _under_canopy(grass, "deciduous"),
        5: grass,
        6: _ground("Bare_soil", 0.25, 0.94, 1.5, 2.0e6),
        7: _water("Water", 0.05, 0.98, 1.0, 1.0e6),
        WALL_CODE: _slab("Walls", 0.20, 0.90, 1.0, 1.25e6),
        100: _slab("Brick_wall", 0.20, 0.90, 0.84, 1700 * 800.0, 0.1),
        101: _slab("Concrete_wall", 0.20, 0.90, 1.7, 2200 * 840.0, 0.2),
        102: _slab("Wood_wall", 0.20, 0.90, 0.17, 700 * 1880.0, 0.03),
    }


#: land-cover code -> default material (SOLWEIG parameters, Lindberg et al. 2008, 2016; Wallenberg
#: et al. 2025; geometry as in the module docstring)
DEFAULT_MATERIALS: Mapping[int, Material] = _table_defaults()


# ----------------------------------------------------------------------------------------------
# SOLWEIG's parameters JSON


def _get(data, keys: tuple[str, ...], path: Path):
    node = data
    for i, key in enumerate(keys):
        if not isinstance(node, Mapping) or key not in node:
            raise InputFileError(f"{path}: missing key {'.'.join(keys[:i + 1])!r}")
        node = node[key]
    return node


def _number(data, keys: tuple[str, ...], path: Path) -> float | None:
    """A number of the table, None where it is missing or SOLWEIG's -9999 / -999 placeholder."""
    node = data
    for key in keys:
        if not isinstance(node, Mapping) or key not in node:
            return None
        node = node[key]
    if isinstance(node, bool) or not isinstance(node, (int, float)):
        raise InputFileError(f"{path}: {'.'.join(keys)} must be a number, got {node!r}")
    return None if node <= _MISSING else float(node)


def _required(data, keys: tuple[str, ...], path: Path) -> float:
    value = _number(data, keys, path)
    if value is None:
        raise InputFileError(f"{path}: missing key {'.'.join(keys)!r} (or a -9999 placeholder)")
    return value


def _geometry_like(code: int) -> Material:
    """The default material whose depth, layers and inner boundary a class of ``code`` takes."""
    if code in DEFAULT_MATERIALS:
        return DEFAULT_MATERIALS[code]
    return DEFAULT_MATERIALS[WALL_CODE if code >= WALL_CODE else 0]


def read_solweig_parameters(path) -> dict[int, Material]:
    """The class table of SOLWEIG's parameters JSON (UMEP's ``parametersforsolweig.json``).

    Per class of ``Names.Value`` (code -> name): ``Albedo.Effective.Value`` (or
    ``Albedo.Material.Value``), ``Emissivity.Value``, ``Thermal_conductivity.Value`` and
    ``Heat capacity.Value`` (or ``Density.Value`` x ``Specific_heat.Value`` where it is -9999), each
    keyed by the class name; ``Wall_thickness.Value`` gives a wall's thickness. Depth, layers and
    the inner boundary come from :data:`DEFAULT_MATERIALS` (roofs 2 and walls >= 99 are indoor
    slabs, 7 is water, other codes ground). Classes 3 and 4, absent from SOLWEIG's table, get the
    grass material (5) when the file has it.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    dict of int -> Material
        Land-cover code -> material.

    Raises
    ------
    InputFileError
        The file is unreadable, not JSON, or lacks a key (the message names the key and the file).
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise InputFileError(f"{path}: cannot read SOLWEIG parameters ({exc.strerror or exc})") from exc
    except json.JSONDecodeError as exc:
        raise InputFileError(f"{path}:{exc.lineno}: not valid JSON ({exc.msg})") from exc
    names = _get(data, ("Names", "Value"), path)
    if not isinstance(names, Mapping) or not names:
        raise InputFileError(f"{path}: 'Names.Value' must map land-cover codes to class names")
    table: dict[int, Material] = {}
    for code_text, name in names.items():
        try:
            code = int(code_text)
        except ValueError:
            raise InputFileError(f"{path}: Names.Value key {code_text!r} is not an integer code") from None
        albedo = _number(data, ("Albedo", "Effective", "Value", name), path)
        if albedo is None:
            albedo = _required(data, ("Albedo", "Material", "Value", name), path)
        capacity = _number(data, ("Heat capacity", "Value", name), path)
        if capacity is None:
            capacity = (_required(data, ("Density", "Value", name), path)
                        * _required(data, ("Specific_heat", "Value", name), path))
        like = _geometry_like(code)
        material = replace(like, name=str(name), albedo=albedo,
                           emissivity=_required(data, ("Emissivity", "Value", name), path),
                           conductivity=_required(data, ("Thermal_conductivity", "Value", name), path),
                           heat_capacity=capacity,
                           depth=_number(data, ("Wall_thickness", "Value", name), path) or like.depth)
        problem = material.problem()
        if problem:
            raise InputFileError(f"{path}: class {name!r} (code {code}): {problem}")
        table[code] = material
    if 5 in table:
        table.setdefault(3, _under_canopy(table[5], "evergreen"))
        table.setdefault(4, _under_canopy(table[5], "deciduous"))
    return table


# ----------------------------------------------------------------------------------------------
# overrides (YAML)

#: the fields a YAML override may set
OVERRIDABLE = ("albedo", "emissivity", "conductivity", "heat_capacity", "depth", "n_layers", "layers",
               "inner_temperature")


def codes_named(table: Mapping[int, Material], key) -> list[int]:
    """The land-cover codes of ``table`` that ``key`` names: a code (``1``, ``"1"``) or a material name
    (``Material.name``, shared by every code that has it)."""
    return [c for c, m in table.items() if m.name == str(key) or str(c) == str(key)]


def override_materials(table: Mapping[int, Material], overrides: Mapping[str, Mapping],
                       source: str = "thermal.materials") -> dict[int, Material]:
    """A copy of ``table`` with fields of some materials replaced.

    Parameters
    ----------
    table : mapping of int -> Material
        Land-cover code -> material.
    overrides : mapping of str -> mapping
        Material name (``Material.name``) or land-cover code -> {field: value}, the fields among
        :data:`OVERRIDABLE` (``layers``: thicknesses top first [m]). A name shared by several codes
        changes all of them.
    source : str
        The configuration key the overrides come from, for the messages.

    Raises
    ------
    ConfigError
        An unknown material or field, or a value out of range; the message names the key.
    """
    out = dict(table)
    for key, changes in overrides.items():
        codes = codes_named(table, key)
        if not codes:
            known = ", ".join(f"{m.name} ({c})" for c, m in sorted(table.items()))
            raise ConfigError(f"{source}.{key}: unknown material; choose among {known}")
        if not isinstance(changes, Mapping):
            raise ConfigError(f"{source}.{key}: must be a mapping of fields ({', '.join(OVERRIDABLE)})")
        for field, value in changes.items():
            if field not in OVERRIDABLE:
                raise ConfigError(f"{source}.{key}.{field}: unknown field; choose among {', '.join(OVERRIDABLE)}")
        values = dict(changes)
        if "layers" in values and values["layers"] is not None:
            try:
                values["layers"] = tuple(float(t) for t in values["layers"])
            except (TypeError, ValueError):
                raise ConfigError(f"{source}.{key}.layers: must be a list of thicknesses [m]") from None
            values["depth"] = sum(values["layers"])
        for code in codes:
            material = replace(out[code], **values)
            problem = material.problem()
            if problem:
                raise ConfigError(f"{source}.{key}: {problem}")
            out[code] = material
    return out


# ----------------------------------------------------------------------------------------------
# faces -> materials


def face_materials(codes, table: Mapping[int, Material], cells=None, source: str = "landcover",
                   shown: int = 5) -> tuple[np.ndarray, tuple[Material, ...]]:
    """Each face's material, as an index into the tuple of the materials present.

    Parameters
    ----------
    codes : (n,) int or float
        Land-cover code of each face (its cell's code for top faces, :data:`WALL_CODE` for walls).
    table : mapping of int -> Material
    cells : (n, 2) int, optional
        (row, col) of each face's cell, for the message on unknown codes.
    source : str
        The land-cover raster (its path) or key, for the message.
    shown : int
        How many cells the message lists.

    Returns
    -------
    index : (n,) int16
        Index into ``materials`` per face.
    materials : tuple of Material
        The distinct materials of the codes present, in ascending order of code.

    Raises
    ------
    InputFileError
        Codes that are not in ``table`` (NaN and non-integers included); the message names them,
        the first ``shown`` cells holding them and the known codes.
    """
    codes = np.asarray(codes)
    if codes.dtype.kind == "f":
        good = np.isfinite(codes) & (codes == np.round(codes))
        ints = np.where(good, codes, -1).astype(np.int64)
    else:
        good = np.ones(codes.shape, bool)
        ints = codes.astype(np.int64)
    uniq, inverse = np.unique(ints, return_inverse=True)
    bad = ~np.isin(uniq, list(table))[inverse] | ~good
    if bad.any():
        where = np.flatnonzero(bad)
        names = sorted({("NaN" if not np.isfinite(v) else f"{v:g}") if codes.dtype.kind == "f" else str(v)
                        for v in codes[where].tolist()})
        place = ""
        if cells is not None:
            rc = np.asarray(cells)[where[:shown]]
            place = " at (row, col) " + ", ".join(f"({int(r)}, {int(c)})" for r, c in rc)
            if len(where) > shown:
                place += f" and {len(where) - shown} more"
        raise InputFileError(f"{source}: unknown land-cover code(s) {', '.join(names)}{place}; "
                             f"known codes: {', '.join(str(c) for c in sorted(table))}")
    return inverse.astype(np.int16).reshape(codes.shape), tuple(table[int(c)] for c in uniq)

