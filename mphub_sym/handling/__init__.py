"""Handling analysis of the car models: trim, grip limit, the constant-radius handling diagram
(ISO 4138), linearisation and the linear car against speed, and the step steer (ISO 7401).

Everything is computed from the registry's model, exactly: trims by CasADi's Newton rootfinder
on the symbolic Jacobian (the double-track car's load transfer exact), Jacobians by AD, the grip
limit by a small IPOPT problem, the step steer from the 250 Hz RK4 step. Every function returns a
frozen dataclass::

    import mphub_sym as ms
    from mphub_sym import handling
    car = ms.seed_car()
    t = handling.trim(car, 20.0, ay=4.0)            # Trim: delta, beta, thr, wheel loads, ...
    lim = handling.grip_limit(car, 20.0)            # GripLimit: ay_max at 20 m/s
    d = handling.handling_diagram(car, radius=40.0)  # HandlingDiagram: delta - L/R against ay, K at 0.4 g
    f = handling.linear_figures(car, 20.0)          # LinearFigures: eigenvalues, wn, zeta, gains
    s = handling.step_steer(car, 20.0, 4.0)         # StepSteer: response time, overshoot

``mphub handling`` runs all of it and writes ``handling.json`` (schema ``mphub.handling/1``),
CSVs and plots (docs/handling.md).
"""
from .diagram import (K_AY_G, HandlingDiagram, deg_per_g, handling_diagram, handling_diagrams, understeer_ay,
                      understeer_gradient_at)
from .linear import LinearFigures, Linearisation, SpeedSweep, linear_figures, linearise, speed_sweep
from .model import MODELS, Model, car_model
from .report import SCHEMA, SUMMARY_SCHEMA, HandlingReport, analyse, report_json, summary_table, write_report
from .step import STEP_FUNCTIONS, StepSteer, step_steer, vm_rollout
from .trim import (MIN_SPEED, TRIM_TOL, BeyondGripLimit, GripLimit, Trim, TrimError, grip_limit, radius_limit,
                   trim, trim_at_steer, trims_on_radius)

__all__ = [
    "BeyondGripLimit", "GripLimit", "HandlingDiagram", "HandlingReport", "K_AY_G", "LinearFigures",
    "Linearisation", "MIN_SPEED", "MODELS", "Model", "SCHEMA", "STEP_FUNCTIONS", "SUMMARY_SCHEMA", "SpeedSweep",
    "StepSteer", "TRIM_TOL", "Trim", "TrimError", "analyse", "car_model", "deg_per_g", "grip_limit",
    "handling_diagram", "handling_diagrams", "linear_figures", "linearise", "radius_limit", "report_json",
    "speed_sweep", "step_steer", "summary_table", "trim", "trim_at_steer", "trims_on_radius", "understeer_ay",
    "understeer_gradient_at", "vm_rollout", "write_report",
]
