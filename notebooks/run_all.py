"""Execute every notebook here top to bottom in full mode and store its outputs in place:
``python notebooks/run_all.py [NAME.ipynb ...]`` (needs the test extra: nbclient, ipykernel)."""

import os
import sys
import time
from pathlib import Path

import nbformat
from nbclient import NotebookClient

HERE = Path(__file__).parent

if __name__ == "__main__":
    os.environ.pop("JAXBIMAN_QUICK", None)
    os.environ.pop("MPLBACKEND", None)  # the inline backend, so figures are stored
    names = sys.argv[1:] or sorted(p.name for p in HERE.glob("*.ipynb"))
    for name in names:
        path = HERE / name
        nb = nbformat.read(path, as_version=4)
        start = time.perf_counter()
        NotebookClient(nb, timeout=1800, kernel_name="python3",
                       resources={"metadata": {"path": str(HERE)}}).execute()
        nbformat.write(nb, path)
        print(f"{name}: {time.perf_counter() - start:.0f} s, {path.stat().st_size / 1e3:.0f} kB")
