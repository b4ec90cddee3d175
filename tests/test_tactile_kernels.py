"""The tactile renderer's compiled kernels against the numpy and OpenCV operations they fuse."""

import cv2
import numpy as np
import pytest

from mimictouch_drake.tactile_kernels import AddUpsampled, PlaneField, ProjectFaces, ShadingDelta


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


def test_plane_field_evaluates_each_pixels_plane_clipped_at_zero():
    ids = np.array([[0, 1, 3], [2, 1, 3]], np.int32)
    # (a, b, c) of a u + b v + c per id: 0 no face; 1: u - 2; 2: 1 - v (negative here); 3: 2 v
    coefficients = np.array([[0, 1, 0, 0], [0, 0, -1, 2], [0, -2, 1, 0]], np.float32)
    field = np.full((4, 6), 7.0, np.float32)
    PlaneField(ids, coefficients, 1, 2, field)  # the block's pixel (0, 0) is (row 1, column 2)
    np.testing.assert_array_equal(field[1:3, 2:5], [[0, 1, 2], [0, 1, 4]])
    assert (field[0] == 7).all() and (field[3] == 7).all() and (field[:, :2] == 7).all()


def test_project_faces_sorts_by_pressure_and_fits_planes_through_the_corners():
    # Two triangles in the pad's plane at depth 1 mm, the second pressed harder.
    vertices = np.array([[0, 0, -1e-3], [1e-3, 0, -1e-3], [0, 1e-3, -1e-3],
                         [2e-3, 0, -1e-3], [3e-3, 0, -1e-3], [2e-3, 1e-3, -1e-3]])
    pressure = np.array([3.0, 3.0, 3.0, 1.0, 2.0, 3.0])
    counts = np.array([3, 3])
    indices = np.arange(6)
    width, height, pixel = 100, 80, 1e-4
    fixed, sorted_counts, pressure_planes, depth_planes = ProjectFaces(
        vertices, pressure, counts, indices, np.eye(3), np.zeros(3), pixel, width, height, 4)
    assert list(sorted_counts) == [3, 3]
    u0, v0 = width / 2 - 0.5, height / 2 - 0.5
    # The lower-pressure face (the second) comes first; its vertices in 1/16 pixels.
    np.testing.assert_array_equal(fixed[0], np.round(np.array([20 + u0, v0]) * 16))
    np.testing.assert_allclose(depth_planes, [[0, 0, 1e-3], [0, 0, 1e-3]], atol=1e-15)
    # The first face's pressure rises by 1 Pa per 10 pixels along u and by 2 Pa per 10 pixels
    # along y, which is against v.
    a, b, c = pressure_planes[0]
    assert a == pytest.approx(0.1) and b == pytest.approx(-0.2)
    assert a * (20 + u0) + b * v0 + c == pytest.approx(1.0)
    np.testing.assert_allclose(pressure_planes[1], [0, 0, 3.0], atol=1e-12)
