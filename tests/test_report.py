"""The pictures and the report a person reads without help.

Maps: the period in its own time zone in the title, offsets from the grid's corner on the axes (m, or
km from 2 km across, at most five ticks), a scale bar and a north arrow on every map, no map of the
baseline minus itself, the sky view factor and global irradiation when the results hold them.
Ranking charts: one row per metric and a panel per region, each bar the change against the baseline
in the metric's unit. ``report.html``: written by the run and again by ``uhi-sim report DIR``, in the
folder's manifest, self-contained (every image a data URI, nothing fetched), every text escaped; in
headless Chromium every image loads and every ranking table is there.
"""

from __future__ import annotations

import base64
import json
import re
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import xarray as xr
import yaml
from matplotlib.backends.backend_agg import FigureCanvasAgg
from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar

from _builders import X0, Y0, cli, small_project
from uhi_sim.config import load_config
from uhi_sim.maps import HEAT_PANELS, RUN_PANELS, map_figure, metric_rows, nice_length, period_text, read_maps
from uhi_sim.maps import ranking_figure as ranking_chart
from uhi_sim.ranking import rank_table
from uhi_sim.report import RECORD_NAME, REPORT_NAME
from uhi_sim.run import run
from uhi_sim.runfolder import read_manifest, remove_run_products, sha256_file

try:
    from selenium import webdriver
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service
except ImportError:  # the test extra
    webdriver = None

PERIOD = {"period_start": "2026-06-14T23:00:00+00:00", "period_end": "2026-06-21T23:00:00+00:00",
          "period_step": "P0DT1H0M0S", "time_reference": "UTC"}


def _results(folder: Path, shape=(20, 30), cell=1.0, variables=("sun_hours", "direct_irradiation"),
             names=("baseline", "park", "street"), north=0.0) -> Path:
    """Result-like files (the variables, x/y at cell centres, the period's attributes) without a run."""
    folder.mkdir(parents=True, exist_ok=True)
    rows, cols = shape
    x = 530000.0 + cell * (np.arange(cols) + 0.5)
    y = 181000.0 + cell * (rows - np.arange(rows) - 0.5)
    for k, name in enumerate(names):
        data = {v: (("y", "x"), np.full(shape, 10.0 - k, np.float32) * (0.1 if v == "sky_view_factor" else 1))
                for v in variables}
        ds = xr.Dataset(data, coords={"x": x, "y": y},
                        attrs={"run": "t", "configuration": name, "grid_north_offset_deg": north, **PERIOD})
        ds.to_netcdf(folder / f"{name}.nc")
    return folder


def _maps(ax_list):
    return [ax for ax in ax_list if ax.axison]


def test_period_is_shown_in_its_own_time_zone():
    assert period_text(PERIOD, "Europe/London") == ("15 Jun 2026 00:00 BST to 22 Jun 2026 00:00 BST Europe/London, "
                                                    "1 h steps")
    half = {**PERIOD, "period_step": "P0DT0H30M0S"}
    assert period_text(half) == "14 Jun 2026 23:00 to 21 Jun 2026 23:00 UTC, 30 min steps"  # default: UTC
    assert period_text({"period": "design-sun positions", "sun_positions": 3}) == "3 design-sun positions"


def test_scale_bar_length_is_one_two_or_five_times_a_power_of_ten():
    assert [nice_length(s) for s in (200.0, 1000.0, 3000.0, 45.0, 7.0)] == [20.0, 200.0, 500.0, 5.0, 1.0]


