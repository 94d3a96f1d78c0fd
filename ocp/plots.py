"""Plots of a solved lap (the line on the track coloured by speed, speed and lateral offset over
distance, the g-g diagram with the car's grip envelope), of its lap-time sensitivities (ranked
bars, cumulative shares over distance with the corners marked, a track map of one parameter's
local share) and of a comparison of racing lines (time delta, speed and offset overlays)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["plot_all", "plot_line", "plot_profiles", "plot_gg", "grip_envelope", "plot_sensitivity_bars",
           "plot_sensitivity_distance", "plot_sensitivity_map", "plot_sensitivities", "plot_comparison"]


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
    """Speed and lateral offset with the track limits over distance; the legend sits beside the
    axes, so it covers no curve."""
    line, tr = result.racing_line, result.track
    axes[0].plot(line.s_m, 3.6 * line.speed_mps, label="speed")
    axes[0].set_ylabel("speed (km/h)")
    d = tr.at(line.s_m)
    half = 0.5 * result.car.width
    axes[1].plot(line.s_m, line.n_m, label="lateral offset n")
    axes[1].plot(line.s_m, d["w_left"] - half, "k--", lw=0.8, label="track limits\n(half the car's width\nfrom each edge)")
    axes[1].plot(line.s_m, -(d["w_right"] - half), "k--", lw=0.8)
    axes[1].set_ylabel("lateral offset n (m, left +)")
    axes[1].set_xlabel("distance along the centre line s (m)")
    for a in axes:
        a.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize=8)
        a.grid(alpha=0.3)
    axes[0].set_title(f"{tr.name}, {result.car_name}: speed and lateral offset (lap {result.lap_time_s:.3f} s)")


def grip_envelope(car, v, n: int = 181) -> tuple[np.ndarray, np.ndarray]:
    """The car's g-g envelope at speed ``v`` (m/s) as ``(ay, ax)`` in m/s^2: the friction of four
    wheels at the mean load with downforce (``4 ellipse_radius(Fz)``, ``Fz = (m g + F_down(v))/4``,
    the lap-time problem's ellipse radius), laterally and under braking (less drag's help); under
    drive also the drive-force and power limits (``min(F_drive_max, P_max / v)``) less drag. No
    load transfer: the envelope of a car whose wheels share the load equally."""
    from mphub_sym.aero import downforce, drag_force
    from mphub_sym.tyre import ellipse_radius
    down = float(downforce(v, 0.0, car.rho, car.Cl, car.A))
    drag = float(drag_force(v, car.rho, car.Cd, car.A))
    Fz = (car.m * car.g + down) / 4
    grip = 4 * float(ellipse_radius(Fz, car.mu, car.k_load, car.Fz0, car.ellipse_load_sensitivity)) / car.m
    drive = min(grip, car.F_drive_max / car.m, car.P_max / (car.m * max(v, 1e-6))) - drag / car.m
    brake = min(grip, car.F_brake_max / car.m) + drag / car.m
    th = np.linspace(0, 2 * np.pi, n)
    ay = grip * np.cos(th)
    ax = np.where(np.sin(th) >= 0, drive, brake) * np.sin(th)
    return ay, ax


def plot_gg(result, ax) -> None:
    """Body-frame accelerations ay vs ax in g, coloured by speed, with the car's grip envelope
    (:func:`grip_envelope`) at the lap's lowest, median and highest speed."""
    import matplotlib.cm as cm
    import matplotlib.colors as mcolors
    line, car = result.racing_line, result.car
    g = car.g
    speed = 3.6 * line.speed_mps
    norm = mcolors.Normalize(vmin=speed.min(), vmax=speed.max())
    sc = ax.scatter(line.ay_mps2 / g, line.ax_mps2 / g, c=speed, norm=norm, s=4, cmap="viridis", zorder=3)
    ax.figure.colorbar(sc, ax=ax, label="speed (km/h)", shrink=0.8)
    for v in np.quantile(line.speed_mps, [0.0, 0.5, 1.0]):
        ay, axx = grip_envelope(car, float(v))
        ax.plot(ay / g, axx / g, color=cm.viridis(norm(3.6 * v)), lw=1.2,
                label=f"grip envelope at {3.6 * v:.0f} km/h")
    ax.set_xlabel("lateral acceleration ay (g, left +)")
    ax.set_ylabel("longitudinal acceleration ax (g)")
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(0.0, -0.12), fontsize=8, ncol=1, frameon=False)
    ax.set_title(f"g-g diagram: {result.track.name}, {result.car_name}\n"
                 "(envelope: equal wheel loads with downforce, drive and power limits)", fontsize=10)


