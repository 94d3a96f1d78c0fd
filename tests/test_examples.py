"""Every script in examples/ runs (plots to a file, no window) and writes its figure."""
import os
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = sorted((Path(__file__).resolve().parents[1] / "examples").glob("*.py"))


@pytest.mark.parametrize("script", EXAMPLES, ids=[p.stem for p in EXAMPLES])
def test_example_runs_and_writes_a_figure(script, tmp_path):
    env = dict(os.environ, MPLBACKEND="Agg")
    out = subprocess.run([sys.executable, str(script), "--out", str(tmp_path)], capture_output=True,
                         text=True, env=env, timeout=600, check=False)
    assert out.returncode == 0, out.stdout + out.stderr
    assert list(tmp_path.glob("*.png")), f"{script.name} wrote no figure"


def test_core_examples_exist():
    names = {p.stem for p in EXAMPLES}
    assert {"cornering_braking", "bridge_crossing"} <= names
