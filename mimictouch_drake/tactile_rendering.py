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


def SurfaceFaces(surface) -> tuple:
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


def _planes(uv: np.ndarray, values: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """(K, F, 3) coefficients (a, b, c) with value = a u + b v + c through each face's 3 corners,
    for each of the K fields in `values` (K, N).

    A face seen edge-on (degenerate in the image) gets its mean corner value as a constant.
    """
    u, v, w = uv[corners, 0], uv[corners, 1], values[:, corners]  # (F, 3), (F, 3), (K, F, 3)
    du1, du2 = u[:, 1] - u[:, 0], u[:, 2] - u[:, 0]
    dv1, dv2 = v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]
    dw1, dw2 = w[..., 1] - w[..., 0], w[..., 2] - w[..., 0]
    det = du1 * dv2 - du2 * dv1
    flat = np.abs(det) < 1e-9
    inverse = np.where(flat, 0.0, 1.0 / np.where(flat, 1.0, det))
    a = (dw1 * dv2 - dw2 * dv1) * inverse
    b = (du1 * dw2 - du2 * dw1) * inverse
    c = np.where(flat, w.mean(axis=-1), w[..., 0] - a * u[:, 0] - b * v[:, 0])
    return np.stack([a, b, c], axis=-1)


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


def ProjectContact(surfaces_faces, X_WP, grid: PadGrid) -> ContactPolygons:
    """Projects contact surfaces, given by their SurfaceFaces, into the pad's pixel grid (see
    ContactPolygons)."""
    if not surfaces_faces:
        return ContactPolygons(np.zeros((0, 2), np.int32), np.zeros(0, np.intp),
                               np.zeros((0, 3)), np.zeros((0, 3)))
    X_PW = X_WP.inverse()
    R, p = X_PW.rotation().matrix(), X_PW.translation()
    keys, vertices, counts, pressure_planes, depth_planes = [], [], [], [], []
    for vertices_W, vertex_pressure, face_counts, indices in surfaces_faces:
        vertices_P = vertices_W @ R.T + p
        uv = grid.ToPixels(vertices_P)
        fixed = np.round(uv * (1 << SUBPIXEL_BITS)).astype(np.int32)
        starts = np.cumsum(face_counts) - face_counts
        corners = indices[np.stack([starts, starts + face_counts // 3,
                                    starts + (2 * face_counts) // 3], axis=1)]
        pressure, depth = _planes(uv, np.stack([vertex_pressure, -vertices_P[:, 2]]), corners)
        pressure_planes.append(pressure)
        depth_planes.append(depth)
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
    ends = np.cumsum(polygons.counts).tolist()
    for i, (start, end) in enumerate(zip([0] + ends[:-1], ends), start=1):
        cv2.fillPoly(face_ids, [vertices[start:end]], i, lineType=cv2.LINE_8, shift=SUBPIXEL_BITS)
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

    def __init__(self, shape, seed: int, std: float = 1.0):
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

    The shading is computed on the indentation's (coarser) grid and brought to full resolution
    only over the rows it changes; the noise is added to the background in bytes. A frame
    allocates no full-size float arrays and reads little memory (in a running simulation the
    cost of a frame is mostly memory traffic and cold caches).
    """

    def __init__(self, background: np.ndarray, pixel_size: float, optics: GelOptics):
        """`background`: the image of the unpressed gel, uint8 (H, W, 3)."""
        self._background = background
        self._shading = np.empty(background.shape, np.float32)
        self._pixel_size = pixel_size
        self._optics = optics
        lights = optics.LightDirections()
        to_rgb = optics.shading_gain * np.asarray(optics.light_colors)
        M_T = (lights.T @ to_rgb).astype(np.float32).T  # RGB change per unit normal component
        # One cv2.transform turns (d_cols nz, d_rows nz, nz) of the indentation (see _Delta) into
        # the change of intensity: rows run along -y, so the normal's y component is -d_rows nz;
        # the last column subtracts the unpressed gel's shading, the change for the normal
        # (0, 0, 1), so that the change is exactly zero where the gel is flat.
        self._to_delta = np.ascontiguousarray(
            np.column_stack([M_T[:, 0], -M_T[:, 1], M_T[:, 2], -M_T[:, 2]]))

    def _Delta(self, indentation: np.ndarray) -> np.ndarray:
        """The change of intensity (float32, the indentation's grid x 3) the pressed gel makes."""
        spacing = self._pixel_size * self._background.shape[1] / indentation.shape[1]
        sigma = self._optics.spread_sigma / spacing
        spread = cv2.GaussianBlur(indentation, (0, 0), sigma) if sigma > 0 else indentation
        # The gel's surface is at height -spread; its unit normal is
        # (-dh/dx, -dh/dy, 1) nz = (d_cols, -d_rows, 1) nz of the spread indentation.
        d_rows, d_cols = np.gradient(spread, spacing)
        nz = 1.0 / np.sqrt(d_rows * d_rows + d_cols * d_cols + 1.0)
        return cv2.transform(cv2.merge([d_cols * nz, d_rows * nz, nz]), self._to_delta)

    def Shade(self, indentation: np.ndarray, noise: tuple | None = None,
              out: np.ndarray | None = None) -> np.ndarray:
        """The uint8 image (written into `out` when given) for `indentation` (m), on the pad's
        grid or on a grid coarsened by a whole factor (the gel spreads an indentation over several
        pixels, so the shading is smooth and is interpolated back to full resolution); `noise` is
        a NoiseBank sample. Pixels are rounded to the nearest level and clipped to 0-255."""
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
        delta = self._Delta(indentation)
        step = height // delta.shape[0]
        changed = np.flatnonzero(delta.any(axis=(1, 2)))
        if not len(changed):
            return out
        r0, r1 = 0, height
        if step * delta.shape[0] == height and step * delta.shape[1] == width:
            # Coarse rows a..b-1 (one zero row of margin each side) resize exactly to
            # full-resolution rows step*a..step*b-1, as the whole image would.
            a, b = max(changed[0] - 1, 0), min(changed[-1] + 2, delta.shape[0])
            r0, r1 = step * a, step * b
            delta = delta[a:b]
        shading = self._shading[r0:r1]
        cv2.resize(delta, (width, r1 - r0), dst=shading, interpolation=cv2.INTER_LINEAR)
        cv2.add(shading, out[r0:r1], dst=out[r0:r1], dtype=cv2.CV_8U)
        return out
