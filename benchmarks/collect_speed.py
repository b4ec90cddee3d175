"""Collection speed and throughput of the three demonstration sources (the paper's Table 1).

    python benchmarks/collect_speed.py [--n 5] [--processes N] [--json]

For each source (simulated human, SpaceMouse, hand guiding) it collects `n` demos on Default and
prints demos per wall-clock minute, usable trajectories per simulated hour and the usable share,
and the wall time the paper's 100-trajectory human set would take at that speed (target <= 30 min),
with the demos in `--processes` worker processes (default: one per core, as `collect`).
"""

from __future__ import annotations

import argparse
import json
import logging

import pydrake.common  # noqa: F401

from mimictouch_drake import INSERTION_SCENARIOS
from mimictouch_drake.demos.collect import PAPER_MIX, SOURCES, Collect
from mimictouch_drake.demos.human.config import HumanDemoConfig
from mimictouch_drake.scenario import LoadScenario

logging.getLogger("drake").setLevel(logging.ERROR)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=5, help="demos per source")
    parser.add_argument("--processes", type=int, help="worker processes (default: one per core)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    scenario = LoadScenario(filename=INSERTION_SCENARIOS, scenario_name="Default")
    rows = {}
    for source in SOURCES:
        report = Collect(source, scenario, scenario_name="Default", n=args.n, seed=0,
                         human=HumanDemoConfig(**PAPER_MIX), progress=False,
                         processes=args.processes).asdict()
        report["demos_per_wall_minute"] = 60.0 * report["n"] / report["wall_time_s"]
        rows[source] = report
        if not args.json:
            print(f"{source:10s} {report['demos_per_wall_minute']:5.1f} demos/wall-minute  "
                  f"{report['traj_per_hour']:5.0f} usable/sim-hour  usable "
                  f"{100 * report['usable_share']:3.0f}% ({report['usable']}/{report['n']})")
    minutes = 100 / rows["human"]["demos_per_wall_minute"]
    if args.json:
        print(json.dumps({"sources": rows, "human_100_set_wall_minutes": minutes}))
    else:
        print(f"the 100-trajectory human set: about {minutes:.1f} wall minutes (target <= 30)")


if __name__ == "__main__":
    main()
