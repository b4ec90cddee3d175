"""The paper's Shift protocol: the hole moved 8 mm in each of +x, -x, +y and -y (the scenarios of
`scenario.SHIFT_SCENARIOS`), a policy rolled out over the same seeds in each; and the small
library of simulated human demos on the nominal hole that the tests and benchmarks evaluate.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from mimictouch_drake import INSERTION_SCENARIOS
from mimictouch_drake.eval.rollouts import EvaluateSettings, Evaluation
from mimictouch_drake.policies.factory import PolicySpec
from mimictouch_drake.scenario import LoadScenario
from mimictouch_drake.world import SHIFT_SCENARIOS

if TYPE_CHECKING:
    from mimictouch_drake.backends.backend import Backend
    from mimictouch_drake.learning.encoders import Encoders


def EvaluateShifts(spec: PolicySpec, *, n: int, seed: int,
                   directions: Sequence[str] = tuple(SHIFT_SCENARIOS),
                   scenario_file: Path | str = INSERTION_SCENARIOS, processes: int | None = None,
                   progress: bool = False,
                   csv_paths: Mapping[str, Path | str] | None = None,
                   backend: Backend | None = None) -> dict[str, Evaluation]:
    """{direction: Evaluation} of `spec` with rollout seeds seed .. seed + n - 1 in each of
    `directions` (keys of SHIFT_SCENARIOS), all in one pool of workers on `backend` (default:
    worker processes here); with `csv_paths` ({direction: file}), each direction's outcomes are
    written there and an interrupted run resumes (`EvaluateSettings`)."""
    unknown = [d for d in directions if d not in SHIFT_SCENARIOS]
    if unknown:
        raise ValueError(f"directions: {unknown} not among {list(SHIFT_SCENARIOS)}")
    return EvaluateSettings(
        {d: LoadScenario(filename=scenario_file, scenario_name=SHIFT_SCENARIOS[d])
         for d in directions}, spec, n=n, seed=seed, processes=processes, csv_paths=csv_paths,
        progress=progress, backend=backend)


def HumanDemoLibrary(folder: Path | str, demos: int, *,
                     scenario_file: Path | str = INSERTION_SCENARIOS,
                     seed: int = 0, processes: int | None = None,
                     backend: Backend | None = None) -> tuple[Path, Path, Encoders]:
    """(library file, demos file, encoders) in `folder`: the first `demos` successful simulated
    human demos on Default (seeds seed, seed + 1, ...), keyed by random cpu-profile encoders
    (seed 0), as the paper's library is built from good demos on the nominal hole. The demos
    run as `Collect` runs them, in `processes` workers of `backend` (default: one worker process
    per core here); the library is the same whatever the number."""
    from mimictouch_drake.data.dataset import read_successful
    from mimictouch_drake.demos.collect import Collect
    from mimictouch_drake.learning.encoders import Encoders
    from mimictouch_drake.policies.knn.library import DemoLibrary

    folder = Path(folder)
    nominal = LoadScenario(filename=scenario_file, scenario_name="Default")
    demos_path = folder / "demos.h5"
    Collect("human", nominal, scenario_name="Default", n=demos, seed=seed, out=demos_path,
            usable_only=True, progress=False, processes=processes, backend=backend)
    _, good, total = read_successful(demos_path)
    if len(good) != demos:
        raise RuntimeError(f"{demos_path}: {len(good)} of {total} usable demos succeeded, "
                           f"{demos} wanted")
    encoders = Encoders.random(profile="cpu", seed=0)
    library_path = folder / "library.npz"
    DemoLibrary.build(good, encoders).save(library_path)
    return library_path, demos_path, encoders
