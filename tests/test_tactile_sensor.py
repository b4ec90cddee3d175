"""The tactile sensor on a real hydroelastic grasp: no contact, pressing harder, moving and tilting
the contact, slip, and bad configuration.

The rig is the station's hand alone: `panda_hand.urdf` welded in the world pointing down (as the
station's start pose holds it), both fingers driven by `GripperDriver`, the peg from
`models/pegs/peg.sdf` in the grasp, and a `TactileSensor` on the left finger's pad, with the
station's plant settings (`LoadScenario().plant_config`: SAP, hydroelastic, polygon surfaces).
Every expected figure is
computed here from the plant's geometry (the pad frame's pose, the peg's frames), the solver's
own contact forces and the image convention stated in `sensors/tactile/rendering.py`'s docstring
(pixel (v, u) has its centre at x = (u + 0.5 - W/2) s, y = (H/2 - v - 0.5) s in the pad frame P).
"""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.geometry import CollisionFilterDeclaration
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import (AddMultibodyPlant, CalcContactFrictionFromSurfaceProperties,
                                     ExternallyAppliedSpatialForce)
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from mimictouch_drake import MODELS_DIR
from mimictouch_drake.panda import HAND_URDF, X_EP, X_HE, GraspFingerPosition
from mimictouch_drake.scenario import LoadScenario
from mimictouch_drake.sensors.tactile.rendering import NoiseBank
from mimictouch_drake.sensors.tactile.sensor import TactileSensor, TactileSensorConfig
from mimictouch_drake.systems.gripper_driver import GripperDriver

PEG_SDF = MODELS_DIR / "pegs" / "peg.sdf"
PAD_BODY = "panda_leftfinger"
PAD_FRAME = "tactile_pad"
# E (between the pads) pointing down, as the station's default start pose holds it.
X_WE = RigidTransform(RollPitchYaw(np.pi, 0.0, 0.0), [0.0, 0.0, 0.3])
# Sensor frames are taken at k / rate; a small extra time (less than a plant step) makes the
# simulator take frame k while the plant has not stepped since, so the plant state read after it
# is the one the frame saw. (Frames k with k % 3 == 0 fall on a 2 or 2.5 ms plant step, where
# the plant steps right after the frame; they are used only where nothing moves.)
AFTER = 1e-4
SETTLE_FRAME = 8  # 0.53 s: the grasp has settled (see test_pressure_integral_matches_the_solver)


