"""examples/quickstart.ipynb runs from top to bottom and shows what its text promises."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("pandas", reason="the notebook reads results as a data frame (ccsbench[data])")

NOTEBOOK = Path(__file__).resolve().parents[2] / "examples" / "quickstart.ipynb"
#: The notebook promises a run of under a minute (about 30 s of CPU); the margins cover a loaded machine.
CELL_TIMEOUT_SECONDS = 180
TOTAL_SECONDS = 300


def _text(cell) -> str:
    parts = []
    for output in cell.get("outputs", []):
        if output.output_type == "stream":
            parts.append(output.text)
        elif "data" in output:
            parts.append(output.data.get("text/markdown", "") + output.data.get("text/plain", ""))
    return "".join(parts)


def _images(cell) -> int:
    return sum("image/png" in output.get("data", {}) for output in cell.get("outputs", []))


def test_the_committed_notebook_is_clean():
    notebook = nbformat.read(NOTEBOOK, as_version=4)
    code = [c for c in notebook.cells if c.cell_type == "code"]
    assert code and all(not c.outputs and c.execution_count is None for c in code)
    assert notebook.metadata.kernelspec.name == "python3"


def test_the_notebook_runs_and_shows_its_results(tmp_path):
    notebook = nbformat.read(NOTEBOOK, as_version=4)
    client = nbclient.NotebookClient(
        notebook,
        timeout=CELL_TIMEOUT_SECONDS,
        kernel_name="python3",
        resources={"metadata": {"path": str(tmp_path)}},
    )
    start = time.perf_counter()
    client.execute()  # raises CellExecutionError on the first failing cell
    seconds = time.perf_counter() - start
    code = [c for c in notebook.cells if c.cell_type == "code"]
    errors = [o for c in code for o in c.outputs if o.output_type == "error"]
    assert errors == []
    text = "\n".join(_text(c) for c in code)
    # 1. the physics figure and the capacity of the README's surface
    assert _images(code[1]) == 1 and "capacity at x = 0.1: 0.09359" in text
    # 2. the planner's episode, its frames with the belief and the posterior scatter
    assert "drill" in _text(code[2]) and "'return':" in _text(code[2]) and _images(code[2]) == 1
    assert _images(code[3]) == 1
    # 3. the leaderboard from the results file, as a frame and as the ranked report
    assert "random" in _text(code[5]) and "fixed-schedule" in _text(code[5])
    assert "# ccsbench leaderboard: quickstart-v1" in _text(code[6])
    # 4. the custom solver played directly and passing the conformance kit
    assert "slow-fill[x=0.3] returns:" in _text(code[7])
    assert " 0 failed" in _text(code[8])
    assert seconds < TOTAL_SECONDS
