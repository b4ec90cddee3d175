"""The sim-as-hardware bench: LCM round-trip latency of command to status, and its real-time
factor against the direct simulation.

    python benchmarks/hardware_bench.py [--scenario_name Default] [--json]

Latency, two ways: in simulated time, from a command's utime (when the hardware station sent it
on PANDA_COMMAND) to the first PANDA_STATUS whose joint_position_desired is that command (the
sim driver applied it and reported it); and in wall-clock time, one command -> status exchange
of the Python messages through memq:// (encode, publish, dispatch, decode, both ways), without
the simulation. The real-time factors run the scripted insertion for the whole episode
(`controller.max_actions` actions), direct and through the bench.
"""

from __future__ import annotations

import argparse
import json
import logging
import time

import numpy as np
import pydrake.common  # noqa: F401
from drake import lcmt_panda_command, lcmt_panda_status

from mimictouch_drake import INSERTION_SCENARIOS
from mimictouch_drake.bench.episode import BenchEpisode
from mimictouch_drake.hardware.lcm_bus import MakeLcm
from mimictouch_drake.hardware.panda_command_guard import PandaPositionCommand
from mimictouch_drake.scenario import LoadScenario
from mimictouch_drake.simulation import InsertionEpisode

logging.getLogger("drake").setLevel(logging.ERROR)


def simulated_latency(scenario, duration: float) -> dict:
    episode = BenchEpisode(scenario)
    lcm = episode.diagram.get_lcm()
    commands, statuses = [], []
    lcm.Subscribe("PANDA_COMMAND", lambda d: commands.append(lcmt_panda_command.decode(d)))
    lcm.Subscribe("PANDA_STATUS", lambda d: statuses.append(lcmt_panda_status.decode(d)))
    result = episode.run(duration=duration)
    latencies = []
    for command in commands:
        for status in statuses:
            if status.utime >= command.utime and np.array_equal(
                    status.joint_position_desired, command.joint_position):
                latencies.append((status.utime - command.utime) * 1e-3)
                break
    lat = np.array(latencies)
    return {"commands": len(commands), "statuses": len(statuses), "matched": len(lat),
            "latency_ms_mean": round(float(lat.mean()), 3),
            "latency_ms_median": round(float(np.median(lat)), 3),
            "latency_ms_max": round(float(lat.max()), 3),
            "bench_realtime_factor": round(result.realtime_factor, 3),
            "bench_success": result.outcome.success}


def wall_round_trip(count: int = 5000) -> dict:
    lcm = MakeLcm("memq://")
    got = {}
    status = lcmt_panda_status()
    status.num_joints = 7
    for name in ("joint_position", "joint_position_desired", "joint_velocity",
                 "joint_velocity_desired", "joint_acceleration_desired", "joint_torque",
                 "joint_torque_desired", "joint_torque_external"):
        setattr(status, name, [0.0] * 7)

    def on_command(data):  # the driver's side: decode, answer with a status
        command = lcmt_panda_command.decode(data)
        status.utime = command.utime
        status.joint_position_desired = command.joint_position
        lcm.Publish("PANDA_STATUS", status.encode())

    lcm.Subscribe("PANDA_COMMAND", on_command)
    lcm.Subscribe("PANDA_STATUS", lambda data: got.__setitem__("s", lcmt_panda_status.decode(data)))
    q = np.linspace(-1, 1, 7)
    times = []
    for i in range(count):
        start = time.perf_counter()
        lcm.Publish("PANDA_COMMAND", PandaPositionCommand(q, i).encode())
        while got.get("s") is None or got["s"].utime != i:
            lcm.HandleSubscriptions(0)
        times.append(time.perf_counter() - start)
    t = np.array(times) * 1e6
    return {"wall_round_trip_us_median": round(float(np.median(t)), 1),
            "wall_round_trip_us_p99": round(float(np.percentile(t, 99)), 1)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario_name", default="Default")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    scenario = LoadScenario(filename=INSERTION_SCENARIOS,
                            scenario_name=args.scenario_name)
    duration = scenario.controller.max_actions / scenario.controller.policy_rate
    direct = InsertionEpisode(scenario).run(duration=duration)
    row = {"scenario": args.scenario_name, "sim_time_s": round(duration, 3),
           "direct_realtime_factor": round(direct.realtime_factor, 3)}
    row.update(simulated_latency(scenario, duration))
    row["bench_vs_direct"] = round(row["bench_realtime_factor"] / row["direct_realtime_factor"], 3)
    row.update(wall_round_trip())
    if args.json:
        print(json.dumps(row))
        return
    print(f"{row['scenario']}: {row['sim_time_s']:.2f} s simulated")
    print(f"  command -> status latency (simulated time): mean {row['latency_ms_mean']:.2f} ms, "
          f"median {row['latency_ms_median']:.2f} ms, max {row['latency_ms_max']:.2f} ms "
          f"({row['matched']} of {row['commands']} commands; {row['statuses']} statuses)")
    print(f"  command -> status round trip through memq (wall clock, messages only): median "
          f"{row['wall_round_trip_us_median']:.1f} us, p99 {row['wall_round_trip_us_p99']:.1f} us")
    print(f"  real-time factor: direct {row['direct_realtime_factor']:.2f}x, bench "
          f"{row['bench_realtime_factor']:.2f}x ({row['bench_vs_direct']:.2f} of direct); "
          f"bench success={row['bench_success']}")


if __name__ == "__main__":
    main()
