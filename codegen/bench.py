"""How fast each stepping path runs the double-track RK4 step at 250 Hz.

Measured in one process, medians over repeats, each path on the same inputs (a steering and
throttle programme with hard braking, handbrake turns, standstill and reverse):

* ``numpy``: ``codegen.numpy_reference`` stepped in a Python loop (the baseline);
* ``sx_vm``: the registry's ``car_step`` in CasADi's SX virtual machine, through ``Function.buffer``
  (so Python's per-call conversion cost, ~100 µs, is not counted against it);
* ``c_step``: the compiled single call, from Python, one call per step;
* ``c_rollout``: the compiled N-step rollout (the loop in C), from Python;
* ``c_batch``: one step of many cars at once (structure of arrays), exact math, 1 thread and all
  threads; ``c_batch_vector``: the same with glibc's vector math (libmvec);
* ``c_rollout_vector``: the rollout in the vector math mode (libmvec, same-depth calls bundled
  four at a time: a car's bits alone are those it gets in a vector batch);
* with ``--fast-math``, ``c_rollout_fast_math``: the rollout built with ``-ffast-math``.

Each row has ``path``, ``ns_per_step`` (per car-step for batches), ``steps_per_s``,
``ratio_to_numpy`` and ``ratio_to_sx_vm`` (how many times faster, from the medians),
``best_ns_per_step`` (the fastest repeat: the machine is shared), ``threads``, ``repeats``,
``omp_wait_policy`` (``passive`` unless set: see ``codegen.c``; ``OMP_WAIT_POLICY=active`` lets
the batch threads spin between the back-to-back batches, faster on idle cores), and
``max_abs_vs_sx_vm``, the largest absolute difference from the SX VM on any state over the
measured steps (0 means bit-identical).
"""
from __future__ import annotations

import os
import time

__all__ = ["measure", "format_table", "demanding_inputs"]


def demanding_inputs(n_steps: int):
    """A demanding input programme ``U`` (n_steps, 3) from ``x0`` at 20 m/s: sinusoidal steer with
    throttle, hard braking to a standstill, a handbrake turn, reversing, and back."""
    import numpy as np
    t = np.arange(n_steps) * 0.004
    phase = (np.arange(n_steps) // 1250) % 8
    delta = 0.12 * np.sin(1.3 * t)
    thr = np.select([phase == 0, phase == 1, phase == 2, phase == 3, phase == 4, phase == 5],
                    [0.6, -1.0, 0.4, -1.0, -0.5, 0.0], 0.8)
    hb = np.where(phase == 2, 1.0, 0.0) * (np.arange(n_steps) % 1250 < 400)
    delta = np.where(phase == 2, 0.5, delta)
    U = np.column_stack([delta, thr, hb])
    x0 = np.array([0.0, 0.0, 0.0, 20.0, 0.0, 0.0])
    return x0, U


def _median_time(fn, repeats: int) -> tuple[float, float, int]:
    """Median and best wall time of ``fn()`` over ``repeats`` runs, in s, and ``repeats``."""
    import numpy as np
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times)), float(np.min(times)), repeats


def _sx_vm_rollout(f, x0, U, p):
    """Steps with the SX VM through ``Function.buffer`` (about 1 µs of Python per call)."""
    import numpy as np
    buf, trigger = f.buffer()
    x, u, pv, out = np.array(x0, dtype=float), np.zeros(3), np.array(p, dtype=float), np.zeros(6)
    for i, a in enumerate((x, u, pv)):
        buf.set_arg(i, memoryview(a))
    buf.set_res(0, memoryview(out))
    X = np.empty((len(U), 6))
    for k in range(len(U)):
        u[:] = U[k]
        trigger()
        X[k] = out
        x[:] = out
    return X


