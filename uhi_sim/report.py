"""One page per run: ``report.html`` in the results folder, and the run record it is made from.

A run ends by writing :data:`RECORD_NAME` (``run.json``: the configuration as run, its input files
with their sha256, the warnings, the summary and the time per phase) and then :data:`REPORT_NAME`
(``report.html``), both atomically; ``uhi-sim report DIR`` writes the page again from the folder. The
page is self-contained: no external CSS, script or font; the pictures (``maps.png``,
``heat_maps.png``, ``ranking.png``) are embedded as base64 ``data:`` URIs, so it opens anywhere and
can be mailed as one file. Every text from a file or a setting is escaped (:func:`html.escape`).
"""

from __future__ import annotations

import base64
import datetime as dt
import html
import json
import math
import os
from pathlib import Path

import netCDF4
import numpy as np
import pandas as pd

from uhi_sim import __version__
from uhi_sim.checks import input_files
from uhi_sim.config import RunConfig
from uhi_sim.errors import InputFileError
from uhi_sim.maps import period_text
from uhi_sim.ranking import BASELINE, area_file, result_files
from uhi_sim.runfolder import CHECKSUM_ATTR, claim, record, run_lock, sha256_file, write_text_atomic

RECORD_NAME = "run.json"
REPORT_NAME = "report.html"
#: the pictures a report shows, in this order, with their captions
PICTURES = (("ranking.png", "Ranking charts: each configuration against the baseline, per metric and region"),
            ("maps.png", "Maps: sun and irradiation per configuration, and the change against the baseline"),
            ("heat_maps.png", "Heat maps: surface temperatures per configuration, and the change against the baseline"))
#: ranking-table column -> its heading in the report
HEADINGS = {
    "rank": "rank", "name": "configuration", "mean_sun_hours_h": "mean sun hours [h]",
    "mean_direct_irradiation_Wh_m2": "mean direct irradiation [Wh m-2]",
    "delta_sun_hours_h": "change in sun hours [h]",
    "delta_direct_irradiation_Wh_m2": "change in direct irradiation [Wh m-2]",
    "delta_direct_irradiation_pct": "change in direct irradiation [%]",
    "mean_surface_temperature_C": "mean surface temperature [degC]",
    "delta_surface_temperature_K": "change in surface temperature [K]",
}
#: result attributes shown per configuration
RESULT_ATTRS = ("input_hash", "scene_digest", CHECKSUM_ATTR, "tree_files", "software")
HASH_ATTRS = ("input_hash", "scene_digest", CHECKSUM_ATTR)


def _extra_inputs(config: RunConfig) -> list[tuple[str, Path]]:
    """Input files a run may read besides :func:`uhi_sim.checks.input_files`' (thermal effects)."""
    items = [(k, getattr(config, k)) for k in ("landcover", "dem") if getattr(config, k, None) is not None]
    if config.thermal.parameters is not None:
        items.append(("thermal.parameters", config.thermal.parameters))
    if isinstance(config.output.points, Path):
        items.append(("output.points", config.output.points))
    return items


def run_record(config: RunConfig, summary) -> dict:
    """What the report shows of a run that only the run knows: the configuration file and every setting
    as run (defaults filled), the input files with their size [bytes] and sha256 (paths relative to the
    configuration's folder where they are inside it), the warnings, the summary's lines, the time per
    phase [s] and the wall time [s]. ``summary``: the run's :class:`uhi_sim.run.RunSummary`."""
    source = Path(config.source)
    base = Path(config.base_dir).resolve()
    files = [("configuration file", source)] if source.is_file() else []
    inputs = []
    for key, path in files + input_files(config) + _extra_inputs(config):
        p = Path(path)
        shown = os.path.relpath(p.resolve(), base)
        size, digest = (p.stat().st_size, sha256_file(p)) if p.is_file() else (None, None)
        inputs.append({"key": key, "path": shown, "bytes": size, "sha256": digest})
    settings = config.model_dump(mode="json", exclude={"base_dir"})
    return {
        "written_by": f"uhi-sim {__version__}",
        "finished_utc": dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC"),
        "run": config.name,
        "configuration_file": str(source) if source.is_file() else None,
        "configuration_text": source.read_text(encoding="utf-8", errors="replace") if source.is_file() else None,
        "settings": settings,
        "configurations": [c.name for c in config.configurations],
        "areas": list(config.ranking.areas),
        "inputs": inputs,
        "warnings": list(summary.warnings),
        "summary": summary.lines(),
        "phases_s": dict(summary.phases),
        "wall_s": summary.wall_s,
        "renderer": summary.renderer,
    }


