"""Rendering an optical tactile sensor's image from hydroelastic contact surfaces (numpy, OpenCV
and the numba kernels of kernels.py).

Pad frame P: origin at the centre of the gel's surface, z out of the gel, x along image columns,
y against image rows (image row 0 is at +y). Pixel (row v, column u) has its centre at
x = (u + 0.5 - W/2) * pixel_size, y = (H/2 - v - 0.5) * pixel_size.
"""

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np
from pydrake.geometry import ContactSurface
from pydrake.math import RigidTransform

from mimictouch_drake.sensors.tactile.kernels import (AddUpsampled, FillPlanes, ProjectFaces,
                                                      ShadingDelta)

SHADING_STEP = 2  # the indentation and its shading are computed on a grid this much coarser


@dataclass(frozen=True)
class PadGrid:
    """The gel's pixel grid (pixel centres as in the module docstring)."""

    width: int
    height: int
    pixel_size: float


def SurfaceFaces(surface: ContactSurface) -> tuple:
    """A contact surface's faces as numpy arrays: (vertices in W (N, 3), pressure at each vertex
    (N,), vertex counts of the faces (F,), the faces' vertex indices one face after another (sum
    of counts,))."""
    if surface.is_triangle():
        mesh, fld = surface.tri_mesh_W(), surface.tri_e_MN()
        indices = np.array([[t.vertex(i) for i in range(3)] for t in mesh.triangles()],
                           dtype=np.intp).reshape(-1)
        counts = np.full(mesh.num_elements(), 3, dtype=np.intp)
    else:
        mesh, fld = surface.poly_mesh_W(), surface.poly_e_MN()
        data = mesh.face_data()  # [n, v0 .. vn-1, n, ...]
        heads, i = [], 0
        while i < len(data):
            heads.append(i)
            i += data[i] + 1
        data = np.asarray(data, dtype=np.intp)
        counts = data[heads]
        indices = np.delete(data, heads)
    count = mesh.num_vertices()
    vertices = np.array(list(map(mesh.vertex, range(count))))
    pressure = np.fromiter(map(fld.EvaluateAtVertex, range(count)), float, count)
    return vertices, pressure, counts, indices


@dataclass
class ContactPolygons:
    """The pad's contact polygons projected onto the gel plane, lowest pressure first: their
    vertices' pixel coordinates (u, v), one polygon after another, the number of vertices of
    each, and per polygon the planes a u + b v + c of pressure (Pa) and indentation (m, depth
    below the gel) in full-resolution pixels."""

    vertices: np.ndarray  # (sum of counts, 2)
    counts: np.ndarray  # (F,)
    pressure_planes: np.ndarray  # (F, 3)
    depth_planes: np.ndarray  # (F, 3)


def ProjectContact(surfaces_faces: Sequence[tuple], X_WP: RigidTransform,
                   grid: PadGrid) -> ContactPolygons:
    """Projects contact surfaces, given by their SurfaceFaces, into the pad's pixel grid (see
    ContactPolygons)."""
    if not surfaces_faces:
        return ContactPolygons(np.zeros((0, 2)), np.zeros(0, np.intp),
                               np.zeros((0, 3)), np.zeros((0, 3)))
    if len(surfaces_faces) == 1:
        vertices, pressure, counts, indices = surfaces_faces[0]
    else:  # one mesh: each surface's vertex indices shifted past the vertices before it
        offsets = np.cumsum([0] + [len(faces[0]) for faces in surfaces_faces[:-1]])
        vertices, pressure, counts, indices = (
            np.concatenate(parts) for parts in zip(*surfaces_faces))
        indices = indices + np.repeat(offsets, [len(faces[3]) for faces in surfaces_faces])
    X_PW = X_WP.inverse()
    return ContactPolygons(*ProjectFaces(
        np.ascontiguousarray(vertices, float), np.ascontiguousarray(pressure, float),
        np.ascontiguousarray(counts, np.int64), np.ascontiguousarray(indices, np.int64),
        X_PW.rotation().matrix(), X_PW.translation(), grid.pixel_size, grid.width, grid.height))