def plot_all(result, out_dir) -> dict[str, Path]:
    """Write ``racing_line.png``, ``profiles.png`` and ``gg.png`` into ``out_dir``."""
    plt = _pyplot()
    out = Path(out_dir)
    paths = {}
    fig, ax = plt.subplots(figsize=(8, 7))
    plot_line(result, ax)
    paths["racing_line.png"] = _save(fig, out / "racing_line.png")
    fig, axes = plt.subplots(2, 1, figsize=(11, 6), sharex=True)
    plot_profiles(result, axes)
    paths["profiles.png"] = _save(fig, out / "profiles.png")
    fig, ax = plt.subplots(figsize=(7, 7.5))
    plot_gg(result, ax)
    paths["gg.png"] = _save(fig, out / "gg.png")
    return paths


def _corner_marks(ax, track) -> None:
    """Shade the track's corners (:func:`ocp.circuits.corner_spans`, the corners ``mphub tracks``
    counts) and label them T1, T2, ... at the top of the axes."""
    from .circuits import corner_spans
    spans = corner_spans(track)
    for i, (a, b) in enumerate(spans, 1):
        parts = [(a, b)] if b > a else [(a, track.length), (0.0, b)]
        for lo, hi in parts:
            ax.axvspan(lo, hi, color="0.85", zorder=0, lw=0)
        mid = (a + ((b - a) % track.length) / 2) % track.length
        ax.text(mid, 1.0, f"T{i}", transform=ax.get_xaxis_transform(), ha="center", va="bottom", fontsize=7)


def plot_sensitivity_bars(sens, ax, top: int = 20) -> None:
    """Ranked horizontal bars: the lap-time change (s) for +1 % of each parameter (the largest
    ``top``; zero ones left out)."""
    names = [n for n in sens.ranked() if sens.dT_per_percent_s[sens.index(n)] != 0][:top]
    vals = [sens.dT_per_percent_s[sens.index(n)] for n in names]
    y = np.arange(len(names))[::-1]
    ax.barh(y, vals, color=["tab:red" if v > 0 else "tab:blue" for v in vals])
    ax.set_yticks(y, [f"{n} ({sens.units[n]})" for n in names], fontsize=8)
    ax.axvline(0, color="k", lw=0.6)
    ax.set_xlabel("lap-time change for +1 % of the parameter (s; red: slower)")
    ax.grid(axis="x", alpha=0.3)
    flag = "" if sens.reliable else "  [UNRELIABLE: see warnings]"
    ax.set_title(f"{sens.track}, {sens.car}: lap {sens.lap_time_s:.3f} s, sensitivities{flag}", fontsize=10)


def plot_sensitivity_distance(sens, result, ax, top: int = 6) -> None:
    """Cumulative lap-time change for +1 % of the ``top`` parameters over distance (each
    interval's share summed from the start line), corners shaded and labelled."""
    names = [n for n in sens.ranked() if sens.dT_per_percent_s[sens.index(n)] != 0][:top]
    _corner_marks(ax, result.track)
    s_end = np.append(sens.s_m[1:], result.track.length)
    for n in names:
        i = sens.index(n)
        share = sens.per_interval[i] * sens.values[i] / 100
        ax.plot(np.append(0.0, s_end), np.append(0.0, np.cumsum(share)), label=f"{n} ({sens.dT_per_percent_s[i]:+.4f} s)")
    ax.axhline(0, color="k", lw=0.6)
    ax.set_xlim(0, result.track.length)
    ax.set_xlabel("distance along the centre line s (m); corners shaded")
    ax.set_ylabel("cumulative lap-time change for +1 % (s)")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize=8)
    ax.grid(alpha=0.3)
    ax.set_title(f"{sens.track}, {sens.car}: where on the lap each parameter acts", fontsize=10, pad=14)


def plot_sensitivity_map(sens, result, name: str, ax) -> None:
    """The racing line on the track coloured by parameter ``name``'s local share: the lap-time
    change for +1 % per metre of track (ms/m), red where the increase costs time."""
    tr, line = result.track, result.racing_line
    i = sens.index(name)
    h = np.diff(np.append(sens.s_m, tr.length))
    local = 1e3 * sens.per_interval[i] * sens.values[i] / 100 / h
    lim = float(np.max(np.abs(local))) or 1.0
    xl, yl, xr, yr = tr.edges()
    for xe, ye in ((xl, yl), (xr, yr)):
        ax.plot(np.append(xe, xe[0]), np.append(ye, ye[0]), color="0.4", lw=0.7)
    sc = ax.scatter(line.x_m, line.y_m, c=local, s=6, cmap="coolwarm", vmin=-lim, vmax=lim)
    ax.figure.colorbar(sc, ax=ax, label=f"lap-time change for +1 % of {name} (ms per m)")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"{tr.name}, {sens.car}: where +1 % {name} gains (blue) or loses (red) time; "
                 f"total {sens.dT_per_percent_s[i]:+.4f} s", fontsize=10)


