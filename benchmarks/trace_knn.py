"""Traces of closed-loop kNN rollouts (mimictouch_drake/eval/knn_trace.py), one after another here.

For each seed: DIR/trace_seed<seed>.csv (one row per 15 Hz policy tick: the peg in the hole frame,
the contact phase, the neighbours' demo ids, serials and phases, the distance to each split into
tactile, audio and pose, the nearest key of each input alone) and DIR/trace_seed<seed>.png; then
DIR/frames.png (the robot's tactile frames beside a human demo's and the retrieved ones, at the
same contact phases) and DIR/summary.txt (the outcome of each rollout).

    python benchmarks/trace_knn.py --library runs/lib12/library.npz --encoders random-cpu-0 \\
        --demos runs/lib12/demos.h5 --seeds 300 301 302 --out traces/
"""

from __future__ import annotations

import argparse
import time
from collections import Counter
from pathlib import Path

from mimictouch_drake import INSERTION_SCENARIOS
from mimictouch_drake.eval.knn_trace import (ReadLibraryDemos, TraceKnnRollout, WritePhaseFrames,
                                             WriteTraceCsv, WriteTracePlot)
from mimictouch_drake.files import WriteAtomically
from mimictouch_drake.policies.knn.library import DemoLibrary
from mimictouch_drake.scenario import LoadScenario


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--library", required=True, help="the kNN library file")
    parser.add_argument("--encoders", required=True, help="the encoders it was built with "
                        "(a checkpoint directory or random-<profile>-<seed>)")
    parser.add_argument("--demos", required=True, help="the dataset the library was built from")
    parser.add_argument("--seeds", type=int, nargs="+", required=True, help="rollout start seeds")
    parser.add_argument("--out", required=True, help="folder for the CSVs and figures")
    parser.add_argument("--scenario_file", default=str(INSERTION_SCENARIOS))
    parser.add_argument("--scenario_name", default="Default")
    parser.add_argument("--scenario_text", default="{}")
    parser.add_argument("--frames_seeds", type=int, nargs="+",
                        help="the seeds shown in frames.png (default: the first two)")
    args = parser.parse_args()
    out = Path(args.out)
    scenario = LoadScenario(filename=args.scenario_file, scenario_name=args.scenario_name,
                            scenario_text=args.scenario_text)
    demos = ReadLibraryDemos(args.demos, DemoLibrary.load(args.library))
    traces, lines = {}, []
    for seed in args.seeds:
        start = time.perf_counter()
        trace = TraceKnnRollout(scenario, args.library, args.encoders, seed, demos_path=args.demos)
        WriteTraceCsv(trace, out / f"trace_seed{seed}.csv")
        WriteTracePlot(trace, out / f"trace_seed{seed}.png")
        o = trace.outcome
        lines.append(f"seed {seed}: {o.reason}, lateral {1e3 * o.lateral_offset_m:.1f} mm, depth "
                     f"{1e3 * o.peg_depth_m:.1f} mm, {o.actions} actions "
                     f"({time.perf_counter() - start:.0f} s)")
        print(lines[-1], flush=True)
        traces[seed] = trace
    shown = [traces[s] for s in (args.frames_seeds or args.seeds[:2])]
    retrieved = Counter(int(t.trajectories[0]) for trace in shown for t in trace.ticks)
    demo_id = retrieved.most_common(1)[0][0]  # the demo these rollouts retrieved most
    WritePhaseFrames(shown, demos[demo_id], demo_id, demos, out / "frames.png")
    WriteAtomically(out / "summary.txt", ("\n".join(lines) + "\n").encode())
    print(f"written to {out}: trace_seed<seed>.csv / .png, frames.png (human demo {demo_id}), "
          "summary.txt")


if __name__ == "__main__":
    main()
