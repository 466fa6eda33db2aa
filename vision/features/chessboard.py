"""Chessboard corners in real images (OpenCV's detector plus sub-pixel refinement) and the board's points.

Pure OpenCV/numpy; no Drake. Corners are returned as (N, 2) float64 pixels in OpenCV's pixel convention
(the centre of the top-left pixel is (0, 0)), whichever OpenCV is installed: OpenCV 5 returns (N, 2) where
4.x returned (N, 1, 2), and :func:`as_points` normalises both.

Board frame K (for calibration)
    ``pattern_size = (columns, rows)`` counts inner corners, OpenCV's ``patternSize``; a 9x6 board has 9
    corners along a row and 6 rows. :func:`chessboard_object_points` lists corner ``(i, j)`` (row i, column
    j) at ``(j * square, i * square, 0)`` in row-major order, the order ``cv2.findChessboardCorners`` returns
    them, so the origin is the first detected corner and the board lies in its plane z = 0. (The SDF
    chessboard model's frame K sits at the centre of its top face: pass ``centred=True`` for that origin.)
"""

from __future__ import annotations

import dataclasses as dc
import glob as _glob
import re
from pathlib import Path

import cv2
import numpy as np

__all__ = [
    "parse_pattern_size",
    "chessboard_object_points",
    "as_points",
    "subpix_half_window",
    "find_chessboard_corners",
    "BoardDetections",
    "find_boards_in_files",
    "detect_in_files",
]

# Detection flags: adaptive threshold and histogram normalisation cope with uneven lighting in real photos.
DETECT_FLAGS = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
# cornerSubPix stops after 30 iterations or a 0.01 px step, as in OpenCV's calibration samples.
SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 30, 0.01)
# OpenCV's samples use a fixed half window of 11 px (a 23 x 23 window). When corners are closer than that the
# window takes in the neighbouring corners and biases the refinement: on OpenCV's own stereo sample (corners
# 21.8 px apart at the closest) it makes view 02 a 1.2 px "outlier" and doubles the calibration RMS (0.42 vs
# 0.19 px). By default the half window is a third of the smallest corner spacing, clamped to [2, 11] px.
SUBPIX_MAX_HALF_WINDOW = 11
SUBPIX_MIN_HALF_WINDOW = 2


def parse_pattern_size(text: str) -> tuple[int, int]:
    """``"9x6"`` -> ``(9, 6)`` inner corners (columns, rows); raises ValueError otherwise."""
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", str(text))
    if not m:
        raise ValueError(f"expected COLSxROWS inner corners such as 9x6, got {text!r}")
    cols, rows = int(m.group(1)), int(m.group(2))
    if cols < 2 or rows < 2:
        raise ValueError(f"a board needs at least 2x2 inner corners, got {cols}x{rows}")
    return cols, rows


def chessboard_object_points(pattern_size, square_size: float = 1.0, *, centred: bool = False) -> np.ndarray:
    """Inner-corner positions ``p_KQ`` (N, 3) in the board frame, in the order the detector returns them.

    Args:
        pattern_size: (columns, rows) of inner corners.
        square_size: side of a square (any length unit; the calibration's translations come out in it).
        centred: put the origin at the centre of the corner grid instead of the first corner.

    Returns:
        (columns * rows, 3) float64 array, z = 0.
    """
    cols, rows = (int(v) for v in pattern_size)
    if not square_size > 0:
        raise ValueError(f"square_size must be > 0, got {square_size}")
    jj, ii = np.meshgrid(np.arange(cols, dtype=float), np.arange(rows, dtype=float))
    p = np.column_stack((jj.ravel(), ii.ravel(), np.zeros(cols * rows))) * float(square_size)
    if centred:
        p[:, 0] -= (cols - 1) * square_size / 2
        p[:, 1] -= (rows - 1) * square_size / 2
    return p


def as_points(corners) -> np.ndarray:
    """(N, 2) float64 from OpenCV's corner arrays: (N, 2) in OpenCV 5, (N, 1, 2) in 4.x."""
    return np.asarray(corners, dtype=np.float64).reshape(-1, 2)


def _grey(image) -> np.ndarray:
    img = np.asarray(image)
    if img.dtype != np.uint8:
        raise ValueError(f"image must be uint8, got {img.dtype}")
    if img.ndim == 3 and img.shape[2] == 1:
        img = img[:, :, 0]
    if img.ndim == 3:
        code = cv2.COLOR_BGRA2GRAY if img.shape[2] == 4 else cv2.COLOR_BGR2GRAY
        img = cv2.cvtColor(img, code)
    if img.ndim != 2:
        raise ValueError(f"image must be H x W or H x W x 1|3|4, got shape {img.shape}")
    return np.ascontiguousarray(img)


