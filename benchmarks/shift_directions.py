"""The kNN policy's keys on the paper's Shift protocol: the hole moved 8 mm in each of +x, -x, +y and -y.

    python benchmarks/shift_directions.py [--library FILE --encoders DIR | --demos N]
        [--keys full,pose,TP,AP] [--directions=+x,-x,+y,-y] [--n 8] [--seed 0] [--json]

The `Shift` scenario of diagrams/insertion.yaml is the +x case; the paper rolls out 10 times in
each of the four directions. For each direction and each key setting this prints k/n over the
same rollout seeds, and the reasons of the failures. Without `--library`, a library is built from
`--demos` successful human demos on Default with random cpu encoders (as
tests/test_touch_matters.py does). Key settings: `full` (touch, sound and pose), `pose`, `TP`
(touch and pose), `AP` (sound and pose), `TA` (touch and sound), or weights `w<T>_<A>_<pose>`.
"""

from __future__ import annotations

import argparse
import json
import logging
import tempfile
from pathlib import Path

import pydrake.common  # noqa: F401

from mimictouch_drake import DIAGRAMS_DIR

logging.getLogger("drake").setLevel(logging.ERROR)

OFFSETS = {"+x": (0.008, 0.0), "-x": (-0.008, 0.0), "+y": (0.0, 0.008), "-y": (0.0, -0.008)}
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


def _default_library(folder: Path, demos: int) -> tuple[str, str]:
    from mimictouch_drake.data.dataset import read_successful
    from mimictouch_drake.demos.collect import Collect
    from mimictouch_drake.learning.encoders import Encoders
    from mimictouch_drake.learning.knn import DemoLibrary
    from mimictouch_drake.scenario import LoadScenario

    nominal = LoadScenario(filename=DIAGRAMS_DIR / "insertion.yaml", scenario_name="Default")
    Collect("human", nominal, scenario_name="Default", n=demos, seed=0, out=folder / "demos.h5",
            usable_only=True, progress=False)
    _, good, _ = read_successful(folder / "demos.h5")
    encoders = Encoders.random(profile="cpu", seed=0)
    path = folder / "library.npz"
    DemoLibrary.build(good, encoders).save(path)
    return str(path), encoders.identity


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--library", help="a DemoLibrary file (default: built from --demos)")
    parser.add_argument("--encoders", help="the library's encoders (a directory or random-cpu-0)")
    parser.add_argument("--demos", type=int, default=6, help="demos for the default library")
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
    directions = args.directions.split(",")
    for d in directions:
        if d not in OFFSETS:
            parser.error(f"--directions: '{d}' is not one of {list(OFFSETS)}")
    keys = {name: _weights(name) for name in args.keys.split(",")}

    from mimictouch_drake.eval.rollouts import Evaluate, PolicySpec
    from mimictouch_drake.scenario import LoadScenario

    with tempfile.TemporaryDirectory() as folder:
        library, encoders = ((args.library, args.encoders) if args.library
                             else _default_library(Path(folder), args.demos))
        results = {}
        for d in directions:
            scenario = LoadScenario(filename=DIAGRAMS_DIR / "insertion.yaml",
                                    scenario_name="Default")
            x, y, z = scenario.fixture.translation
            dx, dy = OFFSETS[d]
            scenario.fixture.translation = [x + dx, y + dy, z]
            for name, weights in keys.items():
                spec = PolicySpec("knn", library=library, encoders=encoders, weights=weights)
                e = Evaluate(scenario, spec, n=args.n, seed=args.seed, processes=args.processes,
                             progress=False)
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
