"""Plots of a solved lap (the line on the track coloured by speed, the speed, lateral offset,
steer and forces over distance, the g-g diagram with the car's g-g-V envelope), of a car's g-g-V
envelope on its own and of a comparison of racing lines (time delta, speed and offset overlays); the
helpers that every plot of a lap shares (the sensitivities' plots, :mod:`ocp.studies.sensitivity_plots`,
and the sweep's use them too).

What a race engineer looks for on every plot over distance or on the map: the corners numbered
T1, T2, ... (:func:`ocp.formats.circuits.corner_spans`, the corners ``mphub tracks`` counts; labels that
would overlap go on a second or third row, :func:`place_labels`), and on the maps the start/finish
line and an arrow in the driving direction. The track's edges are labelled :data:`TRACK_EDGE` and
the limit of the car's centre :data:`CAR_LIMIT` on every plot that draws them.
"""
from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np

from mphub_sym.plotting import pyplot, save_png

__all__ = ["plot_all", "plot_line", "plot_profiles", "plot_gg", "plot_ggv", "write_ggv_plot", "plot_comparison",
           "corner_labels", "map_marks", "place_labels", "centre_line_corners", "edges", "title_pad", "TRACK_EDGE",
           "CAR_LIMIT"]

TRACK_EDGE = "track edge"
"""Legend label of the track's edges, on every plot."""
CAR_LIMIT = "car's limit (half its width inside the edge)"
"""Legend label of the limit of the car's centre (the lap-time problem's track limits), on every plot."""
LABEL_ROWS = 3
"""Rows of corner labels above a distance axis before a label is left out."""
_ROW_PT = 9.0
_BASE_PT = 3.0


def plot_line(result, ax) -> None:
    """Track edges and the racing line coloured by speed (km/h)."""
    tr, line = result.track, result.racing_line
    edges(ax, tr, "0.3")
    sc = ax.scatter(line.x_m, line.y_m, c=3.6 * line.speed_mps, s=4, cmap="viridis")
    ax.figure.colorbar(sc, ax=ax, label="speed (km/h)")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    map_marks(ax, tr)
    ax.set_title(f"{tr.name}: {result.lap_time_s:.3f} s ({result.car_name})")


def edges(ax, track, colour) -> None:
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
    from ..formats.circuits import corner_spans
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
    """Number the corners T1, T2, ... (:func:`ocp.formats.circuits.corner_spans` of ``track``) above a
    distance axis (``0`` to ``track.length``, set here), each at its corner's middle, on up to
    :data:`LABEL_ROWS` rows so that no two labels overlap; ``shade`` greys the corners, else a
    bar along the top of the axes spans each (the plot shades something else). Returns the rows
    used (to pad the title)."""
    from ..formats.circuits import corner_spans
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
    """Grey the corners of ``track`` (:func:`ocp.formats.circuits.corner_spans`) on a distance axis."""
    from ..formats.circuits import corner_spans
    for a, b in corner_spans(track):
        for lo, hi in ([(a, b)] if b > a else [(a, track.length), (0.0, b)]):
            ax.axvspan(lo, hi, color="0.85", zorder=0, lw=0)


def centre_line_corners(x, y, s, length_m: float):
    """What :func:`ocp.formats.circuits.corner_spans` needs of a track (``s``, ``curvature``, ``length``)
    from a centre line given as points (a ``racing_line.json``'s ``track`` at the line's nodes
    ``s``): its curvature by :func:`ocp.formats.racing_line.line_curvature`."""
    from ..formats.racing_line import line_curvature
    return SimpleNamespace(s=np.asarray(s, dtype=float), curvature=line_curvature(np.asarray(x, dtype=float),
                           np.asarray(y, dtype=float)), length=float(length_m))


def title_pad(rows: int) -> float:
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
                      f"(lap {result.lap_time_s:.3f} s)", pad=title_pad(rows))


def _draw_envelope(ax, envelope, g: float, colour, label: str) -> None:
    """One speed's g-g envelope (:class:`ocp.solver.ggv.Envelope`) as a closed outline, in g."""
    ay = np.concatenate([envelope.ay_mps2, envelope.ay_mps2[::-1], envelope.ay_mps2[:1]])
    ax_ = np.concatenate([envelope.ax_max_mps2, envelope.ax_min_mps2[::-1], envelope.ax_max_mps2[:1]])
    ax.plot(ay / g, ax_ / g, color=colour, lw=1.2, label=label)


