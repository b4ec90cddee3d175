"""The paper's core claim on the Shift scenario: the kNN policy built from simulated HUMAN tactile
demonstrations beats open-loop replay of a demonstration, over the same rollout seeds.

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
from mimictouch_drake.learning.encoders import Encoders
from mimictouch_drake.learning.knn import DemoLibrary
from mimictouch_drake.scenario import LoadScenario

DEMOS, ROLLOUTS, FIRST_SEED = 6, 4, 0

# Measured (random cpu encoders, 6 Default demos, Shift seeds 0-7): kNN 4/8 (seeds 0-3: 3/4),
# open loop 0/8. The kNN failures: the peg enters the hole but jams tilted ("not deep enough").
# Before the robot's defaults changed (40 N grip, libfranka's stiff default joint impedance) both
# made 0/8: the grasp's print set the robot's frames apart from the human's, and the stiff arm
# pressed the peg onto the rim so hard that friction held its bottom while the arm slid on.


@pytest.mark.slow
def test_knn_from_human_demos_beats_open_loop_replay_on_shift(tmp_path, scenario_file):
    nominal = LoadScenario(filename=scenario_file, scenario_name="Default")
    demos = tmp_path / "demos.h5"
    Collect("human", nominal, scenario_name="Default", n=DEMOS, seed=0, out=demos,
            usable_only=True, progress=False)
    good = [t for t in read_dataset(demos, load_raw=False) if t.outcome == "success"]
    assert len(good) == DEMOS
    encoders = Encoders.random(profile="cpu", seed=0)
    library = tmp_path / "library.npz"
    DemoLibrary.build(good, encoders).save(library)

    shift = LoadScenario(filename=scenario_file, scenario_name="Shift")
    knn = Evaluate(shift, PolicySpec("knn", library=str(library), encoders=encoders.identity),
                   n=ROLLOUTS, seed=FIRST_SEED, processes=2, progress=False)
    replay = Evaluate(shift, PolicySpec("openloop", demo=str(demos), demo_index=0),
                      n=ROLLOUTS, seed=FIRST_SEED, processes=2, progress=False)
    print("knn", knn.summary(), [o.reason for o in knn.outcomes])
    print("openloop", replay.summary(), [o.reason for o in replay.outcomes])
    assert knn.successes > replay.successes
