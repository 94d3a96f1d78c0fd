"""Results written as a whole, beside the user's own files: atomic files and published result sets.

Every command and library function that writes results goes through here, so that a result
folder holds one run's complete set, never a mix of two runs, never a truncated file, and never
loses a file it did not write:

* :func:`atomic_write_bytes` / :func:`atomic_write_text`: write a temporary file beside the target,
  then ``os.replace`` it over the target (a reader sees the old file or the new one);
* :class:`StagingFolder`: a temporary folder for one run's files; :meth:`StagingFolder.commit`
  publishes them into the target, and if the run ends any other way (an error, Ctrl-C) the staging
  folder is removed and the target is untouched;
* :func:`check_result_folder`: the refusal, before any work, of a target that cannot or must not
  be written (a file, a place where files cannot be created or an earlier result cannot be
  replaced, a result of another command, a user's file with the name of one we write).

**The manifest.** A published result lists what it wrote in :data:`MANIFEST` (its kind, e.g.
``mphub.lap_summary/1``, the command, and the relative path of every file). A new result replaces
exactly the files of the previous one (and of the previous result's sub-results of the same kind,
e.g. ``unconverged/``); every other entry of the folder (a user's ``notes.txt``, a subfolder) is
never moved, opened or removed.

**Publishing** into a folder that does not exist yet is one ``rename`` of the staging folder.
Into an existing folder, the staging folder lies inside it (the same file system), and the
publish, with SIGINT, SIGTERM and SIGHUP held back and the folder locked (``flock``)
against a concurrent publish, writes a journal (:data:`JOURNAL`), moves the old result's files to
a backup folder, moves the new files in (the manifest last), removes the journal. An error on the
way puts everything back before it is raised. A crash in the middle (power loss, SIGKILL) leaves
the journal: the next command that checks or writes the folder rolls it back to the previous
result. So a reader sees the previous result or the new one, except during the publish itself
(milliseconds, a few renames), when some files may already be new; after a crash there, the
previous result until the next check restores it completely.
"""
from __future__ import annotations

import contextlib
import errno
import fcntl
import fnmatch
import json
import os
import shutil
import signal
import stat
import tempfile
import threading
from pathlib import Path

__all__ = ["ResultFolderError", "atomic_write_bytes", "atomic_write_text", "StagingFolder",
           "check_result_folder", "check_can_create", "check_input_file", "read_input_file", "read_summary", "read_manifest", "result_kind", "recover",
           "describe_kind",
           "SUMMARY", "MANIFEST", "MANIFEST_SCHEMA", "JOURNAL", "KIND_COMMANDS"]

SUMMARY = "summary.json"
"""The file that marks a folder as a result folder of this project (its ``schema`` names the kind)."""
MANIFEST = ".mphub_manifest.json"
"""The list of the files a result wrote (schema :data:`MANIFEST_SCHEMA`)."""
MANIFEST_SCHEMA = "mphub.manifest/1"
JOURNAL = ".mphub_publish.json"
"""Present only while a publish moves files (or after a crash during one): what to roll back."""
_STAGING = ".mphub-staging-"
_BACKUP = ".mphub-old-"
KIND_COMMANDS = {
    "mphub.lap_summary/1": "mphub lap", "legacy": "mphub lap",
    "mphub.handling_summary/1": "mphub handling", "mphub.compare_summary/1": "mphub compare",
    "mphub.demo_summary/1": "mphub demo", "legacy-demo": "mphub demo",
    "mphub.codegen/1": "mphub codegen", "mphub.sweep/1": "mphub sweep", "mphub.ggv/1": "mphub ggv",
    "mphub.optimize/1": "mphub optimize", "mphub.sweep_plots/1": "mphub sweep",
}
"""The command that writes each kind of result (for messages)."""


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


def describe_kind(kind: str) -> str:
    """``"mphub lap (mphub.lap_summary/1)"``: a result kind with the command that writes it."""
    command = KIND_COMMANDS.get(kind)
    return f"{command} ({kind})" if command else kind


