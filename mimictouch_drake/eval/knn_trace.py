"""The trace of one closed-loop kNN rollout: at every policy tick, where the peg is, which
demonstration samples the policy retrieved, and how far the query was from them in each input.

`TraceKnnRollout(scenario, library_path, encoders, seed)` runs the rollout of `eval/rollouts.py`
(`RolloutRunner`, the start drawn with `seed` as every evaluation draws it) with the kNN policy
of `policies/knn/system.py` unchanged, on a library that records each query the policy makes
(its inputs y_T, y_A, X_WE and what it returned). From the recorded inputs it asks the library
again for the same neighbours (`DemoLibrary.query_keys` / `neighbours`: the same indices and
distances, checked against what the policy chose) and splits each neighbour's distance into its
tactile, audio and pose parts (`distances.weighted_distances`, one input at a time: the parts
times the weights sum to the distance), in the library's normalized units (each input's largest
pairwise distance in the library is 1). It also records the distance to the nearest key of each
input alone, the privileged state (the peg's bottom and E in the hole frame F, the contact phase
as the demonstrations' ground truth defines it: `demos/human/episode.ContactPhase`), the tactile
frame the policy saw, and the rollout's outcome (`RolloutOutcome`, the evaluation's own verdict).

Tick k is the policy's query at t = k / rate. Its privileged state and tactile frame are read
inside the query, from the simulator's context as the query sees it: the plant's state at t (its
step at t is simultaneous with the policy's) and the frame made at t (the sensor's update comes
first).

`WriteTraceCsv` writes one row per tick, `WriteTracePlot` the distances, serials and the peg's
offset along the rollout, `WritePhaseFrames` the robot's tactile frames beside a human demo's and
the retrieved demo frames at the same contact phases.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from mimictouch_drake.files import WriteAtomically
from mimictouch_drake.policies.knn.distances import weighted_distances
from mimictouch_drake.policies.knn.keys import MODALITIES
from mimictouch_drake.policies.knn.library import DemoLibrary

if TYPE_CHECKING:
    from mimictouch_drake.data.trajectory import Trajectory
    from mimictouch_drake.eval.rollouts import RolloutOutcome
    from mimictouch_drake.scenario import Scenario

PHASE_LABELS = {0: "no contact", 1: "touching the rim", 2: "sliding", 3: "inserted"}


class _RecordingLibrary(DemoLibrary):
    """A DemoLibrary whose `query` (the one call KnnPolicy makes, inside its periodic update)
    also records its inputs, its answer and what `on_query()` returns then (read from the
    simulator's context, which holds the state the query sees); the answer is the library's
    own."""

    queries: list
    on_query: object

    def query(self, y_T: np.ndarray, y_A: np.ndarray, X_WE: np.ndarray, *,
              method: str | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        action, serials, ids = super().query(y_T, y_A, X_WE, method=method)
        self.queries.append((np.array(y_T, dtype=np.float64), np.array(y_A, dtype=np.float64),
                             np.array(X_WE, dtype=np.float64), action.copy(), serials.copy(),
                             ids.copy(), self.on_query()))
        return action, serials, ids


@dataclass
class KnnTick:
    """One policy tick of a traced rollout (positions in m in the hole frame F: rim centre, +z
    out of the hole; distances in the library's normalized units, unweighted per input)."""

    tick: int
    time_s: float
    phase: int  # the robot's contact phase (PHASE_LABELS)
    p_FB: np.ndarray  # (3,) the peg's bottom
    p_FE: np.ndarray  # (3,) the end-effector E (the demos' fingertip frame)
    in_grasp: bool
    trajectories: np.ndarray  # (k,) the neighbours' trajectory ids, nearest first
    serials: np.ndarray  # (k,) their serial numbers
    distances: np.ndarray  # (k,) weighted distance of the query to each
    parts: dict  # {input: (k,) the distance of that input alone to each neighbour}
    nearest: dict  # {input: the distance to the nearest key of that input alone}
    neighbour_p_FE: np.ndarray  # (k, 3) where E was in each neighbour's sample
    action: np.ndarray  # (6,) the action the policy returned
    query: dict = field(default_factory=dict)  # {input: the query's normalized key}
    neighbour_phases: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))