def test_maps_have_period_scale_bar_north_arrow_and_no_baseline_minus_baseline(tmp_path):
    folder = _results(tmp_path, variables=("sun_hours", "direct_irradiation", "sky_view_factor", "global_irradiation"))
    fig = map_figure(read_maps(folder, None, RUN_PANELS), RUN_PANELS, RUN_PANELS[1], timezone="Europe/London")
    FigureCanvasAgg(fig).draw()
    assert "15 Jun 2026 00:00 BST to 22 Jun 2026 00:00 BST Europe/London" in fig._suptitle.get_text()
    maps = _maps(fig.axes[:15])  # 5 rows x 3 columns, then the colour bars
    titles = [ax.get_title() for ax in maps]
    assert len(maps) == 4 * 3 + 2  # four variables per configuration, two changes: none of the baseline
    assert not any(t.startswith("baseline - baseline") for t in titles)
    assert "park: sky view factor" in titles and "street: global irradiation" in titles
    assert "park - baseline: direct irradiation" in titles
    for ax in maps:
        bars = [a for a in ax.artists if isinstance(a, AnchoredSizeBar)]
        assert len(bars) == 1 and bars[0].get_gid() == "scale bar"
        assert bars[0].txt_label.get_text() == "5 m"  # a fifth of 30 m, rounded down to 1, 2 or 5
        assert any(t.get_gid() == "north arrow" for t in ax.texts)
    # the axes: metres from the south-west corner, a few ticks, labels only on the outer maps
    bottom = maps[-1]
    labels = [t.get_text() for t in bottom.get_xticklabels() if t.get_visible() and t.get_text()]
    assert labels[0] == "0" and 2 <= len(labels) <= 5 and bottom.get_xlabel() == "east [m]"
    assert not any(t.get_text() for t in maps[0].get_xticklabels() if t.get_visible())  # shared below


def test_a_city_sized_grid_is_labelled_in_km_and_the_arrow_points_to_true_north(tmp_path):
    folder = _results(tmp_path, shape=(30, 30), cell=100.0, names=("baseline", "plan"), north=20.0)
    fig = map_figure(read_maps(folder, None, RUN_PANELS), RUN_PANELS, RUN_PANELS[1])
    FigureCanvasAgg(fig).draw()
    ax = _maps(fig.axes[:6])[-1]  # 3 rows x 2 columns, then the colour bars
    assert ax.get_xlabel() == "east [km]" and ax.get_xlim() == pytest.approx((0.0, 3.0))
    assert [t.get_text() for t in ax.get_xticklabels() if t.get_text()][:2] == ["0", "1"]
    assert [a for a in ax.artists if isinstance(a, AnchoredSizeBar)][0].txt_label.get_text() == "500 m"
    arrow = next(t for t in ax.texts if t.get_gid() == "north arrow")
    (x1, y1), (x0, y0) = arrow.xy, arrow.xyann  # tip, tail [axes fraction]
    assert np.degrees(np.arctan2(x1 - x0, y1 - y0)) == pytest.approx(20.0)  # clockwise from the grid's y


def test_heat_maps_get_the_same_treatment(tmp_path):
    folder = _results(tmp_path, variables=("surface_temperature_mean", "surface_temperature_max"),
                      names=("baseline", "park"))
    fig = map_figure(read_maps(folder, None, HEAT_PANELS), HEAT_PANELS, HEAT_PANELS[0], delta_unit="K",
                     timezone="Europe/London")
    titles = [ax.get_title() for ax in _maps(fig.axes[:6])]
    assert titles == ["baseline: mean surface temperature", "park: mean surface temperature",
                      "baseline: highest surface temperature", "park: highest surface temperature",
                      "park - baseline: mean surface temperature"]
    assert "Europe/London" in fig._suptitle.get_text()


def _table(values: dict[str, float], sun: dict[str, float] | None = None) -> pd.DataFrame:
    return rank_table([{"name": n, "mean_sun_hours_h": (sun or {}).get(n, 50.0), "mean_direct_irradiation_Wh_m2": v}
                       for n, v in values.items()])


def test_the_ranking_chart_has_a_row_per_metric_and_the_change_in_each_unit():
    whole = _table({"baseline": 200.0, "park": 194.0, "street": 199.0}, {"baseline": 50.0, "park": 45.0})
    area = _table({"baseline": 100.0, "park": 100.0, "street": 75.0})
    long = metric_rows(whole)
    assert list(long.columns) == ["name", "metric", "unit", "value"]
    assert set(zip(long["metric"], long["unit"])) == {("direct_mean", "W h m-2"), ("mean sun hours", "h")}
    fig = ranking_chart({"every valid cell": long, "area 'street'": metric_rows(area)})
    FigureCanvasAgg(fig).draw()
    assert len(fig.axes) == 2 * 2
    direct = fig.axes[0]
    assert direct.get_title() == "direct_mean: every valid cell"
    assert direct.get_xlabel() == "change against the baseline [W h m-2]"
    texts = [t.get_text() for t in direct.texts]
    assert texts == ["-6.00 (-3.0 %)", "-1.00 (-0.5 %)", "baseline: 200 W h m-2"]  # in the ranking's order
    assert [b.get_width() for b in direct.patches] == pytest.approx([-6.0, -1.0, 0.0])
    assert [t.get_text() for t in fig.axes[1].texts] == ["no change", "-25.0 (-25.0 %)", "baseline: 100 W h m-2"]
    assert fig.axes[2].get_xlabel() == "change against the baseline [h]"
    bold = [t.get_text() for t in fig.axes[0].get_yticklabels() if t.get_fontweight() == "bold"]
    assert bold == ["baseline"]


