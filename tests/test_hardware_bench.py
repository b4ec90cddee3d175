"""The sim-as-hardware bench: the controller drives the hardware station, whose LCM messages drive
the simulated station (all on memq://); the sim driver's side of the protocol; `sim-driver`."""

from __future__ import annotations

import json

import numpy as np
import pytest
from pydrake.common.value import Value
from pydrake.systems.analysis import Simulator

from mimictouch_drake.bench.episode import BenchEpisode
from mimictouch_drake.bench.sim_panda_driver import SimPandaDriver
from mimictouch_drake.cli import main
from mimictouch_drake.hardware.panda_command_guard import PandaPositionCommand
from mimictouch_drake.scenario import LoadScenario
from mimictouch_drake.simulation import InsertionEpisode


def _run(episode, steps: int):
    """Steps an episode at the policy rate; the arm's joint positions at each step."""
    plant = episode.plant
    arm = plant.GetModelInstanceByName("panda")
    q = []
    for k in range(steps + 1):
        if k:
            episode.simulator.AdvanceTo(k / 15.0)
        q.append(plant.GetPositions(plant.GetMyContextFromRoot(episode.context), arm))
    return np.array(q)


def test_scripted_insertion_through_the_bench_matches_the_direct_simulation(scenario_file):
    scenario = LoadScenario(filename=scenario_file, scenario_name="Default")
    steps = 26  # the direct run succeeds after 24 actions
    direct = InsertionEpisode(scenario)
    direct.simulator.Initialize()
    q_direct = _run(direct, steps)
    bench = BenchEpisode(scenario)
    bench.Initialize()
    q_bench = _run(bench, steps)

    assert direct.outcome().success
    outcome = bench.outcome()
    assert outcome.success, outcome
    # The same joint trajectory, up to the latency of the LCM hops (a few ms at 0.15 m/s). The
    # compliant arm ends pressed into the hole wherever friction stopped it, which a few ms of
    # timing moves by millimetres (measured: 1.6 mm of depth, 3.2 mrad).
    assert outcome.peg_depth_m == pytest.approx(direct.outcome().peg_depth_m, abs=3e-3)
    assert np.max(np.abs(q_bench - q_direct)) < 0.01
    np.testing.assert_allclose(q_bench[-1], q_direct[-1], atol=6e-3)
    # Commands arrived fresh: none expired, every 2.5 ms driver tick applied one.
    driver = bench.sim_driver.GetSubsystemByName("sim_panda_driver")
    applied, expired = driver.GetOutputPort("counts").Eval(driver.GetMyContextFromRoot(bench.context))
    assert expired == 0 and applied > 0.9 * (steps / 15.0) / 0.0025


def test_bench_sensor_sources_see_what_the_simulated_sensors_make(scenario_file):
    """The hardware station's camera and microphone, fed from the simulated sensors, give the
    policy the same frames and sound as the simulated station does."""
    bench = BenchEpisode(LoadScenario(filename=scenario_file, scenario_name="Default"))
    bench.Initialize()
    sim, hw = bench.sim_station, bench.station
    background = sim.GetSubsystemByName("tactile_sensor").background
    touched = False
    for k in range(1, 13):
        bench.simulator.AdvanceTo(k / 15.0)
        sim_context, hw_context = sim.GetMyContextFromRoot(bench.context), hw.GetMyContextFromRoot(bench.context)
        sim_image = sim.GetOutputPort("tactile.image").Eval(sim_context).data
        hw_image = hw.GetOutputPort("tactile.image").Eval(hw_context).data
        np.testing.assert_array_equal(hw_image, sim_image)
        touched |= bool(np.any(sim_image != background))
        np.testing.assert_allclose(hw.GetOutputPort("audio.chunk").Eval(hw_context),
                                   sim.GetOutputPort("audio.chunk").Eval(sim_context), atol=1e-6)
        if k >= 8:  # the simulated window's pre-roll has scrolled out
            np.testing.assert_allclose(hw.GetOutputPort("audio.window").Eval(hw_context),
                                       sim.GetOutputPort("audio.window").Eval(sim_context),
                                       atol=1e-6)
    assert touched, "the pad never pressed: the comparison saw only the background"


def _driver_context(message, q):
    driver = SimPandaDriver(period=0.001, expire_sec=0.1, clock="simulation")
    context = driver.CreateDefaultContext()
    driver.GetInputPort("lcmt_panda_command").FixValue(context, Value(message))
    driver.GetInputPort("state").FixValue(context, np.concatenate([q, np.zeros(7)]))
    return driver, context


