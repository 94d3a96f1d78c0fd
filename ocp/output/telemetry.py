"""Time-based telemetry of a racing line: ``telemetry.csv`` and ``telemetry.mf4`` (ASAM MDF 4).

Data tools (MoTeC i2, ATLAS, CANape, asammdf) read channels over time at a uniform rate, where the
racing line has them over distance at the collocation nodes. :func:`time_channels` puts every
channel of :meth:`~ocp.formats.racing_line.RacingLine.channels` on the times ``k / rate`` over the closed
lap (``0 <= t < T``, the lap's end not repeated): linear between nodes, the last node joined to the
first; the controls (:data:`~ocp.formats.racing_line.HELD_FIELDS`) held from their node to the next; arc
length and heading continued across the finish line (``s_m`` reaches the track's length,
``psi_rad`` keeps its turn). Both files carry the same channels, named and with units as in
``racing_line.csv`` (:func:`~ocp.formats.racing_line.column_unit`). A data module: no solver, no CasADi.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from mphub_sym.atomic import atomic_write_text
from mphub_sym.params import is_real_number

from ..formats.racing_line import HELD_FIELDS, RacingLine, column_unit

__all__ = ["time_channels", "check_telemetry_inputs", "check_telemetry_targets", "TELEMETRY_FILES", "write_telemetry_csv", "write_telemetry_mf4", "write_telemetry", "DEFAULT_RATE_HZ",
           "RATE_RANGE_HZ"]

DEFAULT_RATE_HZ = 100.0
"""Sample rate of ``mphub lap --rate`` without a value (Hz): a logger's usual rate for chassis channels."""
RATE_RANGE_HZ = (1.0, 10_000.0)
"""Admitted sample rates (Hz): below 1 Hz a corner is one sample; above 10 kHz the files only grow
(the racing line has a node every few metres, some 20 to 100 a second)."""


def _closing_value(name: str, values: np.ndarray, length_m: float) -> float:
    """The channel's value at the lap's end (the first node again, one lap on)."""
    if name == "s_m":
        return float(length_m)
    if name == "psi_rad":
        turns = np.round((values[-1] - values[0]) / (2 * np.pi))
        return float(values[0] + 2 * np.pi * turns)
    return float(values[0])


def check_telemetry_inputs(line, rate_hz, length_m) -> None:
    """Refuse, naming it, what :func:`time_channels` cannot sample: ``line`` not a ``RacingLine``
    (``TypeError``), a rate that is not a number > 0 and at most :data:`RATE_RANGE_HZ`'s 10 kHz (the
    command line also keeps it above 1 Hz; a negative rate gave no samples at all, NaN NumPy's
    "cannot convert float NaN to integer"), a track length that is
    not a finite number > 0 (``ValueError``)."""
    if not isinstance(line, RacingLine):
        raise TypeError(f"telemetry is sampled from a RacingLine (a lap's racing_line), got {type(line).__name__}")
    hi = RATE_RANGE_HZ[1]
    if not (is_real_number(rate_hz) and 0 < rate_hz <= hi):
        raise ValueError(f"the telemetry rate must be a number of Hz > 0 and at most {hi:g}, got {rate_hz!r}")
    if not (is_real_number(length_m) and np.isfinite(length_m) and length_m > 0):
        raise ValueError(f"the track length must be a finite number of m > 0, got {length_m!r}")


def time_channels(line: RacingLine, rate_hz: float, length_m: float) -> dict[str, np.ndarray]:
    """Every channel of ``line`` at the times ``t_s = k / rate_hz`` over the lap (first key
    ``t_s``; the line's own ``t_s`` is that time). ``length_m`` is the track's length (the arc
    length where the lap closes). The inputs are checked first (:func:`check_telemetry_inputs`)."""
    check_telemetry_inputs(line, rate_hz, length_m)
    T = float(line.lap_time_s)
    t = np.arange(int(np.ceil(T * rate_hz))) / rate_hz
    t = t[t < T]
    nodes = np.append(line.t_s, T)
    held = np.searchsorted(line.t_s, t, side="right") - 1
    out = {"t_s": t}
    for name, values in line.channels().items():
        if name == "t_s":
            continue
        values = np.asarray(values, dtype=float)
        if name in HELD_FIELDS:
            out[name] = values[held]
        else:
            out[name] = np.interp(t, nodes, np.append(values, _closing_value(name, values, length_m)))
    return out


