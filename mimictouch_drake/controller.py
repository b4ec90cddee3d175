"""MakeController: a policy at 15 Hz, the pose target integrator and differential IK, as a Diagram.

The controller is the same for the simulated and the hardware station. Its ports:
  inputs:  ee.X_WE (measured end-effector pose), panda.state_estimated (7 q + 7 v)
  outputs: panda.position (7 joint position commands), action (the policy's 6D delta pose),
           action_count (actions applied so far)
The policy is any system with an `X_WE` input and an `action` output (6D delta pose): a LeafSystem
(the scripted insertion, the open-loop replay) or a Diagram, such as `MakeKnnPolicy`'s (the tactile
and audio encoders feeding the kNN policy), which makes this the whole controller of the paper;
so is the optional residual policy, whose action is clipped to the paper's limits and added
(ActionComposer). Their other inputs are exported under their own names (e.g. `tactile.image`,
`audio.window`), for the diagram around the controller to connect
(`simulation.MakeInsertionDiagram` connects them to the station's outputs of the same names).
"""

from __future__ import annotations

import numpy as np
from pydrake.math import RollPitchYaw, RotationMatrix
from pydrake.systems.framework import Diagram, DiagramBuilder, System
from pydrake.systems.primitives import ConstantVectorSource

from mimictouch_drake.actions import ACTION_SIZE
from mimictouch_drake.panda import PegBottomOffset
from mimictouch_drake.policies.scripted import ScriptedInsertion
from mimictouch_drake.scenario import Scenario
from mimictouch_drake.systems.action_composer import ActionComposer
from mimictouch_drake.systems.differential_ik import MakeDifferentialIK
from mimictouch_drake.systems.pose_target_integrator import PoseTargetIntegrator


def MakeScriptedInsertion(scenario: Scenario) -> ScriptedInsertion:
    s = scenario.script
    return ScriptedInsertion(
        rate=scenario.controller.policy_rate, hole_translation=s.hole_translation,
        peg_bottom_offset=PegBottomOffset(scenario.peg), approach_clearance=s.approach_clearance,
        approach_step=s.approach_step, insert_step=s.insert_step,
        rotation_step=np.radians(s.rotation_step_deg), insert_depth=s.insert_depth,
        hole_rotation=RotationMatrix(RollPitchYaw(np.radians(s.hole_rpy_deg))))


def _WireInputs(builder: DiagramBuilder, system: System, exported: set) -> None:
    """Each input of `system` from the controller input of the same name (X_WE: ee.X_WE),
    exporting the name the first time it is needed."""
    for i in range(system.num_input_ports()):
        port = system.get_input_port(i)
        name = "ee.X_WE" if port.get_name() == "X_WE" else port.get_name()
        if name in exported:
            builder.ConnectInput(name, port)
        else:
            builder.ExportInput(port, name)
            exported.add(name)


def _WireResidualInputs(builder: DiagramBuilder, policy: System, residual: System,
                        exported: set) -> None:
    """The residual's `offline_action` from the policy's `action`, its inputs named like policy
    outputs (the kNN policy's `y_T`, `y_A`) from those, the rest as `_WireInputs` does."""
    for i in range(residual.num_input_ports()):
        port = residual.get_input_port(i)
        name = port.get_name()
        if name == "offline_action":
            builder.Connect(policy.GetOutputPort("action"), port)
        elif name != "X_WE" and policy.HasOutputPort(name):
            builder.Connect(policy.GetOutputPort(name), port)
        else:
            name = "ee.X_WE" if name == "X_WE" else name
            if name in exported:
                builder.ConnectInput(name, port)
            else:
                builder.ExportInput(port, name)
                exported.add(name)


def MakeController(scenario: Scenario, *, policy: System | None = None,
                   residual: System | None = None) -> Diagram:
    """Builds the controller around `policy` (the scripted insertion when None) and a
    `residual` policy (none: a zero residual), composed by the ActionComposer, whose limits
    the residual can never exceed."""
    policy = policy if policy is not None else MakeScriptedInsertion(scenario)
    builder = DiagramBuilder()
    builder.AddNamedSystem("policy", policy)
    if residual is None:
        residual = ConstantVectorSource(np.zeros(ACTION_SIZE))
    builder.AddNamedSystem("residual", residual)
    composer = builder.AddNamedSystem("action_composer", ActionComposer())
    c = scenario.controller
    integrator = builder.AddNamedSystem(
        "pose_target_integrator",
        PoseTargetIntegrator(rate=c.policy_rate, workspace_lower=c.workspace_lower,
                             workspace_upper=c.workspace_upper, max_lead=c.max_lead,
                             max_lead_angle=np.radians(c.max_lead_angle_deg)))
    ik = builder.AddSystem(MakeDifferentialIK(
        robot=scenario.robot, max_translational_speed=c.max_translational_speed,
        max_angular_speed=c.max_angular_speed))
    builder.Connect(policy.GetOutputPort("action"), composer.GetInputPort("offline_action"))
    builder.Connect(residual.get_output_port(0), composer.GetInputPort("residual_action"))
    builder.Connect(composer.GetOutputPort("action"), integrator.GetInputPort("action"))
    builder.Connect(integrator.GetOutputPort("X_WE_desired"), ik.GetInputPort("X_AE_desired"))
    builder.ExportInput(integrator.GetInputPort("X_WE_measured"), "ee.X_WE")
    exported = {"ee.X_WE"}
    _WireInputs(builder, policy, exported)
    _WireResidualInputs(builder, policy, residual, exported)
    builder.ExportInput(ik.GetInputPort("robot_state"), "panda.state_estimated")
    builder.ExportOutput(ik.GetOutputPort("joint_positions"), "panda.position")
    builder.ExportOutput(composer.GetOutputPort("action"), "action")
    builder.ExportOutput(integrator.GetOutputPort("action_count"), "action_count")
    diagram = builder.Build()
    diagram.set_name("controller")
    return diagram
