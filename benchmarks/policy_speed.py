"""Speed of the offline kNN policy.

    python benchmarks/policy_speed.py [--json] [--rollouts N] [--large N] [--queries_only]
                                      [--library FILE --encoders SPEC]

Prints:
* the kNN query time (one observation: normalization, search, softmax-weighted action) for a
  paper-sized library, 1,500 keys of 2 x 2048 + 6 dims (target <= 0.5 ms), and for 100,000 keys
  (target <= 10 ms), with the faiss search (and, for the paper-sized one, the numpy search);
* one whole controller step in the cpu profile (target <= 40 ms): MakeController(scenario,
  policy=MakeKnnPolicy(library, encoders)) at a 15 Hz tick with a new tactile frame and audio
  window (so both encoders run), the kNN lookup, the pose target integrator and Drake's
  DifferentialInverseKinematicsIntegrator step, with the encoders' and the kNN's share;
* the wall time of an N-rollout evaluation (eval/rollouts.py `Evaluate`, default N = 25) with the
  kNN policy on the Default scenario (0 skips it).

The libraries are made from synthetic trajectory-like keys (a random walk in a 12-dimensional
latent space mapped to the embedding size plus noise, as encoder features drift along a
demonstration, and to a few centimetres of end-effector motion), since search speed depends on
how the keys are spread; the queries are samples of new trajectories from the same maps. Unless --library and --encoders are given, the
rollouts use such a library too (its poses around the start pose): the figure is a wall time, not
a success rate.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import tempfile
import time
import timeit
from pathlib import Path

import numpy as np
import pydrake.common  # noqa: F401

from mimictouch_drake import INSERTION_SCENARIOS
from mimictouch_drake.policies.knn.library import DemoLibrary

logging.getLogger("drake").setLevel(logging.ERROR)


def _best_ms(f, number: int, repeat: int = 5, timer=time.perf_counter) -> float:
    return min(timeit.repeat(f, number=number, repeat=repeat, timer=timer)) / number * 1e3


class TrajectoryKeys:
    """Synthetic embeddings and poses of trajectories that drift smoothly (see the docstring)."""

    def __init__(self, dim: int, seed: int = 0, latent: int = 12, center=(0.55, 0.0, 0.25)):
        rng = np.random.default_rng(seed)
        self.maps = rng.standard_normal((2, latent, dim)).astype(np.float32) / np.sqrt(latent)
        self.pose_map = rng.standard_normal((latent, 3)) / np.sqrt(latent)
        self.latent, self.dim, self.center = latent, dim, np.asarray(center)

    def sample(self, n_traj: int, T: int, seed: int) -> dict:
        rng = np.random.default_rng(seed)
        N = n_traj * T
        z = np.cumsum(rng.normal(0, 0.3, (n_traj, T, self.latent)), axis=1).reshape(N, self.latent)
        keys = {}
        for i, name in enumerate(("tactile", "audio")):
            k = np.empty((N, self.dim), np.float32)
            for s in range(0, N, 8192):  # in blocks, so that 100,000 keys stay within memory
                zz = z[s:s + 8192].astype(np.float32)
                k[s:s + 8192] = np.tanh(zz @ self.maps[i]) + rng.normal(
                    0, 0.05, (len(zz), self.dim)).astype(np.float32)
            keys[name] = k
        X = np.tile(np.eye(4), (N, 1, 1))
        X[:, :3, :3] = np.diag([1.0, -1.0, -1.0])  # the peg pointing down
        # The pose moves with the same latent state (a few cm), as touch, sound and position all
        # follow the progress of an insertion.
        p = (self.center + 0.01 * z @ self.pose_map + rng.normal(0, 0.001, (N, 3))).reshape(n_traj, T, 3)
        X[:, :3, 3] = p.reshape(N, 3)
        actions = np.zeros((n_traj, T, 6))
        actions[:, :-1, :3] = np.diff(p, axis=1)
        keys.update(X_WE=X, actions=actions.reshape(N, 6),
                    trajectory_ids=np.repeat(np.arange(n_traj), T), serials=np.tile(np.arange(T), n_traj))
        return keys


def query_times(n_traj: int, T: int, dim: int, methods, seed: int = 0, queries: int = 50) -> dict:
    source = TrajectoryKeys(dim, seed)
    keys = source.sample(n_traj, T, seed=seed + 1)
    start = time.perf_counter()
    library = DemoLibrary.from_keys(**keys, k=5)
    build_s = time.perf_counter() - start
    del keys
    test = source.sample(5, queries // 5, seed=seed + 2)
    observations = [(test["tactile"][i], test["audio"][i], test["X_WE"][i]) for i in range(queries)]
    out = {"keys": len(library), "dims": library.dims, "build_s": build_s}
    for method in methods:
        per_query = [_best_ms(lambda o=o: library.query(*o, method=method), number=3, repeat=3)
                     for o in observations]
        out[f"{method}_median_ms"] = float(np.median(per_query))
        out[f"{method}_p90_ms"] = float(np.percentile(per_query, 90))
        # The thread's CPU time leaves out the time other processes hold the cores.
        out[f"{method}_median_cpu_ms"] = float(np.median([
            _best_ms(lambda o=o: library.query(*o, method=method), number=3, repeat=3,
                     timer=time.thread_time) for o in observations]))
    return out


def controller_step(scenario, library: DemoLibrary, encoders, frames=None, audio=None,
                    ticks: int = 12) -> dict:
    """Median wall time of one policy period of the controller (a new tactile frame and audio
    window, the kNN step, and the IK steps of that period), with the encoders' and the kNN's share
    measured separately on the same inputs: `frames` (T, H, W, 3) and `audio` (T, 22050) from a
    demonstration, or random ones."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.sensors import ImageRgb8U

    from mimictouch_drake.controller import MakeController
    from mimictouch_drake.panda import EE_FRAME, MakeArmControlPlant
    from mimictouch_drake.policies.knn.system import MakeKnnPolicy

    controller = MakeController(scenario, policy=MakeKnnPolicy(library, encoders))
    plant = MakeArmControlPlant(model=scenario.robot.model)
    q0 = np.asarray(scenario.robot.nominal_q)
    plant_context = plant.CreateDefaultContext()
    plant.SetPositions(plant_context, q0)
    X_WE = plant.CalcRelativeTransform(plant_context, plant.world_frame(),
                                       plant.GetFrameByName(EE_FRAME))
    rng = np.random.default_rng(0)
    if frames is None:
        H, W = scenario.tactile.height, scenario.tactile.width
        frames = rng.integers(0, 256, (ticks, H, W, 3), dtype=np.uint8)
        audio = rng.normal(0, 0.05, (ticks, round(0.5 * scenario.microphone.sample_rate)))
    ticks = min(ticks, len(frames))
    H, W = frames.shape[1:3]

    simulator = Simulator(controller)
    context = simulator.get_mutable_context()
    controller.GetInputPort("ee.X_WE").FixValue(context, X_WE)
    controller.GetInputPort("panda.state_estimated").FixValue(context, np.concatenate([q0, np.zeros(7)]))
    period = 1.0 / scenario.controller.policy_rate
    times = {"step": [], "encoders": [], "knn": []}
    for i in range(ticks):
        image = ImageRgb8U(W, H)
        image.mutable_data[:] = frames[i]
        controller.GetInputPort("tactile.image").FixValue(context, image)
        controller.GetInputPort("audio.window").FixValue(context, audio[i])
        if i == 0:
            simulator.Initialize()
        start = time.perf_counter()
        simulator.AdvanceTo((i + 0.5) * period)  # the tick at i * period and its IK steps
        times["step"].append(time.perf_counter() - start)
        start = time.perf_counter()
        y_T = encoders.embed_tactile(frames[i][None])[0]
        y_A = encoders.embed_audio(audio[i][None].astype(np.float32))[0]
        times["encoders"].append(time.perf_counter() - start)
        start = time.perf_counter()
        library.query(y_T, y_A, X_WE.GetAsMatrix4())
        times["knn"].append(time.perf_counter() - start)
    ik_steps = round(period / scenario.robot.command_period)
    return {"ik_steps_per_period": ik_steps,
            **{f"{name}_median_ms": 1e3 * float(np.median(t[1:])) for name, t in times.items()}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--rollouts", type=int, default=25, help="rollouts to time (0: skip)")
    parser.add_argument("--large", type=int, default=100_000,
                        help="keys of the large library (0: skip it)")
    parser.add_argument("--queries_only", action="store_true",
                        help="time the kNN queries only (no controller step, no rollouts)")
    parser.add_argument("--library", help="a library file for the controller step and the "
                        "rollouts (built with --encoders)")
    parser.add_argument("--dataset", help="with --library: a dataset whose first trajectory's "
                        "frames and audio feed the controller step")
    parser.add_argument("--encoders", default="random-cpu-0",
                        help="encoders of the controller step and the rollouts (default random-cpu-0)")
    parser.add_argument("--torch_threads", type=int, help="torch.set_num_threads (default torch's)")
    args = parser.parse_args()
    if args.torch_threads:
        import torch

        torch.set_num_threads(args.torch_threads)

    results = {}
    results["paper"] = query_times(20, 75, 2048, ("faiss", "numpy"))
    paper = results["paper"]
    print(f"kNN query, {paper['keys']} keys of 2 x 2048 + 6: faiss {paper['faiss_median_ms']:.3f} ms "
          f"median ({paper['faiss_p90_ms']:.3f} p90; {paper['faiss_median_cpu_ms']:.3f} ms of CPU), "
          f"numpy {paper['numpy_median_ms']:.2f} ms (target <= 0.5 ms)", flush=True)
    if args.large > 0:
        results["large"] = query_times(max(1, args.large // 100), 100, 2048, ("faiss",))
        large = results["large"]
        print(f"kNN query, {large['keys']} keys: faiss {large['faiss_median_ms']:.2f} ms median "
              f"({large['faiss_p90_ms']:.2f} p90; {large['faiss_median_cpu_ms']:.2f} ms of CPU; "
              f"built in {large['build_s']:.0f} s) (target <= 10 ms)", flush=True)
    if not args.queries_only:
        results.update(controller_and_rollouts(args))
    results["load_average"] = os.getloadavg()[0]  # other work on the machine skews the figures
    print(f"machine load average {results['load_average']:.1f} on {os.cpu_count()} cores")
    if args.json:
        print(json.dumps(results))


def controller_and_rollouts(args) -> dict:
    """The controller step's figures and, unless --rollouts 0, the rollouts' wall time."""
    from mimictouch_drake.eval.rollouts import Evaluate
    from mimictouch_drake.policies.factory import LoadEncoders, PolicySpec
    from mimictouch_drake.scenario import LoadScenario

    results = {}
    scenario = LoadScenario(filename=INSERTION_SCENARIOS, scenario_name="Default")
    encoders = LoadEncoders(args.encoders)
    frames = audio = None
    if args.library:
        library = DemoLibrary.load(args.library, encoders=encoders)
        if args.dataset:
            from mimictouch_drake.data.dataset import read_dataset

            demo = read_dataset(args.dataset, load_raw=False)[0]
            frames, audio = demo.tactile, demo.audio
    else:
        keys = TrajectoryKeys(encoders.tactile_dim).sample(20, 75, seed=1)
        library = DemoLibrary.from_keys(**keys, k=5, encoders_identity=encoders.identity)
    results["controller"] = controller_step(scenario, library, encoders, frames, audio)
    c = results["controller"]
    print(f"controller step ({encoders.profile} profile, {encoders.tactile_dim} + "
          f"{encoders.audio_dim} dims): {c['step_median_ms']:.1f} ms median, of which encoders "
          f"{c['encoders_median_ms']:.1f} ms and kNN {c['knn_median_ms']:.2f} ms (target <= 40 ms)",
          flush=True)

    if args.rollouts > 0:
        with tempfile.TemporaryDirectory() as tmp:
            path = args.library or str(library.save(Path(tmp) / "library.npz"))
            spec = PolicySpec("knn", library=path, encoders=args.encoders)
            start = time.perf_counter()
            evaluation = Evaluate(scenario, spec, n=args.rollouts, seed=0,
                                  csv_path=Path(tmp) / "rollouts.csv")
            wall = time.perf_counter() - start
        results["evaluation"] = {"rollouts": args.rollouts, "wall_time_s": wall,
                                 "successes": evaluation.successes}
        print(f"{args.rollouts}-rollout evaluation: {wall:.0f} s wall", flush=True)
    return results


if __name__ == "__main__":
    main()
