"""PNG pictures of a run: each configuration's maps and their change against the baseline (``maps.png``;
with the thermal effects also ``heat_maps.png``), and the ranking's changes, over the whole grid and per
area of interest (``ranking.png``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import xarray as xr
from matplotlib.figure import Figure

from uhi_sim.ranking import BASELINE, result_files


def plot_heat(folder: Path, out: Path | None = None, names: list[str] | None = None,
              areas: dict[str, np.ndarray] | None = None) -> Path:
    """Write ``folder/heat_maps.png``: one column per configuration (mean and highest surface temperature
    [degC], and the mean's change against the baseline [K]), the areas outlined on the bottom row. With
    effect ``tmrt``: the mean Tmrt [degC] and, with ``utci``, the hours of strong heat stress (UTCI > 32
    degC) [h] (else the highest Tmrt), the change of the mean Tmrt against the baseline [K]."""
    files = [Path(folder) / f"{n}.nc" for n in names] if names else result_files(Path(folder))
    with xr.open_dataset(files[0]) as ds:
        have = set(ds.data_vars)
    if "tmrt_mean" in have:
        second = (("heat_stress_hours", "strong"), 1.0, "strong heat stress [h]", "magma") \
            if "heat_stress_hours" in have else ("tmrt_max", 1.0, "highest Tmrt [degC]", "inferno")
        return _plot_maps(folder, out or Path(folder) / "heat_maps.png", names, areas,
                          [("tmrt_mean", 1.0, "mean Tmrt [degC]", "inferno"), second],
                          delta=(0, "baseline, mean Tmrt [K]"), shared_range="own")
    return _plot_maps(folder, out or Path(folder) / "heat_maps.png", names, areas,
                      [("surface_temperature_mean", 1.0, "mean surface [degC]", "inferno"),
                       ("surface_temperature_max", 1.0, "highest surface [degC]", "inferno")],
                      delta=(0, "baseline, mean [K]"), shared_range=True)


def plot_run(folder: Path, out: Path | None = None, names: list[str] | None = None,
             areas: dict[str, np.ndarray] | None = None) -> Path:
    """Write ``folder/maps.png``: one column per configuration (sun hours, direct, change vs baseline).

    ``names`` picks the configurations (default: every result file in the folder). ``areas``: name ->
    (rows, cols) bool masks of the areas of interest, outlined (on cell boundaries) and named on the
    bottom row.
    """
    return _plot_maps(folder, out or Path(folder) / "maps.png", names, areas,
                      [("sun_hours", 1.0, "sun hours [h]", "inferno"),
                       ("direct_irradiation", 1000.0, "direct [kWh m-2]", "magma")],
                      delta=(1, "baseline [kWh m-2]"), shared_range=False)


def _plot_maps(folder: Path, out: Path, names: list[str] | None, areas: dict[str, np.ndarray] | None,
               panels: list[tuple], delta: tuple[int, str], shared_range: bool | str) -> Path:
    """One column per configuration: a row per panel ``(variable, divisor, label, colormap)`` (a variable
    ``(name, category)``: that ``utci_category`` of it), then, with a baseline, the change of panel
    ``delta[0]`` against it (``delta[1]``: its label), the areas outlined on the bottom row.
    ``shared_range``: both panels from the first's lowest to the second's highest value; ``"own"``:
    each from its own lowest to its own highest; else each from 0 to its own highest."""
    folder = Path(folder)
    files = [folder / f"{n}.nc" for n in names] if names else result_files(folder)
    data = []
    for p in files:
        with xr.open_dataset(p) as ds:
            data.append((ds.attrs.get("configuration", p.stem), *(_panel(ds, v) / k for v, k, _, _ in panels),
                         ds["x"].values, ds["y"].values))
    base = next((d for d in data if d[0] == BASELINE), None)
    rows = 3 if base is not None else 2
    n = len(data)
    fig = Figure(figsize=(3.6 * n + 0.8, 3.3 * rows), constrained_layout=True)  # no pyplot: no GUI backend, no global state
    axes = fig.subplots(rows, n, squeeze=False)
    if shared_range == "own":
        limits = [(min(np.nanmin(d[i]) for d in data), max(np.nanmax(d[i]) for d in data) or 1.0) for i in (1, 2)]
    elif shared_range:
        lo, hi = min(np.nanmin(d[1]) for d in data), max(np.nanmax(d[2]) for d in data)
        limits = [(lo, hi), (lo, hi)]
    else:
        limits = [(0, max(np.nanmax(d[i]) for d in data) or 1.0) for i in (1, 2)]
    k = delta[0] + 1
    deltas = [d[k] - base[k] for d in data] if base is not None else []
    dmax = max((np.nanmax(np.abs(x)) for x in deltas), default=1.0) or 1.0
    for j, (name, first, second, x, y) in enumerate(data):
        ext = (x[0] - (x[1] - x[0]) / 2, x[-1] + (x[1] - x[0]) / 2, y[-1] - (y[0] - y[1]) / 2, y[0] + (y[0] - y[1]) / 2) \
            if len(x) > 1 and len(y) > 1 else None
        images = []
        for i, (values, (_, _, label, cmap), (vmin, vmax)) in enumerate(zip((first, second), panels, limits)):
            images.append(axes[i, j].imshow(values, cmap=cmap, vmin=vmin, vmax=vmax, extent=ext))
            axes[i, j].set_title(f"{name}: {label}", fontsize=9)
        if base is not None:
            images.append(axes[2, j].imshow(deltas[j], cmap="RdBu_r", vmin=-dmax, vmax=dmax, extent=ext))
            axes[2, j].set_title(f"{name} - {delta[1]}", fontsize=9)
        for ax in axes[:, j]:
            ax.tick_params(labelsize=6)
        _outline(axes[-1, j], areas, first.shape, x, y)
    for i, im in enumerate(images):
        fig.colorbar(im, ax=axes[i, :].tolist(), shrink=0.8)
    fig.savefig(out, dpi=110)
    return out


def _panel(ds: xr.Dataset, v) -> np.ndarray:
    """(rows, cols) float64: variable ``v`` of ``ds``, or of ``v = (name, category)`` that utci_category."""
    if isinstance(v, tuple):
        return ds[v[0]].sel(utci_category=v[1]).values.astype(np.float64)
    return ds[v].values.astype(np.float64)


def _outline(ax, areas: dict[str, np.ndarray] | None, shape, x: np.ndarray, y: np.ndarray) -> None:
    """Outline and name the areas of interest (cell boundaries) on ``ax``."""
    for a, mask in (areas or {}).items():
        if mask.shape != shape or len(x) < 2 or len(y) < 2:
            continue
        ax.contour(x, y, mask.astype(np.float32), levels=[0.5], colors="k", linewidths=0.7)
        r, c = np.nonzero(mask)
        ax.text(float(np.mean(x[c])), float(np.mean(y[r])), a, fontsize=7, ha="center", va="center",
                bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.7})


def plot_ranking(folder: Path, table, areas: dict | None = None, out: Path | None = None) -> Path | None:
    """Write ``folder/ranking.png``: each configuration's change in mean direct irradiation against the
    baseline [%], one panel for every valid cell and one per area of interest (``areas``: name -> the
    area's ranking table), configurations in the order of the whole-grid ranking. Nothing (None)
    without a baseline or without another configuration."""
    panels = [("every valid cell", table)] + [(f"area {a!r}", df) for a, df in (areas or {}).items()]
    if table["delta_direct_irradiation_pct"].isna().all():
        return None
    out = out or Path(folder) / "ranking.png"
    names = [n for n in table["name"] if n != BASELINE]  # in the order of the whole-grid ranking
    if not names:
        return None
    fig = Figure(figsize=(3.2 * len(panels) + 1.2, 0.32 * len(names) + 1.4), constrained_layout=True)
    axes = fig.subplots(1, len(panels), sharey=True, squeeze=False)
    for ax, (title, df) in zip(axes[0], panels):
        d = df.set_index("name")["delta_direct_irradiation_pct"].reindex(names)
        y = np.arange(len(names))
        ax.barh(y, d.fillna(0).to_numpy(), color=["#2166ac" if v < 0 else "#b2182b" for v in d.fillna(0)])
        for yi, v in zip(y, d):
            if np.isfinite(v):
                ax.annotate(f"{v:+.1f}", (v, yi), xytext=(-3 if v < 0 else 3, 0), textcoords="offset points",
                            ha="right" if v < 0 else "left", va="center", fontsize=7)
        ax.axvline(0, color="k", linewidth=0.6)
        lo = min(0.0, float(np.nanmin(d.to_numpy()))) if d.notna().any() else 0.0
        ax.set_xlim(1.25 * lo - 1.0, max(1.0, 0.25 * abs(lo)))
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("direct vs baseline [%]", fontsize=8)
        ax.tick_params(labelsize=7)
    axes[0, 0].set_yticks(np.arange(len(names)), names)
    axes[0, 0].invert_yaxis()
    fig.savefig(out, dpi=110)
    return out
