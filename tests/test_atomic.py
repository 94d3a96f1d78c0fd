"""Result folders (mphub_sym.atomic): a result replaces only the files its manifest lists, keeps
every other file, and is published as a whole whatever interrupts the publish.

References: the rules of the module docstring. Each publish here writes small text files, so the
tests check contents byte for byte.
"""
from __future__ import annotations

import json
import os
import signal

import pytest

from mphub_sym import atomic
from mphub_sym.atomic import MANIFEST, ResultFolderError, StagingFolder, check_result_folder

KIND = "mphub.lap_summary/1"
NAMES = ("summary.json", "a.txt", "b.txt", "unconverged/")


def publish(target, files: dict, kind: str = KIND, **kw):
    check_result_folder(target.parent / target.name if target.name != "unconverged" else target.parent,
                        kinds=(kind,), names=NAMES)
    with StagingFolder(target, kind=kind, names=NAMES, **kw) as staging:
        for name, text in files.items():
            (staging.path / name).write_text(text)
        staging.commit()


def contents(folder) -> dict:
    return {str(p.relative_to(folder)): p.read_text() for p in sorted(folder.rglob("*")) if p.is_file()
            and p.name != MANIFEST}


def test_a_new_result_replaces_the_listed_files_and_keeps_the_others(tmp_path):
    out = tmp_path / "out"
    publish(out, {"summary.json": "1", "a.txt": "1", "b.txt": "1"})
    (out / "notes.txt").write_text("mine")
    (out / "sub").mkdir()
    (out / "sub" / "x").write_text("mine too")
    publish(out, {"summary.json": "2", "a.txt": "2"})
    assert contents(out) == {"summary.json": "2", "a.txt": "2", "notes.txt": "mine", "sub/x": "mine too"}
    assert json.loads((out / MANIFEST).read_text())["files"] == ["a.txt", "summary.json"]
    assert [p.name for p in out.iterdir() if p.name.startswith(".mphub-")] == []


def test_a_converged_result_retires_the_unconverged_one_but_not_the_users_note_in_it(tmp_path):
    out = tmp_path / "out"
    publish(out / "unconverged", {"summary.json": "u", "a.txt": "u"})
    (out / "unconverged" / "why.txt").write_text("note")
    publish(out, {"summary.json": "c"})
    assert contents(out) == {"summary.json": "c", "unconverged/why.txt": "note"}


def test_a_users_file_with_a_name_we_write_is_refused_before_any_work(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "b.txt").write_text("the user's")
    with pytest.raises(ResultFolderError, match="holds b.txt, which is not a file of an earlier result"):
        check_result_folder(out, kinds=(KIND,), names=NAMES)
    (out / "b.txt").unlink()
    (out / "a.txt").mkdir()                                  # a folder named like a file we write
    with pytest.raises(ResultFolderError, match="holds a.txt"):
        check_result_folder(out, kinds=(KIND,), names=NAMES)


def test_a_result_of_another_kind_is_refused_naming_its_command(tmp_path):
    out = tmp_path / "out"
    publish(out, {"summary.json": "1"})
    with pytest.raises(ResultFolderError, match=r"another kind: mphub lap \(mphub.lap_summary/1\)"):
        check_result_folder(out, kinds=("mphub.codegen/1",), names=NAMES)


def test_an_error_midway_through_the_publish_restores_the_previous_result(tmp_path, monkeypatch):
    out = tmp_path / "out"
    publish(out, {"summary.json": "1", "a.txt": "1", "b.txt": "1"})
    (out / "notes.txt").write_text("mine")
    before = contents(out)
    real, calls = atomic._move, []

    def move(src, dst):
        calls.append(src)
        if len(calls) == 4:                     # the old files moved away, one new one in
            raise KeyboardInterrupt
        real(src, dst)

    monkeypatch.setattr(atomic, "_move", move)
    with pytest.raises(KeyboardInterrupt):
        publish(out, {"summary.json": "2", "a.txt": "2"})
    assert contents(out) == before
    assert sorted(p.name for p in out.iterdir()) == [MANIFEST, "a.txt", "b.txt", "notes.txt", "summary.json"]


