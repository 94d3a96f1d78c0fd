"""Generated C for the registry Functions, compiled at run time, cached, and called from numpy.

``generate(fn)`` writes C for any registry Function: the single call is CasADi's own generated code
(``casadi.CodeGenerator``); for an SX Function the source also has a structure-of-arrays batch
kernel, and for a step ``(x, u, p) -> x_next`` an N-step rollout with the loop in C (both printed
from the same Function's instruction list by ``codegen.c_emit``). ``compile_function(fn)`` builds
the shared library with the system C compiler (``cc``, or ``$CC``) at ``-Wall -Wextra -Werror``,
caches it (``mphub_sym.c_build``), and loads it with ctypes.

By default the arithmetic is bit-faithful IEEE (``-ffp-contract=off``, no fast math): the compiled
step, rollout and batch return the SX virtual machine's numbers. ``math="vector"`` lets the batch
call glibc's vector math (a few ulp per transcendental call); ``fast_math=True`` adds
``-ffast-math``. Both change results and are reported by ``mphub bench``.

Example::

    from codegen.c import Stepper
    st = Stepper()                                   # seed car, RK4 at 250 Hz
    x1 = st.step([0, 0, 0, 20, 0, 0], [0.05, 0.3, 0])
    X = st.rollout(x1, U)                            # U: (N, 3) -> X: (N, 6)
    Xb = st.batch(X0, U0)                            # SoA: X0 (6, n_cars), U0 (3, n_cars)
"""
from __future__ import annotations

import ctypes
import dataclasses
import math
import os

import casadi as ca
import numpy as np

from mphub_sym.c_build import (BuildOptions, CacheError, CodegenError, CompileError, CompilerNotFoundError,
                      cache_dir, compile_cached, load_library)
from mphub_sym.arguments import whole_number
from mphub_sym.simulate import MAX_SPEED_MPS, MAX_YAW_RATE_RADPS, check_car_state, check_car_states, checked_array
from .c_emit import MATH_MODES
from .c_source import CSource, generate_source

__all__ = ["generate", "compile_function", "CompiledFunction", "Stepper", "CSource", "BuildOptions",
           "CodegenError", "CompilerNotFoundError", "CompileError", "CacheError", "cache_dir", "MATH_MODES",
           "MAX_THREADS"]

MAX_THREADS = 1024
"""Most OpenMP threads of a batch (more than the cores of any machine this runs on only
oversubscribe them)."""
_VOIDP = ctypes.c_void_p
_SPEED2, _YAW = MAX_SPEED_MPS ** 2, MAX_YAW_RATE_RADPS
_F64 = np.dtype(np.float64)


def _prefer_sleeping_omp_threads() -> None:
    """Ask libgomp (before it starts) to let idle batch threads sleep instead of spinning.

    On a machine whose cores are shared, a spinning worker gets descheduled and the next batch
    waits a scheduler quantum for it at the barrier: measured here under load, the median of a
    1,000-car batch on 2 threads was 11 ms with spinning and 1.4 ms with sleeping threads (best
    cases equal). An ``OMP_WAIT_POLICY`` set by the user is left alone.
    """
    os.environ.setdefault("OMP_WAIT_POLICY", "passive")


def _registry_function(fn) -> ca.Function:
    if isinstance(fn, ca.Function):
        return fn
    if isinstance(fn, str):
        from mphub_sym import registry
        return registry.get(fn)
    raise TypeError(f"expected a casadi.Function or a registry name, got {type(fn).__name__}")


def generate(fn, math: str = "exact", prefix: str | None = None, car=None, car_label: str = "seed") -> CSource:
    """C source, header and example of a registry Function (a ``casadi.Function`` or its registry
    name, e.g. ``"car_step"``), the example set to ``car`` (default the seed car); see
    ``codegen.c_source.generate_source``."""
    return generate_source(_registry_function(fn), math=math, prefix=prefix, car=car, car_label=car_label)


