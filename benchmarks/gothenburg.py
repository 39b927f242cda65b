"""``python -m benchmarks.gothenburg``: the real 1 m DSM of central Gothenburg against field measurements.

The data (``../shared/real-data/gothenburg-kronenhuset/``, GPL-3.0, not shipped with uhi-sim) is a
1 m DSM (EPSG:3007) around the Kronenhuset courtyard, a UMEP met file for 2005-10-07 and the
shortwave radiation measured at a courtyard station (row 51, col 117) that day (Lindberg, Holmer &
Thorsson 2008). Two checks:

* **Direct-sun timing at the station**: the real pipeline (config -> :func:`~uhi_sim.prepare.prepare`
  -> GL sun views) at ``--step`` (10 min) through the day; the station cell's sunlit fraction per
  measurement hour, and the modelled Kdown = met-file direct beam x sin(elevation) x sunlit fraction +
  met-file diffuse (the unobstructed-sky upper bound: the sky view factor is issue #5's) against the
  measured Kdown. A measurement hour ``h`` (UTC+1) is the hour ending at ``h``:00, the convention
  SOLWEIG uses for these files.
* **Shadows against the raster ray march** at three design-sun positions: the share of cells whose
  GL sunlit fraction is within a quarter of the ray march's (the ray march samples each cell at 4 x 4
  points of the DSM upsampled four times, nearest neighbour), overall and for the cells beside
  building walls. With ``mesh.wall_angle`` at 0.01 deg every height step is a wall: the
  DSM's flat-topped columns, which :func:`~uhi_sim.validation.reference.raymarch_lit` models exactly
  with ``sample="nearest"``; the default mesh (continuous slopes, walls at steps) is reported next to
  it against the ray march's ``sample="centre"`` (heights at cell centres).

Writes ``station.csv`` (hourly table), ``station_steps.csv`` (every step), ``raymarch.csv``,
``station.png`` and the result file ``gothenburg.json`` under ``outputs/bench/gothenburg/``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import click
import numpy as np
import pandas as pd

from benchmarks._common import GOTHENBURG as DATA
from benchmarks._common import out_option, quick_option, record, reports_errors

FILES = ("DSM_KRbig.tif", "MetFile_Prepared.txt", "measurements_kr.csv", "poi.geojson")
STATION = (51, 117)  #: (row, col) of the station cell (poi.geojson)
DAY = "2005-10-07"
TIMEZONE = "Etc/GMT-1"  #: UTC+1 (POSIX sign): the measurements' clock
DESIGN_SUNS = ((135.0, 35.0), (200.0, 25.0), (250.0, 12.0))  #: (azimuth, elevation) [deg]
PRISM_WALL_ANGLE = 0.01  #: [deg] every height step a wall: the DSM as flat-topped columns


def find_data(path: Path | None = None) -> Path | None:
    """The data folder if every file is there, else None."""
    folder = Path(path) if path is not None else DATA
    return folder if all((folder / f).is_file() for f in FILES) else None


def read_met(path: Path) -> pd.DataFrame:
    """The UMEP met file's hourly global, diffuse and direct-beam shortwave [W m-2], by hour of the day."""
    df = pd.read_csv(path, sep=r"\s+")
    df = df.rename(columns={"%iy": "year", "id": "doy", "it": "hour"})
    return df[["hour", "Kdn", "Kdiff", "Kdir"]].set_index("hour").clip(lower=0.0)


def read_measurements(path: Path) -> pd.DataFrame:
    """Measured Kdown [W m-2] at the station, by hour (UTC+1)."""
    return pd.read_csv(path)[["hour", "Kdown"]].set_index("hour")


def config(data: Path, **extra) -> "RunConfig":  # noqa: F821
    """A run configuration on the Gothenburg DSM (one configuration, no trees)."""
    from uhi_sim.config import parse_config

    doc = {"name": "gothenburg", "dsm": str(data / "DSM_KRbig.tif"), "configurations": [{"name": "dsm"}]}
    doc.update(extra)
    return parse_config(doc, base_dir=data, source="gothenburg")


