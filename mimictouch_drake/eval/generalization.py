"""The paper's generalization table (Table 2), zero-shot from policies trained on the nominal hole.

Eight columns, each one or more settings (named scenarios of `diagrams/insertion.yaml`), with the
paper's rollout counts (appendix "Generalization Setting"):

  Shift       the hole moved 8 mm in +x, -x, +y and -y, 10 rollouts each (40)
  Tilt 10     the hole tilted 10 degrees about y, leaning toward +x and toward -x, 25 each
  Tilt 20     the same at 20 degrees
  Two-stage   the flared two-stage hole, 25
  Rigid       the packing box with rigid pens, 25
  Soft        the packing box with tissue and sponge (compliant hydroelastic boxes), 25
  Assem (I)   the threaded leg into the tabletop's threaded hole, insertion only, 25
  Assem       insertion followed by the paper's 120-degree screwing script: NOT SIMULATED here
              (`ASSEMBLY_SCREWING_NOT_SIMULATED` says why); the table prints the reason, never a
              number

`EvaluateGeneralization` rolls each policy out in every setting of the chosen columns from the
same seeds (rollout i of a setting starts from seed + i for every policy), through
`rollouts.EvaluateSettings`, so each (policy, setting) has a resumable CSV in `out`.
`GeneralizationTable` renders the markdown table: k/n with the rate and its 95% Wilson interval
per cell, the paper's number beside ours.

The reference row "scripted, told the true hole pose" is the scripted insertion run in each
setting's scenario with its `script` section set to the fixture's true pose (`TruePoseScript`):
a real policy run, not an assumption. A "scripted" PolicySpec is told the true pose unless
`tell_scripted_true_pose=False` (then it believes the Default hole, as everywhere else).
"""

from __future__ import annotations

import copy
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from mimictouch_drake import INSERTION_SCENARIOS
from mimictouch_drake.eval.rollouts import EvaluateSettings, Evaluation
from mimictouch_drake.policies.factory import PolicySpec
from mimictouch_drake.scenario import LoadScenario, Scenario
from mimictouch_drake.statistics import WilsonInterval
from mimictouch_drake.world import FIXTURES

if TYPE_CHECKING:
    from mimictouch_drake.backends.backend import Backend

__all__ = ["ASSEMBLY_SCREWING_NOT_SIMULATED", "COLUMNS", "Column", "EvaluateGeneralization",
           "GeneralizationResults", "GeneralizationTable", "PAPER_TABLE", "ROW_LABELS", "Setting",
           "TruePoseScript"]


@dataclass(frozen=True)
class Setting:
    """One setting of a column: a named scenario (plus overrides) and the paper's rollouts."""

    key: str  # names its CSVs: <policy>_<key>.csv
    scenario_name: str  # in the scenario file
    n: int  # the paper's rollouts in this setting
    scenario_text: str = "{}"  # YAML overrides on top of the named scenario
    label: str = ""  # e.g. "+x", for the per-setting breakdown


@dataclass(frozen=True)
class Column:
    """One column of the paper's Table 2: its header there and the settings pooled into it."""

    name: str
    settings: tuple[Setting, ...] = ()
    not_simulated: str | None = None  # why the column has no rollouts (None: it has)

    @property
    def n(self) -> int:
        return sum(s.n for s in self.settings)


# Why the "Assem" column (insertion, then the paper's 120-degree screwing script) is not simulated.
ASSEMBLY_SCREWING_NOT_SIMULATED = (
    "not simulated: the leg model (models/pegs/peg_threaded.sdf) has no external thread; its "
    "threaded section is a smooth cylinder of radius 8.5 mm, 0.5 mm inside the crest (r 9 mm) of "
    "the tabletop's helical ridge (models/fixtures/threaded_hole.sdf), so (by these dimensions) "
    "turning it 120 degrees can neither engage the thread nor be drawn in by it, and the paper's "
    "verdict (the leg tightened by the script) cannot be judged")

_SHIFTS = (("shift_px", "Shift", "+x"), ("shift_mx", "ShiftMinusX", "-x"),
           ("shift_py", "ShiftPlusY", "+y"), ("shift_my", "ShiftMinusY", "-y"))