# ---------------------------------------------------------------- the manifest
def read_manifest(folder) -> dict | None:
    """The manifest of the result in ``folder`` (``kind``, ``command``, ``files``), or None."""
    path = Path(folder) / MANIFEST
    if path.is_symlink() or not path.is_file():
        return None
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not (isinstance(doc, dict) and doc.get("schema") == MANIFEST_SCHEMA and isinstance(doc.get("kind"), str)
            and isinstance(doc.get("files"), list) and all(_safe_relative(f) for f in doc["files"])):
        return None
    return doc


def _safe_relative(name) -> bool:
    """A manifest entry names a file inside the folder (no absolute path, no ``..``, not the
    manifest or the journal themselves)."""
    if not isinstance(name, str) or not name or name.startswith("/"):
        return False
    parts = Path(name).parts
    return ".." not in parts and "." not in parts and name not in (MANIFEST, JOURNAL)


def _files_below(folder: Path) -> list[str]:
    """Relative paths of every file (and symbolic link) below ``folder``, sorted."""
    out = []
    for root, dirs, files in os.walk(folder):
        rel = Path(root).relative_to(folder)
        out += [str(rel / f) for f in files] + [str(rel / d) for d in dirs if (Path(root) / d).is_symlink()]
    return sorted(p[2:] if p.startswith("./") else p for p in out if p != MANIFEST)


def _ours(name: str) -> bool:
    """Entries this module makes inside a result folder (never a user's)."""
    return name in (MANIFEST, JOURNAL) or name.startswith((_STAGING, _BACKUP, ".mphub-probe-"))


def _owned(folder: Path, kind: str | None, names) -> list[str]:
    """Relative paths of the files of the result in ``folder`` that a new result of ``kind``
    replaces: those its manifest lists, the manifest itself, and the same of its sub-results of
    ``kind`` in the sub-folders ``names`` has (``unconverged/``); none in a folder that holds no
    result. A result without a manifest (written before manifests): with ``names`` (glob
    patterns of what the command writes), its top-level entries that match them (a folder
    entirely, unless it holds a result of its own). Without ``names``, every entry (the old rule:
    the result replaces its folder as a whole)."""
    if not folder.is_dir() or folder.is_symlink():
        return []
    entries = [e for e in sorted(os.listdir(folder)) if not _ours(e)]
    manifest = read_manifest(folder)
    if manifest is not None:
        out = [f for f in manifest["files"] if os.path.lexists(folder / f)] + [MANIFEST]
        listed = {Path(f).parts[0] for f in manifest["files"]}
    elif names is None or result_kind(folder) is not None:
        out, listed = [], set()
        for e in entries:
            p = folder / e
            if names is None or (_matches(e, names) and not (p.is_dir() and result_kind(p) is not None)):
                out += [f"{e}/{f}" for f in _files_below(p)] if p.is_dir() and not p.is_symlink() else [e]
                listed.add(e)
    else:
        return []   # no result here: every entry is someone else's
    folders = [n for n in names if n.endswith("/")] if names is not None else ["*"]
    for sub in entries:   # the sub-results this command writes (unconverged/), if of its kind
        p = folder / sub
        if sub not in listed and _matches(sub, folders) and p.is_dir() and not p.is_symlink() \
                and result_kind(p) == kind:
            out += [f"{sub}/{f}" for f in _owned(p, kind, names)]
    return out


def _matches(name: str, names) -> bool:
    """Whether ``name`` matches one of the glob patterns ``names`` (``"sub/"``: a folder ``sub``)."""
    return any(fnmatch.fnmatchcase(name, pattern.rstrip("/")) for pattern in names)


# ---------------------------------------------------------------- locking, signals, journal
_NO_LOCKS = (errno.ENOLCK, errno.EOPNOTSUPP, errno.EINVAL, errno.ENOSYS)
"""``flock`` errors of a file system without locks (some network file systems): work unlocked."""


