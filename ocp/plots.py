"""Plots of a solved lap (the line on the track coloured by speed, the speed, lateral offset,
steer and forces over distance, the g-g diagram with the car's grip envelope), of its lap-time
sensitivities (ranked bars, cumulative shares over distance, a track map of one parameter's local
share) and of a comparison of racing lines (time delta, speed and offset overlays).

What a race engineer looks for on every plot over distance or on the map: the corners numbered
T1, T2, ... (:func:`ocp.circuits.corner_spans`, the corners ``mphub tracks`` counts; labels that
would overlap go on a second or third row, :func:`place_labels`), and on the maps the start/finish
line and an arrow in the driving direction. The track's edges are labelled :data:`TRACK_EDGE` and
the limit of the car's centre :data:`CAR_LIMIT` on every plot that draws them.
"""
from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np

__all__ = ["plot_all", "plot_line", "plot_profiles", "plot_gg", "grip_envelope", "plot_sensitivity_bars",
           "plot_sensitivity_distance", "plot_sensitivity_map", "plot_sensitivities", "plot_comparison",
           "corner_labels", "map_marks", "place_labels", "centre_line_corners", "TRACK_EDGE", "CAR_LIMIT"]

TRACK_EDGE = "track edge"
"""Legend label of the track's edges, on every plot."""
CAR_LIMIT = "car's limit (half its width inside the edge)"
"""Legend label of the limit of the car's centre (the lap-time problem's track limits), on every plot."""
LABEL_ROWS = 3
"""Rows of corner labels above a distance axis before a label is left out."""
_ROW_PT = 9.0
_BASE_PT = 3.0


def _pyplot():
    import matplotlib
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    return plt


def plot_line(result, ax) -> None:
    """Track edges and the racing line coloured by speed (km/h)."""
    tr, line = result.track, result.racing_line
    _edges(ax, tr, "0.3")
    sc = ax.scatter(line.x_m, line.y_m, c=3.6 * line.speed_mps, s=4, cmap="viridis")
    ax.figure.colorbar(sc, ax=ax, label="speed (km/h)")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    map_marks(ax, tr)
    ax.set_title(f"{tr.name}: {result.lap_time_s:.3f} s ({result.car_name})")


def _edges(ax, track, colour) -> None:
    """The track's two edges, one legend entry :data:`TRACK_EDGE`."""
    xl, yl, xr, yr = track.edges()
    for i, (xe, ye) in enumerate(((xl, yl), (xr, yr))):
        ax.plot(np.append(xe, xe[0]), np.append(ye, ye[0]), color=colour, lw=0.8, label=TRACK_EDGE if i == 0 else None)


def map_marks(ax, track) -> None:
    """On a track map: the start/finish line across the track at ``s = 0``, an arrow along the
    centre line in the driving direction just after it, the corner numbers beside each corner's
    middle, outside where there is room, else further out or inside (:func:`place_labels`), and the
    legend of the edges and these marks. Call it once the
    axes have their final size (after the colour bar)."""
    from .circuits import corner_spans
    xl, yl, xr, yr = track.edges()
    ax.plot([xl[0], xr[0]], [yl[0], yr[0]], color="k", lw=3, solid_capstyle="butt", zorder=4, label="start/finish")
    ax.plot([xl[0], xr[0]], [yl[0], yr[0]], color="w", lw=1, ls=(0, (1, 1)), zorder=5)
    arrow = track.at(np.array([0.02, 0.07]) * track.length)
    ax.annotate("", xy=(arrow["x"][1], arrow["y"][1]), xytext=(arrow["x"][0], arrow["y"][0]), zorder=6,
                arrowprops={"arrowstyle": "-|>", "color": "tab:red", "lw": 2, "mutation_scale": 16})
    ax.plot([], [], color="tab:red", lw=2, marker=">", label="driving direction")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=3, fontsize=8, frameon=False)
    ax.margins(0.08)           # room for the corner numbers outside the outermost corners
    ax.figure.canvas.draw()    # the final limits and size: labels are placed in display units
    span = max(np.ptp(xl), np.ptp(yl))
    items = []
    for i, (a, b) in enumerate(corner_spans(track), 1):
        mid = (a + ((b - a) % track.length) / 2) % track.length
        d = track.at(np.array([mid]))
        out = -np.sign(d["curvature"][0]) or 1.0          # outside of a left-hand corner is right (-n)
        w = d["w_right"][0] if out < 0 else d["w_left"][0]
        nx, ny = -np.sin(d["heading"][0]) * out, np.cos(d["heading"][0]) * out
        offsets = [side * (w + k * 0.03 * span) for side in (1, -1) for k in (1, 2, 3, 4, 5)]
        items.append((f"T{i}", [(d["x"][0] + nx * o, d["y"][0] + ny * o) for o in offsets]))
    place_labels(ax, items, {"xycoords": "data", "fontsize": 7, "ha": "center", "va": "center", "color": "0.1"})