def _real_array(value, what: str) -> np.ndarray:
    """``value`` as a numpy array of reals, or ``TypeError`` naming ``what`` and the dtype."""
    arr = np.asarray(value)
    if arr.dtype.kind not in "fiu" or arr.dtype.itemsize > 8:
        raise TypeError(f"{what} must hold real numbers (float64, or an integer or float type that converts to it), "
                        f"got dtype {arr.dtype}")
    return arr


def _checked(value, shape: tuple, what: str) -> np.ndarray:
    """``value`` as a C-contiguous float64 array of exactly ``shape`` (copied only if needed)."""
    arr = _real_array(value, what)
    if arr.shape != shape:
        raise ValueError(f"{what} must have shape {shape}, got {arr.shape}")
    return np.ascontiguousarray(arr, dtype=np.float64)


def _output(out, shape: tuple, what: str) -> np.ndarray:
    if out is None:
        return np.empty(shape)
    if not isinstance(out, np.ndarray) or out.dtype != np.float64 or out.shape != shape \
            or not out.flags.c_contiguous or not out.flags.writeable:
        raise ValueError(f"out for {what} must be a writeable C-contiguous float64 array of shape {shape}")
    return out


def _fill(buffer: np.ndarray, value, what: str) -> None:
    """Copy ``value`` into the preallocated vector ``buffer`` after checking shape and dtype (a fast
    path for numpy arrays, since this runs on every step)."""
    if type(value) is np.ndarray and value.dtype is _F64 and value.shape == buffer.shape:
        buffer[...] = value
        return
    arr = _real_array(value, what)
    if arr.shape != buffer.shape:
        raise ValueError(f"{what} must have shape {buffer.shape}, got {arr.shape}")
    buffer[...] = arr


