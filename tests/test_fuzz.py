"""Fuzzing: generated YAML and OBJ text never produce a traceback: ``load_config``, ``prepare``,
``read_obj`` and the CLI raise only :class:`~uhi_sim.errors.UhiSimError` subclasses (or succeed), and
a valid OBJ (any corner format, negative indices, polygons) gives exactly the triangles it describes."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
import yaml
from click.testing import CliRunner
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from _builders import small_project, write_config
from uhi_sim.cli import cli as cli_group
from uhi_sim.config import load_config, parse_config
from uhi_sim.errors import UhiSimError
from uhi_sim.plan import plan_views
from uhi_sim.prepare import prepare
from uhi_sim.scene.obj import read_obj
from uhi_sim.scene.triangulate import is_convex, triangulate_polygon

FUZZ = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@pytest.fixture(scope="module")
def base(tmp_path_factory) -> tuple[Path, dict]:
    folder = tmp_path_factory.mktemp("fuzz")
    cfg = small_project(folder, configurations=2)
    return folder, yaml.safe_load(cfg.read_text())


scalars = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6), st.floats(allow_nan=True),
                    st.text(max_size=12), st.sampled_from(["1h", "0h", "-2h", "2026-06-21", "2026-13-40", "UTC",
                                                           "Europe/London", "dsm.tif", "t1.obj", "c0", "1e-300",
                                                           "1min", "nan", "2026-06-21T00:00:00Z"]))
values = st.recursive(scalars, lambda c: st.lists(c, max_size=3) | st.dictionaries(st.text(max_size=8), c, max_size=3),
                      max_leaves=6)


def _paths(d, prefix=()):
    """Every key path of a nested dict/list (to pick a place to mutate)."""
    out = [prefix]
    if isinstance(d, dict):
        for k, v in d.items():
            out += _paths(v, prefix + (k,))
    elif isinstance(d, list):
        for i, v in enumerate(d):
            out += _paths(v, prefix + (i,))
    return out


def _steps(cfg) -> float:
    """Sun positions a (valid) config asks for; huge ones are skipped to keep the fuzzing fast."""
    if cfg.period is None:
        return 0
    return (cfg.period.end - cfg.period.start) / cfg.period.step


@FUZZ
@given(text=st.text(max_size=300))
def test_any_yaml_text_gives_a_config_or_a_config_error(tmp_path_factory, text):
    p = tmp_path_factory.mktemp("y") / "c.yaml"
    p.write_text(text, encoding="utf-8")
    try:
        load_config(p)
    except UhiSimError:
        pass


@FUZZ
@given(data=st.data())
def test_mutated_configs_never_raise_anything_but_uhi_sim_errors(base, data):
    folder, cfg = base
    cfg = copy.deepcopy(cfg)
    for _ in range(data.draw(st.integers(1, 3))):
        path = data.draw(st.sampled_from(_paths(cfg)))
        value = data.draw(values)
        if not path:
            continue
        parent = cfg
        for k in path[:-1]:
            parent = parent[k]
        if data.draw(st.booleans()) and isinstance(parent, dict):
            parent[data.draw(st.text(max_size=8))] = value  # an extra key next to it
        else:
            parent[path[-1]] = value
    text = yaml.safe_dump(cfg)
    p = folder / "mutated.yaml"
    p.write_text(text)
    try:
        config = load_config(p)
        assume(_steps(config) < 2000)
        plan_views(prepare(config))
    except UhiSimError:
        pass


extreme = st.one_of(st.floats(), st.sampled_from([0.0, -0.0, 5e-324, 1e-300, 1e-4, 1e300, 89.99999999, 90.0]),
                    st.integers(-2**70, 2**70))


@FUZZ
@given(pixel=extreme, wall=extreme, max_pixels=extreme, max_tile=extreme, lat=extreme, lon=extreme, alt=extreme,
       az=extreme, el=extreme, dni=extreme)
def test_extreme_numbers_never_crash_prepare(base, pixel, wall, max_pixels, max_tile, lat, lon, alt, az, el, dni):
    folder, cfg = base
    cfg = copy.deepcopy(cfg)
    cfg.pop("period")
    cfg.update(render={"pixel_size": pixel, "max_pixels": max_pixels, "max_tile": max_tile},
               mesh={"wall_angle": wall}, site={"latitude": lat, "longitude": lon, "altitude": alt},
               sun={"positions": [{"azimuth": az, "elevation": el, "dni": dni}]})
    try:
        plan_views(prepare(parse_config(cfg, base_dir=folder)))
    except UhiSimError:
        pass


number = st.one_of(st.integers(-5, 5).map(str), st.sampled_from(["0.5", "-1.25", "nan", "inf", "1e400", "x", "",
                                                                 "1/2", "#"]))
corner = st.one_of(st.integers(-12, 12).map(str),
                   st.tuples(st.integers(-12, 12), st.integers(-4, 4)).map(lambda t: f"{t[0]}/{t[1]}"),
                   st.tuples(st.integers(-12, 12), st.integers(-4, 4)).map(lambda t: f"{t[0]}//{t[1]}"),
                   st.tuples(st.integers(-12, 12), st.integers(-4, 4), st.integers(-4, 4)).map(
                       lambda t: f"{t[0]}/{t[1]}/{t[2]}"),
                   st.sampled_from(["", "/", "1/", "//", "a", "1/2/3/4", "1.5"]))
obj_line = st.one_of(
    st.lists(number, min_size=0, max_size=7).map(lambda xs: " ".join(["v", *xs])),
    st.lists(number, min_size=0, max_size=4).map(lambda xs: " ".join(["vt", *xs])),
    st.lists(number, min_size=0, max_size=4).map(lambda xs: " ".join(["vn", *xs])),
    st.lists(corner, min_size=0, max_size=6).map(lambda xs: " ".join(["f", *xs])),
    st.sampled_from(["usemtl leaves", "usemtl", "o tree", "g", "s 1", "mtllib missing.mtl", "l 1 2", "# c", "",
                     "vv 1 2 3", "\t", "f\t1 2 3"]),
    st.text(max_size=20),
)


def _read(tmp: Path, content: bytes):
    p = tmp / "f.obj"
    p.write_bytes(content)
    try:
        mesh = read_obj(p, warn=lambda m: None)
    except UhiSimError:
        return None
    assert mesh.n_faces > 0 and np.isfinite(mesh.vertices).all()
    return mesh


@FUZZ
@given(lines=st.lists(obj_line, max_size=25), newline=st.sampled_from(["\n", "\r\n", "\r"]))
def test_generated_obj_text_reads_or_gives_an_input_file_error(tmp_path_factory, lines, newline):
    _read(tmp_path_factory.mktemp("o"), newline.join(lines).encode("utf-8", "surrogatepass"))


@FUZZ
@given(content=st.binary(max_size=200))
def test_arbitrary_bytes_as_obj_give_an_input_file_error(tmp_path_factory, content):
    _read(tmp_path_factory.mktemp("b"), content)


@st.composite
def valid_obj(draw):
    """A valid OBJ (text, expected triangles): absolute or relative indices, any corner format per material."""
    n_v = draw(st.integers(3, 8))
    verts = [tuple(draw(st.integers(-50, 50)) / 4 for _ in range(3)) for _ in range(n_v)]
    lines = [f"v {x} {y} {z}" for x, y, z in verts] + ["vt 0 0", "vt 1 0", "vn 0 0 1"]
    expected = []
    for m in range(draw(st.integers(1, 2))):
        lines.append(f"usemtl m{m}")
        fmt = draw(st.sampled_from(["{v}", "{v}/{t}", "{v}//{n}", "{v}/{t}/{n}"]))
        for _ in range(draw(st.integers(1, 4))):
            ids = draw(st.lists(st.integers(0, n_v - 1), min_size=3, max_size=5))
            tokens = []
            for i in ids:
                v = -(n_v - i) if draw(st.booleans()) else i + 1  # negative = relative to the end
                t = draw(st.sampled_from(["1", "2", "-1", "-2"]))
                tokens.append(fmt.format(v=v, t=t, n=draw(st.sampled_from(["1", "-1"]))))
            lines.append("f " + " ".join(tokens))
            pts = [verts[i] for i in ids]
            p = np.array(pts, dtype=np.float64)
            ears = None if len(pts) == 3 or is_convex(p) else triangulate_polygon(p)
            if ears is not None:  # non-convex: triangulated (tested on its own in test_mesh.py)
                expected += [tuple(pts[i] for i in t) for t in ears]
            else:
                expected.append((pts[0], pts[1], pts[2]))
                expected += [(pts[j], pts[0], pts[j - 1]) for j in range(3, len(pts))]  # PyWavefront's fan
    return "\n".join(lines) + "\n", expected


def _canonical(tri) -> tuple:
    """A triangle up to a cyclic rotation (the winding is kept)."""
    tri = [tuple(float(c) for c in p) for p in tri]
    k = tri.index(min(tri))
    return tuple(tri[k:] + tri[:k])


@FUZZ
@given(case=valid_obj())
def test_valid_obj_gives_exactly_its_triangles(tmp_path_factory, case):
    text, expected = case
    mesh = _read(tmp_path_factory.mktemp("v"), text.encode())
    assert mesh is not None, text
    assert sorted(map(_canonical, mesh.triangles)) == sorted(map(_canonical, expected))


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(lines=st.lists(obj_line, max_size=15))
def test_cli_validate_on_generated_obj_files_exits_0_or_2(base, lines):
    folder, cfg = base
    (folder / "gen.obj").write_text("\n".join(lines) + "\n", encoding="utf-8", errors="surrogatepass")
    cfg = copy.deepcopy(cfg)
    cfg["configurations"][1]["obj"] = ["gen.obj"]
    write_config(folder / "gen.yaml", cfg)
    result = CliRunner().invoke(cli_group, ["validate", str(folder / "gen.yaml"), "--no-gl"])
    assert result.exit_code in (0, 2), result.output
    assert result.exception is None or isinstance(result.exception, SystemExit), result.exception
    if result.exit_code == 2:
        assert len(result.stderr.strip().splitlines()) == 1 and result.stderr.startswith("uhi-sim: error: ")


def test_parse_config_rejects_non_mappings():
    for data in (None, [], "name: x", 3):
        with pytest.raises(UhiSimError, match="must be a YAML mapping"):
            parse_config(data)
