"""HumanDemoEpisode: one simulated human demonstration run until the person is done or gives up,
judged by the success function, with the ground-truth contact phases and the logged streams."""

from __future__ import annotations

import time

import numpy as np
from pydrake.geometry import GeometryId
from pydrake.math import RigidTransform
from pydrake.multibody.plant import ContactResults
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator

from mimictouch_drake.demos.human.config import HumanDemoConfig
from mimictouch_drake.demos.human.station import HAND_BODY, MakeHumanStation
from mimictouch_drake.demos.human.strategy import DONE, GIVE_UP
from mimictouch_drake.panda import X_EP, X_HE
from mimictouch_drake.scenario import Scenario
from mimictouch_drake.success import EvaluateInsertion
from mimictouch_drake.world import FIXTURES


def ContactPhase(results: ContactResults, peg_geometries: set[GeometryId],
                 fixture_geometries: set[GeometryId], X_WF: RigidTransform, p_WB: np.ndarray,
                 r_hole: float, v_slide: float) -> int:
    """Ground truth: 0 no peg-fixture contact, 1 touching the rim, 2 sliding, 3 inserted.

    Sliding is the peg's bottom moving over 2 mm/s while it touches the fixture: a stuck peg (the
    gel shearing) measured at most 0.6 mm/s, slow demos slide at 4.3-4.9 mm/s, others 10-46 mm/s."""
    p_FB = X_WF.inverse() @ p_WB
    if -p_FB[2] > 0.002 and np.linalg.norm(p_FB[:2]) <= r_hole:
        return 3
    for i in range(results.num_hydroelastic_contacts()):
        s = results.hydroelastic_contact_info(i).contact_surface()
        pair = {s.id_M(), s.id_N()}
        if pair & peg_geometries and pair & fixture_geometries:
            return 2 if v_slide > 0.002 else 1
    return 0



class HumanDemoEpisode:
    """One simulated human demonstration: build, run until the person is done, judge, log."""

    def __init__(self, scenario: Scenario, seed: int, config: HumanDemoConfig | None = None):
        self.scenario, self.seed = scenario, int(seed)
        self.config = config or HumanDemoConfig()
        self.diagram, self.info = MakeHumanStation(scenario, self.seed, self.config)
        self.simulator = Simulator(self.diagram)
        ApplySimulatorConfig(scenario.simulator_config, self.simulator)
        self.plant = self.diagram.GetSubsystemByName("plant")
        self.human = self.diagram.GetSubsystemByName("human")

    def run(self) -> dict:
        c, scenario = self.config, self.scenario
        context = self.simulator.get_context()
        plant_context = self.plant.GetMyContextFromRoot(context)
        human_context = self.human.GetMyContextFromRoot(context)
        fixture_info = FIXTURES[scenario.fixture.name]
        X_WF = self.info["X_WF"]
        peg = self.plant.GetBodyByName("peg")
        peg_geometries = set(self.plant.GetCollisionGeometriesForBody(peg))
        fixture_geometries = set(self.plant.GetCollisionGeometriesForBody(
            self.plant.GetBodyByName("fixture")))
        frame_B = self.plant.GetFrameByName("peg_bottom")
        period = 1.0 / scenario.controller.policy_rate
        start = time.perf_counter()
        self.simulator.Initialize()
        phases, phase_times, human_phases = [], [], []
        t_done = None
        p_prev = None
        outcome = None
        step = 0
        while context.get_time() < c.duration - 1e-9:
            step += 1  # k periods, not the time plus a period (the sum drifts off the ticks)
            self.simulator.AdvanceTo(min(step * period, c.duration))
            t = context.get_time()
            p_WB = frame_B.CalcPoseInWorld(plant_context).translation()
            v = 0.0 if p_prev is None else np.linalg.norm((p_WB - p_prev)[:2]) / period
            p_prev = p_WB
            results = self.plant.get_contact_results_output_port().Eval(plant_context)
            phases.append(ContactPhase(results, peg_geometries, fixture_geometries, X_WF, p_WB,
                                         fixture_info.hole_radius, v))
            phase_times.append(t)
            hp = int(self.human.GetOutputPort("phase").Eval(human_context)[0])
            human_phases.append(hp)
            if hp in (DONE, GIVE_UP) and t_done is None:
                t_done = t
            if t_done is not None and t >= t_done + 0.2:
                break
        X_WP = peg.EvalPoseInWorld(plant_context)
        X_WH = self.plant.GetBodyByName(HAND_BODY).EvalPoseInWorld(plant_context)
        actions = int(np.floor(context.get_time() * scenario.controller.policy_rate))
        outcome = EvaluateInsertion(
            X_WF=X_WF, p_WB=frame_B.CalcPoseInWorld(plant_context).translation(),
            X_EP=(X_WH @ X_HE).inverse() @ X_WP, X_EP_grasped=X_EP,
            hole_radius=fixture_info.hole_radius, success_depth=scenario.fixture.success_depth,
            actions=actions, max_actions=scenario.controller.max_actions)
        logger = self.diagram.GetSubsystemByName("sensor_logger")
        streams = logger.Streams(logger.GetMyContextFromRoot(context))
        wall = time.perf_counter() - start
        kind = self.info["kind"]
        label = ("failure" if not outcome.success else
                 "suboptimal" if kind == "suboptimal" else "success")
        return {"success": outcome.success, "outcome": label, "kind": kind,
                "insertion": outcome, "sim_time_s": context.get_time(), "wall_time_s": wall,
                "streams_world": streams, "phases": np.asarray(phases, np.int8),
                "phase_times": np.asarray(phase_times), "human_phases": np.asarray(human_phases),
                "style": self.info["style"], "X_WF_seen": self.info["X_WF_seen"]}
