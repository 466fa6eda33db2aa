"""Image features: ordered outline corners of the back shell and the phone body, and the nine-dot target.

Pure numpy/OpenCV; no Drake. Pixels follow OpenCV (the centre of the top-left pixel is (0, 0)); the images
are RGB (or RGBA) uint8 as the cameras render them, lens-distorted by (q1, q2). Part frames and corner order
are those of :mod:`eyehand.vision.parts`: corners (+x, +y), (-x, +y), (-x, -y), (+x, -y) of the top face.

How a part is found (:func:`find_part_corners`)
    1. Coarse: the image is subsampled (to about 160 px wide) and classified by hue, saturation and value,
       which do not depend on how brightly the headlight of the renderer lights a face: the shell's top face
       is saturated blue, the phone body is dark and neutral with a saturated red marker. The blob of the
       part (for the phone: the dark blob around a red marker) gives a region of interest.
    2. Full resolution, inside the region: the blob's outline, its convex hull and a 4-vertex polygon.
    3. Sub-pixel edges: profiles across each side (every pixel along the middle 80 %, 0.25 px steps across)
       locate where the signal crosses half-way between its inside and outside levels. Rendering and optics
       mix colours at an edge in proportion to coverage, so that crossing is the edge.
    4. Lines are fitted to the undistorted edge points (distortion bends straight edges), with outliers
       trimmed, and intersected; the corners are distorted back into the image.
    5. Order: the corners are put counter-clockwise as seen from the part's top side, then the cyclic shift
       that maps the asymmetric feature (the shell's black camera window, the phone's red marker) where the
       part's geometry puts it is chosen by a plane homography.

Side faces
    Seen obliquely, a part's side faces show as a band outside some top-face edges; the task needs the top
    face. The renderer's headlight lights a face by the cosine between its normal and the optical axis, so
    side faces look dark. The shell's signal is the colour distance to its (measured) top colour: dark side
    and grey table are about equally far from blue (about 199 and 198 grey levels in the built-in scenes), so
    the half-way crossing is the top-face edge whatever the band's width. The phone's top face is itself dark
    grey, nearly the colour of its sides (30 against 5 grey levels): between them a blurred narrow band
    cannot be told from a mixture of top and table. So the phone is measured by its silhouette against the
    table (high contrast), and the model fixes the rest: a monocular pose of the silhouette says which side
    faces the camera sees; along those sides the silhouette is the bottom edge (z = -thickness), and its edge
    points are carried onto the top face's plane by the plane-to-plane homography of that pose before the
    lines are refitted (twice). An error in that rough pose moves the transferred points by only
    thickness / depth times as much.

Visibility
    A part touching the image border, not four-sided, with poorly fitting sides, or without its asymmetric
    feature is not visible (every flag false, coordinates zero). A corner whose neighbourhood inside the part
    is not the part's colour (an occluder over it) is flagged not visible on its own; the other corners, fitted
    on unoccluded edges, stay valid. Not-visible coordinates are always reported as 0, never as a guess.

Dots (:func:`find_dots`)
    Seed 001's target: nine black dots on a white plate, of which eight are used. The dot at (+pitch,
    +pitch) is larger; it fixes the orientation and is the one left out, so the eight used dots are alike
    (same size, same perspective bias of their centroids). Each centroid is the darkness-weighted centre of
    area of the dot, sub-pixel through the anti-aliased boundary pixels. Dots are identified by the big dot,
    its two grid neighbours (an affine guess of the grid), then a homography through every matched dot.
"""

from __future__ import annotations

import dataclasses as dc

import cv2
import numpy as np

