"""Deterministic generator for the bundled demo data (``data/demo/``).

Run ``python -m uhi_sim.demo [OUT_DIR]`` to regenerate everything. ``OUT_DIR`` defaults to ``data``
(relative to the working directory: the repository's ``data/`` folder when run from its root, as
``make demo`` does), and the files go to ``OUT_DIR/demo/``:

* ``dsm.tif``: a 200 x 200 m city block in central London (EPSG:27700) at 1 m, float32.
  It has gentle terrain, flat-roofed buildings along an east-west street canyon, a courtyard
  block, a 40 m tower and a park in the south-west.
* ``park.obj`` / ``street.obj``: two tree plans (Wavefront OBJ in the DSM's CRS, z up, metres).
  Every tree is a copy of the CC0 Kenney tree ``data/trees/kenney/tree.obj``, which ships with the
  package as ``uhi_sim/data/kenney/tree.obj`` (read through :mod:`importlib.resources`).
* ``park_trees.csv`` / ``street_trees.csv``: one row per tree (x, y, z, height, rotation), for
  instanced rendering.
* ``tree.mtl``: the Kenney material library, which the OBJ files refer to.
* ``street_area.geojson`` / ``park_area.geojson``: the street canyon and the park as polygons
  (areas of interest the demo ranks on their own).
* ``landcover.tif``: UMEP land-cover codes on the DSM's grid (2 buildings, 5 grass in the park,
  1 paved elsewhere), uint8, for the thermal effects' materials.
* ``weather.epw``: a **synthetic** clear design month (June) at the block, for the thermal demo: pvlib's
  Ineichen clear sky, an air temperature that follows ASHRAE's design-day profile between
  :data:`DESIGN_TMAX` - :data:`DESIGN_RANGE` and :data:`DESIGN_TMAX`, a constant dew point and wind. It
  is not a measurement.
* ``README.md``: a description of the scene.

The output is byte-identical on every run. The random generator has a fixed seed, the GeoTIFF is
uncompressed and carries no timestamp, all text goes through fixed-precision formatting, and the
transcendental functions come from :mod:`math` (scalar libm), not from numpy's SIMD kernels.
"""

from __future__ import annotations

import json
import math
import pathlib
import sys
from dataclasses import dataclass
from importlib import resources

import numpy as np
import pandas as pd
import pvlib
import rasterio
from rasterio.crs import CRS
from rasterio.transform import Affine
from rasterio.warp import transform as transform_xy

from uhi_sim.weather import write_epw

# --------------------------------------------------------------------------------------------
# Fixed parameters of the demo scene
# --------------------------------------------------------------------------------------------

SEED = 20260601
#: the Kenney tree (CC0), package data: a copy of the repository's ``data/trees/kenney/``
TREE_MODEL = resources.files("uhi_sim").joinpath("data", "kenney", "tree.obj")
TREE_MATERIALS = resources.files("uhi_sim").joinpath("data", "kenney", "tree.mtl")
DEFAULT_OUT_DIR = pathlib.Path("data")  #: relative to the working directory (the repository root)

NROWS = 200
NCOLS = 200
CELL = 1.0  # [m]
X0 = 530000.0  # x of the west edge [m, EPSG:27700]
Y0 = 181200.0  # y of the north edge [m, EPSG:27700]
CRS_EPSG = 27700
NODATA = -9999.0

# Terrain: a tilted plane rising to the north-east plus a smooth knoll centred on the park.
# Local coordinates: e = x - X0 (east, 0..200), n = y - (Y0 - 200) (north, 0..200).
GROUND_BASE = 15.0  # [m] ground height at the south-west corner
GROUND_TILT_E = 0.030  # [m/m]
GROUND_TILT_N = 0.015  # [m/m]
KNOLL_HEIGHT = 4.0  # [m]
KNOLL_E = 40.0  # [m]
KNOLL_N = 40.0  # [m]
KNOLL_SIGMA = 18.0  # [m]


@dataclass(frozen=True)
class Rect:
    """A block of raster cells: rows r0..r1-1, cols c0..c1-1 (the ends are exclusive)."""

    r0: int
    r1: int
    c0: int
    c1: int

    def cells(self, shape: tuple[int, int]) -> np.ndarray:
        m = np.zeros(shape, dtype=bool)
        m[self.r0 : self.r1, self.c0 : self.c1] = True
        return m

    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) in the DSM's CRS."""
        return (X0 + self.c0 * CELL, Y0 - self.r1 * CELL, X0 + self.c1 * CELL, Y0 - self.r0 * CELL)


