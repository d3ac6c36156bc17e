"""Linters as tests: ruff (pycodestyle, pyflakes, pep257 docstrings, imports) over the tree."""

import pathlib
import shutil
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parent.parent


def test_ruff_passes_on_the_whole_tree():
    ruff = shutil.which('ruff') or str(pathlib.Path(sys.executable).with_name('ruff'))
    result = subprocess.run([ruff, 'check', '--no-cache', str(ROOT)], capture_output=True,
                            text=True, cwd=ROOT)
    assert result.returncode == 0, result.stdout + result.stderr


def test_every_console_script_target_imports():
    from importlib.metadata import distribution
    scripts = [e for e in distribution('obb_fabric').entry_points if e.group == 'console_scripts']
    names = {e.name for e in scripts}
    assert {'obb-fabric', 'fabric_perception', 'denso_bridge', 'sim_cell'} <= names
    for entry in scripts:
        assert callable(entry.load()), entry.name
