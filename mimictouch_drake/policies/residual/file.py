"""residual.pt: what inference needs of a trained residual policy (written atomically, validated
on reading): the deterministic actor, the observation's normalization, the base policy it was
trained on ("knn" or "scripted") and the identities of the encoders and the library."""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import TYPE_CHECKING

import torch

from mimictouch_drake.files import SaveTorchAtomically

if TYPE_CHECKING:
    from mimictouch_drake.policies.residual.actor import ResidualActor
    from mimictouch_drake.policies.residual.observation import ObservationNormalizer

RESIDUAL_FORMAT = "mimictouch-residual-policy"
SCHEMA_VERSION = 1


def FileSha256(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def SaveResidual(path: str | Path, actor: ResidualActor, normalizer: ObservationNormalizer, *, base: str, encoders_identity: str,
                 library_sha256: str | None, scenario_name: str) -> Path:
    """residual.pt: the deterministic actor (ResidualActor), the normalization and the base."""
    state = {"format": RESIDUAL_FORMAT, "schema_version": SCHEMA_VERSION,
             "actor": {"obs_size": actor.obs_size, "hidden": list(actor.hidden),
                       "state_dict": {k: v.cpu() for k, v in actor.state_dict().items()}},
             "normalizer": normalizer.to_dict(), "base": base,
             "encoders_identity": encoders_identity, "library_sha256": library_sha256,
             "scenario_name": scenario_name}
    return SaveTorchAtomically(path, state)


def LoadResidual(path: str | Path) -> tuple[ResidualActor, ObservationNormalizer, dict]:
    """(ResidualActor, ObservationNormalizer, meta) from residual.pt or a folder holding it."""
    from mimictouch_drake.policies.residual.actor import ResidualActor
    from mimictouch_drake.policies.residual.observation import ObservationNormalizer

    path = Path(path)
    if path.is_dir():
        path = path / "residual.pt"
    if not path.is_file():
        raise ValueError(f"residual: {path} does not exist (train one with `mimictouch "
                         "train-residual`)")
    try:
        state = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as e:  # noqa: BLE001 - any unreadable file
        raise ValueError(f"{path}: not a residual policy file ({e})") from None
    if not isinstance(state, dict) or state.get("format") != RESIDUAL_FORMAT:
        raise ValueError(f"{path}: format: expected {RESIDUAL_FORMAT!r}")
    if state.get("schema_version") != SCHEMA_VERSION:
        raise ValueError(f"{path}: schema_version: expected {SCHEMA_VERSION}, got "
                         f"{state.get('schema_version')}")
    a = state["actor"]
    actor = ResidualActor(obs_size=a["obs_size"], hidden=tuple(a["hidden"]))
    actor.load_state_dict(a["state_dict"])
    normalizer = ObservationNormalizer.from_dict(state["normalizer"])
    if normalizer.size != actor.obs_size:
        raise ValueError(f"{path}: actor: takes {actor.obs_size} inputs, the normalization "
                         f"gives {normalizer.size}")
    meta = {k: state[k] for k in ("base", "encoders_identity", "library_sha256", "scenario_name")}
    return actor.eval(), normalizer, meta
