"""The tactile renderer's compiled kernels against the numpy and OpenCV operations they fuse."""

import cv2
import numpy as np
import pytest

from mimictouch_drake.sensors.tactile.kernels import (AddUpsampled, FillPlanes, ProjectFaces,
                                                      ShadingDelta)


def _smooth_bump(rows, cols, seed=0):
    rng = np.random.default_rng(seed)
    field = np.zeros((rows, cols), np.float32)
    field[rows // 4: 3 * rows // 4, cols // 3: 2 * cols // 3] = rng.uniform(0, 1e-4)
    return cv2.GaussianBlur(field, (0, 0), 3.0)


def test_shading_delta_is_the_shaded_normal_of_the_slopes_and_finds_the_changed_rows():
    spread = _smooth_bump(40, 50)
    spacing = 0.13e-3
    to_delta = np.random.default_rng(1).normal(0, 50, (3, 4)).astype(np.float32)
    to_delta[:, 3] = -to_delta[:, 2]  # flat gel: no change
    delta = np.empty((3, 40, 50), np.float32)
    first, last = ShadingDelta(spread, spacing, to_delta, delta)

    d_rows, d_cols = np.gradient(spread, spacing)
    nz = 1.0 / np.sqrt(d_rows * d_rows + d_cols * d_cols + 1.0)
    basis = np.stack([d_cols * nz, d_rows * nz, nz, np.ones_like(nz)])
    expected = np.einsum("ck,kij->cij", to_delta, basis)
    np.testing.assert_allclose(delta, expected, rtol=1e-4, atol=1e-3)
    changed = np.flatnonzero(np.abs(expected).max(axis=(0, 2)) > 0)
    assert (first, last) == (changed[0], changed[-1] + 1)

    flat = np.zeros((10, 12), np.float32)
    assert ShadingDelta(flat, spacing, to_delta, np.empty((3, 10, 12), np.float32)) == (0, 0)


@pytest.mark.parametrize("shape,size", [((30, 40), (60, 80)), ((31, 41), (61, 81))])
def test_add_upsampled_is_opencv_bilinear_resize_then_saturating_add(shape, size):
    rng = np.random.default_rng(2)
    delta = rng.normal(0, 40, (3,) + shape).astype(np.float32)
    image = rng.integers(0, 256, size + (3,), dtype=np.uint8)
    out = image.copy()
    AddUpsampled(delta, shape[0] / size[0], shape[1] / size[1], 0, size[0], out)

    resized = cv2.resize(np.ascontiguousarray(delta.transpose(1, 2, 0)), size[::-1],
                         interpolation=cv2.INTER_LINEAR)
    expected = cv2.add(resized, image, dtype=cv2.CV_8U)
    difference = np.abs(out.astype(int) - expected.astype(int))
    assert difference.max() <= 1 and (difference > 0).mean() < 1e-3  # float rounding only
    assert out.min() == 0 and out.max() == 255  # saturates both ways

    rows_only = image.copy()
    AddUpsampled(delta, shape[0] / size[0], shape[1] / size[1], 10, 20, rows_only)
    np.testing.assert_array_equal(rows_only[:10], image[:10])
    np.testing.assert_array_equal(rows_only[20:], image[20:])
    np.testing.assert_array_equal(rows_only[10:20], out[10:20])


def test_fill_planes_fills_the_pixel_centres_inside_each_polygon_with_its_plane():
    field = np.zeros((8, 10), np.float32)
    # A square over the centres of columns 2-4, rows 1-3 (u - 1 there), then a triangle over
    # part of it (a constant 5), which wins where they overlap.
    square = [[1.6, 0.6], [4.4, 0.6], [4.4, 3.4], [1.6, 3.4]]
    triangle = [[3.5, 0.5], [6.5, 0.5], [3.5, 3.5]]
    planes = np.array([[1, 0, -1], [0, 0, 5]], np.float32)
    FillPlanes(np.array(square + triangle), np.array([4, 3]), planes, field)
    expected = np.zeros((8, 10), np.float32)
    expected[1:4, 2:5] = [1, 2, 3]
    for v in range(1, 4):  # the triangle's centres: 3.5 <= u <= 6.5 - (v - 0.5)
        expected[v, 4:int(np.floor(7 - v)) + 1] = 5
    np.testing.assert_array_equal(field, expected)

    # A plane negative over the polygon is clipped at zero; a polygon off the grid draws nothing.
    FillPlanes(np.array(square + [[20, 20], [30, 20], [20, 30]]), np.array([4, 3]),
               np.array([[0, 0, -1], [0, 0, 9]], np.float32), field)
    assert field[1:4, 2:5].max() == 0 and field.max() == 5


def test_adjacent_polygons_leave_no_gaps_along_their_shared_edge():
    rng = np.random.default_rng(3)
    field = np.zeros((40, 40), np.float32)
    # A fan of triangles around a centre: together they cover the disc-like polygon exactly.
    angles = np.sort(rng.uniform(0, 2 * np.pi, 9))
    rim = np.stack([20 + 15 * np.cos(angles), 20 + 15 * np.sin(angles)], axis=1)
    centre = [20.3, 19.7]
    triangles = [[centre, rim[k], rim[(k + 1) % 9]] for k in range(9)]
    FillPlanes(np.array(triangles, float).reshape(-1, 2), np.full(9, 3),
               np.tile(np.array([[0, 0, 1]], np.float32), (9, 1)), field)
    whole = np.zeros_like(field)
    FillPlanes(rim, np.array([9]), np.array([[0, 0, 1]], np.float32), whole)
    np.testing.assert_array_equal(field, whole)


def test_project_faces_sorts_by_pressure_and_fits_planes_through_the_corners():
    # Two triangles in the pad's plane at depth 1 mm, the second pressed harder.
    vertices = np.array([[0, 0, -1e-3], [1e-3, 0, -1e-3], [0, 1e-3, -1e-3],
                         [2e-3, 0, -1e-3], [3e-3, 0, -1e-3], [2e-3, 1e-3, -1e-3]])
    pressure = np.array([3.0, 3.0, 3.0, 1.0, 2.0, 3.0])
    counts = np.array([3, 3])
    indices = np.arange(6)
    width, height, pixel = 100, 80, 1e-4
    uv, sorted_counts, pressure_planes, depth_planes = ProjectFaces(
        vertices, pressure, counts, indices, np.eye(3), np.zeros(3), pixel, width, height)
    assert list(sorted_counts) == [3, 3]
    u0, v0 = width / 2 - 0.5, height / 2 - 0.5
    # The lower-pressure face (the second) comes first; y runs against v.
    np.testing.assert_allclose(uv[:3], [[20 + u0, v0], [30 + u0, v0], [20 + u0, v0 - 10]])
    np.testing.assert_allclose(depth_planes, [[0, 0, 1e-3], [0, 0, 1e-3]], atol=1e-15)
    # The first face's pressure rises by 1 Pa per 10 pixels along u and by 2 Pa per 10 pixels
    # along y, which is against v.
    a, b, c = pressure_planes[0]
    assert a == pytest.approx(0.1) and b == pytest.approx(-0.2)
    assert a * (20 + u0) + b * v0 + c == pytest.approx(1.0)
    np.testing.assert_allclose(pressure_planes[1], [0, 0, 3.0], atol=1e-12)