def plot_sensitivities(sens, result, out_dir, map_parameter: str | None = None) -> dict[str, Path]:
    """Write ``sensitivities.png`` (ranked bars), ``sensitivities_distance.png`` (cumulative over
    distance) and ``sensitivity_map.png`` (the track coloured by ``map_parameter``'s local share,
    default the top-ranked one) into ``out_dir``."""
    plt = _pyplot()
    out = Path(out_dir)
    paths = {}
    fig, ax = plt.subplots(figsize=(8, 7))
    plot_sensitivity_bars(sens, ax)
    paths["sensitivities.png"] = _save(fig, out / "sensitivities.png")
    fig, ax = plt.subplots(figsize=(12, 5))
    plot_sensitivity_distance(sens, result, ax)
    paths["sensitivities_distance.png"] = _save(fig, out / "sensitivities_distance.png")
    fig, ax = plt.subplots(figsize=(9, 7))
    plot_sensitivity_map(sens, result, map_parameter or sens.ranked()[0], ax)
    paths["sensitivity_map.png"] = _save(fig, out / "sensitivity_map.png")
    return paths


def _save(fig, path: Path) -> Path:
    """Write ``fig`` as a PNG (110 dpi, tight) to ``path`` and close it."""
    import matplotlib.pyplot as plt
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def _segment_shading(ax, cmp) -> None:
    colours = {"corner": "0.85", "braking": "#f6d0d0"}
    for seg in cmp.segments:
        if seg["kind"] in colours:
            a, b = seg["s_start_m"], seg["s_end_m"]
            parts = [(a, b)] if b > a else [(a, cmp.length_m), (0.0, b)]
            for lo, hi in parts:
                ax.axvspan(lo, hi, color=colours[seg["kind"]], zorder=0, lw=0)


def plot_comparison(cmp, out_dir) -> dict[str, Path]:
    """Write ``compare_delta.png`` (time delta to the first line over distance, corners grey and
    braking zones red), ``compare_speed.png`` and ``compare_offset.png`` into ``out_dir``."""
    plt = _pyplot()
    out = Path(out_dir)
    ref = cmp.labels[0]
    title = f"{cmp.track}: " + " vs ".join(f"{r.label} ({r.line.lap_time_s:.3f} s)" for r in cmp.records)
    paths = {}
    fig, ax = plt.subplots(figsize=(12, 4.5))
    _segment_shading(ax, cmp)
    for lb in cmp.labels[1:]:
        ax.plot(cmp.s_m, cmp.delta_s[lb], label=f"{lb} - {ref}")
    ax.axhline(0, color="k", lw=0.6)
    ax.set_xlabel("distance along the centre line s (m); corners grey, braking zones red")
    ax.set_ylabel(f"time delta to {ref} (s; > 0: behind)")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize=8)
    ax.grid(alpha=0.3)
    ax.set_title(title, fontsize=10)
    paths["compare_delta.png"] = _save(fig, out / "compare_delta.png")
    for key, ylabel, fname in (("speed_mps", "speed (km/h)", "compare_speed.png"),
                               ("n_m", "lateral offset n (m, left +)", "compare_offset.png")):
        fig, ax = plt.subplots(figsize=(12, 4.5))
        _segment_shading(ax, cmp)
        for lb in cmp.labels:
            vals = getattr(cmp, key)[lb]
            ax.plot(cmp.s_m, 3.6 * vals if key == "speed_mps" else vals, lw=1.0, label=lb)
        if key == "n_m":
            w = cmp.records[0].track_w
            ax.plot(cmp.s_m, w[1], "k--", lw=0.7, label="track edges")
            ax.plot(cmp.s_m, -w[0], "k--", lw=0.7)
        ax.set_xlabel("distance along the centre line s (m); corners grey, braking zones red")
        ax.set_ylabel(ylabel)
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize=8)
        ax.grid(alpha=0.3)
        ax.set_title(title, fontsize=10)
        paths[fname] = _save(fig, out / fname)
    return paths
