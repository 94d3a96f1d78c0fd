"""Cost of the handling analysis: a 100-point handling diagram and a 50-speed root locus.

    python3 benchmarks/bench_handling.py [--repeats 5] [--model double-track|bicycle] [--json]

Every row is timed in this process: the first run (which builds the CasADi Functions, the
rootfinders and the IPOPT problem, each once per process) and then ``--repeats`` runs, of which
the median and the best are printed. The baseline is one trim (Newton from straight running at
20 m/s to 4 m/s^2); ``x trim`` is each row's median over the baseline's median, so the ratios stay
meaningful on a loaded machine where the absolute times do not. Rows:

* ``trim``: one trim (the baseline);
* ``grip_limit``: the largest lateral acceleration at 20 m/s (continuation, then the throttle's
  bound by Newton or a fold by IPOPT);
* ``handling_diagram_100``: the constant-radius diagram on 40 m with 100 points (its limit, 99
  trims by continuation, the slope by implicit differentiation, a linearisation per point);
* ``root_locus_50``: linear figures at straight running at 50 speeds from 5 to 60 m/s, with the
  characteristic and critical speeds searched;
* ``step_steer_vm`` / ``step_steer_c``: the 60 s step steer (15,000 steps at 250 Hz) in CasADi's
  virtual machine and in compiled C (the latter only where a C compiler works).
"""
from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np


def _timed(fn, repeats: int) -> dict:
    t0 = time.perf_counter()
    fn()
    first = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return {"first_s": first, "median_s": float(np.median(times)), "best_s": float(np.min(times)),
            "repeats": repeats}


def measure(repeats: int = 5, model: str = "double-track") -> list[dict]:
    """The rows described in the module docstring."""
    import mphub_sym as ms
    from mphub_sym import handling as h
    car = ms.seed_car()
    speeds = np.linspace(5.0, 60.0, 50)
    cases = [
        ("trim", lambda: h.trim(car, 20.0, ay=4.0, model=model)),
        ("grip_limit", lambda: h.grip_limit(car, 20.0, model=model)),
        ("handling_diagram_100", lambda: h.handling_diagram(car, 40.0, 100, model=model)),
        ("root_locus_50", lambda: h.speed_sweep(car, speeds, model=model)),
        ("step_steer_vm", lambda: h.step_steer(car, 20.0, 4.0, duration=60.0, model=model)),
    ]
    try:
        from codegen.c import CodegenError, Stepper
        stepper = Stepper(h.STEP_FUNCTIONS[model], car.vector())
        cases.append(("step_steer_c", lambda: h.step_steer(car, 20.0, 4.0, duration=60.0, model=model,
                                                            rollout=stepper.rollout, engine="compiled C")))
    except (ImportError, CodegenError) as exc:          # no compiler: the C row is left out, and said so
        print(f"note: no compiled rollout ({exc}); step_steer_c left out", file=sys.stderr)
    rows = [{"case": name, "model": model, **_timed(fn, repeats)} for name, fn in cases]
    base = rows[0]["median_s"]
    for r in rows:
        r["x_trim"] = r["median_s"] / base
    return rows


def format_table(rows: list[dict]) -> str:
    head = f"{'case':<22}{'first s':>10}{'median s':>11}{'best s':>10}{'x trim':>9}"
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(f"{r['case']:<22}{r['first_s']:>10.4f}{r['median_s']:>11.4f}{r['best_s']:>10.4f}"
                     f"{r['x_trim']:>9.1f}")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="timed runs after the first (default 5)")
    parser.add_argument("--model", choices=("double-track", "bicycle"), default="double-track")
    parser.add_argument("--json", action="store_true", help="print the rows as JSON")
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error("--repeats must be at least 1")
    rows = measure(args.repeats, args.model)
    print(json.dumps(rows, indent=1) if args.json else format_table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
