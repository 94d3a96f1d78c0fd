"""Cornering and braking manoeuvre of the double-track car, with the per-wheel loads plotted.

The seed car accelerates from 20 m/s, turns left into a steady corner, brakes hard on its rear
wheels in a straight line, then pulls a handbrake turn. Stepped with the registry's 250 Hz RK4 rollout; the per-wheel
loads, lateral acceleration and path are plotted to ``OUT/cornering_braking.png``.

Run: ``python examples/cornering_braking.py [--out DIR]``
"""
from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import mphub_sym as ms  # noqa: E402


def manoeuvre(dt: float = ms.DT) -> tuple[np.ndarray, np.ndarray]:
    """Time and inputs ``[delta, thr, hb]`` (3 x N) of the manoeuvre."""
    t = np.arange(0.0, 12.0, dt)
    corner, braking, handbrake = (t >= 2) & (t < 6), (t >= 6) & (t < 8.5), (t >= 8.5) & (t < 9.0)
    delta = np.where(corner, 0.03, 0.0) + np.where(t >= 8.5, 0.2, 0.0)
    thr = np.where(t < 2, 0.3, np.where(corner, 0.15, np.where(braking, -1.0, 0.0)))
    hb = np.where(handbrake, 1.0, 0.0)
    return t, np.vstack([delta, thr, hb])


def main(out: Path) -> Path:
    car = ms.seed_car()
    t, U = manoeuvre()
    n = t.size
    X = np.array(ms.car_rollout(n)(np.array([0, 0, 0, 20.0, 0, 0]), U, car.vector()))
    Xs = np.hstack([np.array([[0, 0, 0, 20.0, 0, 0]]).T, X[:, :-1]])  # state at each input
    diag = ms.car_diagnostics().map(n)(Xs, U, np.tile(car.vector()[:, None], (1, n)))
    Fz, ay = np.array(diag[0]), np.array(diag[6]).ravel()
    static = car.m * car.g / 4

    fig, ax = plt.subplots(3, 1, figsize=(9, 10))
    for i, name in enumerate(ms.WHEELS):
        ax[0].plot(t, Fz[i] / static * 100, label=name)
    ax[0].set_ylabel("wheel load, % of static")
    ax[0].legend(ncol=4)
    ax[0].set_title("Seed car: corner (2-6 s), braking (6-8.5 s), handbrake turn (8.5-9 s)")
    ax[1].plot(t, ay / car.g, label="ay / g")
    ax[1].plot(t, X[3] / 10, label="vx / 10, m/s")
    ax[1].set_xlabel("t, s")
    ax[1].legend()
    ax[2].plot(X[0], X[1])
    ax[2].set_aspect("equal")
    ax[2].set_xlabel("X, m")
    ax[2].set_ylabel("Y, m")
    fig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    path = out / "cornering_braking.png"
    fig.savefig(path, dpi=90)
    plt.close(fig)
    print(f"peak front load under braking: {Fz[:2, (t > 6) & (t < 8.5)].max() / static * 100:.0f} % of static; "
          f"wrote {path}")
    return path


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out"))
    main(parser.parse_args().out)
