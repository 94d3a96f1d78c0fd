"""Every fenced Python block and shell command of README.md and docs/*.md runs, so no example
can rot.

A block's info string says what it is: ``python`` blocks of one file run in order in one
namespace; each ``sh`` block runs as a bash script with ``set -euo pipefail`` (so every command in
it must succeed); ``python slow`` / ``sh slow`` (more than about 20 s) run only with ``-m slow``;
other languages (``text``, ``toml``, ``json``, ``c``, ``csv``) are shown, not run. Everything runs
in a fresh temporary folder in which the repository's ``benchmarks/``, ``examples/`` and
``tests/`` are available, with one compile cache for the session. The only fenced blocks without
an info string are README.md's two set-up commands (marked ``main-command`` and ``test-command``),
which ``.ci/run`` runs from a fresh clone.
"""
from __future__ import annotations

import os
import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DOCS = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
RUN = {"python", "sh"}
SHOWN = {"text", "toml", "json", "c", "csv", "console", "html"}
FENCE = re.compile(r"^(?P<indent> *)(?P<fence>```+)(?P<info>[^`]*)$")


@dataclass
class Block:
    path: Path
    line: int
    lang: str
    slow: bool
    text: str
    marker: str | None


def blocks(path: Path) -> list[Block]:
    """The fenced blocks of a Markdown file (with the ``<!-- marker -->`` line before them, if any)."""
    out, lines = [], path.read_text(encoding="utf-8").splitlines()
    i = 0
    while i < len(lines):
        m = FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        info = m["info"].strip().split()
        start, fence, indent = i, m["fence"], len(m["indent"])
        body = []
        i += 1
        while i < len(lines) and not lines[i].strip().startswith(fence):
            body.append(lines[i][indent:] if lines[i][:indent].strip() == "" else lines[i])
            i += 1
        prev = next((ln.strip() for ln in reversed(lines[:start]) if ln.strip()), "")
        marker = prev[4:-3].strip() if prev.startswith("<!--") and prev.endswith("-->") else None
        out.append(Block(path, start + 1, info[0] if info else "", "slow" in info[1:], "\n".join(body) + "\n", marker))
        i += 1
    return out


def _cases():
    cases = []
    for path in DOCS:
        found = blocks(path)
        for slow in (False, True):
            for lang in sorted(RUN):
                chosen = [b for b in found if b.lang == lang and b.slow == slow]
                if chosen:
                    rel = path.relative_to(REPO)
                    marks = [pytest.mark.slow] if slow else []
                    cases.append(pytest.param(rel, lang, chosen, id=f"{rel}-{lang}{'-slow' if slow else ''}",
                                              marks=marks))
    return cases


@pytest.fixture(scope="session")
def doc_cache(tmp_path_factory):
    return tmp_path_factory.mktemp("doc-cache")


def _workdir(tmp_path: Path) -> Path:
    work = tmp_path / "work"
    work.mkdir()
    for name in ("benchmarks", "examples", "tests"):
        (work / name).symlink_to(REPO / name)
    return work


def _env(cache: Path) -> dict:
    env = dict(os.environ, MPHUB_CACHE_DIR=str(cache), MPLBACKEND="Agg")
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH", "")]))
    return env


@pytest.mark.parametrize("rel, lang, chosen", _cases())
def test_documented_code_runs(rel, lang, chosen, tmp_path, doc_cache):
    work = _workdir(tmp_path)
    env = _env(doc_cache)
    if lang == "python":
        script = ["import sys", "ns = {'__name__': '__main__'}"]
        for b in chosen:
            script.append(f"print('--- {rel} line {b.line}', flush=True)")
            script.append(f"exec(compile({b.text!r}, '{rel} (block at line {b.line})', 'exec'), ns)")
        res = subprocess.run([sys.executable, "-c", "\n".join(script)], cwd=work, env=env, capture_output=True,
                             text=True, timeout=1800)
        assert res.returncode == 0, f"{rel}: a Python block failed\n{res.stdout[-3000:]}\n{res.stderr[-3000:]}"
        return
    for b in chosen:
        res = subprocess.run(["bash", "-c", "set -euo pipefail\n" + b.text], cwd=work, env=env, capture_output=True,
                             text=True, timeout=1800)
        assert res.returncode == 0, (f"{rel} line {b.line}: a shell command failed (exit {res.returncode})\n"
                                     f"{b.text}\n{res.stdout[-3000:]}\n{res.stderr[-3000:]}")


def test_every_fenced_block_says_what_it_is():
    """A block without an info string would be neither run nor declared as output."""
    for path in DOCS:
        for b in blocks(path):
            if b.marker in ("main-command", "test-command"):
                continue
            assert b.lang in RUN | SHOWN, f"{path.relative_to(REPO)} line {b.line}: fenced block {b.lang!r}"


def test_the_block_reader_finds_the_set_up_commands():
    """Guards the reader itself: README.md's two set-up commands are fenced blocks it sees."""
    markers = {b.marker for b in blocks(REPO / "README.md")}
    assert {"main-command", "test-command"} <= markers