def test_a_table_names_its_own_metrics_and_temperatures_change_in_kelvin_not_percent():
    t = pd.DataFrame({"name": ["cool", "baseline"], "t_mean": [30.5, 31.0], "other": [1.0, 2.0]})
    t.attrs["metrics"] = {"t_mean": ("mean surface temperature", "degC")}
    long = metric_rows(t)
    assert long["metric"].unique().tolist() == ["mean surface temperature"]
    fig = ranking_chart({"every valid cell": long})
    assert [x.get_text() for x in fig.axes[0].texts] == ["-0.50", "baseline: 31.0 degC"]
    assert fig.axes[0].get_xlabel() == "change against the baseline [K]"
    # with the thermal effects the surface temperature ranks, and comes first
    heat = rank_table([{"name": n, "mean_sun_hours_h": 5.0, "mean_direct_irradiation_Wh_m2": 9.0,
                        "mean_surface_temperature_C": t} for n, t in (("baseline", 30.0), ("a", 29.996))])
    assert metric_rows(heat)["metric"].unique().tolist() == ["surface_temperature_mean", "mean direct irradiation",
                                                            "mean sun hours"]
    fig = ranking_chart({"every valid cell": metric_rows(heat)})
    assert fig.axes[0].texts[0].get_text() == "-0.0040"  # a small change is not shown as -0.00
    # without a baseline: the values, from zero
    fig = ranking_chart({"every valid cell": metric_rows(_table({"a": 120.0, "b": 80.0}))})
    assert [p.get_width() for p in fig.axes[0].patches] == pytest.approx([80.0, 120.0])
    assert fig.axes[0].get_xlabel() == "direct_mean [W h m-2]"


# ----------------------------------------------------------------------------------------------
# the report of a real run


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory) -> Path:
    """A small run with a baseline, two tree configurations, one area, maps, a warning (a nodata cell)
    and a period given in Europe/Berlin; returns its results folder."""
    folder = tmp_path_factory.mktemp("report")
    path = small_project(folder, 3, period={"start": "2026-06-21T00:00:00", "end": "2026-06-22T00:00:00",
                                            "step": "2h", "timezone": "Europe/Berlin"},
                         output={"dir": "out", "maps": True}, ranking={"areas": {"south": "south.geojson"}})
    cfg = yaml.safe_load(path.read_text())
    cfg["configurations"][0]["name"] = "baseline"
    path.write_text(yaml.safe_dump(cfg, sort_keys=False))
    ring = [[X0, Y0 - 40], [X0 + 20, Y0 - 40], [X0 + 20, Y0 - 22], [X0, Y0 - 22], [X0, Y0 - 40]]
    (folder / "south.geojson").write_text(json.dumps({
        "type": "FeatureCollection", "crs": {"type": "name", "properties": {"name": "EPSG:32632"}},
        "features": [{"type": "Feature", "properties": {}, "geometry": {"type": "Polygon", "coordinates": [ring]}}]}))
    summary = run(load_config(path), progress=False, echo=lambda *a: None, warn=lambda m: None)
    assert summary.warnings
    return folder / "out"


def test_the_run_writes_its_record_and_report_into_the_manifest(demo_run):
    rec = json.loads((demo_run / RECORD_NAME).read_text())
    assert rec["configurations"] == ["baseline", "c1", "c2"] and rec["areas"] == ["south"]
    assert any("nodata" in w for w in rec["warnings"])
    inputs = {i["key"]: i for i in rec["inputs"]}
    assert inputs["dsm"]["path"] == "dsm.tif"  # relative to the configuration's folder
    assert inputs["dsm"]["sha256"] == sha256_file(demo_run.parent / "dsm.tif")
    assert inputs["configurations[1].obj[0]"]["bytes"] == (demo_run.parent / "t1.obj").stat().st_size
    assert "period:" in rec["configuration_text"] and rec["settings"]["period"]["timezone"] == "Europe/Berlin"
    assert rec["phases_s"]["render"] > 0 and rec["wall_s"] > 0
    files = read_manifest(demo_run)
    for name in (RECORD_NAME, REPORT_NAME):
        assert files[name]["sha256"] == sha256_file(demo_run / name)


