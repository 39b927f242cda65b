"""PNG pictures of a run that a person reads without help.

``maps.png`` (and, with the thermal effects, ``heat_maps.png``): one column per configuration, a row
per variable (sun hours, direct irradiation, and the sky view factor and global irradiation when they
were computed), then each configuration's change against the baseline; the period and its time zone
in the title, offsets from the grid's south-west corner on the axes (m, or km from 2 km across), a
scale bar and a north arrow (true north: the grid's meridian convergence, ``grid_north_offset_deg``,
turns it) on every map, the areas of interest outlined.

``ranking.png``: a bar chart per metric (one row each) and per region (the whole grid, each area),
the configurations in the order of the whole-grid ranking, the baseline marked. The charts are drawn
from a *long* table, one row per configuration and metric with the columns ``name``, ``metric``,
``unit`` and ``value`` (:func:`metric_rows` makes one from a ranking table), so any set of metrics
draws the same way.

Figures are :class:`matplotlib.figure.Figure` without pyplot: no GUI backend, no global state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import xarray as xr
from matplotlib import ticker
from matplotlib.figure import Figure
from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar
from rasterio.crs import CRS

from uhi_sim.ranking import BASELINE, HEAT_COLUMN, result_files

#: resolution of the written pictures [dots per inch]
DPI = 110


@dataclass(frozen=True)
class Panel:
    """One row of maps: ``variable`` of the result files (of a variable with a ``utci_category``
    dimension: that ``category``), shown divided by ``divisor`` in ``unit``.

    ``limits``: a fixed colour range; else from 0 (``from_zero``) or the lowest value to the highest,
    over every configuration and every row of the same ``group`` (rows of one group share a range).
    """

    variable: str
    label: str
    unit: str
    divisor: float = 1.0
    cmap: str = "inferno"
    limits: tuple[float, float] | None = None
    from_zero: bool = True
    group: str = ""
    category: str | None = None

    @property
    def key(self) -> str:
        """The panel's name in :attr:`MapData.values`: the variable, with its category."""
        return self.variable if self.category is None else f"{self.variable}:{self.category}"


RUN_PANELS = (
    Panel("sun_hours", "sun hours", "h"),
    Panel("direct_irradiation", "direct irradiation", "kWh m-2", 1000.0, "magma"),
    Panel("sky_view_factor", "sky view factor", "1", cmap="cividis", limits=(0.0, 1.0)),
    Panel("global_irradiation", "global irradiation", "kWh m-2", 1000.0, "magma"),
)
HEAT_PANELS = (
    Panel("surface_temperature_mean", "mean surface temperature", "degC", from_zero=False, group="T"),
    Panel("surface_temperature_max", "highest surface temperature", "degC", from_zero=False, group="T"),
)
#: with effect ``tmrt``: the people's heat (strong heat stress with ``utci``), beside the surfaces' mean
PERSON_PANELS = (
    Panel("surface_temperature_mean", "mean surface temperature", "degC", from_zero=False),
    Panel("tmrt_mean", "mean Tmrt", "degC", from_zero=False, group="Tmrt"),
    Panel("tmrt_max", "highest Tmrt", "degC", from_zero=False, group="Tmrt"),
    Panel("heat_stress_hours", "strong heat stress (UTCI > 32 degC)", "h", cmap="magma", category="strong"),
)


def plot_run(folder: Path, out: Path | None = None, names: list[str] | None = None,
             areas: dict[str, np.ndarray] | None = None, timezone: str | None = None) -> Path:
    """Write ``folder/maps.png``: one column per configuration, a row per :data:`RUN_PANELS` variable
    the results hold, then the change in direct irradiation against the baseline [kWh m-2].

    ``names`` picks the configurations (default: every result file in the folder). ``areas``: name ->
    (rows, cols) bool masks of the areas of interest, outlined (on cell boundaries) and named on the
    bottom row. ``timezone``: the IANA zone the title shows the period in (``period.timezone``; UTC).
    """
    fig = map_figure(read_maps(folder, names, RUN_PANELS), RUN_PANELS, RUN_PANELS[1], areas, timezone=timezone)
    out = out or Path(folder) / "maps.png"
    fig.savefig(out, dpi=DPI)
    return out


