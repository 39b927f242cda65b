"""Bad input through the CLI: exit status 2, one line on stderr naming the key, file or file:line and
what would be valid, no traceback, and the output folder exactly as it was (listing, bytes, mtimes).

Every case runs in-process through click's CliRunner (fast); the ones marked ``SUBPROCESS`` also run
as a real ``python -m uhi_sim run`` subprocess.
"""

from __future__ import annotations

import re
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
import rasterio
import yaml
from click.testing import CliRunner
from rasterio.transform import from_origin
from rasterio.windows import Window

from _builders import REPO, X0, Y0, box_obj_text, cli, dsm_file, one_error_line, small_project, snapshot, write_config
from uhi_sim import memory
from uhi_sim.cli import cli as cli_group
from uhi_sim.config import load_config
from uhi_sim.prepare import prepare


@pytest.fixture
def project(tmp_path: Path) -> Path:
    """A valid project whose output folder already holds something that must survive untouched."""
    small_project(tmp_path, configurations=2)
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "notes.txt").write_text("an earlier file; must stay as it is\n")
    return tmp_path


def _cfg(folder: Path) -> dict:
    return yaml.safe_load((folder / "run.yaml").read_text())


def edit(change):
    """A case: ``change(cfg, folder)`` edits the config dict (and files) in place."""
    def apply(folder: Path) -> None:
        cfg = _cfg(folder)
        change(cfg, folder)
        write_config(folder / "run.yaml", cfg)
    return apply


def text(replace_from: str, replace_to: str):
    """A case that edits the YAML text itself."""
    def apply(folder: Path) -> None:
        p = folder / "run.yaml"
        src = p.read_text()
        assert replace_from in src
        p.write_text(src.replace(replace_from, replace_to, 1))
    return apply


def obj(content: str | bytes, name: str = "t1.obj"):
    """A case that replaces configuration c1's OBJ file."""
    def apply(folder: Path) -> None:
        p = folder / name
        p.write_bytes(content if isinstance(content, bytes) else content.encode())
    return apply


def dsm(heights=None, **kw):
    """A case that rewrites the DSM (default: the project's heights) with other properties."""
    def apply(folder: Path) -> None:
        h = np.full((40, 40), 500.0) if heights is None else heights
        dsm_file(folder / "dsm.tif", h, **kw)
    return apply


def _set(path: str, value):
    def change(cfg, folder):
        keys = path.split(".")
        d = cfg
        for k in keys[:-1]:
            d = d.setdefault(k, {})
        d[keys[-1]] = value
    return change


def _files(fn):
    def apply(folder: Path) -> None:
        fn(folder)
    return apply


def _truncate_dsm(folder: Path) -> None:
    p = folder / "dsm.tif"
    p.write_bytes(p.read_bytes()[:600])


BOX = box_obj_text(X0 + 3, X0 + 6, Y0 - 30, Y0 - 26, 502, 506)


def _dsm_inside_output_as(name: str):
    """The DSM moved into the output folder under the name of a result (the issue's baseline.nc)."""
    def apply(folder: Path) -> None:
        (folder / "dsm.tif").rename(folder / "out" / name)
        cfg = _cfg(folder)
        cfg["dsm"] = f"out/{name}"
        write_config(folder / "run.yaml", cfg)
    return apply


def _geographic_dsm_with_area(folder: Path) -> None:
    dsm_file(folder / "dsm.tif", np.full((40, 40), 500.0), crs="EPSG:4326", x0=11.5, y0=48.1, cell=1e-5)
    (folder / "a.geojson").write_text('{"type": "Polygon", "coordinates": [[[11.5, 48.1], [11.5001, 48.1], '
                                      '[11.5001, 48.0999], [11.5, 48.1]]]}')
    cfg = _cfg(folder)
    cfg["ranking"] = {"areas": {"a": "a.geojson"}}
    write_config(folder / "run.yaml", cfg)


def _trees_csv(content: str):
    """Configuration c1's trees as positions (``{x}``, ``{y}``: a point inside the DSM) + the bundled model."""
    def apply(folder: Path) -> None:
        (folder / "t.csv").write_text(content.format(x=X0 + 20, y=Y0 - 20))
        cfg = _cfg(folder)
        cfg["configurations"][1] = {"name": "c1", "trees": {"positions": "t.csv",
                                                            "model": str(REPO / "data/trees/kenney/tree.obj")}}
        write_config(folder / "run.yaml", cfg)
    return apply


