"""Rendering an optical tactile sensor's image from hydroelastic contact surfaces (numpy + OpenCV).

Pad frame P: origin at the centre of the gel's surface, z out of the gel, x along image columns,
y against image rows (image row 0 is at +y). Pixel (row v, column u) has its centre at
x = (u + 0.5 - W/2) * pixel_size, y = (H/2 - v - 0.5) * pixel_size.
"""

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

SUBPIXEL_BITS = 4  # fixed-point bits of polygon vertices for cv2.fillPoly
SHADING_STEP = 2  # the indentation and its shading are computed on a grid this much coarser


@dataclass(frozen=True)
class PadGrid:
    width: int
    height: int
    pixel_size: float

    def ToPixels(self, p_P: np.ndarray) -> np.ndarray:
        """(N, 3) points in P -> (N, 2) continuous (u, v) pixel coordinates."""
        u = p_P[:, 0] / self.pixel_size + self.width / 2 - 0.5
        v = -p_P[:, 1] / self.pixel_size + self.height / 2 - 0.5
        return np.stack([u, v], axis=1)


def _faces(surface):
    """(vertices in W (N, 3), pressure at each vertex (N,), vertex counts of the faces (F,),
    the faces' vertex indices one face after another (sum of counts,))."""
    if surface.is_triangle():
        mesh, fld = surface.tri_mesh_W(), surface.tri_e_MN()
        indices = np.array([[t.vertex(i) for i in range(3)] for t in mesh.triangles()],
                           dtype=np.intp).reshape(-1)
        counts = np.full(mesh.num_elements(), 3, dtype=np.intp)
    else:
        mesh, fld = surface.poly_mesh_W(), surface.poly_e_MN()
        data = np.asarray(mesh.face_data(), dtype=np.intp)  # [n, v0 .. vn-1, n, ...]
        heads, i = [], 0
        while i < len(data):
            heads.append(i)
            i += data[i] + 1
        heads = np.asarray(heads, dtype=np.intp)
        counts = data[heads]
        indices = np.delete(data, heads)
    count = mesh.num_vertices()
    vertices = np.array(list(map(mesh.vertex, range(count))))
    pressure = np.fromiter(map(fld.EvaluateAtVertex, range(count)), float, count)
    return vertices, pressure, counts, indices