def plot_heat(folder: Path, out: Path | None = None, names: list[str] | None = None,
              areas: dict[str, np.ndarray] | None = None, timezone: str | None = None) -> Path:
    """Write ``folder/heat_maps.png``: as :func:`plot_run` for the mean and highest surface temperature
    [degC] (one colour range for both) and the mean's change against the baseline [K]; with effect
    ``tmrt``, :data:`PERSON_PANELS` and the change of the mean Tmrt [K]."""
    data = read_maps(folder, names, HEAT_PANELS + PERSON_PANELS)
    person = any("tmrt_mean" in d.values for d in data)
    panels = PERSON_PANELS if person else HEAT_PANELS
    fig = map_figure(data, panels, panels[1] if person else panels[0], areas, delta_unit="K", timezone=timezone)
    out = out or Path(folder) / "heat_maps.png"
    fig.savefig(out, dpi=DPI)
    return out


@dataclass
class MapData:
    """One result file's maps: ``values``: variable -> (rows, cols) float64 in the panel's unit; ``x``,
    ``y``: cell centres [m] (``y`` decreasing); ``attrs``: the file's global attributes; ``crs_wkt``."""

    name: str
    values: dict[str, np.ndarray]
    x: np.ndarray
    y: np.ndarray
    attrs: dict
    crs_wkt: str | None


def read_maps(folder: Path, names: list[str] | None, panels) -> list[MapData]:
    """The maps of ``panels`` in the result files of ``folder`` (``names``: those configurations, in this
    order; default: every result file)."""
    folder = Path(folder)
    files = [folder / f"{n}.nc" for n in names] if names else result_files(folder)
    out = []
    for p in files:
        with xr.open_dataset(p) as ds:
            values = {pn.key: (ds[pn.variable] if pn.category is None else ds[pn.variable].isel(
                utci_category=category_index(ds, pn.category))).values.astype(np.float64) / pn.divisor
                for pn in panels if pn.variable in ds}
            wkt = ds["spatial_ref"].attrs.get("crs_wkt") if "spatial_ref" in ds.variables else None
            out.append(MapData(str(ds.attrs.get("configuration", p.stem)), values, ds["x"].values.astype(np.float64),
                               ds["y"].values.astype(np.float64), dict(ds.attrs), wkt))
    return out


def category_index(ds: xr.Dataset, name: str) -> int:
    """The index of UTCI category ``name`` on dimension ``utci_category`` (its names: ``utci_category_name``)."""
    names = [v.decode() if isinstance(v, bytes) else str(v) for v in ds["utci_category_name"].values]
    return names.index(name)


def period_text(attrs: dict, timezone: str | None = None) -> str:
    """The period of a result's attributes (``period_start``, ``period_end`` in UTC, ``period_step``) as
    a person reads it, in the IANA zone ``timezone`` (the run's ``period.timezone``; default UTC):
    ``15 Jun 2026 00:00 to 22 Jun 2026 00:00 UTC, 1 h steps``; design-sun runs: ``N design-sun
    positions``."""
    if "period_start" not in attrs:
        n = attrs.get("sun_positions")
        return f"{n} design-sun positions" if n is not None else "design-sun positions"
    tz = timezone or "UTC"
    start, end = (pd.Timestamp(attrs[k]).tz_convert(tz) for k in ("period_start", "period_end"))

    def show(t: pd.Timestamp) -> str:
        zone = t.strftime("%Z")
        return t.strftime("%d %b %Y %H:%M") + (f" {zone}" if zone and zone != tz else "")

    step = pd.Timedelta(attrs.get("period_step", "0s"))
    hours = step / pd.Timedelta(hours=1)
    steps = f"{hours:g} h steps" if hours >= 1 else f"{step / pd.Timedelta(minutes=1):g} min steps"
    return f"{show(start)} to {show(end)} {tz}, {steps}"


def _crs_name(wkt: str | None) -> str:
    if not wkt:
        return "no CRS"
    crs = CRS.from_wkt(wkt)
    epsg = crs.to_epsg()
    return f"EPSG:{epsg}" if epsg else (crs.to_dict().get("proj") or "custom CRS")


