"""mphub-sym: the symbolic core of the Multiphysics Hub.

One race car (double-track, Pacejka tyres, load transfer, aero) and a modal moving-load bridge,
written once as CasADi expressions. The public API::

    import mphub_sym as ms
    step = ms.car_step(dt=0.004)                 # casadi.Function (x, u, p) -> x_next
    x1 = step([0, 0, 0, 20, 0, 0], [0.05, 0.3, 0], ms.seed_car().vector())
"""
from .car import INPUT_NAMES, INPUT_UNITS, OCP_INPUT_NAMES, STATE_NAMES, STATE_UNITS, WHEELS
from .integrate import DT, rk4
from .params import (BridgeParams, CarParams, car_by_name, load_car_toml, seed_bridge, seed_car,
                     tum_racecar)
from .simulate import rollout
from .registry import (REGISTRY, bicycle_step, bridge_response, bridge_rhs, bridge_step,
                       car_diagnostics, car_ocp_diagnostics, car_ocp_forces, car_ocp_rhs, car_rhs, car_rollout, car_step,
                       coupled_step, get)

__all__ = [
    "BridgeParams", "CarParams", "DT", "INPUT_NAMES", "INPUT_UNITS", "OCP_INPUT_NAMES", "REGISTRY",
    "STATE_NAMES", "STATE_UNITS", "WHEELS", "bicycle_step", "bridge_response", "bridge_rhs",
    "bridge_step", "car_by_name", "car_diagnostics", "car_ocp_diagnostics", "car_ocp_forces", "car_ocp_rhs", "car_rhs",
    "car_rollout", "car_step", "coupled_step", "get", "load_car_toml", "rk4", "seed_bridge",
    "seed_car", "tum_racecar", "rollout",
]
__version__ = "0.1.0"