@dataclass(frozen=True)
class Building:
    name: str
    rect: Rect
    height: float  # [m] above the highest ground under the footprint
    description: str
    hole: Rect | None = None  # an open courtyard

    def footprint(self, shape: tuple[int, int]) -> np.ndarray:
        m = self.rect.cells(shape)
        if self.hole is not None:
            m &= ~self.hole.cells(shape)
        return m


# Open spaces (no buildings)
STREET = Rect(60, 75, 0, NCOLS)  # east-west street canyon, 15 m wide between the facades
SIDE_STREET = Rect(75, NROWS, 82, 97)  # north-south side street, 15 m wide
PARK = Rect(125, 195, 5, 75)  # 70 x 70 m park in the south-west

BUILDINGS: tuple[Building, ...] = (
    # north back row (mews) behind the north street frontage
    Building("N0a", Rect(2, 16, 4, 96), 8.0, "mews, north back row"),
    Building("N0b", Rect(2, 16, 102, 196), 9.0, "mews, north back row"),
    # north side of the street canyon (facades on row 59/60 boundary)
    Building("N1a", Rect(24, 60, 4, 26), 12.0, "north street frontage"),
    Building("N1b", Rect(24, 60, 26, 44), 15.0, "north street frontage"),
    Building("N2a", Rect(24, 60, 50, 72), 18.0, "north street frontage"),
    Building("N2b", Rect(24, 60, 72, 96), 14.0, "north street frontage"),
    Building("N3", Rect(24, 60, 102, 146), 22.0, "north street frontage"),
    Building("N4a", Rect(24, 60, 152, 174), 10.0, "north street frontage"),
    Building("N4b", Rect(24, 60, 174, 196), 16.0, "north street frontage"),
    # south side of the street canyon (facades on row 74/75 boundary)
    Building("S1", Rect(75, 105, 4, 40), 14.0, "south street frontage"),
    Building("S2", Rect(75, 105, 46, 82), 10.0, "south street frontage"),
    Building("S3a", Rect(75, 105, 97, 120), 16.0, "south street frontage"),
    Building("S3b", Rect(75, 105, 120, 146), 20.0, "south street frontage"),
    Building("S4", Rect(75, 105, 152, 196), 12.0, "south street frontage"),
    # south of the frontage
    Building("W", Rect(110, 120, 6, 76), 7.0, "low terrace north of the park"),
    Building(
        "C",
        Rect(112, 162, 105, 155),
        20.0,
        "courtyard block, 50 x 50 m ring 15 m deep around a 20 x 20 m courtyard",
        hole=Rect(127, 147, 120, 140),
    ),
    Building("E", Rect(112, 158, 165, 196), 12.0, "office block east of the courtyard block"),
    Building("P", Rect(170, 194, 105, 150), 8.0, "low podium / school south of the courtyard block"),
    Building("T", Rect(168, 193, 168, 193), 40.0, "tower, 25 x 25 m"),
)

# Street trees: trunks 3.5 m from the facades (the pavement), one every 10 m along each side.
STREET_TREE_SETBACK = 3.5  # [m]
STREET_TREES_NORTH_E = tuple(50.0 + 10.0 * k for k in range(10))  # e = 50..140
STREET_TREES_SOUTH_E = tuple(
    e for e in (45.0 + 10.0 * k for k in range(12)) if not (80.0 <= e <= 99.0)  # skip the side-street mouth
)  # e = 45..75, 105..155

PARK_TREES = 30
PARK_TREE_SPACING = 8.0  # [m] minimum trunk-to-trunk distance
PARK_TREE_MARGIN = 4.0  # [m] from the park's edge

TREE_HEIGHT_RANGE = (7.0, 10.0)  # [m]


# --------------------------------------------------------------------------------------------
# Terrain and DSM
# --------------------------------------------------------------------------------------------


def cell_centres() -> tuple[np.ndarray, np.ndarray]:
    """x of each column's centre and y of each row's centre [m]."""
    xs = X0 + (np.arange(NCOLS, dtype=np.float64) + 0.5) * CELL
    ys = Y0 - (np.arange(NROWS, dtype=np.float64) + 0.5) * CELL
    return xs, ys


def ground_heights() -> np.ndarray:
    """Bare-earth heights [m] at the cell centres, shape (NROWS, NCOLS), float32 values as float64."""
    xs, ys = cell_centres()
    e = xs - X0
    n = ys - (Y0 - NROWS * CELL)
    # The gaussian is separable, so we need only 200 + 200 scalar math.exp calls (deterministic libm).
    ge = np.array([math.exp(-((v - KNOLL_E) ** 2) / (2.0 * KNOLL_SIGMA**2)) for v in e])
    gn = np.array([math.exp(-((v - KNOLL_N) ** 2) / (2.0 * KNOLL_SIGMA**2)) for v in n])
    z = (
        GROUND_BASE
        + GROUND_TILT_E * e[np.newaxis, :]
        + GROUND_TILT_N * n[:, np.newaxis]
        + KNOLL_HEIGHT * (gn[:, np.newaxis] * ge[np.newaxis, :])
    )
    return z.astype(np.float32).astype(np.float64)