class CompiledFunction:
    """A registry Function compiled to a shared library and loaded with ctypes.

    Parameters
    ----------
    fn : ``casadi.Function`` or registry name.
    math : batch math mode, ``"exact"`` (default) or ``"vector"`` (glibc libmvec).
    fast_math : compile with ``-ffast-math`` (changes results; off by default).
    threads : OpenMP threads of the batch kernel, 1 to :data:`MAX_THREADS` (``None``: OpenMP's
        default, all cores).
    cache : cache folder (default ``mphub_sym.c_build.cache_dir()``).
    options : override the ``BuildOptions`` entirely.

    Attributes
    ----------
    source : the ``CSource``. library_path : the cached ``.so``. built : whether this object
    compiled it (False when the cache had an intact copy). key : the build key.
    """

    def __init__(self, fn, math: str = "exact", fast_math: bool = False, threads: int | None = None,
                 cache=None, options: BuildOptions | None = None) -> None:
        self.threads = threads   # checked before any work
        self.function = _registry_function(fn)
        self.source = generate_source(self.function, math=math)
        self.options = options or self.source.build_options(fast_math=fast_math)
        try:
            self.library_path, self.key, self.built = compile_cached(self.source.source, self.source.prefix,
                                                                    self.options, cache)
        except CompileError as exc:
            if not (self.options.openmp and "omp" in str(exc).lower()):
                raise
            # a compiler without OpenMP (e.g. clang without libomp): the batch runs on one thread
            self.options = dataclasses.replace(self.options, openmp=False)
            self.library_path, self.key, self.built = compile_cached(self.source.source, self.source.prefix,
                                                                    self.options, cache)
        _prefer_sleeping_omp_threads()
        try:
            self._lib = load_library(self.library_path, self.source.prefix, self.key)
        except CodegenError:
            # a cached entry that passed the digest check but does not load: rebuild it once
            self.library_path, self.key, self.built = compile_cached(
                self.source.source, self.source.prefix, self.options, cache, force=True)
            self._lib = load_library(self.library_path, self.source.prefix, self.key)
        fn = self.function
        self._sizes_in = [fn.nnz_in(i) for i in range(fn.n_in())]
        self._sizes_out = [fn.nnz_out(i) for i in range(fn.n_out())]
        # plain Python copies of the Function's metadata (each casadi call costs microseconds)
        self.name, self.names_in, self.names_out = fn.name(), fn.name_in(), fn.name_out()
        self._what_in = [f"{self.name} input {n!r}" for n in self.names_in]
        self._call = self._symbol("call", fn.n_in() + fn.n_out())
        self._in = [np.zeros(n) for n in self._sizes_in]
        self._out = [np.zeros(n) for n in self._sizes_out]
        self._call_args = [_VOIDP(a.ctypes.data) for a in self._in + self._out]
        if self.source.has_batch:
            self._batch = self._symbol("batch", 1 + fn.n_in() + fn.n_out(), first=ctypes.c_int)
            self._set_threads = self._symbol("set_threads", 1, first=ctypes.c_int, rest=None)
        if self.source.has_rollout:
            self._rollout = self._symbol("rollout", 1 + fn.n_in() + 1, first=ctypes.c_int)

    @property
    def threads(self) -> int:
        """OpenMP threads of the batch kernel, 1 to :data:`MAX_THREADS` (0: OpenMP's default)."""
        return self._threads

    @threads.setter
    def threads(self, value) -> None:
        self._threads = 0 if value is None else whole_number(
            value, "threads (OpenMP threads of the batch)", 1, MAX_THREADS, why="or None for OpenMP's default")

    def _symbol(self, what: str, n_args: int, first=_VOIDP, rest=_VOIDP):
        f = getattr(self._lib, f"{self.source.prefix}_{what}")
        f.restype = ctypes.c_int
        f.argtypes = [first] + ([rest] * (n_args - 1) if rest is not None else [])
        return f


    def __call__(self, *args):
        """Evaluate once (the CasADi-generated single call). Each input is a vector of its number of
        entries (a matrix input flattened column-major); returns one flat array per output (a tuple
        when there are several)."""
        n_in = len(self.names_in)
        if len(args) != n_in:
            raise TypeError(f"{self.name} takes {n_in} inputs {self.names_in}, got {len(args)}")
        for i, a in enumerate(args):
            arr = _real_array(a, self._what_in[i])
            if arr.size != self._sizes_in[i] or arr.ndim > 2:
                raise ValueError(f"{self._what_in[i]} must have {self._sizes_in[i]} entries, got shape {arr.shape}")
            np.copyto(self._in[i], arr.reshape(-1, order="F"))
        if self._call(*self._call_args) != 0:
            raise CodegenError(f"{self.name} returned an error code")
        outs = tuple(o.copy() for o in self._out)
        return outs[0] if len(outs) == 1 else outs

    def batch(self, *args, out=None):
        """Evaluate ``n`` times at once, structure of arrays: input i of shape ``(size_i, n)``, or
        ``(size_i,)`` to use the same value for every evaluation. Returns one ``(size, n)`` array per
        output (a tuple when there are several); ``out`` (single-output Functions) receives it."""
        if not self.source.has_batch:
            raise ValueError(f"{self.name} has no batch kernel (it needs an SX Function with dense I/O)")
        n_in = len(self.names_in)
        if len(args) != n_in:
            raise TypeError(f"{self.name}.batch takes {n_in} inputs {self.names_in}, got {len(args)}")
        arrays = [_real_array(a, self._what_in[i]) for i, a in enumerate(args)]
        widths = {a.shape[1] for a in arrays if a.ndim == 2}
        if len(widths) != 1:
            raise ValueError(f"{self.name}.batch needs at least one (size, n) input and the same n for all; "
                             f"got shapes {[a.shape for a in arrays]}")
        n = widths.pop()
        ins = []
        for i, a in enumerate(arrays):
            size = self._sizes_in[i]
            if a.ndim == 1 and a.shape == (size,):
                a = np.broadcast_to(a[:, None], (size, n))
            if not (a.dtype is _F64 and a.shape == (size, n) and a.flags.c_contiguous):
                a = _checked(a, (size, n), self._what_in[i] + " (batch)")
            ins.append(a)
        if out is not None and len(self.names_out) != 1:
            raise ValueError("out is only for single-output Functions")
        if out is None:
            outs = [np.empty((m, n)) for m in self._sizes_out]
        else:
            outs = [out if (type(out) is np.ndarray and out.dtype is _F64 and out.shape == (self._sizes_out[0], n)
                            and out.flags.c_contiguous and out.flags.writeable)
                    else _output(out, (self._sizes_out[0], n), f"{self.name}.batch")]
        self._set_threads(self.threads)  # the setting is per library, shared by its loaders
        if self._batch(n, *[a.ctypes.data for a in ins + outs]) != 0:
            raise CodegenError(f"{self.name} batch returned an error code")
        return outs[0] if len(outs) == 1 else tuple(outs)