def _flock(fd: int, flags: int) -> None:
    try:
        fcntl.flock(fd, flags)
    except OSError as exc:
        if exc.errno not in _NO_LOCKS:
            raise


@contextlib.contextmanager
def _locked(folder: Path):
    """An exclusive ``flock`` on ``folder`` (one publish or recovery at a time)."""
    fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
    try:
        _flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)


_HELD_SIGNALS = ("SIGINT", "SIGTERM", "SIGHUP")


@contextlib.contextmanager
def _signals_held():
    """Hold back Ctrl-C and termination signals until the block ends, then deliver them to the
    handlers they had (in the main thread, where Python runs signal handlers; elsewhere nothing
    changes, and an exception midway is rolled back as any other)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[int] = []
    previous = {}
    for name in _HELD_SIGNALS:
        sig = getattr(signal, name, None)
        if sig is not None:
            previous[sig] = signal.signal(sig, lambda signum, frame: caught.append(signum))
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        for sig in dict.fromkeys(caught):
            signal.raise_signal(sig)


def _fsync_dir(folder: Path) -> None:
    fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _move(src: Path, dst: Path) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True)
    os.rename(src, dst)


def _rollback(target: Path, journal: dict) -> None:
    """Undo a publish of ``journal`` (complete or not): the new files back to the staging folder,
    the old ones back from the backup folder; then remove the journal."""
    staging, backup = target / journal["staging"], target / journal["backup"]
    for f in journal["new"]:
        if not os.path.lexists(staging / f) and os.path.lexists(target / f):
            _move(target / f, staging / f)
    for f in journal["old"]:
        if os.path.lexists(backup / f) and not os.path.lexists(target / f):
            _move(backup / f, target / f)
    (target / JOURNAL).unlink(missing_ok=True)
    _fsync_dir(target)


def _read_journal(folder: Path) -> dict | None:
    try:
        doc = json.loads((folder / JOURNAL).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    ok = (isinstance(doc, dict) and all(isinstance(doc.get(k), str) and doc[k].startswith(p)
                                        for k, p in (("staging", _STAGING), ("backup", _BACKUP)))
          and all(isinstance(doc.get(k), list) and all(_safe_relative(f) or f == MANIFEST for f in doc[k])
                  for k in ("new", "old")))
    return doc if ok else None


def _unused(path: Path) -> bool:
    """Whether no live run holds ``path`` (a staging folder is locked by its run while it lives)."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return True
    except OSError:
        return False   # held by a live run (or no locks here: then never removed)
    finally:
        os.close(fd)


def recover(folder) -> None:
    """Finish what a crashed run left in the result folder ``folder``: roll back an interrupted
    publish (its journal), remove staging and backup folders no live run holds."""
    folder = Path(folder)
    if not folder.is_dir() or folder.is_symlink():
        return
    with _locked(folder):
        if os.path.lexists(folder / JOURNAL):
            journal = _read_journal(folder)
            if journal is None:
                raise ResultFolderError(f"{folder} holds a damaged {JOURNAL} of an interrupted publish; "
                                        f"check the folder and remove that file")
            _rollback(folder, journal)
        for name in os.listdir(folder):
            p = folder / name
            if name.startswith((_STAGING, _BACKUP)) and p.is_dir() and not p.is_symlink() and _unused(p):
                shutil.rmtree(p, ignore_errors=True)


# ---------------------------------------------------------------- publishing
def _conflicts(target: Path, new: list[str], replaced: set[str]) -> list[str]:
    """New files whose place in ``target`` holds something that is not the old result's: the
    entry itself, or a parent that is not a folder."""
    out = []
    for f in new:
        if os.path.lexists(target / f) and f not in replaced:
            out.append(f)
            continue
        parent = target
        for part in Path(f).parts[:-1]:
            parent = parent / part
            if os.path.lexists(parent) and (parent.is_symlink() or not parent.is_dir()) \
                    and not any(r == str(parent.relative_to(target)) for r in replaced):
                out.append(f)
                break
    return out


