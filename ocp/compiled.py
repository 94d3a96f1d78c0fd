"""Compiled NLP functions, cached on disk, and the allocator settings that keep MUMPS fast.

CasADi generates C for the NLP's functions (objective, constraints, their Jacobian and the
Lagrangian's Hessian: ``generate_dependencies``); the system C compiler builds a shared library
named by the SHA-256 of the source and flags in a user cache folder, and IPOPT loads it
(``nlpsol(name, "ipopt", "lib.so")``). The track data, step and car parameters are NLP parameters,
so the library is reused by every later solve on a grid with the same number of intervals.
Two processes compiling at once each write a private temporary file and rename it atomically.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca

__all__ = ["cache_dir", "nlp_solver", "keep_freed_memory", "CFLAGS"]

CFLAGS = ("-O1", "-fPIC", "-shared", "-fno-semantic-interposition")
"""Compiler flags of the NLP library (-O1: a fraction of -O2's compile time, about the same speed)."""


def cache_dir() -> Path:
    """The folder of compiled NLP libraries: ``$MPHUB_CACHE_DIR/ocp`` (the cache folder of
    ``codegen.c`` too; ``$MPHUB_CACHE`` is accepted as an older name), else
    ``$XDG_CACHE_HOME/mphub-sym/ocp`` (``~/.cache/mphub-sym/ocp``)."""
    root = os.environ.get("MPHUB_CACHE_DIR") or os.environ.get("MPHUB_CACHE")
    if root:
        return Path(root) / "ocp"
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "mphub-sym" / "ocp"


def _compiler() -> str:
    cc = os.environ.get("CC") or shutil.which("gcc") or shutil.which("cc")
    if not cc:
        raise RuntimeError("no C compiler found (set CC or install gcc), or pass compile=False")
    return cc


def compiled_library(nlp: dict, fingerprint: bytes | None = None, progress=None) -> Path:
    """The shared library with the NLP's generated functions, compiled on first use.

    ``fingerprint`` identifies the NLP's structure (e.g. the serialised interval Function and the
    grid size); with it a cached library is found without generating the C source first
    (generation takes seconds). Without it the key is the hash of the generated source.
    """
    cc = _compiler()
    folder = cache_dir()
    if fingerprint is not None:
        key = hashlib.sha256(fingerprint + " ".join((cc,) + CFLAGS).encode() + ca.__version__.encode()).hexdigest()[:20]
        lib = folder / f"lap_nlp_{key}.so"
        if lib.is_file():
            return lib
    if progress is not None:
        progress({"stage": "generating C for the NLP functions"})
    plain = ca.nlpsol("lap_plain", "ipopt", nlp, {"ipopt.print_level": 0, "print_time": False})
    with tempfile.TemporaryDirectory(prefix="mphub-ocp-") as tmp:
        cwd = os.getcwd()
        try:
            os.chdir(tmp)
            plain.generate_dependencies("lap_nlp.c")
        finally:
            os.chdir(cwd)
        src = (Path(tmp) / "lap_nlp.c").read_bytes()
    if fingerprint is None:
        key = hashlib.sha256(src + " ".join((cc,) + CFLAGS).encode() + ca.__version__.encode()).hexdigest()[:20]
        lib = folder / f"lap_nlp_{key}.so"
        if lib.is_file():
            return lib
    folder.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    if progress is not None:
        progress({"stage": f"compiling the NLP functions ({len(src) / 1e6:.1f} MB of C) into {lib.parent}"})
    fd, tmp_c = tempfile.mkstemp(suffix=".c", dir=folder)
    os.close(fd)
    tmp_so = tmp_c[:-2] + ".so.tmp"
    try:
        Path(tmp_c).write_bytes(src)
        res = subprocess.run([cc, *CFLAGS, tmp_c, "-o", tmp_so, "-lm"], capture_output=True, text=True)
        if res.returncode != 0:
            raise RuntimeError(f"compiling the NLP failed ({cc}):\n{res.stderr[-2000:]}")
        os.replace(tmp_so, lib)
    finally:
        for f in (tmp_c, tmp_so):
            if os.path.exists(f):
                os.remove(f)
    if progress is not None:
        progress({"stage": f"compiled in {time.perf_counter() - t0:.1f} s"})
    return lib


def nlp_solver(nlp: dict, opts: dict, compile: bool = True, fingerprint: bytes | None = None,
               progress=None) -> ca.Function:
    """An IPOPT ``nlpsol`` for ``nlp``, on the compiled cached library when ``compile``."""
    if not compile:
        return ca.nlpsol("lap", "ipopt", nlp, opts)
    return ca.nlpsol("lap", "ipopt", str(compiled_library(nlp, fingerprint, progress)), opts)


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
