"""The interval Functions compiled to C, cached on disk, and the allocator settings that keep
MUMPS fast.

CasADi generates C for one interval's value, Jacobian and Lagrangian-Hessian Functions
(:mod:`ocp.solver.assembly`); ``mphub_sym.c_build`` compiles it at strict warnings into a shared library in
the user cache folder (``$MPHUB_CACHE_DIR/ocp``), keyed by the SHA-256 of source, compiler and
flags, written atomically, rebuilt when corrupt. CasADi loads the three as ``external`` Functions,
which the NLP maps over the intervals. The track, step and car parameters are inputs, so one
library serves every grid, track and parameter set of the same model structure; it is a few
hundred kB of C and compiles in seconds.
"""
from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import os
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca

from mphub_sym.c_build import BuildOptions, CodegenError, cache_dir, compile_cached

from .assembly import IntervalFunctions

__all__ = ["library_folder", "compiled_interval_functions", "keep_freed_memory", "single_blas_thread", "BUILD"]

BUILD = BuildOptions(opt="-O2", march=None, openmp=False, extra=("-Wno-unused-parameter",))
"""Compiler options of the interval library: portable target, IEEE semantics, strict warnings
(except for the work-array parameters that CasADi's generated functions leave unused)."""


def library_folder() -> Path:
    """The folder of compiled interval libraries: ``ocp`` in the compile cache folder
    (:func:`mphub_sym.c_build.cache_dir`: ``$MPHUB_CACHE_DIR``, else ``$XDG_CACHE_HOME/mphub-sym``,
    else ``~/.cache/mphub-sym``)."""
    return cache_dir() / "ocp"


def interval_source(funs: IntervalFunctions) -> str:
    """C source of the interval Functions (CasADi's code generator)."""
    gen = ca.CodeGenerator("lap_interval.c", {"with_header": False})
    for f in funs.functions():
        gen.add(f)
    # the value's reverse derivative, found by the external as adj1_<name>: nlpsol builds (and
    # IPOPT's interface evaluates once, for the parameter multipliers) a gradient of its own
    gen.add(funs.value.reverse(1))
    with tempfile.TemporaryDirectory(prefix="mphub-ocp-") as tmp:
        cwd = os.getcwd()
        try:
            os.chdir(tmp)
            gen.generate()
        finally:
            os.chdir(cwd)
        return (Path(tmp) / "lap_interval.c").read_text()


def compiled_interval_functions(funs: IntervalFunctions, progress=None) -> IntervalFunctions:
    """``funs`` with its Functions replaced by compiled ones (compiled now unless cached)."""
    source = interval_source(funs)
    t0 = time.perf_counter()
    try:
        path, _, built = compile_cached(source, "lap_interval", BUILD, folder=library_folder())
    except CodegenError as exc:
        raise type(exc)(f"{exc}\n(or solve without compiling: compile=False, mphub lap --no-compile)") from None
    if built and progress is not None:
        progress({"stage": f"compiled the interval functions ({len(source) / 1e3:.0f} kB of C) "
                           f"in {time.perf_counter() - t0:.1f} s into {path.parent}"})
    return funs.replaced([ca.external(f.name(), str(path)) for f in funs.functions()])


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
