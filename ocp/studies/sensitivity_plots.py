"""Plots of lap-time sensitivities: ranked bars, the cumulative change over distance, and the
track coloured by one parameter's local share (:func:`plot_sensitivities` writes the three)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from mphub_sym.plotting import pyplot, save_png

from ..output.plots import corner_labels, edges, map_marks, title_pad
from .sensitivities import DEFAULT_KINDS

__all__ = ["plot_sensitivity_bars", "plot_sensitivity_distance", "plot_sensitivity_map", "plot_sensitivities"]


def _shown(sens, kinds, top: int) -> list[str]:
    """The parameters of ``kinds`` (default ``ocp.studies.sensitivities.DEFAULT_KINDS``, setup) kind by
    kind, each kind's ``top`` non-zero ones by size."""
    names = []
    for kind in kinds or DEFAULT_KINDS:
        names += [n for n in sens.ranked((kind,)) if sens.dT_per_percent_s[sens.index(n)] != 0][:top]
    return names


def _kinds_text(kinds) -> str:
    return ", ".join(kinds or DEFAULT_KINDS) + " parameters"


def plot_sensitivity_bars(sens, ax, top: int = 20, kinds=None) -> None:
    """Ranked horizontal bars: the lap-time change (s) for +1 % of each parameter of ``kinds``
    (setup by default), kind by kind (the largest ``top`` of each; zero ones left out)."""
    names = _shown(sens, kinds, top)
    vals = [sens.dT_per_percent_s[sens.index(n)] for n in names]
    y = np.arange(len(names))[::-1]
    ax.barh(y, vals, color=["tab:red" if v > 0 else "tab:blue" for v in vals])
    several = len({sens.kinds[n] for n in names}) > 1
    ax.set_yticks(y, [f"{n} ({sens.units[n]})" + (f" [{sens.kinds[n]}]" if several else "") for n in names], fontsize=8)
    for k in range(1, len(names)):
        if sens.kinds[names[k]] != sens.kinds[names[k - 1]]:
            ax.axhline(y[k] + 0.5, color="0.5", lw=0.8, ls="--")
    ax.axvline(0, color="k", lw=0.6)
    ax.set_xlabel("lap-time change for +1 % of the parameter (s; red: slower)")
    ax.grid(axis="x", alpha=0.3)
    flag = "" if sens.reliable else "  [UNRELIABLE: see warnings]"
    ax.set_title(f"{sens.track}, {sens.car}: lap {sens.lap_time_s:.3f} s, sensitivities of the "
                 f"{_kinds_text(kinds)}{flag}", fontsize=10)


def plot_sensitivity_distance(sens, result, ax, top: int = 6, kinds=None) -> None:
    """Cumulative lap-time change for +1 % of the ``top`` parameters of ``kinds`` (setup by
    default) over distance (each interval's share summed from the start line), corners shaded
    and numbered."""
    names = _shown(sens, kinds, top)
    rows = corner_labels(ax, result.track)
    s_end = np.append(sens.s_m[1:], result.track.length)
    for n in names:
        i = sens.index(n)
        share = sens.per_interval[i] * sens.values[i] / 100
        ax.plot(np.append(0.0, s_end), np.append(0.0, np.cumsum(share)), label=f"{n} ({sens.dT_per_percent_s[i]:+.4f} s)")
    ax.axhline(0, color="k", lw=0.6)
    ax.set_xlabel("distance along the centre line s (m); corners shaded")
    ax.set_ylabel("cumulative lap-time change for +1 % (s)")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize=8)
    ax.grid(alpha=0.3)
    ax.set_title(f"{sens.track}, {sens.car}: where on the lap each of the {_kinds_text(kinds)} acts", fontsize=10,
                 pad=title_pad(rows))


def plot_sensitivity_map(sens, result, name: str, ax) -> None:
    """The racing line on the track coloured by parameter ``name``'s local share: the lap-time
    change for +1 % per metre of track (ms/m), red where the increase costs time."""
    tr, line = result.track, result.racing_line
    i = sens.index(name)
    h = np.diff(np.append(sens.s_m, tr.length))
    local = 1e3 * sens.per_interval[i] * sens.values[i] / 100 / h
    lim = float(np.max(np.abs(local))) or 1.0
    edges(ax, tr, "0.4")
    sc = ax.scatter(line.x_m, line.y_m, c=local, s=6, cmap="coolwarm", vmin=-lim, vmax=lim)
    ax.figure.colorbar(sc, ax=ax, label=f"lap-time change for +1 % of {name} (ms per m)")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    map_marks(ax, tr)
    ax.set_title(f"{tr.name}, {sens.car}: where +1 % {name} gains (blue) or loses (red) time; "
                 f"total {sens.dT_per_percent_s[i]:+.4f} s", fontsize=10)


def plot_sensitivities(sens, result, out_dir, map_parameter: str | None = None, kinds=None) -> dict[str, Path]:
    """Write ``sensitivities.png`` (ranked bars), ``sensitivities_distance.png`` (cumulative over
    distance) and ``sensitivity_map.png`` (the track coloured by ``map_parameter``'s local share,
    default the top-ranked one shown) into ``out_dir``; the parameters of ``kinds`` (default
    setup), kind by kind."""
    plt = pyplot()
    out = Path(out_dir)
    paths = {}
    fig, ax = plt.subplots(figsize=(8, 7))
    plot_sensitivity_bars(sens, ax, kinds=kinds)
    paths["sensitivities.png"] = save_png(fig, out / "sensitivities.png")
    fig, ax = plt.subplots(figsize=(12, 5))
    plot_sensitivity_distance(sens, result, ax, kinds=kinds)
    paths["sensitivities_distance.png"] = save_png(fig, out / "sensitivities_distance.png")
    fig, ax = plt.subplots(figsize=(9, 7))
    shown = _shown(sens, kinds, 1) or sens.ranked()
    plot_sensitivity_map(sens, result, map_parameter or shown[0], ax)
    paths["sensitivity_map.png"] = save_png(fig, out / "sensitivity_map.png")
    return paths
