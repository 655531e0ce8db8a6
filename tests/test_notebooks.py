"""The handout notebooks: committed without outputs, and they run, asserting their own numbers.

Each notebook is executed in a fresh Jupyter kernel (nbclient, the kernel of this interpreter), in
order, from one copy of ``notebooks/``: they share a lab (``my_lab/``), each reading what the one
before recorded; a failed ``assert`` in its last cell, or any error, fails the test with the cell.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from pypdf import PdfReader

from ev3drive.lab.state import load_lab

nbformat = pytest.importorskip("nbformat", reason="the test extras install nbformat")
nbclient = pytest.importorskip("nbclient", reason="the test extras install nbclient")

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"
NAMES = ["01_identification.ipynb", "02_open_loop.ipynb", "03_closed_loop_design.ipynb",
         "04_validation.ipynb"]


def test_one_notebook_per_handout_section() -> None:
    assert sorted(p.name for p in NOTEBOOKS.glob("*.ipynb")) == NAMES


@pytest.mark.parametrize("name", NAMES)
def test_notebooks_are_committed_without_outputs(name: str) -> None:
    book = nbformat.read(NOTEBOOKS / name, as_version=4)
    nbformat.validate(book)
    code = [c for c in book.cells if c.cell_type == "code"]
    assert code and all(c.outputs == [] and c.execution_count is None for c in code)


@pytest.fixture(scope="module")
def workdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A copy of ``notebooks/`` beside the examples, as in the repository: the notebooks'
    lab (``my_lab/``) is written there, never into the checkout."""
    root = tmp_path_factory.mktemp("nb")
    (root / "notebooks").mkdir()
    for name in NAMES:
        shutil.copy(NOTEBOOKS / name, root / "notebooks" / name)
    (root / "examples").symlink_to(NOTEBOOKS.parent / "examples", target_is_directory=True)
    return root / "notebooks"


@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES)
def test_notebook_runs_and_its_numbers_hold(name: str, workdir: Path) -> None:
    # in order on one lab: each notebook reads what the one before recorded in my_lab/
    book = nbformat.read(workdir / name, as_version=4)
    client = nbclient.NotebookClient(book, timeout=300, kernel_name="python3",
                                     resources={"metadata": {"path": str(workdir)}})
    client.execute()  # raises CellExecutionError naming the cell on any error or failed assert
    outputs = [o for c in book.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    # the last cell holds the notebook's assertions, and it ran
    last = [c for c in book.cells if c.cell_type == "code"][-1]
    assert last.source.count("assert ") >= 4 and last.execution_count is not None
    # results show as tables and figures inline, as in a user's Jupyter
    kinds = {k for o in outputs for k in o.get("data", {})}
    assert {"text/html", "image/png"} <= kinds
    # every notebook works on the lab through the public API, and leaves its step there
    code = "\n".join(c.source for c in book.cells if c.cell_type == "code")
    assert 'LAB = open_lab("my_lab")' in code and "ev3drive." not in code.replace(
        "import ev3drive", "")
    state = load_lab(workdir / "my_lab")
    recorded = {"01": "model", "02": "open_loop", "03": "controller", "04": "controller"}
    assert state.table(recorded[name[:2]]) and not state.stale("controller")
    if name.startswith("04"):
        # the student's report, built from the notebooks' lab: notebook 1's model (its record
        # kept) and notebook 3's Kc, printed as numbers, under the student's name
        assert state.table("model")["method"] == "run_sweep (Python)"
        pdf = workdir / "my_lab" / "report" / "report.pdf"
        text = " ".join(page.extract_text() for page in PdfReader(pdf).pages)
        box, kc = state.model, state.table("controller")["kc"]
        assert f"= {kc:.2f} %/deg" in text and round(kc, 2) == 3.57
        km = f"[{box.km_min:.2f}, {box.km_max:.2f}]"
        tm = f"[{box.tm_min_s:.4f}, {box.tm_max_s:.3f}]"
        assert (km, tm) == ("[6.10, 7.90]", "[0.0756, 0.108]") and km in text and tm in text
        assert "A. Student" in text and "reference solution" not in text
        assert (workdir / "my_lab" / "report" / "templates" / "5-conclusions.md.j2").is_file()