class Stepper:
    """Compiled stepping of a step Function ``(x, u, p) -> x_next`` (default: the registry's
    ``car_step()``, RK4 at 250 Hz) with its parameters bound.

    Parameters
    ----------
    fn : step Function or registry name (``car_step`` by default, ``bicycle_step`` works too).
    params : parameter vector (default ``seed_car().vector()``), changeable via ``params``.
    math, fast_math, threads, cache, options : see ``CompiledFunction``.

    Every method checks shapes and dtypes and raises ``ValueError``/``TypeError`` naming the
    argument, and before calling C refuses non-finite states and inputs and, for a car's step, a
    state no car is in (``mphub_sym.simulate.check_car_state``: a speed above 400 m/s, a yaw rate
    above 20 rad/s), as ``mphub_sym.rollout`` does. ``step`` reuses preallocated buffers (no numpy allocation besides the returned copy;
    pass ``out`` to avoid that too); ``rollout`` runs the whole loop in C; ``batch`` steps many cars,
    structure of arrays.

    A Stepper reuses its buffers and ctypes releases the GIL during the C call, so one Stepper
    must not be used from several Python threads at once: give each thread its own.
    """

    def __init__(self, fn=None, params=None, math: str = "exact", fast_math: bool = False,
                 threads: int | None = None, cache=None, options: BuildOptions | None = None) -> None:
        from mphub_sym import registry
        from mphub_sym.params import seed_car
        fn = registry.car_step() if fn is None else _registry_function(fn)
        self.compiled = CompiledFunction(fn, math=math, fast_math=fast_math, threads=threads, cache=cache,
                                         options=options)
        if not self.compiled.source.has_rollout or fn.n_in() != 3:
            raise ValueError(f"Stepper needs a step Function (x, u, p) -> x_next; {fn.name()} is "
                             f"{fn.name_in()} -> {fn.name_out()}")
        self.nx, self.nu, self.np = fn.nnz_in(0), fn.nnz_in(1), fn.nnz_in(2)
        self._x, self._u, self._p = self.compiled._in
        self._xn = self.compiled._out[0]
        self._args = self.compiled._call_args
        # one step = the emitted rollout kernel with n_steps = 1 (same bits as CasADi's call, faster)
        self._step_args = (1, *self._args)
        self._step = self.compiled._rollout
        self.params = seed_car().vector() if params is None else params
        from mphub_sym.params import CarParams
        # a car's state [X, Y, psi, vx, vy, r]: refused where no car is (mphub_sym.simulate.check_car_state)
        self._car_state = self.nx == 6 and self.np == CarParams.size() and fn.name_in(2) == "p"

    def _check_step_inputs(self) -> None:
        """The checks of ``mphub_sym.rollout`` on the filled ``x`` and ``u`` buffers, before the C
        call: everything finite and a car's state within ``check_car_state``'s speed and yaw-rate
        range (the fast test on plain floats first: this runs on every step)."""
        if self._car_state:
            X, Y, psi, vx, vy, r = self._x.tolist()
            if not (math.isfinite(X + Y + psi) and vx * vx + vy * vy <= _SPEED2 and -_YAW <= r <= _YAW):
                check_car_state(self._x, "x = [X, Y, psi, vx, vy, r]")
        elif not math.isfinite(sum(self._x.tolist())):
            checked_array(self._x, (self.nx,), "x")
        if not math.isfinite(sum(self._u.tolist())):
            checked_array(self._u, (self.nu,), "u")

    @property
    def params(self) -> np.ndarray:
        """The bound parameter vector (a copy)."""
        return self._p.copy()

    @params.setter
    def params(self, value) -> None:
        value = _checked(value, (self.np,), "params")
        self._check_params(value)
        np.copyto(self._p, value)
        self._tiled = None

    def _check_params(self, P) -> None:
        """Car parameter vectors go through the car's own field checks (a negative mass or a NaN
        is refused here, not turned into a trajectory of NaNs)."""
        from mphub_sym.params import CarParams
        if self.np == CarParams.size() and self.function.name_in(2) == "p":
            CarParams.check_vectors(P)

    @property
    def function(self) -> ca.Function:
        return self.compiled.function

    def step(self, x, u, out=None) -> np.ndarray:
        """One step: ``x`` (nx,), ``u`` (nu,) -> ``x_next`` (nx,)."""
        _fill(self._x, x, "x")
        _fill(self._u, u, "u")
        self._check_step_inputs()
        if self._step(*self._step_args) != 0:
            raise CodegenError(f"{self.compiled.name} returned an error code")
        if out is None:
            return self._xn.copy()
        if not (type(out) is np.ndarray and out.dtype is _F64 and out.shape == self._xn.shape):
            _output(out, (self.nx,), "step")
        out[...] = self._xn
        return out

    def rollout(self, x0, U, out=None) -> np.ndarray:
        """``N`` steps in C from ``x0`` (nx,) with inputs ``U`` (N, nu), row s held over step s;
        returns ``X`` (N, nx), row s the state after step s + 1."""
        x0 = _checked(x0, (self.nx,), "x0")
        U = _real_array(U, "U")
        if U.ndim != 2 or U.shape[1] != self.nu:
            raise ValueError(f"U must have shape (N, {self.nu}), got {U.shape}")
        U = np.ascontiguousarray(U, dtype=np.float64)
        if self._car_state:
            check_car_state(x0, "x0 = [X, Y, psi, vx, vy, r]")
        checked_array(x0, (self.nx,), "x0")
        checked_array(U, (None, self.nu), "U")
        n = U.shape[0]
        X = _output(out, (n, self.nx), "rollout")
        if self.compiled._rollout(n, _VOIDP(x0.ctypes.data), _VOIDP(U.ctypes.data), self._args[2],
                                  _VOIDP(X.ctypes.data)) != 0:
            raise CodegenError(f"{self.compiled.name} rollout returned an error code")
        return X

    def batch(self, X, U, P=None, out=None) -> np.ndarray:
        """One step of ``n`` cars, structure of arrays: ``X`` (nx, n), ``U`` (nu, n), ``P`` (np, n),
        (np,) for one parameter set, or ``None`` for the bound ``params``. Returns (nx, n)."""
        X = _real_array(X, "X")
        if X.ndim != 2 or X.shape[0] != self.nx:
            raise ValueError(f"X must have shape ({self.nx}, n) (structure of arrays), got {X.shape}")
        n = X.shape[1]
        X = _checked(X, (self.nx, n), "X")
        U = _checked(U, (self.nu, n), "U")
        if self._car_state:
            check_car_states(X, "X")
        checked_array(X, (self.nx, n), "X")
        checked_array(U, (self.nu, n), "U")
        if P is None:
            P = self._bound_params_for(n)
        else:
            P = _real_array(P, "P")
            if P.shape == (self.np,):
                P = np.broadcast_to(P[:, None], (self.np, n))
            P = _checked(P, (self.np, n), "P")
            self._check_params(P)
        return self.compiled.batch(X, U, P, out=out)

    def _bound_params_for(self, n: int) -> np.ndarray:
        """The bound parameters repeated for n cars (kept until n or the parameters change)."""
        cached = self._tiled
        if cached is None or cached.shape[1] != n:
            cached = self._tiled = np.ascontiguousarray(np.broadcast_to(self._p[:, None], (self.np, n)))
        return cached


def compile_function(fn, **options) -> CompiledFunction:
    """Compile (or fetch from the cache) and load a registry Function; see ``CompiledFunction``."""
    return CompiledFunction(fn, **options)
