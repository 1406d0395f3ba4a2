"""Notebooks: committed without outputs, and each one executes on the fixture sessions."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
NOTEBOOK_DIR = REPO / "notebooks"
FIXTURES = REPO / "datasets" / "fixtures"
NOTEBOOKS = ("explore_session", "reward_ablation", "com_estimation")

nbformat = pytest.importorskip("nbformat", reason="notebook tests need the 'notebooks' extra")


def _fixtures_dir() -> Path | None:
    """$COMGRASP_FIXTURES (as the notebooks read it), else datasets/fixtures/."""
    env = os.environ.get("COMGRASP_FIXTURES")
    root = Path(env) if env else FIXTURES
    if root.is_dir() and any((p / "metadata.yaml").is_file() for p in root.iterdir()):
        return root
    return None


@pytest.mark.parametrize("name", NOTEBOOKS)
def test_committed_notebook_has_no_outputs(name: str) -> None:
    book = nbformat.read(NOTEBOOK_DIR / f"{name}.ipynb", as_version=4)
    nbformat.validate(book)
    code = [c for c in book.cells if c.cell_type == "code"]
    assert code, f"{name} has no code cell"
    dirty = [i for i, c in enumerate(code) if c.outputs or c.execution_count is not None]
    assert dirty == [], f"{name}: code cells {dirty} carry outputs; strip them before committing"
    source = "\n".join(c.source for c in code)
    assert "import comgrasp" in source or "from comgrasp" in source


@pytest.mark.slow
@pytest.mark.parametrize("name", NOTEBOOKS)
def test_notebook_executes_without_error(name: str, tmp_path: Path) -> None:
    nbclient = pytest.importorskip("nbclient", reason="notebook tests need the 'notebooks' extra")
    if _fixtures_dir() is None:
        pytest.skip("datasets/fixtures/ holds no session yet (run `make fixtures`)")
    book = nbformat.read(NOTEBOOK_DIR / f"{name}.ipynb", as_version=4)
    client = nbclient.NotebookClient(
        book,
        timeout=300,
        kernel_name="python3",
        resources={"metadata": {"path": str(NOTEBOOK_DIR)}},
    )
    client.execute()  # raises CellExecutionError on the first failing cell
    errors = [
        out
        for cell in book.cells
        if cell.cell_type == "code"
        for out in cell.outputs
        if out.output_type == "error"
    ]
    assert errors == []
    nbformat.write(book, tmp_path / f"{name}.ipynb")  # the executed copy, never the committed one
