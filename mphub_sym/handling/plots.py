"""Plots of a handling analysis (matplotlib, Agg): the handling diagram, the root locus, the
linear figures against speed and the step-steer response, each with units."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..plotting import pyplot

__all__ = ["plot_all", "plot_handling_diagram", "plot_root_locus", "plot_linear_vs_speed", "plot_step_steer"]


def plot_handling_diagram(diagrams, ax) -> None:
    """delta - L/R (deg) against ay (m/s^2), one curve per front share of load transfer."""
    for d in diagrams:
        ax.plot(d.ay, np.degrees(d.understeer_angle), marker=".", ms=3,
                label=f"tllt_f = {d.tllt_f:g} (K = {math.degrees(d.understeer_gradient):.3g} deg/(m/s²))")
    ax.axhline(0, color="0.5", lw=0.6)
    ax.set_xlabel("lateral acceleration ay = V²/R (m/s²)")
    ax.set_ylabel("steer minus Ackermann δ − L/R (deg)")
    if diagrams:
        ax.set_title(f"constant-radius handling diagram (ISO 4138), R = {diagrams[0].radius:g} m, {diagrams[0].model}")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)


def plot_root_locus(sweep, ax) -> None:
    """Eigenvalues of A (1/s) in the complex plane, coloured by speed (m/s)."""
    speeds = sweep.speeds
    eig = np.array([f.eigenvalues for f in sweep.figures])
    sc = None
    for j in range(eig.shape[1]):
        sc = ax.scatter(eig[:, j].real, eig[:, j].imag, c=speeds, s=10, cmap="viridis")
    ax.figure.colorbar(sc, ax=ax, label="speed (m/s)")
    ax.axvline(0, color="0.5", lw=0.6)
    ax.axhline(0, color="0.5", lw=0.6)
    ax.set_xlabel("real part (1/s)")
    ax.set_ylabel("imaginary part (rad/s)")
    title = f"root locus at straight running, {speeds[0]:g}-{speeds[-1]:g} m/s"
    if sweep.critical_speed is not None:
        title += f"; critical speed {sweep.critical_speed:.4g} m/s"
    ax.set_title(title)
    ax.grid(alpha=0.3)


def plot_linear_vs_speed(sweep, axes) -> None:
    """Natural frequency (rad/s), damping (-), yaw-rate gain (1/s), side-slip gain (-) vs speed."""
    tab = sweep.table()
    V = tab[:, 0]
    cols = sweep.COLUMNS
    for ax, name, label in zip(axes.ravel(),
                               ("natural_frequency_rad_s", "damping", "yaw_rate_gain_1_s", "sideslip_gain"),
                               ("yaw natural frequency ωn (rad/s)", "damping ratio ζ (-)",
                                "yaw-rate gain r/δ (1/s)", "side-slip gain β/δ (-)")):
        ax.plot(V, tab[:, cols.index(name)])
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        for v, ls in ((sweep.characteristic_speed, "--"), (sweep.critical_speed, ":")):
            if v is not None:
                ax.axvline(v, color="0.4", ls=ls, lw=0.8)
    for ax in axes[-1]:
        ax.set_xlabel("speed (m/s)")


def plot_step_steer(step, axes, window: float | None = None) -> None:
    """Steer (deg) and yaw rate (rad/s) against time (s), the 90 % level and the peak marked."""
    t_end = window or min(step.duration, max(3.0, 4 * (step.peak_response_time or step.response_time or 1.0)))
    k = step.t <= t_end
    axes[0].plot(step.t[k], np.degrees(step.delta[k]), drawstyle="steps-post")
    axes[0].set_ylabel("road-wheel steer δ (deg)")
    axes[1].plot(step.t[k], step.r[k], label="yaw rate (rollout)")
    axes[1].axhline(step.yaw_rate_ss, color="0.4", ls="--", lw=0.8, label="steady state (trim)")
    axes[1].axhline(0.9 * step.yaw_rate_ss, color="0.6", ls=":", lw=0.8, label="90 %")
    if step.response_time is not None:
        axes[1].axvline(step.t50 + step.response_time, color="C1", lw=0.8,
                        label=f"response time {step.response_time:.3g} s")
    axes[1].set_ylabel("yaw rate r (rad/s)")
    axes[1].set_xlabel("time from the start of the steer ramp (s)")
    axes[1].legend(fontsize=8, loc="lower right")
    axes[0].set_title(f"step steer (ISO 7401) at {step.speed:g} m/s to ay = {step.target.ay:.3g} m/s², "
                      f"{step.engine}")
    for ax in axes:
        ax.grid(alpha=0.3)


def plot_all(report, out_dir) -> list[Path]:
    """Write ``handling_diagram.png``, ``root_locus.png``, ``linear_vs_speed.png`` and
    ``step_steer.png`` into ``out_dir``; returns the paths."""
    plt = pyplot()
    out = Path(out_dir)
    paths = []

    def save(fig, name):
        path = out / name
        fig.savefig(path, dpi=110, bbox_inches="tight")
        plt.close(fig)
        paths.append(path)

    fig, ax = plt.subplots(figsize=(8, 5.5))
    plot_handling_diagram(report.diagrams, ax)
    save(fig, "handling_diagram.png")
    fig, ax = plt.subplots(figsize=(8, 6))
    plot_root_locus(report.sweep, ax)
    save(fig, "root_locus.png")
    fig, axes = plt.subplots(2, 2, figsize=(10, 7), sharex=True)
    plot_linear_vs_speed(report.sweep, axes)
    save(fig, "linear_vs_speed.png")
    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    plot_step_steer(report.step, axes)
    save(fig, "step_steer.png")
    return paths