@dataclass
class KnnTrace:
    """A traced kNN rollout: its ticks, its outcome, the robot's tactile frame of each tick."""

    seed: int
    library: str
    encoders: str
    weights: tuple[float, float, float]
    k: int
    hole_radius: float
    ticks: list[KnnTick]
    outcome: RolloutOutcome
    images: np.ndarray | None = None  # (ticks, H, W, 3) uint8
    audio: np.ndarray | None = None  # (ticks, window samples) float32, the window each tick heard

    def column(self, name: str) -> np.ndarray:
        """One tick attribute over the rollout, as an array."""
        return np.array([getattr(t, name) for t in self.ticks])


def _Privileged(episode: object, X_WF: object, peg_geometries: set, fixture_geometries: set,
                hole_radius: float, p_previous: np.ndarray | None, period: float) -> dict:
    from mimictouch_drake.demos.human.episode import ContactPhase
    from mimictouch_drake.panda import X_HE

    plant = episode.plant
    plant_context = plant.GetMyContextFromRoot(episode.context)
    p_WB = plant.GetFrameByName("peg_bottom").CalcPoseInWorld(plant_context).translation()
    X_WE = plant.GetBodyByName("panda_hand").EvalPoseInWorld(plant_context) @ X_HE
    X_FW = X_WF.inverse()
    p_FB = X_FW @ p_WB
    v = 0.0 if p_previous is None else float(np.linalg.norm((p_FB - p_previous)[:2]) / period)
    results = plant.get_contact_results_output_port().Eval(plant_context)
    phase = ContactPhase(results, peg_geometries, fixture_geometries, X_WF, p_WB, hole_radius, v)
    return {"p_FB": p_FB, "p_FE": X_FW @ X_WE.translation(), "phase": int(phase),
            "in_grasp": bool(episode.outcome().in_grasp)}


def TraceKnnRollout(scenario: Scenario, library_path: str | Path, encoders: str, seed: int, *,
                    demos_path: str | Path | None = None, keep_images: bool = True,
                    keep_audio: bool = False) -> KnnTrace:
    """Runs the kNN rollout of `library_path` (built with `encoders`: a checkpoint directory or
    "random-<profile>-<seed>") from the start drawn with `seed` and returns its trace (module
    docstring). With `demos_path`, the library's demonstrations (trajectory id = index in the
    dataset, as `build-library` numbers them), each neighbour's ground-truth contact phase too.
    `keep_images` / `keep_audio`: keep the tactile frame / the audio window of each tick.
    RuntimeError if re-asking the library from the recorded inputs does not give the
    neighbours the policy chose."""
    from mimictouch_drake.eval.rollouts import RolloutRunner
    from mimictouch_drake.policies.factory import LoadEncoders, PolicySpec
    from mimictouch_drake.policies.knn.system import MakeKnnPolicy
    from mimictouch_drake.scenario import RolloutScenario
    from mimictouch_drake.world import FIXTURES, FixturePose

    s = RolloutScenario(scenario, seed)
    loaded = LoadEncoders(encoders)
    library = _RecordingLibrary.load(library_path, encoders=loaded)
    library.queries = []
    phases_of = _DemoPhases(demos_path, library) if demos_path is not None else None
    spec = PolicySpec("knn", library=str(library_path), encoders=encoders)
    runner = RolloutRunner(s, spec, policy=MakeKnnPolicy(library, loaded,
                                                         rate=s.controller.policy_rate))
    episode = runner.episode
    plant = episode.plant
    X_WF = FixturePose(s.fixture)
    hole_radius = FIXTURES[s.fixture.name].hole_radius
    peg = set(plant.GetCollisionGeometriesForBody(plant.GetBodyByName("peg")))
    fixture = set(plant.GetCollisionGeometriesForBody(plant.GetBodyByName("fixture")))
    period = 1.0 / s.controller.policy_rate
    policy = episode.diagram.GetSubsystemByName("controller").GetSubsystemByName("policy")
    image_port = policy.GetInputPort("tactile.image")
    audio_port = policy.GetInputPort("audio.window")
    previous = []

    def on_query() -> dict:
        state = _Privileged(episode, X_WF, peg, fixture, hole_radius,
                            previous[-1] if previous else None, period)
        previous.append(state["p_FB"])
        state["time_s"] = episode.context.get_time()
        context = policy.GetMyContextFromRoot(episode.context)
        if keep_images:
            state["image"] = np.array(image_port.Eval(context).data[:, :, :3])
        if keep_audio:
            state["audio"] = np.array(audio_port.Eval(context), np.float32)
        return state

    library.on_query = on_query
    outcome = runner.Run(seed)
    queries = library.queries
    keys = {m: library.normalized_keys(m) for m in MODALITIES}
    position_scale = library.scales["pose"] * library.pose_part_scales[0]
    ticks = []
    images, audio = [], []
    for k, (y_T, y_A, X_WE, action, serials, ids, state) in enumerate(queries):
        q = library.query_keys(y_T, y_A, X_WE)
        rows, distances = library.neighbours(q)
        if not (np.array_equal(library.serials[rows], serials)
                and np.array_equal(library.trajectory_ids[rows], ids)
                and np.array_equal(library.predict(rows, distances), action)):
            raise RuntimeError(f"TraceKnnRollout: tick {k}: the library's neighbours for the "
                               "recorded inputs are not the ones the policy chose")
        if keep_images:
            images.append(state["image"])
        if keep_audio:
            audio.append(state["audio"])
        parts, nearest = {}, {}
        for m in MODALITIES:
            q32 = [q[m].astype(np.float32)]
            parts[m] = weighted_distances(keys, [(m, 1.0)], q32, rows)
            nearest[m] = float(weighted_distances(keys, [(m, 1.0)], q32).min())
        p_WE = keys["pose"][rows, :3].astype(np.float64) * position_scale
        ticks.append(KnnTick(
            tick=k, time_s=state["time_s"], phase=state["phase"], p_FB=state["p_FB"],
            p_FE=state["p_FE"], in_grasp=state["in_grasp"], trajectories=ids, serials=serials,
            distances=distances, parts=parts, nearest=nearest,
            neighbour_p_FE=(X_WF.inverse() @ p_WE.T).T, action=action, query=q,
            neighbour_phases=(phases_of(ids, serials) if phases_of is not None
                              else np.full(len(ids), -1, np.int64))))
    return KnnTrace(seed=int(seed), library=str(library_path), encoders=encoders,
                    weights=tuple(float(w) for w in library.weights), k=library.k,
                    hole_radius=hole_radius, ticks=ticks, outcome=outcome,
                    images=np.stack(images) if keep_images and images else None,
                    audio=np.stack(audio) if keep_audio and audio else None)


