"""Speed of the simulated sensors.

    python benchmarks/sensor_speed.py [--json]

Prints: the tactile frame time at the configured size (240 x 320) on a real grasp contact
(target <= 3 ms), the audio synthesis time per 1/15 s chunk with the peg striking and sliding
on the rim (target <= 1 ms), and the real-time factor of the scripted insertion on Shift (which
touches the fixture) with both sensors against the bare station in the same run (target: >= 0.9
of the bare figure).
"""

from __future__ import annotations

import argparse
import json
import logging
import timeit

import pydrake.common  # noqa: F401

from mimictouch_drake import DIAGRAMS_DIR
from mimictouch_drake.scenario import LoadScenario
from mimictouch_drake.simulation import InsertionEpisode

logging.getLogger("drake").setLevel(logging.ERROR)


def _best_ms(f, number: int) -> float:
    return min(timeit.repeat(f, number=number, repeat=5)) / number * 1e3


def _realtime_factor(scenario, duration: float, sensors: bool) -> float:
    episode = InsertionEpisode(scenario, sensors=sensors)
    return episode.run(duration=duration).realtime_factor


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--duration", type=float, default=3.0, help="simulated seconds per run")
    args = parser.parse_args()
    scenario = LoadScenario(filename=DIAGRAMS_DIR / "insertion.yaml", scenario_name="Shift")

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

    bare = _realtime_factor(scenario, args.duration, sensors=False)
    with_sensors = _realtime_factor(scenario, args.duration, sensors=True)
    c = scenario.tactile
    figures = {"tactile_frame_ms": round(tactile_ms, 3), "tactile_size": [c.height, c.width],
               "audio_chunk_ms": round(audio_ms, 3),
               "realtime_factor_bare": round(bare, 3),
               "realtime_factor_with_sensors": round(with_sensors, 3),
               "sensors_over_bare": round(with_sensors / bare, 3)}
    if args.json:
        print(json.dumps(figures))
    else:
        print(f"tactile frame ({c.height} x {c.width}): {tactile_ms:.2f} ms  (target <= 3 ms)")
        print(f"audio chunk synthesis (1/15 s):  {audio_ms:.3f} ms  (target <= 1 ms)")
        print(f"real-time factor, Shift, {args.duration:.1f} s: bare {bare:.2f}x, with sensors "
              f"{with_sensors:.2f}x, ratio {with_sensors / bare:.2f}  (target >= 0.9)")


if __name__ == "__main__":
    main()
