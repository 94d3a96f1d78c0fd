"""The browser demo: a static app plus generated physics, written to a folder that opens from
``file://`` with no server and no build step.

``build(out_dir, racing_line_json, track_csv)`` writes

* the hand-written app (``static/``: ``index.html``, ``app.js``, ``sim.js``, ``style.css`` and
  the aero panel's ``flow.js`` when present);
* ``physics.js``: the registry Functions (``coupled_step``, ``car_step``, ``car_diagnostics``,
  ``bridge_step``, ``bridge_response`` and its 3-point variant ``bridge_midspan``) and the
  viaduct's DAF and load (``mphub_sym.registry.viaduct_outputs``) emitted by
  ``codegen.js`` as a classic script defining
  ``window.mphubPhysics`` (pages from ``file://`` cannot load ES modules), and ``physics.mjs``, the
  ES-module variant with the same generated body (for node);
* ``racing_line.json`` and ``racing_line.js`` (``window.MPHUB_RACING_LINE``, the same data);
* ``data.js`` (``window.MPHUB_DATA``: parameter vectors on tarmac and on grass, bridge data, the
  driver-input layer's steer limit from the car (:func:`steer_limit_table`), the tyres' peak slip
  angles, the optimiser's edge margin, the flow panel's ``v_max``);
* ``crosscheck.js`` (``window.MPHUB_CROSSCHECK``: inputs and CasADi outputs the page re-checks).

The racing line arrives as data (the lap-time optimiser's JSON). Tracks and racing lines are read
through the one definition of those formats, ``ocp.formats`` (``ocp.formats.track``, the CSV
reader; ``ocp.formats.racing_line``, the ``mphub.racing_line/2`` schema, ``/1`` still read, and the
viaduct's place on a track); this package imports nothing else of ``ocp``.
"""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np

from mphub_sym import CarParams, DT, registry, seed_bridge, seed_car
from mphub_sym.aero import car_balance, car_downforce
from mphub_sym.arguments import real_number
from mphub_sym.car import static_axle_loads
from mphub_sym.params import is_real_number
from mphub_sym.simulate import MAX_SPEED_MPS
from mphub_sym.tyre import magic_formula_shape, peak_force, peak_slip_angle

from mphub_sym.registry import viaduct_outputs
from ocp.formats.racing_line import SCHEMA as RACING_LINE_SCHEMA, load_racing_line, track_json, viaduct_of
from ocp.formats.track import TrackError, read_track_csv, track_from_points

from .. import js
from .crosscheck import crosscheck_data

__all__ = ["build", "steer_limit_table", "STATIC_DIR", "RACING_LINE_SCHEMA",
           "GRASS_MU_FACTOR", "BARRIER_OFFSET_M", "CHROMIUM_ARGS", "STEER_MARGIN", "STEER_TABLE_SPEED_MARGIN_MPS", "STATIC_FILES",
           "OPTIONAL_STATIC_FILES", "GENERATED_FILES", "BUILD_FILES"]