def building_mask() -> np.ndarray:
    shape = (NROWS, NCOLS)
    m = np.zeros(shape, dtype=bool)
    for b in BUILDINGS:
        m |= b.footprint(shape)
    return m


def dsm_heights(ground: np.ndarray | None = None) -> np.ndarray:
    """DSM [m], float32. Each flat roof sits at the highest ground under its footprint plus its height."""
    if ground is None:
        ground = ground_heights()
    shape = ground.shape
    dsm = ground.copy()
    taken = np.zeros(shape, dtype=bool)
    for b in BUILDINGS:
        fp = b.footprint(shape)
        if (fp & taken).any():
            raise AssertionError(f"building {b.name} overlaps another building")
        for open_space in (STREET, SIDE_STREET, PARK):
            if (fp & open_space.cells(shape)).any():
                raise AssertionError(f"building {b.name} intrudes into an open space")
        taken |= fp
        dsm[fp] = float(ground[fp].max()) + b.height
    return dsm.astype(np.float32)


def bilinear(grid: np.ndarray, x: float, y: float) -> float:
    """Bilinear interpolation of a cell-centred grid at (x, y) [CRS metres], clamped to the edge cells."""
    fc = (x - X0) / CELL - 0.5
    fr = (Y0 - y) / CELL - 0.5
    fc = min(max(fc, 0.0), NCOLS - 1.0)
    fr = min(max(fr, 0.0), NROWS - 1.0)
    c0 = min(int(math.floor(fc)), NCOLS - 2)
    r0 = min(int(math.floor(fr)), NROWS - 2)
    tc = fc - c0
    tr = fr - r0
    g = grid
    top = g[r0, c0] * (1.0 - tc) + g[r0, c0 + 1] * tc
    bot = g[r0 + 1, c0] * (1.0 - tc) + g[r0 + 1, c0 + 1] * tc
    return float(top * (1.0 - tr) + bot * tr)


def write_dsm(path: pathlib.Path, dsm: np.ndarray) -> None:
    profile = dict(
        driver="GTiff",
        width=NCOLS,
        height=NROWS,
        count=1,
        dtype="float32",
        crs=CRS.from_epsg(CRS_EPSG),
        transform=Affine(CELL, 0.0, X0, 0.0, -CELL, Y0),  # north-up, no rotation
        nodata=NODATA,
        # byte-stable: no compression (the codec's output can change between library builds),
        # strips rather than tiles, no timestamp tag (GDAL writes TIFFTAG_DATETIME only on request)
        tiled=False,
        compress="none",
        interleave="band",
    )
    # Without a PAM .aux.xml sidecar, everything lives inside the TIFF itself.
    with rasterio.Env(GDAL_PAM_ENABLED="NO"):
        with rasterio.open(path, "w", **profile) as ds:
            ds.write(dsm.astype(np.float32), 1)
            ds.set_band_description(1, "surface height [m]")


#: UMEP land-cover codes of the demo (paved, buildings, grass)
PAVED, BUILDINGS_CODE, GRASS = 1, 2, 5


def landcover_codes() -> np.ndarray:
    """(rows, cols) uint8: UMEP land cover: buildings 2, the park 5 (grass), every other cell 1 (paved)."""
    lc = np.full((NROWS, NCOLS), PAVED, np.uint8)
    lc[PARK.cells((NROWS, NCOLS))] = GRASS
    lc[building_mask()] = BUILDINGS_CODE
    return lc


def write_landcover(path: pathlib.Path, codes: np.ndarray) -> None:
    profile = dict(driver="GTiff", width=NCOLS, height=NROWS, count=1, dtype="uint8", crs=CRS.from_epsg(CRS_EPSG),
                   transform=Affine(CELL, 0.0, X0, 0.0, -CELL, Y0), tiled=False, compress="none", interleave="band")
    with rasterio.Env(GDAL_PAM_ENABLED="NO"):
        with rasterio.open(path, "w", **profile) as ds:
            ds.write(codes, 1)
            ds.set_band_description(1, "UMEP land cover (1 paved, 2 buildings, 5 grass)")


