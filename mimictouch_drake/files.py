"""Writing files so that nothing is lost: a temporary file beside the target, then a rename."""

import json
import os
import tempfile
from collections.abc import Iterable
from pathlib import Path


def WriteAtomically(path: Path, data: bytes) -> None:
    """Writes `data` to a temporary file beside `path`, then renames it over `path`."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def SaveTorchAtomically(path: Path | str, obj: object) -> Path:
    """`torch.save(obj)` into `path` by WriteAtomically (torch is imported here, on first use)."""
    import io

    import torch

    buffer = io.BytesIO()
    torch.save(obj, buffer)
    WriteAtomically(Path(path), buffer.getvalue())
    return Path(path)


def ReadJsonObject(path: Path, error: type[Exception] = ValueError, what: str = "") -> dict:
    """Reads a JSON object from `path`; a missing file, bad JSON or another JSON value raises
    `error` with a message naming the file (and `what` it should hold)."""
    path = Path(path)
    label = f" ({what})" if what else ""
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise error(f"{path}: missing{label}") from None
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as e:
        raise error(f"{path}: not valid JSON ({e})") from None
    if not isinstance(data, dict):
        raise error(f"{path}: expected a JSON object{label}")
    return data


def CheckFormat(path: Path | str, format_found: object, version_found: object, *, format: str,
                versions: int | Iterable[int],
                error: type[Exception] = ValueError) -> int:
    """Checks a file's header: `format_found` must be `format` and `version_found` one of
    `versions` (an int, or several); otherwise raises `error` naming the file, the field, what was
    expected and what was found. Returns the version. Accepts bytes and numpy scalars as a
    file's attributes hold them."""
    if isinstance(format_found, bytes):
        format_found = format_found.decode(errors="replace")
    if format_found != format:
        raise error(f"{path}: format: expected {format!r}, got {format_found!r}")
    versions = (versions,) if isinstance(versions, int) else tuple(versions)
    if hasattr(version_found, "item") and getattr(version_found, "shape", None) == ():
        version_found = version_found.item()
    if isinstance(version_found, bool) or not isinstance(version_found, int) \
            or version_found not in versions:
        raise error(f"{path}: schema_version: expected {' or '.join(map(str, versions))}, got "
                    f"{version_found!r}")
    return version_found


def ConfigDifferences(saved: dict, wanted: dict, *, width: int = 60) -> list[str]:
    """What differs between a run's saved configuration and the one asked for, one
    "key: saved X, asked for Y" per leaf (nested dicts flattened to dotted keys; tuples compare
    as the lists a JSON file gives back; a value over `width` characters is cut)."""
    def flat(d: dict, prefix: str = "") -> dict:
        out = {}
        for k, v in d.items():
            out.update(flat(v, f"{prefix}{k}.") if isinstance(v, dict) else {prefix + k: v})
        return out

    def shown(v: object) -> str:
        s = repr(v)
        return s if len(s) <= width else s[:width - 3] + "..."

    ready = (lambda d: flat(json.loads(json.dumps(d, default=str))))
    saved, wanted = ready(saved), ready(wanted)
    return [f"{k}: saved {shown(saved.get(k))}, asked for {shown(wanted.get(k))}"
            for k in sorted(set(saved) | set(wanted)) if saved.get(k) != wanted.get(k)]