def measure(repeats: int = 7, n_steps: int = 10000, numpy_steps: int = 200, n_cars: int = 1000,
            vector: bool = True, fast_math: bool = False, cache=None, compiled: bool = True) -> list[dict]:
    """Run the benchmark; returns the rows (see the module docstring). ``compiled=False`` times
    the ``numpy`` and ``sx_vm`` paths only (no C compiler needed)."""
    import numpy as np

    from mphub_sym import registry
    from mphub_sym.params import seed_car

    from . import numpy_reference
    from .c import Stepper

    car = seed_car()
    p = car.vector()
    f = registry.car_step()
    x0, U = demanding_inputs(n_steps)
    Us = U[:numpy_steps]
    rows = []

    def row(path, times, steps, diff, threads=1):
        median, best, count = times
        rows.append({"path": path, "ns_per_step": median / steps * 1e9, "steps_per_s": steps / median,
                     "best_ns_per_step": best / steps * 1e9, "threads": threads, "repeats": count,
                     "max_abs_vs_sx_vm": diff})

    X_vm_short = _sx_vm_rollout(f, x0, Us, p)
    X_np = numpy_reference.car_rollout(x0, Us, car)
    row("numpy", _median_time(lambda: numpy_reference.car_rollout(x0, Us, car), max(3, repeats // 2)),
        numpy_steps, float(np.abs(X_np - X_vm_short).max()))
    row("sx_vm", _median_time(lambda: _sx_vm_rollout(f, x0, Us, p), repeats), numpy_steps, 0.0)
    if not compiled:
        return _with_ratios(rows)

    st = Stepper(f, p, cache=cache)

    def c_steps():
        x = x0
        out = np.empty((numpy_steps, 6))
        for k in range(numpy_steps):
            x = st.step(x, Us[k], out=out[k])
        return out

    row("c_step", _median_time(c_steps, repeats), numpy_steps, float(np.abs(c_steps() - X_vm_short).max()))

    X_vm = _sx_vm_rollout(f, x0, U, p)
    X_c = st.rollout(x0, U)
    row("c_rollout", _median_time(lambda: st.rollout(x0, U, out=X_c), repeats), n_steps,
        float(np.abs(X_c - X_vm).max()))

    if vector:
        vr = Stepper(f, p, math="vector", cache=cache)
        X_vr = vr.rollout(x0, U)
        row("c_rollout_vector", _median_time(lambda: vr.rollout(x0, U, out=X_vr), repeats), n_steps,
            float(np.abs(X_vr - X_vm).max()))

    if fast_math:
        fm = Stepper(f, p, fast_math=True, cache=cache)
        X_fm = fm.rollout(x0, U)
        row("c_rollout_fast_math", _median_time(lambda: fm.rollout(x0, U, out=X_fm), repeats), n_steps,
            float(np.abs(X_fm - X_vm).max()))

    # batch: n_cars cars spread over the rollout's states and inputs
    pick = np.linspace(0, n_steps - 1, n_cars).astype(int)
    XB, UB = np.ascontiguousarray(X_vm[pick].T), np.ascontiguousarray(U[pick].T)
    ref = np.array(f.map(n_cars)(XB, UB, p))
    out = np.empty_like(XB)
    all_threads = os.cpu_count() or 1
    variants = [("c_batch", "exact", 1), ("c_batch", "exact", all_threads)]
    if vector:
        variants += [("c_batch_vector", "vector", 1), ("c_batch_vector", "vector", all_threads)]
    for path, math, threads in variants:
        sb = Stepper(f, p, math=math, threads=threads, cache=cache)
        sb.batch(XB, UB, out=out)
        diff = float(np.abs(out - ref).max())
        row(path, _median_time(lambda: sb.batch(XB, UB, out=out), repeats * 5), n_cars, diff, threads)
    return _with_ratios(rows)


def _with_ratios(rows: list[dict]) -> list[dict]:
    """The rows with ``omp_wait_policy`` and the ratios to the numpy (first) and SX VM (second) rows."""
    for r in rows:
        r["omp_wait_policy"] = os.environ.get("OMP_WAIT_POLICY", "")
    numpy_ns = rows[0]["ns_per_step"]
    vm_ns = rows[1]["ns_per_step"]
    for r in rows:
        r["ratio_to_numpy"] = numpy_ns / r["ns_per_step"]
        r["ratio_to_sx_vm"] = vm_ns / r["ns_per_step"]
    return rows


def format_table(rows: list[dict]) -> str:
    """The rows as a fixed-width text table."""
    head = (f"{'path':<20}{'threads':>8}{'ns/step':>10}{'best':>9}{'steps/s':>11}{'x numpy':>9}{'x SX VM':>9}"
            f"{'max |d| vs VM':>15}")
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(f"{r['path']:<20}{r['threads']:>8}{r['ns_per_step']:>10.0f}{r['best_ns_per_step']:>9.0f}"
                     f"{r['steps_per_s']:>11.3g}{r['ratio_to_numpy']:>9.1f}{r['ratio_to_sx_vm']:>9.2f}"
                     f"{r['max_abs_vs_sx_vm']:>15.2g}")
    return "\n".join(lines)
