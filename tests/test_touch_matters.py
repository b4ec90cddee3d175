"""The paper's core claim on the Shift scenario: the kNN policy built from simulated HUMAN tactile
demonstrations beats open-loop replay of a demonstration, over the same rollout seeds; and the
part of it we do not reproduce yet: that touch and sound are what make it better.

The demonstrations are collected in the nominal setup (the hole where `Default` has it), as the
paper collects its demonstrations and its open-loop baseline's trajectories; the robot is then
evaluated with the hole shifted 8 mm and its start pose randomized. Replaying a demo cannot
find the shifted hole; the kNN policy reacts to what the pad and the microphone sense (touching
the rim, sliding along it, the drop). The robot's defaults make the transfer possible: a grip
near the human's (so the grasp prints on the gel much as the human's did) and a compliant joint
impedance near the simulated hand's (so demonstrated motions press on the rim about as lightly as
the human did, and the peg slides along it instead of turning in the grasp).
"""

from __future__ import annotations

import pytest

from mimictouch_drake.data.dataset import read_dataset
from mimictouch_drake.demos.collect import Collect
from mimictouch_drake.eval.rollouts import Evaluate, PolicySpec
from mimictouch_drake.eval.serial_plot import TrendCorrelation
from mimictouch_drake.learning.encoders import Encoders
from mimictouch_drake.learning.knn import DemoLibrary
from mimictouch_drake.scenario import LoadScenario

DEMOS, ROLLOUTS, FIRST_SEED = 6, 4, 0

# Measured (random cpu encoders, 6 Default demos, Shift seeds 0-7): kNN 4/8 (seeds 0-3: 3/4),
# open loop 0/8. The kNN failures: the peg enters the hole but jams tilted ("not deep enough").
# Before the robot's defaults changed (40 N grip, libfranka's stiff default joint impedance) both
# made 0/8: the grasp's print set the robot's frames apart from the human's, and the stiff arm
# pressed the peg onto the rim so hard that friction held its bottom while the arm slid on.
#
# Touch does not yet add to the pose key, though: the same library with pose only made 7/8 on
# seeds 0-7 (seeds 0-3: 3/4), touch + pose 6/8, sound + pose 6/8, all three 4/8; with the cpu
# encoders trained by the full pipeline (20 demos) all three 3/8, pose only 4/8. Following the
# nearest demo's slide by pose finds the shifted hole as well as the lookup with touch does (the
# peg drops in when it passes over the hole, and the pose key then picks the demos' insertion).
POSE_ONLY = (0.0, 0.0, 1.0)
TOUCH_ADDS_NOTHING = ("the pose key alone does as well on Shift (3/4 on seeds 0-3, 7/8 on 0-7) as "
                      "with touch and sound (3/4, 4/8); strict, so that a fix shows as XPASS")


@pytest.fixture(scope="module")
def library(tmp_path_factory, scenario_file):
    """(library file, demos file, encoders): DEMOS successful human demos on Default."""
    folder = tmp_path_factory.mktemp("touch_matters")
    nominal = LoadScenario(filename=scenario_file, scenario_name="Default")
    demos = folder / "demos.h5"
    Collect("human", nominal, scenario_name="Default", n=DEMOS, seed=0, out=demos,
            usable_only=True, progress=False)
    good = [t for t in read_dataset(demos, load_raw=False) if t.outcome == "success"]
    assert len(good) == DEMOS
    encoders = Encoders.random(profile="cpu", seed=0)
    path = folder / "library.npz"
    DemoLibrary.build(good, encoders).save(path)
    return path, demos, encoders


def _evaluate(scenario_file, spec):
    shift = LoadScenario(filename=scenario_file, scenario_name="Shift")
    evaluation = Evaluate(shift, spec, n=ROLLOUTS, seed=FIRST_SEED, processes=2, progress=False)
    print(spec.kind, spec.weights, evaluation.summary(), [o.reason for o in evaluation.outcomes])
    return evaluation


@pytest.fixture(scope="module")
def knn_on_shift(library, scenario_file):
    """The kNN policy (touch, sound and pose) on Shift, seeds FIRST_SEED ..: one evaluation that
    the tests below share."""
    path, _, encoders = library
    return _evaluate(scenario_file, PolicySpec("knn", library=str(path),
                                               encoders=encoders.identity))


@pytest.mark.slow
def test_knn_from_human_demos_beats_open_loop_replay_on_shift(library, knn_on_shift,
                                                             scenario_file):
    _, demos, _ = library
    replay = _evaluate(scenario_file, PolicySpec("openloop", demo=str(demos), demo_index=0))
    assert knn_on_shift.successes > replay.successes


@pytest.mark.slow
def test_successful_rollouts_follow_the_demos_in_order(knn_on_shift):
    """The paper's action serial numbers: policies from human demos climb through their demos'
    steps (a linear trend). Each success here records one serial per policy step, and ranks them
    against the step with a Spearman correlation above 0.7 (measured 0.96 and 0.85 for seeds 0
    and 2)."""
    successes = [o for o in knn_on_shift.outcomes if o.success]
    assert successes
    for outcome in successes:
        assert len(outcome.serials) >= outcome.actions - 1
        assert min(outcome.serials) >= 0
        assert TrendCorrelation(outcome.serials) > 0.7, outcome.serials


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason=TOUCH_ADDS_NOTHING)
def test_touch_and_sound_beat_the_pose_key_alone_on_shift(library, knn_on_shift, scenario_file):
    path, _, encoders = library
    pose = _evaluate(scenario_file, PolicySpec("knn", library=str(path), encoders=encoders.identity,
                                               weights=POSE_ONLY))
    assert knn_on_shift.successes > pose.successes