class Rig:
    """The hand, the peg and the sensor; `grip` is the gripper force (N)."""

    def __init__(self, grip: float, *, config: TactileSensorConfig | None = None,
                 X_WPeg: RigidTransform | None = None, contact_approximation: str | None = None):
        self.config = config or TactileSensorConfig()
        builder = DiagramBuilder()
        plant_config = LoadScenario().plant_config  # the station's
        if contact_approximation is not None:
            plant_config.discrete_contact_approximation = contact_approximation
        plant, scene_graph = AddMultibodyPlant(plant_config, builder)
        parser = Parser(plant)
        (hand,) = parser.AddModels(str(HAND_URDF))
        (peg,) = parser.AddModels(str(PEG_SDF))
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("panda_hand", hand),
                         X_WE @ X_HE.inverse())
        plant.mutable_gravity_field().set_enabled(hand, False)
        plant.Finalize()
        assert plant.time_step() > AFTER
        hand_geometries = plant.CollectRegisteredGeometries(
            [plant.get_body(i) for i in plant.GetBodyIndices(hand)])
        scene_graph.collision_filter_manager().Apply(
            CollisionFilterDeclaration().ExcludeWithin(hand_geometries))
        q = GraspFingerPosition()
        plant.SetDefaultPositions(hand, [q, q])
        self.peg = plant.GetBodyByName("peg", peg)
        plant.SetDefaultFloatingBaseBodyPose(self.peg, X_WE @ X_EP)

        gripper = builder.AddSystem(GripperDriver())
        builder.Connect(plant.get_state_output_port(hand), gripper.GetInputPort("state"))
        builder.Connect(gripper.GetOutputPort("finger_force"), plant.get_actuation_input_port(hand))
        self.pad_geometries = plant.GetCollisionGeometriesForBody(plant.GetBodyByName(PAD_BODY))
        self.sensor = builder.AddSystem(TactileSensor(
            plant=plant, pad_frame=plant.GetFrameByName(PAD_FRAME),
            pad_geometries=self.pad_geometries, config=self.config))
        builder.Connect(plant.get_contact_results_output_port(),
                        self.sensor.GetInputPort("contact_results"))
        builder.Connect(plant.get_body_poses_output_port(), self.sensor.GetInputPort("body_poses"))
        builder.ExportInput(gripper.GetInputPort("command"), "gripper.command")
        self.diagram = builder.Build()
        self.plant, self.scene_graph = plant, scene_graph

        self.simulator = Simulator(self.diagram)
        root = self.simulator.get_mutable_context()
        self.diagram.GetInputPort("gripper.command").FixValue(root, [0.0, grip])
        self.plant_context = plant.GetMyMutableContextFromRoot(root)
        self.sensor_context = self.sensor.GetMyContextFromRoot(root)
        if X_WPeg is not None:
            plant.SetFreeBodyPose(self.plant_context, self.peg, X_WPeg)
        self.simulator.Initialize()

    def advance_to_frame(self, k: int) -> None:
        self.simulator.AdvanceTo(k / self.config.rate + AFTER)

    def image(self) -> np.ndarray:
        return np.array(self.sensor.GetOutputPort("tactile_image").Eval(self.sensor_context).data,
                        copy=True)

    def pressure(self) -> np.ndarray:
        return np.array(self.sensor.GetOutputPort("pressure_map").Eval(self.sensor_context),
                        copy=True)

    def pad_force(self) -> np.ndarray:
        return np.array(self.sensor.GetOutputPort("pad_force").Eval(self.sensor_context), copy=True)

    def X_WP(self) -> RigidTransform:
        return self.plant.GetFrameByName(PAD_FRAME).CalcPoseInWorld(self.plant_context)

    def R_WP(self) -> np.ndarray:
        """The pad frame's axes in world (columns), as a plain array."""
        X_WP = self.X_WP()
        return np.array(X_WP.rotation().matrix(), copy=True)

    def X_PF(self, frame_name: str) -> RigidTransform:
        """Pose of a peg frame ("peg", "peg_top") in the pad frame."""
        X_WF = self.plant.GetFrameByName(frame_name).CalcPoseInWorld(self.plant_context)
        return self.X_WP().inverse() @ X_WF

    def solver_force_on_pad_P(self) -> np.ndarray:
        """The contact force on the pad in P, summed from the solver's hydroelastic results."""
        pad = set(self.pad_geometries)
        results = self.plant.get_contact_results_output_port().Eval(self.plant_context)
        F_W = np.zeros(3)
        for i in range(results.num_hydroelastic_contacts()):
            info = results.hydroelastic_contact_info(i)
            surface = info.contact_surface()
            if surface.id_M() in pad:  # F_Ac_W acts on the body of id_M
                F_W += info.F_Ac_W().translational()
            elif surface.id_N() in pad:
                F_W -= info.F_Ac_W().translational()
        return self.R_WP().T @ F_W

    def solver_normal_force(self) -> float:
        """Pressing into the gel, i.e. against the pad's +z."""
        return -self.solver_force_on_pad_P()[2]


def _grasped_peg_moved(*, along_hand=(0.0, 0.0, 0.0)) -> RigidTransform:
    """The grasped peg pose, translated by `along_hand` in the hand's axes (E's axes)."""
    X = X_WE @ X_EP
    offset_W = X_WE.rotation().matrix() @ np.asarray(along_hand, dtype=float)
    return RigidTransform(X.rotation(), X.translation() + offset_W)


def _pixel_centres(config: TactileSensorConfig):
    """(x, y) in P of every pixel centre, from sensors/tactile/rendering.py's stated convention."""
    v, u = np.mgrid[0:config.height, 0:config.width].astype(float)
    s = config.pixel_size
    return (u + 0.5 - config.width / 2) * s, (config.height / 2 - v - 0.5) * s


