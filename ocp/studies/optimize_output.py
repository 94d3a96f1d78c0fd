"""The files of a setup optimum (``mphub optimize``), written as one set.

``optimize.json`` (schema ``mphub.optimize/1``), ``car.toml`` (the optimum car, a car file for
``--car``), ``laps/TRACK/`` (each track's optimum racing line as ``mphub lap`` writes it:
``racing_line.csv``, ``racing_line.json``, ``summary.json``) and ``optimize_gain.png`` (the gain
per track and, per track, the time gained over the lap's distance). A converged optimum replaces
the folder's previous one; one that did not converge (or was interrupted) goes to
``unconverged/`` beside it, and a re-run starts from it (:func:`resume_point`).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from mphub_sym.atomic import StagingFolder, atomic_write_text
from mphub_sym.params import car_file_text

from ..output.lap_files import UNCONVERGED, result_target, write_lap_files
from .optimize import SCHEMA, SetupOptimum

__all__ = ["OPTIMIZE_FILES", "write_optimum", "resume_point", "plot_gain"]

OPTIMIZE_FILES = ("optimize.json", "car.toml", "optimize_gain.png", "laps/", UNCONVERGED + "/")
"""Every name :func:`write_optimum` may write in its folder."""


def write_optimum(opt: SetupOptimum, out_dir, base: str, plots: bool = True) -> Path:
    """Write the optimum's files as one set into ``out_dir`` (or ``out_dir/unconverged`` when it
    did not converge); ``base`` is the named car the car file starts from. Returns the folder."""
    target = result_target(out_dir, opt.converged)
    with StagingFolder(target, kind=SCHEMA, names=OPTIMIZE_FILES) as staging:
        folder = staging.path
        atomic_write_text(folder / "optimize.json", json.dumps(opt.as_json(), indent=2))
        values = ", ".join(f"{n} = {v['optimum']:.6g}" for n, v in opt.free.items())
        header = [f"# mphub optimize: the optimum car ({values})",
                  f"# on {', '.join(t['track'] for t in opt.tracks)}; "
                  + (f"objective {opt.objective_s:.3f} s" if opt.converged else "NOT CONVERGED: the best point found")]
        atomic_write_text(folder / "car.toml", car_file_text(opt.car, base, header))
        for lap in opt.laps:
            lap_dir = folder / "laps" / lap.track.name
            lap_dir.mkdir(parents=True, exist_ok=True)
            write_lap_files(lap, lap_dir, plots=False)
        if plots:
            plot_gain(opt, folder / "optimize_gain.png")
        staging.commit()
    return target


def resume_point(out_dir, names) -> dict | None:
    """The point to continue from: the free parameters' values in ``optimize.json`` of
    ``out_dir/unconverged`` (an interrupted run) or else of ``out_dir``, when it frees the same
    names; None otherwise."""
    for folder in (Path(out_dir) / UNCONVERGED, Path(out_dir)):
        path = folder / "optimize.json"
        if not path.is_file():
            continue
        try:
            doc = json.loads(path.read_text())
            free = doc["free"]
            if doc.get("schema") == SCHEMA and sorted(free) == sorted(names):
                return {n: float(free[n]["optimum"]) for n in names}
        except (ValueError, KeyError, TypeError):
            continue
    return None


def plot_gain(opt: SetupOptimum, path) -> Path:
    """The gain per track (start lap minus optimum lap, bars) and, per track, the time gained over
    the lap's distance (the start line's time minus the optimum line's at each node: where on
    the lap the setup pays)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from io import BytesIO

    from mphub_sym.atomic import atomic_write_bytes
    fig, (bars, along) = plt.subplots(2, 1, figsize=(9, 7))
    names = [t["track"] for t in opt.tracks]
    gain = [t["lap_time_s_start"] - t["lap_time_s_optimum"] if t["lap_time_s_optimum"] is not None else 0.0
            for t in opt.tracks]
    bars.bar(names, gain, color="tab:green")
    bars.set_ylabel("gain per lap (s)")
    bars.set_title("mphub optimize: " + ", ".join(f"{n} {v['start']:.3g} -> {v['optimum']:.3g}"
                                                  for n, v in opt.free.items()), fontsize=10)
    for a, b in zip(opt.start_laps, opt.laps):
        la, lb = a.racing_line, b.racing_line
        t_b = np.interp(la.s_m, lb.s_m, lb.t_s)
        along.plot(la.s_m / la.s_m[-1], la.t_s - t_b, label=a.track.name)
    along.set_xlabel("distance (share of the lap)")
    along.set_ylabel("time gained so far (s)")
    along.legend(fontsize=8)
    fig.tight_layout()
    buf = BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())