# The paper's appendix "Generalization Setting": 10 rollouts per Shift direction, 25 per tilt
# direction (+/-x), 25 for each of the others. (Its Table 2 prints the tilt columns out of 25,
# while the appendix says 50 per tilt angle: we run the appendix's 25 per sign.)
COLUMNS: tuple[Column, ...] = (
    Column("Shift", tuple(Setting(key, name, 10, label=label) for key, name, label in _SHIFTS)),
    Column("Tilt 10", (Setting("tilt10_px", "Tilt10", 25, label="+x"),
                       Setting("tilt10_mx", "Tilt10Minus", 25, label="-x"))),
    Column("Tilt 20", (Setting("tilt20_px", "Tilt20", 25, label="+x"),
                       Setting("tilt20_mx", "Tilt20Minus", 25, label="-x"))),
    Column("Two-stage", (Setting("two_stage", "TwoStage", 25),)),
    Column("Rigid", (Setting("rigid", "Rigid", 25),)),
    Column("Soft", (Setting("soft", "Soft", 25),)),
    Column("Assem (I)", (Setting("assembly", "Assembly", 25),)),
    Column("Assem", not_simulated=ASSEMBLY_SCREWING_NOT_SIMULATED),
)

# The paper's Table 2 ("Task success rate for each generalization task"), as printed: rows
# Openloop and MimicTouch, successes/rollouts. Its Assem column counts the assemblies over all 25
# attempts. The paper has no kNN-only or scripted row.
PAPER_TABLE: dict[str, dict[str, tuple[int, int]]] = {
    "openloop": {"Shift": (24, 40), "Tilt 10": (14, 25), "Tilt 20": (10, 25),
                 "Two-stage": (13, 25), "Rigid": (13, 25), "Soft": (9, 25),
                 "Assem (I)": (8, 25), "Assem": (3, 25)},
    "residual": {"Shift": (37, 40), "Tilt 10": (23, 25), "Tilt 20": (20, 25),
                 "Two-stage": (22, 25), "Rigid": (20, 25), "Soft": (16, 25),
                 "Assem (I)": (19, 25), "Assem": (13, 25)},
}

# Row labels of the policies this project names; other keys print as themselves.
ROW_LABELS = {"openloop": "Open-loop", "knn": "kNN",
              "residual": "kNN + residual (MimicTouch)",
              "scripted": "Scripted, told the true hole pose (reference)"}

_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")


def TruePoseScript(scenario: Scenario) -> Scenario:
    """A copy of `scenario` whose scripted insertion is told the fixture's true pose (position and
    tilt): it approaches and inserts along the true hole axis. The insert depth stays the
    scenario's (the scenario file sets the fixtures' own, e.g. Assembly's 22 mm); one that could
    not reach the success depth, or that runs past the hole's bottom, is an error."""
    s = copy.deepcopy(scenario)
    s.script.hole_translation = [float(x) for x in s.fixture.translation]
    s.script.hole_rpy_deg = [float(x) for x in s.fixture.rpy_deg]
    depth = FIXTURES[s.fixture.name].hole_depth
    if not s.fixture.success_depth <= s.script.insert_depth <= depth:
        raise ValueError(
            f"TruePoseScript: script.insert_depth {s.script.insert_depth} m must be between "
            f"fixture.success_depth {s.fixture.success_depth} m and the depth of fixture "
            f"'{s.fixture.name}' ({depth} m)")
    s.validate()
    return s


@dataclass
class GeneralizationResults:
    """{policy: {setting key: Evaluation}} of the columns run, and where their CSVs are."""

    columns: tuple[Column, ...]
    evaluations: dict[str, dict[str, Evaluation]]
    csv_paths: dict[str, dict[str, list[Path]]] = field(default_factory=dict)
    seed: int = 0

    def cell(self, policy: str, column: str) -> dict | None:
        """The pooled summary of one cell (None for a column that is not simulated)."""
        col = _ColumnByName(self.columns, column)
        if col.not_simulated is not None:
            return None
        outcomes = [o for s in col.settings for o in self.evaluations[policy][s.key].outcomes]
        return _Summary(sum(o.success for o in outcomes), len(outcomes))


def _Summary(k: int, n: int) -> dict:
    low, high = WilsonInterval(k, n)
    return {"successes": k, "n": n, "success_rate": k / n, "ci_low": low, "ci_high": high}


def _ColumnByName(columns: Sequence[Column], name: str) -> Column:
    for c in columns:
        if c.name == name:
            return c
    raise ValueError(f"columns: no column '{name}'; expected one of {[c.name for c in columns]}")


