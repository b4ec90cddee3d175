"""The paper's core claim on the nominal hole: the kNN policy built from simulated HUMAN tactile
demonstrations succeeds where open-loop replay of a demonstration does not, and touch and sound
are what make it succeed (the paper's modality ablation: T+A 10/25 against none 1/25).

The demonstrations are collected on `Default`, as the paper collects its demonstrations; the
robot is evaluated on `Default` with its start pose randomized. Replaying a demo from another
start misses the hole; the kNN policy reacts to what the pad and the microphone sense (touching
the rim, sliding along it, the drop); with the pose key alone it follows the demos' slide past
the hole. The robot's defaults make the transfer possible: a grip near the human's (so the grasp
prints on the gel much as the human's did) and a compliant joint impedance near the simulated
hand's (docs/results.md, "Two settings of the robot").

The seeds are fixed, not tuned: start seeds 400-424 were chosen in session 11 for another
experiment (the resting-frame test of docs/learning.md) before any of the figures below was
measured, and nothing was chosen on them since. The encoders are random (`random-cpu-0`): the
suite cannot train cpu encoders in its budget, and trained ones do not yet beat random ones
(docs/learning.md, "Does training help the encoders?"; issue 18).
"""

from __future__ import annotations

import pytest

from mimictouch_drake.eval.rollouts import Evaluate
from mimictouch_drake.eval.serial_plot import TrendCorrelation
from mimictouch_drake.eval.shifts import HumanDemoLibrary
from mimictouch_drake.policies.factory import PolicySpec
from mimictouch_drake.scenario import LoadScenario
from mimictouch_drake.statistics import FisherExactP

DEMOS, ROLLOUTS, OPEN_LOOP_ROLLOUTS, FIRST_SEED = 12, 25, 8, 400

# Measured with this module's own library (12 Default demos collected by today's code, random
# cpu encoders, k as its build validates it), Default, seeds 400-424, on 2026-12-21:
#
#   key                     successes   failures: not deep enough / missed / turned in the grasp
#   touch, sound and pose   12/25       10 / 2 / 1
#   pose only                5/25        2 / 9 / 9
#
# Fisher's exact one-sided p = 0.036. (Session 12's lib12, demos collected by older code, made
# 12/25 against 1/25 on the same seeds, with touch and pose 9/25 and sound and pose 7/25:
# docs/results.md, "`ablation`: the paper's modality ablation".) The single-input rows are
# measured by `mimictouch ablation`, not asserted here: 50 more rollouts do not fit the suite's
# budget.
POSE_ONLY = (0.0, 0.0, 1.0)


@pytest.fixture(scope="module")
def library(tmp_path_factory, scenario_file):
    """(library file, demos file, encoders): DEMOS successful human demos on Default."""
    return HumanDemoLibrary(tmp_path_factory.mktemp("touch_matters"), DEMOS,
                            scenario_file=scenario_file)


def _knn(library, scenario_file, weights=None):
    path, _, encoders = library
    spec = PolicySpec("knn", library=str(path), encoders=encoders.identity, weights=weights)
    scenario = LoadScenario(filename=scenario_file, scenario_name="Default")
    e = Evaluate(scenario, spec, n=ROLLOUTS, seed=FIRST_SEED, processes=2, progress=False)
    print(weights, e.summary(), [o.reason for o in e.outcomes])
    return e


@pytest.fixture(scope="module")
def knn(library, scenario_file):
    """The kNN policy with touch, sound and pose on Default, seeds FIRST_SEED .. + ROLLOUTS."""
    return _knn(library, scenario_file)


@pytest.fixture(scope="module")
def pose_key(library, scenario_file):
    """The same evaluation with the pose key alone (the paper's ablation "none")."""
    return _knn(library, scenario_file, weights=POSE_ONLY)


@pytest.mark.slow
def test_touch_and_sound_beat_the_pose_key_alone_on_the_nominal_hole(knn, pose_key):
    assert knn.successes > pose_key.successes
    assert FisherExactP(knn.successes, ROLLOUTS, pose_key.successes, ROLLOUTS) < 0.05


@pytest.mark.slow
def test_knn_from_human_demos_beats_open_loop_replay_from_the_same_starts(library, knn,
                                                                         scenario_file):
    _, demos, _ = library
    scenario = LoadScenario(filename=scenario_file, scenario_name="Default")
    replay = Evaluate(scenario, PolicySpec("openloop", demo=str(demos), demo_index=0),
                      n=OPEN_LOOP_ROLLOUTS, seed=FIRST_SEED, processes=2, progress=False)
    print("openloop", replay.summary(), [o.reason for o in replay.outcomes])
    seeds = {o.seed for o in replay.outcomes}
    assert sum(o.success for o in knn.outcomes if o.seed in seeds) > replay.successes


@pytest.mark.slow
def test_successful_rollouts_follow_the_demos_in_order(knn):
    """The paper's action serial numbers: policies from human demos climb through their demos'
    steps (a linear trend). Each success here records one serial per policy step, and ranks them
    against the step with a Spearman correlation above 0.7."""
    successes = [o for o in knn.outcomes if o.success]
    assert successes
    for outcome in successes:
        assert len(outcome.serials) >= outcome.actions - 1
        assert min(outcome.serials) >= 0
        assert TrendCorrelation(outcome.serials) > 0.7, outcome.serials