def nice_length(span: float) -> float:
    """The 1, 2 or 5 x 10^k length nearest below a fifth of ``span`` [m]: a scale bar's length."""
    target = max(span / 5.0, 1e-9)
    k = math.floor(math.log10(target))
    return max(m * 10.0 ** k for m in (1, 2, 5) if m * 10.0 ** k <= target)


def map_figure(data: list[MapData], panels, delta_panel: Panel, areas: dict[str, np.ndarray] | None = None,
               delta_unit: str | None = None, timezone: str | None = None) -> Figure:
    """The maps of ``data`` (a column each), a row per panel some result holds, then (with a
    configuration named ``baseline`` and another one) each other configuration's change of
    ``delta_panel`` against it, in ``delta_unit`` (default: the panel's); the baseline's place on that
    row explains the row instead of showing a map of zeros. ``timezone``: see :func:`period_text`."""
    panels = [pn for pn in panels if any(pn.key in d.values for d in data)]
    base = next((d for d in data if d.name == BASELINE), None)
    deltas = base is not None and len(data) > 1 and delta_panel.key in base.values
    rows, n = len(panels) + (1 if deltas else 0), len(data)
    fig = Figure(figsize=(3.3 * n + 1.3, 3.1 * rows + 0.5), layout="constrained")
    axes = fig.subplots(rows, n, squeeze=False, sharex=True, sharey=True)
    first = data[0]
    x, y = first.x, first.y
    dx = abs(x[1] - x[0]) if len(x) > 1 else 1.0
    dy = abs(y[0] - y[1]) if len(y) > 1 else 1.0
    x0, y0 = x.min() - dx / 2, y.min() - dy / 2  # the grid's south-west corner [m]
    span = max(x.max() + dx / 2 - x0, y.max() + dy / 2 - y0)
    km = span >= 2000.0
    f = 1000.0 if km else 1.0
    ext = ((x.min() - dx / 2 - x0) / f, (x.max() + dx / 2 - x0) / f, (y.min() - dy / 2 - y0) / f,
           (y.max() + dy / 2 - y0) / f)
    xs, ys = (x - x0) / f, (y - y0) / f  # cell centres as plotted
    north = float(first.attrs.get("grid_north_offset_deg", 0.0) or 0.0)
    length = nice_length(span)

    def draw(ax, values, cmap, lo, hi, title):
        im = ax.imshow(values, cmap=cmap, vmin=lo, vmax=hi, extent=ext, interpolation="nearest")
        ax.set_title(title, fontsize=9)
        _scale_bar(ax, length, f)
        _north_arrow(ax, north)
        return im

    images = []
    for i, pn in enumerate(panels):
        group = [q for q in panels if pn.group and q.group == pn.group] or [pn]
        vals = [d.values[q.key] for d in data for q in group if q.key in d.values]
        if pn.limits is not None:
            lo, hi = pn.limits
        else:
            lo = 0.0 if pn.from_zero else min(float(np.nanmin(v)) for v in vals)
            hi = max(float(np.nanmax(v)) for v in vals)
            hi = hi if hi > lo else lo + 1.0
        im = None
        for j, d in enumerate(data):
            if pn.key not in d.values:
                axes[i, j].set_axis_off()
                continue
            im = draw(axes[i, j], d.values[pn.key], pn.cmap, lo, hi, f"{d.name}: {pn.label}")
        images.append((im, i, f"{pn.label} [{pn.unit}]"))
    if deltas:
        r = rows - 1
        change = {d.name: d.values[delta_panel.key] - base.values[delta_panel.key]
                  for d in data if d is not base and delta_panel.key in d.values}
        dmax = max((float(np.nanmax(np.abs(v))) for v in change.values()), default=0.0) or 1.0
        unit = delta_unit or delta_panel.unit
        im = None
        for j, d in enumerate(data):
            ax = axes[r, j]
            if d.name not in change:
                ax.set_axis_off()
                if d is base:
                    ax.text(0.5, 0.5, f"this row:\neach configuration's\n{delta_panel.label}\nminus the baseline's"
                            f"\n[{unit}]\n\nblue: less, red: more", ha="center", va="center", fontsize=9,
                            transform=ax.transAxes, color="0.25")
                continue
            im = draw(ax, change[d.name], "RdBu_r", -dmax, dmax, f"{d.name} - baseline: {delta_panel.label}")
            _outline(ax, areas, d.values[delta_panel.key].shape, xs, ys)
        images.append((im, r, f"change [{unit}]"))
    else:
        for j, d in enumerate(data):
            if panels and panels[-1].key in d.values:
                _outline(axes[rows - 1, j], areas, d.values[panels[-1].key].shape, xs, ys)
    for im, i, label in images:
        if im is not None:
            cb = fig.colorbar(im, ax=axes[i, :].tolist(), shrink=0.85, pad=0.01)
            cb.set_label(label, fontsize=8)
            cb.ax.tick_params(labelsize=7)
    unit = "km" if km else "m"
    for ax in axes.flat:
        ax.xaxis.set_major_locator(ticker.MaxNLocator(4, steps=[1, 2, 2.5, 5, 10]))
        ax.yaxis.set_major_locator(ticker.MaxNLocator(4, steps=[1, 2, 2.5, 5, 10]))
        ax.tick_params(labelsize=7)
    _outer_labels(axes, unit)
    fig.suptitle(f"run {first.attrs.get('run', '')!r}: {period_text(first.attrs, timezone)}\n"
                 f"axes: {unit} east and north of the grid's south-west corner ({x0:,.0f} E, {y0:,.0f} N, "
                 f"{_crs_name(first.crs_wkt)}); N: true north", fontsize=10)
    return fig


