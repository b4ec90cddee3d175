"""PolicySpec -> a policy System: what a rollout worker needs to build its policy.

A `PolicySpec` is plain strings and numbers (it pickles into worker processes); `MakePolicy`
builds the policy it names for one rollout, loading the library, encoders or demonstration once
per process. `LoadEncoders` reads an encoder checkpoint directory, or makes random encoders for
"random-<profile>-<seed>".
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from pydrake.systems.framework import System

from mimictouch_drake.scenario import Scenario

if TYPE_CHECKING:  # torch is imported only when encoders are loaded
    from mimictouch_drake.learning.encoders import Encoders

POLICIES = ("knn", "openloop", "scripted", "residual", "mulsa")


@dataclass(frozen=True)
class PolicySpec:
    """What a worker needs to build one rollout's policy; plain strings, so it pickles.

    kind "knn": `library` (a DemoLibrary file) and `encoders` (a checkpoint directory, or
    "random-<profile>-<seed>" for randomly initialized encoders) and optionally `weights`
    ((w_T, w_A, w_pose), replacing the library's own: the modality ablation); "openloop":
    `demo` (a dataset file) and `demo_index` (which trajectory's actions to replay);
    "scripted": the scripted insertion, which believes the hole is where the scenario's script
    says; "residual": `residual` (a `train-residual` folder or its residual.pt) on top of its
    base, the kNN policy of `library` and `encoders` (or the scripted insertion, with `encoders`);
    "mulsa": `mulsa` (a `train-mulsa` folder or its mulsa.pt) and the `encoders` it was trained
    on.
    """

    kind: str
    library: str | None = None
    encoders: str | None = None
    demo: str | None = None
    demo_index: int = 0
    weights: tuple[float, float, float] | None = None
    residual: str | None = None
    mulsa: str | None = None

    def validate(self) -> None:
        if self.kind not in POLICIES:
            raise ValueError(f"policy: expected one of {list(POLICIES)}, got '{self.kind}'")
        if self.kind == "knn" and not (self.library and self.encoders):
            raise ValueError("policy knn: needs a library file (--library) and the encoders it "
                             "was built with (--encoders)")
        if self.kind == "openloop":
            if not self.demo:
                raise ValueError("policy openloop: needs a demonstration dataset (--demo)")
            if self.demo_index < 0:
                raise ValueError(f"policy openloop: demo_index must be >= 0, got {self.demo_index}")
        if self.kind == "residual":
            if not self.residual or not self.encoders:
                raise ValueError("policy residual: needs the trained residual (--residual) and "
                                 "the encoders (--encoders; and --library for a kNN base)")
            if self.library and not Path(self.library).is_file():
                raise ValueError(f"policy residual: library file {self.library} does not exist")
        if self.kind == "mulsa":
            if not self.mulsa or not self.encoders:
                raise ValueError("policy mulsa: needs the trained MULSA (--mulsa, a train-mulsa "
                                 "folder or its mulsa.pt) and the encoders it was trained on "
                                 "(--encoders)")
            if not Path(self.mulsa).exists():
                raise ValueError(f"policy mulsa: {self.mulsa} does not exist")
        if self.kind == "knn" and not Path(self.library).is_file():
            raise ValueError(f"policy knn: library file {self.library} does not exist")
        if self.kind == "openloop" and not Path(self.demo).is_file():
            raise ValueError(f"policy openloop: demonstration file {self.demo} does not exist")


# Per process: what the policies' files hold, loaded once (keyed by path and modification time).
_loaded: dict = {}


def LoadEncoders(encoders: str) -> Encoders:
    """Encoders from a checkpoint directory, or random ones for "random-<profile>-<seed>"."""
    from mimictouch_drake.learning.encoders import Encoders

    if encoders.startswith("random-") and not Path(encoders).exists():
        parts = encoders.split("-")
        if len(parts) != 3 or not parts[2].isdigit():
            raise ValueError(f"encoders '{encoders}': expected a checkpoint directory or "
                             "random-<profile>-<seed>")
        return Encoders.random(profile=parts[1], seed=int(parts[2]))
    return Encoders.load(encoders)


def MakePolicy(spec: PolicySpec, scenario: Scenario) -> System | None:
    """A new policy system for one rollout (None: the controller's scripted insertion)."""
    if spec.kind == "scripted":
        return None
    if spec.kind == "residual":
        meta = _LoadedResidual(spec)[2]
        if meta["base"] == "scripted":
            return None
        if not spec.library:
            raise ValueError(f"policy residual: {spec.residual} was trained on the kNN policy; "
                             "give its --library")
        return MakePolicy(PolicySpec("knn", library=spec.library, encoders=spec.encoders),
                          scenario)
    if spec.kind == "openloop":
        from mimictouch_drake.policies.open_loop import OpenLoopPolicy

        key = ("openloop", spec.demo, os.path.getmtime(spec.demo), spec.demo_index)
        if key not in _loaded:
            from mimictouch_drake.data.dataset import read_dataset

            trajectories = read_dataset(spec.demo, load_raw=False)
            if spec.demo_index >= len(trajectories):
                raise ValueError(f"{spec.demo}: holds {len(trajectories)} trajectories; there is "
                                 f"no demo_index {spec.demo_index}")
            _loaded[key] = trajectories[spec.demo_index]
        return OpenLoopPolicy.FromTrajectory(_loaded[key], rate=scenario.controller.policy_rate)
    if spec.kind == "mulsa":
        return _MakeMulsa(spec, scenario)
    from mimictouch_drake.policies.knn.library import DemoLibrary
    from mimictouch_drake.policies.knn.system import MakeKnnPolicy

    key = ("knn", spec.library, os.path.getmtime(spec.library), spec.encoders)
    if key not in _loaded:
        encoders = LoadEncoders(spec.encoders)
        _loaded[key] = (DemoLibrary.load(spec.library, encoders=encoders), encoders)
    library, encoders = _loaded[key]
    if spec.weights is not None:
        library = library.with_weights(spec.weights)
    return MakeKnnPolicy(library, encoders, rate=scenario.controller.policy_rate)


def _MakeMulsa(spec: PolicySpec, scenario: Scenario) -> System:
    from mimictouch_drake.policies.mulsa.predictor import MODEL_FILE, MulsaPredictor
    from mimictouch_drake.policies.mulsa.system import MakeMulsaPolicy

    path = Path(spec.mulsa)
    path = path / MODEL_FILE if path.is_dir() else path
    key = ("mulsa", str(path), os.path.getmtime(path) if path.exists() else 0, spec.encoders)
    if key not in _loaded:
        encoders = LoadEncoders(spec.encoders)
        _loaded[key] = (MulsaPredictor.load(path, encoders=encoders), encoders)
    predictor, encoders = _loaded[key]
    return MakeMulsaPolicy(predictor, encoders, rate=scenario.controller.policy_rate)


def _LoadedResidual(spec: PolicySpec):
    from mimictouch_drake.policies.residual.file import LoadResidual

    path = Path(spec.residual)
    path = path / "residual.pt" if path.is_dir() else path
    key = ("residual", str(path), os.path.getmtime(path) if path.exists() else 0)
    if key not in _loaded:
        _loaded[key] = LoadResidual(path)
    return _loaded[key]


def MakeResidual(spec: PolicySpec, scenario: Scenario) -> System | None:
    """The residual policy system of a "residual" spec, for `MakeController`'s `residual`
    (None for the other kinds)."""
    if spec.kind != "residual":
        return None
    from mimictouch_drake.policies.residual.system import MakeResidualWithEncoders, ResidualPolicy

    actor, normalizer, meta = _LoadedResidual(spec)
    encoders = LoadEncoders(spec.encoders)
    if meta["encoders_identity"] != encoders.identity:
        raise ValueError(f"policy residual: {spec.residual} was trained with encoders "
                         f"{meta['encoders_identity']!r}, not {encoders.identity!r}")
    residual = ResidualPolicy(normalizer=normalizer, actor=actor,
                              rate=scenario.controller.policy_rate)
    return residual if meta["base"] == "knn" else MakeResidualWithEncoders(residual, encoders)
