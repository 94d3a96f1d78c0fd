"""Compile generated C at run time and cache the shared library.

The library lands in a user cache folder (``$MPHUB_CACHE_DIR``, else ``$XDG_CACHE_HOME/mphub-sym``,
else ``~/.cache/mphub-sym``) under a name keyed by a SHA-256 of the source, the compiler (its path
and ``--version``), the flags and the CPU (``-march=native``). Writes are atomic: the compiler
writes a temporary file in the cache folder, which is then renamed over the final name with
``os.replace``, so two processes compiling the same source at once each install a complete
library and neither ever sees a partial one. Each library has a digest file beside it; a cached
library whose bytes no longer match (truncated, overwritten) is rebuilt instead of loaded.

The cache is trusted as ssh trusts its keys: the folder is created readable by its owner only
(mode 0700), and a cache folder that another user could write, or a library (or digest) that the
current user does not own or that others could write, is refused with a ``CacheError`` instead of
being loaded (loading a library runs its code).
"""
from __future__ import annotations

import ctypes
import hashlib
import os
import platform
import shlex
import subprocess
import tempfile
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from .atomic import atomic_write_bytes

__all__ = ["CodegenError", "CompilerNotFoundError", "CompileError", "CacheError", "BuildOptions",
           "cache_dir", "compiler_command", "build_key", "key_symbol", "compile_cached", "load_library", "check_trusted",
           "make_private_folder", "check_compiler",
           "run_compiler",
           "IEEE_FLAGS", "WARNING_FLAGS"]

WARNING_FLAGS = ("-Wall", "-Wextra", "-Werror")
IEEE_FLAGS = ("-ffp-contract=off", "-fno-semantic-interposition", "-fno-math-errno")
"""Bit-faithful IEEE arithmetic: no FMA contraction (which would change roundings), helpers
inlined instead of called through the PLT, no errno (sqrt becomes one instruction; same results)."""
FAST_MATH_FLAGS = ("-ffast-math",)


class CodegenError(RuntimeError):
    """Base class of the C generation and build errors."""


class CompilerNotFoundError(CodegenError):
    """The C compiler (``cc`` or ``$CC``) cannot be run."""


class CompileError(CodegenError):
    """The C compiler rejected the source; the message holds its output."""


class CacheError(CodegenError):
    """The cache folder cannot be created or written."""


@dataclass(frozen=True)
class BuildOptions:
    """How to compile: optimisation, target, OpenMP, libraries, fast math.

    ``fast_math`` adds ``-ffast-math`` (changes results: only on request, and the accuracy change is
    reported by the benchmark). ``march`` is passed as ``-march=...`` (``None`` for the compiler's
    default target).
    """

    opt: str = "-O3"
    march: str | None = "native"
    openmp: bool = True
    fast_math: bool = False
    libs: tuple[str, ...] = ("-lm",)
    extra: tuple[str, ...] = ()
    """Further flags, after the others (e.g. ``-Wno-unused-parameter`` for CasADi's own C)."""

    def flags(self) -> list[str]:
        """Compiler flags, without input and output files."""
        flags = [self.opt, "-std=c99", "-fPIC", "-shared", *WARNING_FLAGS, *IEEE_FLAGS]
        if self.march:
            flags += [f"-march={self.march}", "-mprefer-vector-width=256"]
        if self.openmp:
            flags.append("-fopenmp")
        if self.fast_math:
            flags += list(FAST_MATH_FLAGS)
        return flags + list(self.extra)

    def commands(self, compiler: list[str], source: str, output: str) -> list[list[str]]:
        """The compiler runs that build ``output`` from ``source``.

        With fast math the object is compiled with ``-ffast-math`` but linked without it: GCC links
        ``crtfastmath.o`` into any executable or shared library linked with that flag, and its
        constructor switches the whole process to flush-to-zero / denormals-are-zero the moment the
        library is loaded, silently changing every other computation in the process.
        """
        if not self.fast_math:
            return [[*compiler, *self.flags(), source, "-o", output, *self.libs]]
        obj = output + ".o"
        compile_flags = [f for f in self.flags() if f != "-shared"]
        link_flags = ["-shared", "-fPIC"] + (["-fopenmp"] if self.openmp else [])
        return [[*compiler, *compile_flags, "-c", source, "-o", obj],
                [*compiler, *link_flags, obj, "-o", output, *self.libs]]


