"""The back shell's servo marks: four dark-blue discs near its corners, found and ordered in one image.

Pure numpy/OpenCV; no Drake. The closed-loop place (seed 000's look-and-move) servos on these marks because
they stay in view while the shell is carried: the cup covers the shell's centre, the arm often hides the middle
of an edge, and on the phone the shell's outline merges with the phone's, but the marks near the corners show.

How (:func:`find_shell_marks`)
    1. The shell's top face: pixels of saturated blue hue whose brightness is at least 0.6 of the brightest
       blue (the renderer's headlight shades a flat face uniformly; side faces and the marks are darker). The
       largest such region, filled, is the top face as seen, occlusions included.
    2. Holes in it: each connected hole of the right size whose pixels are blue is a mark candidate; the
       largest dark hole is the camera window (the asymmetric feature).
    3. Sub-pixel centre: the centroid of the hole weighted by its darkness against the top face, over a window
       a few pixels wider than the hole (mixed pixels at the rim count in proportion).
    4. Order: each assignment of 3 or 4 candidates to the model's marks gives an affine map from the shell's
       top face to the image (least squares); the assignment that predicts the window where it is, with a small
       fit residual, wins. Where the window is not seen whole (an arm cutting into the face opens it), the two
       through-holes take its place: both must be predicted at openings of the face (their 180-degree turn
       is not, as they sit off the shell's centre line). Marks without a candidate are reported not visible.
       Fewer than three marks, or neither the window nor two openings, means no marks at all (all not
       visible): an order that cannot be checked is not reported.
"""

from __future__ import annotations

import dataclasses as dc
import itertools

import cv2
import numba
import numpy as np

from eyehand.vision import parts
from eyehand.vision.features.detect import FeatureError, PartFeatures

_TOP_BRIGHTNESS = 0.6  # of the brightest blue: brighter is the top face; darker are side faces and marks
_MIN_SATURATION = 110  # OpenCV's 0..255 saturation for "saturated blue"
_HUE_RANGE = (95, 130)  # OpenCV's 0..180 hue for blue
_MIN_TOP_AREA_PX = 400
_MARK_AREA_RANGE = (0.35, 3.0)  # of the area the disc would have at the shell's apparent scale
_WINDOW_TOL = 0.35  # predicted window position: error allowed, as a fraction of the mark spacing (short side)
_MAX_FIT_RESIDUAL = 0.08  # affine fit residual allowed, as a fraction of the short mark spacing
_LIGHT = 0.5  # of the top face's brightness: a hole lighter than this shows the table (the window is black)


def image_hsv(image: np.ndarray) -> np.ndarray:
    """The image's HSV (OpenCV's ranges), once for :func:`find_shell_marks` and :func:`find_cup` together.

    Raises:
        FeatureError: the image is not an H x W x 3 (or 4) uint8 RGB array.
    """
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] not in (3, 4) or image.dtype != np.uint8:
        raise FeatureError(f"image: expected an H x W x 3 (or 4) uint8 RGB array (got {image.dtype} {image.shape})")
    # (An RGBA image is converted in place: the conversion reads its first three channels.)
    rgb = image if image.shape[2] == 4 and image.flags.c_contiguous else np.ascontiguousarray(image[..., :3])
    return cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)