def station_faces(terrain, shape: tuple[int, int], station: tuple[int, int] = STATION) -> np.ndarray:
    """(2,) int64: the station cell's two TOP faces."""
    from uhi_sim.scene.mesh import TOP

    cell = station[0] * shape[1] + station[1]
    return np.flatnonzero((terrain.kind == TOP) & (terrain.cell == cell))


def station_steps(data: Path, step: str = "10min", ctx=None) -> pd.DataFrame:
    """Sunlit fraction of the station cell at every time step of the day (through the real pipeline).

    Returns
    -------
    DataFrame
        One row per step with the sun up: ``time`` (UTC+1, interval midpoint), ``elevation``,
        ``azimuth`` [deg], ``lit`` [-] (area-weighted over the cell's two TOP faces).
    """
    from uhi_sim.prepare import prepare
    from uhi_sim.scene.mesh import empty_mesh
    from uhi_sim.validation.compare import gl_lit

    day = pd.Timestamp(DAY)
    cfg = config(data, period={"start": day.isoformat(), "end": (day + pd.Timedelta("1D")).isoformat(),
                               "step": step, "timezone": TIMEZONE})
    scene = prepare(cfg)
    sun = scene.sun
    up = np.flatnonzero(sun.up)
    faces = station_faces(scene.terrain, scene.dsm.shape)
    lit, _ = gl_lit(scene.terrain, empty_mesh(), scene.origin, sun.directions(scene.site.grid_north_offset)[up],
                    cfg.render, faces=faces, ctx=ctx)
    w = scene.terrain.area[faces]
    return pd.DataFrame({"time": sun.times[up].tz_convert(TIMEZONE), "elevation": sun.elevation[up],
                         "azimuth": sun.azimuth[up], "lit": (lit * w).sum(axis=1) / w.sum()})


def hourly(steps: pd.DataFrame, met: pd.DataFrame, measured: pd.DataFrame, step: str = "10min") -> pd.DataFrame:
    """The hourly comparison table (hour h = the hour ending at h:00, UTC+1).

    Hourly means over the steps whose midpoints fall in the hour; steps with the sun down count as 0.
    """
    share = pd.Timedelta(step) / pd.Timedelta("1h")  # [h] of the hour each step stands for
    s = steps.assign(hour=steps["time"].dt.hour + 1, sin_el=np.sin(np.radians(steps["elevation"])))
    rows = []
    for h in measured.index:
        g = s[s["hour"] == h]
        kdir = float(met["Kdir"].get(h, 0.0))
        kdiff = float(met["Kdiff"].get(h, 0.0))
        direct = float((kdir * g["sin_el"] * g["lit"]).sum() * share)
        obs = float(measured.loc[h, "Kdown"])
        rows.append({"hour": int(h), "elevation_deg": float(g["elevation"].mean()) if len(g) else np.nan,
                     "lit_fraction": float(g["lit"].sum() * share), "direct_model": direct,
                     "diffuse_met": kdiff, "kdown_model": direct + kdiff, "kdown_measured": obs,
                     "direct_measured": max(0.0, obs - kdiff)})
    return pd.DataFrame(rows)


@dataclass
class RaymarchRow:
    mesh: str
    azimuth: float
    elevation: float
    cells: int
    agree: float
    wall_cells: int
    agree_wall: float
    mae: float


def wall_adjacent(heights: np.ndarray, cell_size: float, wall_angle: float = 75.0) -> np.ndarray:
    """(rows, cols) bool: cells with a 4-neighbour more than ``cell_size * tan(wall_angle)`` higher or lower."""
    from uhi_sim.scene.mesh import jump_height

    jump = jump_height(cell_size, wall_angle)
    hp = np.pad(heights, 1, constant_values=np.nan)
    out = np.zeros(heights.shape, bool)
    rows, cols = heights.shape
    for dr, dc in ((0, 1), (0, -1), (1, 0), (-1, 0)):
        with np.errstate(invalid="ignore"):
            out |= np.abs(hp[1 + dr:1 + dr + rows, 1 + dc:1 + dc + cols] - heights) > jump
    return out


