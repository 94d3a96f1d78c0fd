"""The rules every ``mphub`` command shares, each implemented once.

* **Validate at the boundary, before any work.** A bad input raises :class:`UsageError`; ``main``
  prints it as one line ``mphub CMD: <what is wrong, and where>`` and exits 2. Option values are
  parsed by the types below (``real``, ``integer``, ``port``), which refuse NaN, infinities,
  booleans and values outside the range that keeps a result meaningful; the output folder by
  :func:`output_folder` (``mphub_sym.atomic.check_result_folder``).
* **Results are written as a whole** (``mphub_sym.atomic``): into a staging folder, then
  published with a manifest of what was written; a new result replaces only the files of the
  previous one, every other file in the folder is kept; a run that did not converge goes to
  ``OUT/unconverged/``.
* **Exit codes**: :data:`EXIT_OK` 0 done, :data:`EXIT_NOT_CONVERGED` 1 not converged (result kept
  as unconverged), :data:`EXIT_BAD_INPUT` 2 bad input (nothing written, nothing removed),
  :data:`EXIT_INTERNAL` 3 an internal error (a bug: one line, ``--debug`` shows the traceback),
  :data:`EXIT_INTERRUPTED` 130 interrupted (Ctrl-C).
* **Ctrl-C** (:class:`Interrupts`): the first asks the running solve to stop at its next iteration
  (the command then writes what it has as unconverged); the second aborts at once, and the
  staging folders are removed as the exception unwinds, so no half-written file is left.
* **Progress** of a lap solve: :func:`lap_progress`, one printer for every command.
"""
from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
from pathlib import Path

import numpy as np   # loaded already by the mphub_sym package

from ..atomic import check_input_file

__all__ = ["UsageError", "Parser", "EXIT_OK", "EXIT_NOT_CONVERGED", "EXIT_BAD_INPUT", "EXIT_INTERNAL",
           "EXIT_INTERRUPTED", "real", "integer", "time_step", "port", "output_folder", "output_file", "input_file", "Interrupts",
           "lap_progress", "say", "warn"]

EXIT_OK = 0
EXIT_NOT_CONVERGED = 1
EXIT_BAD_INPUT = 2
EXIT_INTERNAL = 3
EXIT_INTERRUPTED = 130


class UsageError(Exception):
    """A bad input: the message is one line naming what is wrong and where (exit status 2)."""

    def __init__(self, message: str, prog: str | None = None) -> None:
        super().__init__(" ".join(str(message).split()) if "\n" not in str(message) else
                         str(message).splitlines()[0])
        self.prog = prog


class Parser(argparse.ArgumentParser):
    """``argparse`` that reports a bad option as a :class:`UsageError` (one line, exit 2) instead of
    printing the usage and exiting by itself."""

    def error(self, message: str):
        raise UsageError(f"{message} (see {self.prog} --help)", prog=self.prog)


def say(msg: str) -> None:
    """A progress or result line on standard output. If the reader has gone (``mphub ... | head``),
    the rest of the output is dropped and the work goes on."""
    try:
        print(msg, flush=True)
    except BrokenPipeError:
        quiet_stdout()


def quiet_stdout() -> None:
    """Send the rest of standard output to /dev/null (its reader closed the pipe)."""
    import os
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())


def warn(msg: str) -> None:
    """A note on standard error."""
    print(msg, file=sys.stderr, flush=True)


# ---------------------------------------------------------------- option types
def _number(text: str, what: str) -> float:
    if isinstance(text, bool):
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}")
    try:
        value = float(text)
    except (TypeError, ValueError):
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if np.isnan(value):
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}")
    return value


