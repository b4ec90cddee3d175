"""The modality ablation (the paper's ablation table): none / T / A / T+A.

One demonstration library, four sets of weights on its inputs (w_T, w_A, w_pose): "none" is the
pose alone, "T" adds touch, "A" sound, "T+A" both. For each, the offline MSE on a noisy test set
(`eval/offline.py`, the paper's emulation of the physical environment) and the success rate of
closed-loop rollouts from the same seeds (`eval/rollouts.py`). Written as a markdown table and a
CSV, both atomically.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import TYPE_CHECKING

from mimictouch_drake.eval.offline import ABLATION_WEIGHTS
from mimictouch_drake.eval.rollouts import Evaluate
from mimictouch_drake.files import WriteAtomically
from mimictouch_drake.policies.factory import PolicySpec
from mimictouch_drake.scenario import Scenario

if TYPE_CHECKING:
    from mimictouch_drake.backends.backend import Backend


@dataclass
class AblationRow:
    modality: str
    w_tactile: float
    w_audio: float
    w_pose: float
    mse: float
    successes: int
    n: int
    success_rate: float
    ci_low: float
    ci_high: float


def AblationMarkdown(rows: list[AblationRow], *, scenario_name: str, seed: int) -> str:
    lines = [f"Modality ablation on `{scenario_name}`: offline MSE on the noisy test set (lower "
             f"is better) and closed-loop success over rollouts from seeds {seed} .. "
             f"{seed + rows[0].n - 1} (95% Wilson interval).", "",
             "| Modality | w_T | w_A | w_pose | MSE | Success | 95% interval |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r.modality} | {r.w_tactile:g} | {r.w_audio:g} | {r.w_pose:g} | "
                     f"{r.mse:.4f} | {r.successes}/{r.n} ({100 * r.success_rate:.0f}%) | "
                     f"{100 * r.ci_low:.0f}-{100 * r.ci_high:.0f}% |")
    return "\n".join(lines) + "\n"


def AblationCsv(rows: list[AblationRow]) -> str:
    out = io.StringIO()
    writer = csv.DictWriter(out, fieldnames=[f.name for f in fields(AblationRow)])
    writer.writeheader()
    for r in rows:
        writer.writerow(asdict(r))
    return out.getvalue()


def RunAblation(scenario: Scenario, *, scenario_name: str, library: str, encoders: str,
                test: str, n: int, seed: int, out_dir: Path | str,
                processes: int | None = None, settings: Sequence[str] = tuple(ABLATION_WEIGHTS),
                progress: bool = True, backend: Backend | None = None) -> list[AblationRow]:
    """Each setting's MSE and rollouts (on `backend`, default worker processes here); writes
    `ablation.md`, `ablation.csv` and each setting's rollout outcomes (`rollouts_<setting>.csv`)
    into `out_dir`."""
    from mimictouch_drake.data.dataset import read_successful
    from mimictouch_drake.eval.offline import offline_mse
    from mimictouch_drake.policies.factory import LoadEncoders
    from mimictouch_drake.policies.knn.library import DemoLibrary

    unknown = [s for s in settings if s not in ABLATION_WEIGHTS]
    if unknown or not settings:
        raise ValueError(f"settings: expected some of {list(ABLATION_WEIGHTS)}, got "
                         f"{list(settings)}")
    for name, path in (("library", library), ("test", test)):
        if not Path(path).is_file():
            raise ValueError(f"{name} file {path} does not exist")
    out_dir = Path(out_dir)
    enc = LoadEncoders(encoders)
    mse = offline_mse(DemoLibrary.load(library, encoders=enc), read_successful(test)[1],
                      enc, weights={name: ABLATION_WEIGHTS[name] for name in settings}, seed=seed)
    rows = []
    for name in settings:
        weights = ABLATION_WEIGHTS[name]
        spec = PolicySpec("knn", library=str(library), encoders=encoders, weights=weights)
        evaluation = Evaluate(scenario, spec, n=n, seed=seed, processes=processes,
                              csv_path=out_dir / f"rollouts_{name.replace('+', '')}.csv",
                              progress=progress, backend=backend)
        summary = evaluation.summary()
        rows.append(AblationRow(name, *weights, mse=float(mse[name]),
                                successes=summary["successes"],
                                n=summary["n"], success_rate=summary["success_rate"],
                                ci_low=summary["ci_low"], ci_high=summary["ci_high"]))
    WriteAtomically(out_dir / "ablation.md",
                    AblationMarkdown(rows, scenario_name=scenario_name, seed=seed).encode())
    WriteAtomically(out_dir / "ablation.csv", AblationCsv(rows).encode())
    return rows