def _to_pixels(p_P, config: TactileSensorConfig):
    """(u, v) continuous pixel coordinates of a point in P (the same convention, inverted)."""
    s = config.pixel_size
    return p_P[0] / s + config.width / 2 - 0.5, config.height / 2 - p_P[1] / s - 0.5


def _centroid_uv(pressure: np.ndarray) -> np.ndarray:
    v, u = np.mgrid[0:pressure.shape[0], 0:pressure.shape[1]]
    w = pressure / pressure.sum()
    return np.array([(w * u).sum(), (w * v).sum()])


def _principal_angle_deg(pressure: np.ndarray, config: TactileSensorConfig) -> float:
    """Angle in P's xy-plane (from +x towards +y) of the patch's major principal axis."""
    x, y = _pixel_centres(config)
    w = pressure / pressure.sum()
    mx, my = (w * x).sum(), (w * y).sum()
    sxx = (w * (x - mx) ** 2).sum()
    syy = (w * (y - my) ** 2).sum()
    sxy = (w * (x - mx) * (y - my)).sum()
    return float(np.degrees(0.5 * np.arctan2(2 * sxy, sxx - syy)))


def _axis_angle_in_pad_deg(rig: Rig) -> float:
    """Angle in P's xy-plane of the peg's axis (its z), folded to [-90, 90) degrees."""
    X_PPeg = rig.X_PF("peg")
    a = X_PPeg.rotation().matrix()[:, 2]
    return float((np.degrees(np.arctan2(a[1], a[0])) + 90) % 180 - 90)


# --- No contact --------------------------------------------------------------------------------


FAR_AWAY = RigidTransform([0.5, 0.5, 0.5])


def test_no_contact_gives_the_background_within_noise_and_zero_pressure():
    config = TactileSensorConfig()
    rig = Rig(40.0, config=config, X_WPeg=FAR_AWAY)
    background = rig.sensor.background
    assert background.shape == (config.height, config.width, 3)
    assert background.dtype == np.uint8
    for k in (0, 1, 2):  # the initialization frame and two periodic ones
        rig.advance_to_frame(k)
        image, pressure = rig.image(), rig.pressure()
        assert image.shape == (config.height, config.width, 3)
        assert pressure.shape == (config.height, config.width)
        assert pressure.dtype == np.float32
        assert np.all(pressure == 0.0)
        np.testing.assert_array_equal(rig.pad_force(), np.zeros(3))
        diff = image.astype(float) - background
        sigma = config.noise_std
        assert np.abs(diff).max() <= 5 * sigma
        assert abs(diff.mean()) < 0.05 * sigma
        # The noise is there, at about the configured level (integer rounding adds 1/12).
        assert np.sqrt(sigma**2 + 1 / 12) == pytest.approx(diff.std(), rel=0.1)


def test_the_pixel_noise_is_seeded_and_new_every_frame():
    shape = (240, 320, 3)

    def noise(bank, frame):
        raise_, lower = bank.Sample(frame)
        return raise_.astype(int) - lower

    bank = NoiseBank(shape, seed=3, std=2.0)
    np.testing.assert_array_equal(noise(bank, 7), noise(NoiseBank(shape, seed=3, std=2.0), 7))
    # Another frame or another seed: noise as different as independent noise would be.
    for other in (noise(bank, 8), noise(NoiseBank(shape, seed=4, std=2.0), 7)):
        assert np.mean(other != noise(bank, 7)) > 0.5
    # Over many frames the noise averages out pixel by pixel: the windows do not repeat.
    mean = np.mean([noise(bank, k) for k in range(64)], axis=0)
    assert mean.std() < 2.0 / np.sqrt(64) * 1.3


def test_no_contact_without_noise_is_exactly_the_background():
    config = TactileSensorConfig(noise_std=0.0)
    rig = Rig(40.0, config=config, X_WPeg=FAR_AWAY)
    for k in (0, 2):
        rig.advance_to_frame(k)
        np.testing.assert_array_equal(rig.image(), rig.sensor.background)
        assert np.all(rig.pressure() == 0.0)