def _DemoPhases(demos_path: str | Path, library: DemoLibrary):
    """(ids, serials) -> the ground-truth contact phases of those demonstration samples."""
    trajectories = ReadLibraryDemos(demos_path, library)
    return lambda ids, serials: np.array([trajectories[i].phase[s] for i, s in zip(ids, serials)],
                                         np.int64)


def ReadLibraryDemos(demos_path: str | Path, library: DemoLibrary) -> list[Trajectory]:
    """The dataset's trajectories, checked to be the library's: trajectory id i is the dataset's
    i-th trajectory, with as many samples as the library holds of it (ValueError otherwise)."""
    from mimictouch_drake.data.dataset import read_dataset

    trajectories = read_dataset(demos_path, load_raw=False)
    ids, counts = np.unique(library.trajectory_ids, return_counts=True)
    for i, n in zip(ids, counts):
        if i >= len(trajectories) or len(trajectories[i]) != n:
            found = len(trajectories[i]) if i < len(trajectories) else "no"
            raise ValueError(f"{demos_path}: the library holds {n} samples of trajectory {i}, the "
                             f"dataset {found}; give the dataset the library was built from")
    return trajectories


# Files ------------------------------------------------------------------------------------------


def _joined(values: np.ndarray, digits: int | None = None) -> str:
    return " ".join(str(int(v)) if digits is None else f"{v:.{digits}f}" for v in values)