def _Split(n: int, parts: int) -> list[int]:
    """n as `parts` near-equal counts, the first ones taking the remainder (some 0 if n < parts)."""
    base, extra = divmod(n, parts)
    return [base + (i < extra) for i in range(parts)]


def _Counts(columns: Sequence[Column], n_per_column) -> dict[str, int]:
    """Rollouts per setting key: the paper's, or each column's n split across its settings."""
    counts = {}
    for col in columns:
        if not col.settings:
            continue  # not simulated: no rollouts to count (nor to split)
        if n_per_column is None:
            counts.update({s.key: s.n for s in col.settings})
            continue
        n = n_per_column.get(col.name) if isinstance(n_per_column, Mapping) else n_per_column
        if n is None:
            counts.update({s.key: s.n for s in col.settings})
            continue
        if isinstance(n, bool) or not isinstance(n, int) or n <= 0:
            raise ValueError(f"n_per_column: the rollouts of column '{col.name}' must be a "
                             f"positive integer, got {n!r}")
        parts = len(col.settings)
        counts.update({s.key: m for s, m in zip(col.settings, _Split(max(n, parts), parts))})
    return counts


def _Specs(name: str, value) -> list[PolicySpec]:
    specs = [value] if isinstance(value, PolicySpec) else list(value) \
        if isinstance(value, Sequence) and not isinstance(value, str) else None
    if not specs or not all(isinstance(s, PolicySpec) for s in specs):
        raise ValueError(f"policies['{name}']: expected a PolicySpec or a non-empty list of them "
                         f"(a row pooled from several, e.g. open-loop replays of five demos), "
                         f"got {value!r}")
    for s in specs:
        s.validate()
    return specs


def EvaluateGeneralization(policies: Mapping[str, PolicySpec | Sequence[PolicySpec]], *,
                           out: Path | str, seed: int,
                           n_per_column: int | Mapping[str, int] | None = None,
                           processes: int | None = None, backend: Backend | None = None,
                           columns: Sequence[str] | None = None,
                           scenario_file: Path | str = INSERTION_SCENARIOS,
                           tell_scripted_true_pose: bool = True,
                           progress: bool = False) -> GeneralizationResults:
    """Rolls every policy out in every setting of `columns` (names of COLUMNS; default all) with
    seeds seed, seed + 1, ... per setting, the same for every policy, and returns the results for
    `GeneralizationTable`.

    `policies`: {row key: PolicySpec}, or a list of PolicySpecs for a row pooled from several
    (the setting's seeds split into consecutive blocks, one per spec: the paper's open-loop row
    replays five demos five times each). `n_per_column`: None for the paper's counts, or the
    rollouts per column (an int for all, or {column: int}) split as evenly as possible across the
    column's settings, each getting at least one. Each (policy, setting) writes
    `out/<policy>_<setting>.csv` (`out/<policy>-<i>_<setting>.csv` for a pooled row's i-th spec)
    and resumes from it (`rollouts.EvaluateSettings`). A "scripted" spec runs in
    `TruePoseScript` scenarios unless `tell_scripted_true_pose` is False."""
    if not policies:
        raise ValueError("policies: expected at least one {name: PolicySpec}")
    for name in policies:
        if not isinstance(name, str) or not _NAME.match(name):
            raise ValueError(f"policies: the row key {name!r} must be letters, digits, '_', '-' "
                             "or '.' (it names CSV files)")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed: must be an integer >= 0, got {seed!r}")
    if columns is None:
        chosen = COLUMNS
    else:
        if isinstance(columns, str):
            raise ValueError(f"columns: expected a list of column names, got the string "
                             f"{columns!r}")
        chosen = tuple(_ColumnByName(COLUMNS, c) for c in columns)
    if isinstance(n_per_column, Mapping):
        unknown = sorted(set(n_per_column) - {c.name for c in COLUMNS})
        if unknown:
            raise ValueError(f"n_per_column: {unknown} are not columns; expected among "
                             f"{[c.name for c in COLUMNS]}")
    counts = _Counts(chosen, n_per_column)
    settings = [s for c in chosen for s in c.settings]
    believed = {s.key: LoadScenario(filename=scenario_file, scenario_name=s.scenario_name,
                                    scenario_text=s.scenario_text) for s in settings}
    told = {key: TruePoseScript(s) for key, s in believed.items()}
    out = Path(out)
    results = GeneralizationResults(chosen, {}, {}, seed)
    for name, value in policies.items():
        specs = _Specs(name, value)
        by_setting: dict[str, list[Evaluation]] = {s.key: [] for s in settings}
        paths: dict[str, list[Path]] = {s.key: [] for s in settings}
        for i, spec in enumerate(specs):
            scenarios = told if spec.kind == "scripted" and tell_scripted_true_pose else believed
            tag = name if len(specs) == 1 else f"{name}-{i}"
            # spec i takes the i-th consecutive block of each setting's seeds; the settings whose
            # block starts at the same seed run in one pool of workers
            groups: dict[int, dict[str, int]] = {}
            for s in settings:
                blocks = _Split(counts[s.key], len(specs))
                if blocks[i]:
                    groups.setdefault(seed + sum(blocks[:i]), {})[s.key] = blocks[i]
            for first, n_by_key in groups.items():
                csv_by_key = {key: out / f"{tag}_{key}.csv" for key in n_by_key}
                evaluations = EvaluateSettings(
                    {key: scenarios[key] for key in n_by_key}, spec, n=n_by_key, seed=first,
                    processes=processes, csv_paths=csv_by_key, progress=progress,
                    backend=backend)
                for key, evaluation in evaluations.items():
                    by_setting[key].append(evaluation)
                    paths[key].append(csv_by_key[key])
        results.evaluations[name] = {
            key: Evaluation([o for e in parts for o in e.outcomes],
                            sum(e.wall_time_s for e in parts),
                            retried=sorted(x for e in parts for x in e.retried))
            for key, parts in by_setting.items()}
        results.csv_paths[name] = paths
    return results