#: the synthetic design month of ``weather.epw`` (a warm clear London summer spell, not a measurement)
DESIGN_MONTH = 6
DESIGN_TMAX = 28.0  #: [degC] daily maximum air temperature, at 15:00 local standard time
DESIGN_RANGE = 10.0  #: [K] daily range
DESIGN_DEWPOINT = 12.0  #: [degC] constant through the day
DESIGN_WIND = 2.0  #: [m s-1] (FAO-56's default where no wind is measured)
#: ASHRAE Handbook - Fundamentals (2009), ch. 14, table 6: fraction of the daily range below the
#: maximum, for the hours 1..24 local standard time (the hour ending at h)
ASHRAE_FRACTIONS = (0.87, 0.92, 0.96, 0.99, 1.00, 0.98, 0.93, 0.84, 0.71, 0.56, 0.39, 0.23, 0.11, 0.03, 0.00,
                    0.03, 0.10, 0.21, 0.34, 0.47, 0.58, 0.68, 0.76, 0.82)


def design_weather() -> list[tuple]:
    """EPW records (year, month, day, hour, dni, dhi, ghi, ta, rh, wind) of the design month, UTC = local time.

    Clear sky: pvlib's Ineichen model at the middle of each hour (rounded to 1 W m-2). Air temperature:
    ``DESIGN_TMAX - f(h) DESIGN_RANGE`` with ASHRAE's fractions; relative humidity from the dew point
    (Magnus, Alduchov & Eskridge 1996).
    """
    loc = pvlib.location.Location(*demo_site(), tz="UTC")
    days = 30
    start = pd.Timestamp(f"2001-{DESIGN_MONTH:02d}-01T00:30:00Z")
    times = pd.date_range(start, periods=24 * days, freq="1h")
    cs = loc.get_clearsky(times, model="ineichen")
    recs = []
    for k, t in enumerate(times):
        h = t.hour + 1
        ta = DESIGN_TMAX - ASHRAE_FRACTIONS[h - 1] * DESIGN_RANGE
        rh = 100.0 * math.exp(17.625 * DESIGN_DEWPOINT / (243.04 + DESIGN_DEWPOINT) - 17.625 * ta / (243.04 + ta))
        dni, dhi, ghi = (round(float(cs[c].iloc[k]), 0) for c in ("dni", "dhi", "ghi"))
        recs.append((2001, t.month, t.day, h, dni, dhi, ghi, ta, rh, DESIGN_WIND))
    return recs


def demo_site() -> tuple[float, float]:
    """(latitude, longitude) [deg] of the block's centre (EPSG:27700 -> WGS84), rounded to 1e-4 deg."""
    lon, lat = transform_xy(CRS.from_epsg(CRS_EPSG), CRS.from_epsg(4326), [X0 + NCOLS * CELL / 2],
                            [Y0 - NROWS * CELL / 2])
    return round(lat[0], 4), round(lon[0], 4)


# --------------------------------------------------------------------------------------------
# Tree model
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class TreeModel:
    """The Kenney tree, converted to z up, with its trunk base centre at the origin.

    ``vertices`` is (N, 3) float64 in model units (1 unit tall = ``height`` units). ``faces`` maps
    each material name to an (M, 3) array of 0-based vertex indices, in the file's order.
    """

    vertices: np.ndarray
    faces: dict[str, np.ndarray]
    height: float  # model height in model units (1.941 for the Kenney tree)
    base_obj: tuple[float, float, float]  # trunk base centre in the original Y-up coordinates


