"""Cross-engine comparisons in units in the last place (ulp): the one tolerance of the suite for
results of the same expressions computed by two engines (generated JavaScript in node or Chromium
against CasADi, generated C against CasADi's virtual machine, an FMU against the VM).

ECMAScript does not require ``Math.sin``, ``Math.atan``, ``Math.exp`` ... to be correctly rounded,
and another compiler or libm may round a transcendental call differently, so two engines may
differ by an ulp in a call and a few ulp in a step. The error is measured in ulp of each
component's *magnitude over the comparison* (``max |ref|`` along the trajectory), so that a state
passing through 0 (a yaw rate changing sign) is compared on its own scale, not on the ulp of a
value that happens to be 1e-20.

The bounds used by the tests (measured figures in docs/verification.md):

* ``STEP_ULP``: one evaluation from identical inputs (a step, a diagnostic output);
* ``ROLLOUT_ULP``: a closed-loop rollout of thousands of steps, each fed with the engine's own
  previous state, in which an ulp per step is carried and amplified by the dynamics.

``SLOPPY_MATH_JS`` makes a JavaScript engine round like a worse one (every transcendental
``Math`` result moved by one ulp, in a fixed pattern), so that these bounds are checked against an
engine that is *not* bit-identical even on a machine whose engine happens to be.
"""
from __future__ import annotations

import os

import numpy as np

__all__ = ["STEP_ULP", "DIAGNOSTIC_ULP", "ROLLOUT_ULP", "ulp_error", "assert_within_ulp", "bit_identical", "SLOPPY_MATH_JS"]

STEP_ULP = 64
"""Largest error of one evaluation, in ulp of each component's magnitude over the comparison (the
one actuator layer's step measured 28 ulp in node with every Math result one ulp off)."""
DIAGNOSTIC_ULP = 2 ** 12
"""Largest error of one evaluation of an ill-conditioned output (the friction-ellipse headroom
near the ellipse's edge, a residual that is a difference of nearly equal terms)."""
ROLLOUT_ULP = 2 ** 14
"""Largest error of a closed-loop rollout of up to 10,000 steps (2^14 ulp: 3.6e-12 relative)."""


def _scale(ref: np.ndarray, axis) -> np.ndarray:
    """The magnitude each entry of ``ref`` is compared on: max |ref| along ``axis`` (finite only)."""
    finite = np.where(np.isfinite(ref), np.abs(ref), 0.0)
    if axis is None:
        return np.full_like(ref, finite.max(initial=0.0))
    return np.broadcast_to(finite.max(axis=axis, keepdims=True, initial=0.0), ref.shape)


def ulp_error(got, ref, axis: int | None = 0) -> float:
    """The largest difference of ``got`` from ``ref``, in ulp of the reference's magnitude.

    Parameters
    ----------
    got, ref : array_like
        The engine's values and the reference's, of one shape (a trajectory: steps along ``axis``).
    axis : int or None
        The axis along which one component's magnitude is taken (the steps of a trajectory:
        ``max |ref|`` over them); ``None`` for one magnitude over every entry.

    Returns
    -------
    float
        ``max |got - ref| / ulp(max |ref|)``; 0 when bit-identical (signed zeros equal), ``inf``
        where one is NaN or infinite and the other is not, or they are infinities of opposite sign.
    """
    got, ref = np.asarray(got, dtype=float), np.asarray(ref, dtype=float)
    if got.shape != ref.shape:
        raise ValueError(f"shapes differ: {got.shape} and {ref.shape}")
    if got.size == 0:
        return 0.0
    same = (got == ref) | (np.isnan(got) & np.isnan(ref))
    finite = np.isfinite(got) & np.isfinite(ref)
    if not np.all(same | finite):
        return float("inf")
    ulp = np.spacing(_scale(ref, axis))
    with np.errstate(invalid="ignore"):
        err = np.where(same, 0.0, np.abs(got - ref) / ulp)
    return float(err.max())


def assert_within_ulp(got, ref, bound: float, what: str, axis: int | None = 0) -> float:
    """Assert ``ulp_error(got, ref, axis) <= bound``, naming ``what`` and the worst entry; returns
    the error in ulp."""
    err = ulp_error(got, ref, axis)
    if os.environ.get("MPHUB_PRINT_ULP"):
        print(f"ULP {what}: {err:.4g}")
    if not err <= bound:
        g, r = np.asarray(got, float), np.asarray(ref, float)
        diff = np.where(np.isnan(g) & np.isnan(r), 0.0, np.abs(g - r))
        i = np.unravel_index(int(np.nanargmax(np.where(np.isnan(diff), np.inf, diff))), g.shape)
        raise AssertionError(f"{what}: {err:.3g} ulp of the reference's magnitude > {bound} "
                             f"(worst at {tuple(int(k) for k in i)}: {g[i]!r} against {r[i]!r})")
    return err


def bit_identical(got, ref) -> bool:
    """Whether every entry has the reference's bits (NaNs count as equal, 0.0 and -0.0 do not)."""
    got, ref = np.asarray(got, dtype=float), np.asarray(ref, dtype=float)
    nan = np.isnan(got) & np.isnan(ref)
    return got.shape == ref.shape and bool(np.all(nan | (got.view(np.int64) == ref.view(np.int64))))


SLOPPY_MATH_JS = r"""
(() => {
  // Every transcendental Math function of this engine rounded one ulp off in a fixed pattern
  // (up, none, down, ...): an engine that is not correctly rounded, made on purpose.
  const f = new Float64Array(1), b = new BigInt64Array(f.buffer);
  let k = 0;
  const nudge = (y) => {
    const d = (k++ % 3) - 1;
    if (d === 0 || !Number.isFinite(y) || y === 0) return y;
    f[0] = y; b[0] += BigInt(d); return f[0];
  };
  for (const name of ['exp', 'log', 'sin', 'cos', 'tan', 'asin', 'acos', 'atan', 'sinh', 'cosh', 'tanh',
                      'asinh', 'acosh', 'atanh', 'log1p', 'expm1', 'atan2', 'pow', 'hypot']) {
    const exact = Math[name];
    Math[name] = (...a) => nudge(exact(...a));
  }
})();
"""
"""JavaScript to run before the generated code: Math rounded one ulp off (see the module doc)."""
