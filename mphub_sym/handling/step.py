"""The step-steer test (ISO 7401) from the 250 Hz RK4 rollout of the registry's step.

From straight running at speed V the road-wheel steer ramps linearly, in ``ramp`` seconds, to
the steer of the trim at V and the chosen lateral acceleration; the throttle ramps alongside from
the straight-running value to the trim's, so the response settles on that trim (ISO 7401 holds the
pedal instead, and the speed then drifts on the car's slow longitudinal mode). The rollout is the
registry's ``car_step`` (``bicycle_step`` for the bicycle), whose load transfer is the explicit
model's 4 fixed-point iterations, stepped in compiled C when the caller passes a compiled rollout
(``codegen.c.Stepper(...).rollout``) and otherwise in CasADi's SX virtual machine.

Times are measured from the instant the steer reaches half its final value (ISO 7401's origin):
the yaw-rate *response time* to 90 % of the steady-state yaw rate, the *peak response time* to its
maximum, and the *overshoot* ``(r_max - r_ss) / r_ss``, with ``r_ss`` the trim's yaw rate.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from .. import registry
from ..integrate import DT
from ..params import CarParams
from .model import car_vector
from .trim import Trim, trim

__all__ = ["StepSteer", "step_steer", "vm_rollout", "STEP_FUNCTIONS"]

STEP_FUNCTIONS = {"double-track": "car_step", "bicycle": "bicycle_step"}
"""The registry's 250 Hz step of each model."""


@dataclass(frozen=True)
class StepSteer:
    """A step-steer rollout and its ISO 7401 figures (SI units, angles in rad).

    ``t`` (s, from the start of the ramp) and per sample the state ``vx``, ``vy``, ``r`` at that
    time (the first sample is the initial state) and the inputs ``delta``, ``thr`` held from it to
    the next sample. ``target`` is the
    trim the test aims at. ``response_time`` and ``peak_response_time`` (s, from the 50 % steer
    instant ``t50``), ``overshoot`` (-, 0 when the yaw rate never exceeds ``r_ss``; the peak time is
    then None), ``final_yaw_rate`` (the rollout's last sample) and its relative difference from
    the trim's ``final_error``; ``engine`` says how the rollout ran.
    """

    model: str
    speed: float
    ramp: float
    duration: float
    engine: str
    target: Trim
    t: np.ndarray
    delta: np.ndarray
    thr: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    r: np.ndarray
    t50: float
    response_time: float | None
    peak_response_time: float | None
    overshoot: float
    final_yaw_rate: float
    final_error: float

    COLUMNS = ("t_s", "delta_rad", "thr", "vx_m_s", "vy_m_s", "r_rad_s", "beta_rad")

    @property
    def yaw_rate_ss(self) -> float:
        return self.target.yaw_rate

    def table(self) -> np.ndarray:
        return np.column_stack([self.t, self.delta, self.thr, self.vx, self.vy, self.r, np.arctan2(self.vy, self.vx)])

    def as_dict(self) -> dict:
        tg = self.target
        return {"model": self.model, "speed_m_s": self.speed, "ay_m_s2": tg.ay, "ramp_s": self.ramp,
                "duration_s": self.duration, "dt_s": DT, "engine": self.engine, "delta_final_rad": tg.delta,
                "thr_final": tg.thr, "t50_s": self.t50, "yaw_rate_ss_rad_s": tg.yaw_rate,
                "response_time_s": self.response_time, "peak_response_time_s": self.peak_response_time,
                "overshoot": self.overshoot, "final_yaw_rate_rad_s": self.final_yaw_rate,
                "final_yaw_rate_rel_error": self.final_error,
                "yaw_rate_gain_1_s": tg.yaw_rate / tg.delta, "sideslip_gain": tg.beta / tg.delta,
                "ay_gain_m_s2_per_rad": tg.ay / tg.delta, "target_trim": tg.as_dict()}


_CHUNK = 250
"""Steps per call of the virtual machine's rollout (one second at 250 Hz)."""


@lru_cache(maxsize=None)
def _vm_chunk(model: str) -> ca.Function:
    """``(x0, U, P) -> X``: ``_CHUNK`` steps of the model's registry step (mapaccum)."""
    return registry.get(STEP_FUNCTIONS[model]).mapaccum(_CHUNK)


