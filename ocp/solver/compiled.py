"""The interval Functions compiled to C, cached on disk, and the allocator settings that keep
MUMPS fast.

CasADi generates C for one interval's value, Jacobian and Lagrangian-Hessian Functions
(:mod:`ocp.solver.assembly`); ``mphub_sym.c_build`` compiles it at strict warnings into shared libraries in
the user cache folder (``$MPHUB_CACHE_DIR/ocp``), keyed by the SHA-256 of source, compiler and
flags, written atomically, rebuilt when corrupt. CasADi loads them as ``external`` Functions,
which the NLP maps over the intervals. The track, step and car parameters are inputs, so the
libraries serve every grid, track and parameter set of the same model structure.

The C is split into two translation units of about the same compile time, the Lagrangian
Hessian (``lap_interval_hess``) and the rest (``lap_interval``), compiled at once (a first run
on two cores waits for the larger one only), at ``-O1``: the evaluations are a few per cent of
a solve, so ``-O2``'s longer compile does not pay back (docs/lap-time.md, "The lap in seconds").
"""
from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import os
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import casadi as ca

from mphub_sym.c_build import BuildOptions, CodegenError, cache_dir, compile_cached

from .assembly import IntervalFunctions

__all__ = ["library_folder", "compiled_interval_functions", "keep_freed_memory", "single_blas_thread", "BUILD"]

BUILD = BuildOptions(opt="-O1", march=None, openmp=False, extra=("-Wno-unused-parameter",))
"""Compiler options of the interval libraries: portable target, IEEE semantics, strict warnings
(except for the work-array parameters that CasADi's generated functions leave unused). ``-O1``
compiles in 0.6 of ``-O2``'s time; the solve is as fast (the evaluations are a few per cent of it)."""


def library_folder() -> Path:
    """The folder of compiled interval libraries: ``ocp`` in the compile cache folder
    (:func:`mphub_sym.c_build.cache_dir`: ``$MPHUB_CACHE_DIR``, else ``$XDG_CACHE_HOME/mphub-sym``,
    else ``~/.cache/mphub-sym``)."""
    return cache_dir() / "ocp"


def interval_sources(funs: IntervalFunctions) -> dict[str, str]:
    """C sources of the interval Functions (CasADi's code generator), by library name: the
    Lagrangian Hessian in ``lap_interval_hess``, the value, gradient and Jacobian in
    ``lap_interval``, so that the two compile in parallel."""
    # the value's reverse derivative, found by the external as adj1_<name>: nlpsol builds (and
    # IPOPT's interface evaluates once, for the parameter multipliers) a gradient of its own
    parts = {"lap_interval": [funs.value, funs.grad, funs.jac, funs.value.reverse(1)],
             "lap_interval_hess": [funs.hess]}
    return {name: _source(name, functions) for name, functions in parts.items()}


def _source(name: str, functions: list[ca.Function]) -> str:
    gen = ca.CodeGenerator(f"{name}.c", {"with_header": False})
    for f in functions:
        gen.add(f)
    with tempfile.TemporaryDirectory(prefix="mphub-ocp-") as tmp:
        cwd = os.getcwd()
        try:
            os.chdir(tmp)
            gen.generate()
        finally:
            os.chdir(cwd)
        return (Path(tmp) / f"{name}.c").read_text()


def compiled_interval_functions(funs: IntervalFunctions, progress=None) -> IntervalFunctions:
    """``funs`` with its Functions replaced by compiled ones (compiled now, in parallel, unless
    cached)."""
    sources = interval_sources(funs)
    t0 = time.perf_counter()
    try:
        with ThreadPoolExecutor(max_workers=len(sources)) as pool:
            builds = dict(zip(sources, pool.map(
                lambda item: compile_cached(item[1], item[0], BUILD, folder=library_folder()), sources.items())))
    except CodegenError as exc:
        raise type(exc)(f"{exc}\n(or solve without compiling: compile=False, mphub lap --no-compile)") from None
    if any(built for _, _, built in builds.values()) and progress is not None:
        size = sum(len(text) for text in sources.values())
        progress({"stage": f"compiled the interval functions ({size / 1e3:.0f} kB of C) "
                           f"in {time.perf_counter() - t0:.1f} s into {library_folder()}"})
    library = {f.name(): str(builds["lap_interval_hess" if f is funs.hess else "lap_interval"][0])
               for f in funs.functions()}
    return funs.replaced([ca.external(f.name(), library[f.name()]) for f in funs.functions()])


_M_TRIM_THRESHOLD, _M_TOP_PAD, _M_MMAP_THRESHOLD = -1, -2, -3


def keep_freed_memory() -> bool:
    """Tell glibc's allocator to keep freed memory instead of returning it to the system
    (``mallopt``: large trim and mmap thresholds, 512 MB top pad). MUMPS frees and reallocates
    its work arrays at every factorisation; with glibc's defaults that costs as much system time
    as the factorisation. Same effect as ``MALLOC_TRIM_THRESHOLD_``, ``MALLOC_MMAP_THRESHOLD_``
    and ``MALLOC_TOP_PAD_`` set before the process starts. Returns False where there is no glibc.
    """
    if not sys.platform.startswith("linux"):
        return False
    name = ctypes.util.find_library("c")
    if not name:
        return False
    try:
        libc = ctypes.CDLL(name)
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    ok = mallopt(_M_MMAP_THRESHOLD, 32 * 1024 * 1024)
    ok &= mallopt(_M_TRIM_THRESHOLD, 1024 * 1024 * 1024)
    ok &= mallopt(_M_TOP_PAD, 512 * 1024 * 1024)
    return bool(ok)


@contextlib.contextmanager
def single_blas_thread():
    """Run the block with CasADi's bundled OpenBLAS on one thread, then restore its setting.

    MUMPS calls that OpenBLAS; its worker thread spins on the second core without shortening the
    solve (default lap: 10.9 s wall either way, 21.1 s of CPU with two threads, 11.0 s with one),
    CPU that other work on a shared machine can use. Does nothing where the library is absent.
    """
    # the copy MUMPS links to: its soname, in CasADi's folder (the wheel holds other copies under
    # other names, which would load as separate libraries)
    path = os.path.join(os.path.dirname(ca.__file__), "libcasadi-tp-openblas.so.0")
    try:
        lib = ctypes.CDLL(path)
        get, set_ = lib.openblas_get_num_threads, lib.openblas_set_num_threads
    except (OSError, AttributeError):
        yield
        return
    get.restype = ctypes.c_int
    set_.argtypes = [ctypes.c_int]
    before = get()
    set_(1)
    try:
        yield
    finally:
        set_(before)