from eyehand.vision import parts
from eyehand.vision.camera_model import distort_normalized, pixels_to_normalized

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
    "color_mask",
    "quad_corners",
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
# Edge profiles: half-length across the edge (px), step (px), and the inner/outer stretches averaged for the
# two levels (samples). The 4-vertex polygon is within about 1 px of the edges, so 3 px leave margin.
_PROFILE_REACH_PX = 3.0
_PROFILE_STEP_PX = 0.25
_LEVEL_SAMPLES = 3
# A profile needs this contrast (signal units, grey levels) between its two levels to locate an edge.
_MIN_CONTRAST = 60.0
# Line fits: points further than this from the line (px) are trimmed; a side needs this fraction of its
# profiles as inliers and an RMS residual below _MAX_LINE_RMS_PX. Aliased (point-sampled) rendering makes
# staircase edges whose residuals are uniform in +-0.5 px (RMS 0.29 px).
_TRIM_PX = 0.8
_MIN_INLIER_FRACTION = 0.6
_MAX_LINE_RMS_PX = 0.6
# Per-corner occlusion test: points this far (px) inside the corner along each of its sides must be the part.
_CORNER_PROBE_PX = (2.0, 4.0, 6.0)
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


def _blue(hsv: np.ndarray) -> np.ndarray:
    # The shell renders at (38, 101, 214): H 109, S 210. Its side faces are as blue but dark (V < 60 head-on).
    return cv2.inRange(hsv, (95, 90, 60), (130, 255, 255))


def _red(hsv: np.ndarray) -> np.ndarray:
    # The marker renders at (200, 25, 25): H 0, S 222. The arm's orange (237, 115, 13) has H 13.
    return cv2.inRange(hsv, (0, 150, 80), (8, 255, 255)) | cv2.inRange(hsv, (172, 150, 80), (180, 255, 255))


def _dark(hsv: np.ndarray) -> np.ndarray:
    # The phone's top renders at V 35 and its sides at V 6; the table at V 206.
    return cv2.inRange(hsv, (0, 0, 0), (180, 255, 100))


def _rgb(image: np.ndarray, name: str = "image") -> np.ndarray:
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] not in (3, 4) or image.dtype != np.uint8:
        raise ValueError(f"{name}: expected an H x W x 3 or 4 uint8 image (got shape {image.shape}, "
                         f"dtype {image.dtype})")
    if image.shape[0] < 16 or image.shape[1] < 16:
        raise ValueError(f"{name}: image too small ({image.shape[1]} x {image.shape[0]} pixels)")
    return image[..., :3]


