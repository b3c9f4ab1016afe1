"""The notebooks run top to bottom at tiny sizes, show their figures inline, teach
in markdown and carry no outputs in git."""

from __future__ import annotations

from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

NOTEBOOKS = sorted((Path(__file__).parent.parent / "notebooks").glob("*.ipynb"))


def test_the_three_notebooks_exist():
    assert {p.stem for p in NOTEBOOKS} >= {
        "quickstart",
        "reachability_landscape",
        "reproduce_paper",
    }


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_is_committed_without_outputs(path):
    nb = nbformat.read(path, as_version=4)
    for cell in nb.cells:
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None, path.name


# figures each notebook shows, at least (one per plotting call it makes)
MIN_FIGURES = {"quickstart": 4, "reachability_landscape": 4, "reproduce_paper": 1}


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_tells_its_story_in_markdown(path):
    nb = nbformat.read(path, as_version=4)
    prose = [c.source for c in nb.cells if c.cell_type == "markdown"]
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert prose[0].startswith("# "), "the first cell is a titled introduction"
    # a markdown cell before every code cell but the imports
    kinds = [c.cell_type for c in nb.cells]
    for i, kind in enumerate(kinds[2:], start=2):
        if kind == "code":
            assert "markdown" in kinds[max(0, i - 2) : i], (path.name, i)
    assert sum(len(p.split()) for p in prose) > 40 * len(code), "more prose"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_uses_the_library_not_the_command_line_module(path):
    nb = nbformat.read(path, as_version=4)
    for cell in nb.cells:
        if cell.cell_type == "code":
            assert "mfpt_jax.cli" not in cell.source, path.name


@pytest.mark.parametrize(
    "path",
    [
        pytest.param(
            p, marks=() if p.stem == "quickstart" else pytest.mark.slow, id=p.stem
        )
        for p in NOTEBOOKS
    ],
)
def test_notebook_executes_at_tiny_sizes_and_shows_its_figures(
    path, monkeypatch, tmp_path
):
    monkeypatch.setenv("MFPT_JAX_TINY", "1")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = nbformat.read(path, as_version=4)
    client = nbclient.NotebookClient(
        nb,
        timeout=300,
        kernel_name="python3",
        resources={"metadata": {"path": tmp_path}},
    )
    client.execute()
    errors = [
        o for c in nb.cells for o in c.get("outputs", []) if o.output_type == "error"
    ]
    assert not errors, errors
    outputs = [o for c in nb.cells for o in c.get("outputs", [])]
    # the first code cell raises XLA:CPU's loop limit before JAX starts (else
    # fast_cpu_loops warns that the backend has already started)
    first = next(c for c in nb.cells if c.cell_type == "code")
    assert "agents.fast_cpu_loops()" in first.source, path.name
    assert not any("already started" in o.get("text", "") for o in outputs), path.name
    pngs = [o for o in outputs if "image/png" in o.get("data", {})]
    assert len(pngs) >= MIN_FIGURES.get(path.stem, 1), path.name
    # no figure fell back to its text repr alone ("<Figure size 420x360 with 2 Axes>")
    for o in outputs:
        text = o.get("text", "") or o.get("data", {}).get("text/plain", "")
        if "Figure size" in text:
            assert "image/png" in o.get("data", {}), (path.name, text)
