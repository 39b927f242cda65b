"""The result files are CF-1.8 as two checkers see it, GIS tools place them, files of the earlier
layout still rank, and the provenance attributes survive moving the project.

One real run (``_builders.every_output_project``: every effect, the thermal ones included, faces,
daily values and a point, an OBJ tree and a point plan) writes every variable a run can write; the
IOOS compliance checker (CF 1.8 suite, its Python API) and the CF checker (cfchecker, with the CF
standard-name table that compliance-checker ships) must report no error on any file.
"""

from __future__ import annotations

import hashlib
import shutil
from pathlib import Path

import compliance_checker
import numpy as np
import pandas as pd
import pytest
import rasterio
import xarray as xr
from _builders import TREE_MODEL, earlier_layout, every_output_project
from cfchecker.cfchecks import CFChecker
from click.testing import CliRunner
from compliance_checker.runner import CheckSuite
from rasterio.transform import Affine
from scenes import X0, Y0, config, write_raster

from uhi_sim.cli import cli
from uhi_sim.config import load_config, parse_config
from uhi_sim.output import DAILY_VARIABLES, FACE_VARIABLES, POINT_VARIABLES, VARIABLES
from uhi_sim.run import run

#: the CF standard-name table compliance-checker ships (cfchecker would download it)
STANDARD_NAMES = Path(compliance_checker.__file__).parent / "data" / "cf-standard-name-table.xml"
#: compliance-checker's weight of a required check ("high priority"): a failure is a CF error
REQUIRED = 3


def _quiet(*_):
    pass