class _Image:
    """One image and what every detector shares: the RGB view, the subsampled image and its HSV."""

    def __init__(self, image, K, dist):
        self.rgb = _rgb(image)
        self.h, self.w = self.rgb.shape[:2]
        self.K = np.asarray(K, float)
        if self.K.shape != (3, 3):
            raise ValueError(f"K: must be 3x3, got shape {self.K.shape}")
        self.dist = tuple(float(q) for q in dist)
        if len(self.dist) != 2:
            raise ValueError(f"dist: must be (q1, q2), got {dist!r}")
        self.f = max(1, self.w // _COARSE_WIDTH)
        o = self.f // 2
        self.small = np.ascontiguousarray(self.rgb[o::self.f, o::self.f])
        self.small_hsv = cv2.cvtColor(self.small, cv2.COLOR_RGB2HSV)
        self._offset = o

    def to_full(self, xy_small: np.ndarray) -> np.ndarray:
        return xy_small * self.f + self._offset

    def roi(self, contour_small: np.ndarray, margin: int):
        """(x0, y0, x1, y1) full-resolution box around a coarse contour, clipped to the image."""
        x, y, w, h = cv2.boundingRect(contour_small)
        x0 = max(0, x * self.f + self._offset - margin)
        y0 = max(0, y * self.f + self._offset - margin)
        x1 = min(self.w, (x + w - 1) * self.f + self._offset + margin + 1)
        y1 = min(self.h, (y + h - 1) * self.f + self._offset + margin + 1)
        return x0, y0, x1, y1

    def normalized(self, uv: np.ndarray) -> np.ndarray:
        return pixels_to_normalized(uv, self.K, self.dist)

    def pixels(self, xy: np.ndarray) -> np.ndarray:
        xy_d = distort_normalized(xy, *self.dist)
        return xy_d * [self.K[0, 0], self.K[1, 1]] + [self.K[0, 2], self.K[1, 2]]


def _contours(mask: np.ndarray):
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    return sorted(contours, key=cv2.contourArea, reverse=True)


# --------------------------------------------------------------------------
# Geometry helpers
# --------------------------------------------------------------------------


def _fit_line(xy: np.ndarray) -> np.ndarray:
    """Total least squares line n . x = c through ``xy``, as (nx, ny, c) with |n| = 1."""
    mean = xy.mean(axis=0)
    _, _, vt = np.linalg.svd(xy - mean, full_matrices=False)
    n = vt[-1]
    return np.array([n[0], n[1], n @ mean])


def _robust_line(xy: np.ndarray, scale: float):
    """Line through ``xy`` (normalised coordinates) with points further than _TRIM_PX (via ``scale``, pixels
    per normalised unit) trimmed twice; returns (line, inlier mask, RMS residual in pixels)."""
    keep = np.ones(len(xy), bool)
    line = _fit_line(xy)
    for _ in range(2):
        r = (xy @ line[:2] - line[2]) * scale
        sigma = 1.4826 * np.median(np.abs(r[keep] - np.median(r[keep])))
        keep = np.abs(r) <= max(_TRIM_PX, 3.0 * sigma)
        if keep.sum() < 2:
            break
        line = _fit_line(xy[keep])
    r = (xy[keep] @ line[:2] - line[2]) * scale
    return line, keep, float(np.sqrt(np.mean(r * r))) if len(r) else np.inf


def _intersect(l1: np.ndarray, l2: np.ndarray) -> np.ndarray:
    A = np.array([l1[:2], l2[:2]])
    det = np.linalg.det(A)
    if abs(det) < 1e-9:
        raise FeatureError("image: two adjacent sides are parallel")
    return np.linalg.solve(A, [l1[2], l2[2]])


def _signed_area(q: np.ndarray) -> float:
    x, y = q[:, 0], q[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _homography(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """3x3 H with dst ~ H src, from N >= 4 point pairs (DLT on Hartley-normalised points)."""

    def normaliser(p):
        c = p.mean(axis=0)
        s = np.sqrt(2.0) / max(np.mean(np.linalg.norm(p - c, axis=1)), 1e-300)
        return np.array([[s, 0, -s * c[0]], [0, s, -s * c[1]], [0, 0, 1.0]])

    Ts, Td = normaliser(src), normaliser(dst)
    s = src @ Ts[:2, :2].T + Ts[:2, 2]
    d = dst @ Td[:2, :2].T + Td[:2, 2]
    n = len(s)
    A = np.zeros((2 * n, 9))
    A[0::2, 0:2], A[0::2, 2] = s, 1.0
    A[0::2, 6:8], A[0::2, 8] = -d[:, :1] * s, -d[:, 0]
    A[1::2, 3:5], A[1::2, 5] = s, 1.0
    A[1::2, 6:8], A[1::2, 8] = -d[:, 1:] * s, -d[:, 1]
    _, _, vt = np.linalg.svd(A)
    H = np.linalg.inv(Td) @ vt[-1].reshape(3, 3) @ Ts
    return H / H[2, 2] if abs(H[2, 2]) > 1e-300 else H


def _apply(H: np.ndarray, xy: np.ndarray) -> np.ndarray:
    p = np.column_stack((xy, np.ones(len(xy)))) @ H.T
    return p[:, :2] / p[:, 2:3]


def _pose_from_homography(H: np.ndarray):
    """(R, t) of a plane z = 0 from its homography to normalised image coordinates (in front of the camera)."""
    h1, h2, h3 = H[:, 0], H[:, 1], H[:, 2]
    lam = 2.0 / (np.linalg.norm(h1) + np.linalg.norm(h2))
    if h3[2] * lam < 0:
        lam = -lam
    r1, r2, t = lam * h1, lam * h2, lam * h3
    U, _, Vt = np.linalg.svd(np.column_stack((r1, r2, np.cross(r1, r2))))
    R = U @ np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))]) @ Vt
    return R, t


