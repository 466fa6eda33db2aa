"""Geometry of the parts the cameras look at, in each part's own frame (m).

These numbers describe the models in ``models/`` (a test checks that they agree with the loaded SDF). Frames:
S is the back shell's top-face centre, P the phone body's top-face centre, O the dot target's top-face centre,
K the calibration board's top-face centre; each with +z up out of the face and +x along the long side.
"""

import numpy as np

SHELL_SIZE = (0.150, 0.070, 0.003)  # length (x), width (y), thickness (z) of the back shell S (m)
PHONE_SIZE = (0.150, 0.070, 0.007)  # length, width, thickness of the phone body P (m)

# The shell's camera window and the phone's red marker sit near the +x end, towards +y: this asymmetry fixes
# the corner order. Centre (x, y) in S or P (m) and side lengths (m).
SHELL_WINDOW_CENTER = (0.055, 0.020)
SHELL_WINDOW_SIZE = (0.018, 0.018)
PHONE_MARKER_CENTER = (0.055, 0.020)
PHONE_MARKER_SIZE = (0.012, 0.025)

# Four servo marks on the shell's top face (dark-blue discs near the corners, clear of the cup and the window),
# in the outline-corner order; the closed-loop place servos on their image centroids.
SHELL_MARK_CENTERS = ((0.069, 0.024), (-0.069, 0.024), (-0.069, -0.024), (0.069, -0.024))
SHELL_MARK_DIAMETER = 0.005

# Two square through-holes in the shell over two sight dots on the phone, at the same (x, y) in S and P: seated,
# each dot is centred under its hole, 3 mm (the shell's thickness) below the hole's rim. Dot 0 (+x) is yellow,
# dot 1 (-x) magenta. The eye-in-hand place servo looks at each dot through its hole.
SIGHT_CENTERS = ((0.035, -0.012), (-0.035, -0.012))
SHELL_HOLE_SIZE = 0.014  # side of the square holes (m)
SIGHT_DOT_DIAMETER = 0.005

# The shell seated on the phone: shell bottom on phone top, outlines aligned.
X_PS_SEATED = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, 1.0, SHELL_SIZE[2]], [0, 0, 0, 1.0]])
# The tool's grasp of the shell: cup face G on the shell's top-face centre S, cup axis into the face
# (z_G = -z_S), x_G = -x_S (the arm's natural wrist orientation over a part lying along the world x axis).
X_SG_GRASP = np.diag([-1.0, 1.0, -1.0, 1.0])

DOT_PITCH = 0.040  # spacing of the 3 x 3 dot grid of the target O (m)
DOT_DIAMETER = 0.012  # (m); the dot at (+pitch, +pitch) is larger, the asymmetric one
DOT_BIG_DIAMETER = 0.018

BOARD_SQUARE = 0.020  # chessboard square side (m)
BOARD_INNER_CORNERS = (9, 6)  # inner corners along x and y (OpenCV's pattern size)


def outline_corners(size) -> np.ndarray:
    """The 4 top-face outline corners of a box part in its frame, in a fixed order (4 x 3, m).

    Order: (+x, +y), (-x, +y), (-x, -y), (+x, -y): counter-clockwise seen from above, starting at the corner
    nearest the asymmetric feature.
    """
    hx, hy = size[0] / 2, size[1] / 2
    return np.array([[hx, hy, 0.0], [-hx, hy, 0.0], [-hx, -hy, 0.0], [hx, -hy, 0.0]])


def shell_corners() -> np.ndarray:
    """Outline corners of the back shell in S (4 x 3, m); see :func:`outline_corners` for the order."""
    return outline_corners(SHELL_SIZE)


def phone_corners() -> np.ndarray:
    """Outline corners of the phone body in P (4 x 3, m); see :func:`outline_corners` for the order."""
    return outline_corners(PHONE_SIZE)


def shell_marks() -> np.ndarray:
    """Centres of the shell's four servo marks in S (4 x 3, m), in the order of :func:`outline_corners`."""
    return np.array([[x, y, 0.0] for x, y in SHELL_MARK_CENTERS])


def sight_centers() -> np.ndarray:
    """Centres of the phone's two sight dots in P, and of the shell's holes in S (2 x 3, m), dot 0 first."""
    return np.array([[x, y, 0.0] for x, y in SIGHT_CENTERS])


def dot_centers() -> np.ndarray:
    """Centres of the nine target dots in O, row by row from (-pitch, -pitch) (9 x 3, m)."""
    g = (np.arange(3) - 1) * DOT_PITCH
    return np.array([[x, y, 0.0] for y in g for x in g])


def board_corners() -> np.ndarray:
    """Inner chessboard corners in K in OpenCV's order: x fastest, starting at (-x, -y) (54 x 3, m)."""
    nx, ny = BOARD_INNER_CORNERS
    xs = (np.arange(nx) - (nx - 1) / 2) * BOARD_SQUARE
    ys = (np.arange(ny) - (ny - 1) / 2) * BOARD_SQUARE
    return np.array([[x, y, 0.0] for y in ys for x in xs])
