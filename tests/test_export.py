"""``uhi-sim export DIR --format geotiff``: one Cloud-Optimised GeoTIFF per configuration and grid
variable, read back with rasterio and compared with the NetCDF (values, CRS, transform, units,
descriptions); bad input is one line and exit status 2."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import rasterio
import xarray as xr
from _builders import cli, earlier_layout, every_output_project, one_error_line
from click.testing import CliRunner

from uhi_sim import cli as commands
from uhi_sim.areas import Grid
from uhi_sim.config import load_config
from uhi_sim.export import band_labels, grid_variables, write_cog
from uhi_sim.output import DAILY_VARIABLES, VARIABLES
from uhi_sim.run import run
from uhi_sim.runfolder import MANIFEST_NAME, replacing


def _quiet(*_):
    pass


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """A run with every effect (``every_output_project``), exported through the real command."""
    folder = tmp_path_factory.mktemp("export")
    run(load_config(every_output_project(folder)), progress=False, echo=_quiet, warn=_quiet)
    r = cli("export", str(folder / "out"), "--format", "geotiff")
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == f"{3 * (len(VARIABLES) + len(DAILY_VARIABLES))} files written to {folder / 'out' / 'geotiff'}"
    return folder


def test_every_grid_variable_reads_back_as_in_the_netcdf(exported):
    out = exported / "out"
    with rasterio.open(exported / "dsm.tif") as src:
        dsm_crs, dsm_transform = src.crs, src.transform
    expected = set()
    for nc in sorted(out.glob("*.nc")):
        with xr.open_dataset(nc) as ds:
            variables = grid_variables(ds)
            assert set(variables) == set(VARIABLES) | set(DAILY_VARIABLES)
            for v in variables:
                name = f"{nc.stem}__{v}.tif"
                expected.add(name)
                var = ds[v]
                values = var.values.reshape((-1,) + var.shape[-2:])  # bands: the leading dimensions in C order
                with rasterio.open(out / "geotiff" / name) as src:
                    assert src.tags(ns="IMAGE_STRUCTURE")["LAYOUT"] == "COG"
                    assert src.crs == dsm_crs == ds[v].rio.crs
                    assert src.transform == dsm_transform
                    assert src.dtypes[0] == "float32" and np.isnan(src.nodata)
                    got = src.read()
                    np.testing.assert_array_equal(got, values)  # NaN where the NetCDF has NaN
                    assert np.isnan(got).any()  # the DSM's nodata cell
                    assert src.units == (var.attrs["units"],) * len(values)
                    assert src.tags(1)["units"] == var.attrs["units"]
                    assert src.tags(1)["long_name"] == var.attrs["long_name"]
                    assert src.tags()["configuration"] == nc.stem and src.tags()["variable"] == v
                    if var.dims[0] == "day" and var.ndim == 3:  # one band per day
                        assert src.count == ds.sizes["day"] == 1
                        assert src.descriptions == tuple(band_labels(ds, v)) == ("day 2026-06-15T00:00:00Z",)
                    elif var.dims[:-2] == ("utci_category",):  # one band per heat-stress category
                        assert src.descriptions == ("utci_category moderate", "utci_category strong",
                                                    "utci_category very_strong", "utci_category extreme")
                    elif var.ndim == 4:  # per day and category
                        assert src.count == 4 and src.descriptions[1] == "day 2026-06-15T00:00:00Z, utci_category strong"
                    else:
                        assert src.count == 1 and src.descriptions == (var.attrs["long_name"],)
                    if "standard_name" in var.attrs:
                        assert src.tags(1)["standard_name"] == var.attrs["standard_name"]
    assert {p.name for p in (out / "geotiff").iterdir()} == expected  # no temporary left behind
    manifest = json.loads((out / MANIFEST_NAME).read_text())["files"]
    assert all(manifest[f"geotiff/{n}"]["sha256"] for n in expected)


def test_a_result_of_the_earlier_layout_exports_with_udunits(exported, tmp_path):
    shutil.copy(exported / "out" / "c1.nc", tmp_path / "c1.nc")
    earlier_layout(tmp_path / "c1.nc")
    r = CliRunner().invoke(commands.cli, ["export", str(tmp_path)])
    assert r.exit_code == 0, r.output
    with rasterio.open(tmp_path / "geotiff" / "c1__direct_irradiation.tif") as src, \
            rasterio.open(exported / "dsm.tif") as dsm:
        assert src.units == ("W h m-2",) and src.crs == dsm.crs and src.transform == dsm.transform


def test_a_large_grid_is_tiled_with_overviews_and_several_bands_are_described(tmp_path):
    grid = Grid((1100, 900), 690000.0, 5336040.0, 1.0, rasterio.crs.CRS.from_epsg(32632).to_wkt())
    data = np.random.default_rng(1).random((2, 1100, 900), dtype=np.float32)
    data[:, :10, :10] = np.nan
    path = write_cog(tmp_path / "x.tif", data, grid, "degC", "a quantity", ["day a", "day b"], {"run": "r"},
                     {"standard_name": "surface_temperature"})
    with rasterio.open(path) as src:
        assert src.block_shapes == [(512, 512)] * 2 and src.overviews(1) == [2, 4]
        assert src.descriptions == ("day a", "day b") and src.tags(2)["band"] == "day b"
        np.testing.assert_array_equal(src.read(), data)
        assert src.crs.to_epsg() == 32632 and src.transform == grid.affine


def test_a_failed_write_leaves_the_older_file_and_no_temporary(tmp_path):
    path = tmp_path / "a.tif"
    path.write_bytes(b"older")
    with pytest.raises(ZeroDivisionError):
        with replacing(path) as tmp:
            tmp.write_bytes(b"half")
            1 / 0
    assert path.read_bytes() == b"older" and [p.name for p in tmp_path.iterdir()] == ["a.tif"]


def test_exports_of_results_no_longer_there_are_removed(exported, tmp_path):
    out = exported / "out"
    (out / "c2.nc").rename(tmp_path / "c2.nc")
    try:
        r = CliRunner().invoke(commands.cli, ["export", str(out)])  # geotiff is the default
        assert r.exit_code == 0, r.output
        assert not list((out / "geotiff").glob("c2__*")) and list((out / "geotiff").glob("c1__*"))
    finally:
        (tmp_path / "c2.nc").rename(out / "c2.nc")


@pytest.mark.parametrize("args, needle", [
    (["{empty}"], "no uhi-sim results (*.nc) in this folder"),
    (["{missing}"], "no such results folder"),
    (["{empty}", "--format", "shapefile"], "--format 'shapefile': unknown format; choose from: geotiff"),
], ids=["no-results", "no-folder", "unknown-format"])
def test_bad_input_is_one_line_exit_2(tmp_path, args, needle):
    (tmp_path / "empty").mkdir()
    r = CliRunner().invoke(commands.cli, ["export", *(a.format(empty=tmp_path / "empty", missing=tmp_path / "missing")
                                                      for a in args)])
    assert r.exit_code == 2
    assert needle in one_error_line(r.stderr)
    assert not (tmp_path / "empty" / "geotiff").exists()