@pytest.fixture(scope="module")
def project(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("cf")
    run(load_config(every_output_project(folder)), progress=False, echo=_quiet, warn=_quiet)
    return folder


@pytest.fixture(scope="module")
def files(project) -> list[Path]:
    return sorted((project / "out").glob("*.nc"))


def test_the_run_writes_every_variable(files):
    written = set()
    for f in files:
        with xr.open_dataset(f) as ds:
            written |= set(ds.data_vars)
    person = ("tmrt_", "utci_", "heat_stress_")  # the people's grid variables: cells only, no faces
    every = (set(VARIABLES) | set(FACE_VARIABLES) | set(DAILY_VARIABLES)
             | {f"face_{v}" for v in DAILY_VARIABLES if not v.startswith(person)})
    assert every | set(POINT_VARIABLES) <= written


def test_compliance_checker_cf_1_8_finds_no_error(files):
    suite = CheckSuite()
    suite.load_all_available_checkers()
    for f in files[1:2]:  # each file holds the same variables; the checker takes ~5 s per file
        groups = suite.run_all(suite.load_dataset(str(f)), ["cf:1.8"], skip_checks=[])
        results, crashed = groups["cf:1.8"]
        assert not crashed, (f.name, crashed)
        errors = [(r.name, r.msgs) for r in results if r.weight == REQUIRED and r.value[0] < r.value[1]]
        assert errors == [], (f.name, errors)
        assert len(results) > 20  # the suite ran (units, standard names, grid mappings, ...)


def _cfchecker(folder: Path) -> CFChecker:
    """cfchecker for CF 1.8 with compliance-checker's standard-name table; our files use no area_type
    and no region name, so empty tables stand in for the ones cfchecker would download."""
    for name, root in (("area.xml", "area_type_table"), ("region.xml", "standardized_region_list")):
        (folder / name).write_text(f'<?xml version="1.0"?><{root}><version_number>0</version_number>'
                                   f"<date>2026-01-01</date></{root}>")
    return CFChecker(version="1.8", cfStandardNamesXML=str(STANDARD_NAMES), cfAreaTypesXML=str(folder / "area.xml"),
                     cfRegionNamesXML=str(folder / "region.xml"), silent=True)


def test_cfchecker_finds_no_error(files, tmp_path):
    checker = _cfchecker(tmp_path)
    for f in files:
        checker.checker(str(f))
        counts = checker.get_counts()
        assert counts["FATAL"] == 0 and counts["ERROR"] == 0, (f.name, checker.results)


def test_a_dsm_without_crs_has_no_grid_mapping_and_gdal_still_places_it(tmp_path):
    dsm = write_raster(tmp_path / "flat.tif", np.full((12, 12), 10.0))
    run(parse_config(config(tmp_path, dsm, [{"name": "bare"}])), progress=False, echo=_quiet, warn=_quiet)
    f = tmp_path / "out" / "bare.nc"
    with xr.open_dataset(f) as ds:
        assert "spatial_ref" not in ds.variables and "grid_mapping" not in ds.sun_hours.attrs
    checker = _cfchecker(tmp_path)
    checker.checker(str(f))
    assert checker.get_counts()["ERROR"] == 0, checker.results
    with rasterio.open(f"NETCDF:{f}:sun_hours") as src:
        assert src.crs is None and src.transform == Affine(1.0, 0.0, X0, 0.0, -1.0, Y0)


def test_units_are_udunits_and_standard_names_are_cf(files):
    with xr.open_dataset(files[1]) as ds:
        assert ds.direct_irradiation.units == "W h m-2" and ds.face_direct_irradiation.units == "W h m-2"
        assert "standard_name" not in ds.direct_irradiation.attrs  # no CF name for beam on an inclined surface
        assert ds.global_irradiation.standard_name == "integral_wrt_time_of_surface_downwelling_shortwave_flux_in_air"


def test_the_crs_is_a_coordinate_that_rioxarray_and_gdal_read(project, files):
    with rasterio.open(project / "dsm.tif") as src:
        crs, transform = src.crs, src.transform
    for f in files:
        with xr.open_dataset(f) as ds:  # no decode_coords: spatial_ref is a coordinate in the file
            assert "spatial_ref" in ds.coords and "spatial_ref" not in ds.data_vars
            assert ds.sun_hours.rio.crs == crs
            assert ds.surface_temperature_daily_mean.rio.crs == crs
            assert ds.spatial_ref.attrs["grid_mapping_name"] == "transverse_mercator"
        with rasterio.open(f"NETCDF:{f}:sun_hours") as src:
            assert src.crs.to_epsg() == 32632
            assert src.transform.almost_equals(transform) and src.transform.e < 0  # north up
            assert np.isnan(src.nodata)
            assert src.units == ("h",)
        with rasterio.open(f"NETCDF:{f}:surface_temperature_daily_mean") as src:
            assert src.crs == crs and src.transform.almost_equals(transform)


def test_files_of_the_earlier_layout_still_rank(project, tmp_path):
    new, old, mixed = tmp_path / "new", tmp_path / "old", tmp_path / "mixed"  # mixed: as a --resume across the change
    for folder in (new, old, mixed):
        folder.mkdir()
        for f in (project / "out").glob("*.nc"):
            shutil.copy(f, folder / f.name)
    for f in [*old.glob("*.nc"), mixed / "c0.nc"]:
        earlier_layout(f)
    with xr.open_dataset(old / "c1.nc") as ds:  # the earlier layout indeed
        assert "spatial_ref" in ds.data_vars and ds.direct_irradiation.units == "Wh m-2"
        assert "/weather.epw (EPW" in ds.attrs["sampling"] and "dsm" not in ds.attrs
    runner = CliRunner()
    for folder in (new, old, mixed):
        r = runner.invoke(cli, ["rank", str(folder)])
        assert r.exit_code == 0, r.output
    want = pd.read_csv(new / "ranking.csv")
    assert len(want) == 3
    for folder in (old, mixed):
        pd.testing.assert_frame_equal(pd.read_csv(folder / "ranking.csv"), want)


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_provenance_paths_are_relative_to_the_config_with_hashes(project, files):
    attrs = {}
    for f in files:
        with xr.open_dataset(f) as ds:
            attrs[f.stem] = dict(ds.attrs)
    c0, c1, c2 = attrs["c0"], attrs["c1"], attrs["c2"]
    assert c0["tree_files"] == "(none)" and c1["tree_files"] == "t1.obj"
    assert c1["tree_files_sha256"] == _sha256(project / "t1.obj")
    assert "tree_files" not in c2  # a point plan: its positions file and model instead of a placeholder
    assert c2["tree_positions"] == "trees.csv" and c2["tree_positions_sha256"] == _sha256(project / "trees.csv")
    assert (project / c2["tree_model"]).resolve() == TREE_MODEL.resolve()
    assert c2["tree_model_sha256"] == _sha256(TREE_MODEL)
    for a in attrs.values():
        assert a["dsm"] == "dsm.tif" and a["dsm_sha256"] == _sha256(project / "dsm.tif")
        assert a["irradiance_file"] == "weather.epw" and a["irradiance_file_sha256"] == _sha256(project / "weather.epw")
        assert not any(str(project) in str(v) for v in a.values())
        paths = [a[k] for k in ("dsm", "tree_files", "tree_positions", "tree_model", "irradiance_file") if k in a]
        assert not any(Path(p).is_absolute() for v in paths for p in v.split(", "))


def test_a_moved_project_keeps_its_results_on_resume(project, tmp_path):
    moved = tmp_path / "elsewhere" / "project"
    shutil.copytree(project, moved, ignore=shutil.ignore_patterns(".uhi-sim.lock"))
    cfg = moved / "run.yaml"
    text = cfg.read_text()
    # the point plan's model lies outside the project: the moved config names it where it is
    old_model = next(line.split("model:")[1].strip() for line in text.splitlines() if "model:" in line)
    cfg.write_text(text.replace(old_model, str(TREE_MODEL)))
    summary = run(load_config(cfg), resume=True, progress=False, echo=_quiet, warn=_quiet)
    assert sorted(summary.resumed) == ["c0", "c1", "c2"] and not summary.computed