def TraceCsv(trace: KnnTrace) -> str:
    """One row per tick: positions in mm, each neighbour's id, serial, phase and distances
    (space-separated, nearest first), the nearest-neighbour parts, the nearest key per input."""
    out = io.StringIO()
    writer = csv.writer(out)
    writer.writerow(["tick", "time_s", "phase", "peg_x_mm", "peg_y_mm", "peg_lateral_mm",
                     "peg_depth_mm", "ee_x_mm", "ee_y_mm", "ee_z_mm", "in_grasp",
                     "nn_trajectories", "nn_serials", "nn_phases", "nn_distance",
                     "nn_tactile", "nn_audio", "nn_pose", "nn1_tactile", "nn1_audio", "nn1_pose",
                     "nearest_tactile", "nearest_audio", "nearest_pose", "nn1_ee_gap_mm",
                     "action_mm_deg"])
    for t in trace.ticks:
        gap = 1e3 * np.linalg.norm(t.neighbour_p_FE[0] - t.p_FE)
        action = np.concatenate([1e3 * t.action[:3], np.degrees(t.action[3:])])
        writer.writerow([t.tick, f"{t.time_s:.4f}", t.phase, f"{1e3 * t.p_FB[0]:.2f}",
                         f"{1e3 * t.p_FB[1]:.2f}", f"{1e3 * np.linalg.norm(t.p_FB[:2]):.2f}",
                         f"{-1e3 * t.p_FB[2]:.2f}", *(f"{1e3 * x:.2f}" for x in t.p_FE),
                         t.in_grasp, _joined(t.trajectories), _joined(t.serials),
                         _joined(t.neighbour_phases), _joined(t.distances, 4),
                         *(_joined(t.parts[m], 4) for m in MODALITIES),
                         *(f"{t.parts[m][0]:.4f}" for m in MODALITIES),
                         *(f"{t.nearest[m]:.4f}" for m in MODALITIES), f"{gap:.2f}",
                         _joined(action, 3)])
    return out.getvalue()


def WriteTraceCsv(trace: KnnTrace, path: str | Path) -> None:
    WriteAtomically(Path(path), TraceCsv(trace).encode())


def WritePng(figure: object, path: str | Path) -> None:
    """Saves a matplotlib figure as a PNG, atomically."""
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", bbox_inches="tight", dpi=110)
    WriteAtomically(Path(path), buffer.getvalue())