def _canopy(height: float):
    """Configuration c1's trees as a canopy raster with one cell of ``height`` [m]."""
    def apply(folder: Path) -> None:
        h = np.zeros((40, 40))
        h[20, 20] = height
        dsm_file(folder / "cdsm.tif", h)
        cfg = _cfg(folder)
        cfg["configurations"][1] = {"name": "c1", "cdsm": "cdsm.tif"}
        write_config(folder / "run.yaml", cfg)
    return apply


def _weather(content: str):
    def apply(folder: Path) -> None:
        (folder / "w.epw").write_text(content)
        cfg = _cfg(folder)
        cfg["irradiance"] = {"model": "weather", "file": "w.epw"}
        write_config(folder / "run.yaml", cfg)
    return apply

#: (id, how to break the project, regex the one error line must match, also as a real subprocess)
CASES = [
    ("unknown-key", edit(lambda c, f: c.update(perod=c.pop("period"))),
     r"run\.yaml: unknown key 'perod' \(did you mean 'period'\?\); valid keys here: name, dsm", True),
    ("unknown-nested-key", edit(lambda c, f: c["configurations"][1].update(objs=c["configurations"][1].pop("obj"))),
     r"unknown key 'configurations\[1\]\.objs' \(did you mean 'obj'\?\); valid keys here: name, obj", False),
    ("wrong-type", edit(_set("render.pixel_size", "fine")),
     r"run\.yaml: render\.pixel_size: Input should be a valid number.*\(got 'fine'\)", True),
    ("wrong-type-list", edit(_set("configurations", "c0")), r"configurations: Input should be a valid list", False),
    ("wrong-type-mapping", edit(_set("site", "Munich")),
     r"site: Input should be a mapping of keys \(\{key: value, \.\.\.\}\) \(got 'Munich'\)", False),
    ("missing-key", edit(lambda c, f: c.pop("dsm")), r"run\.yaml: missing required key 'dsm'", False),
    ("yaml-syntax", text("configurations:", "configurations: [\n"), r"run\.yaml:\d+: ", False),
    ("yaml-duplicate-key", text("name: robust", "name: robust\nname: again"),
     r"run\.yaml:2: duplicate key 'name' \(each key may appear once\)", False),
    ("missing-dsm", edit(_set("dsm", "nope.tif")), r"run\.yaml: dsm: file not found: .*nope\.tif", True),
    ("missing-obj", edit(lambda c, f: c["configurations"][1].update(obj=["missing.obj"])),
     r"run\.yaml: configurations\[1\]\.obj\[0\]: file not found: .*missing\.obj", True),
    ("dsm-is-folder", _files(lambda f: ((f / "dsm.tif").unlink(), (f / "dsm.tif").mkdir())),
     r"dsm: .*dsm\.tif is a folder, not a file", False),
    ("corrupt-geotiff", _files(lambda f: (f / "dsm.tif").write_bytes(b"II*\x00" + b"\x17" * 200)),
     r"dsm\.tif: cannot read the DSM as a raster \(.*\); it must be a GDAL raster", True),
    ("text-as-geotiff", _files(lambda f: (f / "dsm.tif").write_text("not a raster\n")),
     r"dsm\.tif: cannot read the DSM as a raster", False),
    ("truncated-geotiff", _files(_truncate_dsm), r"dsm\.tif: cannot read the DSM as a raster", False),
    ("dsm-no-crs-no-site", dsm(crs=None),
     r"dsm\.tif: the DSM has no CRS; give 'site: \{latitude: \.\.\., longitude: \.\.\.\}'", True),
    ("dsm-geographic", dsm(crs="EPSG:4326", x0=11.5, y0=48.1, cell=1e-5),
     r"dsm\.tif: the DSM's CRS is geographic \(degrees\); uhi-sim needs a projected CRS in metres", False),
    ("dsm-in-feet", dsm(crs="EPSG:2227", x0=6e6, y0=2e6),
     r"dsm\.tif: the DSM's CRS is in US survey foot, uhi-sim needs metres", False),
    ("dsm-all-nodata", dsm(np.full((40, 40), np.nan)), r"dsm\.tif: every cell of the DSM is nodata", False),
    ("dsm-undeclared-nodata", dsm(np.where(np.eye(40, dtype=bool), -9999.0, 500.0), nodata=None),
     r"dsm\.tif: 40 cells have heights outside -500\.\.9000 m \(e\.g\. -9999\): an undeclared nodata value\?", False),
    ("dsm-multiband", dsm(np.full((3, 40, 40), 500.0)),
     r"dsm\.tif: the DSM has 3 bands; say which one with 'dsm: \{path: \.\.\., band: N\}' \(N = 1\.\.3\)", True),
    ("dsm-band-out-of-range", edit(_set("dsm", {"path": "dsm.tif", "band": 4})),
     r"band 4 does not exist .*the raster has 1: 1\.\.1", False),
    ("period-reversed", edit(_set("period.end", "2026-06-20T00:00:00Z")),
     r"run\.yaml: period: end \(2026-06-20.*\) must be after start \(2026-06-21.*\)", True),
    ("period-empty", edit(_set("period.end", "2026-06-21T01:00:00Z")),
     r"period: the period from .* is shorter than one step \(2h\): no sun position to simulate", False),
    ("period-equal", edit(_set("period.end", "2026-06-21T00:00:00Z")), r"period: end .* must be after start", False),
    ("step-zero", edit(_set("period.step", "0h")), r"run\.yaml: period\.step: must be > 0, got '0h'", False),
    ("step-negative", edit(_set("period.step", "-1h")), r"period\.step: must be > 0, got '-1h'", False),
    ("step-no-unit", edit(_set("period.step", 1)), r"period\.step: needs a unit: .*'1h'.*the bare number 1", False),
    ("step-too-many", edit(lambda c, f: c["period"].update(end="2126-01-01", step="1min")),
     r"period: 52,\d{3},\d{3} steps of 1min from start to end, more than 1,000,000", False),
    ("latitude-out-of-range", edit(_set("site", {"latitude": 91, "longitude": 11})),
     r"run\.yaml: site\.latitude: Input should be less than or equal to 90 \(got 91\)", False),
    ("longitude-out-of-range", edit(_set("site", {"latitude": 48, "longitude": -181})),
     r"site\.longitude: Input should be greater than or equal to -180 \(got -181\)", False),
    ("latitude-nan", edit(_set("site", {"latitude": float("nan"), "longitude": 11})),
     r"site\.latitude: Input should be a finite number", False),
    ("unknown-timezone", edit(_set("period.timezone", "Mars/Olympus_Mons")),
     r"period\.timezone: unknown timezone 'Mars/Olympus_Mons' \(use an IANA name like 'Europe/London' or 'UTC'\)", False),
    ("unparsable-date", edit(_set("period.start", "midsummer")),
     r"run\.yaml: period\.start: not an ISO 8601 date/time like '2026-06-01'.*: 'midsummer'", False),
    ("impossible-date", text("2026-06-21T00:00:00Z", "2026-02-30"), r"period\.start: not an ISO 8601 date/time", False),
    ("nonexistent-local-time", edit(lambda c, f: c["period"].update(start="2026-03-29T02:30", timezone="Europe/Berlin",
                                                                     end="2026-03-30T00:00")),
     r"period: start: 2026-03-29 02:30:00 does not exist or is ambiguous in Europe/Berlin .*UTC offset", False),
    ("duplicate-names", edit(lambda c, f: c["configurations"][1].update(name="c0")),
     r"configurations\[1\]\.name: duplicate configuration name 'c0'; names must be unique", False),
    ("duplicate-names-case", edit(lambda c, f: c["configurations"][1].update(name="C0")),
     r"duplicate configuration name 'C0' \(same file name as 'c0' on case-insensitive disks\)", False),
    ("file-unsafe-name", edit(lambda c, f: c["configurations"][1].update(name="../evil")),
     r"configurations\[1\]\.name: '\.\./evil' is not file-safe: use letters, digits", False),
    ("pixel-size-zero", edit(_set("render.pixel_size", 0)),
     r"render\.pixel_size: Input should be greater than or equal to 0\.0001 \(got 0\)", False),
    ("pixel-size-negative", edit(_set("render.pixel_size", -0.5)),
     r"render\.pixel_size: Input should be greater than or equal to 0\.0001", False),
    ("pixel-size-too-small", edit(_set("render.pixel_size", 0.0001)),
     r"run\.yaml: render\.pixel_size: 0\.0001 m makes a \d+ x \d+ px sun view .* over render\.max_pixels = 2e\+09; "
     r"use a larger pixel_size", True),
    # a tree OBJ in local coordinates (not the DSM's CRS): the trees, not the pixel size, are named first
    ("obj-in-local-coordinates", obj(box_obj_text(3, 6, 10, 14, 2, 6)),
     r"run\.yaml: configuration 'c1': all its trees lie outside the DSM \(x 690000\.0\.\.690040\.0, y 5336000\.0\.\."
     r"5336040\.0\); check their CRS; with them the sun view at the lowest sun \(\d+\.\d deg\) would be \d+ x \d+ px "
     r"at render\.pixel_size 0\.5 m, over render\.max_pixels = 2e\+09$", False),
    ("period-and-sun", edit(_set("sun", {"positions": [{"azimuth": 180, "elevation": 45}]})),
     r"run\.yaml: give exactly one of 'period' .* or 'sun'", False),
    ("output-dir-is-a-file", edit(_set("output.dir", "out/notes.txt")),
     r"output\.dir: .*notes\.txt exists and is not a folder", False),
    ("obj-malformed-vertex", obj("v 1 2 3\nv 1 2\nv 1 2 3\nf 1 2 3\n"),
     r"t1\.obj:2: malformed 'v' line 'v 1 2': need 'v x y z'", True),
    ("obj-vertex-not-a-number", obj("v 1 2 3\nv 1 2 zero\nv 1 2 3\nf 1 2 3\n"), r"t1\.obj:2: malformed 'v' line", False),
    ("obj-vertex-nan", obj("v 1 2 3\nv 1 2 nan\nv 1 2 3\nf 1 2 3\n"), r"t1\.obj:2: .*finite numbers", False),
    ("obj-malformed-face", obj(BOX + "f 1 x 3\n"),
     r"t1\.obj:16: malformed face 'f 1 x 3': 'x' is not a vertex index", False),
    ("obj-face-two-corners", obj(BOX + "f 1 2\n"), r"t1\.obj:16: face 'f 1 2' has 2 corners; a face needs at least 3",
     False),
    ("obj-bad-corner", obj(BOX + "f 1/ 2/ 3/\n"), r"t1\.obj:16: malformed face corner '1/'", False),
    ("obj-zero-index", obj(BOX + "f 0 1 2\n"),
     r"t1\.obj:16: face 'f 0 1 2' has vertex index 0; OBJ indices start at 1 .*valid here: 1\.\.8 or -1\.\.-8", False),
    ("obj-index-out-of-range", obj(BOX + "f 1 2 99\n"),
     r"t1\.obj:16: face 'f 1 2 99' refers to vertex 99, but 8 are defined before it \(valid: 1\.\.8 or -1\.\.-8\)", True),
    ("obj-negative-index-out-of-range", obj(BOX + "f -1 -2 -9\n"), r"t1\.obj:16: .*refers to vertex -9, but 8", False),
    ("obj-forward-reference", obj("v 0 0 0\nf 1 2 3\nv 1 0 0\nv 0 1 0\n"),
     r"t1\.obj:2: face 'f 1 2 3' refers to vertex 2, but 1 are defined before it", False),
    ("obj-texture-index-out-of-range", obj("v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/1 2/2 3/1\n"),
     r"t1\.obj:5: .*refers to texture coordinate \(vt\) 2, but 1 are defined", False),
    ("obj-mixed-corner-formats", obj("v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nf 1//1 2//1 3//1\nf 1 2 3\n"),
     r"t1\.obj:6: face corners v differ from v//vn of the earlier faces of material", False),
    ("obj-mixed-vertex-colours", obj("v 0 0 0\nv 1 0 0 1 1 1\nv 0 1 0\nf 1 2 3\n"),
     r"t1\.obj:2: this vertex has colours .* the one at line 1 has none", False),
    ("obj-empty", obj(""), r"t1\.obj: the OBJ file has no faces \(0 vertices, no 'f' lines\)", True),
    ("obj-only-comments", obj("# nothing\n# here\nv 0 0 0\n"), r"t1\.obj: the OBJ file has no faces \(1 vertices", False),
    ("obj-binary", obj(b"v 0 0 0\n\xff\xfe\x00garbage\n"), r"t1\.obj:2: not UTF-8 text", False),
    ("obj-is-folder", _files(lambda f: ((f / "t1.obj").unlink(), (f / "t1.obj").mkdir())),
     r"configurations\[1\]\.obj\[0\]: .*t1\.obj is a folder, not a file", False),
    # issue 24: a run never destroys an input, nor a file it did not write
    ("input-named-like-a-result", _files(_dsm_inside_output_as("c1.nc")),
     r"run\.yaml: output\.dir: the result .*out/c1\.nc would replace the input dsm \(.*out/c1\.nc\); choose another "
     r"output\.dir or move the input$", True),
    ("output-dir-empty", edit(_set("output.dir", "")),
     r"run\.yaml: output\.dir: is empty: give a folder, or leave the key out", True),
    ("foreign-ranking-in-output", _files(lambda f: ((f / "out" / "ranking_mine.csv").write_text("my,own\n"),
                                          (f / "out" / "ranking.csv").write_text("my own ranking\n"))),
     r"output\.dir: .*out/ranking\.csv is a file uhi-sim did not write \(not in the folder's manifest "
     r"\.uhi-sim-manifest\.json\) and a result would replace it", False),
    # issue 24: a site far from a DSM with a CRS
    ("site-swapped", edit(_set("site", {"latitude": 11.55, "longitude": 48.15})),
     r"run\.yaml: site: latitude 11\.55, longitude 48\.15 is [\d,]+ km from the centre of the DSM dsm\.tif "
     r"\(longitude 11\.5\d+, latitude 48\.1\d+ from its CRS\), more than 50 km; latitude and longitude swapped\?$", True),
    ("site-far", edit(_set("site", {"latitude": 51.5, "longitude": -0.12})),
     r"site: latitude 51\.5, longitude -0\.12 is [\d,]+ km from the centre of the DSM .*more than 50 km; fix the site",
     False),
    # issue 24, smaller: the DSM's own checks come before the areas placed on it
    ("dsm-geographic-with-areas", _files(_geographic_dsm_with_area),
     r"dsm\.tif: the DSM's CRS is geographic \(degrees\); uhi-sim needs a projected CRS in metres", False),
    ("tree-height-huge", _files(_trees_csv("x,y,height\n{x},{y},1e6\n")),
     r"t\.csv: 1 tree\(s\) taller than 150 m \(first: tree 1, height = 1e\+06 m\)", False),
    ("tree-scale-huge", _files(_trees_csv("x,y,scale\n{x},{y},100000\n")),
     r"t\.csv: 1 tree\(s\) taller than 150 m \(first: tree 1, scale x the model's height", False),
    ("canopy-height-huge", _files(_canopy(1e7)),
     r"cdsm\.tif: 1 cells have canopy heights over 150 m \(e\.g\. 1e\+07 at row 20, column 20\); a canopy raster "
     r"holds vegetation heights \[m\] above the ground, not elevations \(key 'configurations\[1\]\.cdsm'\)", False),
    ("trees-header-only", _files(_trees_csv("x,y,height\n")),
     r"t\.csv: no trees in the tree positions file \(a header and no rows\); add trees, or drop", True),
    ("trees-xy-and-lonlat", _files(_trees_csv("x,y,lon,lat\n{x},{y},11.55,48.15\n")),
     r"t\.csv: the tree positions have both x, y and lon, lat columns; keep one pair", False),
    ("epw-empty", _files(_weather("")), r"w\.epw: the weather file is empty \(key 'irradiance\.file'\)", True),
    # issue 24, smaller: strict types, no silent conversion
    ("pixel-size-true", edit(_set("render.pixel_size", True)),
     r"render\.pixel_size: Input should be a number, not true", True),
    ("pixel-size-text", edit(_set("render.pixel_size", "0.5")),
     r"render\.pixel_size: Input should be a valid number, not text \(got '0\.5'\)", False),
    ("max-pixels-exponent-text", text("pixel_size: 0.5", "pixel_size: 0.5\n  max_pixels: 2e9"),
     r"render\.max_pixels: .*not text \(got '2e9'\) \(YAML reads a number with an exponent as text unless it has a "
     r"dot: write 2\.0e9\)", False),
    ("maps-one", edit(_set("output.maps", 1)), r"output\.maps: Input should be true or false \(got 1\)", False),
    ("effects-typo", edit(_set("effects", ["globl"])),
     r"run\.yaml: effects\[0\]: Input should be 'direct', 'transmission', 'sky', 'global', 'reflected', 'longwave', "
     r"'surface_temperature', 'tmrt' or 'utci' \(got 'globl'; did you "
     r"mean 'global'\?\)$", False),
]