def _outer_labels(axes: np.ndarray, unit: str) -> None:
    """Tick labels and axis names only on each column's lowest and each row's leftmost visible map."""
    rows, cols = axes.shape
    visible = np.array([[ax.axison for ax in row] for row in axes])
    for i in range(rows):
        for j in range(cols):
            ax = axes[i, j]
            if not visible[i, j]:
                continue
            bottom = not visible[i + 1:, j].any()
            left = not visible[i, :j].any()
            ax.tick_params(labelbottom=bottom, labelleft=left)
            if bottom:
                ax.set_xlabel(f"east [{unit}]", fontsize=8)
            if left:
                ax.set_ylabel(f"north [{unit}]", fontsize=8)


def _scale_bar(ax, length: float, f: float) -> None:
    """A scale bar of ``length`` [m] in the map's lower left (``f``: metres per plotted unit)."""
    label = f"{length / 1000:g} km" if length >= 1000 else f"{length:g} m"
    bar = AnchoredSizeBar(ax.transData, length / f, label, "lower left", pad=0.3, borderpad=0.4, sep=2,
                          frameon=True, size_vertical=0, fontproperties={"size": 7})
    bar.patch.set(alpha=0.75, edgecolor="none")
    bar.set_gid("scale bar")
    ax.add_artist(bar)


def _north_arrow(ax, grid_north_offset: float) -> None:
    """An arrow to true north in the map's upper right: ``grid_north_offset`` [deg] is true north's
    bearing clockwise from the grid's y axis (:func:`uhi_sim.sun.grid_north_offset`)."""
    a = math.radians(grid_north_offset)
    cx, cy, r = 0.92, 0.83, 0.09
    tip = (cx + r * math.sin(a), cy + r * math.cos(a))
    tail = (cx - r * math.sin(a), cy - r * math.cos(a))
    ax.annotate("", xy=tip, xytext=tail, xycoords="axes fraction",
                arrowprops={"arrowstyle": "-|>", "color": "k", "lw": 1.2, "mutation_scale": 9}, gid="north arrow")
    ax.text(tip[0], tip[1] + 0.015, "N", transform=ax.transAxes, ha="center", va="bottom", fontsize=8,
            fontweight="bold", bbox={"boxstyle": "circle,pad=0.1", "fc": "white", "ec": "none", "alpha": 0.75})


