"""The modality ablation: four weightings of one library, each with its MSE and its rollouts."""

from __future__ import annotations

import csv

import numpy as np
import pytest
from test_rollouts import _descent, _trajectory

from mimictouch_drake.data.dataset import write_dataset
from mimictouch_drake.eval.ablation import RunAblation
from mimictouch_drake.eval.offline import ABLATION_WEIGHTS, offline_mse
from mimictouch_drake.learning.encoders import Encoders
from mimictouch_drake.policies.knn.library import DemoLibrary
from mimictouch_drake.scenario import LoadScenario


def _sensed(traj, seed):
    rng = np.random.default_rng(seed)
    traj.tactile = rng.integers(0, 255, (len(traj), 240, 320, 3), dtype=np.uint8)
    traj.audio = rng.normal(0, 0.01, (len(traj), 22050)).astype(np.float32)
    return traj


@pytest.mark.slow
def test_ablation_writes_the_four_settings_with_their_mse_and_rollouts(tmp_path, scenario_file):
    encoders = Encoders.random(profile="cpu", seed=0)
    train = [_sensed(_trajectory(_descent(n=8, step=s)), i) for i, s in enumerate((0.004, 0.006))]
    test = write_dataset(tmp_path / "test.h5", [_sensed(_trajectory(_descent(n=6)), 9)])
    library = tmp_path / "library.npz"
    DemoLibrary.build(train, encoders, k=2).save(library)
    scenario = LoadScenario(filename=scenario_file, scenario_name="Default",
                            scenario_text="{controller: {max_actions: 4}}")
    rows = RunAblation(scenario, scenario_name="Default", library=str(library),
                       encoders=encoders.identity, test=str(test), n=1, seed=3,
                       out_dir=tmp_path / "ablation", processes=1, progress=False)
    assert [r.modality for r in rows] == ["none", "T", "A", "T+A"]
    assert [(r.w_tactile, r.w_audio, r.w_pose) for r in rows] == list(ABLATION_WEIGHTS.values())
    expected = offline_mse(DemoLibrary.load(library, encoders=encoders),
                           [_sensed(_trajectory(_descent(n=6)), 9)], encoders,
                           weights=ABLATION_WEIGHTS, seed=3)
    assert [r.mse for r in rows] == pytest.approx([expected[r.modality] for r in rows])
    assert all(r.n == 1 and r.successes == 0 for r in rows)  # 4 actions cannot insert
    table = (tmp_path / "ablation" / "ablation.md").read_text()
    assert "| T+A | 1 | 1 | 1 |" in table and "| none | 0 | 0 | 1 |" in table
    written = list(csv.DictReader(open(tmp_path / "ablation" / "ablation.csv")))
    assert [r["modality"] for r in written] == ["none", "T", "A", "T+A"]
    for name in ("none", "T", "A", "TA"):
        outcomes = list(csv.DictReader(open(tmp_path / "ablation" / f"rollouts_{name}.csv")))
        assert [o["seed"] for o in outcomes] == ["3"]
    with pytest.raises(ValueError, match="settings"):
        RunAblation(scenario, scenario_name="Default", library=str(library),
                    encoders=encoders.identity, test=str(test), n=1, seed=3,
                    out_dir=tmp_path / "x", settings=("T", "pose"))
