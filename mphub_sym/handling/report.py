"""The whole handling analysis of one car, its files and its summary table.

:func:`analyse` runs every analysis and returns a :class:`HandlingReport`; :func:`write_report`
writes ``handling.json`` (schema ``mphub.handling/1``), ``summary.json`` (schema
``mphub.handling_summary/1``), one CSV per curve and the plots into a folder, which a caller
publishes as a whole (``mphub_sym.atomic.StagingFolder``, as ``mphub handling`` does).
"""
from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..atomic import atomic_write_text
from ..json_data import json_safe
from ..params import CarParams
from .diagram import HandlingDiagram, deg_per_g, handling_diagrams, share_text
from .linear import Linearisation, LinearFigures, SpeedSweep, linear_figures, linearise, speed_sweep
from .step import StepSteer, step_steer
from .trim import GripLimit, Trim, grip_limit, trim

__all__ = ["HandlingReport", "analyse", "report_json", "summary_json", "write_report", "summary_table",
           "SCHEMA", "SUMMARY_SCHEMA", "HANDLING_FILES"]

SCHEMA = "mphub.handling/1"
SUMMARY_SCHEMA = "mphub.handling_summary/1"


@dataclass(frozen=True)
class HandlingReport:
    """Every result of one handling analysis (see the fields' own classes for units)."""

    car: CarParams
    car_name: str
    car_source: str | None
    model: str
    trim: Trim
    grip_limit: GripLimit
    linearisation: Linearisation
    linear: LinearFigures
    diagrams: list
    sweep: SpeedSweep
    step: StepSteer


def analyse(car: CarParams, *, speed: float = 20.0, ay: float = 4.0, radius: float = 40.0, shares=None,
            n_points: int = 50, speeds=None, ramp: float = 0.1, duration: float = 60.0,
            model: str = "double-track", rollout=None, engine: str | None = None, car_name: str = "car",
            car_source: str | None = None, should_stop=None) -> HandlingReport:
    """Trim at ``speed``/``ay``, the grip limit there, the linearisation at the trim, the
    constant-radius handling diagrams on ``radius`` with ``tllt_f`` at ``shares``, the linear
    figures over ``speeds`` (default 50 speeds from 5 to 60 m/s) and the step steer at
    ``speed`` to ``ay`` (``rollout``: see :func:`mphub_sym.handling.step.step_steer`).
    ``should_stop()`` is asked between the analyses; True raises ``KeyboardInterrupt``."""
    def check_stop():
        if should_stop is not None and should_stop():
            raise KeyboardInterrupt

    speeds = np.linspace(5.0, 60.0, 50) if speeds is None else np.asarray(speeds, float)
    t = trim(car, speed, ay=ay, model=model)
    limit = grip_limit(car, speed, model=model)
    lin = linearise(car, t)
    check_stop()
    diagrams = handling_diagrams(car, radius, shares, n_points, model=model)
    check_stop()
    sweep = speed_sweep(car, speeds, model=model)
    check_stop()
    step = step_steer(car, speed, ay, ramp=ramp, duration=duration, model=model, rollout=rollout,
                      engine=engine)
    return HandlingReport(car=car, car_name=car_name, car_source=car_source, model=model, trim=t,
                          grip_limit=limit, linearisation=lin, linear=linear_figures(car, speed, model=model),
                          diagrams=diagrams, sweep=sweep, step=step)


# ---------------------------------------------------------------- JSON
def _linear_dict(f: LinearFigures) -> dict:
    return {"speed_m_s": f.speed, "eigenvalues": [[float(e.real), float(e.imag)] for e in f.eigenvalues],
            "natural_frequency_rad_s": f.natural_frequency, "natural_frequency_hz": f.natural_frequency_hz,
            "damping": f.damping,
            "yaw_rate_gain_1_s": f.yaw_rate_gain, "sideslip_gain": f.sideslip_gain,
            "understeer_gradient_rad_per_m_s2": f.understeer_gradient}


HANDLING_FILES = ("handling.json", "summary.json", "handling_diagram_tllt_f_*.csv", "linear_vs_speed.csv",
                  "step_steer.csv", "handling_diagram.png", "root_locus.png", "linear_vs_speed.png", "step_steer.png")
"""Glob patterns of every name :func:`write_report` may write in its folder (a user's file of
one of them is refused before any work; every other file is kept)."""


