"""Wall time of collecting simulated human demos serially and in worker processes.

    python benchmarks/collect_processes.py [--n 6] [--processes 1 2] [--library_demos 12] [--json]

For each number of processes it times `Collect("human", Default, n, usable_only=True)` and, with
`--library_demos`, `eval.shifts.HumanDemoLibrary` of that many demos (tests/test_touch_matters.py's
`library` fixture uses 12), printing the 1-minute load average before each run (the machine may be
shared), and checks that every run gave the first one's report counts and trajectories.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import tempfile
import time
from pathlib import Path

import pydrake.common  # noqa: F401

from mimictouch_drake import INSERTION_SCENARIOS
from mimictouch_drake.data.dataset import read_dataset
from mimictouch_drake.demos.collect import Collect
from mimictouch_drake.eval.shifts import HumanDemoLibrary
from mimictouch_drake.scenario import LoadScenario

logging.getLogger("drake").setLevel(logging.ERROR)


def _fingerprint(path: Path) -> list:
    """What must not depend on the number of processes: each trajectory's seed and bytes."""
    return [(t.seed, t.time.tobytes(), t.X_WE.tobytes(), t.tactile.tobytes(), t.audio.tobytes(),
             t.action.tobytes()) for t in read_dataset(path, load_raw=False)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=6, help="usable demos to collect")
    parser.add_argument("--processes", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--library_demos", type=int, default=0,
                        help="also time HumanDemoLibrary of this many demos (0: not)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    scenario = LoadScenario(filename=INSERTION_SCENARIOS, scenario_name="Default")
    rows, first = [], {}
    with tempfile.TemporaryDirectory() as tmp:
        for processes in args.processes:
            runs = {"collect": lambda folder: Collect(
                "human", scenario, scenario_name="Default", n=args.n, seed=0,
                out=folder / "demos.h5", usable_only=True, progress=False, processes=processes)}
            if args.library_demos:
                runs["library"] = lambda folder: HumanDemoLibrary(folder, args.library_demos,
                                                                  processes=processes)
            for what, run in runs.items():
                folder = Path(tmp) / f"{what}-{processes}"
                folder.mkdir()
                load = os.getloadavg()[0]
                start = time.perf_counter()
                report = run(folder)
                wall = time.perf_counter() - start
                fingerprint = _fingerprint(folder / "demos.h5")
                counts = ({k: v for k, v in report.asdict().items() if k != "wall_time_s"}
                          if what == "collect" else None)
                first.setdefault(what, (fingerprint, counts))
                same = first[what] == (fingerprint, counts)
                rows.append({"what": what, "processes": processes, "wall_s": wall,
                             "load_1min": load, "demos": len(fingerprint),
                             "same_as_first": same})
                if not args.json:
                    print(f"{what:8s} {processes} process(es): {wall:6.1f} s wall (load "
                          f"{load:.2f} before), {len(fingerprint)} demos, "
                          f"{'the same' if same else 'NOT the same'} as the first run")
    if args.json:
        print(json.dumps(rows))


if __name__ == "__main__":
    main()
