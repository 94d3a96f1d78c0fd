"""Plots of a solved lap: the line on the track coloured by speed, speed and lateral offset over
distance, and the g-g diagram."""
from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["plot_all", "plot_line", "plot_profiles", "plot_gg"]


def _pyplot():
    import matplotlib
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    return plt


def plot_line(result, ax) -> None:
    """Track edges and the racing line coloured by speed (km/h)."""
    tr, line = result.track, result.racing_line
    xl, yl, xr, yr = tr.edges()
    for xe, ye in ((xl, yl), (xr, yr)):
        ax.plot(np.append(xe, xe[0]), np.append(ye, ye[0]), color="0.3", lw=0.8)
    sc = ax.scatter(line.x_m, line.y_m, c=3.6 * line.speed_mps, s=4, cmap="viridis")
    ax.figure.colorbar(sc, ax=ax, label="speed (km/h)")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"{tr.name}: {result.lap_time_s:.3f} s ({result.car_name})")


def plot_profiles(result, axes) -> None:
    """Speed and lateral offset with the track limits over distance."""
    line, tr = result.racing_line, result.track
    axes[0].plot(line.s_m, 3.6 * line.speed_mps)
    axes[0].set_ylabel("speed (km/h)")
    d = tr.at(line.s_m)
    half = 0.5 * result.car.width
    axes[1].plot(line.s_m, line.n_m, label="n")
    axes[1].plot(line.s_m, d["w_left"] - half, "k--", lw=0.8, label="limits")
    axes[1].plot(line.s_m, -(d["w_right"] - half), "k--", lw=0.8)
    axes[1].set_ylabel("lateral offset n (m, left +)")
    axes[1].set_xlabel("s (m)")
    axes[1].legend(loc="upper right")


def plot_gg(result, ax) -> None:
    """Body-frame accelerations ay vs ax in g."""
    line, g = result.racing_line, result.car.g
    ax.scatter(line.ay_mps2 / g, line.ax_mps2 / g, c=3.6 * line.speed_mps, s=4, cmap="viridis")
    ax.set_xlabel("ay (g)")
    ax.set_ylabel("ax (g)")
    ax.set_aspect("equal")
    ax.set_title("g-g diagram")


def plot_all(result, out_dir) -> dict[str, Path]:
    """Write ``racing_line.png``, ``profiles.png`` and ``gg.png`` into ``out_dir``."""
    plt = _pyplot()
    out = Path(out_dir)
    paths = {}
    fig, ax = plt.subplots(figsize=(8, 7))
    plot_line(result, ax)
    paths["racing_line.png"] = out / "racing_line.png"
    fig.savefig(paths["racing_line.png"], dpi=110, bbox_inches="tight")
    plt.close(fig)
    fig, axes = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    plot_profiles(result, axes)
    paths["profiles.png"] = out / "profiles.png"
    fig.savefig(paths["profiles.png"], dpi=110, bbox_inches="tight")
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(6, 6))
    plot_gg(result, ax)
    paths["gg.png"] = out / "gg.png"
    fig.savefig(paths["gg.png"], dpi=110, bbox_inches="tight")
    plt.close(fig)
    return paths
