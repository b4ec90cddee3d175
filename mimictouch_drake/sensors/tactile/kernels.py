"""The tactile renderer's per-pixel loops, compiled with numba (see rendering.py).

Each kernel does in one pass what a chain of numpy and OpenCV calls did with temporaries: inside
a running simulation a frame's cost was mostly Python overhead and memory traffic with cold
caches. The shading kernels compute in float32 in the order of the numpy/OpenCV calls they
replace (np.gradient, cv2.transform, cv2.resize, cv2.add), so their pixels are those calls'
pixels but for a rare rounding. Compiled code is cached next to this file (numba's
`cache=True`): a process compiles a kernel only the first time it is ever used (about 8 s for
all of them).
"""

import numpy as np
from numba import njit


@njit(cache=True)
def FillPlanes(vertices: np.ndarray, counts: np.ndarray, planes: np.ndarray,
               field: np.ndarray) -> None:
    """Draws convex polygons into `field` (float32, rows x cols), each pixel whose centre is
    inside a polygon getting max(a u + b v + c, 0) of that polygon's plane (u column, v row);
    later polygons overwrite earlier ones. `vertices` (sum of counts, 2) are the polygons' (u, v)
    corners one polygon after another, `planes` (polygons, 3) float32 (a, b, c)."""
    rows, cols = field.shape
    start = 0
    for f in range(len(counts)):
        count = counts[f]
        corners = vertices[start:start + count]
        start += count
        a, b, c = planes[f, 0], planes[f, 1], planes[f, 2]
        top = max(int(np.ceil(corners[:, 1].min())), 0)
        bottom = min(int(np.floor(corners[:, 1].max())), rows - 1)
        for i in range(top, bottom + 1):
            # Where the row's centre line y = i crosses the edges: a convex polygon spans
            # the interval between the leftmost and the rightmost crossing.
            left, right = np.inf, -np.inf
            for k in range(count):
                u0, v0 = corners[k, 0], corners[k, 1]
                u1, v1 = corners[(k + 1) % count, 0], corners[(k + 1) % count, 1]
                if v0 > v1:  # each edge in one direction, so that the two polygons sharing it
                    u0, v0, u1, v1 = u1, v1, u0, v0  # find the same crossing: no gaps
                if v0 <= i <= v1 and v0 != v1:
                    u = u0 + (i - v0) * (u1 - u0) / (v1 - v0)
                    left, right = min(left, u), max(right, u)
            if left > right:  # the row only touches a horizontal edge
                continue
            j0, j1 = max(int(np.ceil(left)), 0), min(int(np.floor(right)), cols - 1)
            v = np.float32(i)
            for j in range(j0, j1 + 1):
                value = a * np.float32(j) + b * v + c
                field[i, j] = value if value > 0 else np.float32(0)


@njit(cache=True)
def ShadingDelta(spread: np.ndarray, spacing: float, to_delta: np.ndarray,
                 delta: np.ndarray) -> tuple[int, int]:
    """The intensity change (3 x rows x cols, float32) of the gel pressed to depth `spread`.

    The gel's surface is at height -spread; its unit normal is (d_cols, -d_rows, 1) nz with
    d_rows, d_cols the slopes of `spread` (central differences, one-sided at the borders, as
    np.gradient) and nz = 1 / sqrt(1 + d_rows^2 + d_cols^2); `to_delta` (3 x 4) maps
    (d_cols nz, d_rows nz, nz, 1) to the change of each colour. Returns the first and one past
    the last row with a nonzero change ((0, 0) when there is none).
    """
    rows, cols = spread.shape
    d_rows = np.empty(cols, np.float32)
    d_cols = np.empty(cols, np.float32)
    nz = np.empty(cols, np.float32)
    first, last = rows, 0
    for i in range(rows):
        i0, i1 = max(i - 1, 0), min(i + 1, rows - 1)
        if i1 > i0:
            row_step = np.float32((i1 - i0) * spacing)
            for j in range(cols):
                d_rows[j] = (spread[i1, j] - spread[i0, j]) / row_step
        else:  # a grid one pixel high has no slope along it
            d_rows[:] = 0
        _Slopes(spread[i], spacing, d_cols)
        for j in range(cols):
            nz[j] = np.float32(1) / np.sqrt(d_rows[j] * d_rows[j] + d_cols[j] * d_cols[j]
                                            + np.float32(1))
        changed = False
        for c in range(3):
            m0, m1, m2, m3 = to_delta[c, 0], to_delta[c, 1], to_delta[c, 2], to_delta[c, 3]
            row = delta[c, i]
            for j in range(cols):
                row[j] = m0 * (d_cols[j] * nz[j]) + m1 * (d_rows[j] * nz[j]) + m2 * nz[j] + m3
            for j in range(cols):
                changed |= row[j] != 0
        if changed:
            first, last = min(first, i), i + 1
    return (first, last) if last else (0, 0)


