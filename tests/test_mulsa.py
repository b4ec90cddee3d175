"""The MULSA baseline: it learns the training demos, beats a constant-mean predictor on held-out
demos, round-trips its file, resumes its training, and runs in the closed loop at 15 Hz."""

from __future__ import annotations

import json

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw

from mimictouch_drake.data.dataset import Trajectory, write_dataset
from mimictouch_drake.eval.offline import ConstantAction, OfflineNoise, offline_mse
from mimictouch_drake.learning.action_mse import normalized_action_mse
from mimictouch_drake.learning.mulsa_config import MulsaConfig
from mimictouch_drake.policies.knn.library import DemoLibrary
from mimictouch_drake.policies.mulsa.inputs import MulsaInputs
from mimictouch_drake.policies.mulsa.predictor import MulsaPredictor
from mimictouch_drake.policies.mulsa.training import TrainMulsa, TrainMulsaOnLibrary

HOLE = np.array([0.5, 0.0, 0.2])
EPOCHS = 60


def _demo(seed: int, T: int = 16, size=(24, 32)) -> Trajectory:
    """A demo that centres over the hole (a quarter of the offset per step) while going down,
    slowly once in contact (z < 0.23): the action is a function of the pose, and contact shows in
    the tactile image (bright) and the audio (loud)."""
    rng = np.random.default_rng(seed)
    p = np.empty((T, 3))
    p[0] = HOLE + [rng.uniform(-0.02, 0.02), rng.uniform(-0.02, 0.02), rng.uniform(0.04, 0.06)]
    action = np.zeros((T, 6))
    for k in range(T - 1):
        action[k, :2] = -0.25 * (p[k, :2] - HOLE[:2])
        action[k, 2] = -0.001 if p[k, 2] < 0.23 else -0.004
        p[k + 1] = p[k] + action[k, :3]
    contact = p[:, 2] < 0.23
    X = np.tile(RigidTransform(RollPitchYaw(np.pi, 0, 0), np.zeros(3)).GetAsMatrix4(), (T, 1, 1))
    X[:, :3, 3] = p
    level = np.where(contact, 200, 40)[:, None, None, None]
    tactile = np.clip(level + rng.integers(-10, 11, (T, *size, 3)), 0, 255).astype(np.uint8)
    audio = (rng.normal(0, 1, (T, 22050)) * np.where(contact, 0.2, 0.01)[:, None]).astype(
        np.float32)
    return Trajectory(time=np.arange(T) / 15.0, X_WE=X, tactile=tactile, audio=audio,
                      action=action, serial=np.arange(T), phase=contact.astype(np.int8),
                      source="human", outcome="success", scenario="Default", seed=seed,
                      rate_hz=15.0)


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    """The networks here are small: one torch thread embeds and trains fastest (on a busy 2-core
    machine, 2.5 times as fast as two)."""
    import torch

    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)


@pytest.fixture(scope="module")
def encoders():
    from mimictouch_drake.learning.encoders import Encoders

    return Encoders.random(profile="cpu", seed=0)


@pytest.fixture(scope="module")
def demos():
    return [_demo(seed) for seed in range(8)], [_demo(seed) for seed in range(100, 103)]


@pytest.fixture(scope="module")
def library(demos, encoders):
    """The kNN library of the training demos: MULSA's training samples are its keys."""
    return DemoLibrary.build(demos[0], encoders, k=3)


@pytest.fixture(scope="module")
def trained(library, tmp_path_factory):
    out = tmp_path_factory.mktemp("mulsa")
    predictor, report = TrainMulsaOnLibrary(library, out, epochs=EPOCHS, progress=False)
    return out, predictor, report


def _observations(trajectories, encoders):
    """Clean (y_T, y_A, X_WE, actions) of every sample that has an action."""
    parts = [(encoders.embed_tactile(t.tactile[:-1]), encoders.embed_audio(t.audio[:-1]),
              t.X_WE[:-1], t.action[:-1]) for t in trajectories]
    return [np.concatenate(p) for p in zip(*parts)]