def write_run_report(folder: Path, config: RunConfig, summary, area_cells: dict[str, int] | None = None) -> Path:
    """Write ``run.json`` (:func:`run_record`, plus ``area_cells``: area -> valid cells) and then
    ``report.html`` into a run's folder, each atomically; the caller holds the folder's lock and has
    claimed both names. Returns the report's path."""
    rec = run_record(config, summary)
    rec["area_cells"] = dict(area_cells or {})
    write_text_atomic(json.dumps(rec, indent=1, default=str) + "\n", Path(folder) / RECORD_NAME)
    return write_text_atomic(report_html(folder), Path(folder) / REPORT_NAME)


def read_record(folder: Path) -> dict | None:
    """The folder's run record (``run.json``), or None without one (or with one that cannot be read)."""
    try:
        rec = json.loads((Path(folder) / RECORD_NAME).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return rec if isinstance(rec, dict) else None


def write_report(folder: Path) -> Path:
    """``uhi-sim report DIR``: write ``DIR/report.html`` again from what the folder holds, under the
    folder's lock, recorded in its manifest.

    Raises
    ------
    InputFileError
        No such folder, or no results (``*.nc``) and no ranking in it.
    OutputError
        A run holds the folder's lock.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise InputFileError(f"{folder}: no such results folder")
    if not result_files(folder) and not (folder / "ranking.csv").is_file():
        raise InputFileError(f"{folder}: no uhi-sim results (*.nc) or ranking.csv in this folder")
    with run_lock(folder, what="write the report when it is done"):
        claim(folder, [REPORT_NAME])
        path = write_text_atomic(report_html(folder), folder / REPORT_NAME)
        record(folder, [REPORT_NAME])
    return path


# ----------------------------------------------------------------------------------------------
# the page

_CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", Roboto, sans-serif; margin: 0 auto; max-width: 1280px;
       padding: 1em 2em 3em; color: #1b1b1b; line-height: 1.4; }
h1 { font-size: 1.6em; margin-bottom: 0.2em; } h2 { border-bottom: 1px solid #ccc; margin-top: 1.8em; }
h3 { margin-bottom: 0.3em; } .sub { color: #555; margin-top: 0; }
table { border-collapse: collapse; margin: 0.4em 0 1em; font-size: 0.92em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; vertical-align: top; }
th { background: #f2f2f2; text-align: left; } td.num { text-align: right; font-variant-numeric: tabular-nums; }
tr.baseline td { background: #f7f7f7; font-style: italic; } tr.best td { font-weight: 600; }
code, pre, td.hash { font-family: ui-monospace, "DejaVu Sans Mono", Menlo, monospace; font-size: 0.86em; }
td.hash { word-break: break-all; max-width: 34em; }
pre { background: #f6f6f6; border: 1px solid #ddd; padding: 0.8em; white-space: pre-wrap; overflow-wrap: anywhere; }
figure { margin: 1em 0 2em; } figure img { max-width: 100%; height: auto; border: 1px solid #ddd; }
figcaption { color: #444; font-size: 0.92em; margin-top: 0.3em; }
.warn { background: #fff6e0; border-left: 4px solid #e0a000; padding: 0.4em 0.8em; margin: 0.3em 0; }
.none { color: #555; font-style: italic; } nav a { margin-right: 1em; } .scroll { overflow-x: auto; }
"""


def _e(value) -> str:
    return html.escape(str(value), quote=True)


def _num(v) -> str:
    """A number as the tables show it: integers with thousands separators, others with 2 decimals,
    NaN as nothing; anything else escaped."""
    if v is None or isinstance(v, (bool, str)):
        return _e(v)
    try:
        f = float(v)
    except (TypeError, ValueError):
        return _e(v)
    if math.isnan(f):
        return ""
    if isinstance(v, (int, np.integer)):
        return f"{int(f):,}"
    digits = 0 if f == 0 else max(0, min(2, 5 - math.floor(math.log10(abs(f)))))  # the CSV's 6 significant digits
    return f"{f:,.{digits}f}"


#: the columns a ranking table shows when it names its metric (the CSV keeps every column)
METRIC_TABLE = ("rank", "name", "value", "change", "change_pct", "trees", "per_tree")


def _table(df: pd.DataFrame, best: bool = True) -> str:
    """A ranking table: headings from :data:`HEADINGS` (a table that names its metric: the columns of
    :data:`METRIC_TABLE`, headed with the metric and its unit), the baseline's row marked, the
    first-ranked row(s) bold."""
    headings = dict(HEADINGS)
    if "metric" in df and len(df):
        metric, unit = str(df["metric"].iloc[0]), str(df["unit"].iloc[0])
        change_unit = "K" if unit == "degC" else unit
        headings.update(value=f"{metric} [{unit}]", change=f"change [{change_unit}]", change_pct="change [%]",
                        trees="trees", per_tree=f"change per tree [{change_unit}]")
        df = df[[c for c in METRIC_TABLE if c in df]]
    cols = list(df.columns)
    head = "".join(f"<th>{_e(headings.get(c, c))}</th>" for c in cols)
    rows = []
    for i in range(len(df)):
        r = {c: df[c].iloc[i] for c in cols}  # by column: each keeps its dtype
        cls = "baseline" if r.get("name") == BASELINE else ("best" if best and r.get("rank") == 1 else "")
        cells = "".join(f"<td>{_e(r[c])}</td>" if c == "name" else f'<td class="num">{_num(r[c])}</td>'
                        for c in cols)
        rows.append(f'<tr class="{cls}">{cells}</tr>' if cls else f"<tr>{cells}</tr>")
    return (f'<div class="scroll"><table class="ranking"><thead><tr>{head}</tr></thead><tbody>{"".join(rows)}'
            "</tbody></table></div>")


def _kv_table(rows: list[tuple[str, str]], cls: str = "") -> str:
    body = "".join(f"<tr><th>{_e(k)}</th><td{cls}>{_e(v)}</td></tr>" for k, v in rows)
    return f"<table>{body}</table>"


def _image(path: Path, caption: str) -> str:
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return (f'<figure><img src="data:image/png;base64,{data}" alt="{_e(caption)}">'
            f"<figcaption>{_e(path.name)}: {_e(caption)}</figcaption></figure>")


def _read_csv(path: Path) -> pd.DataFrame | None:
    try:
        return pd.read_csv(path)
    except (OSError, ValueError):
        return None


def _result_attrs(path: Path) -> dict:
    try:
        with netCDF4.Dataset(path, "r") as nc:
            return {k: nc.getncattr(k) for k in nc.ncattrs()}
    except Exception:  # noqa: BLE001 - a damaged file is reported as such on the page
        return {}


def _headline(table: pd.DataFrame, region: str) -> str | None:
    """One sentence: the first-ranked configuration and its change against the baseline."""
    if table is None or table.empty or "name" not in table:
        return None
    top = table.iloc[0]
    if top["name"] == BASELINE:
        return f"{region}: no configuration ranks above the baseline."
    if "metric" in table and pd.notna(top.get("change")):
        unit = "K" if top["unit"] == "degC" else top["unit"]
        pct = f" ({top['change_pct']:+.1f} %)" if unit != "K" and pd.notna(top.get("change_pct")) else ""
        return (f"{region}: {top['name']} ranks first by {top['metric']}, {top['change']:+.4g} {unit}{pct} against "
                "the baseline.")
    for col, what, unit in (("delta_surface_temperature_K", "mean surface temperature", "K"),
                            ("delta_direct_irradiation_pct", "direct irradiation", "%")):
        if col in table and pd.notna(top.get(col)):
            return f"{region}: {top['name']} ranks first, {top[col]:+.2f} {unit} {what} against the baseline."
    return f"{region}: {top['name']} ranks first."


def report_html(folder: Path) -> str:
    """The report page of a results folder (see the module docstring), from its run record (when there
    is one), its rankings, its pictures and its results' attributes."""
    folder = Path(folder)
    rec = read_record(folder) or {}
    results = ([folder / f"{n}.nc" for n in rec["configurations"]] if rec.get("configurations")
               else result_files(folder))
    attrs = {p.stem: _result_attrs(p) for p in results if p.is_file()}
    first = next((a for a in attrs.values() if a), {})
    name = rec.get("run") or first.get("run") or folder.name
    table = _read_csv(folder / "ranking.csv")
    areas = rec.get("areas")
    if areas is None:
        areas = [p.stem[len("ranking_"):] for p in sorted(folder.glob("ranking_*.csv"))]
    area_tables = {a: _read_csv(area_file(folder, a)) for a in areas}
    ground = _read_csv(area_file(folder, "ground")) if area_file(folder, "ground").is_file() else None
    cells = rec.get("area_cells", {})
    tz = ((rec.get("settings") or {}).get("period") or {}).get("timezone")
    period = period_text(first, tz) if first else "unknown (no readable result)"

    out = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
           '<meta name="viewport" content="width=device-width, initial-scale=1">',
           f"<title>uhi-sim report: {_e(name)}</title><style>{_CSS}</style></head><body>",
           f"<h1>uhi-sim report: run {_e(name)}</h1>",
           f'<p class="sub">{_e(period)}; {len(attrs)} configuration(s); '
           + (f"finished {_e(rec['finished_utc'])}; " if rec.get("finished_utc") else "")
           + f"{_e(rec.get('written_by') or first.get('software') or 'uhi-sim')}; folder <code>{_e(folder.resolve())}"
           "</code></p>",
           '<nav><a href="#ranking">Ranking</a><a href="#pictures">Charts and maps</a><a href="#warnings">Warnings</a>'
           '<a href="#settings">Settings</a><a href="#inputs">Inputs</a><a href="#timing">Timing</a></nav>']
    if not rec:
        out.append(f'<p class="warn">No run record ({RECORD_NAME}) in this folder: the settings, warnings and timing '
                   "of the run are not known; rankings, pictures and result attributes are shown.</p>")

    out.append('<h2 id="ranking">Ranking</h2>')
    heads = ([_headline(table, "Over every valid cell"), _headline(ground, "On the ground")]
             + [_headline(df, f"In area {a!r}") for a, df in area_tables.items()])
    heads = [h for h in heads if h]
    if heads:
        out.append("<ul>" + "".join(f"<li>{_e(h)}</li>" for h in heads) + "</ul>")
    out.append("<p>Each table: the ranked metric over the region's cells, its change against the configuration "
               "named baseline, and that change per tree added. Equal values share a rank; every column is in the "
               "CSV file.</p>")
    if table is None:
        out.append('<p class="none">No ranking.csv in this folder.</p>')
    else:
        out.append('<h3>Every valid cell <small>(ranking.csv)</small></h3>' + _table(table))
    if ground is not None:
        out.append('<h3>Ground <small>(ranking_ground.csv: cells within ranking.ground_tolerance of the DEM)'
                   '</small></h3>' + _table(ground))
    for a, df in area_tables.items():
        n = cells.get(a)
        count = f", {n:,} valid cells" if isinstance(n, int) else ""
        out.append(f"<h3>Area {_e(a)}<small> ({_e(area_file('.', a).name)}{_e(count)})</small></h3>")
        out.append(_table(df) if df is not None else '<p class="none">its ranking file is missing</p>')

    out.append('<h2 id="pictures">Charts and maps</h2>')
    pics = [(folder / f, c) for f, c in PICTURES if (folder / f).is_file()]
    out += [_image(p, c) for p, c in pics] or ['<p class="none">No pictures (output.maps: false).</p>']

    out.append('<h2 id="warnings">Warnings</h2>')
    if not rec:
        out.append('<p class="none">not recorded</p>')
    elif rec.get("warnings"):
        out += [f'<div class="warn">{_e(w)}</div>' for w in rec["warnings"]]
    else:
        out.append('<p class="none">The run gave no warning.</p>')

    out.append('<h2 id="settings">Settings</h2>')
    if rec.get("configuration_text") is not None:
        out.append(f"<p>The configuration file as run: <code>{_e(rec.get('configuration_file'))}</code></p>"
                   f"<pre>{_e(rec['configuration_text'])}</pre>")
    if rec.get("settings"):
        out.append("<details><summary>Every setting, defaults filled in (JSON)</summary>"
                   f"<pre>{_e(json.dumps(rec['settings'], indent=1))}</pre></details>")
    if not rec:
        out.append('<p class="none">not recorded</p>')

    out.append('<h2 id="inputs">Inputs and results</h2>')
    if rec.get("inputs"):
        rows = "".join(f"<tr><td>{_e(i['key'])}</td><td>{_e(i['path'])}</td><td class=\"num\">{_num(i['bytes'])}</td>"
                       f"<td class=\"hash\">{_e(i['sha256'] or 'missing')}</td></tr>" for i in rec["inputs"])
        out.append("<p>Input files (paths relative to the configuration's folder):</p><table><thead><tr><th>key</th>"
                   f"<th>file</th><th>bytes</th><th>sha256</th></tr></thead><tbody>{rows}</tbody></table>")
    if attrs:
        head = "".join(f"<th>{_e(k)}</th>" for k in RESULT_ATTRS)
        rows = "".join(f"<tr><td>{_e(n)}.nc</td>"
                       + "".join(f'<td class="{"hash" if k in HASH_ATTRS else ""}">'
                                 f'{_e(a.get(k, "") if a else "cannot be read")}</td>'
                                 for k in RESULT_ATTRS) + "</tr>" for n, a in attrs.items())
        out.append("<p>Results (input_hash: what the result was made from; scene_digest: what makes results "
                   f"comparable; {CHECKSUM_ATTR}: its data):</p>"
                   f"<table><thead><tr><th>file</th>{head}</tr></thead><tbody>{rows}</tbody></table>")
    if first:
        keep = [(k, first[k]) for k in ("period_start", "period_end", "period_step", "effects",
                                         "site_latitude_deg", "site_longitude_deg", "site_altitude_m",
                                         "grid_north_offset_deg", "pixel_size_m", "sun_positions",
                                         "sun_positions_up", "sampling") if k in first]
        out.append("<p>The scene, from the results' attributes:</p>" + _kv_table(keep))

    out.append('<h2 id="timing">Timing</h2>')
    if rec.get("phases_s"):
        rows = [(k, f"{v:.2f} s") for k, v in rec["phases_s"].items()] + [("wall", f"{rec['wall_s']:.1f} s")]
        out.append(_kv_table(rows))
    if rec.get("summary"):
        out.append("<p>The run's summary:</p><pre>" + _e("\n".join(rec["summary"])) + "</pre>")
    if not rec:
        out.append('<p class="none">not recorded</p>')
    out.append(f'<p class="sub">Written by uhi-sim {_e(__version__)}; regenerate with '
               f"<code>uhi-sim report {_e(folder)}</code>.</p></body></html>")
    return "\n".join(out) + "\n"