def test_a_crash_midway_through_the_publish_is_rolled_back_by_the_next_check(tmp_path, monkeypatch):
    """A process killed in the middle of its publish (here: before its rollback could run, the
    journal left) leaves a mix; the next command that checks the folder restores the previous
    result."""
    out = tmp_path / "out"
    publish(out, {"summary.json": "1", "a.txt": "1", "b.txt": "1"})
    (out / "notes.txt").write_text("mine")
    before = contents(out)
    real, calls = atomic._move, []

    class Killed(BaseException):
        pass

    def move(src, dst):
        calls.append(src)
        if len(calls) == 5:
            raise Killed
        real(src, dst)

    monkeypatch.setattr(atomic, "_move", move)
    def killed(target, journal):
        raise Killed

    monkeypatch.setattr(atomic, "_rollback", killed)
    with pytest.raises(Killed):
        publish(out, {"summary.json": "2", "a.txt": "2"})
    assert (out / atomic.JOURNAL).is_file() and contents(out) != before
    monkeypatch.undo()
    check_result_folder(out, kinds=(KIND,), names=NAMES)
    assert contents(out) == before
    assert sorted(p.name for p in out.iterdir()) == [MANIFEST, "a.txt", "b.txt", "notes.txt", "summary.json"]


def test_ctrl_c_during_the_publish_waits_until_it_is_complete(tmp_path, monkeypatch):
    """SIGINT arriving between two renames is held back: the publish completes, then the
    interrupt is delivered."""
    out = tmp_path / "out"
    publish(out, {"summary.json": "1", "a.txt": "1"})
    real, sent = atomic._move, []

    def move(src, dst):
        if not sent:
            sent.append(True)
            os.kill(os.getpid(), signal.SIGINT)
        real(src, dst)

    monkeypatch.setattr(atomic, "_move", move)
    with pytest.raises(KeyboardInterrupt):
        publish(out, {"summary.json": "2", "a.txt": "2"})
    assert contents(out) == {"summary.json": "2", "a.txt": "2"}
    assert (out / atomic.JOURNAL).exists() is False


def test_codegen_results_add_up_with_merge(tmp_path):
    out = tmp_path / "c"
    publish(out, {"a.txt": "car"}, kind="mphub.codegen/1", merge=True)
    publish(out, {"b.txt": "bridge"}, kind="mphub.codegen/1", merge=True)
    assert contents(out) == {"a.txt": "car", "b.txt": "bridge"}
    assert json.loads((out / MANIFEST).read_text())["files"] == ["a.txt", "b.txt"]


def test_a_folder_made_by_another_run_meanwhile_receives_the_result_as_a_re_run_would(tmp_path):
    out = tmp_path / "out"
    with StagingFolder(out, kind=KIND, names=NAMES) as slow:
        (slow.path / "a.txt").write_text("slow")
        publish(out, {"a.txt": "fast", "b.txt": "fast"})     # the other run finishes first
        (out / "notes.txt").write_text("mine")
        slow.commit()
    assert contents(out) == {"a.txt": "slow", "notes.txt": "mine"}
    assert [p.name for p in tmp_path.iterdir()] == ["out"]


def test_staging_folders_of_killed_runs_are_removed_and_those_of_live_runs_kept(tmp_path):
    out = tmp_path / "out"
    publish(out, {"summary.json": "1"})
    dead = out / ".mphub-staging-dead"          # a run killed mid-solve left it (no lock held)
    dead.mkdir()
    (dead / "summary.json").write_text("half")
    with StagingFolder(out, kind=KIND, names=NAMES) as live:
        (live.path / "summary.json").write_text("2")
        check_result_folder(out, kinds=(KIND,), names=NAMES)   # another command checks meanwhile
        assert not dead.exists() and live.path.is_dir()
        live.commit()
    assert contents(out) == {"summary.json": "2"}


def test_a_result_written_before_manifests_owns_the_files_named_like_the_commands(tmp_path):
    out = tmp_path / "old"
    out.mkdir()
    (out / "summary.json").write_text(json.dumps({"schema": KIND}))
    (out / "a.txt").write_text("old")
    (out / "notes.txt").write_text("mine")
    publish(out, {"summary.json": json.dumps({"schema": KIND}), "b.txt": "new"})
    assert contents(out) == {"summary.json": json.dumps({"schema": KIND}), "b.txt": "new", "notes.txt": "mine"}