def subpix_half_window(corners, pattern_size) -> int:
    """Default cornerSubPix half window (pixels): a third of the smallest spacing of neighbouring corners."""
    cols, rows = (int(v) for v in pattern_size)
    grid = as_points(corners).reshape(rows, cols, 2)
    spacing = min(np.linalg.norm(np.diff(grid, axis=1), axis=2).min(),
                  np.linalg.norm(np.diff(grid, axis=0), axis=2).min())
    return int(np.clip(int(spacing / 3.0), SUBPIX_MIN_HALF_WINDOW, SUBPIX_MAX_HALF_WINDOW))


def find_chessboard_corners(image, pattern_size=(9, 6), *, upscale_retry: bool = True,
                            half_window: int | None = None) -> np.ndarray | None:
    """The board's inner corners in an image, to sub-pixel accuracy, or None when the board is not found.

    ``cv2.findChessboardCorners`` (adaptive threshold, normalised image) finds the grid; if it fails and
    ``upscale_retry``, it is retried on the image enlarged twice (small boards), and the corners are mapped
    back. ``cv2.cornerSubPix`` then refines them on the original grey image, with a window that cannot reach
    the neighbouring corners (:func:`subpix_half_window`).

    Args:
        image: uint8 image, grey (H, W) or colour (H, W, 3), BGR as cv2.imread returns it.
        pattern_size: (columns, rows) of inner corners.
        upscale_retry: retry at twice the size when the first attempt fails.
        half_window: cornerSubPix half window (pixels; the window is 2 h + 1 wide); None picks it from the
            corner spacing. 11 reproduces OpenCV's samples.

    Returns:
        (columns * rows, 2) float64 pixels in the detector's row-major order, or None.
    """
    grey = _grey(image)
    size = tuple(int(v) for v in pattern_size)
    found, corners = cv2.findChessboardCorners(grey, size, flags=DETECT_FLAGS)
    if not found and upscale_retry:
        big = cv2.resize(grey, None, fx=2.0, fy=2.0, interpolation=cv2.INTER_LINEAR)
        found, corners = cv2.findChessboardCorners(big, size, flags=DETECT_FLAGS)
        if found:
            # cv2.resize aligns pixel areas: the centre of big pixel u is at (u + 0.5) / 2 - 0.5.
            corners = (as_points(corners) + 0.5) / 2.0 - 0.5
    if not found:
        return None
    h = subpix_half_window(corners, size) if half_window is None else int(half_window)
    pts = np.ascontiguousarray(as_points(corners), dtype=np.float32)
    pts = cv2.cornerSubPix(grey, pts.reshape(-1, 1, 2), (h, h), (-1, -1), SUBPIX_CRITERIA)
    return as_points(pts)


@dc.dataclass(frozen=True)
class BoardDetections:
    """The board's corners found in a list of image files.

    Attributes:
        paths: the files, in the order given (a glob's matches sorted by name).
        corners: per file, (N, 2) pixels, or None where the board was not found or the file is not a readable
            image.
        unreadable: the files that OpenCV could not read as images (their corners are None).
        image_size: (width, height) of the first image read, None if none could be read.
    """

    paths: list[Path]
    corners: list[np.ndarray | None]
    unreadable: list[Path]
    image_size: tuple[int, int] | None

    @property
    def not_found(self) -> list[Path]:
        """The readable images in which the board was not found."""
        bad = set(self.unreadable)
        return [p for p, c in zip(self.paths, self.corners, strict=True) if c is None and p not in bad]


def find_boards_in_files(pattern: str | list, pattern_size=(9, 6), *, half_window: int | None = None
                         ) -> BoardDetections:
    """Detects the board in every image matching a glob (sorted by name) or in a list of paths.

    Args:
        pattern: glob such as ``"calib/left*.jpg"``, or a list of image paths.
        pattern_size: (columns, rows) of inner corners.
        half_window: as :func:`find_chessboard_corners`.

    Returns:
        BoardDetections, which tells files that are not readable images from images without the board.

    Raises:
        ValueError: if images differ in size.
    """
    paths = [Path(p) for p in (sorted(_glob.glob(pattern)) if isinstance(pattern, str) else pattern)]
    corners, unreadable, size = [], [], None
    for p in paths:
        img = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
        if img is None:
            corners.append(None)
            unreadable.append(p)
            continue
        this = (img.shape[1], img.shape[0])
        if size is None:
            size = this
        elif this != size:
            raise ValueError(f"{p}: image size {this[0]}x{this[1]} differs from the first image's {size[0]}x{size[1]}")
        corners.append(find_chessboard_corners(img, pattern_size, half_window=half_window))
    return BoardDetections(paths=paths, corners=corners, unreadable=unreadable, image_size=size)


def detect_in_files(pattern: str | list, pattern_size=(9, 6), *, half_window: int | None = None
                    ) -> tuple[list[Path], list[np.ndarray | None], tuple[int, int] | None]:
    """:func:`find_boards_in_files` as a tuple (paths, corners, image_size), without the unreadable files' list.

    corners holds None both where the board was not found and where the file could not be read.

    Raises:
        ValueError: if images differ in size.
    """
    d = find_boards_in_files(pattern, pattern_size, half_window=half_window)
    return d.paths, d.corners, d.image_size