def load_tree_model(path: pathlib.Path | str | None = None) -> TreeModel:
    """The Kenney tree (``path``: an OBJ file with materials ``dirt`` and ``grass``; default: the packaged one)."""
    path = TREE_MODEL if path is None else pathlib.Path(path) if isinstance(path, str) else path
    verts: list[list[float]] = []
    faces: dict[str, list[list[int]]] = {}
    mat = None
    with path.open(encoding="utf-8") as fh:
        for line in fh:
            parts = line.split()
            if not parts:
                continue
            if parts[0] == "v":
                verts.append([float(p) for p in parts[1:4]])
            elif parts[0] == "usemtl":
                mat = " ".join(parts[1:])
            elif parts[0] == "f":
                idx = [int(tok.split("/")[0]) for tok in parts[1:]]
                idx = [i - 1 if i > 0 else len(verts) + i for i in idx]
                # fan-triangulate polygons (the Kenney tree has triangles only)
                for k in range(1, len(idx) - 1):
                    faces.setdefault(mat or "default", []).append([idx[0], idx[k], idx[k + 1]])
    v_obj = np.asarray(verts, dtype=np.float64)
    if "dirt" not in faces or "grass" not in faces:
        raise ValueError(f"{path}: expected materials 'dirt' (trunk) and 'grass' (canopy)")

    # Trunk base: the lowest vertices of the trunk ("dirt") faces; its centre is their bbox centre.
    trunk = v_obj[np.unique(np.asarray(faces["dirt"]).ravel())]
    ymin = trunk[:, 1].min()
    low = trunk[trunk[:, 1] <= ymin + 1e-6]
    bx = 0.5 * (low[:, 0].min() + low[:, 0].max())
    bz = 0.5 * (low[:, 2].min() + low[:, 2].max())
    base_obj = (float(bx), float(ymin), float(bz))

    # Y up -> Z up: (x, y, z)_obj -> (x, -z, y). This is a rotation of +90 deg about x, det +1,
    # so the faces keep their counter-clockwise winding.
    v = np.empty_like(v_obj)
    v[:, 0] = v_obj[:, 0] - bx
    v[:, 1] = -(v_obj[:, 2] - bz)
    v[:, 2] = v_obj[:, 1] - ymin
    height = float(v_obj[:, 1].max() - ymin)
    return TreeModel(
        vertices=v,
        faces={k: np.asarray(f, dtype=np.int64) for k, f in faces.items()},
        height=height,
        base_obj=base_obj,
    )


def place_tree(model: TreeModel, x: float, y: float, z: float, height: float, rotation_deg: float) -> np.ndarray:
    """World vertices of one tree. It is scaled to ``height`` [m], rotated CCW about z by
    ``rotation_deg`` and its trunk base centre put at (x, y, z)."""
    s = height / model.height
    a = math.radians(rotation_deg)
    ca, sa = math.cos(a), math.sin(a)
    v = model.vertices
    out = np.empty_like(v)
    out[:, 0] = x + s * (ca * v[:, 0] - sa * v[:, 1])
    out[:, 1] = y + s * (sa * v[:, 0] + ca * v[:, 1])
    out[:, 2] = z + s * v[:, 2]
    return out


# --------------------------------------------------------------------------------------------
# Tree plans
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Tree:
    x: float
    y: float
    z: float
    height: float
    rotation: float  # [deg] counter-clockwise about +z (seen from above)


def _park_positions(rng: np.random.Generator) -> list[tuple[float, float]]:
    """Dart throwing: uniform random points in the park, at least PARK_TREE_SPACING apart."""
    xmin, ymin, xmax, ymax = PARK.bounds()
    xmin += PARK_TREE_MARGIN
    ymin += PARK_TREE_MARGIN
    xmax -= PARK_TREE_MARGIN
    ymax -= PARK_TREE_MARGIN
    pts: list[tuple[float, float]] = []
    for _ in range(100_000):
        if len(pts) == PARK_TREES:
            break
        x = round(float(xmin + (xmax - xmin) * rng.random()), 2)
        y = round(float(ymin + (ymax - ymin) * rng.random()), 2)
        if all((x - px) ** 2 + (y - py) ** 2 >= PARK_TREE_SPACING**2 for px, py in pts):
            pts.append((x, y))
    if len(pts) != PARK_TREES:
        raise AssertionError("could not place the park trees")
    return pts


def _street_positions() -> list[tuple[float, float]]:
    y_north = Y0 - STREET.r0 * CELL - STREET_TREE_SETBACK  # north pavement
    y_south = Y0 - STREET.r1 * CELL + STREET_TREE_SETBACK  # south pavement
    pts = [(X0 + e, y_north) for e in STREET_TREES_NORTH_E]
    pts += [(X0 + e, y_south) for e in STREET_TREES_SOUTH_E]
    return pts


def _make_trees(
    positions: list[tuple[float, float]], ground: np.ndarray, rng: np.random.Generator
) -> list[Tree]:
    lo, hi = TREE_HEIGHT_RANGE
    trees = []
    for x, y in positions:
        height = round(float(lo + (hi - lo) * rng.random()), 2)
        rotation = round(float(360.0 * rng.random()), 1) % 360.0
        z = round(bilinear(ground, x, y), 4)
        trees.append(Tree(x=x, y=y, z=z, height=height, rotation=rotation))
    return trees


def tree_plans(ground: np.ndarray | None = None) -> dict[str, list[Tree]]:
    """The two demo tree plans, {"park": [...], "street": [...]}, from the fixed seed."""
    if ground is None:
        ground = ground_heights()
    rng = np.random.default_rng(SEED)
    park = _make_trees(_park_positions(rng), ground, rng)
    street = _make_trees(_street_positions(), ground, rng)
    return {"park": park, "street": street}


