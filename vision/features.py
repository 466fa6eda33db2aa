"""Image features: outline corners of flat parts, found by sub-pixel edge location and line fits.

Pixel convention: OpenCV's (the centre of the top-left pixel is (0, 0)). Lens distortion bends straight edges,
so each side's line is fitted to undistorted (normalised) edge points and the intersections are distorted
back into the image.
"""

import cv2
import numpy as np

from eyehand.vision.camera_model import distort_normalized, pixels_to_normalized


class FeatureError(ValueError):
    """The image does not show the feature in a usable way (absent, cut by the border, wrong shape)."""


def color_mask(image_rgb: np.ndarray, rgb, tol: float = 60.0) -> np.ndarray:
    """Pixels within ``tol`` (Euclidean, grey levels) of the colour ``rgb``, as a uint8 mask (0 or 255).

    Args:
        image_rgb: H x W x 3 (or x 4, alpha ignored) uint8 image.
        rgb: the reference colour, three values in 0..255.
        tol: the colour distance accepted (grey levels).
    """
    image = np.asarray(image_rgb)
    if image.ndim != 3 or image.shape[2] not in (3, 4):
        raise ValueError(f"image_rgb: expected an H x W x 3 or 4 image (got shape {image.shape})")
    d = image[..., :3].astype(np.float32) - np.asarray(rgb, np.float32)
    return np.where(np.einsum("ijk,ijk->ij", d, d) <= tol * tol, 255, 0).astype(np.uint8)


def quad_corners(image_rgb: np.ndarray, rgb, K: np.ndarray, dist=(0.0, 0.0), *, tol: float = 60.0,
                 min_area_px: float = 200.0, border_px: int = 2) -> np.ndarray:
    """The 4 outline corners (pixels, 4 x 2) of the largest blob of colour ``rgb``, to sub-pixel accuracy.

    The blob is found by :func:`color_mask`; its polygon gives each side roughly. Each side is then located
    to sub-pixel precision on the image of colour distance to ``rgb``: anti-aliased rendering (and real
    optics) mix the two colours at an edge in proportion to coverage, so the colour distance is linear in
    coverage and the edge lies where it crosses half its outside level. The edge points are undistorted,
    a line is fitted to each side, and the intersections are distorted back into the image.

    Corners come in the contour's order (counter-clockwise on screen, starting anywhere): ordering them by the
    part's geometry is the caller's job.

    Args:
        image_rgb: H x W x 3 (or 4) uint8 image.
        rgb: the part's colour as seen (three values in 0..255).
        K: 3 x 3 intrinsic matrix of the (distorted) image.
        dist: radial distortion (q1, q2) of the image.
        tol: colour distance (grey levels) accepted as the part in the first, coarse mask.
        min_area_px: smaller blobs count as absent (pixels^2).
        border_px: a blob touching this margin of the image is cut by the border and is refused.

    Raises:
        FeatureError: no blob, a blob cut by the image border, or a blob that is not four-sided.
    """
    image = np.asarray(image_rgb)
    mask = color_mask(image, rgb, tol)
    contours, _ = cv2.findContours((mask > 0).astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        raise FeatureError("image: no blob of the part's colour found")
    contour = max(contours, key=cv2.contourArea)
    if cv2.contourArea(contour) < min_area_px:
        raise FeatureError(f"image: largest blob is {cv2.contourArea(contour):.0f} px^2 < {min_area_px} px^2")
    points = contour.reshape(-1, 2).astype(float)
    h, w = mask.shape
    if (points.min(axis=0) < border_px).any() or (points[:, 0] > w - 1 - border_px).any() or (
        points[:, 1] > h - 1 - border_px
    ).any():
        raise FeatureError("image: the blob touches the image border (part partly out of view)")
    hull = cv2.convexHull(contour)
    approx = cv2.approxPolyDP(hull, 0.02 * cv2.arcLength(hull, True), True).reshape(-1, 2).astype(float)
    if len(approx) != 4:
        raise FeatureError(f"image: the blob has {len(approx)} sides, not 4 (occluded or not a quadrilateral)")

    diff = image[..., :3].astype(np.float32) - np.asarray(rgb, np.float32)
    distance = np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))
    centre = points.mean(axis=0)
    lines = []
    for k in range(4):
        a, b = approx[k], approx[(k + 1) % 4]
        edge = _edge_points(distance, a, b, centre)
        lines.append(_fit_line(pixels_to_normalized(edge, K, dist)))
    corners_n = np.array([_intersect(lines[k - 1], lines[k]) for k in range(4)])
    return distort_normalized(corners_n, *dist) * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]]


def _edge_points(distance: np.ndarray, a: np.ndarray, b: np.ndarray, centre: np.ndarray,
                 reach_px: float = 4.0, step_px: float = 0.125) -> np.ndarray:
    """Sub-pixel points of the edge near segment a-b: half-level crossings of ``distance`` along the normal.

    The segment's ends (15% each) are left out: near a corner the profile crosses the other side too.
    """
    d = b - a
    length = float(np.linalg.norm(d))
    direction = d / length
    normal = np.array([direction[1], -direction[0]])
    if normal @ (0.5 * (a + b) - centre) < 0:
        normal = -normal  # pointing out of the part
    ts = np.linspace(0.15, 0.85, max(8, int(0.7 * length)))
    offsets = np.arange(-reach_px, reach_px + step_px / 2, step_px)
    base = a + ts[:, None] * d
    samples = base[:, None, :] + offsets[None, :, None] * normal
    profile = cv2.remap(distance, samples[..., 0].astype(np.float32), samples[..., 1].astype(np.float32),
                        cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    inside = profile[:, :4].mean(axis=1)
    outside = profile[:, -4:].mean(axis=1)
    half = 0.5 * (inside + outside)
    points = []
    for i in range(len(ts)):
        if outside[i] - inside[i] < 30.0:  # no contrast here (e.g. an occluder of the same colour)
            continue
        above = np.nonzero(profile[i] >= half[i])[0]
        if len(above) == 0 or above[0] == 0:
            continue
        j = above[0]
        f0, f1 = profile[i, j - 1], profile[i, j]
        s = offsets[j - 1] + step_px * (half[i] - f0) / (f1 - f0)
        points.append(base[i] + s * normal)
    if len(points) < 5:
        raise FeatureError("image: a side of the blob shows too little contrast to locate its edge")
    return np.array(points)


def _fit_line(xy: np.ndarray) -> np.ndarray:
    """Total least squares line n . x = c through ``xy``, as (nx, ny, c) with |n| = 1."""
    mean = xy.mean(axis=0)
    _, _, vt = np.linalg.svd(xy - mean)
    n = vt[-1]
    return np.array([n[0], n[1], n @ mean])


def _intersect(l1: np.ndarray, l2: np.ndarray) -> np.ndarray:
    A = np.array([l1[:2], l2[:2]])
    if abs(np.linalg.det(A)) < 1e-9:
        raise FeatureError("mask: two adjacent sides are parallel")
    return np.linalg.solve(A, [l1[2], l2[2]])
