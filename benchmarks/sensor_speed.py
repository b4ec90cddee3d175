"""Speed of the simulated sensors.

    python benchmarks/sensor_speed.py [--scenario_name Shift] [--repeats 5] [--json]

Prints: the tactile frame time at the configured size (240 x 320) on a real grasp contact
(target <= 3 ms), the audio synthesis time per 1/15 s chunk with the peg striking and sliding
on the rim (target <= 1 ms), and the real-time factor of the scripted insertion (Shift touches
the fixture) with both sensors against the bare station in the same run (target: >= 0.9 of the
bare figure). The stations run one after another, `--repeats` rounds: the real-time factors are
each station's best run, and the ratios to the bare station are the median over the rounds of
each round's ratio (with their range), in wall time and in CPU time of the simulating thread.
A round's stations run back to back, so a machine whose speed drifts (a shared one) disturbs the
ratio much less than it disturbs the best runs.

The scripted insertion does not look at the sensors, and the tactile image is drawn only when
its output is read (as a Drake camera renders on demand); so two more stations run alongside:
one whose tactile image and audio window are read every 1/15 s, as the closed-loop controller
reads them (`reading_*`: the sensors' cost with every frame drawn), and one with the
SensorLogger reading the image and the audio chunk every 1/15 s and the pose at 60 Hz, as data
collection does (`logging_*`: that, plus the logger's own cost).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import time
import timeit

import numpy as np
import pydrake.common  # noqa: F401

from mimictouch_drake import INSERTION_SCENARIOS
from mimictouch_drake.scenario import LoadScenario
from mimictouch_drake.simulation import InsertionEpisode

logging.getLogger("drake").setLevel(logging.ERROR)


def _best_ms(f, number: int) -> float:
    return min(timeit.repeat(f, number=number, repeat=5)) / number * 1e3


def _timed_run(scenario, duration: float, station: str) -> tuple[float, float]:
    """(wall s, CPU s of this thread) of one episode of `duration` simulated seconds of the
    `station`: "bare", "sensors", "reading" (the sensors, their frames read at the frame rate) or
    "logging" (the sensors, read by the SensorLogger)."""
    episode = InsertionEpisode(scenario, sensors=station != "bare",
                               log_sensors=station == "logging")
    cpu = time.thread_time()
    if station == "reading":
        wall = _run_reading(episode, duration)
    else:
        wall = episode.run(duration=duration).wall_time_s
    return wall, time.thread_time() - cpu


def _run_reading(episode: InsertionEpisode, duration: float) -> float:
    """Runs `episode` for `duration` s, reading the tactile image and the audio window after
    every policy period (the frame period) as a policy does; returns the wall time."""
    station = episode.diagram.GetSubsystemByName("station")
    station_context = station.GetMyContextFromRoot(episode.context)
    ports = [station.GetOutputPort(name) for name in ("tactile.image", "audio.window")]

    def read():
        for port in ports:
            port.Eval(station_context)

    return episode.run(duration=duration, on_step=read).wall_time_s


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--scenario_name", default="Shift", help="scenario in insertion.yaml")
    parser.add_argument("--duration", type=float, default=3.0, help="simulated seconds per run")
    parser.add_argument("--repeats", type=int, default=5, help="rounds of runs of each station")
    args = parser.parse_args()
    if args.repeats < 1:
        parser.error(f"--repeats must be >= 1, got {args.repeats}")
    scenario = LoadScenario(filename=INSERTION_SCENARIOS,
                            scenario_name=args.scenario_name)

    episode = InsertionEpisode(scenario)
    episode.simulator.Initialize()
    episode.simulator.AdvanceTo(1.6)  # grasped, and the peg pressing on the rim
    station = episode.diagram.GetSubsystemByName("station")
    tactile = station.GetSubsystemByName("tactile_sensor")
    tactile_context = tactile.GetMyContextFromRoot(episode.context)
    contact = tactile.GetInputPort("contact_results").Eval(tactile_context)
    X_WP = tactile.PadPose(tactile_context)
    tactile_ms = _best_ms(lambda: tactile.Render(contact, X_WP, 1), 50)

    synthesizer = station.GetSubsystemByName("contact_microphone").synthesizer
    synthesizer_context = synthesizer.GetMyContextFromRoot(episode.context)
    state = synthesizer.AllocateDiscreteVariables()
    state.SetFrom(synthesizer_context.get_discrete_state())
    audio_ms = _best_ms(lambda: synthesizer.Synthesize(synthesizer_context, state), 200)

    stations = ("bare", "sensors", "reading", "logging")
    runs = {station: [] for station in stations}
    for _ in range(args.repeats):
        for station in stations:
            runs[station].append(_timed_run(scenario, args.duration, station))
    c = scenario.tactile
    figures = {"scenario": args.scenario_name, "tactile_frame_ms": round(tactile_ms, 3),
               "tactile_size": [c.height, c.width], "audio_chunk_ms": round(audio_ms, 3),
               "rounds": args.repeats}
    for station in stations:
        figures[f"realtime_factor_{station}"] = round(
            args.duration / min(w for w, _ in runs[station]), 3)
    for station in stations[1:]:
        for unit, index in (("wall", 0), ("cpu", 1)):
            ratios = [bare[index] / run[index] for bare, run in zip(runs["bare"], runs[station])]
            figures[f"{station}_over_bare_{unit}"] = round(float(np.median(ratios)), 3)
            figures[f"{station}_over_bare_{unit}_range"] = [round(min(ratios), 3),
                                                            round(max(ratios), 3)]
    figures["load_average_1min"] = round(os.getloadavg()[0], 2)
    if args.json:
        print(json.dumps(figures))
        return
    print(f"tactile frame ({c.height} x {c.width}): {tactile_ms:.2f} ms  (target <= 3 ms)")
    print(f"audio chunk synthesis (1/15 s):  {audio_ms:.3f} ms  (target <= 1 ms)")
    print(f"real-time factor, {args.scenario_name}, {args.duration:.1f} s, best of {args.repeats}: "
          + ", ".join(f"{s} {figures[f'realtime_factor_{s}']:.2f}x" for s in stations))
    names = {"sensors": "with sensors", "reading": "every frame read", "logging": "logged"}
    for unit in ("wall", "cpu"):
        print(f"ratio to bare, median of {args.repeats} rounds ({unit} time; target >= 0.9): "
              + ", ".join(f"{names[s]} {figures[f'{s}_over_bare_{unit}']:.2f} "
                          f"({figures[f'{s}_over_bare_{unit}_range'][0]:.2f}-"
                          f"{figures[f'{s}_over_bare_{unit}_range'][1]:.2f})"
                          for s in stations[1:]))
    print(f"load average {figures['load_average_1min']:.1f}")


if __name__ == "__main__":
    main()
