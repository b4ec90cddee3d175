"""The simulated human demonstrator: its hand model, its success by feel, its dependence on touch,
the variation between demos, the camera-frame pose stream and the processing to a Trajectory."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest
import yaml
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant

from mimictouch_drake.actions import ApplyDeltaPose
from mimictouch_drake.demos.calibration import transform_error
from mimictouch_drake.demos.collect import PAPER_MIX
from mimictouch_drake.demos.human.recording import (HumanDemoConfig, HumanDemoEpisode,
                                                    collect_human_demo, process_human_demo)
from mimictouch_drake.demos.human.station import (CHAIN_JOINTS, HUMAN_URDF, DemoKind,
                                                  MakeHumanStation)
from mimictouch_drake.demos.human.strategy import DONE, GIVE_UP, PHASE_NAMES, SLIDE
from mimictouch_drake.panda import X_HE
from mimictouch_drake.scenario import LoadScenario
from mimictouch_drake.station import MakeStation

ROOT = Path(__file__).resolve().parents[1]
SEEDS = range(10)


@pytest.fixture(scope="module")
def default_scenario(scenario_file):
    return LoadScenario(filename=scenario_file, scenario_name="Default")


def _run(scenario, seeds, **config):
    return [HumanDemoEpisode(scenario, s, HumanDemoConfig(**config)).run() for s in seeds]


@pytest.fixture(scope="module")
def nominal_results(default_scenario):
    return _run(default_scenario, SEEDS, failure_share=0.0, suboptimal_share=0.0)


def test_human_hand_urdf_is_generated_and_loads(tmp_path):
    spec = importlib.util.spec_from_file_location(
        "make_panda_urdf", ROOT / "models" / "panda" / "make_panda_urdf.py")
    generator = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(generator)
    generator.main_human(tmp_path)
    assert (tmp_path / "human_hand.urdf").read_bytes() == HUMAN_URDF.read_bytes(), (
        "human_hand.urdf is stale: run python models/panda/make_panda_urdf.py")
    # The thumb is skin: softer than the gel, and the chain has the six PD-able joints.
    assert generator.THUMB_MODULUS < generator.PAD_MODULUS
    plant = MultibodyPlant(time_step=1e-3)
    (hand,) = Parser(plant).AddModels(str(HUMAN_URDF))
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("human_base", hand))
    plant.Finalize()
    assert plant.num_positions() == 8 and plant.num_actuators() == 8
    kinds = [plant.GetJointByName(n).type_name() for n in CHAIN_JOINTS]
    assert kinds == ["prismatic"] * 3 + ["revolute"] * 3
    assert plant.HasFrameNamed("tactile_pad")


@pytest.mark.slow
def test_nominal_demos_succeed(nominal_results):
    successes = sum(r["success"] for r in nominal_results)
    assert successes >= 8, [r["insertion"] for r in nominal_results]
    for r in nominal_results:
        if r["success"]:
            assert r["outcome"] == "success" and r["insertion"].in_grasp


def _ended_by_the_person(r, config=HumanDemoConfig()):
    """The person said done or gave up, and the run stopped soon after, before its time limit."""
    return (r["human_phases"][-1] in (DONE, GIVE_UP)
            and r["sim_time_s"] <= config.give_up_time + 0.35 < config.duration)


@pytest.mark.slow
def test_success_depends_on_touch(default_scenario, nominal_results):
    """Blanked, the person cannot feel the rim: their slide keeps pressing for a load they cannot
    feel, the peg jams and twists out of the grip (or they give up). Every demo, nominal or
    blanked, ends by the person (done or given up), never by the run's time limit."""
    blanked = _run(default_scenario, range(5), failure_share=0.0, suboptimal_share=0.0,
                   blank_touch=True)
    nominal = sum(r["success"] for r in nominal_results) / len(nominal_results)
    assert sum(r["success"] for r in blanked) / len(blanked) <= nominal / 2
    for r in blanked:
        assert _ended_by_the_person(r), (PHASE_NAMES[r["human_phases"][-1]], r["sim_time_s"])
        if not r["success"]:
            assert r["outcome"] == "failure"
            assert not r["insertion"].in_grasp or r["human_phases"][-1] == GIVE_UP
    assert all(_ended_by_the_person(r) and r["insertion"].in_grasp for r in nominal_results)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["Shift", "Tilt10", "TwoStage"])