def find_shell_marks(image: np.ndarray | None, *, hsv: np.ndarray | None = None) -> PartFeatures:
    """The shell's four servo marks in an RGB image, ordered as :func:`eyehand.vision.parts.shell_marks`.

    Args:
        image: H x W x 3 (or 4) uint8 RGB, as the cameras render it (pixel coordinates are those of this
            image: lens distortion is not removed here); or None with ``hsv``.
        hsv: the image's :func:`image_hsv`, when the caller has it already (the cup uses it too).

    Returns:
        PartFeatures with 4 rows of (u, v) pixels (OpenCV's convention: the centre of the top-left pixel is
        (0, 0)) and their visibility.

    Raises:
        FeatureError: the image is not an H x W x 3/4 uint8 array.
    """
    hsv = image_hsv(image) if hsv is None else hsv
    face = _top_face(hsv)
    if face is None:
        return PartFeatures.none(4)
    y, x = face.origin
    v = hsv[y:y + face.mask.shape[0], x:x + face.mask.shape[1], 2]
    blue = (_classes(hsv)[0][y:y + face.mask.shape[0], x:x + face.mask.shape[1]] & _BLUE) > 0
    # The disc's expected area at the shell's apparent scale: the face's area in px per m^2 of top face.
    px_per_m2 = face.area / (parts.SHELL_SIZE[0] * parts.SHELL_SIZE[1])
    disc_px = px_per_m2 * np.pi * (parts.SHELL_MARK_DIAMETER / 2) ** 2
    marks, window, window_area, openings = [], None, 0, []
    for i in range(1, len(face.hole_stats)):
        x0, y0, w, hh, area = face.hole_stats[i]
        member = face.holes[y0:y0 + hh, x0:x0 + w] == i
        is_blue = np.mean(blue[y0:y0 + hh, x0:x0 + w][member]) > 0.5
        if is_blue and _MARK_AREA_RANGE[0] * disc_px <= area <= _MARK_AREA_RANGE[1] * disc_px:
            marks.append(_weighted_centre(v, face, x0, y0, w, hh))
            continue
        if is_blue:
            continue
        # Not blue: the window (dark), a through-hole (dark over the phone, light over the table) or the cup.
        box = face.holes[y0:y0 + hh, x0:x0 + w] == i
        ys, xs = np.nonzero(box)
        openings.append(np.array([x + x0 + xs.mean(), y + y0 + ys.mean()]))
        if area > window_area and np.median(v[y0:y0 + hh, x0:x0 + w][member]) < 0.4 * face.v_top:
            window, window_area = _weighted_centre(v, face, x0, y0, w, hh), area
    if len(marks) < 3 or (window is None and len(openings) < 2):
        return PartFeatures.none(4)
    return _order(np.array(marks), window, np.array(openings).reshape(-1, 2))


def _weighted_centre(v: np.ndarray, face: _TopFace, x0: int, y0: int, w: int, h: int) -> np.ndarray:
    """Darkness-weighted centroid (image pixels) of a hole of the face, over its box grown by 2 px (rim pixels
    count by coverage); ``v`` and the box are on the face's crop."""
    H, W = v.shape
    xa, ya, xb, yb = max(0, x0 - 2), max(0, y0 - 2), min(W, x0 + w + 2), min(H, y0 + h + 2)
    patch = v[ya:yb, xa:xb].astype(float)
    inside = cv2.dilate(1 - face.mask[ya:yb, xa:xb], np.ones((3, 3), np.uint8)) > 0
    # Pixels of the face around the hole (the top's own level) get weight 0; the hole's darkest level 1.
    level = patch[inside].min() if inside.any() else 0.0
    weight = np.clip((face.v_top - patch) / max(face.v_top - level, 1.0), 0.0, 1.0) * inside
    oy, ox = face.origin
    ys, xs = np.mgrid[oy + ya:oy + yb, ox + xa:ox + xb]
    total = weight.sum()
    return np.array([(weight * xs).sum() / total, (weight * ys).sum() / total])


def _order(candidates: np.ndarray, window: np.ndarray | None, openings: np.ndarray) -> PartFeatures:
    """Assigns candidates to the model's marks by the asymmetric features' predicted positions (see the module
    doc): the window where it is, or else both through-holes each at one of the face's ``openings``."""
    model = parts.shell_marks()[:, :2]
    window_model = np.array(parts.SHELL_WINDOW_CENTER)
    holes_model = np.array(parts.SIGHT_CENTERS)
    spacing_m = 2 * abs(parts.SHELL_MARK_CENTERS[0][1])
    best = None
    k = min(4, len(candidates))
    for chosen in itertools.combinations(range(len(candidates)), k):
        for slots in itertools.permutations(range(4), k):
            A, residual = _affine(model[list(slots)], candidates[list(chosen)])
            if A is None:
                continue
            if np.linalg.det(A[:, :2]) >= 0:
                continue  # a mirror image: seen from its front, the face keeps its turn (x, y to u, v down)
            scale = np.sqrt(abs(np.linalg.det(A[:, :2])))  # px per m
            anchor_err = np.inf
            if window is not None:
                anchor_err = np.linalg.norm(A[:, :2] @ window_model + A[:, 2] - window) / (scale * spacing_m)
            if len(openings) >= 2 and not anchor_err < _WINDOW_TOL:
                # The window hidden or cut open by an occluder (the largest dark hole is then a through-hole
                # over the phone): the two through-holes, each at an opening.
                predicted = holes_model @ A[:, :2].T + A[:, 2]
                gaps = np.linalg.norm(predicted[:, None, :] - openings[None, :, :], axis=2).min(axis=1)
                anchor_err = gaps.max() / (scale * spacing_m)
            fit = residual / (scale * spacing_m)
            if anchor_err < _WINDOW_TOL and fit < _MAX_FIT_RESIDUAL:
                score = anchor_err + fit
                if best is None or score < best[0]:
                    best = (score, chosen, slots)
    if best is None:
        return PartFeatures.none(4)
    uv, visible = np.zeros((4, 2)), np.zeros(4, bool)
    for c, slot in zip(best[1], best[2], strict=True):
        uv[slot], visible[slot] = candidates[c], True
    return PartFeatures(uv, visible)