def _outline(ax, areas: dict[str, np.ndarray] | None, shape, x: np.ndarray, y: np.ndarray) -> None:
    """Outline and name the areas of interest (cell boundaries) on ``ax`` (``x``, ``y``: cell centres as
    plotted)."""
    for a, mask in (areas or {}).items():
        if mask.shape != shape or len(x) < 2 or len(y) < 2:
            continue
        ax.contour(x, y, mask.astype(np.float32), levels=[0.5], colors="k", linewidths=0.7)
        r, c = np.nonzero(mask)
        ax.text(float(np.mean(x[c])), float(np.mean(y[r])), a, fontsize=7, ha="center", va="center",
                bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.7})


# ----------------------------------------------------------------------------------------------
# the ranking charts

#: ranking-table column -> (metric, unit) of today's ranking (:mod:`uhi_sim.ranking`); a table may name
#: others in ``table.attrs["metrics"]`` (column -> (metric, unit))
METRIC_COLUMNS = {
    HEAT_COLUMN: ("mean surface temperature", "degC"),  # first: with the thermal effects, what ranks
    "mean_direct_irradiation_Wh_m2": ("mean direct irradiation", "W h m-2"),
    "mean_sun_hours_h": ("mean sun hours", "h"),
}
#: a ranked metric (:mod:`uhi_sim.metrics`) -> the ranking table's column of the same quantity
RANKED_TWINS = {"direct_mean": "mean_direct_irradiation_Wh_m2", "sun_hours_mean": "mean_sun_hours_h",
                "surface_temperature_mean": HEAT_COLUMN}
#: units on an interval scale: a change of them is shown absolute, never as a percentage; unit -> the
#: unit of a change
INTERVAL_UNITS = {"degC": "K", "K": "K"}


def metric_rows(table: pd.DataFrame) -> pd.DataFrame:
    """The long form of a ranking table: one row per configuration and metric, columns ``name``,
    ``metric``, ``unit`` and ``value``, configurations in the table's order. The metric columns are
    ``table.attrs["metrics"]`` (column -> (metric, unit)) when it is set, else those of
    :data:`METRIC_COLUMNS` the table has (all NaN: left out)."""
    known = dict(table.attrs.get("metrics") or METRIC_COLUMNS)
    parts = []
    if {"metric", "unit", "value"} <= set(table.columns) and table["value"].notna().any():
        # the ranked metric first (a ranking table of :mod:`uhi_sim.ranking`), then the others but its twin
        ranked = str(table["metric"].iloc[0])
        parts.append(pd.DataFrame({"name": table["name"].to_numpy(), "metric": ranked,
                                   "unit": str(table["unit"].iloc[0]), "value": table["value"].to_numpy(np.float64)}))
        known.pop(RANKED_TWINS.get(ranked, ""), None)
    for col, (metric, unit) in known.items():
        if col in table and table[col].notna().any():
            parts.append(pd.DataFrame({"name": table["name"].to_numpy(), "metric": metric, "unit": unit,
                                       "value": table[col].to_numpy(dtype=np.float64)}))
    if not parts:
        return pd.DataFrame(columns=["name", "metric", "unit", "value"])
    return pd.concat(parts, ignore_index=True)


def plot_ranking(folder: Path, table: pd.DataFrame, areas: dict[str, pd.DataFrame] | None = None,
                 out: Path | None = None) -> Path | None:
    """Write ``folder/ranking.png``: :func:`ranking_figure` of the ranking over every valid cell and of
    each area's (``areas``: name -> the area's ranking table). Nothing (None) without a metric value."""
    regions = {"every valid cell": metric_rows(table)}
    regions.update({("ground (DSM within ranking.ground_tolerance of the DEM)" if a == "ground" else f"area {a!r}"):
                    metric_rows(df) for a, df in (areas or {}).items()})
    if regions["every valid cell"].empty:
        return None
    out = out or Path(folder) / "ranking.png"
    ranking_figure(regions).savefig(out, dpi=DPI)
    return out