# --------------------------------------------------------------------------
# Parts
# --------------------------------------------------------------------------


def _edge_profiles(img: _Image, roi_float: np.ndarray, origin: np.ndarray, a: np.ndarray, b: np.ndarray,
                   centre: np.ndarray):
    """Sample positions (n, 2, full-res pixels) along side a-b, its outward normal and the colour profiles
    (n, m, 3) across it, sampled from the float ROI image."""
    d = b - a
    length = float(np.linalg.norm(d))
    direction = d / length
    normal = np.array([direction[1], -direction[0]])
    if normal @ (0.5 * (a + b) - centre) < 0:
        normal = -normal
    margin = max(_PROFILE_REACH_PX + 2.0, 0.1 * length)
    n = int(length - 2 * margin)
    if n < 6:
        raise FeatureError("image: a side of the part is too short to locate")
    ts = margin + np.arange(n) + 0.5 * (length - 2 * margin - (n - 1))
    offsets = np.arange(-_PROFILE_REACH_PX, _PROFILE_REACH_PX + 1e-9, _PROFILE_STEP_PX)
    base = a + ts[:, None] * direction
    samples = base[:, None, :] + offsets[None, :, None] * normal - origin
    profile = cv2.remap(roi_float, samples[..., 0].astype(np.float32), samples[..., 1].astype(np.float32),
                        cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return base, normal, offsets, profile


def _crossings(signal: np.ndarray, offsets: np.ndarray):
    """Per profile (rows of ``signal``, rising outwards), the offset where it first crosses half-way between
    its inner and outer levels, and which profiles have an edge."""
    k = _LEVEL_SAMPLES
    inside = signal[:, :k].mean(axis=1)
    outside = signal[:, -k:].mean(axis=1)
    half = 0.5 * (inside + outside)
    above = signal >= half[:, None]
    j = np.argmax(above, axis=1)
    ok = (outside - inside >= _MIN_CONTRAST) & (j > 0)
    # The crossing must be a clean step: above the half level from there out to the end of the profile.
    clean = np.cumsum(~above[:, ::-1], axis=1)[:, ::-1]  # not-above count from each sample outwards
    rows = np.arange(len(signal))
    ok &= clean[rows, j] == 0
    j = np.maximum(j, 1)
    f0, f1 = signal[rows, j - 1], signal[rows, j]
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = np.where(f1 > f0, (half - f0) / (f1 - f0), 0.5)
    s = offsets[j - 1] + (offsets[1] - offsets[0]) * np.clip(frac, 0.0, 1.0)
    return s, ok


def _quad_polygon(mask_roi: np.ndarray, origin: np.ndarray):
    """The 4-vertex polygon (full-res pixels) and contour area of the largest blob in a ROI mask."""
    contours = _contours(mask_roi)
    if not contours:
        raise FeatureError("image: the part's blob vanished at full resolution")
    contour = contours[0]
    area = cv2.contourArea(contour)
    hull = cv2.convexHull(contour)
    perimeter = cv2.arcLength(hull, True)
    for eps in (0.01, 0.02, 0.03, 0.04):
        approx = cv2.approxPolyDP(hull, eps * perimeter, True)
        if len(approx) <= 4:
            break
    if len(approx) != 4:
        raise FeatureError(f"image: the part's outline has {len(approx)} sides, not 4 (occluded?)")
    return approx.reshape(4, 2).astype(float) + origin, area, contour


def _side_lines(img: _Image, xy_sides, scale: float):
    lines = []
    for xy in xy_sides:
        line, keep, rms = _robust_line(xy, scale)
        if keep.mean() < _MIN_INLIER_FRACTION or rms > _MAX_LINE_RMS_PX:
            raise FeatureError(f"image: a side is not straight (RMS {rms:.2f} px, {keep.mean():.0%} inliers)")
        lines.append(line)
    return lines


def _corners_from_lines(lines) -> np.ndarray:
    """Corner k is where side k-1 (ending at it) meets side k (starting at it)."""
    return np.array([_intersect(lines[k - 1], lines[k]) for k in range(4)])


def _order_by_feature(img: _Image, corners_n: np.ndarray, feature_n: np.ndarray, model: PartModel):
    """The cyclic shift r such that corners_n[(k + r) % 4] is model corner k (corners_n already in the model's
    rotational sense), by where each shift's homography puts the asymmetric feature."""
    model_xy = model.corners[:, :2]
    predictions = []
    for r in range(4):
        H = _homography(model_xy, np.roll(corners_n, -r, axis=0))
        predictions.append(_apply(H, np.asarray([model.feature_xy], float))[0])
    predictions = np.array(predictions)
    errors = np.linalg.norm(predictions - feature_n, axis=1)
    best = int(np.argmin(errors))
    others = np.linalg.norm(np.delete(predictions, best, axis=0) - predictions[best], axis=1).min()
    if errors[best] > _FEATURE_MATCH_RATIO * others:
        raise FeatureError(f"image: the {model.name}'s asymmetric feature is not where its geometry puts it")
    return best


def _feature_centroid(img: _Image, roi_rgb: np.ndarray, roi_hsv: np.ndarray, origin: np.ndarray,
                      quad_px: np.ndarray, model: PartModel) -> np.ndarray:
    """Centroid (full-res pixels) of the asymmetric feature inside the part's (slightly shrunk) quad."""
    if model.feature_colour == "red":
        mask = _red(roi_hsv)
    else:
        grey = cv2.cvtColor(roi_rgb, cv2.COLOR_RGB2GRAY)
        mask = cv2.inRange(grey, 0, 60)  # the window renders at 5, the blue top at grey 90
    centre = quad_px.mean(axis=0)
    shrunk = centre + 0.85 * (quad_px - centre) - origin
    inside = np.zeros_like(mask)
    cv2.fillConvexPoly(inside, np.round(shrunk).astype(np.int32), 255)
    mask &= inside
    m = cv2.moments(mask, binaryImage=True)
    if m["m00"] < 6:
        raise FeatureError(f"image: the {model.name}'s asymmetric feature is not visible")
    return np.array([m["m10"] / m["m00"], m["m01"] / m["m00"]]) + origin


def _corner_visibility(part_mask: np.ndarray, origin: np.ndarray, corners_px: np.ndarray, w: int,
                       h: int) -> np.ndarray:
    """Corner k is visible when it lies inside the image and probes just inside it, along both of its sides,
    fall on the part's colour."""
    visible = np.zeros(4, bool)
    mh, mw = part_mask.shape
    for k in range(4):
        c = corners_px[k]
        if not (_BORDER_PX <= c[0] <= w - 1 - _BORDER_PX and _BORDER_PX <= c[1] <= h - 1 - _BORDER_PX):
            continue
        e1 = corners_px[(k + 1) % 4] - c
        e2 = corners_px[(k - 1) % 4] - c
        e1 /= np.linalg.norm(e1)
        e2 /= np.linalg.norm(e2)
        probes = np.array([c + s * e1 + t * e2 for s in _CORNER_PROBE_PX for t in _CORNER_PROBE_PX]) - origin
        ij = np.round(probes).astype(int)
        inside = (ij[:, 0] >= 0) & (ij[:, 0] < mw) & (ij[:, 1] >= 0) & (ij[:, 1] < mh)
        if inside.all() and (part_mask[ij[:, 1], ij[:, 0]] > 0).all():
            visible[k] = True
    return visible


def _coarse_part_blob(img: _Image, model: PartModel):
    """The part's contour in the subsampled image, or None."""
    min_area = _MIN_PART_AREA_PX / img.f**2
    if model.colour == "blue":
        contours = _contours(_blue(img.small_hsv))
        return contours[0] if contours and cv2.contourArea(contours[0]) >= min_area else None
    reds = [c for c in _contours(_red(img.small_hsv)) if cv2.contourArea(c) >= 1]
    if not reds:
        return None
    for contour in _contours(_dark(img.small_hsv)):
        if cv2.contourArea(contour) < min_area:
            break
        for red in reds:
            m = cv2.moments(red)
            if m["m00"] > 0:
                p = (m["m10"] / m["m00"], m["m01"] / m["m00"])
            else:
                p = tuple(float(v) for v in red.reshape(-1, 2)[0])
            if cv2.pointPolygonTest(contour, p, False) >= 0:
                return contour
    return None


def _transfer_bottom_to_top(lines_xy, corners_n: np.ndarray, model: PartModel):
    """For each side whose side face the camera sees, carry its silhouette points (the bottom edge) onto the
    top face's plane; returns the new point lists and the monocular pose used."""
    H = _homography(model.corners[:, :2], corners_n)
    R, t = _pose_from_homography(H)
    p_PC = -R.T @ t  # camera position in the part frame
    hx, hy, thickness = 0.5 * model.size[0], 0.5 * model.size[1], model.size[2]
    # Side k joins corner k to corner k+1: +y, -x, -y, +x faces; a point on each and its outward normal.
    faces = [((0.0, hy), (0.0, 1.0)), ((-hx, 0.0), (-1.0, 0.0)), ((0.0, -hy), (0.0, -1.0)),
             ((hx, 0.0), (1.0, 0.0))]
    H_top = np.column_stack((R[:, 0], R[:, 1], t))
    H_bottom = np.column_stack((R[:, 0], R[:, 1], t - thickness * R[:, 2]))
    transfer = H_top @ np.linalg.inv(H_bottom)
    out = []
    for (point, normal), xy in zip(faces, lines_xy, strict=True):
        sees_side = normal[0] * (p_PC[0] - point[0]) + normal[1] * (p_PC[1] - point[1]) > 0
        out.append(_apply(transfer, xy) if sees_side else xy)
    return out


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
    try:
        return _find_part(img, model)
    except FeatureError:
        return PartFeatures.none(4)


def _find_part(img: _Image, model: PartModel) -> PartFeatures:
    coarse = _coarse_part_blob(img, model)
    if coarse is None:
        raise FeatureError(f"image: no {model.name} found")
    x0, y0, x1, y1 = img.roi(coarse, img.f + 6)
    origin = np.array([x0, y0], float)
    roi = img.rgb[y0:y1, x0:x1]
    roi_rgb = np.ascontiguousarray(roi)
    roi_hsv = cv2.cvtColor(roi_rgb, cv2.COLOR_RGB2HSV)
    roi_float = roi_rgb.astype(np.float32)

    if model.colour == "blue":
        # Top colour as rendered: the median of the coarse blob's saturated-blue pixels.
        blue_small = _blue(img.small_hsv)
        top = np.median(img.small[blue_small > 0], axis=0).astype(np.float32)
        diff = np.abs(roi_float - top)
        mask = ((diff.max(axis=2) < 50.0) * 255).astype(np.uint8)
    else:
        grey = cv2.cvtColor(roi_rgb, cv2.COLOR_RGB2GRAY)
        mask = cv2.inRange(grey, 0, 110)  # the phone (top 30, sides 5) against the table at 205
    quad, area, contour = _quad_polygon(mask, origin)
    pts = contour.reshape(-1, 2) + origin
    if (pts.min(axis=0) < _BORDER_PX).any() or (pts[:, 0] > img.w - 1 - _BORDER_PX).any() or (
            pts[:, 1] > img.h - 1 - _BORDER_PX).any():
        raise FeatureError(f"image: the {model.name} touches the image border (partly out of view)")
    if area < _MIN_PART_AREA_PX:
        raise FeatureError(f"image: the {model.name} is too small ({area:.0f} px^2)")

    centre = quad.mean(axis=0)
    scale = float(img.K[0, 0])
    sides_xy = []
    for k in range(4):
        base, normal, offsets, profile = _edge_profiles(img, roi_float, origin, quad[k], quad[(k + 1) % 4], centre)
        if model.colour == "blue":
            signal = np.sqrt(((profile - top) ** 2).sum(axis=2))
        else:
            signal = profile.mean(axis=2)
        s, ok = _crossings(signal, offsets)
        if ok.sum() < 6 or ok.mean() < _MIN_INLIER_FRACTION:
            raise FeatureError(f"image: a side of the {model.name} shows too little contrast")
        edge = base[ok] + s[ok, None] * normal
        sides_xy.append(img.normalized(edge))
    lines = _side_lines(img, sides_xy, scale)
    corners_n = _corners_from_lines(lines)
    if _signed_area(corners_n) > 0:
        # Seen from the top side the model's corners run counter-clockwise, which image axes (v down) show
        # with a negative signed area: reverse the order (corner 0 stays, sides re-paired).
        corners_n = corners_n[[0, 3, 2, 1]]
        sides_xy = [sides_xy[3], sides_xy[2], sides_xy[1], sides_xy[0]]
    feature_px = _feature_centroid(img, roi_rgb, roi_hsv, origin, img.pixels(corners_n), model)
    r = _order_by_feature(img, corners_n, img.normalized(feature_px[None])[0], model)
    corners_n = np.roll(corners_n, -r, axis=0)
    sides_xy = sides_xy[r:] + sides_xy[:r]

    if model.edges == "silhouette":
        for _ in range(2):
            lines = _side_lines(img, _transfer_bottom_to_top(sides_xy, corners_n, model), scale)
            corners_n = _corners_from_lines(lines)
    corners_px = img.pixels(corners_n)
    visible = _corner_visibility(mask, origin, corners_px, img.w, img.h)
    uv = np.where(visible[:, None], corners_px, 0.0)
    return PartFeatures(uv, visible)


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
    x0, y0, x1, y1 = img.roi(contours[0], img.f + 4)
    origin = np.array([x0, y0], float)
    roi = np.ascontiguousarray(img.rgb[y0:y1, x0:x1])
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
        H = _homography(model_xy[found], xy[match[found]])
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
    out = {}
    for name in targets:
        if name == "dots":
            out[name] = find_dots(None, K, dist, _img=img)
        elif name in PART_MODELS:
            out[name] = find_part_corners(None, PART_MODELS[name], K, dist, _img=img)
        else:
            raise ValueError(f"targets: unknown target {name!r} (known: shell, phone, dots)")
    return out


# --------------------------------------------------------------------------
# The first outline-corner finder, kept for the camera-model test (tests/diagrams/test_cell.py)
# --------------------------------------------------------------------------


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
    to sub-pixel precision on the image of colour distance to ``rgb``, where it crosses half its outside level;
    the edge points are undistorted, a line is fitted to each side, and the intersections are distorted back.
    Corners come in the contour's order (counter-clockwise on screen, starting anywhere); :func:`find_part_corners`
    is the detector that orders them and checks visibility.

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
        edge = _legacy_edge_points(distance, a, b, centre)
        lines.append(_fit_line(pixels_to_normalized(edge, K, dist)))
    corners_n = np.array([_intersect(lines[k - 1], lines[k]) for k in range(4)])
    return distort_normalized(corners_n, *dist) * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]]


def _legacy_edge_points(distance: np.ndarray, a: np.ndarray, b: np.ndarray, centre: np.ndarray,
                        reach_px: float = 4.0, step_px: float = 0.125) -> np.ndarray:
    """Sub-pixel points of the edge near segment a-b: half-level crossings of ``distance`` along the normal."""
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
