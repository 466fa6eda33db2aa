"""Image features: ordered outline corners of the back shell and the phone body, and the nine-dot target.

Pure numpy/OpenCV; no Drake. The image's subsampling and colour classes (OpenCV's HSV arithmetic) are one pass,
and every part is then found in one call, both compiled by Numba (``cache=True``: compiled once per
installation, on first use): steps 1-6 below, with OpenCV's contour, hull, polygon, fill and point tests done by
:mod:`eyehand.vision.features.contours`, which gives their results point for point. Pixels follow
OpenCV (the centre of the top-left pixel is (0, 0)); the images are RGB (or RGBA) uint8 as the cameras render
them, lens-distorted by (q1, q2). Part frames and corner order are those of :mod:`eyehand.vision.parts`:
corners (+x, +y), (-x, +y), (-x, -y), (+x, -y) of the top face.

How a part is found (:func:`find_part_corners`)
    1. Coarse: the image is subsampled (to about 160 px wide) and classified by hue, saturation and value,
       which do not depend on how brightly the renderer's headlight lights a face: the shell's top face is
       saturated blue with a black window, the phone body dark and neutral with a saturated red marker. The
       part's blob (for the phone: the dark blob around a red blob) gives a region of interest, and the
       window's or marker's centroid.
    2. Full resolution, inside the region: the silhouette's mask (below), its outline and convex hull, a
       4-vertex polygon of the hull, and each side refitted to the middle of the outline between its vertices.
    3. Sub-pixel edges: profiles across each side (every 1.5 px along it, 0.25 px steps across, +-3 px) locate
       where the silhouette signal crosses half-way between its inner and outer levels; the outer level must
       be the table's. Mixed pixels at an edge read in proportion to coverage, so that crossing is the edge.
    4. Lines are fitted to the undistorted edge points (distortion bends straight edges), with points further
       than 0.8 px trimmed, and intersected.
    5. Order: the corners are put counter-clockwise as seen from the part's top side, then the cyclic shift
       that puts the asymmetric feature where the part's geometry does is chosen (one plane homography
       predicts the feature for all four shifts).
    6. Side faces (below), a metric check, and per-corner visibility; the corners are distorted back.

Side faces
    Seen obliquely, a part's side faces show as a band outside the top-face edges that face the camera (up to
    5 px for the 7 mm phone in the eye-in-hand scenes); the task needs the top face. The renderer's headlight
    lights a face by the cosine between its normal and the optical axis, so side faces render as darker
    shades of the top colour. Between the phone's dark grey top and its darker sides (30 against 5 grey
    levels) a narrow band blurred by resampling cannot be told from a mixture of top and table, so the top
    edge is not measured there. Instead both parts are measured by their silhouette against the table, with a
    signal linear in the part's coverage whatever the band's shade: for the phone its grey level; for the
    shell the projection of the colour onto the table's component orthogonal to the top colour, which is 0 on
    the top and on every darker shade of it (the side faces) and full on the table. The model does the rest:
    a monocular pose (the plane homography of the corners) says which side faces the camera sees; along those
    sides the silhouette is the bottom edge (z = -thickness), whose edge points the pose's homography of the
    bottom plane into the top plane carries onto the top edge (points near the corners, where the silhouette
    turns along a vertical edge, are left out); the lines are refitted and the pass repeated until the corners
    settle (at most 3 passes). An error in the rough pose moves the transferred points by only about
    thickness / depth times as much.

Visibility
    A part touching the image border, not four-sided, with sides that are not straight or not against the
    table, without its asymmetric feature, or whose quadrilateral is not the image of its rectangle (the
    plane homography's first two columns must have equal lengths and be orthogonal; this catches a part cut by
    an occluder or merged with a neighbour) is not visible: every flag false, coordinates zero. A corner whose
    neighbourhood inside the part is not the part (an occluder over it) is flagged not visible on its own; the
    other corners, fitted on the unoccluded parts of the sides, stay valid. Not-visible coordinates are always
    reported as 0, never as a guess.

Aliasing
    The renderer samples each pixel at its centre (no anti-aliasing; the distortion's resampling then blurs by
    about a pixel), so an edge that runs along the pixel grid is only known to +-0.5 px: a staircase with no
    step carries no sub-pixel information. Slanted edges average their steps out (about 0.05 px); edges
    within a pixel or two of the grid's direction over their length keep errors up to about 0.4 px.

Dots (:func:`find_dots`)
    Seed 001's target: nine black dots on a white plate, of which eight are used. The dot at (+pitch,
    +pitch) is larger; it fixes the orientation and is the one left out, so the eight used dots are alike
    (same size, same perspective bias of their centroids). Each centroid is the darkness-weighted centre of
    area of the dot, sub-pixel through the anti-aliased boundary pixels. Dots are identified by the big dot,
    its two grid neighbours (an affine guess of the grid), then a homography through every matched dot.
"""

from __future__ import annotations

import dataclasses as dc
import functools
import math

import cv2
import numba
import numpy as np

from eyehand.vision import parts
from eyehand.vision.calibration.camera import CalibrationError, estimate_homography
from eyehand.vision.camera_model import (
    _newton_undistort,
    pixels_to_normalized,
    pixels_to_normalized_newton,
)
from eyehand.vision.features.contours import (
    blank_padded,
    bounding_box,
    closed_arc_length,
    closed_dp_polygon,
    convex_hull_indices,
    filled_blob,
    inside_or_on,
    largest_outer_border,
    outer_borders,
    simple_chain,
)

__all__ = [
    "FeatureError",
    "PartFeatures",
    "PartModel",
    "SHELL",
    "PHONE",
    "PART_MODELS",
    "DOT_TOP_Z",
    "USED_DOTS",
    "dot_target_points",
    "find_part_corners",
    "find_dots",
    "find_features",
]

# The dots are 0.3 mm high cylinders on the plate (models/dot_target.sdf): the centroid seen is that of their
# top faces, at z = 0.3 mm in O.
DOT_TOP_Z = 0.0003
# Indices (into parts.dot_centers(), row by row from (-pitch, -pitch)) of the eight dots used: all but the big
# one at (+pitch, +pitch), index 8.
USED_DOTS = (0, 1, 2, 3, 4, 5, 6, 7)
_BIG_DOT = 8

# Images are subsampled to about this width for the coarse search (pixels).
_COARSE_WIDTH = 160
# A part's blob touching this margin (pixels) of the image is cut by the border.
_BORDER_PX = 2
# Smallest part blob accepted (full-resolution pixels^2); smaller counts as absent.
_MIN_PART_AREA_PX = 150.0
# Edge profiles: half-length across the edge (px) and step (px); a profile's inner and outer levels are the means
# of its 3 samples at each end. The refitted polygon is within about 1 px of the silhouette, so 3 px leave margin.
_PROFILE_REACH_PX = 3.0
_PROFILE_STEP_PX = 0.25
# Profiles are this far apart along a side (px): not a whole number, so that they sample every phase of the
# staircase that point-sampled rendering makes of a slanted edge.
_PROFILE_SPACING_PX = 1.5
_MAX_PROFILES = 4000  # per side: 6 km of side, beyond any image's diagonal
# A profile needs this contrast (signal units, grey levels) between its two levels to locate an edge.
_MIN_CONTRAST = 60.0
# The phone's inner level is re-read this far (px) inside the first crossing (see _crossings).
_INNER_PX = 1.0
# Line fits: points further than this from the line (px) are trimmed; a side needs this fraction of its
# profiles as inliers and an RMS residual below _MAX_LINE_RMS_PX. Aliased (point-sampled) rendering makes
# staircase edges whose residuals are uniform in +-0.5 px (RMS 0.29 px).
_TRIM_PX = 0.8
_MIN_INLIER_FRACTION = 0.6
_MAX_LINE_RMS_PX = 0.6
# Per-corner occlusion test: points this far (px) inside the corner along each of its sides must be the part.
_CORNER_PROBE_PX = (2.0, 4.0, 6.0)
# The bottom-to-top transfer of the silhouette is iterated until no corner moves by more than this (px), at most
# _TRANSFER_MAX_ITER times: each pass shrinks the error of the monocular pose that drives it by a factor of about
# 3 to 10, so two passes leave below 0.01 px in the built-in scenes and for a 7 mm phone seen at 30 deg (5-7 px
# bands); a third changes nothing measurable.
_TRANSFER_TOL_PX = 0.01
_TRANSFER_MAX_ITER = 2
# Edge points closer than this (px) beyond the image of a box's vertical edge to a corner are left out.
_CORNER_CLEARANCE_PX = 2.0
# Metric test of a part's quadrilateral (see _corners_from_edges): the relative length difference and the cosine of
# its homography's first two columns. Rendered parts give below 0.01 and 0.01 with the exact intrinsics, and up
# to about 0.06 when the believed fx, fy, cx, cy are 3 % off (the calibration-error scenarios), which the
# tolerance admits; a 150 mm part shortened by 8 mm gives 0.05, so smaller occlusions than about 12 mm are left
# to the per-corner visibility test.
_METRIC_RATIO_TOL = 0.08
_METRIC_COS_TOL = 0.08
# The asymmetric feature must lie this close to where the chosen order predicts it, as a fraction of the
# distance to the nearest prediction of another order.
_FEATURE_MATCH_RATIO = 0.35


class FeatureError(ValueError):
    """The image does not show the feature in a usable way (absent, cut by the border, wrong shape)."""


@dc.dataclass(frozen=True)
class PartFeatures:
    """Ordered image features of one part or target.

    Attributes:
        uv_px: (N, 2) pixel coordinates in the (distorted) image; rows of features that are not visible are 0.
        visible: (N,) bools, True where the feature was found and checked.
    """

    uv_px: np.ndarray
    visible: np.ndarray

    @staticmethod
    def none(n: int) -> PartFeatures:
        """N features, none visible."""
        return PartFeatures(np.zeros((n, 2)), np.zeros(n, bool))

    @property
    def all_visible(self) -> bool:
        return bool(self.visible.all())


@dc.dataclass(frozen=True)
class PartModel:
    """What the detector knows of a box-shaped part.

    Attributes:
        name: "shell" or "phone".
        size: (length along x, width along y, thickness) of the box (m).
        feature_xy: centre (x, y) of the asymmetric feature on the top face, in the part frame (m).
        colour: "blue" (the top face is saturated blue) or "dark" (dark neutral).
        feature_colour: "dark" (a black window) or "red" (a red marker).
        edges: "top" (the signal separates the top face from everything else) or "silhouette" (the signal
            separates the part from the table; side faces are corrected by the model).
    """

    name: str
    size: tuple[float, float, float]
    feature_xy: tuple[float, float]
    colour: str
    feature_colour: str
    edges: str

    @property
    def corners(self) -> np.ndarray:
        """(4, 3) top-face corners in the part frame (m), in the order of parts.outline_corners."""
        return parts.outline_corners(self.size)


