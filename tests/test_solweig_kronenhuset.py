"""``python -m benchmarks.solweig_kronenhuset`` (SOLWEIG itself on the Kronenhuset day): its error
statistics, how it reads SOLWEIG's GeoTIFFs at the station and pairs hours, the clean skip without
the data, and (slow, with the data and solweig) the numbers of the committed run.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import rasterio
from click.testing import CliRunner
from rasterio.transform import from_origin

from benchmarks import solweig_kronenhuset as sk


def test_error_stats_known_values():
    s = sk.error_stats(pd.Series([1.0, 3.0, np.nan]), pd.Series([0.0, 0.0, 5.0]))
    assert s == {"rmse": pytest.approx(np.sqrt(5.0)), "mae": 2.0, "bias": 2.0, "hours": 2}  # the NaN hour left out
    assert sk.error_stats(pd.Series([2.0, 4.0]), pd.Series([3.0, 5.0]))["bias"] == -1.0  # model - measured


def test_station_series_reads_the_station_cell_by_the_met_rows_hour(tmp_path):
    (tmp_path / "kdown").mkdir()
    for hour, value in ((7, 32.0), (15, 239.0)):
        grid = np.zeros((60, 130), np.float32)
        grid[sk.STATION] = value
        grid[sk.STATION[0], sk.STATION[1] + 1] = -1.0  # the neighbour is not read
        with rasterio.open(tmp_path / "kdown" / f"kdown_20051007_{hour:02d}07.tif", "w", driver="GTiff", height=60,
                           width=130, count=1, dtype="float32", transform=from_origin(0, 60, 1, 1)) as dst:
            dst.write(grid, 1)
    s = sk.station_series(tmp_path, ("kdown",))
    assert list(s.index) == [7, 15] and list(s["kdown"]) == [32.0, 239.0]


def _measured(hours) -> pd.DataFrame:
    cols = [obs for obs, _ in sk.COMPONENTS] + list(sk.LATERAL) + ["Ta"]
    return pd.DataFrame({c: [float(h) for h in hours] for c in cols}, index=pd.Index(hours, name="hour"))


def test_hourly_table_pairs_measured_hour_h_with_met_row_h():
    hours = list(range(7, 19))
    measured = _measured(hours)
    model = pd.DataFrame({name: [h + 1.0 for h in range(24)] for _, name in sk.COMPONENTS} | {"shadow": 0.0},
                         index=pd.Index(range(24), name="hour"))  # the met file's 24 rows
    table = sk.hourly_table(model, measured)
    assert list(table["hour"]) == hours
    assert (table["kdown_model"] - table["kdown_measured"] == 1.0).all()  # row h beside hour h, not h +- 1
    assert (table["Kw_measured"] == table["hour"]).all()
    stats = sk.statistics(table)
    assert stats["Ldown"]["07-18"] == {"rmse": 1.0, "mae": 1.0, "bias": 1.0, "hours": 12}
    assert stats["Tmrt"][sk.WITHOUT_07]["hours"] == 11


def test_skips_cleanly_without_the_data(tmp_path):
    res = CliRunner().invoke(sk.command, ["--data", str(tmp_path / "absent"), "--out", str(tmp_path / "out")])
    assert res.exit_code == 0
    assert "skipped" in res.output and "absent" in res.output and res.output.count("\n") == 1
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
@pytest.mark.realdata
@pytest.mark.skipif(sk.find_data() is None, reason="Kronenhuset data absent")
def test_solweig_isotropic_day_at_the_station(tmp_path):
    """SOLWEIG 0.1.0b96's isotropic run (the committed result file): the values it gave here, to 1 W m-2."""
    pytest.importorskip("solweig")
    res = sk.run_bench(sk.find_data(), tmp_path, ("isotropic",), echo=lambda *a: None)
    stats = res["stats"]["isotropic"]
    assert stats["Kdown"]["07-18"]["rmse"] == pytest.approx(46.8, abs=1.0)
    assert stats["Ldown"]["07-18"]["bias"] == pytest.approx(39.7, abs=1.0)
    assert stats["Lup"][sk.WITHOUT_07]["rmse"] == pytest.approx(12.9, abs=1.0)
    assert stats["Lup"][sk.WITHOUT_07]["bias"] == pytest.approx(9.0, abs=1.0)
    sunlit = [h["hour"] for h in res["hourly"]["isotropic"] if h["shadow_model"] == 1 and h["kdown_model"] > 0]
    assert sunlit == [15]  # the station's sun: hour 15 only (measured: 15 and 16)
    assert (tmp_path / "station.csv").is_file() and (tmp_path / "solweig_kronenhuset.json").is_file()
