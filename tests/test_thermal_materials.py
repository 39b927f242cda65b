"""Materials (uhi_sim.thermal.materials): SOLWEIG's parameters JSON as a UMEP user has it, the
defaults it gives, YAML overrides, and land-cover codes mapped to faces with errors naming the cells."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from benchmarks._common import GOTHENBURG
from uhi_sim.errors import ConfigError, InputFileError
from uhi_sim.thermal.materials import (
    DEFAULT_MATERIALS,
    WALL_CODE,
    face_materials,
    override_materials,
    read_solweig_parameters,
)

PARAMETERS = GOTHENBURG / "parametersforsolweig_KR.json"
needs_file = pytest.mark.skipif(not PARAMETERS.is_file(), reason="Gothenburg data absent")


def _minimal(path, **drop):
    """A two-class parameters file in SOLWEIG's layout (values of its dark asphalt and brick wall)."""
    data = {
        "Names": {"Value": {"1": "Dark_asphalt", "100": "Brick_wall"}},
        "Albedo": {"Effective": {"Value": {"Dark_asphalt": 0.18}}, "Material": {"Value": {"Brick_wall": 0.2}}},
        "Emissivity": {"Value": {"Dark_asphalt": 0.95, "Brick_wall": 0.9}},
        "Heat capacity": {"Value": {"Dark_asphalt": 1940000.0, "Brick_wall": -9999.0}},
        "Density": {"Value": {"Dark_asphalt": -9999.0, "Brick_wall": 1700}},
        "Specific_heat": {"Value": {"Dark_asphalt": -9999.0, "Brick_wall": 800}},
        "Thermal_conductivity": {"Value": {"Dark_asphalt": 0.83, "Brick_wall": 0.84}},
        "Wall_thickness": {"Value": {"Brick_wall": 0.1}},
    }
    for section, name in drop.items():
        del data[section.replace("_", " ") if section == "Heat_capacity" else section]["Value"][name]
    path.write_text(json.dumps(data))
    return path


@needs_file
@pytest.mark.realdata
def test_reader_gives_the_defaults_from_solweigs_own_file():
    table = read_solweig_parameters(PARAMETERS)
    assert sorted(table) == [0, 1, 2, 3, 4, 5, 6, 7, 99, 100, 101, 102]
    assert table == dict(DEFAULT_MATERIALS)
    asphalt = table[1]
    assert (asphalt.albedo, asphalt.emissivity, asphalt.conductivity, asphalt.heat_capacity) == (0.18, 0.95, 0.83,
                                                                                               1.94e6)
    assert table[100].heat_capacity == 1700 * 800 and table[100].depth == 0.1
    assert table[2].inner == table[WALL_CODE].inner == "indoor" and table[7].inner == "water"
    assert table[3] == replace(table[5], name="Grass under evergreen trees")


def test_reader_on_a_minimal_file(tmp_path):
    table = read_solweig_parameters(_minimal(tmp_path / "p.json"))
    assert sorted(table) == [1, 100]
    assert table[1] == DEFAULT_MATERIALS[1] and table[100] == DEFAULT_MATERIALS[100]


def test_reader_errors_name_the_key_and_the_file(tmp_path):
    path = _minimal(tmp_path / "p.json", Emissivity="Dark_asphalt")
    with pytest.raises(InputFileError, match=r"p\.json: missing key 'Emissivity\.Value\.Dark_asphalt'"):
        read_solweig_parameters(path)
    path = _minimal(tmp_path / "q.json", Density="Brick_wall")
    with pytest.raises(InputFileError, match=r"q\.json: missing key 'Density\.Value\.Brick_wall'"):
        read_solweig_parameters(path)
    (tmp_path / "bad.json").write_text("{\n  'Names': 1}")
    with pytest.raises(InputFileError, match=r"bad\.json:2: not valid JSON"):
        read_solweig_parameters(tmp_path / "bad.json")
    with pytest.raises(InputFileError, match="missing key 'Names'"):
        (tmp_path / "empty.json").write_text("{}")
        read_solweig_parameters(tmp_path / "empty.json")
    with pytest.raises(InputFileError, match="none.json: cannot read"):
        read_solweig_parameters(tmp_path / "none.json")


def test_ground_columns_reach_several_diurnal_damping_depths():
    for m in DEFAULT_MATERIALS.values():
        if m.inner == "deep":
            assert m.depth >= 5 * m.damping_depth(), m.name


def test_overrides_change_only_the_named_fields():
    table = override_materials(DEFAULT_MATERIALS, {
        "Dark_asphalt": {"albedo": 0.3, "layers": [0.01, 0.02, 0.07]},
        "99": {"emissivity": 0.8, "conductivity": 0.5, "heat_capacity": 1.0e6, "inner_temperature": 24.0}})
    assert table[1] == replace(DEFAULT_MATERIALS[1], albedo=0.3, layers=(0.01, 0.02, 0.07), depth=pytest.approx(0.1))
    assert table[WALL_CODE] == replace(DEFAULT_MATERIALS[WALL_CODE], emissivity=0.8, conductivity=0.5,
                                       heat_capacity=1.0e6, inner_temperature=24.0)
    assert all(table[c] == DEFAULT_MATERIALS[c] for c in DEFAULT_MATERIALS if c not in (1, WALL_CODE))


def test_override_errors_name_the_key():
    with pytest.raises(ConfigError, match=r"thermal\.materials\.Asphalt: unknown material; choose among .*Dark_asphalt"):
        override_materials(DEFAULT_MATERIALS, {"Asphalt": {"albedo": 0.2}})
    with pytest.raises(ConfigError, match=r"thermal\.materials\.Water\.colour: unknown field; choose among albedo"):
        override_materials(DEFAULT_MATERIALS, {"Water": {"colour": 1}})
    with pytest.raises(ConfigError, match=r"thermal\.materials\.Bare_soil: albedo must be in \[0, 1\], got 1.5"):
        override_materials(DEFAULT_MATERIALS, {"Bare_soil": {"albedo": 1.5}})
    with pytest.raises(ConfigError, match=r"Bare_soil: layers must be a non-empty list of thicknesses > 0"):
        override_materials(DEFAULT_MATERIALS, {"Bare_soil": {"layers": [0.1, -0.1]}})


def test_face_materials_maps_codes_to_indices():
    codes = np.array([5, 1, 1, 99, 7, 5])
    index, materials = face_materials(codes, DEFAULT_MATERIALS)
    assert [m.name for m in materials] == ["Dark_asphalt", "Grass_unmanaged", "Water", "Walls"]
    assert [materials[i].name for i in index] == [DEFAULT_MATERIALS[c].name for c in codes]
    index_f, _ = face_materials(codes.astype(np.float32), DEFAULT_MATERIALS)
    np.testing.assert_array_equal(index_f, index)


def test_unknown_codes_name_the_codes_and_cells():
    codes = np.array([1.0, 9.0, 5.0, np.nan, 9.0, 9.0, 9.0, 9.0, 9.0])
    cells = np.array([[0, 0], [0, 1], [1, 0], [1, 1], [2, 0], [2, 1], [3, 0], [3, 1], [4, 4]])
    with pytest.raises(InputFileError,
                       match=r"lc\.tif: unknown land-cover code\(s\) 9, NaN at \(row, col\) \(0, 1\), \(1, 1\), "
                             r"\(2, 0\), \(2, 1\), \(3, 0\) and 2 more; known codes: 0, 1, 2"):
        face_materials(codes, DEFAULT_MATERIALS, cells, source="lc.tif")
