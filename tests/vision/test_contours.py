"""The compiled outlines of vision.contours against OpenCV's, side by side, on seeded random masks.

The feature detector's corners depend on every point of the outline, hull and polygon (they pick the sides
the edge profiles are sampled along), so the comparisons are exact: same points, same order.
"""

import cv2
import numpy as np
import pytest

from eyehand.vision.features import contours

TRIALS = 1500


def random_mask(rng: np.random.Generator) -> np.ndarray:
    """Up to five ellipses, polygons or sprinkles of pixels, some cut by the border, with holes punched in a
    third of the masks: blobs nested in holes, one-pixel bridges and spurs, lone pixels."""
    h, w = int(rng.integers(1, 90)), int(rng.integers(1, 90))
    mask = np.zeros((h, w), np.uint8)
    for _ in range(int(rng.integers(1, 6))):
        centre = (int(rng.integers(-10, w + 10)), int(rng.integers(-10, h + 10)))
        kind = rng.integers(3)
        if kind == 0:
            axes = (int(rng.integers(1, 40)), int(rng.integers(1, 40)))
            cv2.ellipse(mask, centre, axes, float(rng.uniform(0, 180)), 0, 360, 255, -1)
        elif kind == 1:
            corners = np.array(centre) + rng.integers(-40, 40, (int(rng.integers(3, 7)), 2))
            cv2.fillPoly(mask, [corners.astype(np.int32)], 255)
        else:
            mask[rng.random((h, w)) < 0.02] = 255
    if rng.random() < 0.3:
        mask[rng.random((h, w)) < 0.05] = 0
    return mask


def opencv_largest(mask: np.ndarray):
    found, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not found:
        return None, None
    areas = [cv2.contourArea(c) for c in found]
    return found[areas.index(max(areas))].reshape(-1, 2), max(areas)


def test_the_largest_outer_border_is_opencvs_point_for_point():
    rng = np.random.default_rng(11)
    compared = 0
    for _ in range(TRIALS):
        mask = random_mask(rng)
        expected, area = opencv_largest(mask)
        points, twice_area = contours.largest_outer_border(contours.padded_mask(mask))
        if expected is None:
            assert len(points) == 0 and twice_area == -1
            continue
        np.testing.assert_array_equal(points, expected)
        assert twice_area / 2 == area
        compared += 1
    assert compared > 0.9 * TRIALS  # (nearly every random mask has a blob: the comparison is not vacuous)


def test_ties_holes_and_nested_blobs_follow_opencv():
    # Three squares of equal area: OpenCV lists them in reverse order of discovery and the first largest wins.
    mask = np.zeros((30, 40), np.uint8)
    mask[2:8, 3:9] = mask[2:8, 20:26] = mask[15:21, 5:11] = 255
    np.testing.assert_array_equal(contours.largest_outer_border(contours.padded_mask(mask))[0],
                                  opencv_largest(mask)[0])
    # A ring around a solid square: the ring's outer border, not its hole's nor the square's.
    mask = np.zeros((40, 40), np.uint8)
    cv2.rectangle(mask, (2, 2), (37, 37), 255, 2)
    mask[10:30, 10:30] = 255
    points, twice_area = contours.largest_outer_border(contours.padded_mask(mask))
    expected, area = opencv_largest(mask)
    np.testing.assert_array_equal(points, expected)
    assert twice_area == 2 * area and points[:, 0].min() < 10


def test_every_outer_border_is_opencvs_in_its_order():
    # RETR_EXTERNAL: every blob's outer border but those of blobs inside another's hole, in OpenCV's order.
    rng = np.random.default_rng(14)
    for _ in range(TRIALS):
        mask = random_mask(rng)
        expected, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        points, starts, twice_areas = contours.outer_borders(contours.padded_mask(mask))
        assert len(twice_areas) == len(expected)
        for k, border in enumerate(expected):
            np.testing.assert_array_equal(points[starts[k]:starts[k + 1]], border.reshape(-1, 2))
            assert twice_areas[k] / 2 == cv2.contourArea(border)