def _gg_axes(ax) -> None:
    ax.set_xlabel("lateral acceleration ay (g, left +)")
    ax.set_ylabel("longitudinal acceleration ax (g, along the velocity)")
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)


def plot_gg(result, ax) -> None:
    """The lap's accelerations along and across the velocity (:func:`ocp.solver.ggv.path_accelerations`)
    in g, coloured by speed, with the car's quasi-steady g-g-V envelope
    (:func:`ocp.solver.ggv.ggv_envelope`) at the lap's lowest, median and highest speed."""
    import matplotlib.cm as cm
    import matplotlib.colors as mcolors

    from ..solver.ggv import GGVError, ggv_envelope, path_accelerations
    line, car = result.racing_line, result.car
    g = car.g
    v, along, across = path_accelerations(line)
    norm = mcolors.Normalize(vmin=3.6 * v.min(), vmax=3.6 * v.max())
    sc = ax.scatter(across / g, along / g, c=3.6 * v, norm=norm, s=4, cmap="viridis", zorder=3)
    ax.figure.colorbar(sc, ax=ax, label="speed (km/h)", shrink=0.8)
    note = "envelope: quasi-steady states of the same model"
    try:
        ggv = ggv_envelope(car, np.unique(np.quantile(v, [0.0, 0.5, 1.0])))
        for e in ggv.envelopes:
            _draw_envelope(ax, e, g, cm.viridis(norm(3.6 * e.v_mps)), f"g-g-V envelope at {3.6 * e.v_mps:.0f} km/h")
    except GGVError as exc:
        note = f"no envelope: {exc}"
    _gg_axes(ax)
    ax.legend(loc="upper left", bbox_to_anchor=(0.0, -0.12), fontsize=8, ncol=1, frameon=False)
    ax.set_title(f"g-g diagram: {result.track.name}, {result.car_name}\n({note})", fontsize=10)


def plot_ggv(ggv, ax, g: float) -> None:
    """A car's g-g-V envelope (:class:`ocp.solver.ggv.GGV`): one outline per speed, in g."""
    import matplotlib.cm as cm
    import matplotlib.colors as mcolors
    speeds = 3.6 * ggv.speeds
    norm = mcolors.Normalize(vmin=speeds.min(), vmax=max(speeds.max(), speeds.min() + 1e-9))
    for e in ggv.envelopes:
        _draw_envelope(ax, e, g, cm.viridis(norm(3.6 * e.v_mps)), f"{3.6 * e.v_mps:.0f} km/h")
    _gg_axes(ax)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, title="speed", frameon=False)
    ax.set_title(f"g-g-V envelope of {ggv.car} (quasi-steady)", fontsize=10)


def write_ggv_plot(ggv, path, g: float) -> Path:
    """``ggv.png``: :func:`plot_ggv` written to ``path``."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8, 7))
    plot_ggv(ggv, ax, g)
    return save_png(fig, Path(path))


def plot_all(result, out_dir) -> dict[str, Path]:
    """Write ``racing_line.png``, ``profiles.png`` and ``gg.png`` into ``out_dir``."""
    plt = pyplot()
    out = Path(out_dir)
    paths = {}
    fig, ax = plt.subplots(figsize=(8, 7))
    plot_line(result, ax)
    paths["racing_line.png"] = save_png(fig, out / "racing_line.png")
    fig, axes = plt.subplots(4, 1, figsize=(11, 10), sharex=True)
    plot_profiles(result, axes)
    paths["profiles.png"] = save_png(fig, out / "profiles.png")
    fig, ax = plt.subplots(figsize=(7, 7.5))
    plot_gg(result, ax)
    paths["gg.png"] = save_png(fig, out / "gg.png")
    return paths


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
    plt = pyplot()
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
    ax.set_title(title, fontsize=10, pad=title_pad(rows))
    paths["compare_delta.png"] = save_png(fig, out / "compare_delta.png")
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
        ax.set_title(title, fontsize=10, pad=title_pad(rows))
        paths[fname] = save_png(fig, out / fname)
    return paths