def RasterizePlanes(polygons: ContactPolygons, planes: np.ndarray, grid: PadGrid,
                    step: int = 1) -> np.ndarray:
    """The field given by each polygon's plane, on the pad's grid coarsened `step` times
    (float32, ceil(height / step) x ceil(width / step); zero where nothing touches, clipped at
    zero): each pixel whose centre is inside a polygon. Where polygons overlap in projection,
    the later (higher-pressure) one wins."""
    shape = (-(-grid.height // step), -(-grid.width // step))
    field = np.zeros(shape, np.float32)
    if not len(polygons.counts):
        return field
    # Coarse pixel (i, j) is centred on the full-resolution point u = step j + (step - 1) / 2.
    vertices = (polygons.vertices - (step - 1) / 2) / step
    a, b, c = np.asarray(planes, dtype=np.float64).T
    coarse = np.stack([a * step, b * step, c + (a + b) * (step - 1) / 2], axis=1)
    FillPlanes(vertices, polygons.counts, coarse.astype(np.float32), field)
    return field


@dataclass
class GelOptics:
    # Mean colour of the unpressed gel, RGB (0-255).
    base_color: list[float] = field(default_factory=lambda: [110.0, 115.0, 125.0])
    # Light directions around the gel, azimuth in degrees from +x, and their common elevation.
    light_azimuths_deg: list[float] = field(default_factory=lambda: [90.0, 210.0, 330.0])
    light_elevation_deg: float = 30.0
    # Light colours, RGB (0-1) per light: red, green and blue LEDs as in a GelSight.
    light_colors: list[list[float]] = field(default_factory=lambda: [
        [1.0, 0.1, 0.1], [0.1, 1.0, 0.1], [0.1, 0.1, 1.0]])
    # Intensity change per unit change of the cosine between normal and light.
    shading_gain: float = 220.0
    # How much brighter the unpressed gel is near each light than far from it (0-1).
    illumination_falloff: float = 0.25
    # Standard deviation of the gel's elastic spreading of an indentation, m.
    spread_sigma: float = 0.25e-3

    def validate(self, name: str = "optics") -> None:
        if len(self.base_color) != 3:
            raise ValueError(f"{name}.base_color: expected 3 numbers (RGB)")
        if len(self.light_colors) != len(self.light_azimuths_deg) or any(
                len(c) != 3 for c in self.light_colors):
            raise ValueError(f"{name}.light_colors: expected one RGB triple per light azimuth")
        if not 0 < self.light_elevation_deg < 90:
            raise ValueError(f"{name}.light_elevation_deg: must be in (0, 90) degrees")
        if self.spread_sigma < 0:
            raise ValueError(f"{name}.spread_sigma: must be >= 0 m")

    def LightDirections(self) -> np.ndarray:
        el = math.radians(self.light_elevation_deg)
        az = np.radians(self.light_azimuths_deg)
        return np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az),
                         np.full_like(az, np.sin(el))], axis=1)

    def Background(self, width: int, height: int, seed: int) -> np.ndarray:
        """The image of the unpressed gel: the LEDs' falloff across it and a fixed pattern."""
        u = (np.arange(width) + 0.5) / width * 2 - 1
        v = 1 - (np.arange(height) + 0.5) / height * 2
        x, y = np.meshgrid(u, v)
        image = np.tile(np.asarray(self.base_color, np.float32), (height, width, 1))
        for direction, color in zip(self.LightDirections(), self.light_colors):
            toward = (x * direction[0] + y * direction[1]) / max(np.hypot(*direction[:2]), 1e-9)
            image += (self.illumination_falloff * 60.0 * toward)[..., None] * np.asarray(color)
        pattern = np.random.default_rng([seed, 0x6E1]).normal(0, 2.0, (height, width)).astype(np.float32)
        image += cv2.GaussianBlur(pattern, (0, 0), 2.0)[..., None]
        return np.clip(np.round(image), 0, 255).astype(np.uint8)


_MASK64 = (1 << 64) - 1


def FrameHash(seed: int, index: int) -> int:
    """A 64-bit hash of (seed, index) (SplitMix64's finalizer): cheap, seeded per-frame randomness
    where creating a numpy Generator per frame would cost more than the frame's use of it."""
    z = (seed * 0x9E3779B97F4A7C15 + (index + 1) * 0xD1B54A32D192ED03) & _MASK64
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK64
    return z ^ (z >> 31)


