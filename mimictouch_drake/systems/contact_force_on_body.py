"""ContactForceOnBody: the net contact force on one body from everything but a set of others."""

from __future__ import annotations

from collections.abc import Iterable
from typing import TYPE_CHECKING

import numpy as np
from pydrake.systems.framework import LeafSystem

if TYPE_CHECKING:
    from pydrake.multibody.plant import MultibodyPlant
    from pydrake.multibody.tree import RigidBody


class ContactForceOnBody(LeafSystem):
    """Sums, in world, the contact forces that act on `body` from geometries not in `ignore`
    (hydroelastic and point contact). For the peg, ignoring the gripper's pads, this is what an
    operator guiding the arm by hand feels of the environment.

    .. pydrake_system::

        name: ContactForceOnBody
        input_ports:
        - contact_results
        output_ports:
        - force
    """

    def __init__(self, *, plant: MultibodyPlant, body: RigidBody,
                 ignore_bodies: Iterable[RigidBody] = ()):
        super().__init__()
        self._own = set(plant.GetCollisionGeometriesForBody(body))
        self._ignored = {g for b in ignore_bodies for g in plant.GetCollisionGeometriesForBody(b)}
        if not self._own:
            raise ValueError(f"ContactForceOnBody: body '{body.name()}' has no collision geometry")
        self._contact = self.DeclareAbstractInputPort(
            "contact_results", plant.get_contact_results_output_port().Allocate())
        self.DeclareVectorOutputPort("force", 3, self._calc)

    def _calc(self, context, output):
        results = self._contact.Eval(context)
        force = np.zeros(3)
        for i in range(results.num_hydroelastic_contacts()):
            info = results.hydroelastic_contact_info(i)
            surface = info.contact_surface()
            m, n = surface.id_M(), surface.id_N()
            if m in self._own and n not in self._ignored:
                force += info.F_Ac_W().translational()
            elif n in self._own and m not in self._ignored:
                force -= info.F_Ac_W().translational()
        for i in range(results.num_point_pair_contacts()):
            info = results.point_pair_contact_info(i)
            a, b = info.point_pair().id_A, info.point_pair().id_B
            if a in self._own and b not in self._ignored:
                force -= info.contact_force()  # contact_force() acts on B
            elif b in self._own and a not in self._ignored:
                force += info.contact_force()
        output.SetFromVector(force)