def place_labels(ax, items, style: dict) -> list:
    """Annotate ``ax`` with ``items`` (``(text, [candidate positions])``), each at the first
    candidate where its box (the renderer's extent) overlaps no label placed before; a label
    with no free candidate is left out. ``style`` holds ``annotate``'s keywords (``xycoords``,
    ``textcoords``, ``xytext`` taken per candidate when a candidate is ``(xy, xytext)``). Returns
    the placed :class:`~matplotlib.text.Annotation` objects."""
    renderer = ax.figure.canvas.get_renderer()
    placed, boxes = [], []
    for text, candidates in items:
        for cand in candidates:
            xy, xytext = (cand if len(cand) == 2 and isinstance(cand[0], tuple) else (cand, None))
            kw = dict(style, **({"xytext": xytext} if xytext is not None else {}))
            t = ax.annotate(text, xy, annotation_clip=False, **kw)
            box = t.get_window_extent(renderer)
            if not any(box.overlaps(b) for b in boxes):
                placed.append(t)
                boxes.append(box)
                break
            t.remove()
    return placed


def corner_labels(ax, track, shade: bool = True) -> int:
    """Number the corners T1, T2, ... (:func:`ocp.circuits.corner_spans` of ``track``) above a
    distance axis (``0`` to ``track.length``, set here), each at its corner's middle, on up to
    :data:`LABEL_ROWS` rows so that no two labels overlap; ``shade`` greys the corners, else a
    bar along the top of the axes spans each (the plot shades something else). Returns the rows
    used (to pad the title)."""
    from .circuits import corner_spans
    spans = corner_spans(track)
    if shade:
        _shade_corners(ax, track)
    for a, b in spans if not shade else ():
        for lo, hi in ([(a, b)] if b > a else [(a, track.length), (0.0, b)]):
            ax.plot([lo, hi], [1.0, 1.0], transform=ax.get_xaxis_transform(), color="0.35", lw=3,
                    solid_capstyle="butt", clip_on=False)
    ax.set_xlim(0, track.length)
    ax.figure.canvas.draw()
    items = [(f"T{i}", [((mid, 1.0), (0.0, _BASE_PT + _ROW_PT * row)) for row in range(LABEL_ROWS)])
             for i, mid in enumerate(((a + ((b - a) % track.length) / 2) % track.length for a, b in spans), 1)]
    placed = place_labels(ax, items, {"xycoords": ax.get_xaxis_transform(), "textcoords": "offset points",
                                      "ha": "center", "va": "bottom", "fontsize": 7})
    return 1 + max((int(round((t.xyann[1] - _BASE_PT) / _ROW_PT)) for t in placed), default=0)


def _shade_corners(ax, track) -> None:
    """Grey the corners of ``track`` (:func:`ocp.circuits.corner_spans`) on a distance axis."""
    from .circuits import corner_spans
    for a, b in corner_spans(track):
        for lo, hi in ([(a, b)] if b > a else [(a, track.length), (0.0, b)]):
            ax.axvspan(lo, hi, color="0.85", zorder=0, lw=0)