def _planes(uv: np.ndarray, values: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """(F, 3) coefficients (a, b, c) with value = a u + b v + c through each face's 3 corners.

    A face seen edge-on (degenerate in the image) gets its mean corner value as a constant.
    """
    p = np.concatenate([uv[corners], values[corners][..., None]], axis=-1)  # (F, 3 corners, 3)
    n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    flat = np.abs(n[:, 2]) < 1e-9
    n_d = np.where(flat, 1.0, n[:, 2])
    a, b = -n[:, 0] / n_d, -n[:, 1] / n_d
    c = p[:, 0, 2] - a * p[:, 0, 0] - b * p[:, 0, 1]
    a, b = np.where(flat, 0.0, a), np.where(flat, 0.0, b)
    c = np.where(flat, p[:, :, 2].mean(axis=1), c)
    return np.stack([a, b, c], axis=1)


@dataclass
class ContactPolygons:
    """The pad's contact polygons projected onto the gel plane, lowest pressure first: their
    vertices' pixel coordinates in fixed point (SUBPIXEL_BITS), one polygon after another, the
    number of vertices of each, and per polygon the planes a u + b v + c of pressure (Pa) and
    indentation (m, depth below the gel) in full-resolution pixels."""

    vertices: np.ndarray  # (sum of counts, 2) int32
    counts: np.ndarray  # (F,)
    pressure_planes: np.ndarray  # (F, 3)
    depth_planes: np.ndarray  # (F, 3)


def ProjectContact(surfaces, X_WP, grid: PadGrid) -> ContactPolygons:
    """Projects the contact surfaces into the pad's pixel grid (see ContactPolygons)."""
    if not surfaces:
        return ContactPolygons(np.zeros((0, 2), np.int32), np.zeros(0, np.intp),
                               np.zeros((0, 3)), np.zeros((0, 3)))
    X_PW = X_WP.inverse()
    R, p = X_PW.rotation().matrix(), X_PW.translation()
    keys, vertices, counts, pressure_planes, depth_planes = [], [], [], [], []
    for surface in surfaces:
        vertices_W, vertex_pressure, face_counts, indices = _faces(surface)
        vertices_P = vertices_W @ R.T + p
        uv = grid.ToPixels(vertices_P)
        fixed = np.round(uv * (1 << SUBPIXEL_BITS)).astype(np.int32)
        starts = np.cumsum(face_counts) - face_counts
        corners = indices[np.stack([starts, starts + face_counts // 3,
                                    starts + (2 * face_counts) // 3], axis=1)]
        pressure_planes.append(_planes(uv, vertex_pressure, corners))
        depth_planes.append(_planes(uv, -vertices_P[:, 2], corners))
        keys.append(vertex_pressure[corners].mean(axis=1))
        vertices.append(fixed[indices])
        counts.append(face_counts)
    order = np.argsort(np.concatenate(keys), kind="stable")
    counts = np.concatenate(counts)
    # Each polygon's vertex rows, polygon after polygon in the sorted order.
    starts, sorted_counts = (np.cumsum(counts) - counts)[order], counts[order]
    rows = np.arange(sorted_counts.sum()) + np.repeat(
        starts - (np.cumsum(sorted_counts) - sorted_counts), sorted_counts)
    return ContactPolygons(np.concatenate(vertices)[rows], sorted_counts,
                           np.concatenate(pressure_planes)[order],
                           np.concatenate(depth_planes)[order])


def RasterizePlanes(polygons: ContactPolygons, planes: np.ndarray, grid: PadGrid,
                    step: int = 1) -> np.ndarray:
    """The field given by each polygon's plane, on the pad's grid coarsened `step` times
    (float32, ceil(height / step) x ceil(width / step); zero where nothing touches, clipped at
    zero). Where polygons overlap in projection, the later (higher-pressure) one wins."""
    shape = (-(-grid.height // step), -(-grid.width // step))
    field = np.zeros(shape, np.float32)
    if not len(polygons.counts):
        return field
    # Coarse pixel (i, j) is centred on the full-resolution point u = step j + (step - 1) / 2.
    shift = ((step - 1) << SUBPIXEL_BITS) // 2
    vertices = (polygons.vertices - shift) // step if step > 1 else polygons.vertices
    a, b, c = np.asarray(planes, dtype=np.float64).T
    coefficients = np.zeros((3, len(polygons.counts) + 1), np.float32)  # column 0: no contact
    coefficients[:, 1:] = [a * step, b * step, c + (a + b) * (step - 1) / 2]
    face_ids = np.zeros(shape, np.int32)
    faces = np.split(vertices, np.cumsum(polygons.counts)[:-1])
    for i, face in enumerate(faces, start=1):
        cv2.fillPoly(face_ids, [face], i, lineType=cv2.LINE_8, shift=SUBPIXEL_BITS)
    corners = vertices >> SUBPIXEL_BITS
    c0, r0 = np.maximum(corners.min(axis=0), 0)
    c1, r1 = np.minimum(corners.max(axis=0) + 2, [shape[1], shape[0]])
    if c0 >= c1 or r0 >= r1:
        return field
    ids = face_ids[r0:r1, c0:c1]
    ka, kb, kc = (np.take(row, ids) for row in coefficients)
    u = np.arange(c0, c1, dtype=np.float32)[None, :]
    v = np.arange(r0, r1, dtype=np.float32)[:, None]
    field[r0:r1, c0:c1] = ka * u + kb * v + kc
    np.maximum(field, 0.0, out=field)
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


class NoiseBank:
    """Seeded Gaussian pixel noise, cheap per frame: a few fields somewhat larger than the image
    are drawn once, and each frame takes a window of one at an offset drawn by a per-frame
    generator (the same seed and frame index always give the same noise)."""

    FIELDS = 4
    MARGIN = 64

    def __init__(self, shape, seed: int):
        h, w, c = shape
        rng = np.random.default_rng([seed, 0x401])
        self._shape = (h, w)
        self._fields = rng.standard_normal((self.FIELDS, h + self.MARGIN, w + self.MARGIN, c),
                                           dtype=np.float32)

    def Sample(self, rng: np.random.Generator) -> np.ndarray:
        k, dy, dx = rng.integers(0, [self.FIELDS, self.MARGIN, self.MARGIN])
        h, w = self._shape
        return self._fields[k, dy:dy + h, dx:dx + w]


class GelShader:
    """Shades one sensor's frames: the background, shaded by the pressed gel's normals, plus noise.

    Holds the sensor's background (float32, + 0.5 for the truncating uint8 conversion) and two
    full-size work arrays, so that a frame allocates no full-size arrays and makes few passes over
    them (the cost of a frame on a busy machine is mostly memory traffic).
    """

    def __init__(self, background: np.ndarray, pixel_size: float, optics: GelOptics):
        """`background`: the image of the unpressed gel, uint8 (H, W, 3)."""
        self._background_half = background.astype(np.float32) + 0.5
        self._image = np.empty_like(self._background_half)
        self._shading = np.empty_like(self._background_half)
        self._pixel_size = pixel_size
        self._optics = optics
        lights = optics.LightDirections()
        to_rgb = optics.shading_gain * np.asarray(optics.light_colors)
        self._M_T = np.ascontiguousarray((lights.T @ to_rgb).astype(np.float32).T)
        self._flat = (lights[:, 2] @ to_rgb).astype(np.float32)  # the unpressed gel's shading

    def Shade(self, indentation: np.ndarray, noise: np.ndarray | None = None,
              out: np.ndarray | None = None) -> np.ndarray:
        """The uint8 image (written into `out` when given) for `indentation` (m), on the pad's
        grid or on a grid coarsened by a whole factor (the gel spreads an indentation over several
        pixels, so the shading is smooth and is interpolated back to full resolution)."""
        image = self._image
        if np.any(indentation > 0):
            optics, pixel_size = self._optics, self._pixel_size
            step = image.shape[1] / indentation.shape[1]
            sigma = optics.spread_sigma / (pixel_size * step)
            height = -(cv2.GaussianBlur(indentation, (0, 0), sigma) if sigma > 0 else indentation)
            d_rows, d_cols = np.gradient(height, pixel_size * step)
            nz = 1.0 / np.sqrt(d_rows * d_rows + d_cols * d_cols + 1.0)
            # Unit normal (-dh/dx, -dh/dy, 1) * nz, with dh/dy = -d_rows (rows run along -y).
            normals = cv2.merge([-d_cols * nz, d_rows * nz, nz])
            delta = cv2.transform(normals, self._M_T) - self._flat
            if delta.shape[:2] != image.shape[:2]:
                delta = cv2.resize(delta, (image.shape[1], image.shape[0]), dst=self._shading,
                                   interpolation=cv2.INTER_LINEAR)
            np.add(self._background_half, delta, out=image)
            if noise is not None:
                image += noise
        elif noise is not None:
            np.add(self._background_half, noise, out=image)
        else:
            np.copyto(image, self._background_half)
        if out is None:
            out = np.empty(image.shape, np.uint8)
        return np.clip(image, 0, 255, out=out, casting="unsafe")