def test_sim_driver_applies_fresh_commands_and_holds_on_expired_ones():
    """As the Franka driver: a command more than expire_sec (0.1 s) from now is ignored and the
    last command held; before any, the position at initialization."""
    q0 = np.array([0.0, 0.1, 0.0, -2.3, 0.0, 2.4, 0.785])
    q1 = q0 + 0.01
    driver, context = _driver_context(PandaPositionCommand(q1, 200_000), q0)  # stamped 0.2 s
    simulator = Simulator(driver, context)
    simulator.Initialize()

    def position_and_counts(t):
        simulator.AdvanceTo(t)
        return (driver.GetOutputPort("position").Eval(context).copy(),
                driver.GetOutputPort("counts").Eval(context).copy())

    q, (applied, expired) = position_and_counts(0.05)  # 0.15 s early: expired
    np.testing.assert_array_equal(q, q0)
    assert applied == 0 and expired > 40
    q, (applied, _) = position_and_counts(0.25)  # fresh
    np.testing.assert_array_equal(q, q1)
    assert applied >= 140  # ticks from 0.1 s
    q, (applied_late, expired_late) = position_and_counts(0.45)  # stale again: q1 held
    np.testing.assert_array_equal(q, q1)
    assert expired_late > expired + 100 and applied_late < applied + 60
    status = driver.GetOutputPort("lcmt_panda_status").Eval(context)
    np.testing.assert_allclose(status.joint_position, q0)  # the measured state
    np.testing.assert_allclose(status.joint_position_desired, q1)
    assert status.utime == 450_000


def test_sim_driver_rejects_a_command_the_position_driver_would_not_take():
    message = PandaPositionCommand(np.zeros(7), 0)
    message.num_joint_velocity, message.joint_velocity = 7, [0.0] * 7
    message.control_mode_expected = 2  # velocity
    driver, context = _driver_context(message, np.zeros(7))
    simulator = Simulator(driver, context)
    simulator.Initialize()
    with pytest.raises(RuntimeError, match=r"control_mode_expected 2.*takes mode 1 with 7 positions"):
        simulator.AdvanceTo(0.01)


def test_sim_driver_command_publishes_status(capsys):
    code = main(["sim-driver", "--lcm_url", "memq://", "--duration", "0.2", "--realtime_rate",
                 "0", "--json"])
    assert code == 0
    report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert report["sim_time_s"] == pytest.approx(0.2)
    # One status every 5 ms of the 0.2 s (the status period), all seen on the bus.
    assert 40 <= report["status_messages"] <= 42
    assert report["commands_applied"] == 0


@pytest.mark.slow
def test_the_wall_clock_path_runs_the_insertion_and_the_driver_drops_a_late_command(
        scenario_file):
    """The hardware station's default clock, `wall` (the real driver compares command stamps
    with its own clock: the reason PandaCommandGuard stamps them itself), end to end in one
    process on memq://: the scripted insertion succeeds through it, no fresh command expires,
    and a command stamped 0.5 s ago is dropped by the driver's expiry (the arm holds still).
    The bench runs the simulation as fast as this machine allows, below real time on a loaded
    one, so the watchdog is given 2 s instead of 20 ms: on the wall clock the status of a slow
    simulation ages as a late driver's would."""
    from mimictouch_drake.hardware.lcm_bus import NowMicros

    scenario = LoadScenario(filename=scenario_file, scenario_name="Default",
                            scenario_text="{hardware: {panda: {status_timeout: 2.0}}}")
    bench = BenchEpisode(scenario, clock="wall")
    assert bench.scenario.hardware.panda.clock == "wall"
    bench.Initialize()
    q = _run(bench, 26)
    assert bench.outcome().success
    driver = bench.sim_driver.GetSubsystemByName("sim_panda_driver")
    counts = driver.GetOutputPort("counts")
    applied, expired = counts.Eval(driver.GetMyContextFromRoot(bench.context))
    assert expired == 0 and applied > 0.9 * (26 / 15.0) / 0.0025

    # The controller stops sending (the guard holds its last command), then a late command for
    # a far-away configuration arrives: the driver must not apply it.
    lcm = bench.diagram.get_lcm()
    stale = PandaPositionCommand(q[-1] + 0.3, utime=NowMicros("wall", None) - 500_000)
    lcm.Publish("PANDA_COMMAND", stale.encode())
    lcm.HandleSubscriptions(0)
    t = bench.context.get_time()
    driver_context = driver.GetMyContextFromRoot(bench.context)
    before = counts.Eval(driver_context).copy()
    # Step the driver alone on the stale message: one tick of the sim driver's update.
    bench.simulator.AdvanceTo(t + 0.0025)
    after = counts.Eval(driver_context)
    assert after[1] >= before[1] + 1, "the late command was not dropped"
    plant_context = bench.plant.GetMyContextFromRoot(bench.context)
    arm = bench.plant.GetModelInstanceByName("panda")
    assert np.max(np.abs(bench.plant.GetPositions(plant_context, arm) - q[-1])) < 0.02