def centre_line_corners(x, y, s, length_m: float):
    """What :func:`ocp.circuits.corner_spans` needs of a track (``s``, ``curvature``, ``length``)
    from a centre line given as points (a ``racing_line.json``'s ``track`` at the line's nodes
    ``s``): its curvature by :func:`ocp.racing_line.line_curvature`."""
    from .racing_line import line_curvature
    return SimpleNamespace(s=np.asarray(s, dtype=float), curvature=line_curvature(np.asarray(x, dtype=float),
                           np.asarray(y, dtype=float)), length=float(length_m))


def _title_pad(rows: int) -> float:
    return _BASE_PT + 2.0 + _ROW_PT * rows


def plot_profiles(result, axes) -> None:
    """Over distance, with the corners numbered: speed; lateral offset with the car's limit and
    the track's edges; the steer angle; the drive and brake forces (the actuator layer's pedals
    come with it). The legends sit beside the axes, so they cover no curve."""
    line, tr = result.racing_line, result.track
    axes[0].plot(line.s_m, 3.6 * line.speed_mps, label="speed")
    axes[0].set_ylabel("speed (km/h)")
    d = tr.at(line.s_m)
    half = 0.5 * result.car.width
    axes[1].plot(line.s_m, line.n_m, label="lateral offset n")
    axes[1].plot(line.s_m, d["w_left"] - half, "k--", lw=0.8, label=CAR_LIMIT)
    axes[1].plot(line.s_m, -(d["w_right"] - half), "k--", lw=0.8)
    axes[1].plot(line.s_m, d["w_left"], color="0.3", lw=0.8, label=TRACK_EDGE)
    axes[1].plot(line.s_m, -d["w_right"], color="0.3", lw=0.8)
    axes[1].set_ylabel("lateral offset n\n(m, left +)")
    axes[2].step(line.s_m, np.degrees(line.delta_rad), where="post", label="steer angle delta\n(left +)")
    axes[2].set_ylabel("steer (deg)")
    axes[3].step(line.s_m, line.F_drive_N / 1e3, where="post", color="tab:green", label="drive force")
    axes[3].step(line.s_m, -line.F_brake_N / 1e3, where="post", color="tab:red", label="brake force (down)")
    axes[3].set_ylabel("force (kN)")
    axes[-1].set_xlabel("distance along the centre line s (m); corners shaded")
    rows = corner_labels(axes[0], tr)
    for a in axes[1:]:
        _shade_corners(a, tr)
    for a in axes:
        a.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize=8)
        a.grid(alpha=0.3)
    axes[0].set_title(f"{tr.name}, {result.car_name}: speed, lateral offset, steer and forces "
                      f"(lap {result.lap_time_s:.3f} s)", pad=_title_pad(rows))


def grip_envelope(car, v, n: int = 181) -> tuple[np.ndarray, np.ndarray]:
    """The car's g-g envelope at speed ``v`` (m/s) as ``(ay, ax)`` in m/s^2: the friction of four
    wheels at the mean load with downforce (``4 ellipse_radius(Fz)``, ``Fz = (m g + F_down(v))/4``,
    the lap-time problem's ellipse radius), laterally and under braking (less drag's help); under
    drive also the drive-force and power limits (``min(F_drive_max, P_max / v)``) less drag. No
    load transfer: the envelope of a car whose wheels share the load equally."""
    from mphub_sym.aero import car_downforce, car_drag
    from mphub_sym.tyre import ellipse_radius
    down = float(car_downforce(v, 0.0, car))
    drag = float(car_drag(v, car))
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
    fig, axes = plt.subplots(4, 1, figsize=(11, 10), sharex=True)
    plot_profiles(result, axes)
    paths["profiles.png"] = _save(fig, out / "profiles.png")
    fig, ax = plt.subplots(figsize=(7, 7.5))
    plot_gg(result, ax)
    paths["gg.png"] = _save(fig, out / "gg.png")
    return paths