def write_telemetry_csv(channels: dict[str, np.ndarray], path) -> Path:
    """``channels`` as a CSV with a plain header line (names with their units' suffixes), as a
    whole; each number the shortest text that reads back as the same float64, so the CSV and
    the MDF file hold identical values."""
    names = list(channels)
    table = np.column_stack([np.asarray(channels[n], dtype=float) for n in names])
    body = "\n".join(",".join(map(repr, row)) for row in table.tolist())
    return atomic_write_text(path, ",".join(names) + "\n" + body + "\n")


def write_telemetry_mf4(channels: dict[str, np.ndarray], path, comment: str = "") -> Path:
    """``channels`` as an ASAM MDF 4 file (asammdf): one group over the master time ``t_s`` (s),
    every other channel a float64 signal with its unit."""
    from asammdf import MDF, Signal
    t = channels["t_s"]
    signals = [Signal(samples=np.asarray(v, dtype=float), timestamps=t, name=n, unit=column_unit(n))
               for n, v in channels.items() if n != "t_s"]
    mdf = MDF(version="4.10")
    mdf.header.author = MDF_AUTHOR   # marks the file as this project's (check_telemetry_targets)
    mdf.append(signals, comment=comment)
    path = Path(path)
    mdf.save(path, overwrite=True)
    mdf.close()
    return path


TELEMETRY_FILES = ("telemetry.csv", "telemetry.mf4")
MDF_AUTHOR = "mphub-sym"
"""The author in the header of every ``telemetry.mf4`` this project writes."""


def _ours(path: Path) -> bool:
    """Whether an existing ``telemetry.csv`` / ``.mf4`` is one this project wrote (a CSV whose
    header starts with ``t_s,``; an MDF file whose header names :data:`MDF_AUTHOR`)."""
    try:
        with open(path, "rb") as f:
            head = f.read(4096)
    except OSError:
        return False
    if path.suffix == ".csv":
        return head.startswith(b"t_s,")
    return head.startswith(b"MDF     ") and MDF_AUTHOR.encode() in head


def check_telemetry_targets(folder) -> Path:
    """``folder`` for :func:`write_telemetry`: an existing folder (``NotADirectoryError``) where a
    ``telemetry.csv`` or ``telemetry.mf4`` already there is a regular file this project wrote
    (``FileExistsError`` naming a user's file, which is kept)."""
    out = Path(folder)
    if not out.is_dir():
        raise NotADirectoryError(f"the telemetry's folder {str(out)!r} is not an existing folder")
    for name in TELEMETRY_FILES:
        p = out / name
        if os.path.lexists(p) and not (p.is_file() and not p.is_symlink() and _ours(p)):
            raise FileExistsError(f"{p} is not a telemetry file this project wrote: it is kept; write the "
                                  f"telemetry into another folder")
    return out


def write_telemetry(line: RacingLine, rate_hz: float, length_m: float, folder, comment: str = "") -> dict[str, Path]:
    """Write ``telemetry.csv`` and ``telemetry.mf4`` of ``line`` at ``rate_hz`` into ``folder``,
    checked before any work (:func:`check_telemetry_targets`: an existing folder, a file of those
    names there one this project wrote)."""
    out = check_telemetry_targets(folder)
    ch = time_channels(line, rate_hz, length_m)   # checks the line, the rate and the length first
    return {"telemetry.csv": write_telemetry_csv(ch, out / "telemetry.csv"),
            "telemetry.mf4": write_telemetry_mf4(ch, out / "telemetry.mf4", comment)}
