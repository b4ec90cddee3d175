"""PayloadGravityCompensation: the torques that hold a payload are the gradient of its potential."""

from __future__ import annotations

import numpy as np
import pytest

from mimictouch_drake.panda import EE_FRAME, MakeArmControlPlant
from mimictouch_drake.systems.payload_gravity_compensation import PayloadGravityCompensation

Q = np.array([0.3, 0.4, -0.2, -2.0, 0.1, 2.2, 0.6])
P_EP = np.array([0.0, 0.01, 0.03])


def _height(plant, context, q) -> float:
    plant.SetPositions(context, q)
    X_WE = plant.GetFrameByName(EE_FRAME).CalcPoseInWorld(context)
    return float((X_WE @ P_EP)[2])


def test_torque_is_the_gradient_of_the_payloads_potential_energy():
    plant = MakeArmControlPlant()
    mass = 0.25
    system = PayloadGravityCompensation(control_plant=plant, frame_E=plant.GetFrameByName(EE_FRAME),
                                        mass=mass, p_EP=P_EP, period=0.005)
    context = system.CreateDefaultContext()
    system.get_input_port().FixValue(context, np.concatenate([Q, np.zeros(7)]))
    assert np.all(system.get_output_port().Eval(context) == 0)  # before the first update
    state = system.EvalUniquePeriodicDiscreteUpdate(context)
    tau = state.get_vector().value()
    # Holding the payload still takes tau = dV/dq with V = m g z(q), by central differences.
    scratch = plant.CreateDefaultContext()
    h = 1e-6
    expected = np.array([
        mass * 9.81 * (_height(plant, scratch, Q + h * e) - _height(plant, scratch, Q - h * e)) / (2 * h)
        for e in np.eye(7)])
    np.testing.assert_allclose(tau, expected, atol=1e-6)
    assert abs(tau[0]) < 1e-9  # joint 1 turns about the vertical: gravity has no moment about it
    assert np.linalg.norm(tau) > 0.1


@pytest.mark.parametrize("kwargs, field", [(dict(mass=-1.0), "mass"), (dict(period=0.0), "period")])
def test_bad_configuration_is_rejected(kwargs, field):
    plant = MakeArmControlPlant()
    args = dict(control_plant=plant, frame_E=plant.GetFrameByName(EE_FRAME), mass=0.1, p_EP=P_EP,
                period=0.005)
    args.update(kwargs)
    with pytest.raises(ValueError, match=field):
        PayloadGravityCompensation(**args)