def write_obj(path: pathlib.Path, trees: list[Tree], model: TreeModel, plan: str) -> None:
    materials = ["grass", "dirt"]
    nv = len(model.vertices)
    lines = [
        f"# uhi-sim demo tree plan '{plan}': {len(trees)} trees, made by `python -m uhi_sim.demo`",
        f"# CRS EPSG:{CRS_EPSG}, metres, z up. Each tree is the Kenney Platformer Kit tree (CC0,",
        "# data/trees/kenney/) with its trunk base centre at the tree's (x, y, z) in the CSV file.",
        "# Faces are triangles, counter-clockwise seen from outside.",
        "mtllib tree.mtl",
    ]
    for i, t in enumerate(trees):
        w = place_tree(model, t.x, t.y, t.z, t.height, t.rotation)
        lines.append(f"o tree_{i:03d}")
        lines.extend(f"v {p[0]:.4f} {p[1]:.4f} {p[2]:.4f}" for p in w)
        off = i * nv + 1
        for m in materials:
            lines.append(f"usemtl {m}")
            lines.extend(f"f {a + off} {b + off} {c + off}" for a, b, c in model.faces[m])
    path.write_text("\n".join(lines) + "\n", encoding="utf-8", newline="\n")


def write_csv(path: pathlib.Path, trees: list[Tree]) -> None:
    lines = ["x,y,z,height,rotation"]
    lines += [f"{t.x:.4f},{t.y:.4f},{t.z:.4f},{t.height:.2f},{t.rotation:.1f}" for t in trees]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8", newline="\n")


# --------------------------------------------------------------------------------------------
# README
# --------------------------------------------------------------------------------------------


#: areas of interest ranked on their own by configs/demo.yaml (``ranking.areas``)
AREAS = {"street": (STREET, "the east-west street canyon"), "park": (PARK, "the park")}


def write_area(path: pathlib.Path, rect: Rect, name: str, description: str) -> None:
    """One rectangle of cells as a GeoJSON polygon in the DSM's CRS (a named ``crs`` member, as QGIS
    writes it), its ring counter-clockwise (RFC 7946), its edges on cell boundaries."""
    x0, y0, x1, y1 = rect.bounds()
    ring = [[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]]
    doc = {"type": "FeatureCollection", "name": f"{name}_area",
           "crs": {"type": "name", "properties": {"name": f"urn:ogc:def:crs:EPSG::{CRS_EPSG}"}},
           "features": [{"type": "Feature", "properties": {"name": name, "description": description},
                         "geometry": {"type": "Polygon", "coordinates": [ring]}}]}
    path.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8", newline="\n")


def _rc(rect: Rect) -> str:
    return f"rows {rect.r0}-{rect.r1 - 1}, cols {rect.c0}-{rect.c1 - 1}"


def _xy(rect: Rect) -> str:
    xmin, ymin, xmax, ymax = rect.bounds()
    return f"x {xmin:.0f}-{xmax:.0f}, y {ymin:.0f}-{ymax:.0f}"


def _minus(name: str, value: float) -> str:
    if abs(value) < 1e-9:
        return name
    return f"{name} - {value:g}" if value > 0 else f"{name} + {-value:g}"