def agreement(gl: np.ndarray, heights: np.ndarray, cell_size: float, azimuth: float, elevation: float,
              walls: np.ndarray, upsample: int = 4, sample: str = "nearest") -> tuple[float, float, float]:
    """(share of cells that agree, share of wall-adjacent cells that agree, MAE) against the ray march.

    A cell agrees when its GL sunlit fraction ``gl`` (rows, cols) is within 0.25 of the ray march's
    fraction over ``upsample x upsample`` points of the cell (the DSM repeated ``upsample`` times,
    nearest neighbour). ``azimuth`` [deg] is in the grid's frame. ``sample`` is
    :func:`raymarch_lit`'s: ``"nearest"`` (flat-topped columns, the default) or ``"centre"``.
    """
    from uhi_sim.validation.reference import raymarch_lit

    fine = np.kron(heights, np.ones((upsample, upsample)))
    ref = raymarch_lit(fine, cell_size / upsample, azimuth, elevation, sample=sample).reshape(
        heights.shape[0], upsample, heights.shape[1], upsample).mean(axis=(1, 3))
    ok = np.isfinite(gl)
    agree = np.abs(gl - ref) <= 0.25 + 1e-9
    return float(agree[ok].mean()), float(agree[ok & walls].mean()), float(np.abs(gl - ref)[ok].mean())


def raymarch_agreement(data: Path, wall_angle: float, suns=DESIGN_SUNS, ctx=None) -> list[RaymarchRow]:
    """GL cell values of a design-sun run against :func:`raymarch_lit`, one row per sun position."""
    from uhi_sim.exposure import cell_values
    from uhi_sim.prepare import prepare
    from uhi_sim.scene.mesh import empty_mesh
    from uhi_sim.validation.compare import gl_lit

    cfg = config(data, sun={"positions": [{"azimuth": a, "elevation": e} for a, e in suns]},
                 mesh={"wall_angle": wall_angle})
    scene = prepare(cfg)
    h, cs = scene.dsm.heights, scene.dsm.cell_size
    off = scene.site.grid_north_offset
    lit, _ = gl_lit(scene.terrain, empty_mesh(), scene.origin, scene.sun.directions(off), cfg.render, ctx=ctx)
    walls = wall_adjacent(h, cs)
    out = []
    for i, (az, el) in enumerate(suns):
        gl = cell_values(scene.terrain, lit[i], h.shape)
        a, aw, mae = agreement(gl, h, cs, az + off, el, walls, sample="nearest" if wall_angle < 1 else "centre")
        out.append(RaymarchRow("columns" if wall_angle < 1 else f"wall_angle {wall_angle:g}", az, el,
                               int(np.isfinite(gl).sum()), a, int((np.isfinite(gl) & walls).sum()), aw, mae))
    return out


