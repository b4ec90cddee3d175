"""FixtureContactSampler: the fixture's contact levels, sampled for the contact microphone."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from pydrake.multibody.tree import BodyIndex
from pydrake.systems.framework import Context, LeafSystem

if TYPE_CHECKING:
    from pydrake.multibody.plant import MultibodyPlant
    from pydrake.multibody.tree import RigidBody

# Faces of a hydroelastic contact surface used to estimate its mean normal (area-weighted); a
# strided subset keeps the per-sample work bounded on surfaces with hundreds of faces.
_NORMAL_FACES = 4


def UnpackContactSamples(samples: np.ndarray) -> tuple:
    """(count, times, forces, drives) of a `contact_samples` vector: the number of samples taken
    so far and three ring-buffer views (sample i is in slot i % capacity; unused slots: NaN time)."""
    capacity = (len(samples) - 1) // 3
    return (int(samples[0]), samples[1:1 + capacity], samples[1 + capacity:1 + 2 * capacity],
            samples[1 + 2 * capacity:])


class FixtureContactSampler(LeafSystem):
    """Every `period` sums the contacts that involve a fixture body into two numbers and keeps
    them with their time in a ring buffer of `capacity` samples (discrete state):

    - the normal force `sum(a_i f_i)` (N), and
    - the friction drive `sum(a_i f_i s_i)` (N m/s),

    with f_i the normal force of contact i, s_i its slip speed (the tangential relative velocity
    of the two bodies at the contact point, from the body poses and spatial velocities) and
    a_i = 1 / (1 + d_i / attenuation_length) the attenuation over the distance d_i from the
    contact point to the microphone `p_WM`.

    Output `contact_samples` is the buffer `[count, times (capacity), forces (capacity), drives
    (capacity)]` (see `UnpackContactSamples`); unused slots have NaN times.

    .. pydrake_system::

        name: FixtureContactSampler
        input_ports:
        - contact_results
        - body_poses
        - body_spatial_velocities
        output_ports:
        - contact_samples

    Connect the inputs to the plant's `get_contact_results_output_port()`,
    `get_body_poses_output_port()` and `get_body_spatial_velocities_output_port()`. A sample at
    a plant step reuses the contact results the plant's own step computes; what it costs is
    Python reading them (0.05 ms per sample with one peg-fixture contact when timed alone, about
    0.19 ms inside a running simulation, whose plant step leaves the caches cold; 2-core machine).
    """

    def __init__(self, *, plant: MultibodyPlant, fixture_bodies: Sequence[BodyIndex | RigidBody],
                 p_WM: np.ndarray, period: float, capacity: int,
                 attenuation_length: float = 0.1):
        """
        Args:
          plant: the finalized MultibodyPlant whose contact results are connected.
          fixture_bodies: BodyIndex (or RigidBody) list; contacts involving any of them count.
          p_WM: microphone position in world, m (3).
          period: sampling period, s.
          capacity: samples the ring buffer holds (>= 1).
          attenuation_length: distance over which the sound falls to half, m.
        """
        super().__init__()
        for name, value in (("period", period), ("attenuation_length", attenuation_length)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"FixtureContactSampler: {name} must be finite and > 0, got "
                                 f"{value}")
        if int(capacity) != capacity or capacity < 1:
            raise ValueError(f"FixtureContactSampler: capacity must be an integer >= 1, got "
                             f"{capacity}")
        p_WM = np.asarray(p_WM, dtype=float)
        if p_WM.shape != (3,) or not np.all(np.isfinite(p_WM)):
            raise ValueError(f"FixtureContactSampler: p_WM must be 3 finite numbers, got {p_WM}")
        if not plant.is_finalized():
            raise ValueError("FixtureContactSampler: plant must be finalized")
        fixture = []
        for body in fixture_bodies:
            index = int(body.index()) if hasattr(body, "index") else int(body)
            if not 0 <= index < plant.num_bodies():
                raise ValueError(f"FixtureContactSampler: fixture_bodies: no body with index "
                                 f"{index}")
            fixture.append(index)
        if not fixture:
            raise ValueError("FixtureContactSampler: fixture_bodies must name at least one body")
        self._p_WM = p_WM
        self._attenuation_length = float(attenuation_length)
        self._geometry_body = {
            g: i for i in range(plant.num_bodies())
            for g in plant.GetCollisionGeometriesForBody(plant.get_body(BodyIndex(i)))}
        # Bodies welded to the world never move: a contact point on them has no velocity.
        self._moving = [not plant.IsAnchored(plant.get_body(BodyIndex(i)))
                        for i in range(plant.num_bodies())]
        self._fixture_geometries = frozenset(
            g for g, b in self._geometry_body.items() if b in fixture)
        if not self._fixture_geometries:
            raise ValueError("FixtureContactSampler: fixture_bodies have no collision geometry")

        self._capacity = int(capacity)
        c = self._capacity
        self._samples = self.DeclareDiscreteState(
            np.concatenate(([0.0], np.full(c, np.nan), np.zeros(2 * c))))
        self._contact_results = self.DeclareAbstractInputPort(
            "contact_results", plant.get_contact_results_output_port().Allocate())
        self._poses = self.DeclareAbstractInputPort(
            "body_poses", plant.get_body_poses_output_port().Allocate())
        self._velocities = self.DeclareAbstractInputPort(
            "body_spatial_velocities", plant.get_body_spatial_velocities_output_port().Allocate())
        self.DeclareStateOutputPort("contact_samples", self._samples)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._sample)

    @property
    def capacity(self) -> int:
        """Samples the ring buffer holds."""
        return self._capacity

    def _attenuated(self, p_W: np.ndarray, f_n: float) -> float:
        d = p_W - self._p_WM
        return 1.0 / (1.0 + math.sqrt(d @ d) / self._attenuation_length) * f_n

    def ContactLevels(self, context: Context) -> tuple[float, float]:
        """(sum a_i f_i, sum a_i f_i s_i) over the contacts that involve a fixture body now."""
        results = self._contact_results.Eval(context)
        force = drive = 0.0
        X = V = None
        fixture = self._fixture_geometries
        for i in range(results.num_hydroelastic_contacts()):
            info = results.hydroelastic_contact_info(i)
            surface = info.contact_surface()
            id_M, id_N = surface.id_M(), surface.id_N()
            if id_M not in fixture and id_N not in fixture:
                continue
            count = surface.num_faces()
            n = np.zeros(3)
            for f in range(0, count, max(1, count // _NORMAL_FACES)):
                n += surface.area(f) * surface.face_normal(f)
            n /= math.sqrt(n @ n)  # out of N, into M
            f_n = float(info.F_Ac_W().translational() @ n)
            if f_n <= 0.0:
                continue
            p = surface.centroid()
            v = np.zeros(3)  # velocity of M's material point at p relative to N's
            for body, sign in ((self._geometry_body[id_M], 1.0), (self._geometry_body[id_N], -1.0)):
                if self._moving[body]:
                    if X is None:
                        X, V = self._poses.Eval(context), self._velocities.Eval(context)
                    v += sign * V[body].Shift(p - X[body].translation()).translational()
            v -= (v @ n) * n
            a_f = self._attenuated(p, f_n)
            force += a_f
            drive += a_f * math.sqrt(v @ v)
        for i in range(results.num_point_pair_contacts()):
            info = results.point_pair_contact_info(i)
            pair = info.point_pair()
            if pair.id_A not in fixture and pair.id_B not in fixture:
                continue
            a_f = self._attenuated(info.contact_point(),
                                   abs(float(info.contact_force() @ pair.nhat_BA_W)))
            force += a_f
            drive += a_f * info.slip_speed()
        return force, drive

    def _sample(self, context, state):
        force, drive = self.ContactLevels(context)
        buffer = state.get_mutable_vector(self._samples).get_mutable_value()
        count = int(buffer[0])
        slot = 1 + count % self._capacity
        c = self._capacity
        buffer[slot] = context.get_time()
        buffer[slot + c] = force
        buffer[slot + 2 * c] = drive
        buffer[0] = count + 1