def test_the_loss_falls_on_the_training_demos(trained, library, demos, encoders):
    out, predictor, report = trained
    assert report.epochs == EPOCHS and report.resumed_from == 0
    assert report.samples == sum(len(t) for t in demos[0])
    assert report.loss < 0.2 * report.first_loss, report.history
    assert {"mulsa.pt", "checkpoint.pt", "config.json", "training_curve.png"} <= {
        p.name for p in out.iterdir()}
    # In the paper's units on the training demos, the trained network is far better than the
    # same network untrained (one epoch at a learning rate too small to move it).
    y_T, y_A, X, actions = _observations(demos[0], encoders)
    low, high = predictor.action_low, predictor.action_high
    trained_mse = normalized_action_mse(predictor.predict(y_T, y_A, X), actions, low, high)
    fresh, _ = TrainMulsaOnLibrary(library, out.parent / "fresh", epochs=1, progress=False,
                                   config=MulsaConfig(learning_rate=1e-9))
    fresh_mse = normalized_action_mse(fresh.predict(y_T, y_A, X), actions, low, high)
    assert trained_mse < 0.1 * fresh_mse, (trained_mse, fresh_mse)


def test_the_inputs_are_the_knn_librarys_keys(library, demos, encoders):
    inputs = MulsaInputs.from_library(library)
    y_T, y_A = encoders.embed_tactile(demos[0][1].tactile), encoders.embed_audio(demos[0][1].audio)
    normalized = inputs.normalize(y_T, y_A, demos[0][1].X_WE)
    rows = np.flatnonzero(library.trajectory_ids == 1)
    for m in ("tactile", "audio", "pose"):
        np.testing.assert_allclose(normalized[m], library.normalized_keys(m)[rows], rtol=1e-5,
                                   atol=1e-6)
    # One observation, as the policy gives it, is normalized as the library's query is.
    q = library.query_keys(y_T[3], y_A[3], demos[0][1].X_WE[3])
    one = inputs.normalize(y_T[3], y_A[3], RigidTransform(demos[0][1].X_WE[3]))
    for m in ("tactile", "audio", "pose"):
        np.testing.assert_allclose(one[m][0], q[m], rtol=1e-12)
    with pytest.raises(ValueError, match="tactile: expected 16 finite"):
        inputs.normalize(y_T[:, :5], y_A, demos[0][1].X_WE)


def test_trained_mulsa_beats_the_constant_mean_on_held_out_demos(trained, library, demos,
                                                                  encoders):
    """On the held-out demos, with a light noise (1 mm on the position, sigma 10 on the pixels,
    0.02 on the audio), through the offline MSE path the kNN uses, on one noisy copy for all."""
    _, predictor, _ = trained
    mean = ConstantAction(library.actions.mean(axis=0))
    noise = OfflineNoise(position=0.001, tactile_sigma=10.0, audio_sigma=0.02)
    mse = offline_mse(library, demos[1], encoders, others={"mulsa": predictor, "mean": mean},
                      seed=4, noise=noise)
    assert mse["mulsa"] < 0.5 * mse["mean"], mse
    # The kNN's figure is the one it gets alone: the same noisy observations for every predictor.
    assert mse["library"] == offline_mse(library, demos[1], encoders, seed=4, noise=noise)["library"]
    # A predictor trained on other encoders' embeddings is refused, naming both.
    with pytest.raises(ValueError, match="random-cpu-3.*random-cpu-0"):
        offline_mse(library, demos[1], encoders,
                    others={"mulsa": _Relabelled(predictor, "random-cpu-3")})


class _Relabelled:
    def __init__(self, predictor, identity):
        self.predictor, self.encoders_identity = predictor, identity

    def check_encoders(self, encoders, where):
        MulsaPredictor.check_encoders(self, encoders, where)

    @property
    def dims(self):
        return self.predictor.dims

    def predict(self, *args):
        return self.predictor.predict(*args)


def test_save_and_load_round_trip(trained, demos, encoders, tmp_path):
    out, predictor, _ = trained
    loaded = MulsaPredictor.load(out, encoders=encoders)
    y_T, y_A, X, _ = _observations(demos[1][:1], encoders)
    np.testing.assert_array_equal(loaded.predict(y_T, y_A, X), predictor.predict(y_T, y_A, X))
    np.testing.assert_array_equal(loaded.action_low, predictor.action_low)
    assert loaded.inputs == predictor.inputs and loaded.rate_hz == 15.0
    again = MulsaPredictor.load(loaded.save(tmp_path / "copy.pt"))
    np.testing.assert_array_equal(again.predict(y_T, y_A, X), predictor.predict(y_T, y_A, X))

    from mimictouch_drake.learning.encoders import Encoders

    with pytest.raises(ValueError, match="random-cpu-0.*random-cpu-2"):
        MulsaPredictor.load(out, encoders=Encoders.random(profile="cpu", seed=2))
    broken = tmp_path / "broken.pt"
    broken.write_bytes((out / "mulsa.pt").read_bytes()[:200])
    with pytest.raises(ValueError, match="broken.pt: not a readable MULSA model"):
        MulsaPredictor.load(broken)
    with pytest.raises(ValueError, match="no such MULSA model file"):
        MulsaPredictor.load(tmp_path / "missing.pt")


