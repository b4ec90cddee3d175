"""Files sent to the workers as bytes: a node of a cluster may not have the driver's paths.

`PackFiles` reads each named file once, on the driver; the Ray backend puts the result into
Ray's object store, and each worker writes its copies with `UnpackFiles` into a folder of its
own and builds its state from there. Only the files named are sent (a policy's library, its
encoders' `encoders.pt`, a residual's `residual.pt`, a MULSA's `mulsa.pt`), never the folders around them.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, TypeVar

from mimictouch_drake.files import WriteAtomically


Spec = TypeVar("Spec")


def SpecFiles(spec: Any) -> dict[str, str]:
    """{field: file} of the files a worker's spec names (a `PolicySpec`, an `EnvSpec`): its
    `library` and `demo` as they are, its `encoders` folder's `encoders.pt` (random encoders
    name no file), its `residual` (a `train-residual` folder's `residual.pt`), its `mulsa` (a
    `train-mulsa` folder's `mulsa.pt`)."""
    files = {name: getattr(spec, name) for name in ("library", "demo")
             if getattr(spec, name, None)}
    encoders = getattr(spec, "encoders", None)
    if encoders and Path(encoders).is_dir():
        from mimictouch_drake.learning.encoders import ENCODERS_FILE

        files["encoders"] = str(Path(encoders) / ENCODERS_FILE)
    residual = getattr(spec, "residual", None)
    if residual:
        path = Path(residual)
        files["residual"] = str(path / "residual.pt" if path.is_dir() else path)
    mulsa = getattr(spec, "mulsa", None)
    if mulsa:
        path = Path(mulsa)
        files["mulsa"] = str(path / "mulsa.pt" if path.is_dir() else path)
    return files


def WithFiles(spec: Spec, files: dict[str, str]) -> Spec:
    """`spec` naming the worker's copies of `SpecFiles(spec)` instead (the encoders by their
    folder)."""
    changes = {k: v for k, v in files.items() if k != "encoders"}
    if "encoders" in files:
        changes["encoders"] = str(Path(files["encoders"]).parent)
    return replace(spec, **changes)


@dataclass(frozen=True)
class ShippedFile:
    name: str  # the file's own name (its folder is not kept)
    data: bytes


def PackFiles(files: dict[str, str]) -> dict[str, ShippedFile]:
    """{name: the file's name and bytes} of {name: path}; a path that is not a file is an error
    naming it."""
    packed = {}
    for key, path in files.items():
        p = Path(path)
        if not p.is_file():
            raise ValueError(f"{key}: {path} is not a file (it is to be sent to the workers)")
        packed[key] = ShippedFile(p.name, p.read_bytes())
    return packed


def UnpackFiles(packed: dict[str, ShippedFile], root: Path) -> dict[str, str]:
    """Writes each file to root/<name>/<its file name> and returns {name: that path}."""
    paths = {}
    for key, shipped in packed.items():
        if Path(shipped.name).name != shipped.name or shipped.name in ("", ".", ".."):
            raise ValueError(f"{key}: {shipped.name!r} is not a plain file name")
        path = Path(root) / key / shipped.name
        WriteAtomically(path, shipped.data)
        paths[key] = str(path)
    return paths