def vm_rollout(model: str, car: CarParams):
    """``(x0, U) -> X`` in CasADi's SX virtual machine: ``U`` (N, 3) held over each step, ``X``
    (N, 6) the state after each step (the signature of ``codegen.c.Stepper.rollout``). The steps
    run one second at a time (a mapaccum of ``N`` steps takes seconds to build for a minute)."""
    chunk = _vm_chunk(model)
    P = np.tile(car_vector(car)[:, None], (1, _CHUNK))

    def rollout(x0, U):
        U = np.asarray(U, float)
        n = U.shape[0]
        pad = np.vstack([U, np.repeat(U[-1:], (-n) % _CHUNK, axis=0)])
        X, x = [], np.asarray(x0, float)
        for k in range(0, len(pad), _CHUNK):
            Xk = np.array(chunk(x, pad[k:k + _CHUNK].T, P))
            X.append(Xk)
            x = Xk[:, -1]
        return np.hstack(X)[:, :n].T
    return rollout


def _first_crossing(t: np.ndarray, y: np.ndarray, level: float) -> float | None:
    """First time ``y`` reaches ``level`` (linear interpolation between samples)."""
    above = np.flatnonzero(y >= level)
    if not len(above):
        return None
    k = int(above[0])
    if k == 0:
        return float(t[0])
    return float(t[k - 1] + (level - y[k - 1]) / (y[k] - y[k - 1]) * (t[k] - t[k - 1]))


def step_steer(car: CarParams, speed: float, ay: float, *, ramp: float = 0.1, duration: float = 60.0,
               model: str = "double-track", rollout=None, engine: str | None = None) -> StepSteer:
    """Step steer at ``speed`` (m/s) to the steer that holds ``ay`` (m/s^2, > 0: a left turn) in
    steady state, the steer ramped in ``ramp`` s, rolled out for ``duration`` s at 250 Hz.

    ``rollout`` is ``(x0, U) -> X`` as ``codegen.c.Stepper(step, car.vector()).rollout`` (the
    compiled C path) with ``engine`` naming it; by default the SX virtual machine
    (:func:`vm_rollout`). Raises ``BeyondGripLimit`` for an ``ay`` beyond the grip limit."""
    car_vector(car)
    if not (isinstance(ay, (int, float)) and math.isfinite(ay) and ay > 0):
        raise ValueError(f"ay must be a positive number of m/s^2, got {ay!r}")
    if not (math.isfinite(ramp) and DT <= ramp <= 10.0):
        raise ValueError(f"ramp must be between {DT:g} s and 10 s, got {ramp!r}")
    if not (math.isfinite(duration) and ramp + 1.0 <= duration <= 3600.0):
        raise ValueError(f"duration must be between ramp + 1 s and 3600 s, got {duration!r}")
    target = trim(car, speed, ay=ay, model=model)
    straight = trim(car, target.speed, ay=0.0, model=model)
    n = int(round(duration / DT))
    t_mid = (np.arange(n) + 0.5) * DT                  # each step holds the ramp's value at its middle
    share = np.clip(t_mid / ramp, 0.0, 1.0)
    delta = share * target.delta
    thr = straight.thr + share * (target.thr - straight.thr)
    U = np.column_stack([delta, thr, np.zeros(n)])
    x0 = np.array([0.0, 0.0, 0.0, target.speed, 0.0, 0.0])
    if rollout is None:
        rollout, engine = vm_rollout(model, car), "SX virtual machine"
    X = np.vstack([x0, np.asarray(rollout(x0, U), float)])
    t = np.arange(n + 1) * DT
    r = X[:, 5]
    r_ss = target.yaw_rate
    t50 = 0.5 * ramp
    t90 = _first_crossing(t, r, 0.9 * r_ss)
    k_max = int(np.argmax(r))
    overshoot = max(0.0, float(r[k_max] / r_ss - 1.0))
    return StepSteer(
        model=model, speed=target.speed, ramp=float(ramp), duration=n * DT, engine=engine or "custom rollout",
        target=target, t=t, delta=np.append(delta, delta[-1]), thr=np.append(thr, thr[-1]),
        vx=X[:, 3], vy=X[:, 4], r=r, t50=t50, response_time=None if t90 is None else t90 - t50,
        peak_response_time=float(t[k_max] - t50) if overshoot > 0 else None, overshoot=overshoot,
        final_yaw_rate=float(r[-1]), final_error=float(r[-1] / r_ss - 1.0))
