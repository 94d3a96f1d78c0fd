"""Results written as a whole: atomic files and atomically published folders.

Every command and library function that writes results goes through here, so that a folder of
results always holds exactly one run's complete set, never a mix of two runs and never a
truncated file, whatever interrupts the run:

* :func:`atomic_write_bytes` / :func:`atomic_write_text`: write a temporary file beside the target,
  then ``os.replace`` it over the target (a reader sees the old file or the new one);
* :class:`StagingFolder`: a temporary folder beside the target that the run writes into; on
  :meth:`StagingFolder.commit` it replaces the target as a whole (on Linux with one
  ``renameat2(RENAME_EXCHANGE)`` system call, elsewhere with two renames), and if the run ends
  any other way (an error, Ctrl-C) the staging folder is removed and the target is untouched;
* :func:`check_result_folder`: the refusal, before any work, of a target that cannot or must not
  be written (a file, an unwritable place, a folder of someone else's files).

A result folder is recognised by its ``summary.json`` whose ``schema`` starts with ``mphub.``.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import errno
import json
import os
import shutil
import tempfile
from pathlib import Path

__all__ = ["ResultFolderError", "atomic_write_bytes", "atomic_write_text", "StagingFolder",
           "publish_folder", "check_result_folder", "check_can_create", "read_summary", "SUMMARY"]

SUMMARY = "summary.json"
"""The file that marks a folder as a result folder of this project (its ``schema`` names the kind)."""


class ResultFolderError(ValueError):
    """An output folder that cannot or must not be written; the message names it and why."""


def atomic_write_bytes(path, data: bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file in the same folder and ``os.replace``."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o644 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def atomic_write_text(path, text: str) -> Path:
    """:func:`atomic_write_bytes` of UTF-8 text."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_AT_FDCWD = -100
_RENAME_EXCHANGE = 2


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths atomically (Linux ``renameat2``); False where the system cannot."""
    name = ctypes.util.find_library("c")
    if not name:
        return False
    try:
        libc = ctypes.CDLL(name, use_errno=True)
        renameat2 = libc.renameat2
    except (OSError, AttributeError):
        return False
    renameat2.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    renameat2.restype = ctypes.c_int
    if renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP, errno.EXDEV):
        return False
    raise OSError(err, os.strerror(err), str(b))


def publish_folder(staging, target) -> None:
    """Move the complete folder ``staging`` to ``target``, replacing an existing ``target`` folder
    as a whole (its old content is removed afterwards)."""
    staging, target = Path(staging), Path(target)
    if target.is_dir() and not target.is_symlink():
        if _exchange(staging, target):
            shutil.rmtree(staging, ignore_errors=True)   # now holds the old content
            return
        old = Path(tempfile.mkdtemp(dir=target.parent, prefix=f".{target.name}.old-"))
        os.rename(target, old / "x")
        os.rename(staging, target)
        shutil.rmtree(old, ignore_errors=True)
        return
    os.rename(staging, target)


class StagingFolder:
    """A temporary folder beside ``target`` for one run's files (use as a context manager).

    ``path`` is where to write; :meth:`commit` publishes it as ``target`` (replacing the previous
    content as a whole); leaving the ``with`` block without a commit removes it, so an error or an
    interrupt leaves ``target`` exactly as it was.
    """

    def __init__(self, target) -> None:
        self.target = Path(target).absolute()
        self.path: Path | None = None
        self.committed = False
        self._created: list[Path] = []

    def __enter__(self) -> "StagingFolder":
        missing = []
        parent = self.target.parent
        while not parent.exists():
            missing.append(parent)
            parent = parent.parent
        for folder in reversed(missing):
            folder.mkdir()
            self._created.append(folder)
        self.path = Path(tempfile.mkdtemp(dir=self.target.parent, prefix=f".{self.target.name}.mphub-"))
        os.chmod(self.path, 0o755 & ~_umask())
        return self

    def commit(self) -> Path:
        """Publish the staging folder as ``target``; returns ``target``."""
        publish_folder(self.path, self.target)
        self.committed = True
        return self.target

    def __exit__(self, *exc) -> None:
        if not self.committed and self.path is not None:
            shutil.rmtree(self.path, ignore_errors=True)
            for folder in reversed(self._created):   # parents made for this run, innermost first
                try:
                    folder.rmdir()
                except OSError:
                    break


def read_summary(folder) -> dict | None:
    """The ``summary.json`` of a result folder as a dict, or None if there is none (or it is not
    one of this project's)."""
    path = Path(folder) / SUMMARY
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict):
        return None
    schema = data.get("schema")
    if isinstance(schema, str) and schema.startswith("mphub."):
        return data
    if "lap_time_s" in data and "status" in data:   # written before summaries named their schema
        return data
    return None


