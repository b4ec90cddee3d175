"""TactileSensor: a GelSight-like image of the gel pad, rendered from hydroelastic contact."""

import copy
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np
from pydrake.common.value import Value
from pydrake.geometry import GeometryId
from pydrake.math import RigidTransform
from pydrake.multibody.plant import ContactResults, MultibodyPlant
from pydrake.multibody.tree import Frame
from pydrake.systems.framework import Context, LeafSystem, ValueProducer
from pydrake.systems.sensors import ImageRgb8U

from mimictouch_drake.sensors.tactile.rendering import (SHADING_STEP, ContactPolygons, GelOptics,
                                                        GelShader, NoiseBank, PadGrid,
                                                        ProjectContact, RasterizePlanes,
                                                        SurfaceFaces)


@dataclass
class TactileSensorConfig:
    # Image size in pixels (a GelSight Mini streams 400 x 300; TacSL's calibration uses 320 x 240).
    width: int = 320
    height: int = 240
    # Size of one pixel on the gel, m (TacSL's GelSight Mini calibration: 0.065 mm).
    pixel_size: float = 0.065e-3
    # Frame rate, Hz (the GelSight Mini: 15 Hz).
    rate: float = 15.0
    # Standard deviation of the Gaussian pixel noise, intensity levels (0-255 scale).
    noise_std: float = 1.0
    # Seed of the pixel noise and of the background's fixed pattern.
    seed: int = 0
    # The optics: background, lights and how the gel spreads an indentation.
    optics: GelOptics = field(default_factory=GelOptics)

    def validate(self, name: str = "tactile") -> None:
        for key in ("width", "height"):
            if getattr(self, key) <= 0:
                raise ValueError(f"{name}.{key}: resolution must be > 0 pixels, got {getattr(self, key)}")
        if not self.pixel_size > 0:
            raise ValueError(f"{name}.pixel_size: must be > 0 m, got {self.pixel_size}")
        if not self.rate > 0:
            raise ValueError(f"{name}.rate: must be > 0 Hz, got {self.rate}")
        if not self.noise_std >= 0:
            raise ValueError(f"{name}.noise_std: must be >= 0, got {self.noise_std}")
        self.optics.validate(f"{name}.optics")


