"""The packages' layers (docs/architecture.md) as the import-linter contracts of pyproject.toml
state them: the tree keeps every contract, and an import across a layer breaks the contract it
crosses (checked on a copy of the tree with that one import added)."""
from __future__ import annotations

import importlib
import os
import pkgutil
import shutil
import subprocess
import sys
import types
from pathlib import Path

import pytest

import ocp

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("mphub_sym", "ocp", "codegen")
LINT = "import sys; from importlinter.cli import lint_imports; sys.exit(lint_imports(no_cache=True, no_logo=True))"


def lint(root: Path) -> subprocess.CompletedProcess:
    """``lint-imports`` on the packages under ``root`` with ``root/pyproject.toml``'s contracts."""
    return subprocess.run([sys.executable, "-c", LINT], cwd=root, env={**os.environ, "PYTHONPATH": str(root)},
                          capture_output=True, text=True, timeout=600)


def test_the_tree_keeps_every_layer_contract():
    res = lint(REPO)
    assert res.returncode == 0, res.stdout + res.stderr
    kept = [ln for ln in res.stdout.splitlines() if ln.endswith(" KEPT")]
    assert len(kept) >= 3 and "0 broken" in res.stdout, res.stdout


@pytest.mark.parametrize("module, bad_import, contract", [
    ("mphub_sym/aero.py", "import ocp.solver.lap", "the core (mphub_sym without cli) imports no consumer"),
    ("mphub_sym/handling/plots.py", "from codegen import c", "the core (mphub_sym without cli) imports no consumer"),
    ("ocp/solver/compiled.py", "from codegen.c import BuildOptions", "ocp imports no codegen and no cli"),
    ("codegen/web/__init__.py", "from ocp.output.lap_files import write_outputs",
     "codegen imports only ocp's data formats"),
    ("ocp/formats/track.py", "def _late():\n    from ..solver import problem\n    return problem",
     "ocp in layers: studies, output, solver, formats"),
    ("ocp/output/plots.py", "from ..studies.sensitivities import DEFAULT_KINDS",
     "ocp in layers: studies, output, solver, formats"),
    ("codegen/c.py", "from mphub_sym.cli import lap", "the cli is the top layer, over codegen, over ocp"),
])
def test_an_import_across_a_layer_breaks_its_contract(tmp_path, module, bad_import, contract):
    """One added import (a deferred one, inside a function, too) and ``lint-imports`` fails, naming the contract."""
    for name in PACKAGES:
        shutil.copytree(REPO / name, tmp_path / name, ignore=shutil.ignore_patterns("__pycache__", "track_data", "static"))
    shutil.copy(REPO / "pyproject.toml", tmp_path)
    path = tmp_path / module
    path.write_text(path.read_text() + "\n" + bad_import + "\n")
    res = lint(tmp_path)
    assert res.returncode != 0
    assert f"{contract} BROKEN" in res.stdout, res.stdout   # (an indirect chain may break others too)


def test_import_ocp_loads_none_of_its_modules_nor_dask():
    """The public names are lazy: ``import ocp`` loads no sub-package, no CasADi, NumPy or Dask."""
    code = ("import sys, ocp; print(sorted(m for m in sys.modules if m.split('.')[0] in "
            "('dask', 'distributed', 'casadi', 'numpy', 'codegen') or m.startswith('ocp.')))")
    res = subprocess.run([sys.executable, "-c", code], env={**os.environ, "PYTHONPATH": str(REPO)},
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0 and res.stdout.strip() == "[]", res.stdout + res.stderr


def test_no_module_of_ocp_is_shadowed_by_a_name():
    """Every module of ocp is what its parent package's attribute of that name gives, and no public
    name of ``ocp`` (``ocp.sweep``, ``ocp.sensitivities``, ``ocp.default_track``) is also a module."""
    for info in pkgutil.walk_packages(ocp.__path__, "ocp."):
        module = importlib.import_module(info.name)
        parent, leaf = info.name.rsplit(".", 1)
        assert getattr(sys.modules[parent], leaf) is module, info.name
        assert type(module) is types.ModuleType, info.name     # not a module made callable
    assert not {m.name for m in pkgutil.iter_modules(ocp.__path__)} & set(ocp.__all__)
    assert not [name for name in ocp.__all__ if isinstance(getattr(ocp, name), type(ocp))]
