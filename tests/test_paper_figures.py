"""The paper's action-magnitude figure (eval/paper_figures.py): the two parts of each action are
what the ActionComposer received, step by step, and tracing changes nothing."""

from __future__ import annotations

import numpy as np
import pytest

from mimictouch_drake.eval.paper_figures import TraceActions, WriteActionMagnitudes
from mimictouch_drake.eval.rollouts import RunRollout
from mimictouch_drake.policies.factory import PolicySpec
from mimictouch_drake.scenario import LoadScenario


@pytest.mark.slow
def test_traced_actions_are_the_composers_inputs_and_the_rollout_is_unchanged(tmp_path,
                                                                              scenario_file):
    scenario = LoadScenario(filename=scenario_file, scenario_name="Default",
                            scenario_text="{controller: {max_actions: 12}}")
    spec = PolicySpec("scripted")
    trace = TraceActions(scenario, spec, 2)
    assert trace.outcome == RunRollout(scenario, spec, 2)
    # One row per policy period of the episode; no residual in this controller: exactly zero.
    assert trace.offline.shape == trace.residual.shape == (trace.outcome.actions, 6)
    assert not trace.residual.any()
    # The scripted insertion moves towards the hole at the start: its steps are not zero.
    assert np.linalg.norm(trace.offline[:5, :3], axis=1).min() > 1e-4
    WriteActionMagnitudes([trace], tmp_path / "actions.png")
    assert (tmp_path / "actions.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_magnitude_figure_needs_a_rollout(tmp_path):
    with pytest.raises(ValueError, match="no rollouts"):
        WriteActionMagnitudes([], tmp_path / "x.png")
