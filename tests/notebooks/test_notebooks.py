"""Every notebook in notebooks/ is a valid jupytext notebook and runs top to bottom in test mode."""

import os
import subprocess
import sys
from pathlib import Path

import jupytext
import pytest

NOTEBOOKS = sorted((Path(__file__).parents[2] / "notebooks").glob("*.py"))


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_runs(path, tmp_path):
    notebook = jupytext.read(path)
    assert any(cell.cell_type == "markdown" for cell in notebook.cells)
    # Run the notebook's code cells in order, as a fresh kernel would, with warnings as errors.
    script = tmp_path / "notebook.py"
    script.write_text(jupytext.writes(notebook, fmt="py:percent"))
    env = dict(os.environ, EYEHAND_TEST_MODE="1", MPLBACKEND="Agg")
    result = subprocess.run([sys.executable, "-W", "error", str(script)], capture_output=True, text=True,
                            env=env, cwd=tmp_path, timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
