"""The paper's core claim on its Shift setting: the kNN policy built from simulated HUMAN tactile
demonstrations beats open-loop replay of a demonstration over the same rollout seeds, and touch
(with sound or without) is what makes it better than the pose key alone.

The demonstrations are collected in the nominal setup (the hole where `Default` has it), as the
paper collects its demonstrations and its open-loop baseline's trajectories; the robot is then
evaluated with the hole shifted 8 mm in each of the paper's four directions (the scenarios Shift
(+x), ShiftMinusX, ShiftPlusY, ShiftMinusY) and its start pose randomized. Replaying a demo cannot
find the shifted hole; the kNN policy reacts to what the pad and the microphone sense (touching
the rim, sliding along it, the drop). The robot's defaults make the transfer possible: a grip
near the human's (so the grasp prints on the gel much as the human's did) and a compliant joint
impedance near the simulated hand's (so demonstrated motions press on the rim about as lightly as
the human did, and the peg slides along it instead of turning in the grasp).
"""

from __future__ import annotations

import pytest

from mimictouch_drake.eval.rollouts import Evaluate
from mimictouch_drake.eval.serial_plot import TrendCorrelation
from mimictouch_drake.eval.shifts import EvaluateShifts, HumanDemoLibrary
from mimictouch_drake.policies.factory import PolicySpec
from mimictouch_drake.scenario import LoadScenario

DEMOS, ROLLOUTS, FIRST_SEED = 12, 8, 0

# Measured (random cpu encoders, 12 Default demos, seeds 0-7 in each direction):
#
#   key                     +x   -x   +y   -y   total
#   touch, sound and pose    6    7    1    4   18/32
#   touch and pose           6    5    1    5   17/32
#   sound and pose           5    3    1    4   13/32
#   pose only                6    1    0    1    8/32
#   touch and sound          0    0    0    0    0/32
#   open loop (demo 0)       0                   (on +x only)
#
# All three against pose only is 18 against 8 (Fisher's exact test, two-sided p = 0.02); touch
# and pose against pose only (the paper's "T" against "none"), 17 against 8, p = 0.04. Touch
# leads in -x and -y. +x is the one direction where the pose key does as well: the demos
# approach the hole from -x, so following their slide by pose passes over a hole moved further
# along +x (the peg drops in, and the pose key then picks the demos' insertion). The kNN
# failures: the peg turning in the grasp on the rim, jamming tilted ("not deep enough"), or
# sliding past the hole. Each success climbs through its demos' serial numbers with a Spearman
# trend above 0.7. (Measured with the tactile raster of sensors.tactile.kernels.FillPlanes; before it,
# with cv2.fillPoly, all three made 15/32 and touch and pose 18/32, pose only the same 8/32.)
# With 6 demos all three and pose only tied (16/32 each, measured before the tactile noise's
# per-frame offsets changed).
# The touch-and-pose row (17/32) is measured by benchmarks/shift_directions.py, not asserted here:
# its 32 more rollouts (about 2.5 minutes) were cut to keep the suite within its budget.
POSE_ONLY = (0.0, 0.0, 1.0)


@pytest.fixture(scope="module")
def library(tmp_path_factory, scenario_file):
    """(library file, demos file, encoders): DEMOS successful human demos on Default."""
    return HumanDemoLibrary(tmp_path_factory.mktemp("touch_matters"), DEMOS,
                            scenario_file=scenario_file)


def _knn_over_the_shifts(library, scenario_file, weights=None):
    path, _, encoders = library
    spec = PolicySpec("knn", library=str(path), encoders=encoders.identity, weights=weights)
    evaluations = EvaluateShifts(spec, n=ROLLOUTS, seed=FIRST_SEED, scenario_file=scenario_file,
                                 processes=2)
    for direction, e in evaluations.items():
        print(direction, weights, e.summary(), [o.reason for o in e.outcomes])
    return evaluations


@pytest.fixture(scope="module")
def knn_over_the_shifts(library, scenario_file):
    """{direction: Evaluation} of the kNN policy (touch, sound and pose), seeds FIRST_SEED ..:
    one evaluation that the tests below share."""
    return _knn_over_the_shifts(library, scenario_file)


@pytest.mark.slow
def test_knn_from_human_demos_beats_open_loop_replay_on_shift(library, knn_over_the_shifts,
                                                             scenario_file):
    _, demos, _ = library
    shift = LoadScenario(filename=scenario_file, scenario_name="Shift")
    replay = Evaluate(shift, PolicySpec("openloop", demo=str(demos), demo_index=0), n=ROLLOUTS,
                      seed=FIRST_SEED, processes=2, progress=False)
    print("openloop", replay.summary(), [o.reason for o in replay.outcomes])
    assert knn_over_the_shifts["+x"].successes > replay.successes


@pytest.mark.slow
def test_successful_rollouts_follow_the_demos_in_order(knn_over_the_shifts):
    """The paper's action serial numbers: policies from human demos climb through their demos'
    steps (a linear trend). Each success here records one serial per policy step, and ranks them
    against the step with a Spearman correlation above 0.7."""
    successes = [o for e in knn_over_the_shifts.values() for o in e.outcomes if o.success]
    assert successes
    for outcome in successes:
        assert len(outcome.serials) >= outcome.actions - 1
        assert min(outcome.serials) >= 0
        assert TrendCorrelation(outcome.serials) > 0.7, outcome.serials


@pytest.fixture(scope="module")
def pose_key_over_the_shifts(library, scenario_file):
    """The same evaluation with the pose key alone (the paper's ablation "none")."""
    return _knn_over_the_shifts(library, scenario_file, weights=POSE_ONLY)


def _successes(evaluations) -> int:
    return sum(e.successes for e in evaluations.values())


@pytest.mark.slow
def test_touch_and_sound_beat_the_pose_key_alone_over_the_four_shifts(knn_over_the_shifts,
                                                                      pose_key_over_the_shifts):
    assert _successes(knn_over_the_shifts) > _successes(pose_key_over_the_shifts)