def _PaperCell(paper: Mapping, policy: str, column: str) -> str:
    k_n = paper.get(policy, {}).get(column)
    if k_n is None:
        return "-"
    k, n = k_n
    return f"{k}/{n} ({100 * k / n:.0f}%)"


def _Cell(summary: dict) -> str:
    return (f"{summary['successes']}/{summary['n']} ({100 * summary['success_rate']:.0f}%, "
            f"95% {100 * summary['ci_low']:.0f}-{100 * summary['ci_high']:.0f}%)")


def GeneralizationTable(results: GeneralizationResults,
                        paper: Mapping[str, Mapping[str, tuple[int, int]]] = PAPER_TABLE,
                        labels: Mapping[str, str] = ROW_LABELS) -> str:
    """The markdown table: one row per policy, one column per Table-2 column; each cell our k/n
    (rate, 95% Wilson interval) with the paper's number beside it where the paper has one; a
    column that is not simulated says so (its reason below the table); then each cell split by
    setting (e.g. the four Shift directions)."""
    cols = results.columns
    header = "| Policy | " + " | ".join(c.name for c in cols) + " |"
    lines = [header, "|---" * (1 + len(cols)) + "|"]
    notes: list[str] = []
    for policy in results.evaluations:
        cells = []
        for c in cols:
            ours = ("not simulated" if c.not_simulated is not None
                    else _Cell(results.cell(policy, c.name)))
            theirs = _PaperCell(paper, policy, c.name)
            cells.append(ours if theirs == "-" else f"{ours}; paper {theirs}")
        lines.append(f"| {labels.get(policy, policy)} | " + " | ".join(cells) + " |")
    for c in cols:
        if c.not_simulated is not None:
            notes.append(f"- {c.name}: {c.not_simulated}.")
    simulated = [c for c in cols if c.not_simulated is None]
    lines += ["", f"Rollout seeds {results.seed}, {results.seed + 1}, ... in each setting, the "
              "same for every policy; zero-shot from the nominal hole. The paper's Table 2 "
              "numbers are its Openloop and MimicTouch rows; it has no kNN-only or scripted "
              "row. It prints the tilt columns out of 25 where its appendix says 25 per tilt "
              "direction: we run 25 per direction.", *notes]
    split = [c for c in simulated if len(c.settings) > 1]
    if split:
        lines += ["", "By setting:", "",
                  "| Policy | " + " | ".join(f"{c.name} {s.label or s.key}" for c in split
                                             for s in c.settings) + " |",
                  "|---" * (1 + sum(len(c.settings) for c in split)) + "|"]
        for policy, by_setting in results.evaluations.items():
            cells = [f"{by_setting[s.key].successes}/{by_setting[s.key].n}"
                     for c in split for s in c.settings]
            lines.append(f"| {labels.get(policy, policy)} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"