def WriteTracePlot(trace: KnnTrace, path: str | Path) -> None:
    """A PNG of the rollout: each input's distance to the nearest neighbour (solid) and to the
    nearest key of that input alone (dashed); the neighbours' serials by trajectory; the peg's
    lateral offset from the hole axis and its depth; the robot's and the neighbours' phases."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    ticks = trace.column("tick")
    figure = Figure(figsize=(9, 10))
    axes = figure.subplots(4, 1, sharex=True)
    colours = {"tactile": "tab:red", "audio": "tab:blue", "pose": "tab:green"}
    for m in MODALITIES:
        axes[0].plot(ticks, [t.parts[m][0] for t in trace.ticks], color=colours[m],
                     label=f"{m} (nearest neighbour)")
        axes[0].plot(ticks, [t.nearest[m] for t in trace.ticks], color=colours[m], ls="--",
                     lw=0.8, label=f"{m} (nearest key of {m} alone)")
    axes[0].set_ylabel("distance (normalized)")
    axes[0].legend(fontsize=7, ncol=2)
    o = trace.outcome
    axes[0].set_title(f"kNN rollout, seed {trace.seed}: {o.reason} (lateral "
                      f"{1e3 * o.lateral_offset_m:.1f} mm, depth {1e3 * o.peg_depth_m:.1f} mm, "
                      f"{o.actions} actions); k = {trace.k}, weights {trace.weights}", fontsize=9)
    cmap = matplotlib.colormaps["tab20"]
    for t in trace.ticks:
        axes[1].scatter(np.full(len(t.serials), t.tick), t.serials, s=6,
                        c=[cmap(int(i) % 20) for i in t.trajectories])
    axes[1].plot(ticks, [t.serials[0] for t in trace.ticks], color="k", lw=0.8,
                 label="nearest neighbour")
    axes[1].set_ylabel("neighbour serial\n(colour: demo id)")
    axes[1].legend(fontsize=7)
    axes[2].plot(ticks, [1e3 * np.linalg.norm(t.p_FB[:2]) for t in trace.ticks],
                 label="peg lateral offset (robot)")
    axes[2].plot(ticks, [1e3 * np.linalg.norm(t.neighbour_p_FE[0, :2]) for t in trace.ticks],
                 ls=":", label="E lateral offset of the nearest demo sample")
    axes[2].plot(ticks, [1e3 * np.linalg.norm(t.p_FE[:2]) for t in trace.ticks], ls="--",
                 label="E lateral offset (robot)")
    axes[2].plot(ticks, [-1e3 * t.p_FB[2] for t in trace.ticks], label="peg depth below rim")
    axes[2].axhline(1e3 * trace.hole_radius, color="grey", lw=0.6, label="hole radius")
    axes[2].set_ylabel("mm")
    axes[2].legend(fontsize=7)
    axes[3].step(ticks, trace.column("phase"), where="post", color="k", label="robot")
    if all(len(t.neighbour_phases) and t.neighbour_phases[0] >= 0 for t in trace.ticks):
        axes[3].step(ticks, [t.neighbour_phases[0] for t in trace.ticks], where="post",
                     ls="--", color="tab:orange", label="nearest demo sample")
    axes[3].set_yticks(list(PHASE_LABELS), list(PHASE_LABELS.values()))
    axes[3].set_xlabel("policy tick (15 Hz)")
    axes[3].legend(fontsize=7)
    WritePng(figure, path)


# Tactile frames at the same phase ----------------------------------------------------------------

PHASE_MOMENTS = ("approach", "first contact", "sliding", "drop into the hole", "inserted")


def PhaseMoments(phases: np.ndarray) -> dict[str, int | None]:
    """{moment: the sample index at that moment} from a contact-phase sequence: approach (halfway
    through the contact-free samples before the first contact), first contact (the first sample
    in contact), sliding (halfway through the sliding samples), the drop (the first inserted
    sample), inserted (the last); None where the sequence never gets there."""
    phases = np.asarray(phases)
    contact = np.flatnonzero(phases >= 1)
    sliding = np.flatnonzero(phases == 2)
    inserted = np.flatnonzero(phases == 3)
    first = int(contact[0]) if len(contact) else None
    return {"approach": (first if first is not None else len(phases)) // 2,
            "first contact": first,
            "sliding": int(sliding[len(sliding) // 2]) if len(sliding) else None,
            "drop into the hole": int(inserted[0]) if len(inserted) else None,
            "inserted": int(inserted[-1]) if len(inserted) else None}


def WritePhaseFrames(traces: list[KnnTrace], demo: Trajectory, demo_id: int,
                     demos: list[Trajectory], path: str | Path) -> None:
    """A PNG: a human demo's tactile frames at the five moments (`PhaseMoments`), and for each
    traced rollout the robot's frame at the same moments of its own phases with, beneath it, the
    demo frame its nearest neighbour retrieved there."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    rows = [(f"human demo {demo_id}", demo.tactile, PhaseMoments(demo.phase), None)]
    for trace in traces:
        moments = PhaseMoments(trace.column("phase"))
        rows.append((f"robot, seed {trace.seed}", trace.images, moments, None))
        rows.append((f"retrieved for seed {trace.seed}", None, moments, trace))
    figure = Figure(figsize=(3.0 * len(PHASE_MOMENTS), 2.4 * len(rows)))
    axes = figure.subplots(len(rows), len(PHASE_MOMENTS), squeeze=False)
    for r, (label, frames, moments, trace) in enumerate(rows):
        for c, moment in enumerate(PHASE_MOMENTS):
            ax = axes[r, c]
            ax.set_xticks([])
            ax.set_yticks([])
            i = moments[moment]
            if r == 0:
                ax.set_title(moment, fontsize=10)
            if c == 0:
                ax.set_ylabel(label, fontsize=9)
            if i is None:
                ax.text(0.5, 0.5, "never reached", ha="center", va="center",
                        transform=ax.transAxes)
                continue
            if trace is None:
                ax.imshow(frames[i])
                ax.set_xlabel(f"sample {i}", fontsize=8)
            else:
                t = trace.ticks[i]
                tid, serial = int(t.trajectories[0]), int(t.serials[0])
                ax.imshow(demos[tid].tactile[serial])
                ax.set_xlabel(f"demo {tid} serial {serial} ({PHASE_LABELS.get(int(demos[tid].phase[serial]), '?')}); "
                              f"d_T {t.parts['tactile'][0]:.2f}", fontsize=7)
    WritePng(figure, path)
