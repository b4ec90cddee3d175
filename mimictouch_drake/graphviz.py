"""Pictures of diagrams: Graphviz text rendered to .svg, .png or written as .dot, atomically."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from mimictouch_drake.files import WriteAtomically

if TYPE_CHECKING:
    from pydrake.systems.framework import System

FORMATS = (".svg", ".png", ".dot")


def WriteDiagramPicture(diagram: System, path: Path | str, *, max_depth: int = 2) -> Path:
    """Writes the Graphviz picture of `diagram`; the format follows the suffix of `path`."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in FORMATS:
        raise ValueError(f"{path}: expected a file ending in one of {FORMATS}")
    dot = diagram.GetGraphvizString(max_depth=max_depth)
    if suffix == ".dot":
        WriteAtomically(path, dot.encode())
        return path
    import pydot

    (graph,) = pydot.graph_from_dot_data(dot)
    try:
        data = graph.create(format=suffix[1:])
    except FileNotFoundError as e:
        raise RuntimeError(
            f"{path}: rendering {suffix} needs Graphviz's `dot` program "
            "(Debian: apt-get install -y graphviz); a .dot file needs nothing") from e
    WriteAtomically(path, data)
    return path