def test_opening_the_fingers_clears_the_contact():
    """In contact at the start (the grasp), then the fingers open and the peg drops away."""
    config = TactileSensorConfig(noise_std=0.0)
    rig = Rig(40.0, config=config)
    rig.advance_to_frame(1)
    assert (rig.pressure() > 0).sum() > 1000
    assert np.any(rig.image() != rig.sensor.background)
    rig.diagram.GetInputPort("gripper.command").FixValue(rig.simulator.get_mutable_context(),
                                                         [0.08, 40.0])
    rig.advance_to_frame(5)
    np.testing.assert_array_equal(rig.solver_force_on_pad_P(), np.zeros(3))  # really no contact
    assert np.all(rig.pressure() == 0.0)
    np.testing.assert_array_equal(rig.image(), rig.sensor.background)
    np.testing.assert_array_equal(rig.pad_force(), np.zeros(3))


# --- Pressing harder ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def grasps():
    """Settled grasps at 10 N and 40 N: {force: (rig, pressure, pad_force, image)}."""
    out = {}
    for grip in (10.0, 40.0):
        rig = Rig(grip)
        rig.advance_to_frame(SETTLE_FRAME)
        out[grip] = (rig, rig.pressure(), rig.pad_force(), rig.image())
    return out


def test_pressing_harder_gives_a_larger_patch_and_a_higher_peak(grasps):
    _, soft, _, _ = grasps[10.0]
    _, hard, _, _ = grasps[40.0]
    area_soft, area_hard = (soft > 0).sum(), (hard > 0).sum()
    assert area_soft > 1000
    assert area_hard > 1.2 * area_soft
    assert hard.max() > 1.5 * soft.max()
    # The softer patch lies inside the harder one (same line of contact, narrower band). The
    # band runs off the gel's side, and where a pressed peg's surface leaves the gel within the
    # outermost pixels depends on how deep it is pressed: those pixels are not compared.
    inner = (slice(1, -1), slice(1, -1))
    assert np.all(hard[inner][soft[inner] > 0] > 0)


@pytest.mark.parametrize("grip", [10.0, 40.0])
def test_pressure_integral_matches_the_solver(grasps, grip):
    rig, pressure, pad_force, image = grasps[grip]
    config = rig.config
    F_P = rig.solver_force_on_pad_P()
    normal = -F_P[2]
    # Each finger presses with the commanded force (force-limited gripper, settled).
    assert normal == pytest.approx(grip, rel=0.02)
    integral = float(pressure.sum(dtype=np.float64)) * config.pixel_size**2
    # Friction on the curved peg carries a few percent of the squeeze (it fades as the grasp
    # settles), so the pressure integral is a little below the pad's normal force.
    assert integral == pytest.approx(normal, rel=0.05)
    # The sensor's force output is the same solver force, expressed in P.
    np.testing.assert_allclose(pad_force, [normal, F_P[0], F_P[1]], rtol=1e-9, atol=1e-9)
    # Its shear: friction on the peg holds up the peg's weight, so the pad is dragged along the
    # weight's direction in P (+x: the hand points down), with about half of it (the split
    # between the two pads is statically indeterminate).
    weight_P = (rig.R_WP().T
                @ (rig.peg.default_mass() * rig.plant.gravity_field().gravity_vector()))
    assert weight_P[0] > 0.9 * np.linalg.norm(weight_P)
    assert 0.25 * weight_P[0] < pad_force[1] < 0.75 * weight_P[0]
    assert abs(pad_force[2]) < 0.25 * weight_P[0]
    # The contact shows in the image (and the no-contact tests above are not vacuous).
    diff = np.abs(image.astype(float) - rig.sensor.background).max(axis=2)
    assert (diff > 5 * config.noise_std).sum() > 0.2 * (pressure > 0).sum()


# --- Moving the contact -------------------------------------------------------------------------