def real(what: str, lo: float | None = None, hi: float | None = None, *, lo_open: bool = False,
         unit: str = "", why: str = ""):
    """An ``argparse`` type: a finite real number in ``[lo, hi]`` (``(lo, hi]`` with ``lo_open``).

    ``what`` names the quantity (argparse puts the option's name before the message), ``unit``
    follows the numbers, ``why`` explains the range (e.g. what goes wrong outside it)."""
    u = f" {unit}" if unit else ""

    def parse(text: str) -> float:
        value = _number(text, what)
        if np.isinf(value):
            raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
        below = value <= lo if (lo is not None and lo_open) else (lo is not None and value < lo)
        if below or (hi is not None and value > hi):
            if lo is not None and hi is not None:
                rng = f"in ({lo:g}, {hi:g}]{u}" if lo_open else f"between {lo:g}{u} and {hi:g}{u}"
            elif lo is not None:
                rng = f"{'above' if lo_open else 'at least'} {lo:g}{u}"
            else:
                rng = f"at most {hi:g}{u}"
            raise argparse.ArgumentTypeError(f"must be {rng}, got {text}{u}" + (f": {why}" if why else ""))
        return value

    parse.__name__ = "number"
    return parse


def integer(what: str, lo: int | None = None, hi: int | None = None):
    """An ``argparse`` type: a whole number in ``[lo, hi]``."""

    def parse(text: str) -> int:
        try:
            value = int(text, 10)
        except (TypeError, ValueError):
            raise argparse.ArgumentTypeError(f"must be a whole number, got {text!r}") from None
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            rng = (f"between {lo} and {hi}" if lo is not None and hi is not None else
                   f"at least {lo}" if lo is not None else f"at most {hi}")
            raise argparse.ArgumentTypeError(f"must be {rng}, got {value}")
        return value

    parse.__name__ = "whole number"
    return parse


def time_step(option: str = "--dt"):
    """An ``argparse`` type: an integration step in s within ``registry.MIN_DT`` to
    ``registry.MAX_DT`` (1 us to 0.1 s), the range ``registry.check_dt`` admits; one for every
    command with a step (``mphub codegen``, ``mphub fmu``)."""
    from mphub_sym.registry import MAX_DT, MIN_DT
    return real(option, MIN_DT, MAX_DT, unit="s", why="the simulation's own step is 0.004 s, 250 Hz")


def port(text: str) -> int:
    """An ``argparse`` type: a TCP port, 0 (any free port) to 65535."""
    return integer("the port", 0, 65535)(text)


# ---------------------------------------------------------------- files and folders
def output_folder(path, option: str = "--out", kinds: tuple[str, ...] | None = None, names=None) -> Path:
    """The output folder as an absolute path, or :class:`UsageError` (see
    ``mphub_sym.atomic.check_result_folder``; ``kinds``: the kinds of results it may replace;
    ``names``: glob patterns of the names the command writes there, other files being kept)."""
    from mphub_sym.atomic import ResultFolderError, check_result_folder
    try:
        return check_result_folder(path, option, kinds, names)
    except ResultFolderError as exc:
        raise UsageError(str(exc)) from None


def output_file(text: str, option: str, suffix: str, replaceable, kind: str, *, why_suffix: str = "",
                example: str = "out", parents: bool = True) -> Path:
    """The output file as an absolute path, or :class:`UsageError`: an empty name, a name without
    ``suffix``, a folder, a dangling link, what is not a regular file (a device, a FIFO), an
    existing file that ``replaceable(path)`` does not recognise as one this command wrote (the
    user's, kept; ``kind`` says what it is not) or a place where no file can be created. Missing
    parent folders are fine when the writer creates them (``parents``), else refused.

    ``why_suffix`` explains the suffix (a parenthesis), ``example`` is the stem of the name
    suggested for a folder."""
    if not text.strip():
        raise UsageError(f"{option} is empty: name a {suffix} file")
    p = Path(text).expanduser()
    if p.is_symlink() and not p.exists():
        raise UsageError(f"{option} {text} is a symbolic link to nothing ({os.readlink(p)})")
    if p.is_dir():
        raise UsageError(f"{option} {text} is a folder; name a {suffix} file (e.g. {Path(text) / (example + suffix)})")
    if p.suffix.lower() != suffix:
        raise UsageError(f"{option} {text}: the file name must end in {suffix}" + (f" ({why_suffix})" if why_suffix else ""))
    if p.exists() and not p.is_file():
        raise UsageError(f"{option} {text} is not a regular file")
    p = p.resolve()
    if not parents and not p.parent.is_dir():
        raise UsageError(f"{option} {text}: the folder {p.parent} does not exist")
    if p.exists() and not replaceable(p):
        raise UsageError(f"{option} {text} exists and is not {kind}; it is kept: choose another name, or move it away")
    from mphub_sym.atomic import ResultFolderError, check_can_create
    try:   # the same check as a result folder's (a real file creation, not os.access)
        check_can_create(p, option, text)
    except ResultFolderError as exc:
        raise UsageError(str(exc)) from None
    return p