def test_chain_fill_and_point_test_are_opencvs():
    # CHAIN_APPROX_SIMPLE's vertices, drawContours(FILLED) and pointPolygonTest(..., False) >= 0 on each
    # border's hull, at random points (a third of them on the pixel grid, where they can fall on an edge).
    rng = np.random.default_rng(15)
    for _ in range(TRIALS // 3):
        mask = random_mask(rng)
        full, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        simple, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        for border, vertices in zip(full, simple, strict=True):
            border = border.reshape(-1, 2)
            np.testing.assert_array_equal(border[contours.simple_chain(border)], vertices.reshape(-1, 2))
            x, y, w, h = cv2.boundingRect(border)
            assert contours.bounding_box(border) == (x, y, w, h)
            painted = np.zeros((h, w), np.uint8)
            cv2.drawContours(painted, [vertices], -1, 1, cv2.FILLED, offset=(-x, -y))
            filled, box = contours.filled_blob(border)
            assert box == (x, y, w, h)
            np.testing.assert_array_equal(filled, painted)
            hull = cv2.convexHull(vertices)
            for _ in range(5):
                u, v = rng.uniform(x - 2, x + w + 1), rng.uniform(y - 2, y + h + 1)
                if rng.random() < 0.3:
                    u, v = float(round(u)), float(round(v))
                assert contours.inside_or_on(np.ascontiguousarray(hull.reshape(-1, 2)), u, v) == (
                    cv2.pointPolygonTest(hull, (u, v), False) >= 0)


def test_a_long_border_grows_the_buffers():
    # A comb: its border is far longer than the 4 (rows + columns) points the follower starts with.
    mask = np.zeros((60, 200), np.uint8)
    mask[:, ::2] = 255
    mask[0] = 255
    points, _ = contours.largest_outer_border(contours.padded_mask(mask))
    assert len(points) > 4 * (62 + 208)
    np.testing.assert_array_equal(points, opencv_largest(mask)[0])


def test_the_hull_is_opencvs_and_in_its_order():
    rng = np.random.default_rng(12)
    same, repeated_differ = 0, 0
    for _ in range(TRIALS):
        points, _ = contours.largest_outer_border(contours.padded_mask(random_mask(rng)))
        if len(points) == 0:
            continue
        expected = cv2.convexHull(points, returnPoints=False)[:, 0]
        got = contours.convex_hull_indices(points)
        # The vertices are always OpenCV's ...
        assert sorted(map(tuple, points[got].tolist())) == sorted(map(tuple, points[expected].tolist()))
        if np.array_equal(got, expected):
            same += 1
        else:
            # ... and so are their indices and order, but where the border goes through a pixel twice.
            assert len(np.unique(points, axis=0)) < len(points)
            repeated_differ += 1
    # Measured: 2 % of these masks (one-pixel bridges and spurs are common in them; the parts' silhouettes in
    # the rendered images had none, tests/vision/test_features.py).
    assert repeated_differ < 0.05 * (same + repeated_differ)


def test_perimeter_and_polygon_are_opencvs():
    rng = np.random.default_rng(13)
    for _ in range(TRIALS // 3):
        points, _ = contours.largest_outer_border(contours.padded_mask(random_mask(rng)))
        if len(points) < 3:
            continue
        hull = np.ascontiguousarray(points[cv2.convexHull(points, returnPoints=False)[:, 0]])
        perimeter = cv2.arcLength(hull, True)
        assert contours.closed_arc_length(hull) == perimeter
        for eps in (0.005, 0.01, 0.02, 0.04, 0.1):
            np.testing.assert_array_equal(contours.closed_dp_polygon(hull, eps * perimeter),
                                          cv2.approxPolyDP(hull, eps * perimeter, True).reshape(-1, 2))


def test_a_mask_that_is_not_2d_is_refused():
    with pytest.raises(ValueError, match="mask: must be 2-D"):
        contours.padded_mask(np.zeros((4, 4, 3), np.uint8))