@pytest.fixture(scope="module")
def centred_10N(grasps):
    rig, pressure, _, _ = grasps[10.0]
    return rig, pressure


def test_moving_the_peg_across_the_pad_moves_the_patch_by_the_right_pixels(centred_10N):
    rig0, pressure0 = centred_10N
    shift = 0.002
    rig = Rig(10.0, X_WPeg=_grasped_peg_moved(along_hand=(shift, 0.0, 0.0)))
    rig.advance_to_frame(SETTLE_FRAME)
    pressure = rig.pressure()
    # Prediction: the hand's x direction expressed in the pad frame, to pixels.
    d_P = rig.R_WP().T @ (X_WE.rotation().matrix() @ [shift, 0.0, 0.0])
    u0, v0 = _to_pixels(np.zeros(3), rig.config)
    u1, v1 = _to_pixels(d_P, rig.config)
    expected = np.array([u1 - u0, v1 - v0])
    assert np.linalg.norm(expected) == pytest.approx(shift / rig.config.pixel_size, rel=1e-6)
    measured = _centroid_uv(pressure) - _centroid_uv(pressure0)
    np.testing.assert_allclose(measured, expected, atol=1.0)
    # The peg stayed where it was put (the reference is the placement, not a drift).
    p_peg_moved = rig.X_PF("peg").translation() - rig0.X_PF("peg").translation()
    np.testing.assert_allclose(p_peg_moved, d_P, atol=5e-5)


def test_a_peg_held_lower_ends_the_patch_at_its_top_edge():
    rig = Rig(10.0, X_WPeg=_grasped_peg_moved(along_hand=(0.0, 0.0, 0.005)))
    rig.advance_to_frame(SETTLE_FRAME)
    pressure = rig.pressure()
    config = rig.config
    top_P = rig.X_PF("peg_top").translation()
    centre_P = rig.X_PF("peg").translation()
    half_length = config.width * config.pixel_size / 2
    assert -half_length < top_P[0] < half_length  # the top edge is on the pad
    u_top, _ = _to_pixels(top_P, config)
    columns = np.flatnonzero((pressure > 0).any(axis=0))
    # The patch lies on the peg's side of its top edge and runs to the pad's end.
    if centre_P[0] > top_P[0]:
        edge, far = columns.min(), columns.max()
        assert far == config.width - 1
    else:
        edge, far = columns.max(), columns.min()
        assert far == 0
    assert abs(edge - u_top) <= 2.0, f"patch edge at column {edge}, peg top at {u_top:.2f}"
    # Every row of the band ends there, not only the widest one.
    rows = np.flatnonzero((pressure > 0).sum(axis=1) > 20)
    per_row = [np.flatnonzero(pressure[r] > 0) for r in rows]
    per_row_edge = np.array([c.min() if centre_P[0] > top_P[0] else c.max() for c in per_row])
    assert np.all(np.abs(per_row_edge - u_top) <= 2.0)


TILT_DEG = 8.0


def _tilted_peg(angle_deg: float) -> RigidTransform:
    """The grasped peg turned about the pad normal (E's y axis, through both pad centres)."""
    X = X_WE @ X_EP
    R = RotationMatrix(AngleAxis(np.radians(angle_deg), X_WE.rotation().matrix()[:, 1]))
    c = X_WE.translation()
    return RigidTransform(R @ X.rotation(), c + R @ (X.translation() - c))


def _mirror_asymmetry(pressure: np.ndarray) -> float:
    """How far the upper half is from the mirror image of the lower half (0: mirror images)."""
    return float(np.abs(pressure - pressure[::-1]).sum() / pressure.sum())