def _files(report: HandlingReport, plots: bool) -> dict:
    files = {"handling_json": "handling.json", "summary": "summary.json",
             "handling_diagram_csv": [diagram_csv_name(d) for d in report.diagrams],
             "linear_vs_speed_csv": "linear_vs_speed.csv", "step_steer_csv": "step_steer.csv"}
    if plots:
        files["plots"] = ["handling_diagram.png", "root_locus.png", "linear_vs_speed.png", "step_steer.png"]
    return files


def report_json(report: HandlingReport, plots: bool = True) -> dict:
    """The ``handling.json`` document (schema ``mphub.handling/1``, documented in docs/handling.md)."""
    doc = {
        "schema": SCHEMA,
        "model": report.model,
        "load_transfer": ("exact: the accelerations that set the wheel loads are unknowns of the trim"
                          if report.model == "double-track" else "none (bicycle: static axle loads plus downforce)"),
        "car": {"name": report.car_name, "source": report.car_source, "parameters": report.car.as_dict()},
        "trim": report.trim.as_dict(),
        "grip_limit": report.grip_limit.as_dict(),
        "linearisation": {k: v for k, v in report.linearisation.as_dict().items() if k != "trim"},
        "linear_at_speed": _linear_dict(report.linear),
        "handling_diagram": {"test": "ISO 4138 steady-state circular test, constant radius",
                             "radius_m": report.diagrams[0].radius if report.diagrams else None,
                             "curves": [d.as_dict() for d in report.diagrams]},
        "linear_vs_speed": report.sweep.as_dict(),
        "step_steer": {"test": "ISO 7401 step steer", **report.step.as_dict()},
        "files": _files(report, plots),
    }
    return json_safe(doc)


def summary_json(report: HandlingReport, plots: bool = True) -> dict:
    """The ``summary.json`` of the result folder: the headline figures."""
    s, t, lim = report.step, report.trim, report.grip_limit
    return json_safe({
        "schema": SUMMARY_SCHEMA, "model": report.model, "car": report.car_name,
        "speed_m_s": t.speed, "ay_m_s2": t.ay, "delta_rad": t.delta, "beta_rad": t.beta, "thr": t.thr,
        "ay_max_m_s2": lim.ay_max, "limit_binding": lim.binding,
        "understeer_gradient_rad_per_m_s2": {share_text(d.tllt_f): d.understeer_gradient for d in report.diagrams},
        "understeer_gradient_at_ay_m_s2": {share_text(d.tllt_f): d.understeer_gradient_ay for d in report.diagrams},
        "natural_frequency_rad_s": report.linear.natural_frequency,
        "natural_frequency_hz": report.linear.natural_frequency_hz, "damping": report.linear.damping,
        "yaw_rate_gain_1_s": report.linear.yaw_rate_gain, "sideslip_gain": report.linear.sideslip_gain,
        "characteristic_speed_m_s": report.sweep.characteristic_speed,
        "critical_speed_m_s": report.sweep.critical_speed,
        "step_response_time_s": s.response_time, "step_peak_response_time_s": s.peak_response_time,
        "step_overshoot": s.overshoot, "step_final_yaw_rate_rel_error": s.final_error, "step_engine": s.engine,
        "delta_max_rad": report.car.delta_max, "trim_within_delta_max": bool(abs(t.delta) <= report.car.delta_max),
        "handling_diagram_max_steer_rad": {share_text(d.tllt_f): float(np.max(np.abs(d.delta))) for d in report.diagrams},
        "files": _files(report, plots),
    })


# ---------------------------------------------------------------- CSV
def diagram_csv_name(d: HandlingDiagram) -> str:
    """``handling_diagram_tllt_f_S.csv``: ``S`` the share with two decimals, more if it has them
    (:func:`share_text`: ``0.40``, ``0.001``), so that every curve has its own file."""
    return f"handling_diagram_tllt_f_{share_text(d.tllt_f, 2)}.csv"


def _csv_text(columns, rows) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for row in rows:
        w.writerow(["" if not np.isfinite(v) else repr(float(v)) for v in row])
    return buf.getvalue()


