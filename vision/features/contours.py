"""Compiled outlines of binary masks: outer borders, convex hulls, polygons, fills and point tests.

Each function gives what its OpenCV counterpart gives, point for point (``tests/vision/test_contours.py``
compares them on seeded random masks): ``findContours`` with ``RETR_EXTERNAL`` (:func:`outer_borders`,
:func:`largest_outer_border`; ``CHAIN_APPROX_NONE``, and :func:`simple_chain` for ``CHAIN_APPROX_SIMPLE``),
``contourArea``, ``boundingRect`` (:func:`bounding_box`), ``convexHull`` with ``returnPoints=False``
(:func:`convex_hull_indices`), ``arcLength`` and ``approxPolyDP`` on closed curves (:func:`closed_arc_length`,
:func:`closed_dp_polygon`), ``drawContours`` with ``FILLED`` (:func:`filled_blob`) and ``pointPolygonTest``
without distance (:func:`inside_or_on`). They exist so that the feature detector (:mod:`eyehand.vision.features.detect`)
finds a part in one compiled call where the OpenCV route took some twenty calls through Python, each on code the
frame's render had evicted from the caches. No Drake, no OpenCV.

Masks come padded (:func:`padded_mask`, :func:`blank_padded`): a frame of zero pixels around the mask, one
pixel wide at the top, bottom and left and at least one at the right, whose rows are a whole number of 8-byte
words, so that the border follower never leaves the buffer and the scan for borders skips runs of 8 equal
pixels at a time. Pixels follow OpenCV: pixel (x, y) of the mask is at ``padded[y + 1, x + 1]``, 8-connected
(the background 4-connected); nonzero is in.

The methods, as written in the papers OpenCV cites:
    * Border following: S. Suzuki and K. Abe, "Topological structural analysis of digitized binary images by
      border following", CVGIP 30 (1985). An outer border starts at a pixel whose left neighbour is 0; its
      previous point is the first nonzero neighbour clockwise from that 0, and each next point the first
      nonzero neighbour counter-clockwise from the previous one; it ends back at the start, about to repeat
      its first step.
    * Convex hull: strictly convex vertices only (collinear and repeated points dropped), listed in the
      contour's order, by a monotone chain over each column's lowest and highest points.
    * Polygon: Ramer-Douglas-Peucker on a closed curve, started from two approximately farthest points (three
      rounds of "farthest from the last one"), then the pass that drops vertices on almost straight runs.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = [
    "padded_mask",
    "outer_borders",
    "simple_chain",
    "bounding_box",
    "filled_blob",
    "inside_or_on",
    "blank_padded",
    "largest_outer_border",
    "convex_hull_indices",
    "closed_arc_length",
    "closed_dp_polygon",
]

# OpenCV's chain codes: direction s steps by (_DX[s], _DY[s]) (y down): 0 right, 2 up, 4 left, 6 down.
_DX = np.array([1, 1, 0, -1, -1, -1, 0, 1], np.int64)
_DY = np.array([0, -1, -1, -1, 0, 1, 1, 1], np.int64)
_TRACED = np.uint8(1)  # what the follower writes on the border pixels it has been through (still nonzero)
_ALL_IN = np.uint64(0xFFFFFFFFFFFFFFFF)
_ONES = np.uint64(0x0101010101010101)  # each byte 1 (_TRACED)
_LOW7 = np.uint64(0x7F7F7F7F7F7F7F7F)
_HIGH = np.uint64(0x8080808080808080)


def padded_mask(mask: np.ndarray) -> np.ndarray:
    """A copy of a 2-D mask (nonzero in) as 0/255 in the padded layout of the module docstring."""
    mask = np.asarray(mask)
    if mask.ndim != 2:
        raise ValueError(f"mask: must be 2-D, got shape {mask.shape}")
    out = blank_padded(*mask.shape)
    out[1:mask.shape[0] + 1, 1:mask.shape[1] + 1] = np.where(mask != 0, 255, 0)
    return out


@numba.njit(cache=True)
def blank_padded(rows, cols):
    """An all-out padded mask (see the module docstring) for a rows x cols mask, which is its
    ``[1:rows + 1, 1:cols + 1]``."""
    return np.zeros((rows + 2, (cols + 2 + 7) // 8 * 8), np.uint8)


@numba.njit(cache=True)
def largest_outer_border(padded):
    """The outer border of largest area among the blobs of a padded mask (see the module docstring), as
    findContours (RETR_EXTERNAL, CHAIN_APPROX_NONE) lists its points, and twice its area.

    Returns ``(points, twice_area)``: (n, 2) int32 mask pixels (x, y), starting at the blob's first pixel in
    raster order, and the shoelace sum (an integer, so exact); (0, 2) points and -1 when the mask is empty.
    Of two borders of equal area the later in raster order wins, as the first of OpenCV's list (which it
    gives in reverse order of discovery). The border pixels are marked in ``padded`` (set to 1: still in).
    """
    points, starts, areas = outer_borders(padded, True)
    if len(areas) == 0:
        return points, np.int64(-1)
    return points, areas[0]


@numba.njit(cache=True)
def outer_borders(padded, largest_only=False):
    """The outer borders of a padded mask's blobs, as findContours (RETR_EXTERNAL, CHAIN_APPROX_NONE) lists
    them: in reverse order of discovery (raster order of their first pixels), each from its first pixel; blobs
    inside a hole of another are left out. ``largest_only``: only the largest (the first of them in that order).

    Returns ``(points, starts, twice_areas)``: all borders' points (n, 2) int32, border k being
    ``points[starts[k]:starts[k + 1]]``, and each one's shoelace sum. The border pixels are marked in
    ``padded`` (set to 1: still in).
    """
    rows, wp = padded.shape
    flat = padded.reshape(-1)
    words = flat.view(np.uint64)
    deltas = _DY * wp + _DX
    xs, ys = np.empty(4 * (rows + wp), np.int32), np.empty(4 * (rows + wp), np.int32)
    found, found_area = [np.empty((0, 2), np.int32)], [np.int64(0)]  # (typed by one element, then emptied)
    found.pop()
    found_area.pop()
    i0 = _next_start(flat, words, wp, wp)
    while i0 >= 0:
        y0 = i0 // wp
        x0 = i0 - y0 * wp - 1
        n, area = _follow(flat, i0, x0, y0 - 1, deltas, xs, ys)
        if n > len(xs):  # the buffers were too short: follow again with longer ones
            xs, ys = np.empty(2 * n, np.int32), np.empty(2 * n, np.int32)
            n, area = _follow(flat, i0, x0, y0 - 1, deltas, xs, ys)
        # An outer border runs one way round; a hole's border (followed from its right-hand wall) runs the other
        # way, with the opposite sign. A blob in a hole starts inside an earlier blob's outer border (its first
        # pixel, not yet followed, lies on no border).
        keep = area >= 0
        if largest_only:
            keep = keep and (len(found_area) == 0 or area >= found_area[0])
        else:
            for k in range(len(found_area)):
                if keep and inside_or_on(found[k], x0, y0 - 1):
                    keep = False
        if keep:
            border = np.empty((n, 2), np.int32)
            border[:, 0], border[:, 1] = xs[:n], ys[:n]
            if largest_only and len(found_area):
                found[0], found_area[0] = border, area
            else:
                found.append(border)
                found_area.append(area)
        i0 = _next_start(flat, words, wp, i0 + 1)
    m = len(found_area)
    starts = np.zeros(m + 1, np.int64)
    for k in range(m):
        starts[k + 1] = starts[k] + len(found[m - 1 - k])
    points = np.empty((starts[m], 2), np.int32)
    areas = np.empty(m, np.int64)
    for k in range(m):
        points[starts[k]:starts[k + 1]] = found[m - 1 - k]
        areas[k] = found_area[m - 1 - k]
    return points, starts, areas


@numba.njit(cache=True)
def _next_start(flat, words, wp, i):
    """The flat index, from ``i`` on in raster order, of the next pixel that starts a border (in, not yet
    followed, its left neighbour 0), or -1. Whole words of 8 pixels are tested at once (the rows are whole words
    and start with a 0): a start is a byte neither 0 nor 1 after a 0 byte."""
    end = len(flat) - wp
    while i < end and i & 7:  # up to the next word, pixel by pixel
        if flat[i] != 0 and flat[i - 1] == 0 and flat[i] != _TRACED:
            return i
        i += 1
    prev_zero = np.uint64(0x80) if flat[i - 1] == 0 else np.uint64(0)  # (i is a word's first pixel)
    for k in range(i >> 3, end >> 3):
        word = words[k]
        if word == 0:  # (the common words first: all out, or all in after a pixel in)
            prev_zero = np.uint64(0x80)
            continue
        if word == _ALL_IN and not prev_zero:
            continue
        starts = _in_bytes(word) & _in_bytes(word ^ _ONES) & ((~_in_bytes(word) << np.uint64(8)) | prev_zero)
        if starts:
            b = 0
            while not (starts >> np.uint64(8 * b + 7)) & np.uint64(1):
                b += 1
            return 8 * k + b
        prev_zero = np.uint64(0x80) if word >> np.uint64(56) == 0 else np.uint64(0)
    return -1


@numba.njit(cache=True)
def _in_bytes(word):
    """Bit 7 of each byte of ``word`` set where that byte is nonzero."""
    return (word | ((word & _LOW7) + _LOW7)) & _HIGH


@numba.njit(cache=True)
def _follow(flat, i0, x0, y0, deltas, xs, ys):
    """Follows the border that starts at flat index ``i0`` (pixel (x0, y0)), whose left neighbour is 0, into
    ``xs``, ``ys``; returns its number of points (more than the buffers hold: nothing written past them, follow
    again with longer ones) and its shoelace sum, positive for an outer border."""
    cap = len(xs)
    s = 4
    found = False
    for _ in range(8):  # clockwise from the 0 on the left, for the border's previous point
        s = (s - 1) & 7
        if flat[i0 + deltas[s]] != 0:
            found = True
            break
    if not found:  # a lone pixel
        flat[i0] = _TRACED
        if cap > 0:
            xs[0], ys[0] = x0, y0
        return 1, np.int64(0)
    i1 = i0 + deltas[s]
    i3, x, y = i0, x0, y0
    n = 0
    area = np.int64(0)
    while True:
        for _ in range(8):  # counter-clockwise from the previous point, for the next one
            s = (s + 1) & 7
            i4 = i3 + deltas[s]
            if flat[i4] != 0:
                break
        flat[i3] = _TRACED
        if n < cap:
            xs[n], ys[n] = x, y
        n += 1
        nx, ny = x + _DX[s], y + _DY[s]
        area += np.int64(x) * ny - np.int64(y) * nx
        if i4 == i0 and i3 == i1:
            break
        i3, x, y = i4, nx, ny
        s = (s + 4) & 7
    return n, -area


@numba.njit(cache=True)
def convex_hull_indices(points):
    """Indices into ``points`` (n, 2) int32 (a border, as :func:`largest_outer_border` gives it) of the strictly
    convex vertices of their hull, as ``cv2.convexHull(points, returnPoints=False)`` gives them: in decreasing
    order of index (the border's order reversed), from the largest (two vertices: the larger in (x, y) first).

    Only the lowest and the highest point of each column can be hull vertices (of repeated points, the first);
    a monotone chain over them, columns in order, keeps the strictly convex ones. The vertices are always
    OpenCV's; where a border goes through a pixel twice (a blob one pixel thin somewhere), OpenCV may name that
    pixel by its other index or list the vertices from another one (test_contours measures how often).
    """
    n = len(points)
    if n == 0:
        return np.empty(0, np.int32)
    x0, x1 = points[0, 0], points[0, 0]
    for i in range(n):
        x0, x1 = min(x0, points[i, 0]), max(x1, points[i, 0])
    lo, hi = np.full(x1 - x0 + 1, -1, np.int64), np.full(x1 - x0 + 1, -1, np.int64)
    for i in range(n):
        c, y = points[i, 0] - x0, points[i, 1]
        if lo[c] < 0 or y < points[lo[c], 1]:
            lo[c] = i
        if hi[c] < 0 or y > points[hi[c], 1]:
            hi[c] = i
    order = np.empty(2 * len(lo), np.int64)  # the candidates by (x, y)
    m = 0
    for c in range(len(lo)):
        if lo[c] >= 0:
            order[m] = lo[c]
            m += 1
            if hi[c] != lo[c] and points[hi[c], 1] != points[lo[c], 1]:
                order[m] = hi[c]
                m += 1
    if m == 1:
        return np.array([order[0]], np.int32)
    hull = np.empty(2 * m, np.int64)
    k = 0
    for j in range(m):  # one chain left to right ...
        while k >= 2 and _cross(points, hull[k - 2], hull[k - 1], order[j]) <= 0:
            k -= 1
        hull[k] = order[j]
        k += 1
    first = k - 1  # ... and the other back, from the last point
    for j in range(m - 2, -1, -1):
        while k >= first + 2 and _cross(points, hull[k - 2], hull[k - 1], order[j]) <= 0:
            k -= 1
        hull[k] = order[j]
        k += 1
    if k - 1 == 2:  # (the last point is the first)
        return np.array([hull[1], hull[0]], np.int32)
    return np.sort(hull[:k - 1])[::-1].astype(np.int32)


@numba.njit(cache=True)
def _cross(points, a, b, c):
    """The z of (b - a) x (c - b) for points a, b, c (indices), in exact integers."""
    ax, ay = np.int64(points[a, 0]), np.int64(points[a, 1])
    bx, by = np.int64(points[b, 0]), np.int64(points[b, 1])
    cx, cy = np.int64(points[c, 0]), np.int64(points[c, 1])
    return (bx - ax) * (cy - by) - (by - ay) * (cx - bx)


@numba.njit(cache=True)
def closed_arc_length(points):
    """The perimeter of the closed polygon ``points`` (n, 2), as ``cv2.arcLength(points, True)`` computes it on
    integer points: each side's length in single precision, summed in double from the side that ends at the
    first point."""
    n = len(points)
    if n <= 1:
        return 0.0
    total = 0.0
    px, py = np.float32(points[n - 1, 0]), np.float32(points[n - 1, 1])
    for i in range(n):
        x, y = np.float32(points[i, 0]), np.float32(points[i, 1])
        dx, dy = x - px, y - py
        total += np.float64(np.sqrt(dx * dx + dy * dy))
        px, py = x, y
    return total


@numba.njit(cache=True)
def closed_dp_polygon(points, eps):
    """Ramer-Douglas-Peucker polygon (m, 2) of the closed curve ``points`` (n, 2) int32 (no two consecutive
    points equal) with tolerance ``eps`` (pixels), as ``cv2.approxPolyDP(points, eps, True)``: the first split
    is between two approximately farthest points (from point 0, the farthest from it, three times over); each
    piece whose farthest point from its chord is beyond ``eps`` is split there, the first half first; then a
    vertex whose neighbours' chord passes within ``eps / sqrt(2)`` of it, between them, is dropped (not on an
    axis-parallel chord)."""
    n = len(points)
    out = np.empty((n, 2), np.int32)
    if n == 0:
        return out
    e2 = eps * eps
    start, far = 0, 0
    small = False
    for _ in range(3):
        start = (start + far) % n
        far, best = 0, 0.0
        for j in range(1, n):
            i = (start + j) % n
            dx, dy = float(points[i, 0] - points[start, 0]), float(points[i, 1] - points[start, 1])
            d = dx * dx + dy * dy
            if d > best:
                best, far = d, j
        small = best <= e2
    m = 0
    if small:
        out[0] = points[start]
        m = 1
    else:
        stack = np.empty((n + 2, 2), np.int64)  # pieces (first, last), the next one on top
        stack[0] = (start + far) % n, start
        stack[1] = start, (start + far) % n
        top = 2
        while top > 0:
            top -= 1
            a, b = stack[top]
            split = -1
            if (a + 1) % n != b:
                ax, ay = float(points[a, 0]), float(points[a, 1])
                dx, dy = float(points[b, 0]) - ax, float(points[b, 1]) - ay
                best = 0.0
                i = (a + 1) % n
                while i != b:
                    d = abs((points[i, 1] - ay) * dx - (points[i, 0] - ax) * dy)
                    if d > best:
                        best, split = d, i
                    i = (i + 1) % n
                if best * best <= e2 * (dx * dx + dy * dy):
                    split = -1
            if split < 0:
                out[m] = points[a]
                m += 1
            else:
                stack[top] = split, b
                stack[top + 1] = a, split
                top += 2
    # The clean-up pass, in place and cyclically (its last steps read the vertices it has already rewritten).
    count, kept = m, m
    sx, sy = out[count - 1, 0], out[count - 1, 1]
    px, py = out[0, 0], out[0, 1]
    r, w = 1 % count, 0
    i = 0
    while i < count and kept > 2:
        ex, ey = out[r, 0], out[r, 1]
        r = (r + 1) % count
        dx, dy = float(ex - sx), float(ey - sy)
        d = abs((px - sx) * dy - (py - sy) * dx)
        forward = (px - sx) * (ex - px) + (py - sy) * (ey - py)
        if d * d <= 0.5 * e2 * (dx * dx + dy * dy) and dx != 0 and dy != 0 and forward >= 0:
            kept -= 1
            sx, sy = ex, ey
            out[w] = ex, ey
            w = (w + 1) % count
            px, py = out[r, 0], out[r, 1]
            r = (r + 1) % count
            i += 2
            continue
        sx, sy = px, py
        out[w] = px, py
        w = (w + 1) % count
        px, py = ex, ey
        i += 1
    return out[:kept].copy()


@numba.njit(cache=True)
def bounding_box(points):
    """The box (x, y, w, h) of integer points (n, 2), as ``cv2.boundingRect`` gives it."""
    x, y = points[:, 0].min(), points[:, 1].min()
    return x, y, points[:, 0].max() - x + 1, points[:, 1].max() - y + 1


@numba.njit(cache=True)
def simple_chain(points):
    """The indices of a closed border's points (n, 2) that CHAIN_APPROX_SIMPLE keeps: those where the step
    from the previous point differs from the step to the next (cyclically; all of one or two points)."""
    n = len(points)
    keep = np.empty(n, np.int64)
    m = 0
    for i in range(n):
        a, b, c = points[i - 1], points[i], points[(i + 1) % n]
        if n <= 2 or b[0] - a[0] != c[0] - b[0] or b[1] - a[1] != c[1] - b[1]:
            keep[m] = i
            m += 1
    return keep[:m]


@numba.njit(cache=True)
def filled_blob(points):
    """The pixels that ``cv2.drawContours(..., FILLED)`` paints for a blob's outer border ``points`` (n, 2), as
    a 0/1 uint8 array over the border's bounding box (x, y, w, h), which is returned too: the border's pixels
    and those inside it. A pixel off the border is inside when an odd number of the border's edges cross the
    ray to its right; consecutive points are 8-neighbours, so an edge that changes rows crosses the pixel row
    of its upper end there, and the test is exact."""
    n = len(points)
    x0, y0, w, h = bounding_box(points)
    out = np.zeros((h, w), np.uint8)
    per_row = np.zeros(h + 1, np.int64)  # the crossings of each row, then where its list starts
    for i in range(n):
        ya, yb = points[i - 1, 1], points[i, 1]
        if ya != yb:
            per_row[min(ya, yb) - y0 + 1] += 1
    for r in range(h):
        per_row[r + 1] += per_row[r]
    crossings = np.empty(per_row[h], np.int64)
    fill = per_row[:h].copy()
    for i in range(n):
        (xa, ya), (xb, yb) = points[i - 1], points[i]
        out[yb - y0, xb - x0] = 1
        if ya != yb:
            r = min(ya, yb) - y0
            crossings[fill[r]] = (xa if ya < yb else xb) - x0
            fill[r] += 1
    for r in range(h):
        xs = crossings[per_row[r]:per_row[r + 1]]
        xs.sort()
        # From crossing j (sorted; at a border pixel) to the next, len(xs) - j - 1 cross to the right.
        for j in range(len(xs) - 1):
            if (len(xs) - j - 1) % 2 == 1:
                out[r, xs[j]:xs[j + 1]] = 1
    return out, (x0, y0, w, h)


@numba.njit(cache=True)
def inside_or_on(points, x, y):
    """Whether the point (x, y) lies inside or on the closed polygon ``points`` (n, 2) of integer vertices, as
    ``cv2.pointPolygonTest(points, (x, y), False) >= 0``: the point is taken in single precision, as OpenCV
    does, and the test is then exact (on an edge, or an odd number of edges crossing the ray to its right)."""
    px, py = np.float64(np.float32(x)), np.float64(np.float32(y))
    n = len(points)
    odd = False
    for i in range(n):
        ax, ay = np.float64(points[i - 1, 0]), np.float64(points[i - 1, 1])
        bx, by = np.float64(points[i, 0]), np.float64(points[i, 1])
        cross = (bx - ax) * (py - ay) - (by - ay) * (px - ax)
        if cross == 0 and min(ax, bx) <= px <= max(ax, bx) and min(ay, by) <= py <= max(ay, by):
            return True
        if (ay > py) != (by > py) and (cross > 0) == (by > ay):
            odd = not odd
    return odd