class TactileSensor(LeafSystem):
    """An optical tactile sensor on a compliant hydroelastic pad.

    Every 1/rate s it takes the hydroelastic contact surfaces that touch the pad, expresses them in
    the pad frame P (origin at the gel surface's centre, z out of the gel, x along image columns,
    y against image rows), and rasterizes their polygons onto the gel's pixel grid: the pressure
    map (Pa) and the indentation map (m, how far the surface is pressed below the gel). The
    indentation, spread as an elastic gel spreads it, gives surface normals that are shaded by
    coloured lights from several directions over the image of the unpressed gel, with seeded
    noise: the idea behind Taxim- and TACTO-style renderers.

    Outputs: `tactile_image` (ImageRgb8U, height x width x 3), `pressure_map` (float32 array,
    height x width, Pa) and `pad_force` ([normal, shear_x, shear_y] of the contact force on the
    pad in P, N; normal is positive when pressing into the gel).

    The periodic event keeps in state the frame's contact (copies of the surfaces touching the
    pad, and the pad pose), its index (which seeds its noise) and the pad force; the polygons,
    the image and the pressure map are computed from them when those outputs are evaluated, at
    most once per frame (as a Drake camera renders when its image is asked for).

    .. pydrake_system::

        name: TactileSensor
        input_ports:
        - contact_results
        - body_poses
        output_ports:
        - tactile_image
        - pressure_map
        - pad_force
    """

    def __init__(self, *, plant: MultibodyPlant, pad_frame: Frame,
                 pad_geometries: Iterable[GeometryId], config: TactileSensorConfig):
        super().__init__()
        config.validate()
        self._config = config
        self._grid = PadGrid(config.width, config.height, config.pixel_size)
        self._pad_geometries = frozenset(pad_geometries)
        if not self._pad_geometries:
            raise ValueError("TactileSensor: pad_geometries is empty; the pad has no collision geometry")
        self._pad_body = int(pad_frame.body().index())
        self._X_BP = pad_frame.GetFixedPoseInBodyFrame()
        self._background = config.optics.Background(config.width, config.height, config.seed)
        self._shader = GelShader(self._background, config.pixel_size, config.optics)
        self._noise = (NoiseBank(self._background.shape, config.seed, config.noise_std)
                       if config.noise_std > 0 else None)
        self._contact = self.DeclareAbstractInputPort(
            "contact_results", plant.get_contact_results_output_port().Allocate())
        self._poses = self.DeclareAbstractInputPort(
            "body_poses", plant.get_body_poses_output_port().Allocate())
        # The frame's contact: (copies of the ContactSurfaces touching the pad, X_WP).
        self._frame_contact = self.DeclareAbstractState(Value(([], None)))
        self._frame = self.DeclareDiscreteState(1)  # the index of the frame the contact is of
        self._force = self.DeclareDiscreteState(3)
        self.period = 1.0 / config.rate
        self.DeclareInitializationUnrestrictedUpdateEvent(self._update)
        self.DeclarePeriodicUnrestrictedUpdateEvent(self.period, 0.0, self._update)
        self._polygons = self.DeclareCacheEntry(
            "contact polygons",
            ValueProducer(allocate=lambda: Value(ProjectContact([], None, self._grid)),
                          calc=self._calc_polygons),
            prerequisites_of_calc={self.abstract_state_ticket(self._frame_contact)})
        polygons = self._polygons.ticket()
        self.DeclareAbstractOutputPort(
            "tactile_image", lambda: Value(ImageRgb8U(config.width, config.height)),
            self._calc_image,
            prerequisites_of_calc={polygons, self.discrete_state_ticket(self._frame)})
        self.DeclareAbstractOutputPort(
            "pressure_map", lambda: Value(np.zeros((config.height, config.width), np.float32)),
            self._calc_pressure, prerequisites_of_calc={polygons})
        self.DeclareStateOutputPort("pad_force", self._force)

    @property
    def background(self) -> np.ndarray:
        """The image of the unpressed gel (height x width x 3, uint8)."""
        return self._background.copy()

    def Render(self, contact_results: ContactResults, X_WP: RigidTransform, frame_index: int,
               out: ImageRgb8U | None = None) -> tuple[ImageRgb8U, ContactPolygons, np.ndarray]:
        """One frame: (ImageRgb8U, ContactPolygons, [normal, shear_x, shear_y]) for the given
        contact results and pad pose X_WP; `frame_index` seeds its noise. The image is drawn into
        `out` when given."""
        surfaces, force = self._Contact(contact_results, X_WP)
        polygons = self._Polygons(surfaces, X_WP)
        return self._Image(polygons, frame_index, out), polygons, force

    def _Polygons(self, surfaces, X_WP):
        """The contact surfaces' faces, projected onto the pad's pixel grid."""
        return ProjectContact(list(map(SurfaceFaces, surfaces)), X_WP, self._grid)

    def _Contact(self, contact_results, X_WP):
        """(copies of the contact surfaces touching the pad, [normal, shear_x, shear_y])."""
        surfaces = []
        force_W = np.zeros(3)
        for i in range(contact_results.num_hydroelastic_contacts()):
            info = contact_results.hydroelastic_contact_info(i)
            surface = info.contact_surface()
            if surface.id_M() in self._pad_geometries:
                force_W += info.F_Ac_W().translational()
            elif surface.id_N() in self._pad_geometries:
                force_W -= info.F_Ac_W().translational()
            else:
                continue
            surfaces.append(copy.copy(surface))  # outlives the contact results
        F_P = X_WP.rotation().inverse() @ force_W
        return surfaces, np.array([-F_P[2], F_P[0], F_P[1]])

    def _Image(self, polygons, frame_index: int, out=None):
        """The frame's image (drawn into the ImageRgb8U `out` when given)."""
        c = self._config
        indentation = RasterizePlanes(polygons, polygons.depth_planes, self._grid, SHADING_STEP)
        image = out if out is not None else ImageRgb8U(c.width, c.height)
        noise = None
        if self._noise is not None:
            noise = self._noise.Sample(frame_index)
        self._shader.Shade(indentation, noise, out=image.mutable_data)
        return image

    def _calc_polygons(self, context, value):
        surfaces, X_WP = context.get_abstract_state(self._frame_contact).get_value()
        value.set_value(self._Polygons(surfaces, X_WP))

    def _calc_image(self, context, output):
        frame_index = int(context.get_discrete_state(self._frame).get_value()[0])
        self._Image(self._polygons.Eval(context), frame_index, output.get_mutable_value())

    def _calc_pressure(self, context, output):
        polygons = self._polygons.Eval(context)
        output.set_value(RasterizePlanes(polygons, polygons.pressure_planes, self._grid))

    def PadPose(self, context: Context) -> RigidTransform:
        """X_WP, the pad frame in world, from this system's `body_poses` input."""
        return self._poses.Eval(context)[self._pad_body] @ self._X_BP

    def _update(self, context, state):
        X_WP = self.PadPose(context)
        surfaces, force = self._Contact(self._contact.Eval(context), X_WP)
        state.get_mutable_abstract_state(self._frame_contact).set_value((surfaces, X_WP))
        state.get_mutable_discrete_state(self._frame).set_value(
            [round(context.get_time() * self._config.rate)])
        state.get_mutable_discrete_state(self._force).set_value(force)
