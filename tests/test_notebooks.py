"""The notebooks run end to end (at a small size) and show pictures."""

import base64
import io
from pathlib import Path

import nbclient
import nbformat
import numpy as np
import pytest
from PIL import Image

# Run in a pytest process of their own, not in xdist's workers: in one of three parallel
# runs a kernel stopped answering for 8 minutes (both sides idle, cause unknown).
pytestmark = pytest.mark.notebook

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))


def test_there_are_notebooks():
    assert [p.name for p in NOTEBOOKS][:1] == ["01_model_tour.ipynb"]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs_and_shows_pictures(path, monkeypatch):
    notebook = nbformat.read(path, as_version=4)
    assert all(not c.get("outputs") for c in notebook.cells if c.cell_type == "code"), (
        "stored with outputs"
    )
    monkeypatch.setenv("HAIRFIT_NOTEBOOK_SIZE", "96")
    monkeypatch.setenv("HAIRFIT_NOTEBOOK_SMALL", "1")
    client = nbclient.NotebookClient(
        notebook,
        timeout=600,
        kernel_name="python3",
        resources={"metadata": {"path": str(path.parent)}},
    )
    client.execute()
    images = [
        o for c in notebook.cells for o in c.get("outputs", []) if "image/png" in o.get("data", {})
    ]
    errors = [
        o for c in notebook.cells for o in c.get("outputs", []) if o.get("output_type") == "error"
    ]
    assert not errors
    assert len(images) >= 2
    for output in images:  # each a real picture, not a blank one
        picture = np.asarray(Image.open(io.BytesIO(base64.b64decode(output["data"]["image/png"]))))
        assert (
            min(picture.shape[:2]) >= 16 and picture.reshape(-1, picture.shape[-1]).std(0).max() > 5
        )
