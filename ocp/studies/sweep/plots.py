"""Plots of a sweep, written as one folder ``OUT/plots/``:

* ``lap_time_vs_<name>.png``: lap time against each varied parameter, one series per track and
  values of the other varied parameters (named in the legend);
* ``heatmap_<track>.png``: lap time over a two-parameter grid, the time written in each cell;
* ``delta_<track>.png``: the slowest minus the fastest converged point's time over distance, the
  corners numbered (:func:`ocp.output.plots.corner_labels`).

Axes name each parameter with its unit (``CarParams`` field metadata).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from mphub_sym.atomic import StagingFolder, adopt_files, check_result_folder
from mphub_sym.plotting import pyplot, save_png

from ...formats.racing_line import RacingLine, load_racing_line
from ...output.plots import centre_line_corners, corner_labels, title_pad
from ..compare import time_at
from .spec import slug

__all__ = ["write_plots", "time_delta", "plot_names", "check_plots_folder", "PLOTS_KIND"]

PLOTS_KIND = "mphub.sweep_plots/1"
"""The kind of ``OUT/plots/`` in its manifest."""
PLOT_PATTERNS = ("lap_time_vs_*.png", "heatmap_*.png", "delta_*.png")
"""What the sweep writes in ``OUT/plots/`` (a folder written before manifests owns these)."""


def time_delta(fast, slow) -> tuple[np.ndarray, np.ndarray]:
    """``(s, t_slow(s) - t_fast(s))`` of two ``racing_line.json`` files or documents of one track
    (read through :meth:`~ocp.formats.racing_line.RacingLine.from_json`; the slow line's time on the closed
    lap, :func:`ocp.studies.compare`'s, interpolated onto the fast line's nodes), in m and s."""
    f, s = RacingLine.from_json(fast), RacingLine.from_json(slow)
    return f.s_m, time_at(s, f.s_m) - f.t_s


def _with_unit(name: str) -> str:
    """``Cl (-)``, ``m (kg)``: a car parameter with its unit."""
    from mphub_sym.params import CarParams
    unit = CarParams.units().get(name)
    return f"{name} ({unit})" if unit else name


def _vs_parameter(plt, df, names, name: str, path: Path) -> None:
    """Lap time against ``name``: a series (markers joined by a line) per track and per value of
    the other varied parameters ``names``."""
    others = [n for n in names if n != name]
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for key, rows in df.groupby(["track"] + others, sort=True):
        key = key if isinstance(key, tuple) else (key,)
        rows = rows.sort_values(name)
        label = ", ".join([str(key[0])] + [f"{n} = {v:.4g} {_unit(n)}".rstrip() for n, v in zip(others, key[1:])])
        ax.plot(rows[name], rows["lap_time_s"], "o-", ms=4, lw=1, label=label)
    ax.set_xlabel(_with_unit(name))
    ax.set_ylabel("lap time (s)")
    ax.set_title(f"lap time against {name}")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize=8)
    save_png(fig, path)


def _unit(name: str) -> str:
    from mphub_sym.params import CarParams
    unit = CarParams.units().get(name, "")
    return "" if unit == "-" else unit


def _heatmap(plt, rows, names, track: str, path: Path) -> None:
    a, b = names
    table = rows.pivot_table(index=b, columns=a, values="lap_time_s", aggfunc="first")
    values = table.to_numpy(dtype=float)
    fig, ax = plt.subplots(figsize=(7, 5))
    im = ax.imshow(values, origin="lower", aspect="auto", cmap="viridis")
    ax.set_xticks(range(table.shape[1]), [f"{v:.4g}" for v in table.columns])
    ax.set_yticks(range(table.shape[0]), [f"{v:.4g}" for v in table.index])
    middle = np.nanmean(values) if np.isfinite(values).any() else 0.0
    for (i, j), v in np.ndenumerate(values):
        if np.isfinite(v):
            ax.text(j, i, f"{v:.3f}", ha="center", va="center", fontsize=8,
                    color="k" if v > middle else "w")
    ax.set_xlabel(_with_unit(a))
    ax.set_ylabel(_with_unit(b))
    fig.colorbar(im, ax=ax, label="lap time (s)")
    ax.set_title(f"{track}: lap time (s)")
    save_png(fig, path)


def _delta(plt, out: Path, rows, track: str, path: Path) -> None:
    fast = rows.loc[rows["lap_time_s"].idxmin()]
    slow = rows.loc[rows["lap_time_s"].idxmax()]
    fast_json, slow_json = (out / r["folder"] / "racing_line.json" for r in (fast, slow))
    s, dt = time_delta(fast_json, slow_json)
    tr = load_racing_line(fast_json)["track"]
    length = float(np.sum(np.hypot(np.diff(tr["x_m"], append=tr["x_m"][0]), np.diff(tr["y_m"], append=tr["y_m"][0]))))
    fig, ax = plt.subplots(figsize=(9, 4))
    rows_used = corner_labels(ax, centre_line_corners(tr["x_m"], tr["y_m"], s, max(length, s[-1])))
    ax.plot(s, dt)
    ax.axhline(0.0, color="0.5", lw=0.8)
    ax.set_xlabel("distance along the centre line s (m); corners shaded")
    ax.set_ylabel("time delta (s; > 0: the slower point behind)")
    ax.set_title(f"{track}: {slow['folder'].rsplit('/', 1)[-1]} ({slow['lap_time_s']:.3f} s) minus "
                 f"{fast['folder'].rsplit('/', 1)[-1]} ({fast['lap_time_s']:.3f} s)", pad=title_pad(rows_used))
    save_png(fig, path)


def plot_names(plan) -> tuple[str, ...]:
    """Every file name :func:`write_plots` may write for ``plan``."""
    tracks = [slug(t) for t in plan.tracks]
    return (tuple(f"lap_time_vs_{slug(n)}.png" for n in plan.names)
            + tuple(f"{kind}_{t}.png" for t in tracks for kind in ("heatmap", "delta")))


def check_plots_folder(out: Path, plan) -> None:
    """``OUT/plots/`` checked before any work (``check_result_folder``): a user's file there with
    the name of one the sweep writes raises ``ResultFolderError``; the user's other files are kept.
    A plots folder written before manifests (when the sweep replaced it as a whole) is adopted
    first: the files matching :data:`PLOT_PATTERNS` are the sweep's."""
    folder = Path(out) / "plots"
    adopt_files(folder, PLOTS_KIND, PLOT_PATTERNS)
    check_result_folder(folder, "the plots folder", kinds=(PLOTS_KIND,), names=plot_names(plan))


def write_plots(out: Path, plan, df) -> Path:
    """Publish ``OUT/plots/`` from the sweep's table (converged points only): the plots replace
    those of the sweep's earlier run, a user's other files stay."""
    plt = pyplot()
    conv = df[df["converged"]]
    adopt_files(Path(out) / "plots", PLOTS_KIND, PLOT_PATTERNS)
    with StagingFolder(Path(out) / "plots", kind=PLOTS_KIND, names=PLOT_PATTERNS) as staging:
        for name in plan.names if len(conv) else ():
            _vs_parameter(plt, conv, plan.names, name, staging.path / f"lap_time_vs_{slug(name)}.png")
        for track, rows in conv.groupby("track", sort=False):
            if len(plan.names) == 2 and plan.spec.sampling == "grid":
                _heatmap(plt, rows, plan.names, track, staging.path / f"heatmap_{slug(track)}.png")
            if len(rows) >= 2:
                _delta(plt, Path(out), rows, track, staging.path / f"delta_{slug(track)}.png")
        staging.commit()
    return Path(out) / "plots"
