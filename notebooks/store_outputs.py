"""Execute the notebooks in place so that they are stored with their outputs (``make notebooks``).

Each ``notebooks/*.ipynb`` is run top to bottom by nbclient (kernel
``python3`` of this environment, working folder ``notebooks/``) with its own
parameters, and written back with every cell's output: text, tables and
figures (PNG, at :data:`FIGURE_DPI` dots per inch: readable — ``plan.png``'s
600 x 800 pixels — and still small); what the cells wrote on stderr (the
warnings of the machine that ran them) is not kept. Exports of the runs go to
``notebooks/out/`` (git-ignored), emptied first so that nothing is resumed from an
earlier run.

Usage::

    python notebooks/store_outputs.py [NOTEBOOK ...]   # default: all of them
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

import nbformat
from nbclient import NotebookClient

HERE = Path(__file__).resolve().parent
#: Resolution of the stored figures (dots per inch).
FIGURE_DPI = 80
#: Run before the notebook's cells, and not stored: small PNG figures.
SETUP = (
    "%config InlineBackend.figure_formats = ['png']\n"
    f"%config InlineBackend.print_figure_kwargs = {{'bbox_inches': 'tight', 'dpi': {FIGURE_DPI}}}"
)


def store_outputs(path: Path, timeout_s: float = 900.0) -> Path:
    """Execute the notebook at ``path`` and write it back with its outputs.

    Parameters
    ----------
    path : Path
        A notebook of ``notebooks/``.
    timeout_s : float
        Longest time (s) one cell may run.

    Returns
    -------
    Path
        ``path``.
    """
    nb = nbformat.read(path, as_version=4)
    setup = nbformat.v4.new_code_cell(SETUP)
    nb.cells.insert(0, setup)
    NotebookClient(
        nb, timeout=timeout_s, kernel_name="python3", resources={"metadata": {"path": str(HERE)}}
    ).execute()
    nb.cells.remove(setup)
    for number, cell in enumerate((c for c in nb.cells if c.cell_type == "code"), start=1):
        cell.execution_count = number  # numbered as a reader runs them
        # warnings of the machine that ran them (ports in use, paths) are not the notebook's
        cell.outputs = [o for o in cell.outputs if o.get("name") != "stderr"]
        for output in cell.outputs:
            if "execution_count" in output:
                output.execution_count = number
        cell.metadata.pop("execution", None)  # timestamps would change on every run
    nbformat.validate(nb)
    nbformat.write(nb, path)
    return path


def main() -> None:
    """Command-line entry: the notebooks named, else all of ``notebooks/``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("notebooks", nargs="*", type=Path)
    args = parser.parse_args()
    shutil.rmtree(HERE / "out", ignore_errors=True)
    for path in args.notebooks or sorted(HERE.glob("*.ipynb")):
        print(f"executing {path.name} ...", flush=True)
        store_outputs(path.resolve())
        print(f"wrote {path} ({path.stat().st_size:,} bytes)")


if __name__ == "__main__":
    main()