def test_a_resumed_training_ends_where_an_uninterrupted_one_does(library, demos, encoders,
                                                                  tmp_path):
    config = MulsaConfig(d_model=16, heads=2, head_hidden=(32,))
    whole, report = TrainMulsaOnLibrary(library, tmp_path / "whole", config=config, epochs=6,
                                        progress=False)
    TrainMulsaOnLibrary(library, tmp_path / "parts", config=config, epochs=2, progress=False)
    parts, resumed = TrainMulsaOnLibrary(library, tmp_path / "parts", config=config, epochs=6,
                                         progress=False)
    assert resumed.resumed_from == 2 and resumed.epochs == 6
    assert [h["loss"] for h in resumed.history] == [h["loss"] for h in report.history]
    for (name, a), b in zip(whole.net.state_dict().items(), parts.net.state_dict().values()):
        assert np.array_equal(a.numpy(), b.numpy()), name
    _, done = TrainMulsaOnLibrary(library, tmp_path / "parts", config=config, epochs=6,
                                  progress=False)
    assert done.resumed_from == 6 and done.epochs == 6  # nothing left to do
    # Another configuration or other demos in the same folder are refused, naming what differs.
    with pytest.raises(ValueError, match="model.d_model: saved 16, asked for 32"):
        TrainMulsaOnLibrary(library, tmp_path / "parts", epochs=7, progress=False,
                            config=MulsaConfig(d_model=32, heads=2, head_hidden=(32,)))
    with pytest.raises(ValueError, match="data_sha256"):
        TrainMulsa(demos[0][1:3], encoders, tmp_path / "parts", config=config, epochs=7,
                   progress=False)


def test_bad_settings_and_inputs_are_named(trained):
    from mimictouch_drake.learning.mulsa_training import MulsaData
    from mimictouch_drake.policies.mulsa.system import MulsaPolicy

    with pytest.raises(ValueError, match="heads"):
        MulsaConfig(d_model=64, heads=5)
    with pytest.raises(ValueError, match="dropout"):
        MulsaConfig(dropout=1.0)
    with pytest.raises(ValueError, match=r"inputs\['audio'\]: expected finite \(4, dim\)"):
        MulsaData({"tactile": np.zeros((4, 3)), "audio": np.zeros((3, 3)),
                   "pose": np.zeros((4, 6))}, np.zeros((4, 6)))
    with pytest.raises(ValueError, match="MulsaPredictor"):
        MulsaPolicy(object())
    with pytest.raises(ValueError, match="15 Hz demonstrations.*runs at 5 Hz"):
        MulsaPolicy(trained[1], rate=5.0)


def test_the_policy_holds_its_action_between_15_hz_steps(trained, demos, encoders):
    """The LeafSystem alone: zeros before the first step, then at each step the predictor's
    action for the observation of that instant, held until the next."""
    from pydrake.systems.analysis import Simulator

    from mimictouch_drake.policies.mulsa.system import MulsaPolicy

    _, predictor, _ = trained
    y_T, y_A, X, _ = _observations(demos[1][:1], encoders)
    policy = MulsaPolicy(predictor)
    context = policy.CreateDefaultContext()
    for name, value in (("y_T", y_T[2]), ("y_A", y_A[2]), ("X_WE", RigidTransform(X[2]))):
        policy.GetInputPort(name).FixValue(context, value)
    simulator = Simulator(policy, context)
    simulator.Initialize()
    np.testing.assert_array_equal(policy.GetOutputPort("action").Eval(context), np.zeros(6))
    simulator.AdvanceTo(0.01)
    expected = predictor.predict(y_T[2], y_A[2], X[2])[0]
    np.testing.assert_allclose(policy.GetOutputPort("action").Eval(context), expected, rtol=1e-6)
    policy.GetInputPort("X_WE").FixValue(context, RigidTransform(X[9]))
    simulator.AdvanceTo(1 / 15 - 1e-4)  # not yet the next step: the old action is held
    np.testing.assert_allclose(policy.GetOutputPort("action").Eval(context), expected, rtol=1e-6)
    simulator.AdvanceTo(1 / 15 + 1e-4)
    np.testing.assert_allclose(policy.GetOutputPort("action").Eval(context),
                               predictor.predict(y_T[2], y_A[2], X[9])[0], rtol=1e-6)