def test_a_tilted_peg_turns_the_patch_by_the_tilt(centred_10N):
    rig0, pressure0 = centred_10N
    rig = Rig(10.0, X_WPeg=_tilted_peg(TILT_DEG))
    rig.advance_to_frame(SETTLE_FRAME)
    pressure = rig.pressure()
    # The tilt in P's xy-plane, sign included, from the peg poses (E's y is P's -z here).
    turn = _axis_angle_in_pad_deg(rig) - _axis_angle_in_pad_deg(rig0)
    assert abs(turn) == pytest.approx(TILT_DEG, abs=0.3)  # the peg stayed as it was put
    angle0 = _principal_angle_deg(pressure0, rig.config)
    angle = _principal_angle_deg(pressure, rig.config)
    assert abs(angle0) < 0.5  # the untilted patch lies along P's x, the image columns
    assert angle - angle0 == pytest.approx(turn, abs=2.0)
    # Untilted, the band is its own mirror image about the pad's x axis; tilted it is not.
    assert _mirror_asymmetry(pressure0) < 0.02
    assert _mirror_asymmetry(pressure) > 0.2
    # The band's centre line climbs across the image as the tilt predicts: between two column
    # windows its centre rows differ by (distance) tan(turn) / pixel. (The windows keep clear of
    # the pad's last 0.65 mm, where the gel's pressure field falls to zero at its end faces.)
    v = np.arange(pressure.shape[0])[:, None]
    first, last = pressure[:, 10:30], pressure[:, -30:-10]
    rows_first = (first * v).sum() / first.sum()
    rows_last = (last * v).sum() / last.sum()
    span = (pressure.shape[1] - 40) * rig.config.pixel_size
    expected_rows = -span * np.tan(np.radians(turn)) / rig.config.pixel_size  # rows run along -y
    assert rows_last - rows_first == pytest.approx(expected_rows, abs=1.0)


# --- Slip ---------------------------------------------------------------------------------------


def _pair_friction(rig: Rig) -> float:
    """Dynamic friction coefficient of the pads against the peg, as Drake combines them."""
    inspector = rig.scene_graph.model_inspector()

    def friction(geometry_id):
        return inspector.GetProximityProperties(geometry_id).GetProperty("material",
                                                                           "coulomb_friction")

    (peg_geometry,) = rig.plant.GetCollisionGeometriesForBody(rig.peg)
    pads = [g for g in rig.pad_geometries
            if inspector.GetProximityProperties(g).HasProperty("hydroelastic", "compliance_type")]
    assert len(pads) == 1
    return CalcContactFrictionFromSurfaceProperties(friction(pads[0]),
                                                    friction(peg_geometry)).dynamic_friction()


def _run_push(rig: Rig, k0: int, push: float, frames: int):
    """From frame k0 on, pushes the peg along P's +x with `push` N; returns the frames
    (pressure, image, peg top in P) from k0 to k0 + frames."""
    x_W = rig.R_WP()[:, 0]
    force = ExternallyAppliedSpatialForce()
    force.body_index = rig.peg.index()
    force.p_BoBq_B = np.zeros(3)
    force.F_Bq_W = SpatialForce(np.zeros(3), push * x_W)
    rig.plant.get_applied_spatial_force_input_port().FixValue(rig.plant_context, [force])
    out = [(rig.pressure(), rig.image(), rig.X_PF("peg_top").translation())]
    for k in range(k0 + 1, k0 + 1 + frames):
        rig.advance_to_frame(k)
        out.append((rig.pressure(), rig.image(), rig.X_PF("peg_top").translation()))
    return out


LOW_GRIP = 1.0  # N per finger: holds the 95 g peg (sliding friction 1.8 N against 0.93 N)
NET_PUSH = 0.1  # N beyond what friction holds: about 1 m/s^2 on the peg
PUSH_FRAME = 6  # 0.4 s: settled; the push starts right after this frame
# Drake's docs (DiscreteContactApproximation): "kSap and kSimilar introduce a spurious effect of
# 'gliding' in sliding contact ... kLagged does not suffer from this". Under the station's SAP
# the sliding peg lifts off the pads (see test_slip_under_the_station_solver_keeps_the_patch),
# so the slip tests that look at the image's motion use Drake's recommended kLagged.
SLIDING = "lagged"