def _remove_empty_parents(target: Path, files) -> None:
    for f in sorted(files, key=lambda f: -len(Path(f).parts)):
        parent = (target / f).parent
        while parent != target:
            try:
                parent.rmdir()
            except OSError:
                break
            parent = parent.parent


def _publish_into(staging: Path, target: Path, old: list[str]) -> None:
    """Move the files of ``staging`` (inside ``target``) into ``target``, replacing the files
    ``old`` of the previous result (see the module docstring)."""
    new = _files_below(staging) + ([MANIFEST] if (staging / MANIFEST).is_file() else [])
    if os.path.lexists(target / MANIFEST) and MANIFEST not in old:
        old = [*old, MANIFEST]   # a damaged manifest: still ours to replace
    conflicts = _conflicts(target, new, set(old))
    if conflicts:
        raise ResultFolderError(f"{target / conflicts[0]} is not a file of the earlier result (not in its "
                                f"{MANIFEST}); it is kept, and the new result was not written: move it away")
    backup = Path(tempfile.mkdtemp(dir=target, prefix=_BACKUP))
    journal = {"staging": staging.name, "backup": backup.name, "old": old, "new": new}
    atomic_write_text(target / JOURNAL, json.dumps(journal))
    try:
        for f in sorted(old, key=lambda f: f != MANIFEST):   # the old manifest first
            if os.path.lexists(target / f):
                _move(target / f, backup / f)
        for f in new:                                        # the new manifest last
            _move(staging / f, target / f)
        _fsync_dir(target)
        (target / JOURNAL).unlink()
    except BaseException:
        _rollback(target, journal)
        shutil.rmtree(backup, ignore_errors=True)
        raise
    _remove_empty_parents(target, set(old) - set(new))
    shutil.rmtree(backup, ignore_errors=True)


def _write_manifest(folder: Path, kind: str, keep: list[str]) -> None:
    files = sorted(set(_files_below(folder)) | set(keep))
    atomic_write_text(folder / MANIFEST, json.dumps({"schema": MANIFEST_SCHEMA, "kind": kind,
                                                     "command": KIND_COMMANDS.get(kind), "files": files},
                                                    indent=1))


def adopt_files(folder, kind: str, names) -> bool:
    """Give ``folder``, a result written before manifests by a command that replaced it as a
    whole (the sweep's ``plots/``), a manifest of ``kind`` listing its top-level files that match
    the glob patterns ``names``: a later result then replaces only those and keeps the others.
    Does nothing (False) where there is no folder, or it has a manifest or a summary already."""
    folder = Path(folder)
    if not folder.is_dir() or folder.is_symlink() or read_manifest(folder) is not None \
            or read_summary(folder) is not None:
        return False
    owned = [e for e in sorted(os.listdir(folder)) if not _ours(e) and _matches(e, names) and (folder / e).is_file()]
    atomic_write_text(folder / MANIFEST, json.dumps({"schema": MANIFEST_SCHEMA, "kind": kind,
                                                     "command": KIND_COMMANDS.get(kind), "files": owned}, indent=1))
    return True