def cache_dir() -> Path:
    """The cache folder: ``$MPHUB_CACHE_DIR``, else ``$XDG_CACHE_HOME/mphub-sym``, else
    ``~/.cache/mphub-sym`` (not created here)."""
    explicit = os.environ.get("MPHUB_CACHE_DIR")
    if explicit:
        return Path(explicit)
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg) if xdg else Path.home() / ".cache"
    return base / "mphub-sym"


def compiler_command() -> list[str]:
    """The C compiler command: ``$CC`` split like a shell would (e.g. ``"ccache gcc"``), else ``cc``."""
    cc = os.environ.get("CC", "").strip() or "cc"
    return shlex.split(cc)


def check_compiler() -> str:
    """The C compiler's ``--version`` text: a check, before any work, that the compiler that
    :func:`compile_cached` will use runs; raises :class:`CompilerNotFoundError` if not."""
    return _compiler_identity(tuple(compiler_command()))


@lru_cache(maxsize=16)
def _compiler_identity(compiler: tuple[str, ...]) -> str:
    try:
        result = subprocess.run([*compiler, "--version"], capture_output=True, text=True, timeout=60)
    except FileNotFoundError:
        raise CompilerNotFoundError(
            f"no C compiler: {' '.join(compiler)!r} was not found (set CC to a C compiler, e.g. CC=gcc)") from None
    except PermissionError as exc:
        raise CompilerNotFoundError(f"C compiler {' '.join(compiler)!r} cannot be run: {exc}") from None
    if result.returncode != 0:
        raise CompilerNotFoundError(f"C compiler {' '.join(compiler)!r} failed on --version: "
                                    f"{(result.stderr or result.stdout).strip()}")
    return result.stdout.strip()


@lru_cache(maxsize=1)
def _cpu_identity() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            lines = [ln for ln in fh if ln.startswith(("model name", "flags"))][:2]
    except OSError:
        lines = []
    return platform.machine() + "".join(lines)


def build_key(source: str, compiler: list[str], options: BuildOptions) -> str:
    """SHA-256 (hex) of the source, the compiler's path and version, the flags and the CPU."""
    h = hashlib.sha256()
    for part in (source, " ".join(compiler), _compiler_identity(tuple(compiler)), " ".join(options.flags()),
                 " ".join(options.libs), _cpu_identity() if options.march == "native" else ""):
        h.update(part.encode())
        h.update(b"\0")
    return h.hexdigest()


def _file_digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _untrusted(path: Path) -> str | None:
    """Why ``path`` (a cache folder or file) must not be trusted, or None."""
    st = path.stat()
    uid = os.getuid() if hasattr(os, "getuid") else None
    if uid is not None and st.st_uid != uid:
        return f"it belongs to another user (uid {st.st_uid}, you are {uid})"
    if st.st_mode & 0o022:
        return f"other users can write it (mode {st.st_mode & 0o777:04o}; fix with chmod go-w {str(path)!r})"
    return None


def check_trusted(path: Path, what: str = "cache folder") -> None:
    """Raise ``CacheError`` if the existing ``path`` is not safe to load code from."""
    reason = _untrusted(path)
    if reason is not None:
        raise CacheError(f"refusing the C {what} {str(path)!r}: {reason}; a library loaded from it runs "
                         "its code (set MPHUB_CACHE_DIR to a folder of your own)")


def make_private_folder(folder: Path) -> None:
    """Create ``folder`` and any missing parent, each readable by its owner only (mode 0700)."""
    missing = []
    p = Path(folder)
    while not p.exists():
        missing.append(p)
        p = p.parent
    for q in reversed(missing):
        q.mkdir(mode=0o700, exist_ok=True)
        os.chmod(q, 0o700)   # whatever the umask


def _ensure_writable(folder: Path) -> None:
    try:
        make_private_folder(folder)
        check_trusted(folder)
        probe = tempfile.NamedTemporaryFile(dir=folder, prefix=".probe.", delete=True)
        probe.close()
    except OSError as exc:
        raise CacheError(f"the C cache folder {str(folder)!r} is not writable ({exc.strerror or exc}); "
                         "set MPHUB_CACHE_DIR to a writable folder") from None


