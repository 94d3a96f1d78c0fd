"""The checks of a numeric argument of the public API, written once: a real number in a range, a
whole number in a range. Each refuses before any work, with one line naming the argument, the value
it got and the admitted range.

* A value of the wrong kind (a string, ``None``, a bool, a CasADi symbol or matrix, an array, a
  float where a count is wanted) raises :class:`ArgumentKindError`: a ``TypeError``, and a
  ``ValueError`` too, so that a caller catching the ``ValueError`` of a bad value catches it.
* A number outside the range (NaN and the infinities included) raises ``ValueError``.
"""
from __future__ import annotations

import numpy as np

from .params import is_real_number

__all__ = ["ArgumentKindError", "real_number", "whole_number"]


class ArgumentKindError(TypeError, ValueError):
    """An argument that is not the kind of value asked for (the message names it and its type)."""


def _shown(value) -> str:
    """``value`` for a message: its repr, cut to one short line, with its type unless that is plain."""
    text = " ".join(repr(value).split())
    text = text if len(text) <= 60 else text[:57] + "..."
    plain = isinstance(value, (int, float, str, bool)) or value is None
    return text if plain else f"{type(value).__module__.split('.')[0]}.{type(value).__name__} {text}"


def _range_words(lo, hi, unit: str = "", lo_open: bool = False) -> str:
    """The admitted range as the messages say it: ``between 1 and 20``, ``in (0, 10] 1/s``,
    ``at least 1``, ``above 0 m/s``."""
    u = f" {unit}" if unit else ""
    if lo is not None and hi is not None:
        return f"in ({lo:g}, {hi:g}]{u}" if lo_open else f"between {lo:g}{u} and {hi:g}{u}"
    if lo is not None:
        return f"{'above' if lo_open else 'at least'} {lo:g}{u}"
    return f"at most {hi:g}{u}"


def real_number(value, what: str, lo: float | None = None, hi: float | None = None, *, lo_open: bool = False,
                unit: str = "", why: str = "") -> float:
    """``value`` as a float if it is a finite real number (a Python or NumPy integer or float, not
    a bool) in ``[lo, hi]`` (``(lo, hi]`` with ``lo_open``); else :class:`ArgumentKindError`
    (not a number) or ``ValueError`` (outside the range), naming ``what``. ``why`` follows the
    range in the message."""
    rng = _range_words(lo, hi, unit, lo_open)
    tail = f" ({why})" if why else ""
    if not is_real_number(value):
        raise ArgumentKindError(f"{what} must be a real number {rng}, got {_shown(value)}{tail}")
    x = float(value)
    below = lo is not None and (x <= lo if lo_open else x < lo)
    if not np.isfinite(x) or below or (hi is not None and x > hi):
        raise ValueError(f"{what} must be a finite number {rng}, got {x:g}{' ' + unit if unit else ''}{tail}")
    return x


def whole_number(value, what: str, lo: int, hi: int, why: str = "") -> int:
    """``value`` as an int if it is a whole number (a Python or NumPy integer, not a bool, not a
    float) in ``[lo, hi]``; else :class:`ArgumentKindError` or ``ValueError`` naming ``what``."""
    tail = f" ({why})" if why else ""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ArgumentKindError(f"{what} must be a whole number between {lo} and {hi}, got {_shown(value)}{tail}")
    n = int(value)
    if not lo <= n <= hi:
        raise ValueError(f"{what} must be a whole number between {lo} and {hi}, got {n}{tail}")
    return n
