"""The notebooks run top to bottom in a Jupyter kernel (nbclient), in QUICK mode
(``JAXBIMAN_QUICK=1``: their parameter cells pick short horizons and small grids); a cell that
raises fails the test. The stored outputs come from full runs (``notebooks/run_all.py``)."""

import re
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = sorted((Path(__file__).parent.parent / "notebooks").glob("*.ipynb"))


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs_in_quick_mode(path, monkeypatch):
    monkeypatch.setenv("JAXBIMAN_QUICK", "1")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = nbformat.read(path, as_version=4)
    first = next(c for c in nb.cells if c.cell_type == "code")
    assert "QUICK" in first.source, f"{path.name}: the first code cell sets the parameters"
    NotebookClient(nb, timeout=900, kernel_name="python3",
                   resources={"metadata": {"path": str(path.parent)}}).execute()
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
              if o.get("output_type") == "error"]
    assert not errors


def test_stored_notebooks_are_small_and_have_outputs():
    for path in NOTEBOOKS:
        assert path.stat().st_size < 1_500_000, path.name  # no large blobs
        nb = nbformat.read(path, as_version=4)
        code = [c for c in nb.cells if c.cell_type == "code"]
        assert any(c.get("outputs") for c in code), f"{path.name} is stored without outputs"
        setup = "".join(c.source for c in code[:2])
        assert 'plt.rcParams["figure.dpi"] = 90' in setup, f"{path.name}: figures at dpi 90"


ABSOLUTE = re.compile(r"""(?:^|[\s'"(=])/(?:home|root|work|tmp|Users|mnt|var|opt|private)/""")


def test_stored_outputs_name_no_absolute_path():
    """Stored outputs print paths relative to the project, never the machine they ran on."""
    root = str(Path(__file__).resolve().parent.parent)
    for path in NOTEBOOKS:
        nb = nbformat.read(path, as_version=4)
        for c in nb.cells:
            for o in c.get("outputs", []) if c.cell_type == "code" else []:
                texts = [o.get("text", "")] + [v for k, v in o.get("data", {}).items()
                                               if k.startswith("text/")]
                for text in texts:
                    text = "".join(text) if isinstance(text, list) else text
                    assert root not in text, f"{path.name}: {text[:120]!r}"
                    assert not ABSOLUTE.search(text), f"{path.name}: {text[:120]!r}"
