"""The kNN policy's keys on the paper's Shift protocol: the hole moved 8 mm in each of +x, -x, +y and -y.

    python benchmarks/shift_directions.py [--library FILE --encoders DIR | --demos N]
        [--keys full,pose,TP,AP] [--directions=+x,-x,+y,-y] [--n 8] [--seed 0] [--json]

The directions are the scenarios Shift (+x), ShiftMinusX, ShiftPlusY and ShiftMinusY of
diagrams/insertion.yaml; the paper rolls out 10 times in each. For each direction and each key
setting this prints k/n over the same rollout seeds, and the reasons of the failures. Without
`--library`, a library is built from `--demos` (default 12) successful human demos on Default
with random cpu encoders (`eval.shifts.HumanDemoLibrary`, as tests/test_touch_matters.py builds
it). Key settings: `full` (touch, sound and pose), `pose`, `TP`
(touch and pose), `AP` (sound and pose), `TA` (touch and sound), or weights `w<T>_<A>_<pose>`.
"""

from __future__ import annotations

import argparse
import json
import logging
import tempfile

import pydrake.common  # noqa: F401

logging.getLogger("drake").setLevel(logging.ERROR)

KEYS = {"full": None, "pose": (0.0, 0.0, 1.0), "TP": (1.0, 0.0, 1.0), "AP": (0.0, 1.0, 1.0),
        "TA": (1.0, 1.0, 0.0)}


def _weights(name: str):
    if name in KEYS:
        return KEYS[name]
    try:
        weights = tuple(float(x) for x in name.removeprefix("w").split("_"))
    except ValueError:
        weights = ()
    if not name.startswith("w") or len(weights) != 3:
        raise SystemExit(f"--keys: '{name}' is neither one of {list(KEYS)} nor w<T>_<A>_<pose>")
    return weights


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--library", help="a DemoLibrary file (default: built from --demos)")
    parser.add_argument("--encoders", help="the library's encoders (a directory or random-cpu-0)")
    parser.add_argument("--demos", type=int, default=12, help="demos for the default library")
    parser.add_argument("--keys", default="full,pose", help="comma-separated key settings")
    parser.add_argument("--directions", default="+x,-x,+y,-y",
                        help="comma-separated, written --directions=-x,+y (a leading - is not an option)")
    parser.add_argument("--n", type=int, default=8, help="rollouts per direction and key")
    parser.add_argument("--seed", type=int, default=0, help="first rollout seed")
    parser.add_argument("--processes", type=int, default=None)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    if bool(args.library) != bool(args.encoders):
        parser.error("--library and --encoders go together")
    from mimictouch_drake.eval.shifts import EvaluateShifts, HumanDemoLibrary
    from mimictouch_drake.policies.factory import PolicySpec
    from mimictouch_drake.world import SHIFT_SCENARIOS

    directions = args.directions.split(",")
    for d in directions:
        if d not in SHIFT_SCENARIOS:
            parser.error(f"--directions: '{d}' is not one of {list(SHIFT_SCENARIOS)}")
    keys = {name: _weights(name) for name in args.keys.split(",")}

    with tempfile.TemporaryDirectory() as folder:
        if args.library:
            library, encoders = args.library, args.encoders
        else:
            library, _, random_encoders = HumanDemoLibrary(folder, args.demos)
            encoders = random_encoders.identity
        results = {}
        for name, weights in keys.items():
            spec = PolicySpec("knn", library=str(library), encoders=encoders, weights=weights)
            for d, e in EvaluateShifts(spec, n=args.n, seed=args.seed, directions=directions,
                                       processes=args.processes).items():
                results.setdefault(name, {})[d] = {
                    "successes": e.successes, "n": e.n,
                    "reasons": [o.reason for o in e.outcomes]}
                if not args.json:
                    print(f"{d} {name}: {e.successes}/{e.n}  "
                          f"{[o.reason for o in e.outcomes]}", flush=True)
    totals = {name: sum(r["successes"] for r in by.values()) for name, by in results.items()}
    if args.json:
        print(json.dumps({"directions": directions, "n": args.n, "seed": args.seed,
                          "results": results, "totals": totals}))
    else:
        for name, total in totals.items():
            print(f"{name}: {total}/{args.n * len(directions)} over {', '.join(directions)}")


if __name__ == "__main__":
    main()