def _affine(src: np.ndarray, dst: np.ndarray):
    """Least-squares affine map src -> dst (2 x 3) and its RMS residual (px); None for a degenerate set."""
    M = np.column_stack([src, np.ones(len(src))])
    if np.linalg.matrix_rank(M, tol=1e-9) < 3:
        return None, np.inf
    sol, *_ = np.linalg.lstsq(M, dst, rcond=None)
    if abs(np.linalg.det(sol[:2].T)) < 1e-12:
        return None, np.inf
    residual = np.sqrt(np.mean(np.sum((M @ sol - dst) ** 2, axis=1)))
    return sol.T, residual


def find_cup(image: np.ndarray | None, *, hsv: np.ndarray | None = None) -> np.ndarray | None:
    """The centroid (u, v) (pixels) of the suction cup's green bellows in an RGB image, or None if not seen.

    The bellows is the only saturated green in the cell; its silhouette's centroid is within a fraction of a
    millimetre of the projection of its axis point 5 mm above the cup face G (``CUP_MARK_Z_G``).
    """
    hsv = image_hsv(image) if hsv is None else hsv
    found = _largest_blob(hsv, _GREEN)
    if found is None or found[1] < _MIN_CUP_AREA_PX:
        return None
    return _blob_centroid(*found[0])


# The phone's sight dots: yellow (dot 0) and magenta (dot 1), as OpenCV hue ranges (0..180).
_SIGHT_HUES = ((18, 35), (140, 165))
_MIN_SIGHT_SATURATION, _MIN_SIGHT_VALUE = 100, 60
_MIN_SIGHT_AREA_PX = 12
_MIN_SIGHT_ROUNDNESS = 0.7  # blob area over its enclosing circle's: a disc seen at 30 deg gives 0.87


# One image's intermediate results, shared by the targets found in it (the sight dots whole and in part, the
# holes, the dots beside the shell): [the HSV array they were computed from, {key: result}]. Keyed on the array
# object itself, which the memo keeps alive (so its identity cannot be reused); callers never modify either.
_MEMO: list = [None, {}]


def _memo(hsv: np.ndarray, key, compute):
    if _MEMO[0] is not hsv:
        _MEMO[0], _MEMO[1] = hsv, {}
    if key not in _MEMO[1]:
        _MEMO[1][key] = compute()
    return _MEMO[1][key]


# Colour classes of :func:`_classify`, one bit each.
_BLUE, _DOTS, _GREEN = 1, (2, 4), 8
# The margin (px) of the top face's crop around its box: a hole's weighted centre reads 2 px around the hole.
_FACE_PAD = 3