def plot(table: pd.DataFrame, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4), dpi=120)
    x = table["hour"] - 0.5  # hourly means drawn at the middle of the hour they cover
    ax.bar(x, table["direct_model"], width=0.9, alpha=0.3, color="tab:orange", label="modelled direct")
    ax.plot(x, table["kdown_measured"], "ko-", label="measured Kdown")
    ax.plot(x, table["kdown_model"], "s-", color="tab:orange", label="modelled Kdown (direct + met diffuse)")
    ax2 = ax.twinx()
    ax2.step(x, table["lit_fraction"], where="mid", color="tab:blue", alpha=0.6)
    ax2.set_ylabel("station sunlit fraction [-]", color="tab:blue")
    ax2.set_ylim(0, 1.05)
    ax.set_xlabel("time of day (UTC+1), 2005-10-07; hourly means")
    ax.set_ylabel("Kdown [W m-2]")
    ax.set_title("Gothenburg, Kronenhuset courtyard station (row 51, col 117)")
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def run_bench(data: Path, out_dir: Path, step: str = "10min", echo=print) -> dict:
    """Both checks; writes the CSV/PNG files and returns a summary dict."""
    out_dir.mkdir(parents=True, exist_ok=True)
    from uhi_sim.render.context import describe, gl_context

    with gl_context() as ctx:
        renderer_name = describe(ctx)
        steps = station_steps(data, step, ctx=ctx)
        rows = [r for wa in (PRISM_WALL_ANGLE, 75.0) for r in raymarch_agreement(data, wa, ctx=ctx)]
    table = hourly(steps, read_met(data / "MetFile_Prepared.txt"), read_measurements(data / "measurements_kr.csv"),
                   step)
    steps.assign(time=steps["time"].dt.strftime("%Y-%m-%dT%H:%M%z")).to_csv(
        out_dir / "station_steps.csv", index=False, float_format="%.4f")
    table.to_csv(out_dir / "station.csv", index=False, float_format="%.3f")
    ray = pd.DataFrame([r.__dict__ for r in rows])
    ray.to_csv(out_dir / "raymarch.csv", index=False, float_format="%.4f")
    plot(table, out_dir / "station.png")
    lit_steps = steps[steps["lit"] > 0.5]["time"]
    window = (f"{lit_steps.min():%H:%M}-{lit_steps.max():%H:%M}" if len(lit_steps) else "never")
    echo(f"station cell (row {STATION[0]}, col {STATION[1]}), {DAY}, step {step}: direct sun (lit > 0.5) "
         f"at step midpoints {window} UTC+1")
    echo(f"{'hour':>4} {'elev':>5} {'lit':>5} {'direct':>7} {'diffuse':>7} {'Kdown mod':>9} {'Kdown obs':>9} "
         f"{'direct obs':>10}")
    for r in table.itertuples():
        echo(f"{r.hour:>4d} {r.elevation_deg:>5.1f} {r.lit_fraction:>5.2f} {r.direct_model:>7.1f} "
             f"{r.diffuse_met:>7.1f} {r.kdown_model:>9.1f} {r.kdown_measured:>9.1f} {r.direct_measured:>10.1f}")
    echo("")
    echo("GL cell values vs raymarch_lit (agree: |GL - ray march| <= 0.25 of a cell)")
    echo(f"{'mesh':<16} {'az':>5} {'el':>5} {'cells':>6} {'agree':>7} {'wall cells':>10} {'agree':>7} {'MAE':>6}")
    for r in rows:
        echo(f"{r.mesh:<16} {r.azimuth:>5.0f} {r.elevation:>5.0f} {r.cells:>6d} {100 * r.agree:>6.2f}% "
             f"{r.wall_cells:>10d} {100 * r.agree_wall:>6.2f}% {r.mae:>6.3f}")
    echo(f"wrote {out_dir}/station.csv, station_steps.csv, raymarch.csv, station.png")
    summary = {"direct_window": window, "hourly": table.to_dict(orient="records"),
               "raymarch": [r.__dict__ for r in rows]}
    return record(out_dir, "gothenburg", {"day": DAY, "step": step, "station": STATION,
                                          "design_suns": DESIGN_SUNS}, summary, gl_renderer=renderer_name)["results"]


@click.command("gothenburg")
@click.option("--data", type=click.Path(path_type=Path), default=None,
              help="Folder with the Gothenburg files (default: ../shared/real-data/gothenburg-kronenhuset).")
@quick_option("a 30 min step")
@click.option("--step", default=None, help="Time step of the day's run (quick 30min, default 10min).")
@out_option("gothenburg")
@reports_errors
def command(data: Path | None, quick: bool, step: str | None, out: Path) -> None:
    """Real 1 m DSM of Gothenburg: station direct-sun timing vs measurements, shadows vs the ray march."""
    found = find_data(data)
    if found is None:
        click.echo(f"benchmarks.gothenburg: skipped: the Gothenburg data is not in {data if data is not None else DATA} "
                   f"(needs {', '.join(FILES)}; it does not ship with uhi-sim, see its SOURCE.md)")
        return
    run_bench(found, out, step or ("30min" if quick else "10min"), echo=click.echo)


if __name__ == "__main__":
    command()