def test_human_inserts_by_feel_on_the_generalization_holes(scenario_file, name):
    """The shifted hole, the 10-degree tilted hole and the two-stage flared hole: nominal demos
    succeed after touching and sliding on the rim; the same person with touch blanked fails."""
    scenario = LoadScenario(filename=scenario_file, scenario_name=name)
    nominal = _run(scenario, range(3), failure_share=0.0, suboptimal_share=0.0)
    for r in nominal:
        assert r["success"] and r["outcome"] == "success", (name, r["insertion"])
        assert SLIDE in r["human_phases"] and r["human_phases"][-1] == DONE
        assert np.isin([1, 2], r["phases"]).any()  # it did touch the rim before going in
    (blanked,) = _run(scenario, [3], failure_share=0.0, suboptimal_share=0.0, blank_touch=True)
    assert not blanked["success"] and _ended_by_the_person(blanked), blanked["insertion"]


def test_demo_kinds_come_in_the_configured_shares():
    config = HumanDemoConfig(**PAPER_MIX)
    kinds = [DemoKind(seed, config) for seed in range(400)]
    failing = sum(k in ("careless", "quitter") for k in kinds) / len(kinds)
    suboptimal = kinds.count("suboptimal") / len(kinds)
    # Binomial over 400 draws: a standard deviation of 1.8 points around 15%.
    assert abs(failing - PAPER_MIX["failure_share"]) < 0.05
    assert abs(suboptimal - PAPER_MIX["suboptimal_share"]) < 0.05
    assert 0.3 < kinds.count("careless") / max(1, failing * len(kinds)) < 0.7
    assert set(DemoKind(s, HumanDemoConfig()) for s in range(50)) == {"nominal"}
    with pytest.raises(ValueError, match="failure_share"):
        HumanDemoConfig(failure_share=-0.1).validate()
    with pytest.raises(ValueError, match="give_up_time"):
        HumanDemoConfig(give_up_time=8.0).validate()


def test_the_human_fingertip_holds_peg_and_gel_as_the_robot_hand_does(default_scenario,
                                                                       scenario_file):
    """The tracked frame E is the robot's panda_ee: the same peg pose and gel pose relative to it
    at the start, and the robot's start poses inside the spread of the human's."""
    def relative(diagram, hand_body):
        plant = diagram.GetSubsystemByName("plant")
        context = plant.CreateDefaultContext()
        X_WE = plant.GetBodyByName(hand_body).EvalPoseInWorld(context) @ X_HE
        return [X_WE.InvertAndCompose(plant.GetBodyByName("peg").EvalPoseInWorld(context)),
                X_WE.InvertAndCompose(plant.GetFrameByName("tactile_pad").CalcPoseInWorld(context)),
                X_WE.InvertAndCompose(plant.GetFrameByName("peg_bottom").CalcPoseInWorld(context))]

    robot = relative(MakeStation(default_scenario, sensors=False), "panda_hand")
    human = relative(MakeHumanStation(default_scenario, 0, HumanDemoConfig())[0], "human_hand")
    for X_r, X_h in zip(robot, human):
        np.testing.assert_allclose(X_h.GetAsMatrix4(), X_r.GetAsMatrix4(), atol=2e-4)
    config = HumanDemoConfig()
    names = yaml.safe_load(Path(scenario_file).read_text())
    for name in names:  # the human starts around the robot's nominal start, spread wider
        start = LoadScenario(filename=scenario_file, scenario_name=name).start
        assert np.all(np.asarray(config.start_translation_range) >= start.translation_range), name
        assert np.all(np.asarray(config.start_rpy_range_deg) >= start.rpy_range_deg), name


