"""The notebooks in python/notebooks/ run from start to end, small, and are committed as
``scripts/make_notebooks.py`` writes them (outputs stripped)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"
MAKER = Path(__file__).resolve().parents[2] / "scripts" / "make_notebooks.py"

#: What replaces each notebook's parameters cell when the tests run it.
SMALL = {
    "tutorial.ipynb": 'GENERATIONS = 20\nSEED = 2\nOUT = "tutorial-run"',
    "thesis_figure.ipynb": 'GENERATIONS = 20\nPRETRAIN_GRID = 20\nSEED = 1\nOUT = "thesis-figure"',
}


def test_the_committed_notebooks_are_what_the_script_writes():
    spec = importlib.util.spec_from_file_location("make_notebooks", MAKER)
    assert spec is not None and spec.loader is not None
    maker = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(maker)
    texts = maker.texts()
    assert sorted(texts) == sorted(p.name for p in NOTEBOOKS.glob("*.ipynb")) == sorted(SMALL)
    for name, text in texts.items():
        committed = (NOTEBOOKS / name).read_text()
        assert committed == text, f"{name} differs: run python scripts/make_notebooks.py"
        nb = nbformat.reads(committed, as_version=4)
        for cell in nb.cells:
            if cell.cell_type == "code":
                assert cell.outputs == [] and cell.execution_count is None


@pytest.mark.parametrize("name", sorted(SMALL))
def test_the_notebook_runs_small(name, tmp_path):
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    parameters = [c for c in nb.cells if "parameters" in c.metadata.get("tags", [])]
    assert len(parameters) == 1, "one parameters cell"
    parameters[0].source = SMALL[name]
    # Run in tmp_path (the notebooks write there); an error in any cell raises
    # CellExecutionError, failing the test.
    client = NotebookClient(nb, timeout=600, kernel_name="python3",
                            resources={"metadata": {"path": str(tmp_path)}})
    client.execute()
    printed = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code"
                      for o in c.outputs)
    if name == "tutorial.ipynb":
        assert "resumed at generation 10: the same" in printed
        assert (tmp_path / "tutorial-run" / "archive.csv").is_file()
        assert (tmp_path / "tutorial-run" / "explore.html").is_file()
    else:
        for label in ("hand-coded", "genotype", "AURORA-AE pretrained", "AURORA-AE incremental"):
            assert f"{label}: " in printed