class StagingFolder:
    """A temporary folder for one run's files (use as a context manager).

    ``path`` is where to write; :meth:`commit` publishes it into ``target`` with a manifest of
    kind ``kind`` (default: the ``schema`` of the ``summary.json`` written there), replacing the
    previous result's files and keeping every other file (module docstring). ``names``: glob
    patterns of the top-level names the command writes (what a result written before manifests
    owns); None keeps the old rule: the result replaces everything in the folder and writes no
    manifest. ``merge``: keep the previous result's files that this run does not
    write (and list them), for results that add up (``mphub codegen`` of another Function).
    Leaving the ``with`` block without a commit removes the staging folder, so an error or an
    interrupt leaves ``target`` exactly as it was.
    """

    def __init__(self, target, kind: str | None = None, names=None, merge: bool = False) -> None:
        self.target = Path(target).absolute()
        self.kind = kind
        self.names = names
        self.merge = merge
        self.path: Path | None = None
        self.committed = False
        self._created: list[Path] = []
        self._lock_fd: int | None = None

    def __enter__(self) -> "StagingFolder":
        if self.target.is_dir() and not self.target.is_symlink():
            recover(self.target)
            self.path = Path(tempfile.mkdtemp(dir=self.target, prefix=_STAGING))
        else:
            missing = []
            parent = self.target.parent
            while not parent.exists():
                missing.append(parent)
                parent = parent.parent
            for folder in reversed(missing):
                folder.mkdir()
                self._created.append(folder)
            self.path = Path(tempfile.mkdtemp(dir=self.target.parent, prefix=f"{_STAGING}{self.target.name}-"))
        os.chmod(self.path, 0o755 & ~_umask())
        self._lock_fd = os.open(self.path, os.O_RDONLY | os.O_DIRECTORY)
        _flock(self._lock_fd, fcntl.LOCK_EX)   # alive: recover() leaves it alone
        return self

    def _kind(self) -> str:
        if self.kind is not None:
            return self.kind
        summary = read_summary(self.path)
        return summary.get("schema", "legacy") if summary else "unknown"

    def _manifest(self, kind: str, keep: list[str]) -> None:
        if self.names is not None:   # a caller without names replaces the folder as a whole: no manifest
            _write_manifest(self.path, kind, keep)

    def commit(self) -> Path:
        """Publish the staging folder into ``target``; returns ``target``."""
        kind = self._kind()
        with _signals_held():
            if self.path.parent != self.target:
                self._manifest(kind, [])
                try:
                    os.rename(self.path, self.target)
                    self.committed = True
                    return self.target
                except OSError as exc:   # the folder was made meanwhile (another run): publish into it
                    if exc.errno not in (errno.EEXIST, errno.ENOTEMPTY) or not self.target.is_dir():
                        raise
                inside = Path(tempfile.mkdtemp(dir=self.target, prefix=_STAGING))
                os.rename(self.path, inside)   # replaces the empty folder just made
                self.path = inside
            with _locked(self.target):
                old = _owned(self.target, kind, self.names)
                keep = []
                if self.merge:
                    fresh = set(_files_below(self.path))
                    keep = [f for f in old if f != MANIFEST and f not in fresh]
                    old = [f for f in old if f not in keep]
                self._manifest(kind, keep)
                _publish_into(self.path, self.target, old)
            self.committed = True
        return self.target

    def __exit__(self, *exc) -> None:
        if self._lock_fd is not None:
            os.close(self._lock_fd)
            self._lock_fd = None
        if self.path is not None and os.path.isdir(self.path) and self.path != self.target:
            shutil.rmtree(self.path, ignore_errors=True)   # the staging folder, emptied or not
        if not self.committed:
            for folder in reversed(self._created):   # parents made for this run, innermost first
                try:
                    folder.rmdir()
                except OSError:
                    break


# ---------------------------------------------------------------- reading and checking
def check_input_file(path, what: str, error=ValueError, *, missing=None, folder=None) -> Path:
    """``path`` as a :class:`~pathlib.Path` when it names an existing regular file; else ``error``
    (``missing`` for a missing file, ``folder`` for a folder, when given) naming ``what`` and the
    path: an empty name, a folder, a missing file, a FIFO or a device."""
    text = str(path)
    p = Path(text).expanduser()
    if not text.strip():
        raise error(f"{what} is empty: name a file")
    if p.is_dir():
        raise (folder or error)(f"{what} {text} is a directory, not a file")
    if not p.exists():
        raise (missing or error)(f"{what} {text}: no such file")
    if not p.is_file():
        raise error(f"{what} {text} is not a regular file")
    return p


