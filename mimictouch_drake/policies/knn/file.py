"""The demonstration library's file: one ``.npz`` (NumPy's zip of arrays), written atomically.

It holds a format string, the schema version, the normalized keys, the normalization (scales,
R_ref, s_p, s_r), the projections of the faiss search, the actions, trajectory ids, serial numbers,
k, the k choices with their validation MSE, the weights, the demonstrations' rate and the identity
of the encoders the keys were made with. Reading validates every field (presence, shape,
finiteness) and names the file and the field that is wrong.
"""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from mimictouch_drake.files import CheckFormat, WriteAtomically
from mimictouch_drake.learning.action_mse import ACTION_SIZE
from mimictouch_drake.policies.knn.keys import MODALITIES, POSE_SIZE
from mimictouch_drake.policies.knn.search import Projection

FORMAT = "mimictouch_drake.demo_library"
SCHEMA_VERSION = 3  # 2: the pose key's rotation is the tilt (no twist); 3: the demos' rate
_META_FIELDS = ("k", "k_choices", "validation_mse", "weights", "encoders_identity", "scales",
                "scales_exact", "search", "rate_hz")


def write_library_file(library: Any, path: Path | str) -> Path:
    """Writes `library` (a `DemoLibrary`) to `path` atomically; returns the path."""
    meta = {"format": FORMAT, "schema_version": SCHEMA_VERSION, "k": library.k,
            "k_choices": list(library.k_choices),
            "validation_mse": {str(c): v for c, v in library.validation_mse.items()},
            "weights": library.weights.tolist(), "encoders_identity": library.encoders_identity,
            "scales": library.scales, "scales_exact": library.scales_exact, "search": library.search,
            "rate_hz": library.rate_hz}
    arrays = {"meta": np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8),
              "R_ref": library.R_ref, "pose_part_scales": library.pose_part_scales,
              "actions": library.actions, "trajectory_ids": library.trajectory_ids,
              "serials": library.serials}
    for m in MODALITIES:
        p = library.projections[m]
        arrays.update({f"{m}_keys": library.normalized_keys(m), f"{m}_mean": p.mean,
                       f"{m}_basis": p.basis, f"{m}_projected": p.keys})
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    path = Path(path)
    WriteAtomically(path, buffer.getvalue())
    return path


def read_library_file(path: Path | str) -> dict:
    """The `DemoLibrary` constructor's keyword arguments from a file written by
    `write_library_file`, every field validated (ValueError naming the file and the field)."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as f:
            data = {name: f[name] for name in f.files}
    except FileNotFoundError:
        raise ValueError(f"{path}: no such library file") from None
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as e:
        raise ValueError(f"{path}: not a readable library file (truncated or corrupt?): {e}") \
            from None

    def need(name):
        if name not in data:
            raise ValueError(f"{path}: {name}: missing")
        return data[name]

    try:
        meta = json.loads(need("meta").tobytes().decode())
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ValueError(f"{path}: meta: not valid JSON ({e})") from None
    if not isinstance(meta, dict):
        raise ValueError(f"{path}: meta: expected a JSON object, got {meta!r}")
    CheckFormat(path, meta.get("format"), meta.get("schema_version"), format=FORMAT,
                versions=SCHEMA_VERSION)
    for name in _META_FIELDS:
        if name not in meta:
            raise ValueError(f"{path}: meta: {name}: missing")
    actions = need("actions")
    N = len(actions)
    expected = {"R_ref": (3, 3), "pose_part_scales": (2,), "actions": (N, ACTION_SIZE),
                "trajectory_ids": (N,), "serials": (N,)}
    keys, projections = {}, {}
    for m in MODALITIES:
        keys[m] = need(f"{m}_keys")
        D = keys[m].shape[1] if keys[m].ndim == 2 else -1
        basis = need(f"{m}_basis")
        r = basis.shape[1] if basis.ndim == 2 else -1
        expected.update({f"{m}_keys": (N, D), f"{m}_mean": (D,), f"{m}_basis": (D, r),
                         f"{m}_projected": (N, r + 1)})
        projections[m] = Projection(need(f"{m}_mean"), basis, need(f"{m}_projected"))
    for name, shape in expected.items():
        a = need(name)
        if a.shape != shape or min(shape) < 1:
            raise ValueError(f"{path}: {name}: expected shape {shape}, got {a.shape}")
        if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
            raise ValueError(f"{path}: {name}: contains NaN or infinite values")
    if keys["pose"].shape[1] != POSE_SIZE:
        raise ValueError(f"{path}: pose_keys: expected {POSE_SIZE} columns, got "
                         f"{keys['pose'].shape[1]}")
    try:
        return dict(keys=keys, scales={m: float(meta["scales"][m]) for m in MODALITIES},
                    scales_exact={m: bool(meta["scales_exact"][m]) for m in MODALITIES},
                    R_ref=need("R_ref"), pose_part_scales=need("pose_part_scales"),
                    projections=projections, actions=actions,
                    trajectory_ids=need("trajectory_ids"), serials=need("serials"),
                    k=meta["k"], k_choices=meta["k_choices"],
                    validation_mse={int(c): float(v) for c, v in meta["validation_mse"].items()},
                    weights=meta["weights"], encoders_identity=meta["encoders_identity"],
                    rate_hz=float(meta["rate_hz"]), search=meta["search"])
    except (KeyError, TypeError, ValueError, AttributeError) as e:
        raise ValueError(f"{path}: meta: {e}") from None