STATIC_DIR = Path(__file__).resolve().parent / "static"
GRASS_MU_FACTOR = 0.45
"""Grass grip as a share of the tarmac's peak friction mu."""
BARRIER_OFFSET_M = 12.0
"""Run-off between each track edge and its barrier, m."""
CHROMIUM_ARGS = ("--no-sandbox", "--disable-gpu", "--disable-quic", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run")
"""Headless Chromium's arguments for the demo (screenshots, tests): no sandbox (root in CI), no
GPU, and none of the background connections that a machine without a network refuses."""
STEER_MARGIN = 0.1
"""Share of the peak slip angle that the keyboard's steer limit keeps in reserve
(:func:`steer_limit_table`): at 90 % of its peak slip the seed car's tyre gives 99.9 % of its peak
force, and it is still on the rising branch of its curve."""
STEER_TABLE_SPEED_MARGIN_MPS = 20.0
"""How far above the car's ``v_max`` :func:`steer_limit_table` goes (m/s): its default table's end
and the highest speed it admits."""
STATIC_FILES = ("index.html", "app.js", "sim.js", "style.css")
OPTIONAL_STATIC_FILES = ("flow.js",)
GENERATED_FILES = ("physics.js", "physics.mjs", "racing_line.json", "racing_line.js", "data.js", "crosscheck.js")
BUILD_FILES = STATIC_FILES + OPTIONAL_STATIC_FILES + GENERATED_FILES
"""Every file :func:`build` writes."""


def _csv_track(path) -> dict:
    """A track CSV as the racing-line JSON's ``track`` object, read by the one reader of the format
    (``ocp.formats.track.read_track_csv``). Raises ``ValueError`` naming the file and the problem."""
    path = Path(path)
    x, y, wr, wl = read_track_csv(path)
    if x.size < 4:
        raise ValueError(f"{path}: a closed track needs at least 4 points, got {x.size}")
    return track_json(path.stem, x, y, wr, wl)


def _car_of(line: dict | None) -> CarParams:
    cp = (line or {}).get("car_params")
    if cp is None:
        return seed_car()
    # JSON has no infinity: unlimited force/power limits arrive as null
    if isinstance(cp, dict):
        return CarParams(**{k: float("inf") if v is None else v for k, v in cp.items()})
    return CarParams.from_vector([float("inf") if v is None else v for v in cp])


def _slip_for_utilisation(u: float, B: float, C: float, E: float, alpha_peak: float) -> float:
    """The slip angle (rad) on the Magic Formula's rising branch where ``Fy / D = u`` (0 <= u <= 1),
    by bisection on ``[0, alpha_peak]``."""
    lo, hi = 0.0, alpha_peak
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if float(magic_formula_shape(mid, B, C, E)) < u:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def steer_limit_table(car: CarParams, v_mps=None, margin: float = STEER_MARGIN) -> dict:
    """The keyboard's steer limit against speed, from the car's parameters.

    Steady cornering of the bicycle model at the grip limit at speed ``v``, with the tyres kept at
    ``1 - margin`` of their peak slip angle (``mphub_sym.tyre.peak_slip_angle``): each axle's peak
    force ``D`` (``mphub_sym.tyre.peak_force`` of half its static load plus its share of the
    downforce ``mphub_sym.aero.downforce``, per wheel; the lateral load transfer is left out) times
    the Magic Formula's utilisation ``u*`` at that slip bounds its lateral force, ``m a b / L`` in
    front and ``m a a / L`` at the rear. The limit lateral acceleration is
    ``a_lat = min(u*_f D_f L / (m b), u*_r D_r L / (m a))``; each axle's slip angle is the one on
    the rising branch of its curve at its utilisation there, and the steer of that corner,
    ``delta = L a_lat / v^2 + alpha_f - alpha_r`` (kinematic steer plus the slip-angle
    difference), capped at ``delta_max``, is the limit.

    ``v_mps``: a speed or a list of speeds above 0 and at most :data:`STEER_TABLE_SPEED_MARGIN_MPS`
    (20 m/s) above the car's ``v_max`` (and :data:`~mphub_sym.simulate.MAX_SPEED_MPS`, 400 m/s, the
    fastest state the car is simulated from); by default every 0.5 m/s from 0.5 m/s to there (the
    page holds the first entry, ``delta_max``, below it). Far beyond ``v_max`` the downforce loads
    the tyres past their load sensitivity (a peak force falling to 0 N, steer limits below 0).

    Returns ``{"v_mps", "delta_rad", "a_lat_mps2", "alpha_f_rad", "alpha_r_rad"}`` (lists of one
    length; ``a_lat_mps2`` is the limit lateral acceleration with the tyres at their peak).
    """
    if not isinstance(car, CarParams):
        raise TypeError(f"car must be a CarParams, got {type(car).__name__}")
    v_top = min(car.v_max + STEER_TABLE_SPEED_MARGIN_MPS, MAX_SPEED_MPS)
    if v_mps is None:
        v_mps = np.arange(0.5, v_top + 1e-9, 0.5)
    listed = None if isinstance(v_mps, (str, bytes)) else np.atleast_1d(np.asarray(v_mps, dtype=object))
    if listed is None or listed.ndim != 1 or listed.size == 0 or not all(is_real_number(v) for v in listed):
        raise TypeError(f"v_mps must be a speed or a list of speeds in m/s, got {v_mps!r:.60}")
    for v in listed:
        real_number(v, "each speed of v_mps", 0.0, v_top, lo_open=True, unit="m/s",
                    why=f"a moving car, at most {STEER_TABLE_SPEED_MARGIN_MPS:g} m/s above its v_max "
                        f"{car.v_max:g} m/s and {MAX_SPEED_MPS:g} m/s")
    v_mps = listed.astype(float)
    if not is_real_number(margin) or not 0 <= margin < 1:
        raise ValueError(f"steer margin {margin!r} must lie in [0, 1)")
    L = car.L
    tyres = ((car.B_f, car.C_f, car.E_f), (car.B_r, car.C_r, car.E_r))
    alpha_peak = [peak_slip_angle(*t) for t in tyres]
    u_star = [float(magic_formula_shape((1 - margin) * a, *t)) for a, t in zip(alpha_peak, tyres)]
    front_static, rear_static = static_axle_loads(car)
    rows = {"v_mps": [], "delta_rad": [], "a_lat_mps2": [], "alpha_f_rad": [], "alpha_r_rad": []}
    for v in np.asarray(v_mps, float):
        down = float(car_downforce(v, 0.0, car))
        D_f = 2 * float(peak_force(0.5 * (front_static + car_balance(car) * down), car.mu, car.k_load, car.Fz0))
        D_r = 2 * float(peak_force(0.5 * (rear_static + (1 - car_balance(car)) * down), car.mu, car.k_load, car.Fz0))
        if not (D_f > 0 and D_r > 0):
            raise ValueError(f"at {v:g} m/s the downforce loads the tyres past their load sensitivity (peak forces "
                             f"{D_f:g} N front, {D_r:g} N rear): no steer limit there")
        a_lat = min(u_star[0] * D_f * L / (car.m * car.b), u_star[1] * D_r * L / (car.m * car.a))
        alpha_f = _slip_for_utilisation(car.m * a_lat * car.b / (L * D_f), *tyres[0], alpha_peak[0])
        alpha_r = _slip_for_utilisation(car.m * a_lat * car.a / (L * D_r), *tyres[1], alpha_peak[1])
        delta = L * a_lat / max(v * v, 1e-12) + alpha_f - alpha_r
        rows["v_mps"].append(float(v))
        rows["delta_rad"].append(float(min(car.delta_max, delta)))
        rows["a_lat_mps2"].append(float(min(D_f * L / (car.m * car.b), D_r * L / (car.m * car.a))))
        rows["alpha_f_rad"].append(float(alpha_f))
        rows["alpha_r_rad"].append(float(alpha_r))
    return rows


def _js_array(v) -> str:
    return "[" + ", ".join(js.js_number(x) for x in np.asarray(v, float).ravel()) + "]"


def _physics_functions() -> dict:
    bridge_mid = registry.bridge_response(n_points=3)
    return {"coupled_step": registry.coupled_step(), "car_step": registry.car_step(),
            "car_diagnostics": registry.car_diagnostics(), "bridge_step": registry.bridge_step(),
            "bridge_response": registry.bridge_response(), "bridge_midspan": bridge_mid,
            "viaduct_outputs": viaduct_outputs()}


def _data_js(car: CarParams, line_info: dict) -> str:
    """``data.js``: what the page needs of the car, the track's surfaces, the bridge and the line."""
    pb = seed_bridge()
    grass = car.replace(mu=car.mu * GRASS_MU_FACTOR)
    diag = registry.car_diagnostics()
    fz_static = np.array(diag(np.zeros(6), np.zeros(3), car.vector())[0]).ravel()
    resp = registry.bridge_response()
    fields = {
        "dt": js.js_number(DT),
        "param_names": json.dumps(list(CarParams.names())),
        "car_params": _js_array(car.vector()),
        "grass_params": _js_array(grass.vector()),
        "grass_mu": js.js_number(grass.mu),
        "tarmac_mu": js.js_number(car.mu),
        "bridge_params": _js_array(pb.vector()),
        "n_bridge_states": str(registry.bridge_step().size1_in(0)),
        "n_spans": str(registry.N_SPANS),
        "n_modes": str(registry.N_MODES),
        "n_points": str(resp.size1_out(0)),
        "span_m": js.js_number(pb.L),
        "f1_hz": js.js_number(pb.omega(1) / (2 * np.pi)),
        "weight_N": js.js_number(car.m * car.g),
        "static_midspan_per_N": js.js_number(pb.static_midspan_deflection(1.0)),
        "static_wheel_loads_N": _js_array(fz_static),
        "barrier_offset_m": js.js_number(BARRIER_OFFSET_M),
        "car_length_m": js.js_number(car.a + car.b + 1.6),
        "car_width_m": js.js_number(max(car.track_f, car.track_r) + 0.3),
        "steer_limit": json.dumps(steer_limit_table(car)),
        "peak_slip_rad": _js_array([peak_slip_angle(car.B_f, car.C_f, car.E_f), peak_slip_angle(car.B_r, car.C_r, car.E_r)]),
        "edge_margin_m": js.js_number(0.5 * car.width),
        "v_max_mps": js.js_number(car.v_max),
        "line_stale": "true" if line_info["stale"] else "false",
        "line_note": json.dumps(line_info["note"]),
    }
    body = ",\n".join(f"  {k}: {v}" for k, v in fields.items())
    return "// Generated by mphub codegen.web: parameters of the demo. Do not edit.\nwindow.MPHUB_DATA = {\n" + body + "\n};\n"


def _default_viaduct(track: dict) -> dict | None:
    """Where the viaduct stands on a track without a solved line: on its straightest stretch, as
    the optimiser's line places it (``ocp.formats.racing_line.viaduct_of`` on the track fitted as the
    optimiser fits it), or None when the lap is shorter than twice the viaduct (the demo runs without one)."""
    try:
        fitted = track_from_points(track["x_m"], track["y_m"], track["w_tr_right_m"], track["w_tr_left_m"],
                                   allow_crossings=True, clip_inner_width=True)
    except TrackError:
        return None
    return viaduct_of(fitted)


def _distance_to_loop(px, py, x, y):
    """Distance (m) of each point (px, py) to the closed polyline (x, y)."""
    ax, ay = np.asarray(x, float), np.asarray(y, float)
    bx, by = np.roll(ax, -1), np.roll(ay, -1)
    dx, dy = bx - ax, by - ay
    l2 = np.maximum(dx * dx + dy * dy, 1e-12)
    qx, qy = np.asarray(px, float)[:, None], np.asarray(py, float)[:, None]
    t = np.clip(((qx - ax) * dx + (qy - ay) * dy) / l2, 0.0, 1.0)
    return np.min(np.hypot(qx - (ax + t * dx), qy - (ay + t * dy)), axis=1)


def _same_track(a: dict, b: dict, tol_m: float = 1.5) -> bool:
    """Whether two tracks have the same centre line (each point of either within ``tol_m`` of the
    other's polyline: a CSV and the optimiser's smoothed, resampled copy are the same track;
    moving a control point by a few metres is a different track)."""
    return bool(np.max(_distance_to_loop(a["x_m"], a["y_m"], b["x_m"], b["y_m"])) <= tol_m and
                np.max(_distance_to_loop(b["x_m"], b["y_m"], a["x_m"], a["y_m"])) <= tol_m)


def _line_for(racing_line_json, track_csv) -> tuple[dict, dict]:
    """The racing-line data for the page and whether it is out of date for the track."""
    line = load_racing_line(racing_line_json) if racing_line_json is not None else None
    track = _csv_track(track_csv) if track_csv is not None else None
    if line is None and track is None:
        raise ValueError("build needs a racing line (racing_line_json) or a track (track_csv)")
    if line is not None and (track is None or _same_track(line["track"], track)):
        return line, {"stale": False, "note": f"optimal line, lap {line['lap_time_s']:.3f} s"}
    if line is not None:
        data = dict(line)
        data["track"], data["line"], data["lap_time_s"] = track, None, None
        return data, {"stale": True, "note": "racing line out of date for this track: following the centre line"}
    return ({"schema": RACING_LINE_SCHEMA, "lap_time_s": None, "status": "not solved", "track": track,
             "viaduct": _default_viaduct(track), "line": None},
            {"stale": True, "note": "no racing line for this track: following the centre line"})


def build(out_dir, racing_line_json=None, track_csv=None) -> Path:
    """Write the demo folder and return the path of its ``index.html``.

    Parameters
    ----------
    out_dir : folder to write (created; existing generated files are overwritten).
    racing_line_json : path (or dict) of the optimiser's ``racing_line.json``.
    track_csv : optional track CSV; if it differs from the line's track (or there is no line) the
        page follows the centre line and says the racing line is out of date.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    line, info = _line_for(racing_line_json, track_csv)
    car = _car_of(line)
    for name in STATIC_FILES:
        shutil.copyfile(STATIC_DIR / name, out / name)
    for name in OPTIONAL_STATIC_FILES:
        if (STATIC_DIR / name).exists():
            shutil.copyfile(STATIC_DIR / name, out / name)
        else:  # keep the page free of failed requests; the app shows "not available"
            (out / name).write_text(f"// {name} is not part of this build.\n")
    funcs = _physics_functions()
    header = f"mphub demo physics: {', '.join(funcs)} (dt = {DT} s)"
    (out / "physics.js").write_text(js.emit_module(funcs, "classic", "mphubPhysics", header))
    (out / "physics.mjs").write_text(js.emit_module(funcs, "esm", header=header))
    text = json.dumps(line)
    (out / "racing_line.json").write_text(text)
    (out / "racing_line.js").write_text("// Generated by mphub codegen.web from racing_line.json.\n"
                                        "window.MPHUB_RACING_LINE = " + text + ";\n")
    (out / "data.js").write_text(_data_js(car, info))
    check = crosscheck_data(car.vector(), seed_bridge().vector())
    (out / "crosscheck.js").write_text("// Generated by mphub codegen.web: CasADi reference values.\n"
                                       "window.MPHUB_CROSSCHECK = " + json.dumps(check) + ";\n")
    return out / "index.html"