def write_report(report: HandlingReport, folder, plots: bool = True) -> list[Path]:
    """Write every file of the report into ``folder`` (existing); returns the paths written."""
    folder = Path(folder)
    written = []

    def text(name: str, content: str) -> None:
        written.append(atomic_write_text(folder / name, content))

    for d in report.diagrams:
        text(diagram_csv_name(d), _csv_text(d.COLUMNS, d.table()))
    text("linear_vs_speed.csv", _csv_text(report.sweep.COLUMNS, report.sweep.table()))
    text("step_steer.csv", _csv_text(report.step.COLUMNS, report.step.table()))
    if plots:
        from .plots import plot_all
        written.extend(plot_all(report, folder))
    text("handling.json", json.dumps(report_json(report, plots), indent=1, allow_nan=False) + "\n")
    text("summary.json", json.dumps(summary_json(report, plots), indent=1, allow_nan=False) + "\n")
    return written


# ---------------------------------------------------------------- table
def _fmt(v, spec: str = ".4g") -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, spec)


def summary_table(report: HandlingReport) -> str:
    """The headline figures as a printed table (quantity, value, unit)."""
    t, lim, lf, sw, st = report.trim, report.grip_limit, report.linear, report.sweep, report.step
    deg = math.degrees
    rows = [
        ("car / model", f"{report.car_name} / {report.model}", ""),
        (f"trim at {t.speed:g} m/s, ay {t.ay:.4g} m/s^2: radius", _fmt(t.radius), "m"),
        ("  steer delta", _fmt(deg(t.delta)), "deg"),
        ("  steer minus Ackermann (delta - L/R)", _fmt(deg(t.understeer_angle)), "deg"),
        ("  side-slip beta", _fmt(deg(t.beta)), "deg"),
        ("  yaw rate", _fmt(t.yaw_rate), "rad/s"),
        ("  throttle to hold the speed", _fmt(t.thr), "-"),
        ("  trim residual", _fmt(t.residual, ".1e"), "SI"),
        (f"grip limit at {lim.speed:g} m/s (limited by the {lim.binding})", _fmt(lim.ay_max), "m/s^2"),
    ]
    for d in report.diagrams:
        rows.append((f"understeer gradient at ay {d.understeer_gradient_ay:.4g} m/s^2 "
                     f"({d.understeer_gradient_ay / report.car.g:.3g} g), R = {d.radius:g} m, "
                     f"tllt_f = {share_text(d.tllt_f)}", _fmt(deg_per_g(d.understeer_gradient, report.car.g)), "deg/g"))
        rows.append((f"  limit on R = {d.radius:g} m", f"{d.limit.ay_max:.4g} at {d.limit.speed:.4g} m/s",
                     "m/s^2"))
    rows += [
        (f"yaw damping ratio at {lf.speed:g} m/s", _fmt(lf.damping), "-"),
        ("  natural frequency" + ("" if lf.natural_frequency is not None else " (none: overdamped)"),
         _fmt(lf.natural_frequency), "rad/s"),
        ("  natural frequency", _fmt(lf.natural_frequency_hz), "Hz"),
        ("  yaw-rate gain r/delta", _fmt(lf.yaw_rate_gain), "1/s"),
        ("  side-slip gain beta/delta", _fmt(lf.sideslip_gain), "-"),
        ("  understeer gradient (linear, straight running)", _fmt(deg_per_g(lf.understeer_gradient, report.car.g)),
         "deg/g"),
        (f"characteristic speed ({sw.speeds[0]:g}-{sw.speeds[-1]:g} m/s)", _fmt(sw.characteristic_speed), "m/s"),
        (f"critical speed ({sw.speeds[0]:g}-{sw.speeds[-1]:g} m/s)", _fmt(sw.critical_speed), "m/s"),
        (f"step steer at {st.speed:g} m/s to {st.target.ay:.4g} m/s^2: response time (90 %)",
         _fmt(st.response_time), "s"),
        ("  peak response time", _fmt(st.peak_response_time), "s"),
        ("  overshoot", _fmt(100 * st.overshoot), "%"),
        (f"  final yaw rate vs trim after {st.duration:g} s", _fmt(st.final_error, ".1e"), "rel."),
        ("  rollout", st.engine, ""),
    ]
    widths = [max(len(r[i]) for r in rows) for i in range(3)]
    return "\n".join(f"{a:<{widths[0]}}  {b:>{widths[1]}}  {c}" for a, b, c in rows)
