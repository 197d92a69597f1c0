"""The step-through notebook runs top to bottom headless, as a newcomer would run it."""

from pathlib import Path

import pytest

from tamp_rearr.graphs.sequencing import MODELS

NOTEBOOK = Path(__file__).resolve().parents[1] / "notebooks" / "step_through.ipynb"


@pytest.mark.slow
@pytest.mark.skipif(not ((MODELS / "placer.pt").is_file() and (MODELS / "qnet.pt").is_file()),
                    reason="models/placer.pt or models/qnet.pt not trained yet")
def test_the_step_through_notebook_runs_headless_and_ends_with_the_metrics(tmp_path):
    import nbformat
    from nbclient import NotebookClient

    nb = nbformat.read(NOTEBOOK, as_version=4)
    NotebookClient(nb, timeout=900, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}).execute()
    last = "".join(o.get("text", "") for o in nb.cells[-1].outputs)
    assert "completed:" in last and "actions:" in last
    images = sum(1 for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
                 if "image/png" in o.get("data", {}))
    assert images >= 3  # goal/start and at least two steps drawn
    assert (tmp_path / "step_through_replay.html").is_file()