def _push_beating_friction(rig: Rig) -> float:
    """The push (N along P's +x) that exceeds the settled grasp's sliding friction, with the
    peg's weight, by NET_PUSH: friction is the pair's dynamic coefficient (Drake combines the
    two geometries' values) times both pads' normal forces from the solver."""
    mu = _pair_friction(rig)
    squeeze = 2 * rig.solver_normal_force()  # both pads, equal by symmetry
    x_W = rig.R_WP()[:, 0]
    weight_along_x = rig.peg.default_mass() * rig.plant.gravity_field().gravity_vector() @ x_W
    return mu * squeeze - weight_along_x + NET_PUSH


@pytest.fixture(scope="module")
def low_grip_push():
    rig = Rig(LOW_GRIP, contact_approximation=SLIDING)
    rig.advance_to_frame(PUSH_FRAME)
    return _push_beating_friction(rig)


@pytest.fixture(scope="module")
def slipping(low_grip_push):
    """Frames PUSH_FRAME .. PUSH_FRAME + 2 of the low grip pushed beyond friction."""
    rig = Rig(LOW_GRIP, contact_approximation=SLIDING)
    rig.advance_to_frame(PUSH_FRAME)
    return rig, _run_push(rig, PUSH_FRAME, low_grip_push, 2)


def _relative_change(p_a: np.ndarray, p_b: np.ndarray) -> float:
    return float(np.abs(p_b - p_a).sum() / p_a.sum())


def test_a_push_beyond_friction_slides_the_patch_along_the_push(slipping):
    rig, frames = slipping
    config = rig.config
    centroids = [_centroid_uv(p) for p, _, _ in frames]
    for (p_a, image_a, top_a), (p_b, image_b, top_b), c_a, c_b in zip(
            frames, frames[1:], centroids, centroids[1:]):
        assert (p_b > 0).sum() > 1000  # still on the pad
        # The peg slid out along P's +x (its top edge moved by more than a millimetre) ...
        assert top_b[0] - top_a[0] > 1e-3
        # ... and the patch's centroid followed along +u (image columns), not across.
        assert c_b[0] - c_a[0] > 5.0, f"centroid moved {c_b - c_a} px"
        assert abs(c_b[1] - c_a[1]) < 1.0
        # Successive frames differ, in pressure and far beyond the noise in the image.
        assert _relative_change(p_a, p_b) > 0.2
        diff = np.abs(image_b.astype(float) - image_a).max(axis=2)
        assert (diff > 8 * config.noise_std).sum() > 100
    # It accelerates: the second frame moved further than the first.
    assert centroids[2][0] - centroids[1][0] > centroids[1][0] - centroids[0][0]


def test_the_same_push_on_the_default_grip_leaves_the_frames_unchanged(low_grip_push):
    rig = Rig(LoadScenario().robot.gripper_force, contact_approximation=SLIDING)
    rig.advance_to_frame(PUSH_FRAME)
    frames = _run_push(rig, PUSH_FRAME, low_grip_push, 2)
    config = rig.config
    for (p_a, image_a, top_a), (p_b, image_b, top_b) in zip(frames, frames[1:]):
        assert abs(top_b[0] - top_a[0]) < 2e-5  # the peg holds (microns of creep at most)
        np.testing.assert_allclose(_centroid_uv(p_b), _centroid_uv(p_a), atol=0.1)
        assert _relative_change(p_a, p_b) < 0.01
        diff = image_b.astype(float) - image_a
        assert np.abs(diff).max() < 8 * config.noise_std  # two frames' noise, nothing more
        assert np.abs(diff).mean() < 1.5 * config.noise_std


def test_slip_frames_show_the_peg_where_it_is_at_the_frame_time(slipping):
    """While the peg slides (0.08 m/s at the first frame, 0.16 m/s at the second), each frame's
    patch starts at the peg's top edge as the plant has it when the frame is taken."""
    rig, frames = slipping
    for k, (pressure, _, top) in enumerate(frames[1:], start=PUSH_FRAME + 1):
        u_top, _ = _to_pixels(top, rig.config)
        edge = np.flatnonzero((pressure > 0).any(axis=0)).min()
        assert abs(edge - u_top) <= 2.0, (
            f"frame {k}: the patch starts at column {edge}, the peg's top edge is at column "
            f"{u_top:.1f}: the contact surfaces are not from the state of the pad pose (the "
            "plant's sampled contact results lag its body poses by one step)")


