"""Plots of a sweep, written as one folder ``OUT/plots/``:

* ``lap_time_vs_<name>.png``: lap time against each varied parameter, one series per track;
* ``heatmap_<track>.png``: lap time over a two-parameter grid;
* ``delta_<track>.png``: the slowest minus the fastest converged point's time over distance.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from mphub_sym.atomic import StagingFolder

from .plots import _pyplot, _save

__all__ = ["write_plots", "time_delta"]


def time_delta(fast, slow) -> tuple[np.ndarray, np.ndarray]:
    """``(s, t_slow(s) - t_fast(s))`` of two ``racing_line.json`` files or documents of one track
    (read through :meth:`~ocp.racing_line.RacingLine.from_json`; the slow line's time on the closed
    lap, :func:`ocp.compare`'s, interpolated onto the fast line's nodes), in m and s."""
    from .compare import _time_at
    from .racing_line import RacingLine
    f, s = RacingLine.from_json(fast), RacingLine.from_json(slow)
    return f.s_m, _time_at(s, f.s_m) - f.t_s


def _slug(text: str) -> str:
    return "".join(c if c.isalnum() or c in "._-" else "_" for c in text)


def _vs_parameter(plt, df, name: str, path: Path) -> None:
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for track, rows in df.groupby("track", sort=False):
        rows = rows.sort_values(name)
        ax.plot(rows[name], rows["lap_time_s"], "o", label=track)
    ax.set_xlabel(name)
    ax.set_ylabel("lap time (s)")
    ax.set_title(f"lap time against {name}")
    ax.legend()
    _save(fig, path)


def _heatmap(plt, rows, names, track: str, path: Path) -> None:
    a, b = names
    table = rows.pivot_table(index=b, columns=a, values="lap_time_s", aggfunc="first")
    fig, ax = plt.subplots(figsize=(7, 5))
    im = ax.imshow(table.to_numpy(dtype=float), origin="lower", aspect="auto", cmap="viridis")
    ax.set_xticks(range(table.shape[1]), [f"{v:.4g}" for v in table.columns])
    ax.set_yticks(range(table.shape[0]), [f"{v:.4g}" for v in table.index])
    ax.set_xlabel(a)
    ax.set_ylabel(b)
    fig.colorbar(im, ax=ax, label="lap time (s)")
    ax.set_title(f"{track}: lap time")
    _save(fig, path)


def _delta(plt, out: Path, rows, track: str, path: Path) -> None:
    fast = rows.loc[rows["lap_time_s"].idxmin()]
    slow = rows.loc[rows["lap_time_s"].idxmax()]
    s, dt = time_delta(*(out / r["folder"] / "racing_line.json" for r in (fast, slow)))
    fig, ax = plt.subplots(figsize=(9, 4))
    ax.plot(s, dt)
    ax.axhline(0.0, color="0.5", lw=0.8)
    ax.set_xlabel("s (m)")
    ax.set_ylabel("time delta (s)")
    ax.set_title(f"{track}: {slow['folder'].rsplit('/', 1)[-1]} ({slow['lap_time_s']:.3f} s) minus "
                 f"{fast['folder'].rsplit('/', 1)[-1]} ({fast['lap_time_s']:.3f} s)")
    _save(fig, path)


def write_plots(out: Path, plan, df) -> Path:
    """Write ``OUT/plots/`` as a whole from the sweep's table (converged points only: with none,
    the folder is empty)."""
    plt = _pyplot()
    conv = df[df["converged"]]
    with StagingFolder(Path(out) / "plots") as staging:
        for name in plan.names if len(conv) else ():
            _vs_parameter(plt, conv, name, staging.path / f"lap_time_vs_{_slug(name)}.png")
        for track, rows in conv.groupby("track", sort=False):
            if len(plan.names) == 2 and plan.spec.sampling == "grid":
                _heatmap(plt, rows, plan.names, track, staging.path / f"heatmap_{_slug(track)}.png")
            if len(rows) >= 2:
                _delta(plt, Path(out), rows, track, staging.path / f"delta_{_slug(track)}.png")
        staging.commit()
    return Path(out) / "plots"