@numba.njit(cache=True)
def _classify(hsv):
    """One pass over an HSV image: the colour class bits of each pixel (blue: the shell's hue and saturation; the
    two sight dots' hues; the bellows' green), the histogram of V over the blue pixels, and each class's box
    (x0, y0, x1, y1), end exclusive (empty: x0 >= x1)."""
    H, W = hsv.shape[:2]
    codes = np.zeros((H, W), np.uint8)
    hist = np.zeros(256, np.int64)
    box = np.empty((4, 4), np.int64)
    box[:, 0], box[:, 1], box[:, 2], box[:, 3] = W, H, 0, 0
    (d0lo, d0hi), (d1lo, d1hi) = _SIGHT_HUES
    for y in range(H):
        for x in range(W):
            h, s, v = hsv[y, x, 0], hsv[y, x, 1], hsv[y, x, 2]
            c = 0
            if _HUE_RANGE[0] <= h <= _HUE_RANGE[1] and s >= _MIN_SATURATION:
                c |= _BLUE
                hist[v] += 1
            if s >= _MIN_SIGHT_SATURATION and v >= _MIN_SIGHT_VALUE:
                if d0lo <= h <= d0hi:
                    c |= _DOTS[0]
                if d1lo <= h <= d1hi:
                    c |= _DOTS[1]
            if 45 <= h <= 80 and s >= 120 and v >= 40:
                c |= _GREEN
            if c:
                codes[y, x] = c
                for b in range(4):
                    if c & (1 << b):
                        box[b, 0], box[b, 1] = min(box[b, 0], x), min(box[b, 1], y)
                        box[b, 2], box[b, 3] = max(box[b, 2], x + 1), max(box[b, 3], y + 1)
    return codes, hist, box


def _classes(hsv: np.ndarray):
    """:func:`_classify` of an HSV image, once per image."""
    return _memo(hsv, "classes", lambda: _classify(hsv))


def _class_box(hsv: np.ndarray, bit: int, pad: int = 0):
    """(y0, x0, y1, x1) of a class's pixels grown by ``pad`` and clipped to the image, or None if it has none."""
    x0, y0, x1, y1 = _classes(hsv)[2][bit.bit_length() - 1]
    if x0 >= x1:
        return None
    H, W = hsv.shape[:2]
    return max(0, y0 - pad), max(0, x0 - pad), min(H, y1 + pad), min(W, x1 + pad)


def _largest_blob(hsv: np.ndarray, bit: int, where: _TopFace | None = None):
    """((ys, xs) image pixels, area) of the largest 8-connected blob of a colour class (within the holes of a
    top face if given), or None. Blobs are labelled on the class's box (in raster order, as on the whole
    image), so the first of equal largest blobs is the same."""
    box = _class_box(hsv, bit)
    if box is None:
        return None
    y0, x0, y1, x1 = box
    if where is not None:  # the box's part inside the face's crop
        fy, fx = where.origin
        y0, x0 = max(y0, fy), max(x0, fx)
        y1, x1 = min(y1, fy + where.holes.shape[0]), min(x1, fx + where.holes.shape[1])
        if y0 >= y1 or x0 >= x1:
            return None
    mask = (_classes(hsv)[0][y0:y1, x0:x1] & bit) > 0
    if where is not None:
        mask &= where.holes[y0 - fy:y1 - fy, x0 - fx:x1 - fx] > 0
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    if n < 2:
        return None
    j = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    ys, xs = np.nonzero(labels == j)
    return (ys + y0, xs + x0), int(stats[j, cv2.CC_STAT_AREA])


def _blob_centroid(ys: np.ndarray, xs: np.ndarray) -> np.ndarray:
    """(u, v) mean of a blob's pixels (integer sums, then one division: as OpenCV's component centroids)."""
    return np.array([xs.mean(), ys.mean()])


@dc.dataclass(frozen=True)
class _TopFace:
    """The shell's top face as seen, on a crop of the image at ``origin`` (y, x): its mask (uint8 0/1), its
    area (px), the holes in it labelled (0 outside them) with their stats (cv2.connectedComponentsWithStats'),
    and the bright level V of its blue (the 95th percentile)."""

    origin: tuple[int, int]
    mask: np.ndarray
    area: float
    holes: np.ndarray
    hole_stats: np.ndarray
    v_top: float


def _top_face(hsv: np.ndarray) -> _TopFace | None:
    """The shell's top face and its holes (once per image), or None: step 1-2 of the module docstring."""
    return _memo(hsv, "face", lambda: _find_top_face(hsv))