def ranking_figure(regions: dict[str, pd.DataFrame]) -> Figure:
    """A row of bar charts per metric and a column per region (``regions``: title -> long table,
    :func:`metric_rows`; the first region's order of configurations and metrics is kept for all).

    With a configuration named ``baseline``: each bar is the change against the baseline, in the
    metric's unit, labelled with it (and in %, but for temperatures); the baseline is the zero line,
    its row marked and labelled with its value. Without: the values, from zero."""
    first = next(iter(regions.values()))
    metrics = list(dict.fromkeys(first["metric"]))
    names = list(dict.fromkeys(first["name"]))
    fig = Figure(figsize=(3.6 * len(regions) + 1.6, len(metrics) * (0.3 * len(names) + 1.3) + 0.3),
                 layout="constrained")
    axes = fig.subplots(len(metrics), len(regions), squeeze=False, sharey=True)
    y = np.arange(len(names))
    for i, metric in enumerate(metrics):
        for j, (title, df) in enumerate(regions.items()):
            ax = axes[i, j]
            d = df[df["metric"] == metric].set_index("name")
            unit = str(d["unit"].iloc[0]) if len(d) else str(first[first["metric"] == metric]["unit"].iloc[0])
            _metric_bars(ax, d["value"].reindex(names), unit, metric)
            ax.set_title(f"{metric}: {title}", fontsize=9)
    axes[0, 0].set_yticks(y, names)
    for ax in axes[:, 0]:
        for lab in ax.get_yticklabels():
            if lab.get_text() == BASELINE:
                lab.set_fontweight("bold")
    axes[0, 0].invert_yaxis()
    return fig


def _metric_bars(ax, values: pd.Series, unit: str, metric: str) -> None:
    names = list(values.index)
    y = np.arange(len(names))
    v = values.to_numpy(dtype=np.float64)
    base = float(values[BASELINE]) if BASELINE in values.index and np.isfinite(values[BASELINE]) else None
    shown = v - base if base is not None else v
    colors = ["0.6" if n == BASELINE else ("#2166ac" if s < 0 else "#b2182b") for n, s in zip(names, shown)]
    ax.barh(y, np.nan_to_num(shown), color=colors, height=0.6)
    ax.axvline(0, color="k", linewidth=0.8)
    finite = shown[np.isfinite(shown)]
    lo, hi = (min(0.0, finite.min()), max(0.0, finite.max())) if finite.size else (0.0, 0.0)
    zero_left = lo == 0 and hi > 0  # labels of zero-length bars on the side without bars
    for yi, n, s in zip(y, names, shown):
        if not np.isfinite(s):
            text = "no value"
        elif n == BASELINE and base is not None:
            text = f"baseline: {base:,.{_decimals(base)}f} {unit}"
        elif base is not None and s == 0:
            text = "no change"
        elif base is not None:
            text = f"{s:+,.{_decimals(s)}f}"
            if unit not in INTERVAL_UNITS and base != 0:
                text += f" ({100 * s / base:+.1f} %)"
        else:
            text = f"{s:,.{_decimals(s)}f}"
        if n == BASELINE and base is not None:  # its value over the row's empty side
            left = lo < 0
        else:
            left = s < 0 or (not (np.isfinite(s) and s) and zero_left)
        ax.annotate(text, (np.nan_to_num(s), yi), xytext=(-3 if left else 3, 0), textcoords="offset points",
                    ha="right" if left else "left", va="center", fontsize=7)
    width = (hi - lo) or abs(base or 1.0) * 0.05 or 1.0
    ax.set_xlim(lo - 0.6 * width, hi + 0.6 * width)  # room for the labels on both sides
    change_unit = INTERVAL_UNITS.get(unit, unit)
    ax.set_xlabel(f"change against the baseline [{change_unit}]" if base is not None else f"{metric} [{unit}]",
                  fontsize=8)
    ax.xaxis.set_major_locator(ticker.MaxNLocator(4))
    ax.xaxis.set_major_formatter(ticker.StrMethodFormatter("{x:,g}"))
    ax.tick_params(labelsize=7)


def _decimals(v: float) -> int:
    """Decimals that show ``v`` to about three significant digits (two below 1, at most four)."""
    a = abs(v)
    if a >= 100 or a == 0:
        return 0
    if a >= 1:
        return 1 if a >= 10 else 2
    return min(4, 1 - math.floor(math.log10(a)))
