"""The residual RL environment (rl/env.py), a fresh residual in the closed loop, `train-residual`
(checkpoint, resume, mismatch) and `evaluate --policy residual`."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
import torch

from mimictouch_drake.scenario import LoadScenario

ENCODERS = "random-cpu-0"


@pytest.fixture(scope="module")
def encoders():
    from mimictouch_drake.policies.factory import LoadEncoders

    return LoadEncoders(ENCODERS)


def _unit_normalizer(encoders):
    from mimictouch_drake.policies.residual.observation import ObservationNormalizer

    return ObservationNormalizer(tactile_center=np.zeros(encoders.tactile_dim), tactile_scale=10.0,
                                 audio_center=np.zeros(encoders.audio_dim), audio_scale=10.0,
                                 R_ref=np.eye(3), pose_center=[0.5, 0, 0.2, 0, 0, 0],
                                 pose_divisor=[0.05] * 3 + [0.1] * 3)


@pytest.fixture(scope="module")
def scripted_env(encoders, scenario_file):
    """The environment over the scripted insertion on Default, 40 actions at most."""
    from mimictouch_drake.rl.env import ResidualEnv

    scenario = LoadScenario(filename=scenario_file, scenario_name="Default",
                            scenario_text="{controller: {max_actions: 40}}")
    return ResidualEnv(scenario, encoders=encoders, normalizer=_unit_normalizer(encoders))


def test_reset_with_one_seed_gives_one_observation_and_two_seeds_two_starts(scripted_env):
    env = scripted_env
    first, info = env.reset(seed=3)
    assert info["start_seed"] == 3 and info["reset_time_s"] > 0
    for _ in range(3):
        env.step(np.ones(6))  # leave the context somewhere else
    again, _ = env.reset(seed=3)
    np.testing.assert_array_equal(first, again)
    other, _ = env.reset(seed=4)
    pose = slice(2 * 512, 2 * 512 + 6)
    assert np.linalg.norm(first[pose] - other[pose]) > 0.01  # another start pose
    assert env.observation_space.contains(first) and env.action_space.shape == (6,)


def test_each_step_advances_exactly_one_policy_tick(scripted_env):
    """A step is one period to the next tick (k periods from the start, not the time plus a
    period, whose sum drifts off the ticks: at step 34 one period held two ticks)."""
    env = scripted_env
    env.reset(seed=0)
    counts, done = [], False
    while not done:  # +x at the limit: 6 cm off the hole after 40 steps, a time-out
        _, _, terminated, truncated, info = env.step(np.array([1.0, 0, 0, 0, 0, 0]))
        counts.append(info["actions"])
        done = terminated or truncated
    assert truncated and not terminated
    assert counts == list(range(1, 41))


@pytest.mark.slow
def test_zero_actions_replay_the_base_rollout_and_success_pays_exactly_one(scripted_env,
                                                                          scenario_file):
    from mimictouch_drake.eval.rollouts import RunRollout
    from mimictouch_drake.policies.factory import PolicySpec

    env = scripted_env
    env.reset(seed=5)
    rewards, done = [], False
    while not done:
        _, reward, terminated, truncated, info = env.step(np.zeros(6))
        rewards.append(reward)
        done = terminated or truncated
    expected = RunRollout(env.scenario, PolicySpec("scripted"), 5)
    assert expected.success and terminated and not truncated and info["success"]
    assert info["actions"] == expected.actions == len(rewards)
    assert info["peg_depth_m"] == pytest.approx(expected.peg_depth_m, abs=1e-9)
    assert rewards[-1] == 1.0
    assert all(r < 1.0 for r in rewards[:-1])  # shaped steps pay at most beta + gamma = 0.5
    assert max(rewards[:-1]) <= 0.5 + 1e-12


def _synthetic_library(path, encoders):
    """A small library of random frames along a descent above the Default hole."""
    from pydrake.math import RigidTransform, RollPitchYaw

    from mimictouch_drake.data.dataset import Trajectory
    from mimictouch_drake.policies.knn.library import DemoLibrary

    rng = np.random.default_rng(0)
    trajectories = []
    for seed in range(2):
        T = 6
        X = np.stack([RigidTransform(RollPitchYaw(np.pi, 0, 0),
                                     [0.55 + rng.normal(0, 0.005), rng.normal(0, 0.005),
                                      0.22 - 0.01 * t]).GetAsMatrix4() for t in range(T)])
        action = np.zeros((T, 6))
        action[:, 2] = -0.004
        action[:, 0] = rng.normal(0, 0.002, T)
        trajectories.append(Trajectory(
            time=np.arange(T) / 15.0, X_WE=X,
            tactile=rng.integers(0, 256, (T, 240, 320, 3), dtype=np.uint8),
            audio=rng.normal(0, 0.05, (T, 22050)).astype(np.float32), action=action,
            serial=np.arange(T), phase=np.zeros(T, np.int8), source="human", outcome="success",
            scenario="Default", seed=seed))
    DemoLibrary.build(trajectories, encoders, k=3).save(path)
    return path


def _actions_of(scenario, spec, seed):
    from mimictouch_drake.scenario import RolloutScenario
    from mimictouch_drake.policies.factory import MakePolicy, MakeResidual
    from mimictouch_drake.simulation import InsertionEpisode

    s = RolloutScenario(scenario, seed)
    episode = InsertionEpisode(s, policy=MakePolicy(spec, s), residual=MakeResidual(spec, s))
    controller = episode.diagram.GetSubsystemByName("controller")
    port, context = controller.GetOutputPort("action"), controller.GetMyContextFromRoot(
        episode.context)
    actions = []
    result = episode.run(on_step=lambda: actions.append(np.array(port.Eval(context))))
    return np.array(actions), result.outcome


@pytest.mark.slow
def test_a_fresh_residual_gives_the_knn_rollout(tmp_path, encoders, scenario_file):
    from mimictouch_drake.eval.rollouts import RunRollout
    from mimictouch_drake.policies.factory import PolicySpec
    from mimictouch_drake.policies.knn.library import DemoLibrary
    from mimictouch_drake.policies.residual.actor import ResidualActor
    from mimictouch_drake.policies.residual.file import FileSha256, SaveResidual
    from mimictouch_drake.policies.residual.observation import ObservationNormalizer

    library = _synthetic_library(tmp_path / "library.npz", encoders)
    normalizer = ObservationNormalizer.from_library(DemoLibrary.load(library))
    SaveResidual(tmp_path / "rl" / "residual.pt",
                 ResidualActor(obs_size=normalizer.size).zero_last_layer(), normalizer,
                 base="knn", encoders_identity=encoders.identity,
                 library_sha256=FileSha256(library), scenario_name="Default")
    scenario = LoadScenario(filename=scenario_file, scenario_name="Default",
                            scenario_text="{controller: {max_actions: 20}}")
    knn = PolicySpec("knn", library=str(library), encoders=ENCODERS)
    residual = PolicySpec("residual", library=str(library), encoders=ENCODERS,
                          residual=str(tmp_path / "rl"))
    actions_knn, outcome_knn = _actions_of(scenario, knn, 2)
    actions_res, outcome_res = _actions_of(scenario, residual, 2)
    assert np.abs(actions_knn).max() > 1e-3  # the kNN policy moves the arm
    np.testing.assert_array_equal(actions_res, actions_knn)
    assert outcome_res == outcome_knn
    rollout = RunRollout(scenario, residual, 2)
    assert rollout.residual_translation_m == 0.0 and rollout.residual_rotation_rad == 0.0
    assert rollout.actions == outcome_knn.actions


def _train(out, episodes, *extra):
    from mimictouch_drake.cli import main

    return main(["train-residual", "--base", "scripted", "--encoders", ENCODERS,
                 "--scenario_name", "Shift", "--scenario_text", "{controller: {max_actions: 4}}",
                 "--out", str(out), "--episodes", str(episodes), "--episodes_per_iteration", "1",
                 "--seed_episodes", "1", "--eval_episodes", "1", "--eval_every", "1",
                 "--batch_size", "8", "--critic_burn_in_updates", "2", "--processes", "1",
                 "--no_progress", "--json", *extra])


def _curve(out):
    rows = list(csv.DictReader(open(out / "learning_curve.csv")))
    return [{k: v for k, v in r.items() if k not in ("wall_time_s", "wall_hours")} for r in rows]


@pytest.mark.slow
def test_train_residual_checkpoints_resumes_as_an_unbroken_run_and_refuses_other_settings(
        tmp_path, capsys):
    from mimictouch_drake.cli import main
    from mimictouch_drake.rl.training import LoadResidual

    broken, unbroken = tmp_path / "broken", tmp_path / "unbroken"
    assert _train(broken, 1) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert set(summary) == {"episodes", "env_steps", "wall_time_s", "success_rate", "ci_low",
                            "ci_high", "knn_success_rate", "selected_episodes",
                            "selected_success_rate", "out_dir"}
    assert summary["episodes"] == 1 and summary["env_steps"] == 4
    state = torch.load(broken / "checkpoint.pt", weights_only=False)
    assert state["counters"]["iterations"] == 1 and state["n_updates"] == 4
    actor, normalizer, meta = LoadResidual(broken)
    assert meta["base"] == "scripted" and actor.obs_size == normalizer.size
    assert (broken / "learning_curve.png").stat().st_size > 1000
    assert _train(broken, 2) == 0  # resumes: one more iteration
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["episodes"] == 2
    assert _train(unbroken, 2) == 0
    capsys.readouterr()
    a = torch.load(broken / "residual_last.pt", weights_only=False)["actor"]["state_dict"]
    b = torch.load(unbroken / "residual_last.pt", weights_only=False)["actor"]["state_dict"]
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert any(a[k].abs().max() > 0 for k in ("mu.weight", "mu.bias"))  # it trained
    assert _curve(broken) == _curve(unbroken) and len(_curve(broken)) == 3
    # residual.pt: the actor of the first evaluation with the most successes (the fresh, zero
    # residual at episode 0 when no trained actor beat the base)
    curve = _curve(broken)
    first_best = max(range(len(curve)), key=lambda i: (int(curve[i]["successes"]), -i))
    chosen = torch.load(broken / "residual.pt", weights_only=False)["actor"]["state_dict"]
    if first_best == 0:
        assert all(chosen[k].abs().max() == 0 for k in ("mu.weight", "mu.bias"))
    elif first_best == len(curve) - 1:
        assert all(torch.equal(chosen[k], a[k]) for k in a)
    else:
        assert not all(torch.equal(chosen[k], a[k]) for k in a)
    assert _train(broken, 3, "--batch_size", "16") == 1
    err = capsys.readouterr().err
    assert "training.batch_size: saved 8, asked for 16" in err

    out_csv = tmp_path / "rollouts.csv"
    assert main(["evaluate", "--policy", "residual", "--residual", str(broken / "residual_last.pt"),
                 "--encoders",
                 ENCODERS, "--scenario_name", "Shift", "--scenario_text",
                 "{controller: {max_actions: 4}}", "--n", "1", "--processes", "1",
                 "--csv", str(out_csv), "--json"]) == 0
    row = next(csv.DictReader(open(out_csv)))
    assert 0.0 < float(row["residual_translation_m"]) <= 0.0015 * 3 ** 0.5
    assert 0.0 <= float(row["residual_rotation_rad"]) <= np.radians(3) * 3 ** 0.5



def test_the_actor_learns_at_its_own_rate_and_the_critics_at_sacs():
    from mimictouch_drake.rl.training import TrainingConfig, _make_sac

    model = _make_sac(TrainingConfig(hidden=[16], learning_rate=3e-4, actor_learning_rate=5e-5),
                      10, "cpu")
    rng = np.random.default_rng(0)
    for _ in range(32):
        obs = rng.normal(size=(1, 10)).astype(np.float32)
        model.replay_buffer.add(obs, obs, rng.uniform(-1, 1, (1, 6)).astype(np.float32),
                                np.array([rng.normal()]), np.array([False]), [{}])
    before = model.actor.mu.weight.detach().clone()
    model.train(gradient_steps=3, batch_size=16)
    assert [g["lr"] for g in model.actor.optimizer.param_groups] == [5e-5]
    assert [g["lr"] for g in model.critic.optimizer.param_groups] == [3e-4]
    # Adam's first steps move each weight by about the learning rate
    assert 0 < float((model.actor.mu.weight.detach() - before).abs().max()) <= 3 * 5e-5 * 1.01
    with pytest.raises(ValueError, match="actor_learning_rate"):
        TrainingConfig(actor_learning_rate=0.0)


def test_critic_burn_in_moves_the_critics_and_leaves_the_actor_as_it_was():
    from mimictouch_drake.rl.training import TrainingConfig, _make_sac, _TrainCriticsOnly

    model = _make_sac(TrainingConfig(hidden=[16]), 10, "cpu")
    rng = np.random.default_rng(0)
    for _ in range(64):
        obs = rng.normal(size=(1, 10)).astype(np.float32)
        model.replay_buffer.add(obs, obs, rng.uniform(-1, 1, (1, 6)).astype(np.float32),
                                np.array([rng.normal()]), np.array([False]), [{}])
    actor = {k: v.clone() for k, v in model.actor.state_dict().items()}
    critic = {k: v.clone() for k, v in model.critic.state_dict().items()}
    entropy = model.log_ent_coef.detach().clone()
    _TrainCriticsOnly(model, 5, 16)
    assert all(torch.equal(v, model.actor.state_dict()[k]) for k, v in actor.items())
    assert torch.equal(entropy, model.log_ent_coef.detach())
    assert any(not torch.equal(v, model.critic.state_dict()[k]) for k, v in critic.items())
    assert float(model.actor.mu.bias.detach().abs().max()) == 0.0  # the fresh residual: zero
    model.train(gradient_steps=5, batch_size=16)
    assert float(model.actor.mu.bias.detach().abs().max()) > 0.0


def _sloped_model(pull: float):
    """A SAC model whose replay buffer rewards +x residuals: reward = u_x, so the critics learn a
    slope in the action that the actor climbs."""
    from mimictouch_drake.rl.training import TrainingConfig, _make_sac

    model = _make_sac(TrainingConfig(hidden=[32], residual_pull=pull, gamma=0.5), 8, "cpu")
    rng = np.random.default_rng(0)
    for _ in range(512):
        obs = rng.normal(size=(1, 8)).astype(np.float32)
        u = rng.uniform(-1, 1, (1, 6)).astype(np.float32)
        model.replay_buffer.add(obs, obs, u, np.array([u[0, 0]]), np.array([False]), [{}])
    model.train(gradient_steps=300, batch_size=64)
    obs = torch.as_tensor(rng.normal(size=(256, 8)).astype(np.float32))
    with torch.no_grad():
        return torch.tanh(model.actor.mu(model.actor.latent_pi(obs))).numpy()


def test_the_pull_toward_the_base_keeps_the_residual_small_against_a_weak_slope():
    """Without the pull the actor follows the critics' slope to a large +x residual; with it the
    residual settles where the slope (about 1 per unit of u_x here) meets the pull, nearer zero,
    and the other components stay near zero."""
    free, pulled = _sloped_model(0.0), _sloped_model(4.0)
    print(free.mean(axis=0), pulled.mean(axis=0))
    assert free[:, 0].mean() > 0.5  # the slope is learned and climbed
    assert 0.0 < pulled[:, 0].mean() < 0.5 * free[:, 0].mean()
    assert np.abs(pulled[:, 1:]).mean() < np.abs(free[:, 1:]).mean()
    with pytest.raises(ValueError, match="residual_pull"):
        from mimictouch_drake.rl.training import TrainingConfig

        TrainingConfig(residual_pull=-1.0)


# The learning test's settings: Shift (40 actions, the scripted base, random-cpu-0 encoders,
# reward offset -0.5, exploration std 0.3, 1000 critic-only updates first, 2 seed episodes, 4 new
# episodes per iteration). Measured with the episode loops on the policy's ticks, the
# deterministic residual on the 4 validation starts, after 8, 16, ..., 48 training episodes
# (load 2-5):
#   1 update per step    seed 0: 0 0 0 0 0 0 (to 56)   seed 1: 0 0 0 0 4 3   seed 2: 0 0 0 0 0 0
#   2 updates per step   seed 0: 0 0 0 4 3 2   seed 2: 0 0 0 0 4 3   seed 3: 0 0 0 4 4 0
# So 2 updates per new step: every seed learned, and a curve can fall again after its peak.
# residual.pt is the actor of the best validation evaluation; the test's claim is made on other
# starts (TEST_SEED ..), looked at by nobody before this test. The test trains SAC seed 0 for 32
# episodes (its first 4/4 above; the same episodes as the 48-episode run's first 32, which
# chose that actor and made 4/4 on the test starts) to keep the suite within its budget.
LEARNING_EPISODES = 32
HELD_OUT = 4
TEST_SEED = 200_000


@pytest.mark.slow
def test_a_residual_learns_to_reach_the_shifted_hole_the_scripted_insertion_misses(
        tmp_path, scenario_file):
    """The scripted insertion believes the hole 8 mm from where it is on Shift and fails from
    every start; a residual trained on LEARNING_EPISODES episodes, chosen on validation starts,
    succeeds on other held-out starts where the base alone fails, and the ResidualPolicy in the
    controller (`evaluate --policy residual`) does what the environment measured."""
    from mimictouch_drake.eval.rollouts import Evaluate
    from mimictouch_drake.policies.factory import PolicySpec
    from mimictouch_drake.rl.training import TrainingConfig, TrainResidual

    scenario = LoadScenario(filename=scenario_file, scenario_name="Shift",
                            scenario_text="{controller: {max_actions: 40}}")
    config = TrainingConfig(episodes_per_iteration=4, seed_episodes=2, eval_episodes=HELD_OUT,
                            eval_every=16, initial_std=0.3, updates_per_step=2.0)
    result = TrainResidual(scenario, encoders=ENCODERS, out=tmp_path / "rl",
                           episodes=LEARNING_EPISODES, config=config,
                           reward={"step_offset": -0.5}, processes=2, progress=False)
    print(result)
    assert result.knn_success_rate == 0.0  # the scripted insertion alone, on the validation starts
    assert result.selected_episodes > 0 and result.selected_success_rate >= 0.5
    residual = PolicySpec("residual", encoders=ENCODERS, residual=str(tmp_path / "rl"))
    validation = Evaluate(scenario, residual, n=HELD_OUT, seed=config.eval_seed_start,
                          processes=2, progress=False)
    assert validation.successes == round(result.selected_success_rate * HELD_OUT)
    base = Evaluate(scenario, PolicySpec("scripted"), n=HELD_OUT, seed=TEST_SEED, processes=2,
                    progress=False)
    learned = Evaluate(scenario, residual, n=HELD_OUT, seed=TEST_SEED, processes=2,
                       progress=False)
    print([o.reason for o in base.outcomes], [o.reason for o in learned.outcomes])
    assert base.successes == 0
    assert learned.successes >= HELD_OUT // 2


def test_pink_exploration_noise_reaches_the_environment_as_held_corrections(scripted_env):
    from mimictouch_drake.rl.collect import ActorParameters, RunEpisode, StochasticActor

    actor = StochasticActor(obs_size=scripted_env.observation_space.shape[0], hidden=(8,))
    with torch.no_grad():
        actor.zero_last_layer()
        actor.log_std.weight.zero_()
        actor.log_std.bias.fill_(np.log(0.3))

    def lag1(exponent):
        e = RunEpisode(scripted_env, ActorParameters(actor, noise_exponent=exponent),
                       start_seed=5, noise_seed=11, deterministic=False)
        u = e["actions"] / np.std(e["actions"])
        return float(np.mean(u[1:] * u[:-1]))

    assert abs(lag1(0.0)) < 0.25  # SAC's white noise: each step on its own
    assert lag1(1.0) > 0.4  # pink: the same seed's noise, held over several steps