def _check_refused(folder: Path, before: dict, stderr: str, pattern: str, exit_code: int) -> None:
    assert exit_code == 2, stderr
    line = one_error_line(stderr)
    assert re.search(pattern, line), f"{line!r} does not match {pattern!r}"
    assert snapshot(folder) == before, "the project or its output folder changed"


@pytest.mark.parametrize("case, pattern", [(c[1], c[2]) for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_in_process(project: Path, case, pattern):
    case(project)
    before = snapshot(project)
    result = CliRunner().invoke(cli_group, ["run", str(project / "run.yaml"), "--no-progress"])
    assert isinstance(result.exception, SystemExit), result.exception  # no other exception escaped
    _check_refused(project, before, result.stderr, pattern, result.exit_code)


SUBPROCESS = [c for c in CASES if c[3]]


@pytest.mark.parametrize("case, pattern", [(c[1], c[2]) for c in SUBPROCESS], ids=[c[0] for c in SUBPROCESS])
def test_bad_input_real_subprocess(project: Path, case, pattern):
    case(project)
    before = snapshot(project)
    p = cli("run", project / "run.yaml", "--no-progress")
    _check_refused(project, before, p.stderr, pattern, p.returncode)
    assert p.stdout == ""


def test_validate_reports_the_same_error_without_writing(project: Path):
    CASES[0][1](project)
    p = cli("validate", project / "run.yaml")
    assert p.returncode == 2
    assert "unknown key 'perod' (did you mean 'period'?)" in one_error_line(p.stderr)


def test_no_output_folder_is_created_when_a_check_fails(tmp_path: Path):
    small_project(tmp_path, configurations=2)
    (tmp_path / "t1.obj").write_text(BOX + "f 1 2 99\n")  # the last input read, after the DSM and the sun
    result = CliRunner().invoke(cli_group, ["run", str(tmp_path / "run.yaml"), "--no-progress"])
    assert result.exit_code == 2
    assert not (tmp_path / "out").exists()


def test_gl_unavailable_names_the_debian_packages_and_writes_nothing(tmp_path: Path):
    small_project(tmp_path, configurations=2)
    before = snapshot(tmp_path)
    p = cli("run", tmp_path / "run.yaml", "--no-progress", UHI_SIM_GL_BACKEND="nonexistent")
    assert p.returncode == 2
    line = one_error_line(p.stderr)
    assert "no usable OpenGL 4.3 context through NONEXISTENT" in line
    assert "apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri" in line
    assert not (tmp_path / "out").exists() and snapshot(tmp_path) == before
    v = cli("validate", tmp_path / "run.yaml", UHI_SIM_GL_BACKEND="nonexistent")
    assert v.returncode == 2 and "libegl-mesa0" in one_error_line(v.stderr)
    ok = cli("validate", tmp_path / "run.yaml", "--no-gl", UHI_SIM_GL_BACKEND="nonexistent")
    assert ok.returncode == 0, ok.stderr
    assert "GL: not checked" in ok.stdout


def test_gl_device_index_is_checked_and_named(tmp_path: Path):
    """UHI_SIM_GL_DEVICE picks the EGL device: a bad or missing index is one line, exit 2, nothing written."""
    small_project(tmp_path, configurations=1)
    before = snapshot(tmp_path)
    for value, expect in (("x", "UHI_SIM_GL_DEVICE: 'x' is not an EGL device index"),
                          ("999", "through EGL device 999 (UHI_SIM_GL_DEVICE)")):
        p = cli("run", tmp_path / "run.yaml", "--no-progress", UHI_SIM_GL_DEVICE=value)
        assert p.returncode == 2
        assert expect in one_error_line(p.stderr)
        assert snapshot(tmp_path) == before
    ok = cli("validate", tmp_path / "run.yaml", UHI_SIM_GL_DEVICE="0")
    assert ok.returncode == 0, ok.stderr


# ------------------------------------------------------------------------------------------------
# issue 24: memory follows the valid cells; a scene that would not fit is refused in one line


def _sparse_dsm(path: Path, n: int = 20000, valid: int = 200, at: int = 9000, block=None) -> Path:
    """An n x n GeoTIFF (256 x 256 tiles, deflate, only the tiles with data stored) whose valid cells
    are one ``valid`` x ``valid`` block at row and column ``at`` (default: with a building): about
    50 KB on disk."""
    with rasterio.open(path, "w", driver="GTiff", height=n, width=n, count=1, dtype="float32", crs="EPSG:32632",
                       transform=from_origin(X0, Y0, 1.0, 1.0), nodata=-9999.0, tiled=True, blockxsize=256,
                       blockysize=256, compress="deflate", sparse_ok=True) as dst:
        h = np.full((valid, valid), 500.0, np.float32)
        h[50:60, 20:150] = 512.0
        dst.write(h if block is None else np.asarray(block, np.float32), 1, window=Window(at, at, valid, valid))
    return path


def test_a_canopy_raster_on_the_grid_of_a_cropped_dsm_file_is_read_over_the_same_window(tmp_path):
    small_project(tmp_path, configurations=2)
    _sparse_dsm(tmp_path / "dsm.tif", n=5000, at=3000)
    canopy = np.zeros((200, 200))
    canopy[100:104, 100:103] = 8.0  # 12 canopy cells
    _sparse_dsm(tmp_path / "cdsm.tif", n=5000, at=3000, block=canopy)
    cfg = yaml.safe_load((tmp_path / "run.yaml").read_text())
    cfg["configurations"][1] = {"name": "c1", "cdsm": "cdsm.tif"}
    write_config(tmp_path / "run.yaml", cfg)
    scene = prepare(load_config(tmp_path / "run.yaml"))
    assert scene.dsm.shape == (200, 200) and scene.dsm.window == (3000, 3000, 5000, 5000)
    top = scene.trees["c1"].merged
    z_top = top.vertices[top.faces[top.normals[:, 2] > 0.5]][:, :, 2]
    assert np.allclose(z_top, 508.0)  # 500 m ground + 8 m canopy: the same cells
    cx = top.vertices[:, 0]
    assert cx.min() == X0 + 3100 and cx.max() == X0 + 3103


def test_a_sparse_20000_square_dsm_validates_in_seconds_from_its_valid_cells(tmp_path):
    small_project(tmp_path, configurations=1)
    _sparse_dsm(tmp_path / "dsm.tif")
    assert (tmp_path / "dsm.tif").stat().st_size < 200_000
    tracemalloc.start()
    t0 = time.perf_counter()
    try:
        scene = prepare(load_config(tmp_path / "run.yaml"))
        seconds = time.perf_counter() - t0
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert scene.dsm.shape == (200, 200) and scene.dsm.window == (9000, 9000, 20000, 20000)
    assert scene.dsm.x0 == X0 + 9000 and scene.dsm.y0 == Y0 - 9000  # the window's own corner
    assert int(scene.dsm.valid.sum()) == 40_000
    assert seconds < 10, seconds  # 0.6 s measured on 2 cores
    assert peak < 300 * 2**20, peak  # the whole raster as float64 would be 3.2 GB
    assert ("DSM: only rows 9000..9199 and columns 9000..9199 of its 20000 x 20000 cells hold data: the run and "
            "its results cover that window (200 x 200 cells)") in scene.warnings
    for args in (["validate", "--no-gl"], ["plan", "--no-calibrate"]):
        p = cli(args[0], tmp_path / "run.yaml", *args[1:])
        assert p.returncode == 0, p.stderr
        assert "DSM 200 x 200 cells" in p.stdout


def test_a_million_tree_positions_merged_are_refused_before_they_are_built(tmp_path):
    """1,000,000 trees of the bundled 560-face model with the default strategy (orphan: merged into
    one mesh) would need about 94 GiB: validate, plan and run refuse in one line naming the estimate,
    what drives it and the way out, within seconds and before the mesh is built."""
    small_project(tmp_path, configurations=2)
    rng = np.random.default_rng(0)
    xy = np.column_stack([X0 + rng.uniform(1, 39, 1_000_000), Y0 - rng.uniform(1, 39, 1_000_000)])
    np.savetxt(tmp_path / "t.csv", np.column_stack([xy, np.full(len(xy), 500.0), np.full(len(xy), 8.0)]), fmt="%.2f",
               delimiter=",", header="x,y,z,height", comments="")
    _trees_csv((tmp_path / "t.csv").read_text())(tmp_path)
    before = snapshot(tmp_path)
    for args in (["validate", "--no-gl"], ["plan", "--no-calibrate"], ["run", "--no-progress"]):
        t0 = time.perf_counter()
        result = CliRunner().invoke(cli_group, [args[0], str(tmp_path / "run.yaml"), *args[1:]],
                                    env={"UHI_SIM_MEMORY_LIMIT": "16G"})
        assert time.perf_counter() - t0 < 60
        assert result.exit_code == 2, result.output
        line = one_error_line(result.stderr)
        assert re.fullmatch(
            r"uhi-sim: error: .*run\.yaml: the run would need about 94\.\d GiB of memory at its peak, more than the "
            r"\d+\.\d GiB available \((UHI_SIM_MEMORY_LIMIT|MemAvailable in /proc/meminfo|the cgroup's memory\.max)\); "
            r"what drives it: trees: 560,000,000 faces of tree positions, merged into one mesh \(render\.strategy is "
            r"not instanced\): 93\.9 GiB; the way out: render\.strategy: instanced \(draws "
            r"each tree model once: about 9\.\d GiB\) or a window of the DSM \(gdal_translate -projwin\), fewer trees "
            r"or configurations per run", line), line
    assert snapshot(tmp_path) == before


def test_the_memory_estimate_and_the_memory_available(tmp_path):
    # the estimate: linear in its drivers, with the measured constants (uhi_sim/memory.py)
    est = memory.estimate_peak(1_000_000, 1000, 2000, 4096 ** 2, instanced=True)
    assert est.total == (memory.BASE_BYTES + 1_000_000 * memory.CELL_BYTES + 1000 * memory.MERGED_FACE_BYTES
                         + 2000 * memory.INSTANCED_FACE_BYTES + 4096 ** 2 * memory.PIXEL_BYTES)
    assert est.trees_merged == 0 and memory.estimate_peak(0, 0, 2000, 0, instanced=False).trees_merged == 2000
    # what is available: MemAvailable (at most MemTotal), lowered by UHI_SIM_MEMORY_LIMIT
    info = dict(ln.split(":", 1) for ln in Path("/proc/meminfo").read_text().splitlines())
    total = int(info["MemTotal"].split()[0]) * 1024
    got, where = memory.available_memory()
    assert 0 < got <= total and where in ("MemAvailable in /proc/meminfo", "the cgroup's memory.max")
    assert memory.parse_size("1.5G") == 3 * 2**29 and memory.parse_size("800M") == 800 * 2**20
    # a DSM-driven refusal names the DSM's valid cells and a window as the way out
    small_project(tmp_path, configurations=1)
    result = CliRunner().invoke(cli_group, ["validate", str(tmp_path / "run.yaml"), "--no-gl"],
                                env={"UHI_SIM_MEMORY_LIMIT": "300M"})
    assert result.exit_code == 2
    line = one_error_line(result.stderr)
    assert "more than the 0.3 GiB available (UHI_SIM_MEMORY_LIMIT); what drives it: uhi-sim itself: 0.4 GiB" in line
    assert "the way out: a window of the DSM (gdal_translate -projwin)" in line
    result = CliRunner().invoke(cli_group, ["validate", str(tmp_path / "run.yaml"), "--no-gl"],
                                env={"UHI_SIM_MEMORY_LIMIT": "lots"})
    assert result.exit_code == 2
    assert one_error_line(result.stderr) == ("uhi-sim: error: UHI_SIM_MEMORY_LIMIT: 'lots' is not a size (bytes, or "
                                             "a number with K, M, G or T)")