def _readme(ground: np.ndarray, dsm: np.ndarray, plans: dict[str, list[Tree]], model: TreeModel) -> str:
    gy, gx = np.gradient(ground, CELL)
    max_slope = math.degrees(math.atan(float(np.hypot(gx, gy).max())))
    bx, by, bz = model.base_obj
    rows = []
    for b in BUILDINGS:
        roof = float(dsm[b.footprint(dsm.shape)][0])
        what = b.description
        if b.hole is not None:
            what += f"; open courtyard {_rc(b.hole)} ({_xy(b.hole)})"
        rows.append(f"| {b.name} | {what} | {_rc(b.rect)} | {_xy(b.rect)} | {b.height:.0f} | {roof:.2f} |")
    table = "\n".join(rows)
    n_park, n_street = len(plans["park"]), len(plans["street"])
    y_n = Y0 - STREET.r0 * CELL - STREET_TREE_SETBACK
    y_s = Y0 - STREET.r1 * CELL + STREET_TREE_SETBACK
    return f"""# Demo scene

Every file in this folder is made by `python -m uhi_sim.demo` (see `uhi_sim/demo.py`;
numpy seed {SEED}). Do not edit these files by hand. Change the generator and run it again instead.
`tests/test_demo_data.py` checks that running it again gives byte-identical files.

## DSM: `dsm.tif`

* {NROWS} x {NCOLS} cells of {CELL:g} m, float32, band 1, nodata = {NODATA:g} (every cell holds a value).
* CRS EPSG:{CRS_EPSG} (British National Grid), in central London. North-up affine transform with
  no rotation: the top-left corner is at x = {X0:.0f}, y = {Y0:.0f}, row 0 is the north edge and
  y decreases with the row. The centre of cell (row r, col c) is at
  (x, y) = ({X0:.0f} + c + 0.5, {Y0:.0f} - r - 0.5).
  The extent is x {X0:.0f}-{X0 + NCOLS * CELL:.0f}, y {Y0 - NROWS * CELL:.0f}-{Y0:.0f}.
* **Terrain:** {GROUND_BASE:g} m + {GROUND_TILT_E:g} m/m towards the east + {GROUND_TILT_N:g} m/m
  towards the north, plus a {KNOLL_HEIGHT:g} m high gaussian knoll (sigma {KNOLL_SIGMA:g} m) under the
  park, centred at x = {X0 + KNOLL_E:.0f}, y = {Y0 - NROWS + KNOLL_N:.0f}. Ground heights are
  {ground.min():.1f}-{ground.max():.1f} m and the steepest slope is {max_slope:.1f} deg (on the knoll).
* **Buildings:** flat roofs and vertical walls. A building's cells hold its roof height, which is
  the highest ground under its footprint plus the building's height, so every wall is at least
  that tall. DSM heights are {dsm.min():.1f}-{dsm.max():.1f} m.

Open spaces (no buildings):

* **Street canyon** (east-west): {_rc(STREET)} ({_xy(STREET)}). It is 15 m wide between the
  facades of the north frontage (which ends at row {STREET.r0 - 1}) and the south frontage (which
  starts at row {STREET.r1}).
* **Side street** (north-south, from the canyon southwards): {_rc(SIDE_STREET)} ({_xy(SIDE_STREET)}).
* **Park**, 70 x 70 m, in the south-west: {_rc(PARK)} ({_xy(PARK)}). It has no buildings and sits
  on the knoll.
* Other open ground: the back lane at rows 16-23, the lane south of the south frontage (from row 105 to
  row 109 in the west and row 111 in the east), the alleys between the frontage blocks, and the yards around the tower.

| id | what | rows/cols (inclusive) | DSM coordinates [m] | height [m] | roof [m] |
|----|------|-----------------------|---------------------|-----------:|---------:|
{table}

## Areas of interest: `street_area.geojson`, `park_area.geojson`

Polygons in EPSG:{CRS_EPSG} (a named `crs` member) on cell boundaries, ranked on their own by
`configs/demo.yaml` (`ranking.areas`): `street_area.geojson` is the street canyon ({_rc(STREET)}),
`park_area.geojson` the park ({_rc(PARK)}).

## Tree plans: `park.obj`, `street.obj` (and `park_trees.csv`, `street_trees.csv`)

* `park.obj`: {n_park} trees scattered at random in the park, at least {PARK_TREE_SPACING:g} m
  apart and at least {PARK_TREE_MARGIN:g} m inside the park's edge.
* `street.obj`: {n_street} trees on both pavements of the street canyon, one every 10 m, with
  trunks {STREET_TREE_SETBACK:g} m from the facades. There are {len(STREET_TREES_NORTH_E)} on the
  north pavement (y = {y_n:.1f}, x = {X0 + STREET_TREES_NORTH_E[0]:.0f}-{X0 + STREET_TREES_NORTH_E[-1]:.0f})
  and {len(STREET_TREES_SOUTH_E)} on the south pavement (y = {y_s:.1f},
  x = {X0 + STREET_TREES_SOUTH_E[0]:.0f}-{X0 + STREET_TREES_SOUTH_E[-1]:.0f}, none at the mouth of the side street).
* Each tree is a copy of the Kenney Platformer Kit tree (`../trees/kenney/`, CC0). It has 560
  triangles: `usemtl grass` for the canopy (356) and `usemtl dirt` for the trunk (204), one
  `o tree_NNN` per tree, and `mtllib tree.mtl` (a copy of the Kenney material library). The OBJ is in
  the DSM's CRS, in metres with z up. Vertices are written with 4 decimals and faces as 1-based
  triangles `f a b c`, counter-clockwise seen from outside. The files have no normals or texture
  coordinates.
* Tree heights are drawn uniformly from {TREE_HEIGHT_RANGE[0]:g}-{TREE_HEIGHT_RANGE[1]:g} m. Each tree's
  base z is the bare-ground height at (x, y), interpolated bilinearly from the cell centres.

CSV columns (one row per tree, in the same order as the `o tree_NNN` objects):

| column | unit | meaning |
|--------|------|---------|
| x, y | m, EPSG:{CRS_EPSG} | trunk base centre |
| z | m | ground height at the trunk base (the tree's lowest point) |
| height | m | total tree height. The model is scaled uniformly by height / {model.height:g} |
| rotation | deg | rotation **counter-clockwise about +z** (seen from above), applied to the z-up model |

To rebuild a tree's vertices from its CSV row (this is what `place_tree` in `uhi_sim/demo.py` does):

1. Take each vertex `(X, Y, Z)` of `../trees/kenney/tree.obj` (which is Y-up).
2. Convert it to z up with the trunk base at the origin:
   `v = ({_minus("X", bx)}, -({_minus("Z", bz)}), {_minus("Y", by)})`. The model's trunk base centre is at
   (X, Y, Z) = ({bx:g}, {by + 0.0 if abs(by) > 1e-9 else 0.0:g}, {bz:g}). The map (x, y, z) -> (x, -z, y) has det +1, so the winding stays
   counter-clockwise.
3. Compute `world = R_z(rotation) * (height / {model.height:g}) * v + (x, y, z)`.

## For the thermal demo: `landcover.tif`, `weather.epw`

* `landcover.tif`: UMEP land-cover codes on the DSM's grid, uint8: {BUILDINGS_CODE} where there is a
  building, {GRASS} (grass) in the park, {PAVED} (paved) everywhere else.
* `weather.epw`: **synthetic**, not a measurement: a clear June at the block ({demo_site()[0]:.4f} N,
  {-demo_site()[1]:.4f} W; EPW, local standard time = UTC). Hourly DNI, DHI and GHI from pvlib's Ineichen
  clear sky; the air temperature follows ASHRAE's design-day profile (Handbook of Fundamentals 2009,
  ch. 14, table 6) between {DESIGN_TMAX - DESIGN_RANGE:g} and {DESIGN_TMAX:g} degC (the maximum at 15:00),
  with a constant dew point of {DESIGN_DEWPOINT:g} degC and a wind of {DESIGN_WIND:g} m s-1; no sky longwave
  (uhi-sim models it). `configs/demo_heat.yaml` uses both.
"""


