"""Plots of a handling analysis (matplotlib, Agg): the handling diagram, the root locus, the
linear figures against speed and the step-steer response, each with units."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..plotting import pyplot
from .diagram import deg_per_g, share_text

__all__ = ["plot_all", "plot_handling_diagram", "plot_root_locus", "plot_linear_vs_speed", "plot_step_steer"]


def plot_handling_diagram(diagrams, ax, g: float) -> None:
    """delta - L/R (deg) against ay (m/s^2), one curve per front share of load transfer, each with
    its understeer gradient K (deg/g, ``g`` in m/s^2) drawn as the tangent where it is stated."""
    for d in diagrams:
        K = deg_per_g(d.understeer_gradient, g)
        line, = ax.plot(d.ay, np.degrees(d.understeer_angle), marker=".", ms=3,
                        label=f"tllt_f = {share_text(d.tllt_f)} (K = {K:.3g} deg/g at {d.understeer_gradient_ay:.3g} m/s²)")
        ay_k = d.understeer_gradient_ay
        y_k = float(np.interp(ay_k, d.ay, np.degrees(d.understeer_angle)))
        span = 0.15 * d.limit.ay_max
        ax.plot([ay_k - span, ay_k + span], [y_k - K * span / g, y_k + K * span / g], color=line.get_color(),
                ls="--", lw=0.8)
        ax.plot([ay_k], [y_k], marker="o", mfc="none", color=line.get_color())
    ax.axhline(0, color="0.5", lw=0.6)
    ax.set_xlabel("lateral acceleration ay = V²/R (m/s²)")
    ax.set_ylabel("steer minus Ackermann δ − L/R (deg)")
    if diagrams:
        ax.set_title(f"constant-radius handling diagram (ISO 4138), R = {diagrams[0].radius:g} m, {diagrams[0].model}; "
                     "dashed: the slope K")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)


def plot_root_locus(sweep, ax) -> None:
    """The poles of the linear car (eigenvalues of A, 1/s) in the complex plane as the speed
    varies: one line per pole from the lowest to the highest speed, points coloured by speed
    (m/s), both axes drawn (the imaginary axis kept open when every pole is real)."""
    speeds = sweep.speeds
    eig = sweep.poles()
    sc = None
    for j in range(eig.shape[1]):
        ax.plot(eig[:, j].real, eig[:, j].imag, color="0.6", lw=0.7, zorder=1)
        sc = ax.scatter(eig[:, j].real, eig[:, j].imag, c=speeds, s=12, cmap="viridis", zorder=2)
    ax.scatter(eig[0].real, eig[0].imag, marker="o", s=60, facecolors="none", edgecolors="k", zorder=3,
               label=f"{speeds[0]:g} m/s")
    ax.scatter(eig[-1].real, eig[-1].imag, marker="s", s=60, facecolors="none", edgecolors="k", zorder=3,
               label=f"{speeds[-1]:g} m/s")
    ax.figure.colorbar(sc, ax=ax, label="speed (m/s)")
    ax.axvline(0, color="0.3", lw=0.8)
    ax.axhline(0, color="0.3", lw=0.8)
    re_span = float(np.ptp(np.append(eig.real.ravel(), 0.0))) or 1.0
    im_max = float(np.max(np.abs(eig.imag)))
    half = max(1.1 * im_max, 0.25 * re_span)
    ax.set_ylim(-half, half)
    ax.set_xlabel("real part σ (1/s)")
    ax.set_ylabel("imaginary part ω (rad/s)")
    title = f"root locus at straight running, {speeds[0]:g}-{speeds[-1]:g} m/s"
    if sweep.critical_speed is not None:
        title += f"; critical speed {sweep.critical_speed:.4g} m/s"
    if im_max == 0.0:
        title += "\nevery pole real at every speed (overdamped)"
    ax.set_title(title)
    ax.legend(fontsize=8, loc="upper left")
    ax.grid(alpha=0.3)


def plot_linear_vs_speed(sweep, axes) -> None:
    """Natural frequency (rad/s and Hz, where the yaw mode is underdamped), damping (-),
    yaw-rate gain (1/s), side-slip gain (-) against speed."""
    tab = sweep.table()
    V = tab[:, 0]
    cols = sweep.COLUMNS
    for ax, name, label in zip(axes.ravel(),
                               ("natural_frequency_rad_s", "damping", "yaw_rate_gain_1_s", "sideslip_gain"),
                               ("natural frequency ωn (rad/s)", "damping ratio ζ (-)",
                                "yaw-rate gain r/δ (1/s)", "side-slip gain β/δ (-)")):
        y = tab[:, cols.index(name)]
        ax.plot(V, y)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        for v, ls in ((sweep.characteristic_speed, "--"), (sweep.critical_speed, ":")):
            if v is not None:
                ax.axvline(v, color="0.4", ls=ls, lw=0.8)
        if name == "natural_frequency_rad_s" and np.isfinite(y).any():
            two_pi = 2 * math.pi
            ax.secondary_yaxis("right", functions=(lambda w: w / two_pi, lambda f: f * two_pi)).set_ylabel(
                "ωn / 2π (Hz)")
        elif name == "natural_frequency_rad_s":
            ax.set_yticks([])
            ax.text(0.5, 0.5, "overdamped at every speed:\nno natural frequency", transform=ax.transAxes,
                    ha="center", va="center", fontsize=9)
    for ax in axes[-1]:
        ax.set_xlabel("speed (m/s)")


def plot_step_steer(step, axes, window: float | None = None) -> None:
    """Steer (deg) and yaw rate (rad/s) against the time from the 50 % steer instant (s, ISO
    7401's origin, where the response times are measured from): the 90 % level, the response
    time and the peak marked at the times they report."""
    tau = step.t - step.t50
    t_end = window or min(step.duration, max(3.0, 4 * (step.peak_response_time or step.response_time or 1.0)))
    k = tau <= t_end
    axes[0].plot(tau[k], np.degrees(step.delta[k]), drawstyle="steps-post")
    axes[0].set_ylabel("road-wheel steer δ (deg)")
    axes[1].plot(tau[k], step.r[k], label="yaw rate (rollout)")
    axes[1].axhline(step.yaw_rate_ss, color="0.4", ls="--", lw=0.8, label="steady state (trim)")
    axes[1].axhline(0.9 * step.yaw_rate_ss, color="0.6", ls=":", lw=0.8, label="90 %")
    for ax in axes:
        ax.axvline(0.0, color="0.5", lw=0.6)
    if step.response_time is not None:
        axes[1].axvline(step.response_time, color="C1", lw=0.8, label=f"response time {step.response_time:.3g} s")
        axes[1].plot([step.response_time], [0.9 * step.yaw_rate_ss], marker="o", color="C1")
    if step.peak_response_time is not None:
        r_peak = (1 + step.overshoot) * step.yaw_rate_ss
        axes[1].plot([step.peak_response_time], [r_peak], marker="v", color="C3", ls="none",
                     label=f"peak {step.peak_response_time:.3g} s, overshoot {100 * step.overshoot:.3g} %")
    axes[1].set_ylabel("yaw rate r (rad/s)")
    axes[1].set_xlabel("time from the 50 % steer instant (s)")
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
    plot_handling_diagram(report.diagrams, ax, report.car.g)
    save(fig, "handling_diagram.png")
    fig, ax = plt.subplots(figsize=(8, 6))
    plot_root_locus(report.sweep, ax)
    save(fig, "root_locus.png")
    fig, axes = plt.subplots(2, 2, figsize=(10, 7), sharex=True, layout="constrained")
    plot_linear_vs_speed(report.sweep, axes)
    save(fig, "linear_vs_speed.png")
    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    plot_step_steer(report.step, axes)
    save(fig, "step_steer.png")
    return paths
