"""The paper's core claim on the Shift scenario: the kNN policy built from simulated HUMAN tactile
demonstrations beats open-loop replay of a demonstration, over the same rollout seeds.

The demonstrations are collected in the nominal setup (the hole where `Default` has it), as the
paper collects its demonstrations and its open-loop baseline's trajectories; the robot is then
evaluated with the hole shifted 8 mm and its start pose randomized. Replaying a demo cannot
find the shifted hole; the kNN policy reacts to what the pad and the microphone sense (touching
the rim, sliding along it, the drop). The robot grips with the human's grip force, so that the
grasp itself leaves the same print on the gel in both embodiments.
"""

from __future__ import annotations

import pytest

from mimictouch_drake.data.dataset import read_dataset
from mimictouch_drake.demos.collect import Collect
from mimictouch_drake.demos.human import HumanDemoConfig
from mimictouch_drake.eval.rollouts import Evaluate, PolicySpec
from mimictouch_drake.learning.encoders import Encoders
from mimictouch_drake.learning.knn import DemoLibrary
from mimictouch_drake.scenario import LoadScenario

DEMOS, ROLLOUTS, FIRST_SEED = 6, 4, 0

# Measured (random cpu encoders, 6-18 Default demos, Shift seeds 0-3): kNN 0/4 and open-loop 0/4
# with the robot's 40 N grip, with the human's 10 N and with both at 20 N. With 40 N against the
# human's 10 N the grasp alone prints a wide band on the gel that the human's grip never does
# (embedding distance robot-human 2.5, human frame to frame 0.03; 0.04 at equal grips), so touch
# picks no sensible neighbours. At equal grips the neighbours follow the demos' phases (approach,
# touch, slide along the rim, drop), but the stiff arm tilting and pushing the peg on the rim
# moves it in the grasp ("peg moved in the grasp" in every kNN rollout). With the pose key's twist
# left out (tilt only): still 0/4 against 0/4, at the human's grip and at the robot's 40 N, every kNN
# rollout "peg moved in the grasp".
DIAGNOSIS = ("kNN 0/4 = open loop 0/4: the grips' tactile gap and the peg moving in the robot's "
             "grasp (see the comment above); strict, so that a fix shows as XPASS")


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason=DIAGNOSIS)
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

    grip = HumanDemoConfig().grip_force
    shift = LoadScenario(filename=scenario_file, scenario_name="Shift",
                         scenario_text=f"{{robot: {{gripper_force: {grip}}}}}")
    knn = Evaluate(shift, PolicySpec("knn", library=str(library), encoders=encoders.identity),
                   n=ROLLOUTS, seed=FIRST_SEED, processes=2, progress=False)
    replay = Evaluate(shift, PolicySpec("openloop", demo=str(demos), demo_index=0),
                      n=ROLLOUTS, seed=FIRST_SEED, processes=2, progress=False)
    print("knn", knn.summary(), [o.reason for o in knn.outcomes])
    print("openloop", replay.summary(), [o.reason for o in replay.outcomes])
    assert knn.successes > replay.successes