def _find_top_face(hsv: np.ndarray) -> _TopFace | None:
    codes, hist, _ = _classes(hsv)
    box = _class_box(hsv, _BLUE, _FACE_PAD)
    if box is None:
        return None
    y0, x0, y1, x1 = box
    # The blue pixels' V values, sorted (the same values as the image's, so the same percentile).
    v_top = float(np.percentile(np.repeat(np.arange(256, dtype=np.uint8), hist), 95))
    blue = (codes[y0:y1, x0:x1] & _BLUE) > 0
    top = (blue & (hsv[y0:y1, x0:x1, 2] >= _TOP_BRIGHTNESS * v_top)).astype(np.uint8)
    count, labels, stats, _ = cv2.connectedComponentsWithStats(top, connectivity=8)
    if count < 2:
        return None
    k = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    if stats[k, cv2.CC_STAT_AREA] < _MIN_TOP_AREA_PX:
        return None
    face = (labels == k).astype(np.uint8)
    contours, _ = cv2.findContours(face, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    filled = np.zeros_like(face)
    cv2.drawContours(filled, contours, -1, 1, thickness=cv2.FILLED)
    _, holes, hole_stats, _ = cv2.connectedComponentsWithStats((filled & (1 - face)).astype(np.uint8),
                                                               connectivity=8)
    return _TopFace((y0, x0), face, float(stats[k, cv2.CC_STAT_AREA]), holes, hole_stats, v_top)


def find_shell_holes(image: np.ndarray | None, *, hsv: np.ndarray | None = None) -> PartFeatures:
    """The centroids of the rims of the shell's two through-holes (2 rows, pixels as :func:`find_shell_marks`).

    Candidates are the holes of the shell's top face (as in :func:`find_shell_marks`) that fill at least 0.6
    of their bounding box (squares, seen in perspective; not the cup's outline where it covers the face) and
    have at least a quarter of the largest one's area (not the marks, a tenth of a through-hole); of those, the
    two through-holes are the pair of most nearly equal area, within 30 % (the camera window has 1.65 times
    their area). Order: hole 0 (S +x) is the one further left in the image (smaller u), as in the eye-in-hand
    views, whose cameras' x axis runs along the held (or nearly grasped) shell's -x. No such pair: where the
    cup's bellows lies over the shell (its centroid within the face's columns) and hides one hole, the one
    light candidate (the table seen through it; the window is black) is reported alone, hole 0 if it lies left
    of the bellows, hole 1 if right (the cup hangs between the holes, over the shell's centre); else none.
    """
    hsv = image_hsv(image) if hsv is None else hsv
    face = _top_face(hsv)
    if face is None:
        return PartFeatures.none(2)
    stats = face.hole_stats
    area = stats[1:, cv2.CC_STAT_AREA].astype(float)
    box = (stats[1:, cv2.CC_STAT_WIDTH] * stats[1:, cv2.CC_STAT_HEIGHT]).astype(float)
    keep = np.flatnonzero((area >= 0.6 * box) & (area >= 0.25 * area.max())) if len(stats) > 1 else []
    best = None
    for a, b in itertools.combinations(keep, 2):
        ratio = max(area[a], area[b]) / min(area[a], area[b])
        if ratio < 1.3 and (best is None or ratio < best[0]):
            best = (ratio, a, b)
    if best is None:
        return _single_hole(hsv, face, keep)
    uv = np.array([_hole_centroid(face, 1 + i) for i in best[1:]])
    return PartFeatures(uv[np.argsort(uv[:, 0])], np.ones(2, bool))


def _single_hole(hsv: np.ndarray, face: _TopFace, keep) -> PartFeatures:
    """One through-hole beside the bellows, in its slot (see :func:`find_shell_holes`), or none."""
    cup = find_cup(None, hsv=hsv)
    oy, ox = face.origin
    if cup is None or not ox <= cup[0] < ox + face.mask.shape[1]:
        return PartFeatures.none(2)
    light = []
    for i in keep:
        x0, y0, w, h, _ = face.hole_stats[1 + i]
        member = face.holes[y0:y0 + h, x0:x0 + w] == 1 + i
        if np.median(hsv[oy + y0:oy + y0 + h, ox + x0:ox + x0 + w, 2][member]) > _LIGHT * face.v_top:
            light.append(1 + i)
    if len(light) != 1:
        return PartFeatures.none(2)
    uv, visible = np.zeros((2, 2)), np.zeros(2, bool)
    slot = 0 if _hole_centroid(face, light[0])[0] < cup[0] else 1
    uv[slot], visible[slot] = _hole_centroid(face, light[0]), True
    return PartFeatures(uv, visible)


def _hole_centroid(face: _TopFace, label: int) -> np.ndarray:
    """The centroid (u, v) (image pixels) of a hole of the face."""
    ys, xs = np.nonzero(face.holes == label)
    return _blob_centroid(ys + face.origin[0], xs + face.origin[1])


def find_sight_dots(image: np.ndarray | None, *, hsv: np.ndarray | None = None, whole: bool = True) -> PartFeatures:
    """The phone's two sight dots seen through the carried shell's two holes, and the holes' rims.

    Returns PartFeatures with 4 rows (pixels, as :func:`find_shell_marks`): rows 0 and 1 the centroids of the
    yellow and the magenta dot (:data:`eyehand.vision.parts.SIGHT_CENTERS` order), rows 2 and 3 the centroids
    of the holes that frame them (the image of each hole's rim on the shell's top face). A dot counts only
    inside a hole of the shell's top face (found as in :func:`find_shell_marks`), whole (round: a dot cut by
    the hole's wall would bias its centroid), and then its hole counts too; else both rows are not visible.
    With ``whole`` False, a dot partly hidden by its hole's rim or wall counts as well, by the centroid of what
    shows: biased towards the hole's centre, but on the dot's side of it (a coarse feature).
    Binary centroids: each hole's rim is some 50 px across in the eye-in-hand views, each dot 20 px.
    """
    hsv = image_hsv(image) if hsv is None else hsv
    uv, visible = np.zeros((4, 2)), np.zeros(4, bool)
    face = _top_face(hsv)
    if face is None:
        return PartFeatures(uv, visible)
    for k in range(len(_SIGHT_HUES)):
        centroid = _sight_dot(hsv, k, face, whole=whole)
        if centroid is None:
            continue
        hole = face.holes[int(round(centroid[1])) - face.origin[0], int(round(centroid[0])) - face.origin[1]]
        if hole == 0:
            continue
        uv[k], uv[2 + k] = centroid, _hole_centroid(face, hole)
        visible[k] = visible[2 + k] = True
    return PartFeatures(uv, visible)


def find_phone_dots(image: np.ndarray | None, *, hsv: np.ndarray | None = None) -> PartFeatures:
    """The phone's two sight dots wherever they show whole (2 rows: yellow, magenta; pixels as
    :func:`find_shell_marks`): beside the carried shell, as the shell comes over the phone, before it covers them.

    Each is the largest blob of its hue in the whole image, if it is round (a dot cut by the shell's edge or a
    hole's rim would bias its centroid) and at least 12 px in area; else that row is not visible.
    """
    hsv = image_hsv(image) if hsv is None else hsv
    uv, visible = np.zeros((2, 2)), np.zeros(2, bool)
    for k in range(len(_SIGHT_HUES)):
        centroid = _sight_dot(hsv, k, None, whole=True)
        if centroid is not None:
            uv[k], visible[k] = centroid, True
    return PartFeatures(uv, visible)


def _sight_dot(hsv: np.ndarray, k: int, where: _TopFace | None, *, whole: bool) -> np.ndarray | None:
    """The centroid (px) of the largest blob of sight dot k's hue (inside the holes of ``where`` if given), or
    None when it is smaller than _MIN_SIGHT_AREA_PX or, with ``whole``, not round."""
    found = _largest_blob(hsv, _DOTS[k], where)
    if found is None:
        return None
    (ys, xs), area = found
    _, radius = cv2.minEnclosingCircle(np.column_stack((xs, ys)).astype(np.float32))
    if area < _MIN_SIGHT_AREA_PX or (whole and area < _MIN_SIGHT_ROUNDNESS * np.pi * (radius + 0.5) ** 2):
        return None
    return _blob_centroid(ys, xs)


CUP_MARK_Z_G = -0.005  # the bellows' centre on the cup axis, in the tool frame G (m; G's +z points out of the cup)
_MIN_CUP_AREA_PX = 20


__all__ = ["find_shell_marks", "find_cup", "find_shell_holes", "find_sight_dots", "find_phone_dots", "image_hsv",
           "FeatureError"]