@pytest.mark.slow
def test_demos_vary(nominal_results):
    durations = np.array([r["sim_time_s"] for r in nominal_results])
    assert len(np.unique(np.round(durations, 3))) >= 5
    assert 3.5 <= np.median(durations) <= 6.5 and durations.max() <= 7.0
    starts = [r["streams_world"].poses[0, :3, 3] for r in nominal_results]
    assert min(np.linalg.norm(a - b) for i, a in enumerate(starts) for b in starts[i + 1:]) > 1e-3
    tilts = {round(r["style"].tilt, 4) for r in nominal_results}
    assert len(tilts) == len(nominal_results)
    # The ground-truth phases go from no contact through touching or sliding to inserted.
    for r in nominal_results:
        if r["success"]:
            phases = r["phases"]
            assert phases[0] == 0 and phases[-1] == 3 and np.isin([1, 2], phases).any()


@pytest.mark.slow
def test_outcome_labels_follow_what_happened(default_scenario):
    """A careless, a quitting and a sub-optimal demo of the paper's mix: each label is what the
    success function found (the failing kinds fail; a sub-optimal success is "suboptimal")."""
    config = HumanDemoConfig(**PAPER_MIX)
    seeds = {"careless": 11, "quitter": 28, "suboptimal": 4}
    for kind, seed in seeds.items():
        assert DemoKind(seed, config) == kind
        r = HumanDemoEpisode(default_scenario, seed, config).run()
        assert r["kind"] == kind
        expected = ("failure" if not r["insertion"].success else
                    "suboptimal" if kind == "suboptimal" else "success")
        assert r["outcome"] == expected and r["success"] == r["insertion"].success
        assert _ended_by_the_person(r)
        if kind != "suboptimal":
            assert not r["success"], (kind, r["insertion"])
        else:
            assert r["success"] and r["outcome"] == "suboptimal", r["insertion"]


@pytest.mark.slow
def test_camera_stream_and_processed_trajectory(default_scenario):
    config = HumanDemoConfig()
    raw, info = collect_human_demo(default_scenario, 3, config)
    # 60 Hz, in the camera frame, with outliers.
    np.testing.assert_allclose(np.diff(raw.pose_times), 1 / 60, atol=1e-9)
    assert len(info["outliers"]) > 0
    X_WC = info["X_WC"]
    world = np.einsum("ij,njk->nik", X_WC, raw.poses)
    inliers = np.setdiff1d(np.arange(len(raw.poses)), info["outliers"])
    assert np.linalg.norm(raw.poses[:, :3, 3] - world[:, :3, 3], axis=1).min() > 0.1
    # Back in the world frame the inliers follow the fingertip within the tracking noise.
    episode = HumanDemoEpisode(default_scenario, 3, config).run()
    truth = episode["streams_world"].poses
    err = np.linalg.norm(world[inliers, :3, 3] - truth[inliers, :3, 3], axis=1)
    assert np.median(err) < 2e-3
    outlier_err = np.linalg.norm(world[info["outliers"], :3, 3] - truth[info["outliers"], :3, 3], axis=1)
    assert outlier_err.min() > 0.01

    traj, X_RC = process_human_demo(raw, info, scenario_name="Default")
    traj.validate("test")
    assert traj.source == "human" and traj.outcome == info["outcome"]
    assert 50 <= len(traj.time) <= 100
    dp, dr = transform_error(X_RC, X_WC)
    assert dp < 0.005 and dr < 1.0
    for k in range(len(traj.time) - 1):
        X_next = ApplyDeltaPose(RigidTransform(traj.X_WE[k]), traj.action[k])
        np.testing.assert_allclose(X_next.GetAsMatrix4(), traj.X_WE[k + 1], atol=1e-9)
    # The filtered poses follow the true fingertip (the outliers removed, the noise smoothed).
    true_at = np.array([truth[np.argmin(np.abs(episode["streams_world"].pose_times - t)), :3, 3]
                        for t in traj.time])
    # (A residual outlier the IQR rule misses can leave a ~1 cm blip; most samples are close.)
    err = np.linalg.norm(traj.X_WE[:, :3, 3] - true_at, axis=1)
    assert np.median(err) < 1.5e-3 and np.percentile(err, 90) < 5e-3
    assert traj.phase[-1] == 3 if info["success"] else True