def test_the_report_is_self_contained_and_holds_what_the_run_did(demo_run):
    page = (demo_run / REPORT_NAME).read_text()
    assert "<script" not in page and "<link" not in page
    refs = re.findall(r'(?:src|href)="([^"]*)"', page)
    assert refs and all(r.startswith(("data:image/png;base64,", "#")) for r in refs)
    images = re.findall(r'src="data:image/png;base64,([^"]+)"', page)
    assert sorted(base64.b64decode(i) for i in images) == sorted(
        (demo_run / f).read_bytes() for f in ("maps.png", "ranking.png"))
    assert page.count('<table class="ranking">') == 2  # every valid cell, area 'south'
    table = pd.read_csv(demo_run / "ranking.csv")
    for name in table["name"]:
        assert f"<td>{name}</td>" in page
    assert "21 Jun 2026 00:00 CEST to 22 Jun 2026 00:00 CEST Europe/Berlin, 2 h steps" in page
    assert "nodata" in page and "input_hash" in page and sha256_file(demo_run.parent / "dsm.tif") in page


def test_uhi_sim_report_writes_it_again_with_every_text_escaped(demo_run, tmp_path):
    folder = tmp_path / "copy"
    shutil.copytree(demo_run, folder)
    rec = json.loads((folder / RECORD_NAME).read_text())
    rec["warnings"].append('<img src="x" onerror="alert(1)"> & <b>')
    (folder / RECORD_NAME).write_text(json.dumps(rec))
    p = cli("report", str(folder))
    assert p.returncode == 0, p.stderr
    page = (folder / REPORT_NAME).read_text()
    assert "&lt;img src=&quot;x&quot; onerror=&quot;alert(1)&quot;&gt; &amp; &lt;b&gt;" in page
    assert 'onerror="' not in page and "<b>" not in page
    assert read_manifest(folder)[REPORT_NAME]["sha256"] == sha256_file(folder / REPORT_NAME)
    # a folder without a run record still gets a report, and says what it lacks
    (folder / RECORD_NAME).unlink()
    assert cli("report", str(folder)).returncode == 0
    assert "No run record (run.json)" in (folder / REPORT_NAME).read_text()
    # the report and record are run products: a run that computes anything removes them first
    assert {REPORT_NAME} <= set(remove_run_products(folder))
    assert not (folder / REPORT_NAME).exists()


def _browser():
    if webdriver is None:
        pytest.skip("selenium is not installed (pip install 'uhi-sim[test]')")
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    driver = shutil.which("chromedriver")
    if chromium is None or driver is None:
        pytest.skip("no headless browser: install Debian's chromium and chromium-driver (apt-get install chromium "
                    "chromium-driver)")
    opts = Options()
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--window-size=1300,900"):
        opts.add_argument(arg)
    opts.binary_location = chromium
    return webdriver.Chrome(service=Service(driver), options=opts)


def test_the_report_renders_in_headless_chromium(demo_run):
    browser = _browser()
    try:
        browser.get((demo_run / REPORT_NAME).resolve().as_uri())
        images = browser.execute_script(
            "return [...document.images].map(i => [i.complete, i.naturalWidth, i.naturalHeight])")
        assert len(images) == 2 and all(ok and w > 0 and h > 0 for ok, w, h in images), images
        tables = browser.execute_script(
            "return [...document.querySelectorAll('table.ranking')].map(t => t.rows.length)")
        assert tables == [1 + 3, 1 + 3]  # a heading row and a row per configuration, per region
        heads = browser.execute_script("return [...document.querySelectorAll('h2')].map(h => h.textContent)")
        assert heads == ["Ranking", "Charts and maps", "Warnings", "Settings", "Inputs and results", "Timing"]
        # nothing wider than the window: the page reads without scrolling sideways
        assert browser.execute_script("return document.documentElement.scrollWidth") <= 1300
    finally:
        browser.quit()
