"""Every notebook runs top to bottom (on a small setting) and is stored without outputs."""

import json
import os
import sys

import nbformat
import pytest

NOTEBOOKS_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "notebooks")
NOTEBOOKS = sorted(f for f in os.listdir(NOTEBOOKS_DIR) if f.endswith(".ipynb"))


def test_the_three_notebooks_exist():
    assert NOTEBOOKS == ["01_environment.ipynb", "02_demonstrations.ipynb", "03_train_and_compare.ipynb"]


@pytest.mark.parametrize("name", NOTEBOOKS)
def test_stored_without_outputs_and_opens_with_install_and_backend(name):
    book = nbformat.read(os.path.join(NOTEBOOKS_DIR, name), as_version=4)
    nbformat.validate(book)
    code = [c for c in book.cells if c.cell_type == "code"]
    for cell in code:
        assert cell.outputs == [] and cell.execution_count is None, f"{name}: outputs are not stripped"
    assert 'find_spec("jaxlc")' in code[0].source and "pip" in code[0].source  # installs jaxlc when missing
    assert "jax.devices()" in code[1].source and "jax.default_backend()" in code[1].source
    assert "%matplotlib inline" in code[1].source  # figures show whatever MPLBACKEND says


@pytest.fixture(scope="module")
def kernel_dir(tmp_path_factory):
    """A kernel spec that starts this very interpreter: an installed "python3" spec runs
    whatever `python` is first on PATH, which need not be the environment under test."""
    root = tmp_path_factory.mktemp("jupyter")
    spec = root / "kernels" / "jaxlc-tests"
    spec.mkdir(parents=True)
    argv = [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"]
    (spec / "kernel.json").write_text(json.dumps({"argv": argv, "display_name": "jaxlc tests", "language": "python"}))
    return str(root)


@pytest.mark.slow
@pytest.mark.parametrize("name", NOTEBOOKS)
def test_runs_top_to_bottom(name, kernel_dir, monkeypatch):
    from nbclient import NotebookClient

    monkeypatch.setenv("JUPYTER_PATH", kernel_dir)
    monkeypatch.setenv("JAXLC_NOTEBOOK_SMALL", "1")  # the kernel inherits the environment
    monkeypatch.setenv("MPLBACKEND", "Agg")  # as headless servers export it: the notebook must not rely on it
    book = nbformat.read(os.path.join(NOTEBOOKS_DIR, name), as_version=4)
    client = NotebookClient(
        book, timeout=600, kernel_name="jaxlc-tests", resources={"metadata": {"path": NOTEBOOKS_DIR}}
    )
    client.execute()  # raises CellExecutionError naming the cell on any error
    errors = [o for c in book.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "error"]
    assert not errors
    images = [
        o
        for c in book.cells
        if c.cell_type == "code"
        for o in c.outputs
        if "image/png" in o.get("data", {}) or "image/gif" in o.get("data", {})
    ]
    assert images, f"{name} showed no figure"
