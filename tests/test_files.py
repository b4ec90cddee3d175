"""files.ConfigDifferences: what a resumed run's configuration changes, named leaf by leaf."""

from mimictouch_drake.files import ConfigDifferences


def test_config_differences_name_each_changed_leaf_and_nothing_else():
    saved = {"lr": 0.001, "hidden": [256, 256], "reward": {"alpha": 0.5, "beta": 0.3},
             "scenario": "x" * 100}
    same = {"lr": 0.001, "hidden": (256, 256), "reward": {"beta": 0.3, "alpha": 0.5},
            "scenario": "x" * 100}
    assert ConfigDifferences(saved, same) == []  # a tuple is the list a JSON file gives back
    wanted = {"lr": 0.002, "hidden": [256, 256], "reward": {"alpha": 0.5, "beta": 0.1},
              "scenario": "y" * 100, "new": 1}
    diffs = ConfigDifferences(saved, wanted)
    assert diffs[0] == "lr: saved 0.001, asked for 0.002"
    assert diffs[1] == "new: saved None, asked for 1"
    assert diffs[2] == "reward.beta: saved 0.3, asked for 0.1"
    assert diffs[3].startswith("scenario: saved 'xxx") and len(diffs) == 4
    assert all(len(part) <= 60 for part in diffs[3].split(", asked for ")[1:])