SHELL = PartModel("shell", parts.SHELL_SIZE, parts.SHELL_WINDOW_CENTER, "blue", "dark", "top")
PHONE = PartModel("phone", parts.PHONE_SIZE, parts.PHONE_MARKER_CENTER, "dark", "red", "silhouette")
PART_MODELS = {"shell": SHELL, "phone": PHONE}


def dot_target_points() -> np.ndarray:
    """(8, 3) centres of the eight used dots' top faces in the target frame O (m), in the order of
    :func:`find_dots` (that of ``parts.dot_centers()`` without the big dot)."""
    p = parts.dot_centers()[list(USED_DOTS)].copy()
    p[:, 2] = DOT_TOP_Z
    return p


# --------------------------------------------------------------------------
# Colour classes (OpenCV HSV: H in 0..180, S and V in 0..255)
# --------------------------------------------------------------------------


# OpenCV's 8-bit RGB -> HSV arithmetic (imgproc's color_hsv): S = diff * 255 / V and H = 30 * (sector + its
# fraction) in 12-bit fixed point, the reciprocals tabled and rounded to nearest.
_HSV_SHIFT = 12
_S_DIV = np.array([0] + [round((255 << _HSV_SHIFT) / i) for i in range(1, 256)], np.int32)
_H_DIV = np.array([0] + [round((180 << _HSV_SHIFT) / (6.0 * i)) for i in range(1, 256)], np.int32)


@numba.njit(cache=True)
def _subsampled_classes(words, f):
    """The subsampled image and its colour classes from the packed pixels (see :meth:`_Image.words`): the
    centre pixel of each f x f block (offset f // 2, as cv2.resize with INTER_NEAREST_EXACT keeps it), packed,
    and the masks (255 in, 0 out) of the blue, red and dark classes of its HSV colours (H in 0..180, S and V in
    0..255, as cv2.cvtColor(..., COLOR_RGB2HSV) computes them), padded for :mod:`eyehand.vision.features.contours` (the
    subsampled pixel (x, y) at [y + 1, x + 1]).

    Blue: the shell renders at (38, 101, 214), H 109, S 210; its side faces are as blue but dark (V < 60
    head-on). Red: the marker renders at (200, 25, 25), H 0, S 222; the arm's orange (237, 115, 13) has H 13.
    Dark: the phone's top renders at V 35 and its sides at V 6; the table at V 206. (Each row is gathered
    first, then classified with selects rather than branches: half the time of one loop with branches.)
    """
    rows, cols, o = words.shape[0] // f, words.shape[1] // f, f // 2
    small = np.empty((rows, cols), np.uint32)
    blue, red, dark = blank_padded(rows, cols), blank_padded(rows, cols), blank_padded(rows, cols)
    on, off, byte, eight, sixteen = np.uint8(255), np.uint8(0), np.uint32(255), np.uint32(8), np.uint32(16)
    half, shift, turn = np.int32(1 << (_HSV_SHIFT - 1)), np.int32(_HSV_SHIFT), np.int32(180)
    s_div, h_div = _S_DIV, _H_DIV
    for r in range(rows):
        src, out = words[r * f + o], small[r]
        on_b, on_r, on_d = blue[r + 1, 1:cols + 1], red[r + 1, 1:cols + 1], dark[r + 1, 1:cols + 1]
        for c in range(cols):
            out[c] = src[c * f + o]
        for c in range(cols):
            p = out[c]
            R, G, B = p & byte, (p >> eight) & byte, (p >> sixteen) & byte
            v, v_min = max(max(R, G), B), min(min(R, G), B)
            diff = v - v_min
            s = (np.int32(diff) * s_div[v] + half) >> shift
            r_, g_, b_, d_ = np.int32(R), np.int32(G), np.int32(B), np.int32(diff)
            h = (g_ - b_) if v == R else ((b_ - r_ + 2 * d_) if v == G else (r_ - g_ + 4 * d_))
            h = (h * h_div[diff] + half) >> shift
            h = h + turn if h < 0 else h
            on_d[c] = on if v <= 100 else off
            on_b[c] = on if (h >= 95) & (h <= 130) & (s >= 90) & (v >= 60) else off
            on_r[c] = on if ((h <= 8) | (h >= 172)) & (s >= 150) & (v >= 80) else off
    return small, blue, red, dark


@numba.njit(cache=True)
def _full_box(box_small, f, margin, w, h):
    """(x0, y0, x1, y1): the full-resolution box, ``margin`` pixels around the coarse box (x, y, w, h) of an
    image subsampled by ``f`` (its pixel (x, y) is the image's (x f + f // 2, y f + f // 2)), clipped to the
    w x h image."""
    x, y, bw, bh = box_small
    offset = f // 2
    return (max(0, x * f + offset - margin), max(0, y * f + offset - margin),
            min(w, (x + bw - 1) * f + offset + margin + 1), min(h, (y + bh - 1) * f + offset + margin + 1))


def _checked_image(image: np.ndarray, name: str = "image") -> np.ndarray:
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] not in (3, 4) or image.dtype != np.uint8:
        raise ValueError(f"{name}: expected an H x W x 3 or 4 uint8 image (got shape {image.shape}, "
                         f"dtype {image.dtype})")
    if image.shape[0] < 16 or image.shape[1] < 16:
        raise ValueError(f"{name}: image too small ({image.shape[1]} x {image.shape[0]} pixels)")
    return image


