"""The car crossing a viaduct span: dynamic amplification factor against speed.

A constant moving load (the seed car's weight plus its downforce at that speed) crosses one 40 m
span; the mid-span deflection is stepped with the registry's RK4 bridge step at 250 Hz and the DAF
(peak |w_mid| over ``P L^3 / 48 EI``) is plotted against speed, with Frýba's closed-form series as
the reference curve, to ``OUT/bridge_daf.png``.

Run: ``python examples/bridge_crossing.py [--out DIR]``
"""
from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import mphub_sym as ms  # noqa: E402
from mphub_sym.aero import car_downforce  # noqa: E402
from mphub_sym.bridge_reference import fryba_midspan_deflection  # noqa: E402
from mphub_sym.verify import dynamic_amplification  # noqa: E402


def main(out: Path) -> Path:
    car, pb = ms.seed_car(), ms.seed_bridge()
    speeds = np.linspace(5, 90, 18)
    daf, daf_ref = [], []
    for v in speeds:
        P = car.m * car.g + float(car_downforce(v, 0.0, car))
        daf.append(dynamic_amplification(v, pb, P))
        t = np.linspace(0, 1.5 * pb.L / v, 4000)
        daf_ref.append(np.abs(fryba_midspan_deflection(P, v, pb, t, 6)).max() / pb.static_midspan_deflection(P))
    fig, ax = plt.subplots(figsize=(8, 4.5))
    ax.plot(speeds, daf, "o-", label="modal model, RK4 at 250 Hz")
    ax.plot(speeds, daf_ref, "k--", label="Frýba closed form (6 modes)")
    ax.set_xlabel("car speed, m/s")
    ax.set_ylabel("DAF = peak |w_mid| / (P L³/48EI)")
    ax.set_title(f"40 m span, f1 = {pb.omega(1) / 2 / np.pi:.2f} Hz, ζ = {pb.zeta:.0%}")
    ax.legend()
    fig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    path = out / "bridge_daf.png"
    fig.savefig(path, dpi=90)
    plt.close(fig)
    print(f"DAF at {speeds[-1]:.0f} m/s: {daf[-1]:.3f} (Frýba {daf_ref[-1]:.3f}); wrote {path}")
    return path


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out"))
    main(parser.parse_args().out)