# --------------------------------------------------------------------------------------------
# Entry points
# --------------------------------------------------------------------------------------------


def make_demo_data(out_dir: pathlib.Path) -> dict[str, pathlib.Path]:
    """Write the demo data into ``out_dir/demo/`` and return the paths of the files written.

    ``out_dir`` plays the role of the repository's ``data/`` folder. The tree model is always
    the packaged one (:data:`TREE_MODEL`), not read from ``out_dir``.
    """
    out_dir = pathlib.Path(out_dir)
    demo = out_dir / "demo"
    demo.mkdir(parents=True, exist_ok=True)

    ground = ground_heights()
    dsm = dsm_heights(ground)
    model = load_tree_model()
    plans = tree_plans(ground)

    paths = {
        "dsm": demo / "dsm.tif",
        "park_obj": demo / "park.obj",
        "street_obj": demo / "street.obj",
        "park_csv": demo / "park_trees.csv",
        "street_csv": demo / "street_trees.csv",
        "mtl": demo / "tree.mtl",
        "landcover": demo / "landcover.tif",
        "weather": demo / "weather.epw",
        "readme": demo / "README.md",
        **{f"{name}_area": demo / f"{name}_area.geojson" for name in AREAS},
    }
    write_dsm(paths["dsm"], dsm)
    for plan, trees in plans.items():
        write_obj(paths[f"{plan}_obj"], trees, model, plan)
        write_csv(paths[f"{plan}_csv"], trees)
    paths["mtl"].write_bytes(TREE_MATERIALS.read_bytes())
    write_landcover(paths["landcover"], landcover_codes())
    lat, lon = demo_site()
    write_epw(paths["weather"], design_weather(), lat, lon, 0.0, altitude=20.0, name="uhi-sim demo design month")
    for name, (rect, description) in AREAS.items():
        write_area(paths[f"{name}_area"], rect, name, description)
    paths["readme"].write_text(_readme(ground, dsm, plans, model), encoding="utf-8", newline="\n")
    return paths


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) > 1 or (args and args[0] in ("-h", "--help")):
        print("usage: python -m uhi_sim.demo [OUT_DIR]   (default: data, the repository's data/ folder when run "
              "from its root)")
        return 0 if args and args[0] in ("-h", "--help") else 2
    out_dir = pathlib.Path(args[0]) if args else DEFAULT_OUT_DIR
    paths = make_demo_data(out_dir)
    for p in paths.values():
        print(p)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
