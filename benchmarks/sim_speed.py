"""Real-time factor of the scripted insertion, for every scenario of diagrams/insertion.yaml.

    python benchmarks/sim_speed.py [--scenarios Default Shift ...] [--json]

Each scenario runs one full episode of `controller.max_actions` actions (not stopping at success),
so the figures compare like with like. Target: >= 1.0x real time on Default on a 2-core machine.
"""

from __future__ import annotations

import argparse
import json
import logging

import pydrake.common  # noqa: F401
from pydrake.common.yaml import yaml_load

from mimictouch_drake import INSERTION_SCENARIOS
from mimictouch_drake.scenario import LoadScenario
from mimictouch_drake.simulation import InsertionEpisode

logging.getLogger("drake").setLevel(logging.ERROR)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    scenario_file = INSERTION_SCENARIOS
    parser.add_argument("--scenarios", nargs="*", default=list(yaml_load(filename=str(scenario_file))))
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    rows = []
    for name in args.scenarios:
        scenario = LoadScenario(filename=scenario_file, scenario_name=name)
        duration = scenario.controller.max_actions / scenario.controller.policy_rate
        result = InsertionEpisode(scenario).run(duration=duration)
        rows.append({"scenario": name, "realtime_factor": round(result.realtime_factor, 3),
                     "sim_time_s": round(result.sim_time_s, 3),
                     "wall_time_s": round(result.wall_time_s, 3),
                     "success": result.outcome.success,
                     "peg_depth_m": round(result.outcome.peg_depth_m, 4)})
        if not args.json:
            r = rows[-1]
            print(f"{name:10s} {r['realtime_factor']:6.2f}x real time  ({r['sim_time_s']:.2f} s sim in "
                  f"{r['wall_time_s']:.2f} s wall)  success={r['success']} depth={r['peg_depth_m'] * 1000:.1f} mm")
    if args.json:
        print(json.dumps(rows))


if __name__ == "__main__":
    main()