def input_file(path, option: str) -> Path:
    """An existing readable regular file, or :class:`UsageError` naming the option and the path."""
    text = str(path)
    p = check_input_file(text, option, UsageError)
    try:
        with open(p, "rb"):
            pass
    except OSError as exc:
        raise UsageError(f"{option} {text} cannot be read: {exc.strerror}") from None
    return p


# ---------------------------------------------------------------- Ctrl-C
class Interrupts:
    """Ctrl-C handling for a command (a context manager; call the object to ask whether a stop
    was requested, e.g. as ``solve_lap(..., should_stop=stop)``).

    The first SIGINT sets :attr:`requested` and prints how to abort; the second sets
    :attr:`aborted` and raises ``KeyboardInterrupt`` at once (``main`` turns it into exit status
    130). Native code may swallow that exception (CasADi turns a pending signal inside IPOPT into a
    failed solve), so a command calls :meth:`check` after such work, which raises it again.
    ``signals`` may add SIGTERM (what SLURM and docker send), handled the same way; :attr:`signum`
    is the first signal received and :attr:`exit_status` its status (130, or 143 for SIGTERM).
    Installed only in the main thread; elsewhere (a test calling ``main`` in a thread) it does
    nothing.
    """

    def __init__(self, command: str, what: str = "stopping at the next iteration and keeping the best iterate",
                 signals: tuple[int, ...] = (signal.SIGINT,)) -> None:
        self.command = command
        self.what = what
        self.signals = signals
        self.requested = False
        self.aborted = False
        self.signum: int | None = None
        self._previous: dict = {}

    def _handler(self, signum, frame) -> None:
        if self.requested:
            self.aborted = True
            raise KeyboardInterrupt
        self.requested = True
        self.signum = signum
        if signum == signal.SIGINT:
            warn(f"\nmphub {self.command}: interrupted: {self.what} (Ctrl-C again to abort at once)")
        else:
            name = signal.Signals(signum).name
            warn(f"\nmphub {self.command}: {name} received: {self.what} ({name} again to abort at once)")

    @property
    def exit_status(self) -> int:
        """130 (SIGINT) or 128 + the signal's number (143 for SIGTERM), as a shell reports it."""
        return EXIT_INTERRUPTED if self.signum in (None, signal.SIGINT) else 128 + self.signum

    def __call__(self) -> bool:
        return self.requested

    def check(self) -> None:
        """Raise ``KeyboardInterrupt`` if the work was aborted (a second Ctrl-C)."""
        if self.aborted:
            raise KeyboardInterrupt

    def __enter__(self) -> "Interrupts":
        if threading.current_thread() is threading.main_thread():
            self._previous = {s: signal.signal(s, self._handler) for s in self.signals}
        return self

    def __exit__(self, *exc) -> None:
        for s, previous in self._previous.items():
            signal.signal(s, previous)
        self._previous = {}


# ---------------------------------------------------------------- progress
def lap_progress(quiet: bool = False, every: int = 1, indent: str = "  "):
    """The progress printer of a lap solve (``solve_lap(progress=...)``): stage messages always,
    and (unless ``quiet``) every ``every``-th IPOPT iteration with the objective (the lap time
    plus the small control regularisation, what IPOPT minimises), the lap time of the iterate, the
    largest constraint violation and the time since the solve started."""
    def progress(d: dict) -> None:
        if "stage" in d:
            say(f"{indent}{d['stage']}")
            return
        if quiet or d["iteration"] % every:
            return
        lap = d.get("lap_time_s")
        lap_text = f"lap {lap:9.3f} s" if lap is not None else "lap         -  "
        say(f"{indent}iter {d['iteration']:4d}  objective {d['objective']:10.4f}  {lap_text}  "
            f"violation {d['inf']:8.2e}  {d['elapsed_s']:6.1f} s")
    return progress
