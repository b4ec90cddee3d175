"""A worker builds its diagram once per setting: rollouts on one diagram, reset to each seed's
start (`InsertionEpisode.Reset`), give row for row the outcomes of a new build for each seed,
in whatever order the seeds run."""

from __future__ import annotations

import pytest
import torch
from pydrake.common.yaml import yaml_dump_typed

from mimictouch_drake.data.dataset import write_dataset
from mimictouch_drake.backends.shipping import SpecFiles
from mimictouch_drake.eval.rollouts import RunRollout, _rollout, _rollout_worker
from mimictouch_drake.policies.factory import LoadEncoders, PolicySpec
from mimictouch_drake.scenario import LoadScenario

ENCODERS = "random-cpu-0"
def _reused_and_fresh(scenario, spec, seeds):
    """({seed: outcome} of one worker's state running `seeds` in that order (one diagram),
    {seed: outcome} of a new diagram for each seed)."""
    state = _rollout_worker(({"": yaml_dump_typed(scenario)}, spec), SpecFiles(spec))
    reused = {seed: _rollout(state, ("", seed))[1] for seed in seeds}
    fresh = {seed: RunRollout(state.scenarios[""], spec, seed) for seed in sorted(seeds)}
    return reused, fresh


def _scenario(scenario_file):
    return LoadScenario(filename=scenario_file, scenario_name="Default",
                        scenario_text="{controller: {max_actions: 15}}")


def _assert_identical(reused, fresh):
    assert reused.keys() == fresh.keys()
    for seed in fresh:  # every field but the wall time, floats to the last bit
        assert reused[seed] == fresh[seed], f"seed {seed}"
    offsets = {o.lateral_offset_m for o in fresh.values()}
    assert len(offsets) == len(fresh)  # the seeds' starts really differ


@pytest.mark.slow
def test_a_reused_open_loop_diagram_gives_fresh_outcomes(tmp_path, scenario_file):
    from test_rollouts import _descent, _trajectory  # a sibling test module's demo

    demo = write_dataset(tmp_path / "demo.h5", [_trajectory(_descent())])
    reused, fresh = _reused_and_fresh(_scenario(scenario_file),
                                      PolicySpec("openloop", demo=str(demo)), seeds=(3, 1, 2))
    _assert_identical(reused, fresh)


@pytest.fixture(scope="module")
def library(tmp_path_factory):
    from test_residual_training import _synthetic_library

    path = tmp_path_factory.mktemp("reuse") / "library.npz"
    return _synthetic_library(path, LoadEncoders(ENCODERS))


@pytest.mark.slow
def test_a_reused_knn_diagram_gives_fresh_outcomes_and_serials(library, scenario_file):
    reused, fresh = _reused_and_fresh(
        _scenario(scenario_file), PolicySpec("knn", library=str(library), encoders=ENCODERS),
        seeds=(2, 1))
    _assert_identical(reused, fresh)
    assert all(len(o.serials) == o.actions > 0 for o in fresh.values())


@pytest.mark.slow
def test_a_reused_residual_diagram_gives_fresh_outcomes_and_magnitudes(tmp_path, library,
                                                                        scenario_file):
    from mimictouch_drake.policies.knn.library import DemoLibrary
    from mimictouch_drake.policies.residual.actor import ResidualActor
    from mimictouch_drake.policies.residual.file import FileSha256, SaveResidual
    from mimictouch_drake.policies.residual.observation import ObservationNormalizer

    normalizer = ObservationNormalizer.from_library(DemoLibrary.load(library))
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(0)
        actor = ResidualActor(obs_size=normalizer.size)  # not zeroed: the residual moves
    SaveResidual(tmp_path / "rl" / "residual.pt", actor, normalizer, base="knn",
                 encoders_identity=LoadEncoders(ENCODERS).identity,
                 library_sha256=FileSha256(library), scenario_name="Default")
    spec = PolicySpec("residual", library=str(library), encoders=ENCODERS,
                      residual=str(tmp_path / "rl"))
    reused, fresh = _reused_and_fresh(_scenario(scenario_file), spec, seeds=(1, 2))
    _assert_identical(reused, fresh)
    assert all(o.residual_translation_m > 0 and o.serials for o in fresh.values())


def test_a_reset_episode_records_its_sensors_afresh(scenario_file):
    from mimictouch_drake.simulation import InsertionEpisode

    episode = InsertionEpisode(_scenario(scenario_file), log_sensors=True)
    episode.run(duration=0.2)
    first = episode.streams()
    episode.Reset(episode.scenario.start.seed)
    episode.run(duration=0.2)
    again = episode.streams()
    assert len(first.pose_times) > 0 and len(first.tactile_images) > 0
    for name in ("pose_times", "poses", "tactile_times", "tactile_images", "audio"):
        assert (getattr(again, name) == getattr(first, name)).all(), name
    assert again.audio_start_time == first.audio_start_time