class _Image:
    """One image and what every detector shares: the RGB view, the packed pixels, the subsampled image and its
    colour classes, its HSV (each computed when first asked for)."""

    def __init__(self, image, K, dist):
        self.image = _checked_image(image)
        self.h, self.w = self.image.shape[:2]
        self.K = np.asarray(K, float)
        if self.K.shape != (3, 3):
            raise ValueError(f"K: must be 3x3, got shape {self.K.shape}")
        self.dist = tuple(float(q) for q in dist)
        if len(self.dist) != 2:
            raise ValueError(f"dist: must be (q1, q2), got {dist!r}")
        # (fx, fy, cx, cy, q1, q2) as plain floats.
        self.camera = (float(self.K[0, 0]), float(self.K[1, 1]), float(self.K[0, 2]), float(self.K[1, 2])) + self.dist
        self.f = max(1, self.w // _COARSE_WIDTH)

    def crop(self, x0: int, y0: int, x1: int, y1: int) -> np.ndarray:
        """The pixels of a box of the image, RGB or RGBA as the image (a view: OpenCV reads it in place)."""
        return self.image[y0:y1, x0:x1]

    @functools.cached_property
    def words(self) -> np.ndarray:
        """The image as packed pixels, one 32-bit word each with R in its low byte (as an RGBA image lies in
        memory, little-endian), for :func:`_shell_signal` and :func:`_phone_signal`. A contiguous RGBA image is its
        own packing (a view); other images are packed."""
        image = self.image
        if image.shape[2] == 4 and image.flags.c_contiguous and np.little_endian:
            return image.view(np.uint32)[..., 0]
        return _packed(image)

    @functools.cached_property
    def classes(self):
        """The packed subsampled image and the padded coarse masks (blue, red, dark) of its colour classes
        (:func:`_subsampled_classes`)."""
        return _subsampled_classes(self.words, self.f)

    @functools.cached_property
    def small_hsv(self) -> np.ndarray:
        """The subsampled image (that of :attr:`classes`, as bytes R, G, B and A or 0) in OpenCV's HSV (H in
        0..180)."""
        packed = self.classes[0].astype("<u4", copy=False)  # (R in the low byte, first in memory)
        return cv2.cvtColor(packed.view(np.uint8).reshape(packed.shape + (4,)), cv2.COLOR_RGB2HSV)

    def roi(self, box_small, margin: int):
        """(x0, y0, x1, y1) full-resolution box around a coarse box (x, y, w, h), clipped to the image
        (:func:`_full_box`)."""
        return _full_box(tuple(int(a) for a in box_small), self.f, margin, self.w, self.h)

    def normalized(self, uv: np.ndarray) -> np.ndarray:
        """(N, 2) undistorted normalised coordinates of (N, 2) pixels (see :meth:`undistort`)."""
        uv = np.asarray(uv, float)
        x, y = self.undistort(uv[:, 0], uv[:, 1])
        return np.column_stack((x, y))

    def undistort(self, u: np.ndarray, v: np.ndarray):
        """Undistorted normalised coordinates (x, y) of pixels (u, v), by Newton steps on the radius; anything
        not converged (strong distortion, points near the fold of the radial map) goes to the safeguarded solver
        of the camera model."""
        fx, fy, cx, cy = self.camera[:4]
        x, y, converged = pixels_to_normalized_newton(np.asarray(u, float), np.asarray(v, float), fx, fy, cx, cy,
                                                      *self.dist)
        if converged:
            return x, y
        xy = pixels_to_normalized(np.column_stack((u, v)), self.K, self.dist)
        return xy[:, 0].copy(), xy[:, 1].copy()


def _contours(mask: np.ndarray):
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    return sorted(contours, key=cv2.contourArea, reverse=True)


# --------------------------------------------------------------------------
# Geometry helpers
# --------------------------------------------------------------------------


@numba.njit(cache=True)
def _fit_lines(x, y, w, counts):
    """Total least squares lines (nx, ny, c), |n| = 1, of consecutive blocks of points (``counts`` each),
    weighted by ``w``: the normal is the minor axis of each block's 2x2 scatter matrix."""
    out = np.empty((len(counts), 3))
    i = 0
    for k in range(len(counts)):
        w0 = sx = sy = sxx = sxy = syy = 0.0
        for _ in range(counts[k]):
            wx, wy = w[i] * x[i], w[i] * y[i]
            w0 += w[i]
            sx += wx
            sy += wy
            sxx += wx * x[i]
            sxy += wx * y[i]
            syy += wy * y[i]
            i += 1
        n = max(w0, 1e-300)
        mx, my = sx / n, sy / n
        theta = 0.5 * math.atan2(2.0 * (sxy / n - mx * my), (sxx / n - mx * mx) - (syy / n - my * my))
        nx, ny = -math.sin(theta), math.cos(theta)  # theta is the direction of the major axis
        out[k] = nx, ny, nx * mx + ny * my
    return out


@numba.njit(cache=True)
def _fit_trimmed(x, y, counts, limit):
    """:func:`_fit_lines` of every point, then refitted to the points within ``limit`` of their block's line;
    returns the lines and the points' weights (1 kept, 0 trimmed)."""
    lines = _fit_lines(x, y, np.ones(len(x)), counts)
    keep = np.empty(len(x))
    i = 0
    for k in range(len(counts)):
        nx, ny, c = lines[k]
        for _ in range(counts[k]):
            keep[i] = 1.0 if abs(x[i] * nx + y[i] * ny - c) <= limit else 0.0
            i += 1
    return _fit_lines(x, y, keep, counts), keep


@numba.njit(cache=True)
def _straightness(lines, x, y, w, counts):
    """Per block of points: the weight kept (the number of inliers) and the RMS distance of the kept points
    from the block's line."""
    kept, rms = np.zeros(len(counts)), np.zeros(len(counts))
    i = 0
    for k in range(len(counts)):
        nx, ny, c = lines[k]
        for _ in range(counts[k]):
            d = x[i] * nx + y[i] * ny - c
            kept[k] += w[i]
            rms[k] += w[i] * d * d
            i += 1
        rms[k] = math.sqrt(rms[k] / max(kept[k], 1.0))
    return kept, rms


@numba.njit(cache=True)
def _line_corners(lines):
    """Corner k (4, 2) is where side k-1 (ending at it) meets side k (starting at it), by Cramer's rule; and
    whether no two adjacent sides are parallel."""
    out = np.zeros((4, 2))
    for k in range(4):
        a0, a1, a2 = lines[k - 1]
        b0, b1, b2 = lines[k]
        det = a0 * b1 - a1 * b0
        if abs(det) < 1e-9:
            return out, False
        out[k] = (a2 * b1 - a1 * b2) / det, (a0 * b2 - a2 * b0) / det
    return out, True


def _apply(H: np.ndarray, xy: np.ndarray) -> np.ndarray:
    p = xy @ H[:, :2].T + H[:, 2]
    return p[:, :2] / p[:, 2:3]


@numba.njit(cache=True)
def _homography(src, dst):
    """The homography H (3x3, H[2, 2] = 1) that takes the 4 points ``src`` (4, 2) to ``dst`` (4, 2): the 8x8
    linear system of cv2.getPerspectiveTransform, by Gaussian elimination with partial pivoting; zeros when it
    is singular."""
    A = np.zeros((8, 9))  # the system's matrix, augmented with its right-hand side
    for i in range(4):
        x, y = src[i]
        u, v = dst[i]
        A[i, 0], A[i, 1], A[i, 2], A[i, 6], A[i, 7], A[i, 8] = x, y, 1.0, -x * u, -y * u, u
        A[i + 4, 3], A[i + 4, 4], A[i + 4, 5], A[i + 4, 6], A[i + 4, 7], A[i + 4, 8] = x, y, 1.0, -x * v, -y * v, v
    for c in range(8):
        p = c
        for r in range(c + 1, 8):
            if abs(A[r, c]) > abs(A[p, c]):
                p = r
        if A[p, c] == 0.0:
            return np.zeros((3, 3))
        for j in range(c, 9):
            A[c, j], A[p, j] = A[p, j], A[c, j]
        for r in range(c + 1, 8):
            f = A[r, c] / A[c, c]
            for j in range(c, 9):
                A[r, j] -= f * A[c, j]
    h = np.ones(9)
    for c in range(7, -1, -1):
        acc = A[c, 8]
        for j in range(c + 1, 8):
            acc -= A[c, j] * h[j]
        h[c] = acc / A[c, c]
    return h.reshape(3, 3)


@numba.njit(cache=True)
def _plane_pose(H):
    """For the homography H of a plane z = 0 to normalised image coordinates: the plane's rotation R = [r1 r2 r3]
    in the camera (by Gram-Schmidt, good enough for the side-face test and transfer), its translation t, and
    False where H is degenerate (coincident, collinear or infinite corners)."""
    R, t = np.zeros((3, 3)), np.zeros(3)
    h1, h2, h3 = H[:, 0], H[:, 1], H[:, 2]
    n1 = math.sqrt(h1[0] * h1[0] + h1[1] * h1[1] + h1[2] * h1[2])
    n2 = math.sqrt(h2[0] * h2[0] + h2[1] * h2[1] + h2[2] * h2[2])
    if not (n1 > 1e-12 and n2 > 1e-12 and math.isfinite(n1 + n2) and h3[2] != 0.0):
        return R, t, False
    lam = 2.0 / (n1 + n2) * (1.0 if h3[2] > 0 else -1.0)
    r1 = h1 / n1 * (1.0 if lam > 0 else -1.0)
    r2 = lam * h2
    d = r1[0] * r2[0] + r1[1] * r2[1] + r1[2] * r2[2]
    r2 = r2 - d * r1
    n = math.sqrt(r2[0] * r2[0] + r2[1] * r2[1] + r2[2] * r2[2])
    if not n > 1e-12:
        return R, t, False
    r2 = r2 / n
    R[:, 0], R[:, 1] = r1, r2
    R[:, 2] = r1[1] * r2[2] - r1[2] * r2[1], r1[2] * r2[0] - r1[0] * r2[2], r1[0] * r2[1] - r1[1] * r2[0]
    return R, lam * h3, True


# --------------------------------------------------------------------------
# Parts
# --------------------------------------------------------------------------

# Side k of a part joins corner k to corner k + 1: the +y, -x, -y and +x faces, by their outward normals.
_FACE_NORMALS = np.array([[0.0, 1.0], [-1.0, 0.0], [0.0, -1.0], [1.0, 0.0]])
_OFFSETS = np.arange(-_PROFILE_REACH_PX, _PROFILE_REACH_PX + 1e-9, _PROFILE_STEP_PX)


def _feature_candidates(model: PartModel) -> np.ndarray:
    """Where the asymmetric feature would be in the model for each cyclic shift r of the corner labels.

    With H_0 the homography that takes model corner k to image corner k, the shift r takes model corner k to
    image corner k + r, i.e. H_r = H_0 P_r with P_r the affine map of the rectangle onto itself that moves
    each corner r places on: P_1 (x, y) = (-y hx / hy, x hy / hx). So one homography predicts all four.
    """
    hx, hy = 0.5 * model.size[0], 0.5 * model.size[1]
    p = np.asarray(model.feature_xy, float)
    out = [p]
    for _ in range(3):
        p = np.array([-p[1] * hx / hy, p[0] * hy / hx])
        out.append(p)
    return np.array(out)


@functools.cache
def _model_constants(model: PartModel):
    """What the detector uses of a model on every call, computed once: the feature's four candidate positions,
    the faces' distances from the centre, and the top corners (x, y)."""
    corners_xy = np.ascontiguousarray(model.corners[:, :2])
    half = np.abs(_FACE_NORMALS) @ (0.5 * np.array(model.size[:2]))
    out = (_feature_candidates(model), half, corners_xy)
    for a in out:
        a.setflags(write=False)  # shared by every call
    return out


@numba.njit(cache=True)
def _outline_sides(outline, hull_idx, vertices):
    """The lines (4, 3) of the sides of a 4-vertex polygon of an outline's convex hull, each fitted to the
    middle 70 % of the outline between its two vertices, and a status: 0, or 1 when a vertex is not a hull
    point, or 2 when a side has fewer than 4 outline points.

    The vertices are hull points, so outline points: each is found as the first hull point (of ``hull_idx``,
    indices into ``outline``) at its position, and the vertices are put in the outline's direction (it may
    run either way round).
    """
    m = len(outline)
    idx = np.empty(4, np.int64)
    for k in range(4):
        idx[k] = -1
        for i in hull_idx:
            if outline[i, 0] == vertices[k, 0] and outline[i, 1] == vertices[k, 1]:
                idx[k] = i
                break
        if idx[k] < 0:
            return np.zeros((4, 3)), 1
    if sum([(idx[(k + 1) % 4] - idx[k]) % m for k in range(4)]) != m:  # the vertices run against the outline
        idx = idx[::-1].copy()
    first, counts = np.empty(4, np.int64), np.empty(4, np.int64)
    for k in range(4):
        span = (idx[(k + 1) % 4] - idx[k]) % m
        first[k] = idx[k] + math.ceil(0.15 * span)
        counts[k] = idx[k] + math.floor(0.85 * span) - first[k] + 1
    if counts.min() < 4:
        return np.zeros((4, 3)), 2
    n = counts.sum()
    x, y = np.empty(n), np.empty(n)
    i = 0
    for k in range(4):
        for j in range(first[k], first[k] + counts[k]):
            x[i], y[i] = outline[j % m, 0], outline[j % m, 1]
            i += 1
    return _fit_lines(x, y, np.ones(n), counts), 0


@numba.njit(cache=True)
def _profile_samples(quad, signal, origin):
    """The edge profiles across the 4 sides of a quadrilateral (full-resolution pixels), sampled from the
    silhouette signal of the ROI at ``origin``: one every _PROFILE_SPACING_PX along each side but its ends,
    _OFFSETS across it, outwards.

    Returns the number of profiles of each side (all 0 when a side is too short to locate), each profile's base
    point and outward normal (n, 2), and the profiles (n, m) in single precision: the signal interpolated
    bilinearly at each sample, the ROI's border replicated beyond it.
    """
    cu, cv = 0.25 * (quad[0, 0] + quad[1, 0] + quad[2, 0] + quad[3, 0]), 0.25 * (
        quad[0, 1] + quad[1, 1] + quad[2, 1] + quad[3, 1])
    counts = np.zeros(4, np.int64)
    sides = np.empty((4, 7))  # start corner, direction, outward normal, first profile's offset along the side
    for k in range(4):
        au, av = quad[k]
        eu, ev = quad[(k + 1) % 4, 0] - au, quad[(k + 1) % 4, 1] - av
        length = math.hypot(eu, ev)
        margin = max(_PROFILE_REACH_PX + 3.0, 0.06 * length)
        count = (length - 2 * margin) / _PROFILE_SPACING_PX
        # (Sides longer than the image's diagonal come from degenerate outlines, which the checks refuse.)
        if not 6 <= count <= _MAX_PROFILES:
            return np.zeros(4, np.int64), np.empty((0, 2)), np.empty((0, 2)), np.empty((0, 1), np.float32)
        counts[k] = int(count)
        ku, kv = eu / length, ev / length
        mu, mv = au + 0.5 * eu - cu, av + 0.5 * ev - cv
        ou, ov = (kv, -ku) if mu * kv + mv * -ku >= 0 else (-kv, ku)
        sides[k] = au, av, ku, kv, ou, ov, margin + 0.5 * (length - 2 * margin - (counts[k] - 1) * _PROFILE_SPACING_PX)
    n, m = counts.sum(), len(_OFFSETS)
    h, w = signal.shape
    flat = np.ascontiguousarray(signal).reshape(-1)
    base, normal = np.empty((n, 2)), np.empty((n, 2))
    profile = np.empty((n, m), np.float32)
    i = 0
    for k in range(4):
        au, av, ku, kv, ou, ov, start = sides[k]
        for c in range(counts[k]):
            t = c * _PROFILE_SPACING_PX + start
            base[i] = au + t * ku, av + t * kv
            normal[i] = ou, ov
            bu, bv = base[i, 0] - origin[0], base[i, 1] - origin[1]
            u, v = bu + _OFFSETS[0] * ou, bv + _OFFSETS[0] * ov
            du, dv = _PROFILE_STEP_PX * ou, _PROFILE_STEP_PX * ov
            row = profile[i]
            if 0.0 <= min(u, u + (m - 1) * du) and max(u, u + (m - 1) * du) < w - 1 and \
                    0.0 <= min(v, v + (m - 1) * dv) and max(v, v + (m - 1) * dv) < h - 1:
                cell_u = cell_v = -1
                s00 = d0 = s10 = d1 = 0.0
                for j in range(m):  # every sample's 4 neighbours in the ROI (so the indices are not negative)
                    iu, iv = int(u), int(v)
                    if iu != cell_u or iv != cell_v:  # (consecutive samples 0.25 px apart often share a cell)
                        q = np.uint64(iv * w + iu)
                        s00, s10 = np.float64(flat[q]), np.float64(flat[q + np.uint64(w)])
                        d0 = np.float64(flat[q + np.uint64(1)]) - s00
                        d1 = np.float64(flat[q + np.uint64(w + 1)]) - s10
                        cell_u, cell_v = iu, iv
                    au_, av_ = u - iu, v - iv
                    top = s00 + au_ * d0
                    row[j] = top + av_ * (s10 + au_ * d1 - top)
                    u += du
                    v += dv
            else:
                for j in range(m):
                    iu, iv = int(math.floor(u)), int(math.floor(v))
                    u0, v0 = min(max(iu, 0), w - 1), min(max(iv, 0), h - 1)
                    u1, v1 = min(max(iu + 1, 0), w - 1), min(max(iv + 1, 0), h - 1)
                    au_, av_ = u - iu, v - iv
                    s00, s01 = np.float64(signal[v0, u0]), np.float64(signal[v0, u1])
                    s10, s11 = np.float64(signal[v1, u0]), np.float64(signal[v1, u1])
                    top = s00 + au_ * (s01 - s00)
                    row[j] = top + av_ * (s10 + au_ * (s11 - s10) - top)
                    u += du
                    v += dv
            i += 1
    return counts, base, normal, profile


@numba.njit(cache=True)
def _edge_crossings(profile, base, normal, counts, inner, table_level):
    """The edge points of the profiles that show a clean edge, side after side, and how many each side has.

    A profile (a row of ``profile``, rising outwards) locates the edge where it first crosses half-way between
    its inner and outer levels (the means of its 3 samples at each end). With ``inner`` the inner level is then
    re-read _INNER_PX inside the first crossing and the crossing found again: the phone's silhouette has the
    dark side face (not the brighter top) just inside it. A clean edge has the contrast, the crossing inside the
    profile with the signal above half from there outwards, and the outer level within 20 % of
    ``table_level``: the edge must be against the table (not against an occluder or a neighbour, and not still
    short of the edge at the end of the profile). The levels are single precision, as the profile.
    """
    n, m = profile.shape
    third, half_, step = np.float32(1.0 / 3.0), np.float32(0.5), np.float32(_PROFILE_STEP_PX)
    back = int(round(_INNER_PX / _PROFILE_STEP_PX))
    points = np.empty((n, 2))
    kept = np.zeros(len(counts), np.int64)
    i = e = 0
    for k in range(len(counts)):
        for _ in range(counts[k]):
            p = profile[i]
            inside = (p[0] + p[1] + p[2]) * third
            outside = (p[m - 1] + p[m - 2] + p[m - 3]) * third
            half, j, above = np.float32(0.0), 0, 0
            for attempt in range(2 if inner else 1):
                if attempt == 1:
                    inside = min(inside, p[max(j - back, 0)])
                half = half_ * (inside + outside)
                j, above = m, 0
                for q in range(m):  # the first sample at or above half, and how many are
                    at_or_above = p[q] >= half
                    above += at_or_above
                    j = min(j, q if at_or_above else m)
                if above == 0:
                    j = 0
            ok = outside - inside >= _MIN_CONTRAST and j > 0 and above == m - j
            if ok and abs(outside - table_level) <= 0.2 * table_level:
                f0, f1 = p[j - 1], p[j]
                frac = (half - f0) / (f1 - f0 if f1 > f0 else np.float32(1.0))
                s = _OFFSETS[j - 1] + step * min(max(frac, np.float32(0.0)), np.float32(1.0))
                points[e] = base[i, 0] + s * normal[i, 0], base[i, 1] + s * normal[i, 1]
                kept[k] += 1
                e += 1
            i += 1
    return points[:e], kept


@numba.njit(cache=True)
def _corner_visibility(part_mask, origin, corners_px, w, h):
    """Corner k is visible when it lies inside the image and probes just inside it, along both of its sides
    (_CORNER_PROBE_PX along each, rounded half to even), fall on the part's mask (whose pixel (0, 0) is at
    ``origin``)."""
    mh, mw = part_mask.shape
    out = np.zeros(4, np.bool_)
    for k in range(4):
        u, v = corners_px[k]
        (au, av), (bu, bv) = corners_px[(k + 1) % 4], corners_px[k - 1]
        n1, n2 = math.hypot(au - u, av - v), math.hypot(bu - u, bv - v)
        e1u, e1v, e2u, e2v = (au - u) / n1, (av - v) / n1, (bu - u) / n2, (bv - v) / n2
        ok = _BORDER_PX <= u <= w - 1 - _BORDER_PX and _BORDER_PX <= v <= h - 1 - _BORDER_PX
        cu, cv = u - origin[0], v - origin[1]
        for s in _CORNER_PROBE_PX:
            for t in _CORNER_PROBE_PX:
                i, j = np.rint(cu + s * e1u + t * e2u), np.rint(cv + s * e1v + t * e2v)
                ok = ok and 0 <= i < mw and 0 <= j < mh and part_mask[int(j), int(i)] != 0
        out[k] = ok
    return out


@numba.njit(cache=True)
def _centroid(mask):
    """Whether a boolean mask has pixels, and their centroid (x, y) (zeros when there are none)."""
    sx = sy = n = 0
    for r in range(mask.shape[0]):
        for c in range(mask.shape[1]):
            if mask[r, c]:
                sx += c
                sy += r
                n += 1
    return (True, sx / n, sy / n) if n else (False, 0.0, 0.0)


@numba.njit(cache=True)
def _coarse_blob(shell, blue, red, dark, min_area):
    """Step 1 of one part on the padded coarse masks (:func:`_subsampled_classes`): whether it was found, its blob's
    box (x, y, w, h) and its asymmetric feature's centroid (x, y), in subsampled pixels. The shell is the
    largest blue blob, its window the dark pixels it encloses; the phone is the largest dark blob whose convex
    hull holds the centre of one of the 4 largest red blobs (the mean of its outline's vertices), its marker:
    the marker is the centroid of the red pixels in that red blob's box. (Inside the hull: the marker lies 2.5
    mm from the phone's edge, which the subsampled image may not resolve, opening the marker's hole into a
    notch.) Borders and areas are OpenCV's (:mod:`eyehand.vision.features.contours`)."""
    none = (False, (0, 0, 0, 0), (0.0, 0.0))
    if shell:
        points, area2 = largest_outer_border(blue.copy())
        if area2 < 0 or 0.5 * area2 < min_area:
            return none
        inside, (x, y, w, h) = filled_blob(points)
        box_dark, box_blue = dark[y + 1:y + h + 1, x + 1:x + w + 1], blue[y + 1:y + h + 1, x + 1:x + w + 1]
        window = (inside != 0) & (box_dark != 0) & (box_blue == 0)
        found, cx, cy = _centroid(window)
        return (True, (x, y, w, h), (cx + x, cy + y)) if found else none
    reds, red_starts, red_areas = outer_borders(red.copy())
    if len(red_areas) == 0:
        return none
    largest_reds = np.argsort(-red_areas, kind="mergesort")[:4]  # (stable, as sorted() on OpenCV's list)
    centres = np.full((4, 2), np.nan)
    darks, dark_starts, dark_areas = outer_borders(dark.copy())
    for k in np.argsort(-dark_areas, kind="mergesort"):
        if 0.5 * dark_areas[k] < min_area:
            break
        blob = darks[dark_starts[k]:dark_starts[k + 1]]
        hull = blob[convex_hull_indices(blob)]
        for i in range(len(largest_reds)):
            outline = reds[red_starts[largest_reds[i]]:red_starts[largest_reds[i] + 1]]
            if np.isnan(centres[i, 0]):
                vertices = outline[simple_chain(outline)]
                centres[i] = vertices[:, 0].sum() / len(vertices), vertices[:, 1].sum() / len(vertices)
            if inside_or_on(hull, centres[i, 0], centres[i, 1]):
                x, y, w, h = bounding_box(outline)
                _, cx, cy = _centroid(red[y + 1:y + h + 1, x + 1:x + w + 1] != 0)
                return True, bounding_box(blob), (cx + x, cy + y)
    return none


def find_part_corners(image, model: PartModel | str, K, dist=(0.0, 0.0), *, _img: _Image | None = None
                      ) -> PartFeatures:
    """The four top-face corners of the shell or the phone, ordered as in ``parts.outline_corners``.

    Never raises for a part that cannot be seen: a part that is absent, cut by the image border, occluded
    or unrecognisable comes back with its flags false (see the module docstring for the method).

    Args:
        image: H x W x 3 (or 4) uint8 RGB image.
        model: :data:`SHELL`, :data:`PHONE` or their names.
        K: 3x3 intrinsic matrix of the (distorted) image (pixels).
        dist: radial distortion (q1, q2) of the image.

    Returns:
        :class:`PartFeatures` with 4 rows.

    Raises:
        ValueError: for a malformed image, K, dist or model name.
    """
    if isinstance(model, str):
        if model not in PART_MODELS:
            raise ValueError(f"model: must be one of {', '.join(PART_MODELS)} (got {model!r})")
        model = PART_MODELS[model]
    img = _img or _Image(image, K, dist)
    return _find_parts(img, [model])[0]


@numba.njit(cache=True)
def _border_colour(words, u0, v0, u1, v1):
    """The median colour (R, G, B) of every third pixel along the border of the box [u0, u1) x [v0, v1) of
    packed pixels (see :meth:`_Image.words`)."""
    rows, cols = np.arange(v0, v1, 3), np.arange(u0, u1, 3)
    n = 2 * (len(rows) + len(cols))
    out = np.empty(3)
    for c in range(3):
        shift = np.uint32(8 * c)
        samples = np.empty(n)
        i = 0
        for col in cols:
            samples[i] = (words[v0, col] >> shift) & np.uint32(255)
            samples[i + 1] = (words[v1 - 1, col] >> shift) & np.uint32(255)
            i += 2
        for row in rows:
            samples[i] = (words[row, u0] >> shift) & np.uint32(255)
            samples[i + 1] = (words[row, u1 - 1] >> shift) & np.uint32(255)
            i += 2
        out[c] = np.median(samples)
    return out


@numba.njit(cache=True)
def _masked_mean(small, mask, x, y, w, h):
    """The mean colour (R, G, B) of the packed pixels of ``small`` in the box (x, y, w, h) where ``mask`` is
    nonzero, as cv2.mean computes it (the sums times the reciprocal of their number); zeros when there are none."""
    sums = np.zeros(3, np.int64)
    n = 0
    byte = np.uint32(255)
    for r in range(y, y + h):
        for c in range(x, x + w):
            if mask[r, c]:
                p = small[r, c]
                sums[0] += p & byte
                sums[1] += (p >> np.uint32(8)) & byte
                sums[2] += (p >> np.uint32(16)) & byte
                n += 1
    scale = 1.0 / n if n else 0.0
    return np.array([sums[0] * scale, sums[1] * scale, sums[2] * scale])


@numba.njit(cache=True)
def _silhouette(words, u0, v0, u1, v1, shell, small, blue, coarse_box):
    """The silhouette signal on the box [u0, u1) x [v0, v1) of packed pixels (uint8: about 0 on the part,
    rising to the table), the part's mask, padded for :func:`contours.largest_outer_border` (the box's pixel
    (x, y) at [y + 1, x + 1]), the signal's level on the table and a status: 0, or _TOP_BLACK or _NO_CONTRAST
    (shell).

    The shell's signal is linear, 0 on its top colour (the mean of the coarse image's blue pixels in
    ``coarse_box``, (x, y, w, h) in ``small``) and on every darker shade of it (the side faces, lit by the
    headlight's cosine) and equal to its contrast on the table (the median colour of the box's border): the
    colour's component orthogonal to the top colour. Mixtures at the silhouette read in proportion to the
    part's coverage, whatever the side faces' brightness. The phone's top and sides are dark neutral (grey 30
    and 5): its signal is the grey level, its mask the pixels dark in every channel (which leaves out the
    saturated shell, V 214, and marker, V 200).
    """
    table = _border_colour(words, u0, v0, u1, v1)
    if not shell:
        level = min(0.5 * (max(table[0], table[1], table[2]) + 35.0), 120.0)
        signal, padded = _phone_signal(words, u0, v0, u1, v1, int(level))
        return signal, padded, table[0] * 0.299 + table[1] * 0.587 + table[2] * 0.114, 0
    x, y, w, h = coarse_box
    top = _masked_mean(small, blue, x, y, w, h)
    top2 = top[0] * top[0] + top[1] * top[1] + top[2] * top[2]
    if not top2 > 0:
        return np.empty((0, 0), np.uint8), blank_padded(0, 0), 0.0, _TOP_BLACK
    along = (table[0] * top[0] + table[1] * top[1] + table[2] * top[2]) / top2
    perp = table - along * top
    contrast = math.sqrt(perp[0] * perp[0] + perp[1] * perp[1] + perp[2] * perp[2])
    if contrast < _MIN_CONTRAST:
        return np.empty((0, 0), np.uint8), blank_padded(0, 0), 0.0, _NO_CONTRAST
    # The weights in 10-bit fixed point, as OpenCV's cv2.transform of 8-bit images rounds them.
    weights = np.empty(3, np.int32)
    for c in range(3):
        weights[c] = np.int32(min(max(np.rint(perp[c] / contrast * 1024.0), -32768.0), 32767.0))
    signal, padded = _shell_signal(words, u0, v0, u1, v1, weights, math.floor(0.5 * contrast))
    return signal, padded, contrast, 0


@numba.njit(cache=True)
def _outline_quad(padded, origin, w, h):
    """Step 2 of one part, from its padded mask (whose border it marks): the largest blob's outline, its convex
    hull, a 4-vertex approximation of the hull, and each side refitted to the middle of the outline between its
    vertices (so that a silhouette with short extra sides, a box's vertical edges near its corners, still gives
    sides within about a pixel of the long edges). Returns the quadrilateral (4, 2) in image pixels (the mask's
    pixel (0, 0) at ``origin``), a status (0, or an _OUTLINE_ERRORS key) and the value it measured."""
    quad = np.zeros((4, 2))
    contour, area2 = largest_outer_border(padded)
    if area2 < 0:
        return quad, _VANISHED, 0.0
    hull_idx = convex_hull_indices(contour)
    hull = contour[hull_idx]
    perimeter = closed_arc_length(hull)
    approx = hull
    for eps in (0.01, 0.02, 0.03, 0.04):
        approx = closed_dp_polygon(hull, eps * perimeter)
        if len(approx) <= 4:
            break
    if len(approx) != 4:
        return quad, _NOT_FOUR, float(len(approx))
    lines, status = _outline_sides(contour, hull_idx, approx)
    if status:
        return quad, _OFF_OUTLINE if status == 1 else _SHORT_SIDE, 0.0
    corners, ok = _line_corners(lines)
    if not ok:
        return quad, _PARALLEL, 0.0
    for k in range(4):
        quad[k] = corners[k, 0] + origin[0], corners[k, 1] + origin[1]
    bx, by, bw, bh = bounding_box(contour)
    x0, y0 = bx + origin[0], by + origin[1]
    x1, y1 = bx + bw - 1 + origin[0], by + bh - 1 + origin[1]
    if min(x0, y0) < _BORDER_PX or x1 > w - 1 - _BORDER_PX or y1 > h - 1 - _BORDER_PX:
        return quad, _AT_BORDER, 0.0
    if 0.5 * area2 < _MIN_PART_AREA_PX:
        return quad, _TOO_SMALL, 0.5 * area2
    return quad, 0, 0.0


# Statuses of the coarse and outline stages (:func:`_coarse_blob`, :func:`_silhouette`, :func:`_outline_quad`)
# and what each means.
_NO_BLOB, _TOP_BLACK, _NO_CONTRAST, _VANISHED, _NOT_FOUR, _OFF_OUTLINE, _SHORT_SIDE, _PARALLEL, _AT_BORDER, \
    _TOO_SMALL = range(20, 30)
_OUTLINE_ERRORS = {
    _NO_BLOB: "no {name} with its asymmetric feature found",
    _TOP_BLACK: "the shell's top colour is black",
    _NO_CONTRAST: "the shell does not stand out from its surroundings",
    _VANISHED: "the part's blob vanished at full resolution",
    _NOT_FOUR: "the part's outline has {a:.0f} sides, not 4 (occluded?)",
    _OFF_OUTLINE: "the part's outline polygon does not lie on its outline",
    _SHORT_SIDE: "a side of the part's outline is too short",
    _PARALLEL: "two adjacent sides are parallel",
    _AT_BORDER: "the {name} touches the image border (partly out of view)",
    _TOO_SMALL: "the {name} is too small ({a:.0f} px^2)",
}


@numba.njit(cache=True)
def _packed(rgb):
    """An RGB or RGBA box packed one pixel per 32-bit word, R in the low byte (see :meth:`_Image.words`)."""
    rows, cols = rgb.shape[:2]
    out = np.empty((rows, cols), np.uint32)
    for r in range(rows):
        for c in range(cols):
            out[r, c] = np.uint32(rgb[r, c, 0]) | np.uint32(rgb[r, c, 1]) << np.uint32(8) | np.uint32(
                rgb[r, c, 2]) << np.uint32(16)
    return out


@numba.njit(cache=True)
def _shell_signal(words, u0, v0, u1, v1, weights, threshold):
    """The shell's signal on the box [u0, u1) x [v0, v1) of packed pixels (see :meth:`_Image.words`),
    w . (r, g, b) with the weights in 10-bit fixed point, rounded half up and saturated to 0..255 (as
    cv2.transform computes it on 8-bit images but for exact halves, which it rounds to even), and its mask,
    padded (see :func:`contours.blank_padded`): 255 where the signal is at most ``threshold``. One branch-free
    pass along each row, on whole words, so that the loop vectorises."""
    rows, cols = v1 - v0, u1 - u0
    signal, padded = np.empty((rows, cols), np.uint8), blank_padded(rows, cols)
    # All in 32-bit integers (a wider type would halve the vector lanes).
    w0, w1, w2 = weights
    half, shift, low, high, limit = np.int32(512), np.int32(10), np.int32(0), np.int32(255), np.int32(threshold)
    byte, eight, sixteen = np.uint32(255), np.uint32(8), np.uint32(16)
    for r in range(rows):
        src, out, on = words[v0 + r, u0:u1], signal[r], padded[r + 1, 1:cols + 1]
        for c in range(cols):
            p = src[c]
            acc = (np.int32(p & byte) * w0 + np.int32((p >> eight) & byte) * w1 + np.int32((p >> sixteen) & byte) * w2
                   + half) >> shift
            value = min(max(acc, low), high)
            out[c] = np.uint8(value)
            on[c] = np.uint8(255) * np.uint8(value <= limit)
    return signal, padded


@numba.njit(cache=True)
def _phone_signal(words, u0, v0, u1, v1, level):
    """The phone's signal on the box [u0, u1) x [v0, v1) of packed pixels (see :meth:`_Image.words`): the grey
    level as cv2.cvtColor(..., COLOR_RGB2GRAY) computes it on 8-bit images ((9798 r + 19235 g + 3735 b) / 2^15,
    rounded), and its mask, padded (see :func:`contours.blank_padded`): 255 where every channel is at most
    ``level`` (0..255). One vectorised pass."""
    rows, cols = v1 - v0, u1 - u0
    signal, padded = np.empty((rows, cols), np.uint8), blank_padded(rows, cols)
    byte, eight, sixteen, limit = np.uint32(255), np.uint32(8), np.uint32(16), np.uint32(level)
    wr, wg, wb, half, shift = np.uint32(9798), np.uint32(19235), np.uint32(3735), np.uint32(16384), np.uint32(15)
    for r in range(rows):
        src, out, on = words[v0 + r, u0:u1], signal[r], padded[r + 1, 1:cols + 1]
        for c in range(cols):
            p = src[c]
            red, green, blue = p & byte, (p >> eight) & byte, (p >> sixteen) & byte
            out[c] = np.uint8((red * wr + green * wg + blue * wb + half) >> shift)
            on[c] = np.uint8(255) * np.uint8((red <= limit) & (green <= limit) & (blue <= limit))
    return signal, padded


def _part_features(img: _Image, model: PartModel) -> PartFeatures:
    """One part in one image (:func:`_part_kernel`) with the rare fallbacks that :func:`_find_parts` leaves to it:
    the safeguarded undistortion of the feature or of the edge points."""
    candidates, half, model_xy = _model_constants(model)

    def kernel(feature_n):
        return _part_kernel(img.words, *img.classes, model.colour == "blue", img.f, feature_n, model_xy, candidates,
                            half, model.size[2], img.camera, img.w, img.h)

    status, (a, b), corners_px, visible, points, kept, mask, origin, feature_px, feature = kernel(_NO_FEATURE)
    if status == _FEATURE_NEWTON:  # rare (strong distortion): the feature by the safeguarded undistortion
        status, (a, b), corners_px, visible, points, kept, mask, origin, feature_px, feature = kernel(
            img.normalized(feature_px[None])[0])
    if status == _NEWTON_FAILED:  # rare: the edge points by the safeguarded undistortion, then the rest
        x, y = img.undistort(points[:, 0], points[:, 1])
        status, (a, b), corners_px, visible = _corners_from_edges(
            x, y, kept, model_xy, candidates, half, model.size[2], feature, img.camera, mask, origin, img.w, img.h)
    if status:
        raise FeatureError("image: " + _PART_ERRORS[status].format(
            name=model.name, a=a, b=b, length=model.size[0] * 1e3, width=model.size[1] * 1e3))
    return PartFeatures(corners_px, visible)


_NO_FEATURE = np.full(2, np.nan)  # the feature's normalised position not given: the kernel finds it


@numba.njit(cache=True)
def _part_kernel(words, small, blue, red, dark, shell, f, feature_n, model_xy, candidates, half, thick, camera, w,
                 h):
    """One part in one call: its coarse blob in the packed subsampled image ``small`` (subsampling ``f``) and its
    padded class masks (:func:`_subsampled_classes`, :func:`_coarse_blob`), then the silhouette of the
    full-resolution box around it in the packed image ``words`` and its outline (:func:`_silhouette`,
    :func:`_outline_quad`), then the corners from the profiles across the outline's sides (:func:`_quad_corners`).

    Returns:
        (status, (a, b), corners_px, visible, points, kept, mask, origin, feature_px, feature): status 0 or a
        _PART_ERRORS key, with the values it measured; the corners and their flags; for the caller's fallbacks,
        the edge points (pixels) by side, the part's mask and the image position of its pixel (0, 0) (status
        _NEWTON_FAILED), and the feature's pixel and normalised positions (status _FEATURE_NEWTON).
    """
    found, (x, y, bw, bh), (fx, fy) = _coarse_blob(shell, blue, red, dark, _MIN_PART_AREA_PX / f**2)
    feature_px = np.array([fx * f + f // 2, fy * f + f // 2])
    x0, y0, x1, y1 = _full_box((x, y, bw, bh), f, f + 6, w, h)
    origin = np.array([float(x0), float(y0)])
    status = 0 if found else _NO_BLOB
    if found:
        signal, padded, table_level, status = _silhouette(words, x0, y0, x1, y1, shell, small, blue[1:-1, 1:],
                                                          (x, y, bw, bh))
    else:
        signal, padded, table_level = np.empty((0, 0), np.uint8), blank_padded(0, 0), 0.0
    mask = padded[1:y1 - y0 + 1, 1:x1 - x0 + 1]
    a = 0.0
    if not status:
        quad, status, a = _outline_quad(padded, origin, w, h)
    if status:
        return (status, (a, 0.0), np.zeros((4, 2)), np.zeros(4, np.bool_), np.empty((0, 2)), np.zeros(4, np.int64),
                mask, origin, feature_px, feature_n)
    out = _quad_corners(quad, signal, origin, mask, not shell, table_level, feature_px, feature_n, model_xy,
                        candidates, half, thick, camera, w, h)
    return out[0], out[1], out[2], out[3], out[4], out[5], mask, origin, feature_px, out[7]


@numba.njit(cache=True)
def _quad_corners(quad, signal, origin, mask, inner, table_level, feature_px, feature_n, model_xy, candidates, half,
                  thick, camera, w, h):
    """Steps 3-6 of one part from its outline's quadrilateral ``quad`` (4, 2) (image pixels) and its silhouette
    ``signal`` and ``mask`` (pixel (0, 0) at ``origin``): the profiles across the sides
    (:func:`_profile_samples`), the feature's normalised position (``feature_n``, or from ``feature_px`` when
    that is NaN) and :func:`_corners_from_profiles`. Returns what :func:`_part_kernel` does."""
    counts, base, normal, profile = _profile_samples(quad, signal, origin)
    if counts[0] == 0:
        return (_PROFILES_LENGTH, (0.0, 0.0), np.zeros((4, 2)), np.zeros(4, np.bool_), np.empty((0, 2)),
                np.zeros(4, np.int64), mask, feature_n)
    feature = feature_n
    if np.isnan(feature_n[0]):
        x, y, ok = _normalized_point(feature_px[0], feature_px[1], camera)
        if not ok:
            return (_FEATURE_NEWTON, (0.0, 0.0), np.zeros((4, 2)), np.zeros(4, np.bool_), np.empty((0, 2)),
                    np.zeros(4, np.int64), mask, feature_n)
        feature = np.array([x, y])
    status, ab, corners_px, visible, points, kept = _corners_from_profiles(
        profile, base, normal, counts, inner, table_level, model_xy, candidates, half, thick, feature, camera, mask,
        origin, w, h)
    return status, ab, corners_px, visible, points, kept, mask, feature


@numba.njit(cache=True)
def _normalized_point(u, v, camera):
    """Undistorted normalised coordinates (x, y) of the pixel (u, v) by Newton's method on the radius, and
    whether it converged (else the caller takes the safeguarded solver)."""
    fx, fy, cx, cy, q1, q2 = camera
    x, y = (u - cx) / fx, (v - cy) / fy
    r_d = math.hypot(x, y)
    r = r_d
    for _ in range(8):
        s = r * r
        step = (r * (1.0 + s * (q1 + q2 * s)) - r_d) / (1.0 + s * (3.0 * q1 + 5.0 * q2 * s))
        r -= step
        if abs(step) < 1e-15:
            break
    s = r * r
    f = 1.0 + s * (q1 + q2 * s)
    return x / f, y / f, abs(r * f - r_d) <= 1e-12 and f > 0


# Statuses of :func:`_corners_from_profiles` besides those of :func:`_corners_from_edges`, and of
# :func:`_quad_corners` besides those.
_FEW_PROFILES, _NEWTON_FAILED, _PROFILES_LENGTH, _FEATURE_NEWTON = 8, 9, 10, 11


@numba.njit(cache=True)
def _corners_from_profiles(profile, base, normal, counts, inner, table_level, model_xy, candidates, half, thick,
                           feature, camera, mask, origin, w, h):
    """Steps 3-6 of one part in one call from its sampled profiles: :func:`_edge_crossings`, the edge points
    undistorted by Newton's method, then :func:`_corners_from_edges` (see both for the arguments).

    Returns:
        (status, (a, b), corners_px, visible, points, kept) as :func:`_corners_from_edges`, plus the edge points
        (pixels) and their count per side; status _FEW_PROFILES when a side has fewer than 6 clean edge
        profiles, _NEWTON_FAILED when Newton's method did not converge for every point (then the caller
        undistorts ``points`` with the safeguarded solver).
    """
    points, kept = _edge_crossings(profile, base, normal, counts, inner, table_level)
    corners_px, visible = np.zeros((4, 2)), np.zeros(4, np.bool_)
    if kept.min() < 6:
        return _FEW_PROFILES, (0.0, 0.0), corners_px, visible, points, kept
    fx, fy, cx, cy, q1, q2 = camera
    x, y, converged = _newton_undistort(points[:, 0].copy(), points[:, 1].copy(), fx, fy, cx, cy, q1, q2)
    if not converged:
        return _NEWTON_FAILED, (0.0, 0.0), corners_px, visible, points, kept
    status, ab, corners_px, visible = _corners_from_edges(x, y, kept, model_xy, candidates, half, thick, feature,
                                                          camera, mask, origin, w, h)
    return status, ab, corners_px, visible, points, kept


# What each failed check of :func:`_corners_from_edges` means (a and b: the values it measured).
_CORNER_ERRORS = {
    1: "two adjacent sides are parallel",
    2: "the {name}'s asymmetric feature is not where its geometry puts it",
    3: "the outline's corners are degenerate (coincident, collinear or at infinity)",
    4: "two adjacent sides are parallel",
    5: "the {name}'s sides do not meet in four corners",
    6: "the {name}'s outline is not the image of a {length:.0f} x {width:.0f} mm rectangle (column ratio {a:.3f}, "
       "cosine {b:.3f}): occluded?",
    7: "a side of the {name} is not straight (RMS {a:.2f} px)",
}
_PART_ERRORS = {
    **_CORNER_ERRORS,
    **_OUTLINE_ERRORS,
    _FEW_PROFILES: "a side of the {name} shows too few clean edge profiles",
    _PROFILES_LENGTH: "a side of the part is too short or too long to locate",
}


@numba.njit(cache=True)
def _corners_from_edges(x, y, counts, model_xy, candidates, half, thick, feature, camera, mask, origin, w, h):
    """Steps 4-6 of one part from its undistorted edge points (normalised, by side of its polygon): the trimmed
    line fits and their corners, the order, the side faces, the metric and straightness checks, and the corners'
    visibility.

    Args:
        x, y, counts: the edge points, side after side, ``counts`` on each.
        model_xy, candidates, half, thick: the model's (see :func:`_model_constants`) and its thickness.
        feature: the asymmetric feature's position (normalised).
        camera: (fx, fy, cx, cy, q1, q2) of the image.
        mask, origin, w, h: the part's mask, the image position of its pixel (0, 0), the image's size.

    Returns:
        (status, (a, b), corners_px, visible): status 0, or the key in _CORNER_ERRORS of the first check that
        failed, with the values it measured; the corners (4, 2) in pixels (0 where not visible) and whether
        each is visible.
    """
    fx, fy, cx, cy, q1, q2 = camera
    limit = _TRIM_PX / fx
    corners_px, visible = np.zeros((4, 2)), np.zeros(4, np.bool_)
    lines, keep = _fit_trimmed(x, y, counts, limit)
    corners_n, ok = _line_corners(lines)
    if not ok:
        return 1, (0.0, 0.0), corners_px, visible
    corners_n, perm, ok = _model_order(corners_n, model_xy, candidates, feature[0], feature[1])
    if not ok:
        return 2, (0.0, 0.0), corners_px, visible
    corners_n, lines, tx, ty, keep, status = _side_faces(
        x, y, counts, keep, perm, corners_n, model_xy, half, thick, _CORNER_CLEARANCE_PX * limit / _TRIM_PX,
        _TRANSFER_TOL_PX / fx)
    if status:
        return 2 + status, (0.0, 0.0), corners_px, visible
    # The metric test: the homography of the plane z = 0 into normalised image coordinates is lambda [r1 r2 t],
    # so its first two columns have equal lengths and are orthogonal for the true correspondence, however
    # oblique the view. A quadrilateral of another shape (the part cut by an occluder, merged with a
    # neighbour, or the wrong corners) breaks both.
    H = _homography(model_xy, corners_n)
    n1, n2 = np.linalg.norm(H[:, 0]), np.linalg.norm(H[:, 1])
    ratio, cosine = n1 / n2, (H[0, 0] * H[0, 1] + H[1, 0] * H[1, 1] + H[2, 0] * H[2, 1]) / (n1 * n2)
    if abs(ratio - 1.0) > _METRIC_RATIO_TOL or abs(cosine) > _METRIC_COS_TOL:
        return 6, (ratio, cosine), corners_px, visible
    kept, rms = _straightness(lines[np.argsort(perm)], tx, ty, keep, counts)
    rms_px = rms.max() * (_TRIM_PX / limit)
    if (kept < _MIN_INLIER_FRACTION * counts).any() or rms_px > _MAX_LINE_RMS_PX:
        return 7, (rms_px, 0.0), corners_px, visible
    for k in range(4):  # lens distortion applied
        xn, yn = corners_n[k]
        s = xn * xn + yn * yn
        f = 1.0 + s * (q1 + q2 * s)
        corners_px[k] = fx * f * xn + cx, fy * f * yn + cy
    visible = _corner_visibility(mask, origin, corners_px, w, h)
    for k in range(4):
        if not visible[k]:
            corners_px[k] = 0.0, 0.0
    return 0, (0.0, 0.0), corners_px, visible


def _find_parts(img: _Image, models) -> list[PartFeatures]:
    """Every part of ``models`` in one image, in one compiled call (:func:`_image_parts`; they share the image's
    coarse classification); a part that needs a safeguarded fallback is redone by :func:`_part_features`."""
    if not models:
        return []
    status, corners_px, visible = _image_parts(img.words, *img.classes, img.f, *_stacked_constants(tuple(models)),
                                               img.camera, img.w, img.h)
    out = []
    for k, model in enumerate(models):
        if status[k] in (_FEATURE_NEWTON, _NEWTON_FAILED):
            try:
                out.append(_part_features(img, model))
            except FeatureError:
                out.append(PartFeatures.none(4))
        else:
            out.append(PartFeatures(corners_px[k], visible[k]) if status[k] == 0 else PartFeatures.none(4))
    return out


@functools.cache
def _stacked_constants(models: tuple[PartModel, ...]):
    """:func:`_model_constants` of each model, stacked for :func:`_image_parts`: whether each is the shell, its
    feature's candidates, faces' distances and top corners, and its thickness."""
    constants = [_model_constants(model) for model in models]
    out = (np.array([model.colour == "blue" for model in models]), *(np.stack(c) for c in zip(*constants, strict=True)),
           np.array([model.size[2] for model in models], float))
    for a in out:
        a.setflags(write=False)  # shared by every call
    return out


@numba.njit(cache=True)
def _image_parts(words, small, blue, red, dark, f, shells, candidates, halves, model_xys, thicks, camera, w, h):
    """:func:`_part_kernel` for each part of one image (the stacked constants of :func:`_stacked_constants`),
    in one call. Returns each part's status, corners (pixels) and their flags."""
    n = len(shells)
    status, corners_px, visible = np.zeros(n, np.int64), np.zeros((n, 4, 2)), np.zeros((n, 4), np.bool_)
    for k in range(n):
        out = _part_kernel(words, small, blue, red, dark, shells[k], f, np.full(2, np.nan), model_xys[k],
                           candidates[k], halves[k], thicks[k], camera, w, h)
        status[k], corners_px[k], visible[k] = out[0], out[2], out[3]
    return status, corners_px, visible


@numba.njit(cache=True)
def _bottom_to_top(x, y, counts, k_block, r3):
    """Edge points carried from the image of a box's bottom plane onto that of its top plane, T = I + k r3 r3^T
    on homogeneous normalised coordinates (see :func:`_side_faces`), with one k per block of points."""
    n0, n1, n2 = r3
    tx, ty = np.empty_like(x), np.empty_like(y)
    i = 0
    for b in range(len(counts)):
        for _ in range(counts[b]):
            ks = (n0 * x[i] + n1 * y[i] + n2) * k_block[b]
            pw = 1.0 + n2 * ks
            tx[i], ty[i] = (x[i] + n0 * ks) / pw, (y[i] + n1 * ks) / pw
            i += 1
    return tx, ty


@numba.njit(cache=True)
def _within_stretch(x, y, counts, stretch):
    """1 for the points whose distance along their block's side lies within its stretch, else 0; ``stretch``
    has a row (u, v, du, dv, lo, hi) per block: the side's start, unit direction, and the stretch's ends."""
    out = np.empty(len(x))
    i = 0
    for b in range(len(counts)):
        u, v, du, dv, lo, hi = stretch[b]
        for _ in range(counts[b]):
            along = (x[i] - u) * du + (y[i] - v) * dv
            out[i] = 1.0 if lo < along < hi else 0.0
            i += 1
    return out


@numba.njit(cache=True)
def _model_order(corners_n, model_xy, candidates, fu, fv):
    """Step 5: the polygon's corners (4, 2) in the model's order, ``perm`` (the polygon side that is model side
    k, for each k), and whether the asymmetric feature, seen at (fu, fv), picks the order clearly.

    Seen from the top side the model's corners run counter-clockwise, which image axes (v down) show with a
    negative signed area; then the cyclic shift r whose homography predicts the feature nearest is chosen: the
    image corner at k + r is model corner k (and likewise for sides). The feature must lie within
    _FEATURE_MATCH_RATIO of the distance to the nearest other prediction.
    """
    q = corners_n
    area2 = (q[0, 0] * q[1, 1] + q[1, 0] * q[2, 1] + q[2, 0] * q[3, 1] + q[3, 0] * q[0, 1]) - (
        q[1, 0] * q[0, 1] + q[2, 0] * q[1, 1] + q[3, 0] * q[2, 1] + q[0, 0] * q[3, 1])
    # Reversed (corner 0 stays; side k becomes side 3 - k) when clockwise.
    order, perm = (np.array([0, 3, 2, 1]), np.array([3, 2, 1, 0])) if area2 > 0 else (np.arange(4), np.arange(4))
    q = q[order]
    H = _homography(model_xy, q)
    predictions = np.empty((4, 2))
    for i in range(4):
        x, y = candidates[i]
        w = H[2, 0] * x + H[2, 1] * y + H[2, 2]
        predictions[i] = (H[0, 0] * x + H[0, 1] * y + H[0, 2]) / w, (H[1, 0] * x + H[1, 1] * y + H[1, 2]) / w
    errors = np.sqrt((predictions[:, 0] - fu) ** 2 + (predictions[:, 1] - fv) ** 2)
    r = np.argmin(errors)
    nearest = np.inf
    for i in range(4):
        if i != r:
            du, dv = predictions[i] - predictions[r]
            nearest = min(nearest, math.hypot(du, dv))
    shift = (np.arange(4) + r) % 4
    return q[shift], perm[shift], not errors[r] > _FEATURE_MATCH_RATIO * nearest


@numba.njit(cache=True)
def _side_faces(x, y, counts, keep, perm, corners_n, model_xy, half, thick, clearance, step_limit):
    """The side-face correction of the module docstring: the edge points of the sides whose side face the camera
    sees moved from the bottom edge onto the top edge, the lines refitted, until the corners settle.

    Args:
        x, y, counts, keep: the edge points (normalised), by block of the polygon, and their fit weights.
        perm: the block that is model side k, for each k.
        corners_n: (4, 2) the corners (normalised) in the model's order.
        model_xy, half, thick: the model's corners (x, y), its faces' distances from the centre, its thickness.
        clearance: how far (normalised) beyond the image of a vertical edge points are left out.
        step_limit: the corners have settled when none moves more than this (normalised).

    Returns:
        The corners, the lines (by model side), the points moved (tx, ty), their weights (points near the
        corners left out) and a status: 0, or 1 for a degenerate plane pose, 2 for parallel adjacent sides, 3
        for corners that are not finite.
    """
    block_side = np.argsort(perm)  # the model side of each block
    tx, ty = x.copy(), y.copy()
    lines = np.zeros((4, 3))
    for iteration in range(_TRANSFER_MAX_ITER):
        # The silhouette is the bottom edge (z = -thickness) along every side whose side face the camera sees
        # (it is outside that face's plane). For the plane pose (r1 r2 r3, t) of a monocular homography, a
        # point p on the bottom plane (r3 . p = r3 . t - thick) lies below p + thick r3 on the top plane, so
        # the bottom plane's image maps onto the top plane's by T = I + k r3 r3^T, k = thick / (r3 . t - thick)
        # (on homogeneous normalised coordinates).
        R, t, ok = _plane_pose(_homography(model_xy, corners_n))
        if not ok:
            return corners_n, lines, tx, ty, keep, 1
        r1, r2, r3 = R[:, 0], R[:, 1], R[:, 2]
        # The camera's position in the part's plane frame is -R^T t: which side faces does it see?
        px = -(r1[0] * t[0] + r1[1] * t[1] + r1[2] * t[2])
        py = -(r2[0] * t[0] + r2[1] * t[1] + r2[2] * t[2])
        sees = np.array([py > half[0], -px > half[1], -py > half[2], px > half[3]])
        if not sees.any():
            tx, ty = x.copy(), y.copy()
            lines = _fit_lines(tx, ty, keep, counts)[perm]
            corners_n, ok = _line_corners(lines)
            return corners_n, lines, tx, ty, keep, 0 if ok else 2
        k = thick / (r3[0] * t[0] + r3[1] * t[1] + r3[2] * t[2] - thick)
        # The points of the sides seen move by k, the others not at all.
        tx, ty = _bottom_to_top(x, y, counts, np.where(sees, k, 0.0)[block_side], r3)
        if iteration == 0:
            # Near a corner the silhouette may turn along the box's vertical edge, whose image is as long as
            # the top and bottom corners are apart: leave out the points that close to the corners. Per model
            # side: its start corner, unit direction, and the clear stretch along it.
            rise = np.empty(4)
            for j in range(4):
                b = model_xy[j, 0] * r1 + model_xy[j, 1] * r2 + t - thick * r3  # the corner's bottom vertex
                rise[j] = math.hypot(b[0] / b[2] - corners_n[j, 0], b[1] / b[2] - corners_n[j, 1]) + clearance
            stretch = np.empty((4, 6))
            for j in range(4):
                (au, av), (bu, bv) = corners_n[j], corners_n[(j + 1) % 4]
                length = math.hypot(bu - au, bv - av)
                stretch[j] = au, av, (bu - au) / length, (bv - av) / length, rise[j], length - rise[(j + 1) % 4]
            keep = keep * _within_stretch(tx, ty, counts, stretch[block_side])
        lines = _fit_lines(tx, ty, keep, counts)[perm]
        previous = corners_n
        corners_n, ok = _line_corners(lines)
        if not ok:
            return corners_n, lines, tx, ty, keep, 2
        if not np.isfinite(corners_n).all():
            return corners_n, lines, tx, ty, keep, 3
        if np.abs(corners_n - previous).max() < step_limit:
            break
    return corners_n, lines, tx, ty, keep, 0


# --------------------------------------------------------------------------
# Dots
# --------------------------------------------------------------------------


def find_dots(image, K, dist=(0.0, 0.0), *, _img: _Image | None = None) -> PartFeatures:
    """Centroids of the eight used dots of the nine-dot target, in the order of :func:`dot_target_points`.

    Each dot is visible when it was found whole (not cut by the border or an occluder: its area agrees with
    the others') and matched to the grid. Needs the big dot and its two grid neighbours to identify the grid.

    Args:
        image: H x W x 3 (or 4) uint8 RGB image.
        K: 3x3 intrinsic matrix of the image (pixels); used to check the grid fit in undistorted coordinates.
        dist: radial distortion (q1, q2).

    Returns:
        :class:`PartFeatures` with 8 rows (pixels, distorted image).

    Raises:
        ValueError: for a malformed image, K or dist.
    """
    img = _img or _Image(image, K, dist)
    try:
        return _find_dots(img)
    except FeatureError:
        return PartFeatures.none(len(USED_DOTS))


def _find_dots(img: _Image) -> PartFeatures:
    hsv = img.small_hsv
    neutral_bright = (hsv[..., 1] < 40) & (hsv[..., 2] > 120)
    if neutral_bright.sum() < 20:
        raise FeatureError("image: no white plate")
    table_v = float(np.median(hsv[..., 2][neutral_bright]))
    # The plate renders 1.16 times as bright as the table (0.95 against 0.82 diffuse), whatever the lighting.
    plate_small = cv2.inRange(hsv, (0, 0, min(254.0, 1.075 * table_v)), (180, 40, 255))
    contours = _contours(plate_small)
    if not contours or cv2.contourArea(contours[0]) < _MIN_PART_AREA_PX / img.f**2:
        raise FeatureError("image: no white plate")
    x0, y0, x1, y1 = img.roi(cv2.boundingRect(contours[0]), img.f + 4)
    origin = np.array([x0, y0], float)
    roi = img.crop(x0, y0, x1, y1)
    grey = cv2.cvtColor(roi, cv2.COLOR_RGB2GRAY).astype(np.float32)
    plate_mask = cv2.inRange(grey, 1.075 * table_v, 255)
    plate_contours = _contours(plate_mask)
    if not plate_contours:
        raise FeatureError("image: no white plate")
    plate_fill = np.zeros_like(plate_mask)
    cv2.drawContours(plate_fill, plate_contours[:1], -1, 255, cv2.FILLED)
    plate_level = float(np.median(grey[plate_mask > 0]))
    dark_mask = cv2.inRange(grey, 0, 0.5 * plate_level) & cv2.erode(plate_fill, np.ones((3, 3), np.uint8))
    n, labels, stats, _ = cv2.connectedComponentsWithStats(dark_mask, connectivity=8)
    if n < 2:
        raise FeatureError("image: no dots on the plate")
    # Darkness weights in 0..1, summed over each dot grown by 2 px so that its blended boundary pixels count.
    dark_level = float(np.percentile(grey[dark_mask > 0], 5))
    weights = np.clip((plate_level - grey) / max(plate_level - dark_level, 1.0), 0.0, 1.0)
    grown = cv2.dilate(labels.astype(np.uint16), np.ones((5, 5), np.uint8))
    grown[plate_fill == 0] = 0
    idx = grown.ravel()
    ys, xs = np.indices(grown.shape)
    w = weights.ravel() * (idx > 0)
    mass = np.bincount(idx, weights=w, minlength=n)
    mu = np.bincount(idx, weights=w * xs.ravel(), minlength=n)
    mv = np.bincount(idx, weights=w * ys.ravel(), minlength=n)
    # Blobs cut by the border of the plate region or of the image are incomplete.
    area = stats[:, cv2.CC_STAT_AREA].astype(float)
    bx, by = stats[:, cv2.CC_STAT_LEFT], stats[:, cv2.CC_STAT_TOP]
    bw, bh = stats[:, cv2.CC_STAT_WIDTH], stats[:, cv2.CC_STAT_HEIGHT]
    gx0, gy0 = bx + x0, by + y0
    whole = (gx0 > _BORDER_PX) & (gy0 > _BORDER_PX) & (gx0 + bw < img.w - 1 - _BORDER_PX) & (
        gy0 + bh < img.h - 1 - _BORDER_PX) & (area >= 6)
    fill = area / np.maximum(bw * bh, 1)
    whole &= (fill > 0.45) & (fill < 0.95)  # a disc fills pi / 4 of its box
    blobs = [i for i in range(1, n) if whole[i] and mass[i] > 0]
    if len(blobs) < 5:
        raise FeatureError("image: fewer than 5 whole dots")
    uv = np.array([[mu[i] / mass[i], mv[i] / mass[i]] for i in blobs]) + origin
    size = mass[blobs]
    return _identify_dots(img, uv, size)


def _identify_dots(img: _Image, uv: np.ndarray, size: np.ndarray) -> PartFeatures:
    order = np.argsort(size)[::-1]
    big = int(order[0])
    others = np.delete(np.arange(len(uv)), big)
    # The big dot has (18/12)^2 = 2.25 times the area of the others.
    if size[big] < 1.6 * np.median(size[others]):
        raise FeatureError("image: the big dot of the target is not visible")
    xy = img.normalized(uv)
    d = np.linalg.norm(xy[others] - xy[big], axis=1)
    n1, n2 = others[np.argsort(d)[:2]]
    # Grid neighbours of the big dot (+p, +p): A at (0, +p) and B at (+p, 0). Seen from the front the model's
    # turn from A to B (positive) shows with a negative cross product in image axes.
    a, b = xy[n1] - xy[big], xy[n2] - xy[big]
    if a[0] * b[1] - a[1] * b[0] > 0:
        n1, n2 = n2, n1
    grid = parts.dot_centers()[:, :2]
    model_xy = grid / parts.DOT_PITCH  # in pitches
    src = model_xy[[_BIG_DOT, 7, 5]]
    dst = xy[[big, n1, n2]]
    # Affine guess from the three, then a homography from every dot matched to it.
    A = np.linalg.solve(np.column_stack((src, np.ones(3))), dst)
    predicted = np.column_stack((model_xy, np.ones(9))) @ A
    pitch = 0.5 * (np.linalg.norm(dst[1] - dst[0]) + np.linalg.norm(dst[2] - dst[0]))
    match = np.full(9, -1)
    for _ in range(2):
        dist = np.linalg.norm(predicted[:, None, :] - xy[None, :, :], axis=2)
        match = np.where(dist.min(axis=1) < 0.3 * pitch, dist.argmin(axis=1), -1)
        if len(set(match[match >= 0])) != (match >= 0).sum():
            raise FeatureError("image: the dots do not form the target's grid")
        found = match >= 0
        if found.sum() < 4:
            raise FeatureError("image: fewer than 4 dots of the target's grid")
        try:  # the DLT of calibration (Zhang's first step), without its refinement
            H = estimate_homography(model_xy[found], xy[match[found]], refine=False, name="dots")
        except CalibrationError as e:
            raise FeatureError(f"image: the dots do not form the target's grid ({e})") from None
        predicted = _apply(H, model_xy)
    residual = np.linalg.norm(predicted - np.where(match[:, None] >= 0, xy[np.maximum(match, 0)], predicted), axis=1)
    scale = float(img.K[0, 0])
    ok = (match >= 0) & (residual * scale < 1.5)
    if match[_BIG_DOT] != big or not ok[_BIG_DOT]:
        raise FeatureError("image: the big dot does not fit the grid")
    # A partly hidden dot is smaller than the others: flag it.
    used = np.array(USED_DOTS)
    sizes = np.where(ok[used], size[np.maximum(match[used], 0)], np.nan)
    typical = np.nanmedian(sizes) if np.isfinite(sizes).any() else np.nan
    visible = ok[used] & (np.abs(np.nan_to_num(sizes / typical, nan=0.0) - 1.0) < 0.35)
    out = np.where(visible[:, None], uv[np.maximum(match[used], 0)], 0.0)
    return PartFeatures(out, visible)


def find_features(image, K, dist=(0.0, 0.0), targets=("shell", "phone")) -> dict[str, PartFeatures]:
    """Every requested target in one image, sharing the coarse classification.

    Args:
        image: H x W x 3 (or 4) uint8 RGB image.
        K: 3x3 intrinsic matrix (pixels).
        dist: radial distortion (q1, q2).
        targets: names among "shell", "phone" (4 corners each) and "dots" (8 dot centroids).

    Returns:
        A dict from target name to :class:`PartFeatures`.
    """
    img = _Image(image, K, dist)
    for name in targets:
        if name != "dots" and name not in PART_MODELS:
            raise ValueError(f"targets: unknown target {name!r} (known: shell, phone, dots)")
    names = [name for name in targets if name in PART_MODELS]
    out = dict(zip(names, _find_parts(img, [PART_MODELS[name] for name in names]), strict=True))
    if "dots" in targets:
        out["dots"] = find_dots(None, K, dist, _img=img)
    return {name: out[name] for name in targets}
