"""Helper of the tests that execute studies/analysis.ipynb on a store."""

from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def run_analysis_notebook(store: Path, monkeypatch, last_cell: str):
    """The analysis notebook executed on ``store`` (through RAILSWEEP_STORE) with a code cell of
    ``last_cell`` appended, as nbclient leaves it: (every code cell's outputs, the text the last
    cell printed, the notebook's source)."""
    import nbclient
    import nbformat
    monkeypatch.setenv("RAILSWEEP_STORE", str(store))
    notebook = nbformat.read(REPO / "studies" / "analysis.ipynb", as_version=4)
    source = "\n".join(cell.source for cell in notebook.cells)
    notebook.cells.append(nbformat.v4.new_code_cell(last_cell))
    client = nbclient.NotebookClient(notebook, kernel_name="python3", timeout=180,
                                     resources={"metadata": {"path": str(REPO / "studies")}})
    client.execute()
    outputs = [o for cell in notebook.cells if cell.cell_type == "code" for o in cell.outputs]
    printed = "".join(o.get("text", "") for o in notebook.cells[-1].outputs)
    return outputs, printed, source