def _result_kind(folder: Path) -> str | None:
    """The schema of the result in ``folder`` (``"legacy"`` for an old lap summary), or None."""
    summary = read_summary(folder)
    if summary is not None:
        return summary.get("schema", "legacy")
    if all((folder / f).is_file() for f in ("index.html", "physics.js", "data.js")):
        return "legacy-demo"   # a demo folder written before demos had a summary
    entries = [p for p in folder.iterdir() if not p.name.startswith(".")]
    # a folder holding only an unconverged result (a first run that did not converge)
    if len(entries) == 1 and entries[0].name == "unconverged" and entries[0].is_dir():
        return _result_kind(entries[0])
    return None


def check_result_folder(path, what: str = "--out", kinds: tuple[str, ...] | None = None) -> Path:
    """Refuse an output folder before any work; returns it as an absolute path.

    Accepted: a folder that does not exist yet and whose nearest existing parent is a writable
    folder; an empty folder; a folder of an earlier result of this project (its ``summary.json``).
    Refused with :class:`ResultFolderError`: an empty name, an existing file or device, a dangling
    symbolic link, a folder of other files (a result replaces its folder as a whole, so those would
    be lost), a result of another kind than ``kinds`` (summary schemas, e.g.
    ``("mphub.lap_summary/1",)``; None admits any), a place that cannot be written.
    """
    text = os.fspath(path)
    if not str(text).strip():
        raise ResultFolderError(f"{what} is empty: name a folder for the results")
    p = Path(text).expanduser()
    if p.is_symlink() and not p.exists():
        raise ResultFolderError(f"{what} {text} is a symbolic link to nothing ({os.readlink(p)})")
    p = p.resolve()
    if p.exists():
        if not p.is_dir():
            kind = "a file" if p.is_file() else "not a folder (a device or special file)"
            raise ResultFolderError(f"{what} {text} is {kind}; name a folder for the results")
        if any(True for _ in p.iterdir()):
            kind = _result_kind(p)
            if kind is None:
                raise ResultFolderError(
                    f"{what} {text} holds files that are not a result of this project (no mphub "
                    f"{SUMMARY}); a result replaces its folder as a whole, so choose a new or empty folder")
            if kinds is not None and kind not in kinds:
                raise ResultFolderError(f"{what} {text} holds another kind of result ({kind}); choose a "
                                        f"new or empty folder")
    check_can_create(p, what, text)
    return p


def check_can_create(path, what: str, text: str | None = None) -> None:
    """Refuse with :class:`ResultFolderError` a ``path`` that cannot be created or replaced: its
    nearest existing parent is not a folder, or no file can be created in it (missing parents are
    fine: they are made when the result is written). ``what`` and ``text`` (default ``path``)
    name it in the message."""
    text = os.fspath(path) if text is None else text
    parent = Path(path).parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise ResultFolderError(f"{what} {text}: {parent} is not a folder")
    if not os.access(parent, os.W_OK | os.X_OK) or not _can_create_in(parent):
        raise ResultFolderError(f"{what} {text} cannot be written: no permission to create files in {parent}")


def _can_create_in(folder: Path) -> bool:
    """Whether a file can really be created in ``folder`` (``os.access`` says yes for root on a
    read-only file system or in /proc)."""
    try:
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=".mphub-probe-")
    except OSError:
        return False
    os.close(fd)
    os.unlink(tmp)
    return True