def test_mulsa_runs_in_the_closed_loop_at_15_hz(trained, scenario_file):
    """A rollout of the insertion diagram with MULSA as its policy (built by the factory from the
    spec `evaluate --policy mulsa` makes): the policy's action changes at every 1/15 s step and
    never between two."""
    from pydrake.systems.framework import EventStatus

    from mimictouch_drake.eval.rollouts import RolloutRunner
    from mimictouch_drake.policies.factory import PolicySpec
    from mimictouch_drake.scenario import LoadScenario, RolloutScenario

    out, _, _ = trained
    spec = PolicySpec("mulsa", mulsa=str(out), encoders="random-cpu-0")
    spec.validate()
    actions = 8
    scenario = LoadScenario(filename=scenario_file, scenario_name="Default",
                            scenario_text=f"{{controller: {{max_actions: {actions}}}}}")
    runner = RolloutRunner(RolloutScenario(scenario, 3), spec)
    controller = runner.episode.diagram.GetSubsystemByName("controller")
    policy = controller.GetSubsystemByName("policy")
    assert policy.GetSubsystemByName("mulsa_policy") is not None
    seen = []

    def monitor(root):
        seen.append((root.get_time(),
                     policy.GetOutputPort("action").Eval(policy.GetMyContextFromRoot(root)).copy()))
        return EventStatus.Succeeded()

    runner.episode.simulator.set_monitor(monitor)
    outcome = runner.Run(3)
    t = np.array([s[0] for s in seen])
    a = np.array([s[1] for s in seen])
    assert t[-1] == pytest.approx((actions + 1) / 15.0) and outcome.actions >= actions
    changed = np.flatnonzero(np.any(a[1:] != a[:-1], axis=1)) + 1
    ticks = np.floor(t[changed] * 15.0 + 1e-9) / 15.0
    # Each change happened across a 1/15 s step: the step lies in (previous sample, this sample].
    assert np.all((ticks > t[changed - 1] - 1e-12) & (ticks <= t[changed] + 1e-12)), t[changed]
    # ...and every step after the first changed it (the observation moves all the time).
    assert len(changed) == len(set(np.round(ticks * 15).astype(int))) >= actions
    assert np.abs(a[-1]).max() > 0


@pytest.mark.slow
def test_train_mulsa_and_offline_eval_commands(demos, tmp_path, capsys):
    from mimictouch_drake.cli import main

    write_dataset(tmp_path / "demos.h5", demos[0][:4])
    write_dataset(tmp_path / "test.h5", demos[1][:2])
    out = tmp_path / "mulsa"
    args = ["train-mulsa", "--dataset", str(tmp_path / "demos.h5"), "--encoders", "random-cpu-0",
            "--out", str(out), "--epochs", "3", "--json"]
    assert main(args) == 0
    report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert (report["epochs"], report["resumed_from"], report["trajectories"]) == (3, 0, 4)
    assert len(report["history"]) == 3 and report["encoders"] == "random-cpu-0"
    assert main(args[:-2] + ["5"]) == 0
    assert f"resumed {out} after epoch 3" in capsys.readouterr().out
    assert main(args[:-2] + ["5"]) == 0
    assert "already trained for 5 epoch(s)" in capsys.readouterr().out

    library = tmp_path / "lib.npz"
    assert main(["build-library", "--dataset", str(tmp_path / "demos.h5"), "--encoders",
                 "random-cpu-0", "--out", str(library), "--k", "2"]) == 0
    capsys.readouterr()
    assert main(["offline-eval", "--library", str(library), "--test", str(tmp_path / "test.h5"),
                 "--mulsa", str(out), "--json"]) == 0
    report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert report["mulsa_mse"] > 0 and report["mean_action_mse"] > 0 and report["mse"] > 0
    assert main(["offline-eval", "--library", str(library), "--test", str(tmp_path / "test.h5"),
                 "--mulsa", str(out), "--encoders", "random-cpu-1"]) == 1
    assert "random-cpu-0" in capsys.readouterr().err
    assert main(["evaluate", "--policy", "mulsa", "--encoders", "random-cpu-0", "--csv",
                 str(tmp_path / "x.csv")]) == 1
    assert "policy mulsa: needs the trained MULSA (--mulsa" in capsys.readouterr().err