def _shown(sens, kinds, top: int) -> list[str]:
    """The parameters of ``kinds`` (default ``ocp.sensitivities.DEFAULT_KINDS``, setup) kind by
    kind, each kind's ``top`` non-zero ones by size."""
    from .sensitivities import DEFAULT_KINDS
    names = []
    for kind in kinds or DEFAULT_KINDS:
        names += [n for n in sens.ranked((kind,)) if sens.dT_per_percent_s[sens.index(n)] != 0][:top]
    return names


def _kinds_text(kinds) -> str:
    from .sensitivities import DEFAULT_KINDS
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
                 pad=_title_pad(rows))


def plot_sensitivity_map(sens, result, name: str, ax) -> None:
    """The racing line on the track coloured by parameter ``name``'s local share: the lap-time
    change for +1 % per metre of track (ms/m), red where the increase costs time."""
    tr, line = result.track, result.racing_line
    i = sens.index(name)
    h = np.diff(np.append(sens.s_m, tr.length))
    local = 1e3 * sens.per_interval[i] * sens.values[i] / 100 / h
    lim = float(np.max(np.abs(local))) or 1.0
    _edges(ax, tr, "0.4")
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
    plt = _pyplot()
    out = Path(out_dir)
    paths = {}
    fig, ax = plt.subplots(figsize=(8, 7))
    plot_sensitivity_bars(sens, ax, kinds=kinds)
    paths["sensitivities.png"] = _save(fig, out / "sensitivities.png")
    fig, ax = plt.subplots(figsize=(12, 5))
    plot_sensitivity_distance(sens, result, ax, kinds=kinds)
    paths["sensitivities_distance.png"] = _save(fig, out / "sensitivities_distance.png")
    fig, ax = plt.subplots(figsize=(9, 7))
    shown = _shown(sens, kinds, 1) or sens.ranked()
    plot_sensitivity_map(sens, result, map_parameter or shown[0], ax)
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
    rec = cmp.records[0]
    corners = centre_line_corners(rec.track_xy[0], rec.track_xy[1], rec.line.s_m, cmp.length_m)
    fig, ax = plt.subplots(figsize=(12, 4.5))
    _segment_shading(ax, cmp)
    rows = corner_labels(ax, corners, shade=False)
    for lb in cmp.labels[1:]:
        ax.plot(cmp.s_m, cmp.delta_s[lb], label=f"{lb} - {ref}")
    ax.axhline(0, color="k", lw=0.6)
    ax.set_xlabel("distance along the centre line s (m); the line's corners grey, braking zones red; "
                  "T1, T2, ...: the track's corners")
    ax.set_ylabel(f"time delta to {ref} (s; > 0: behind)")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize=8)
    ax.grid(alpha=0.3)
    ax.set_title(title, fontsize=10, pad=_title_pad(rows))
    paths["compare_delta.png"] = _save(fig, out / "compare_delta.png")
    for key, ylabel, fname in (("speed_mps", "speed (km/h)", "compare_speed.png"),
                               ("n_m", "lateral offset n (m, left +)", "compare_offset.png")):
        fig, ax = plt.subplots(figsize=(12, 4.5))
        _segment_shading(ax, cmp)
        rows = corner_labels(ax, corners, shade=False)
        for lb in cmp.labels:
            vals = getattr(cmp, key)[lb]
            ax.plot(cmp.s_m, 3.6 * vals if key == "speed_mps" else vals, lw=1.0, label=lb)
        if key == "n_m":
            w = cmp.records[0].track_w
            ax.plot(cmp.s_m, w[1], color="0.3", lw=0.8, label=TRACK_EDGE)
            ax.plot(cmp.s_m, -w[0], color="0.3", lw=0.8)
        ax.set_xlabel("distance along the centre line s (m); the line's corners grey, braking zones red; "
                      "T1, T2, ...: the track's corners")
        ax.set_ylabel(ylabel)
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize=8)
        ax.grid(alpha=0.3)
        ax.set_title(title, fontsize=10, pad=_title_pad(rows))
        paths[fname] = _save(fig, out / fname)
    return paths
