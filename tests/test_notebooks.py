"""The analysis notebooks and the paper-findings script run top to bottom on tiny runs."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from spider_mjx import cli

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted(p for p in (ROOT / "notebooks").glob("*.py") if not p.name.startswith("_"))


@pytest.fixture(scope="module")
def tiny_sweeps(tmp_path_factory):
    base = tmp_path_factory.mktemp("sweeps")
    runs = {}
    for name, config in (("exp1", "exp1_pointmass.toml"), ("exp2", "exp2_rigid.toml")):
        out = base / name
        assert cli.main(["sweep", str(ROOT / "experiments" / config), "--smoke", "--out", str(out), "--no-progress",
                         "--rerun", "off"]) == 0
        runs[name] = out
    return runs


@pytest.mark.parametrize("notebook", NOTEBOOKS, ids=lambda p: p.stem)
@pytest.mark.parametrize("experiment", ["exp1", "exp2"])
def test_notebook_runs_on_a_tiny_sweep(notebook, experiment, tiny_sweeps, tmp_path):
    env = {**os.environ, "SPIDER_RUN": str(tiny_sweeps[experiment]), "SPIDER_FIGURES": str(tmp_path),
           "JAX_PLATFORMS": "cpu"}
    done = subprocess.run([sys.executable, str(notebook)], cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    assert list(tmp_path.glob("*.png")), "the notebook saved no figure"


def test_notebooks_are_jupytext_percent_scripts():
    import jupytext

    for notebook in NOTEBOOKS:
        nb = jupytext.read(notebook)
        assert any(cell.cell_type == "markdown" for cell in nb.cells)
        assert sum(cell.cell_type == "code" for cell in nb.cells) >= 2


def test_paper_findings_table(tiny_sweeps, tmp_path):
    sys.path.insert(0, str(ROOT / "experiments"))
    import paper_findings

    out = tmp_path / "findings.md"
    text = paper_findings.main([str(tiny_sweeps["exp1"]), str(tiny_sweeps["exp2"]), "--out", str(out)])
    assert out.read_text() == text
    assert text.count("| I.") == 4 and text.count("| II.") == 5
    assert "| pointmass | walk |" in text and "| rigid | ev-lateral |" in text
    assert "validated: speed" in text and "speed over 0.5 s" in text