class NoiseBank:
    """Seeded Gaussian pixel noise of standard deviation `std` (intensity levels), cheap per
    frame: one field larger than the image is drawn once, and each frame takes a window of it at
    an offset hashed from the seed and the frame index (the same seed and frame index always give
    the same noise; there are MARGIN^2 windows). The field holds the noise rounded to whole
    levels (the image is whole levels too) as two uint8 parts, what it adds and what it takes
    away (one of them is zero at each pixel), so that a frame adds it with two saturating byte
    operations; one field keeps the memory a frame reads from small (under 1 MB)."""

    MARGIN = 96

    def __init__(self, shape: tuple[int, int, int], seed: int, std: float = 1.0):
        h, w, c = shape
        self._seed = int(seed)
        self._shape = (h, w)
        rng = np.random.default_rng([seed, 0x401])
        noise = std * rng.standard_normal((h + self.MARGIN, w + self.MARGIN, c), dtype=np.float32)
        levels = np.clip(np.rint(noise), -255, 255)  # more than 255 levels saturates any pixel
        self._raise = np.maximum(levels, 0).astype(np.uint8)
        self._lower = np.maximum(-levels, 0).astype(np.uint8)

    def Sample(self, frame_index: int) -> tuple[np.ndarray, np.ndarray]:
        """(what frame `frame_index`'s noise adds, what it takes away): uint8 (H, W, 3) views."""
        offset = FrameHash(self._seed, frame_index)
        dy, dx = offset % self.MARGIN, (offset >> 32) % self.MARGIN
        h, w = self._shape
        window = (slice(dy, dy + h), slice(dx, dx + w))
        return self._raise[window], self._lower[window]


class GelShader:
    """Shades one sensor's frames: the background, shaded by the pressed gel's normals, plus noise.

    The shading is computed on the indentation's (coarser) grid and added to the image,
    interpolated to full resolution, only over the rows it changes (kernels.py); the noise is
    added to the background in bytes. A frame allocates no full-size float arrays and reads
    little memory (in a running simulation the cost of a frame is mostly memory traffic and cold
    caches).
    """

    def __init__(self, background: np.ndarray, pixel_size: float, optics: GelOptics):
        """`background`: the image of the unpressed gel, uint8 (H, W, 3)."""
        self._background = background
        self._pixel_size = pixel_size
        self._optics = optics
        lights = optics.LightDirections()
        to_rgb = optics.shading_gain * np.asarray(optics.light_colors)
        M_T = (lights.T @ to_rgb).astype(np.float32).T  # RGB change per unit normal component
        # (d_cols nz, d_rows nz, nz, 1) of the indentation (see ShadingDelta) to the change of
        # intensity: rows run along -y, so the normal's y component is -d_rows nz; the last
        # column subtracts the unpressed gel's shading, the change for the normal (0, 0, 1), so
        # that the change is exactly zero where the gel is flat.
        self._to_delta = np.ascontiguousarray(
            np.column_stack([M_T[:, 0], -M_T[:, 1], M_T[:, 2], -M_T[:, 2]]))

    def _Delta(self, indentation: np.ndarray) -> tuple[np.ndarray, int, int]:
        """(the change of intensity (float32, 3 x the indentation's grid) the pressed gel makes,
        its first changed row, one past its last)."""
        spacing = self._pixel_size * self._background.shape[1] / indentation.shape[1]
        sigma = self._optics.spread_sigma / spacing
        spread = cv2.GaussianBlur(indentation, (0, 0), sigma) if sigma > 0 else indentation
        delta = np.empty((3,) + spread.shape, np.float32)
        first, last = ShadingDelta(np.ascontiguousarray(spread, np.float32), spacing,
                                   self._to_delta, delta)
        return delta, first, last

    def Shade(self, indentation: np.ndarray, noise: tuple | None = None,
              out: np.ndarray | None = None) -> np.ndarray:
        """The uint8 image (written into `out` when given) for `indentation` (m), on the pad's
        grid or on a coarser one (the gel spreads an indentation over several pixels, so the
        shading is smooth and is interpolated back to full resolution); `noise` is a NoiseBank
        sample. Pixels are rounded to the nearest level and clipped to 0-255."""
        height, width = self._background.shape[:2]
        if out is None:
            out = np.empty(self._background.shape, np.uint8)
        if noise is None:
            np.copyto(out, self._background)
        else:
            cv2.add(self._background, noise[0], dst=out)
            cv2.subtract(out, noise[1], dst=out)
        if not indentation.any():
            return out
        delta, first, last = self._Delta(indentation)
        rows, cols = delta.shape[1:]
        if first == last:
            return out
        r0, r1 = 0, height
        step = height // rows
        if step * rows == height and step * cols == width:
            # Image rows outside step*(first-1) .. step*(last+1) interpolate zeros only.
            r0, r1 = step * max(first - 1, 0), step * min(last + 1, rows)
        AddUpsampled(delta, rows / height, cols / width, r0, r1, out)
        return out