def test_outputs_read_late_in_a_frame_show_that_frame(low_grip_push):
    """The image and the pressure map are drawn when read, from what the frame kept: read just
    before the next frame, while the peg slides on, they are the frame's; the next frame's
    differ."""
    rig = Rig(LOW_GRIP, contact_approximation=SLIDING)
    rig.advance_to_frame(PUSH_FRAME)
    pressure, image, top = _run_push(rig, PUSH_FRAME, low_grip_push, 1)[-1]
    rig.simulator.AdvanceTo((PUSH_FRAME + 1.9) / rig.config.rate)
    assert rig.X_PF("peg_top").translation()[0] - top[0] > 1e-3  # slid on by over a millimetre
    np.testing.assert_array_equal(rig.image(), image)
    np.testing.assert_array_equal(rig.pressure(), pressure)
    rig.advance_to_frame(PUSH_FRAME + 2)
    diff = np.abs(rig.image().astype(float) - image).max(axis=2)
    assert (diff > 8 * rig.config.noise_std).sum() > 100
    assert _relative_change(pressure, rig.pressure()) > 0.2


def test_slip_under_the_station_solver_keeps_the_patch():
    """The station's own contact settings: a peg sliding in a light grasp stays pressed on the
    pad (the force-limited gripper keeps squeezing), so every frame still shows it."""
    rig = Rig(LOW_GRIP)
    rig.advance_to_frame(PUSH_FRAME)
    frames = _run_push(rig, PUSH_FRAME, _push_beating_friction(rig), 2)
    assert frames[-1][2][0] - frames[0][2][0] > 2e-3  # it slid
    for k, (pressure, _, top) in enumerate(frames, start=PUSH_FRAME):
        area = (pressure > 0).sum()
        integral = float(pressure.sum(dtype=np.float64)) * rig.config.pixel_size**2
        assert area > 1000 and integral == pytest.approx(LOW_GRIP, rel=0.25), (
            f"frame {k}: patch of {area} px pressing {integral:.2f} N while the peg slides in a "
            f"{LOW_GRIP} N grasp (plant_config.discrete_contact_approximation = "
            f"{LoadScenario().plant_config.discrete_contact_approximation})")


def test_the_initial_frame_shows_the_grasp():
    """The sensor also updates at initialization: with the peg squeezed between the pads from
    the start, the first frame shows the contact."""
    rig = Rig(LoadScenario().robot.gripper_force)
    pressure = rig.pressure()
    assert (pressure > 0).sum() > 1000, (
        "the initialization frame is blank although the pads squeeze the peg (the plant's "
        "sampled contact results are empty before its first step)")
    assert rig.pad_force()[0] > 0


# --- Bad configuration --------------------------------------------------------------------------


@pytest.mark.parametrize("field, value", [
    ("width", 0), ("height", -1), ("rate", 0.0), ("pixel_size", 0.0)])
def test_bad_configuration_names_the_field(field, value):
    config = TactileSensorConfig(**{field: value})
    with pytest.raises(ValueError, match=rf"\b{field}\b") as error:
        config.validate()
    others = {"width", "height", "rate", "pixel_size"} - {field}
    assert not any(f".{other}" in str(error.value) for other in others)
    # The constructor refuses it too, before building anything.
    rig = Rig(10.0, X_WPeg=FAR_AWAY)
    with pytest.raises(ValueError, match=rf"\b{field}\b"):
        TactileSensor(plant=rig.plant, pad_frame=rig.plant.GetFrameByName(PAD_FRAME),
                      pad_geometries=rig.pad_geometries, config=config)


def test_empty_pad_geometries_is_refused():
    rig = Rig(10.0, X_WPeg=FAR_AWAY)
    with pytest.raises(ValueError, match="pad_geometries"):
        TactileSensor(plant=rig.plant, pad_frame=rig.plant.GetFrameByName(PAD_FRAME),
                      pad_geometries=[], config=TactileSensorConfig())
