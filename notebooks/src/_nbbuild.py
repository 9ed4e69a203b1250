"""Shared builder for the notebook generators in this folder.

Each ``NN_name.py`` defines ``CELLS`` = [(kind, source, tags), ...] and calls ``build_main(CELLS, __file__)``;
running it rewrites ``notebooks/NN_name.ipynb`` without outputs. ``python notebooks/src/_nbbuild.py``
rebuilds every notebook.
"""

from __future__ import annotations

import runpy
import sys
from pathlib import Path

import nbformat

SRC = Path(__file__).resolve().parent


def build(cells: list[tuple[str, str, list[str]]], path: Path) -> Path:
    """Write ``cells`` as a notebook (python3 kernel, no outputs) to ``path`` and return it."""
    nb = nbformat.v4.new_notebook()
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    for kind, source, tags in cells:
        cell = nbformat.v4.new_markdown_cell(source) if kind == "markdown" else nbformat.v4.new_code_cell(source)
        if tags:
            cell.metadata["tags"] = list(tags)
        nb.cells.append(cell)
    nbformat.validate(nb)
    nbformat.write(nb, str(path))
    return path


def build_main(cells: list[tuple[str, str, list[str]]], generator_file: str) -> Path:
    """Build the notebook named after its generator (``src/NN_name.py`` -> ``NN_name.ipynb``)."""
    gen = Path(generator_file).resolve()
    return build(cells, gen.parents[1] / f"{gen.stem}.ipynb")


if __name__ == "__main__":
    sys.path.insert(0, str(SRC))
    for gen in sorted(SRC.glob("[0-9][0-9]_*.py")):
        runpy.run_path(str(gen), run_name="__main__")
        print("built", gen.stem)