def run_compiler(cmd: list[str], what: str) -> None:
    """Run one compiler command (``cmd[0]`` the compiler); ``CompilerNotFoundError`` if it cannot be
    found, ``CompileError`` with its output naming ``what`` if it fails."""
    try:
        result = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    except FileNotFoundError:
        raise CompilerNotFoundError(f"no C compiler: {cmd[0]!r} was not found "
                                    "(set CC to a C compiler, e.g. CC=gcc)") from None
    if result.returncode != 0:
        raise CompileError(f"compiling {what} failed (exit {result.returncode}): {' '.join(cmd)}\n"
                           f"{(result.stderr + result.stdout).strip()}")


def _compile(source: str, name: str, folder: Path, key: str, compiler: list[str], options: BuildOptions,
             library: Path) -> None:
    _ensure_writable(folder)
    source_path = folder / f"{name}-{key[:16]}.c"
    atomic_write_bytes(source_path, source.encode())
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=library.name + ".", suffix=".tmp")
    os.close(fd)
    try:
        for cmd in options.commands(compiler, str(source_path), tmp):
            run_compiler(cmd, name)
        os.chmod(tmp, 0o700)   # whatever the umask: the trust check refuses group-writable libraries
        digest = _file_digest(Path(tmp))
        os.replace(tmp, library)
    finally:
        Path(tmp).unlink(missing_ok=True)
        Path(tmp + ".o").unlink(missing_ok=True)
    atomic_write_bytes(library.with_suffix(".sha256"), digest.encode())


def _is_intact(library: Path) -> bool:
    """Whether the cached ``library`` is complete (its digest matches); ``CacheError`` if it is
    there but not trusted (see the module docstring)."""
    digest_file = library.with_suffix(".sha256")
    if not (library.is_file() and digest_file.is_file()):
        return False
    check_trusted(library.parent)
    check_trusted(library, "library")
    check_trusted(digest_file, "library digest")
    try:
        return digest_file.read_text().strip() == _file_digest(library)
    except OSError:
        return False


def key_symbol(name: str) -> str:
    """The C function that every cached library of ``name`` exports to report its build key."""
    return f"{name}_build_key"


def compile_cached(source: str, name: str, options: BuildOptions | None = None,
                   folder: Path | None = None, force: bool = False) -> tuple[Path, str, bool]:
    """Compile ``source`` into a shared library in the cache, unless an intact one is there.

    The compiled text is ``source`` plus ``const char *<name>_build_key(void)`` returning the key,
    which ``load_library`` checks.

    Parameters
    ----------
    source : complete C translation unit.
    name : base name of the library (letters, digits, ``_``).
    options : compiler flags (``BuildOptions()`` by default). folder : cache folder (``cache_dir()``).
    force : rebuild even if an intact library is cached.

    Returns
    -------
    (path, key, built) : the library's path, its build key, and whether it was compiled now.

    Raises
    ------
    CompilerNotFoundError, CompileError (with the compiler's output), CacheError.
    """
    options = options or BuildOptions()
    folder = Path(folder) if folder is not None else cache_dir()
    compiler = compiler_command()
    key = build_key(source, compiler, options)
    library = folder / f"{name}-{key[:16]}.so"
    if folder.exists():
        check_trusted(folder)
    if not force and _is_intact(library):
        return library, key, False
    text = source + f'\nconst char *{key_symbol(name)}(void);\nconst char *{key_symbol(name)}(void) {{ return "{key}"; }}\n'
    _compile(text, name, folder, key, compiler, options, library)
    return library, key, True


def load_library(path: Path, name: str, key: str) -> ctypes.CDLL:
    """Load a cached library with ctypes and check that it reports the expected build key."""
    try:
        lib = ctypes.CDLL(str(path))
    except OSError as exc:
        raise CodegenError(f"cannot load the compiled library {str(path)!r}: {exc}") from None
    try:
        fn = getattr(lib, key_symbol(name))
    except AttributeError:
        raise CodegenError(f"{str(path)!r} has no symbol {key_symbol(name)}: not a library of this generator") from None
    fn.restype = ctypes.c_char_p
    fn.argtypes = []
    found = fn().decode()
    if found != key:
        raise CodegenError(f"{str(path)!r} was built from another source (key {found[:16]} != {key[:16]})")
    return lib