@njit(cache=True)
def _Slopes(f, spacing, out):
    """np.gradient of the row `f` at `spacing` (float32)."""
    n = len(f)
    if n < 2:
        out[:] = 0
        return
    two = np.float32(2 * spacing)
    for j in range(1, n - 1):
        out[j] = (f[j + 1] - f[j - 1]) / two
    one = np.float32(spacing)
    out[0] = (f[1] - f[0]) / one
    out[n - 1] = (f[n - 1] - f[n - 2]) / one


@njit(cache=True)
def AddUpsampled(delta: np.ndarray, scale_y: float, scale_x: float, r0: int, r1: int,
                 out: np.ndarray) -> None:
    """Adds `delta` (3 x a coarser grid) bilinearly interpolated to the image's resolution
    (pixel centres aligned, edges clamped, as cv2.resize INTER_LINEAR: source coordinate
    (r + 0.5) scale_y - 0.5 for image row r, with scale_y = delta rows / image rows; the same
    for columns; rows first, then columns) to the uint8 image `out` (rows x width x 3) over
    image rows r0..r1-1, rounding half to even and saturating."""
    rows, cols = delta.shape[1], delta.shape[2]
    width = out.shape[1]
    x0s = np.empty(width, np.int64)
    x1s = np.empty(width, np.int64)
    fxs = np.empty(width, np.float32)
    for u in range(width):
        x0s[u], x1s[u], fxs[u] = _Source(u, scale_x, cols)
    # Coarse rows interpolated along the row to full width (u, colour interleaved as in
    # `out`), two at a time: each serves the image rows between it and its neighbour.
    lines = np.empty((2, width * 3), np.float32)
    held = np.array([-1, -1])
    for r in range(r0, r1):
        y0, y1, fy = _Source(r, scale_y, rows)
        top = _Line(delta, y0, x0s, x1s, fxs, lines, held)
        bottom = _Line(delta, y1, x0s, x1s, fxs, lines, held)
        gy = np.float32(1) - fy
        row = out[r].reshape(-1)
        for k in range(width * 3):
            value = np.rint(lines[top, k] * gy + lines[bottom, k] * fy + np.float32(row[k]))
            row[k] = np.uint8(min(max(value, np.float32(0)), np.float32(255)))


@njit(cache=True)
def _Line(delta, y, x0s, x1s, fxs, lines, held):
    """The slot of `lines` that holds coarse row `y` interpolated to full width, computing it
    into the slot not holding the other row in use when it is not there yet."""
    for slot in range(2):
        if held[slot] == y:
            return slot
    slot = 0 if held[0] < held[1] else 1  # rows are asked for in increasing order
    held[slot] = y
    line = lines[slot]
    for u in range(len(x0s)):
        x0, x1, fx = x0s[u], x1s[u], fxs[u]
        gx = np.float32(1) - fx
        for c in range(3):
            line[3 * u + c] = delta[c, y, x0] * gx + delta[c, y, x1] * fx
    return slot


