"""The example notebook (examples/notebook.ipynb) runs from top to bottom: its cells assert the
lattice's closed form (eq. 2) and show the tables and the figure."""

from pathlib import Path

import nbformat
from nbclient import NotebookClient

ROOT = Path(__file__).resolve().parents[1]


def test_the_example_notebook_runs():
    nb = nbformat.read(ROOT / "examples" / "notebook.ipynb", as_version=4)
    NotebookClient(nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(ROOT)}}).execute()
    outputs = [o for cell in nb.cells if cell.cell_type == "code" for o in cell.get("outputs", [])]
    assert not [o for o in outputs if o.get("output_type") == "error"]
    html = [o["data"]["text/html"] for o in outputs if "text/html" in o.get("data", {})]
    assert any("MPa" in h for h in html)                                  # the study's own view
    assert any("application/vnd.plotly.v1+json" in o.get("data", {}) for o in outputs)  # the figure