def read_input_file(path, what: str, max_bytes: int, error=ValueError, *, missing=FileNotFoundError,
                    folder=IsADirectoryError) -> bytes:
    """The bytes of a user's input file, refused with ``error`` naming ``what`` and the path when
    its name is empty, it is not a regular file (a FIFO blocks the reader for ever, ``/dev/zero``
    fills the memory) or is larger than ``max_bytes`` (every file of its kind is far smaller);
    ``missing`` / ``folder`` for a missing file or a folder (:func:`check_input_file`)."""
    p = check_input_file(path, what, error, missing=missing, folder=folder)
    size = p.stat().st_size
    if size > max_bytes:
        raise error(f"{what} {path} is {size / 2 ** 20:,.1f} MiB, larger than any {what} "
                    f"({max_bytes / 2 ** 20:,.0f} MiB at most)")
    with open(p, "rb") as f:
        return f.read(max_bytes + 1)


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


def result_kind(folder) -> str | None:
    """The kind of the result in ``folder``: its manifest's, else the schema of its summary
    (``"legacy"`` for an old lap summary, ``"legacy-demo"`` for an old demo), else None."""
    folder = Path(folder)
    manifest = read_manifest(folder)
    if manifest is not None:
        return manifest["kind"]
    summary = read_summary(folder)
    if summary is not None:
        return summary.get("schema", "legacy")
    if all((folder / f).is_file() for f in ("index.html", "physics.js", "data.js")):
        return "legacy-demo"   # a demo folder written before demos had a summary
    sub = folder / "unconverged"   # a folder whose only result is an unconverged one (a first run)
    if sub.is_dir() and not sub.is_symlink():
        return result_kind(sub)
    return None


def check_result_folder(path, what: str = "--out", kinds: tuple[str, ...] | None = None, names=None) -> Path:
    """Refuse an output folder before any work; returns it as an absolute path.

    Accepted: a folder that does not exist yet and whose nearest existing parent is a writable
    folder; an empty folder; a folder of an earlier result of one of ``kinds`` (None admits any);
    with ``names`` (glob patterns of the top-level names the command writes), also a folder of
    other files, which are kept, as long as none of them has a name the command writes. Refused
    with :class:`ResultFolderError`: an empty name, an existing file or device, a dangling
    symbolic link, a result of another kind, a user's entry with a name the command writes, a
    folder of other files when ``names`` is None, a place where the result cannot be created or
    the earlier result cannot be replaced (no permission, a read-only file system, an immutable
    or append-only file or folder). A publish that a crash interrupted is rolled back first.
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
        try:
            recover(p)
        except OSError:
            pass   # cannot lock or repair: the write checks below say why
        _check_contents(p, what, text, kinds, names)
        _check_replaceable(p, what, text, kinds, names)
    else:
        check_can_create(p, what, text)
    return p


def _check_contents(p: Path, what: str, text: str, kinds, names) -> None:
    entries = [e for e in os.listdir(p) if not _ours(e)]
    if not entries:
        return
    kind = result_kind(p)
    if kind is None and names is None:
        raise ResultFolderError(
            f"{what} {text} holds files that are not a result of this project (no mphub {SUMMARY}); "
            f"a result replaces its folder as a whole, so choose a new or empty folder")
    if kind is not None and kinds is not None and kind not in kinds:
        raise ResultFolderError(f"{what} {text} holds a result of another kind: {describe_kind(kind)}; "
                                f"choose another folder")
    if names is None:
        return
    owned = {Path(f).parts[0] for f in _owned(p, kind, names)}
    folders = [n[:-1] for n in names if n.endswith("/")]
    for e in sorted(entries):
        sub = p / e
        if e in folders and sub.is_dir() and not sub.is_symlink():   # a sub-result's folder (unconverged/)
            _check_contents(sub, what, f"{text}/{e}", kinds, names)
            continue
        if _matches(e, names) and e not in owned:
            raise ResultFolderError(f"{what} {text} holds {e}, which is not a file of an earlier result "
                                    f"(not in its {MANIFEST}) but has the name of one this command writes; "
                                    f"move it away or choose another folder")
        if e in owned and (p / e).is_symlink() and (p / e).is_dir():
            raise ResultFolderError(f"{what} {text}: {e} is a symbolic link to a folder; results are written "
                                    f"only into real folders")


_FS_IOC_GETFLAGS = 0x80086601
_IMMUTABLE, _APPEND_ONLY = 0x10, 0x20


def _inode_flags(path: Path) -> int:
    """The ``chattr`` flags of a file or folder (0 where the file system has none)."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
    except OSError:
        return 0
    try:
        buf = bytearray(8)
        fcntl.ioctl(fd, _FS_IOC_GETFLAGS, buf)
        return int.from_bytes(buf[:4], "little")
    except OSError:
        return 0
    finally:
        os.close(fd)