@njit(cache=True)
def _Source(i, scale, size):
    """(first source index, second, weight of the second) of destination index `i`."""
    s = np.float32((i + 0.5) * scale - 0.5)
    i0 = int(np.floor(s))
    f = s - np.float32(i0)
    if i0 < 0:
        i0, f = 0, np.float32(0)
    if i0 >= size - 1:
        i0, f = size - 1, np.float32(0)
    return i0, min(i0 + 1, size - 1), f


@njit(cache=True)
def ProjectFaces(vertices_W: np.ndarray, pressure: np.ndarray, counts: np.ndarray,
                 indices: np.ndarray, R_PW: np.ndarray, p_PW: np.ndarray, pixel_size: float,
                 width: int, height: int
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Contact faces projected onto the pad's pixel grid, lowest pressure first.

    `vertices_W` (N, 3) and `pressure` (N,) of the vertices, `counts` (F,) of the faces and
    `indices` (their vertex indices one face after another); X_PW = (R_PW, p_PW). Returns (the
    faces' vertices in pixel coordinates (u, v), (sum of counts, 2), their counts, and
    per face the planes a u + b v + c of pressure and of indentation (the depth below the gel,
    -z in P), each (F, 3)). A plane runs through three of the face's corners spread around it;
    a face seen edge-on gets its mean corner value as a constant.
    """
    n, faces = len(vertices_W), len(counts)
    uv = np.empty((n, 2))
    depth = np.empty(n)
    for i in range(n):
        x, y, z = vertices_W[i, 0], vertices_W[i, 1], vertices_W[i, 2]
        px = R_PW[0, 0] * x + R_PW[0, 1] * y + R_PW[0, 2] * z + p_PW[0]
        py = R_PW[1, 0] * x + R_PW[1, 1] * y + R_PW[1, 2] * z + p_PW[1]
        pz = R_PW[2, 0] * x + R_PW[2, 1] * y + R_PW[2, 2] * z + p_PW[2]
        uv[i, 0] = px / pixel_size + width / 2 - 0.5
        uv[i, 1] = -py / pixel_size + height / 2 - 0.5
        depth[i] = -pz
    starts = np.empty(faces, np.int64)
    planes = np.empty((2, faces, 3))
    keys = np.empty(faces)
    start = 0
    for f in range(faces):
        count = counts[f]
        starts[f] = start
        i0, i1 = indices[start], indices[start + count // 3]
        i2 = indices[start + (2 * count) // 3]
        start += count
        du1, du2 = uv[i1, 0] - uv[i0, 0], uv[i2, 0] - uv[i0, 0]
        dv1, dv2 = uv[i1, 1] - uv[i0, 1], uv[i2, 1] - uv[i0, 1]
        det = du1 * dv2 - du2 * dv1
        keys[f] = (pressure[i0] + pressure[i1] + pressure[i2]) / 3
        for k in range(2):
            values = pressure if k == 0 else depth
            w0, w1, w2 = values[i0], values[i1], values[i2]
            if abs(det) < 1e-9:
                planes[k, f, 0] = planes[k, f, 1] = 0.0
                planes[k, f, 2] = (w0 + w1 + w2) / 3
            else:
                dw1, dw2 = w1 - w0, w2 - w0
                inverse = 1.0 / det
                a = (dw1 * dv2 - dw2 * dv1) * inverse
                b = (du1 * dw2 - du2 * dw1) * inverse
                planes[k, f, 0], planes[k, f, 1] = a, b
                planes[k, f, 2] = w0 - a * uv[i0, 0] - b * uv[i0, 1]
    order = np.argsort(keys, kind="mergesort")
    sorted_vertices = np.empty((start, 2))
    row = 0
    for f in order:
        for k in range(counts[f]):
            sorted_vertices[row] = uv[indices[starts[f] + k]]
            row += 1
    return sorted_vertices, counts[order], planes[0][order], planes[1][order]