def _why_not_replaceable(path: Path, folder_stat) -> str | None:
    """Why ``path`` (an old result's file or folder) cannot be moved away, or None."""
    flags = _inode_flags(path)
    if flags & _IMMUTABLE:
        return "is immutable (chattr +i)"
    if flags & _APPEND_ONLY:
        return "is append-only (chattr +a)"
    euid = os.geteuid()
    if euid and folder_stat.st_mode & stat.S_ISVTX:
        st = os.lstat(path)
        if st.st_uid != euid and folder_stat.st_uid != euid:
            return "belongs to another user in a folder with the sticky bit"
    return None


def _check_replaceable(p: Path, what: str, text: str, kinds, names) -> None:
    """Every folder that receives files can get new ones, and every file of the old result (and
    of its unconverged sub-result) can be moved away."""
    kind = result_kind(p)
    old = _owned(p, kind, names) if kind is not None or names is None else []
    folders = {p} | {(p / f).parent for f in old}
    sub = p / "unconverged"
    if sub.is_dir() and not sub.is_symlink():
        folders.add(sub)
    for folder in sorted(folders):
        flags = _inode_flags(folder)
        if flags & (_IMMUTABLE | _APPEND_ONLY) or not os.access(folder, os.W_OK | os.X_OK) \
                or not _can_create_in(folder):
            why = "is immutable (chattr +i)" if flags & _IMMUTABLE else \
                "is append-only (chattr +a)" if flags & _APPEND_ONLY else "does not let files be created in it"
            raise ResultFolderError(f"{what} {text} cannot be written: the folder {folder} {why}")
    for f in old:
        target = p / f
        if os.path.lexists(target):
            why = _why_not_replaceable(target, os.stat(target.parent))
            if why:
                raise ResultFolderError(f"{what} {text} cannot be written: {target} of the earlier result {why}, "
                                        f"so it cannot be replaced")


def check_can_create(path, what: str, text: str | None = None) -> None:
    """Refuse with :class:`ResultFolderError` a ``path`` that cannot be created or replaced: its
    nearest existing parent is not a folder, or no file can be created in it (missing parents are
    fine: they are made when the result is written), or ``path`` exists and cannot be replaced
    (immutable, append-only). ``what`` and ``text`` (default ``path``) name it in the message."""
    text = os.fspath(path) if text is None else text
    parent = Path(path).parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise ResultFolderError(f"{what} {text}: {parent} is not a folder")
    flags = _inode_flags(parent)
    if flags & (_IMMUTABLE | _APPEND_ONLY):
        raise ResultFolderError(f"{what} {text} cannot be written: the folder {parent} is "
                                f"{'immutable (chattr +i)' if flags & _IMMUTABLE else 'append-only (chattr +a)'}")
    if not os.access(parent, os.W_OK | os.X_OK) or not _can_create_in(parent):
        raise ResultFolderError(f"{what} {text} cannot be written: no permission to create files in {parent}")
    if os.path.lexists(path) and parent == Path(path).parent:
        why = _why_not_replaceable(Path(path), os.stat(parent))
        if why:
            raise ResultFolderError(f"{what} {text} cannot be written: it {why}, so it cannot be replaced")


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
