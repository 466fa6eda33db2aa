"""Visual servoing laws: image-based (seed 000 eq 24-28) and position-based PI (seed 001 eq 11-12).

The laws see only features, estimates and calibration, never images or robots (as in ViSP's vpServo). Camera
twists here follow the visual-servoing literature: ``v_C`` = [v; w] (linear then angular, m/s and rad/s) of
the camera frame C expressed in C. Drake orders spatial velocities [w; v]; :func:`vw_to_wv` and
:func:`wv_to_vw` are the only conversions, and every 6-vector name says which order it is in.

Image points are normalised, undistorted coordinates (x, y) = (X/Z, Y/Z) in the camera frame (+z forward, +x
right, +y down).
"""

import dataclasses as dc

import numpy as np

from eyehand.vision.se3 import rotation_log
from eyehand.vision.servo.target_motion import ALPHA_BETA_STATE_SIZE, alpha_beta_pose_step, follow_twist

INTERACTION_CHOICES = ("current", "desired", "mean")
MOVING_CHOICES = ("part", "cameras")
_NULL_SPACE_DAMPING = 0.1  # of the largest singular value, for the second task of a staged scheme


class ServoError(ValueError):
    """Inputs a servo law cannot use (wrong shapes, non-positive depth, non-finite values)."""


def vw_to_wv(V_vw: np.ndarray) -> np.ndarray:
    """[v; w] (visual-servoing order) to [w; v] (Drake's order)."""
    V_vw = np.asarray(V_vw, float)
    if V_vw.shape != (6,):
        raise ServoError(f"V_vw: expected a 6-vector (got shape {V_vw.shape})")
    return np.concatenate([V_vw[3:], V_vw[:3]])


def wv_to_vw(V_wv: np.ndarray) -> np.ndarray:
    """[w; v] (Drake's order) to [v; w] (visual-servoing order)."""
    V_wv = np.asarray(V_wv, float)
    if V_wv.shape != (6,):
        raise ServoError(f"V_wv: expected a 6-vector (got shape {V_wv.shape})")
    return np.concatenate([V_wv[3:], V_wv[:3]])


def point_interaction_matrix(xy: np.ndarray, Z: np.ndarray) -> np.ndarray:
    """The 2N x 6 interaction matrix of N image points for the camera twist [v; w] in C.

    For a static point at depth Z seen at (x, y): d(x, y)/dt = L v_C with
    L = [[-1/Z, 0, x/Z, x y, -(1 + x^2), y], [0, -1/Z, y/Z, 1 + y^2, -x y, -x]].
    """
    xy = np.asarray(xy, float).reshape(-1, 2)
    Z = np.broadcast_to(np.asarray(Z, float), (len(xy),))
    if not (np.isfinite(xy).all() and np.isfinite(Z).all()):
        raise ServoError("xy, Z: must be finite")
    if (Z <= 0).any():
        raise ServoError(f"Z: depths must be > 0 (got {Z[Z <= 0][:3].tolist()})")
    x, y = xy[:, 0], xy[:, 1]
    L = np.zeros((2 * len(xy), 6))
    L[0::2] = np.column_stack([-1 / Z, 0 * x, x / Z, x * y, -(1 + x**2), y])
    L[1::2] = np.column_stack([0 * x, -1 / Z, y / Z, 1 + y**2, -x * y, -x])
    return L


def ibvs_twist(xy: np.ndarray, xy_desired: np.ndarray, Z: np.ndarray, Z_desired: np.ndarray, *, gain: float,
               interaction: str = "current") -> tuple[np.ndarray, np.ndarray]:
    """Seed 000 eq 28, u = -k L+ e, for point features: the camera twist v_C = [v; w] and the error e.

    Args:
        xy, xy_desired: N x 2 current and desired normalised image points (N >= 3 for a full-rank L).
        Z, Z_desired: current (estimated) and desired depths of the points (m).
        gain: k (1/s).
        interaction: "current" L(s, Z), "desired" L(s*, Z*), or "mean" of the two (Malis's choice).

    Returns:
        (v_C [v; w] in m/s and rad/s, e = s - s* flattened).
    """
    if interaction not in INTERACTION_CHOICES:
        raise ServoError(f"interaction: must be one of {', '.join(INTERACTION_CHOICES)} (got {interaction!r})")
    if not gain > 0:
        raise ServoError(f"gain: must be > 0 (got {gain})")
    xy = np.asarray(xy, float).reshape(-1, 2)
    xy_desired = np.asarray(xy_desired, float).reshape(-1, 2)
    if xy.shape != xy_desired.shape:
        raise ServoError(f"xy_desired: shape {xy_desired.shape} differs from xy's {xy.shape}")
    e = (xy - xy_desired).ravel()
    if interaction == "current":
        L = point_interaction_matrix(xy, Z)
    elif interaction == "desired":
        L = point_interaction_matrix(xy_desired, Z_desired)
    else:
        L = 0.5 * (point_interaction_matrix(xy, Z) + point_interaction_matrix(xy_desired, Z_desired))
    return -gain * np.linalg.pinv(L) @ e, e


def pose_error_camera(X_CO: np.ndarray, X_CO_desired: np.ndarray) -> np.ndarray:
    """The PBVS error e_t (seed 001): [p_err; theta u] of the target pose in the camera frame (m, rad).

    e = [p_CO - p_CO_desired; theta u] with theta u the rotation vector of R_CO R_CO_desired^T.
    """
    X_CO, X_CO_desired = np.asarray(X_CO, float), np.asarray(X_CO_desired, float)
    return np.concatenate([X_CO[:3, 3] - X_CO_desired[:3, 3], rotation_log(X_CO[:3, :3] @ X_CO_desired[:3, :3].T)])


class PiLaw:
    """Seed 001 eq 11, U = Kp e + Ki sum(e), with integrator anti-windup, one call per control step.

    ``e`` is the target's pose error in the camera frame (see :func:`pose_error_camera`), [p; theta u]. The
    camera must move so that the target's position error shrinks: a target that appears too far along +x
    needs the camera to move +x, so the commanded camera velocity is ``+(Kp e + Ki sum e)`` for the position
    part; for the rotation, the camera turns by theta u as well (both signs are checked by a one-step test).
    Anti-windup: a component integrates only while its error is within ``integrate_band`` (the camera is an
    integrator, so an integral filled during a large transient would take many time constants to bleed off),
    the sum is clamped so that |Ki sum(e)| stays below ``windup_limit``, and it is frozen while the output
    saturates.
    """

    def __init__(self, Kp, Ki, *, period: float, windup_limit, output_limit,
                 integrate_band=(0.005,) * 3 + (0.0175,) * 3):  # 5 mm and 1 deg
        self.Kp = np.broadcast_to(np.asarray(Kp, float), (6,)).copy()
        self.Ki = np.broadcast_to(np.asarray(Ki, float), (6,)).copy()
        self.windup_limit = np.broadcast_to(np.asarray(windup_limit, float), (6,)).copy()
        self.output_limit = np.broadcast_to(np.asarray(output_limit, float), (6,)).copy()
        self.integrate_band = np.broadcast_to(np.asarray(integrate_band, float), (6,)).copy()
        if not period > 0:
            raise ServoError(f"period: must be > 0 (got {period})")
        self.period = period

    def step(self, e: np.ndarray, integral: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One sample: returns (v_C = [v; w] in C, the new integral sum(e) T)."""
        e = np.asarray(e, float)
        if e.shape != (6,) or not np.isfinite(e).all():
            raise ServoError(f"e: expected a finite 6-vector (got {e})")
        candidate = integral + np.where(np.abs(e) <= self.integrate_band, e, 0.0) * self.period
        with np.errstate(divide="ignore", invalid="ignore"):
            bound = np.where(self.Ki > 0, self.windup_limit / self.Ki, np.inf)
        candidate = np.clip(candidate, -bound, bound)
        U = self.Kp * e + self.Ki * candidate
        saturated = np.abs(U) > self.output_limit
        new_integral = np.where(saturated & (np.sign(e) == np.sign(U)), integral, candidate)
        U = np.clip(self.Kp * e + self.Ki * new_integral, -self.output_limit, self.output_limit)
        return U, new_integral


def saturate_twist(V_vw: np.ndarray, v_max: float, w_max: float) -> np.ndarray:
    """Scales the whole twist by one factor so that |v| <= v_max and |w| <= w_max: the direction is kept."""
    V_vw = np.asarray(V_vw, float)
    scale = max(1.0, np.linalg.norm(V_vw[:3]) / v_max, np.linalg.norm(V_vw[3:]) / w_max)
    return V_vw / scale


def camera_to_tool_twist(v_C_vw: np.ndarray, R_WC: np.ndarray, p_CG_W: np.ndarray) -> np.ndarray:
    """Seed 001 eq 12: a camera twist [v; w] in C as the tool's twist V_WG = [w; v] in W (Drake order).

    The camera and the tool are one rigid body: w_G = R_WC w_C, v_G = R_WC v_C + w_G x p_CG_W.
    """
    v_C_vw = np.asarray(v_C_vw, float)
    w_W = R_WC @ v_C_vw[3:]
    v_W = R_WC @ v_C_vw[:3] + np.cross(w_W, p_CG_W)
    return np.concatenate([w_W, v_W])


def twist_transform(X_BA: np.ndarray) -> np.ndarray:
    """6 x 6 map of a rigid body's twist [v; w] about A's origin, expressed in A, to the same twist about B's
    origin, expressed in B (the adjoint of X_BA in [v; w] order)."""
    X_BA = np.asarray(X_BA, float)
    R, p = X_BA[:3, :3], X_BA[:3, 3]
    p_hat = np.array([[0, -p[2], p[1]], [p[2], 0, -p[0]], [-p[1], p[0], 0]])
    T = np.zeros((6, 6))
    T[:3, :3], T[:3, 3:], T[3:, 3:] = R, p_hat @ R, R
    return T


def _stage_jacobian(xy, Z, X_CL, moving: str = "part") -> np.ndarray:
    """d(s)/dt of points seen by camera C for a twist [v; w] about L in L: of the body that carries the points
    in front of static cameras (``moving`` "part"), or of the rig that carries the cameras past static points
    ("cameras").

    A static point seen by a camera moving with twist V_C (about C's origin, in C) moves as ds/dt = L(s, Z) V_C;
    a body point moving with V_C is seen as if the camera moved by -V_C, so ds/dt = -L(s, Z) V_C; and
    V_C = T(X_CL) V_L.
    """
    sign = -1.0 if moving == "part" else 1.0
    return sign * point_interaction_matrix(xy, Z) @ twist_transform(X_CL)


# A part lying on the table is flat to within the calibration's errors (3 deg of hand-eye rotation, some 4 deg
# of shear from 3 % of intrinsic error): an outline pose whose face normal leans further is a bad fit (an
# outline cut by the bellows), not a measurement of the part.
MAX_FACE_TILT_DEG = 10.0


def lies_flat(normal_W, max_tilt_deg: float = MAX_FACE_TILT_DEG) -> bool:
    """Whether a face normal (in W) is within ``max_tilt_deg`` of the world's up."""
    n = np.asarray(normal_W, float)
    norm = np.linalg.norm(n)
    return bool(np.isfinite(n).all() and norm > 0 and n[2] / norm >= np.cos(np.radians(max_tilt_deg)))


def task_jacobians(tasks, *, interaction: str = "current", moving: str = "part") -> tuple[list, list]:
    """Each task's stacked Jacobian J (rows: its blocks' points, each x then y; columns: the twist [v; w] about L's
    origin in L) and error e = s - s*, as :func:`binocular_ibvs_twist` takes them (same ``tasks``,
    ``interaction`` and ``moving``): the features change by J V under the twist V.

    Raises:
        ServoError: a block's xy_desired of another shape than its xy, or no points.
    """
    Js, es = [], []
    for i, task in enumerate(tasks):
        J_rows, e_rows = [], []
        for j, block in enumerate(task):
            xy = np.asarray(block["xy"], float).reshape(-1, 2)
            xy_d = np.asarray(block["xy_desired"], float).reshape(-1, 2)
            if xy.shape != xy_d.shape or len(xy) == 0:
                raise ServoError(f"tasks[{i}][{j}].xy_desired: shape {xy_d.shape} differs from xy's {xy.shape}")
            X_CL = np.asarray(block["X_CL"], float)
            if interaction == "current":
                J = _stage_jacobian(xy, block["Z"], X_CL, moving)
            elif interaction == "desired":
                J = _stage_jacobian(xy_d, block["Z_desired"], X_CL, moving)
            else:
                J = 0.5 * (_stage_jacobian(xy, block["Z"], X_CL, moving)
                           + _stage_jacobian(xy_d, block["Z_desired"], X_CL, moving))
            J_rows.append(J)
            e_rows.append((xy - xy_d).ravel())
        Js.append(np.vstack(J_rows))
        es.append(np.concatenate(e_rows))
    return Js, es


def binocular_ibvs_twist(tasks, *, gain: float, interaction: str = "current", moving: str = "part",
                         basis=None) -> tuple[np.ndarray, list]:
    """Seed 000 eq 24-28 on point features of two cameras: the twist of the part carried in front of static
    cameras (``moving`` "part", eye-to-hand) or of the cameras carried past static points ("cameras",
    eye-in-hand; the rig and the tool are one rigid body).

    Each task is a list of camera blocks; a block is a dict with ``xy``, ``xy_desired`` (N x 2 normalised
    points in its camera C), ``Z``, ``Z_desired`` (N depths, m) and ``X_CL`` (4 x 4, the reference camera L in
    C; identity for L itself). A task's rows stack its blocks' J = -L T(X_CL) (part) or +L T(X_CL) (cameras)
    (see :func:`_stage_jacobian`) and errors e = s - s*. One task: V = -k J+ e. Two tasks: the second runs in
    the first's null space (task priority, Siciliano & Slotine), V = J1+ (-k e1) + (J2 P1)# (-k e2 - J2 J1+
    (-k e1)), P1 = I - J1+ J1, with the damped pseudo-inverse (damping 0.1 of the largest singular value):
    seed 000's staged scheme keeps the left side on target while the right side is servoed. ``interaction``
    picks L at the current features, the desired ones or their mean. ``basis`` (6 x m) restricts the twist to
    the span of its columns: every task's J becomes J B, the law runs on the m degrees of freedom it names, and
    V = B z (one task: V = B (J B)+ (-k e)). The servos use translation and the turn about the world's vertical,
    the tilt levelled by kinematics (:func:`level_rotation_vector`): eye-in-hand, two dots leave the turn about
    the line through them nearly unseen, and a plain pseudo-inverse answers a residual with a fast spin about it;
    eye-to-hand, a believed calibration's errors make the goal's marks disagree with every pose, and a six-DOF
    law spreads that residual over a tilt and a yaw the seat's contact then turns into a yaw error.

    Returns:
        (V_L = [v; w] of the part (or of the cameras) about L's origin, in L (m/s, rad/s); [e_1, e_2] the
        tasks' errors).
    """
    if interaction not in INTERACTION_CHOICES:
        raise ServoError(f"interaction: must be one of {', '.join(INTERACTION_CHOICES)} (got {interaction!r})")
    if moving not in MOVING_CHOICES:
        raise ServoError(f"moving: must be one of {', '.join(MOVING_CHOICES)} (got {moving!r})")
    if not gain > 0:
        raise ServoError(f"gain: must be > 0 (got {gain})")
    if not 1 <= len(tasks) <= 2:
        raise ServoError(f"tasks: expected one or two (got {len(tasks)})")
    Js, es = task_jacobians(tasks, interaction=interaction, moving=moving)
    B = np.eye(6)
    if basis is not None:
        B = np.asarray(basis, float)
        if B.ndim != 2 or B.shape[0] != 6 or not np.isfinite(B).all():
            raise ServoError(f"basis: expected a finite 6 x m matrix (got shape {B.shape})")
        Js = [J @ B for J in Js]
    J1_pinv = np.linalg.pinv(Js[0])
    V = J1_pinv @ (-gain * es[0])
    if len(tasks) == 2:
        P1 = np.eye(B.shape[1]) - J1_pinv @ Js[0]
        A = Js[1] @ P1
        # Damped least squares: near the first task's goal some null-space directions barely move the second
        # task's features, and a plain pseudo-inverse would command large motions along them.
        damping = _NULL_SPACE_DAMPING * np.linalg.norm(A, 2)
        # With a basis the first task can take every degree of freedom (two marks in one camera, four DOF): A is
        # then rounding noise, some 1e-16 of J2, and its pseudo-inverse would blow it up; 1e-9 of J2 is far above
        # that and far below any direction a task leaves free.
        if damping > 1e-9 * _NULL_SPACE_DAMPING * np.linalg.norm(Js[1], 2):
            A_pinv = A.T @ np.linalg.inv(A @ A.T + damping**2 * np.eye(len(A)))
            V = V + A_pinv @ (-gain * es[1] - Js[1] @ V)
    V = B @ V
    if not np.isfinite(V).all():
        raise ServoError("the interaction matrix is singular for these features")
    return V, es


def level_rotation_vector(R_WG) -> np.ndarray:
    """The rotation vector (W, rad) of the least turn that points the cup axis z_G straight down (the phone lies
    flat: a tool levelled by the arm's exact kinematics holds the shell flat over it)."""
    z_G, down_W = np.asarray(R_WG, float)[:, 2], np.array([0.0, 0.0, -1.0])
    axis = np.cross(z_G, down_W)
    sin = np.linalg.norm(axis)
    if sin < 1e-12:
        return np.zeros(3)
    return np.arctan2(sin, z_G @ down_W) * axis / sin


def yaw_and_translation_basis(up_L) -> np.ndarray:
    """The 6 x 4 basis of twists [v; w] in L with translation and the turn about ``up_L`` (the world's vertical in
    L) only, for :func:`binocular_ibvs_twist`."""
    basis = np.zeros((6, 4))
    basis[:3, :3], basis[3:, 3] = np.eye(3), np.asarray(up_L, float)
    return basis


def pair_frame(p_a, p_b, z) -> np.ndarray:
    """The 4 x 4 frame of a pair of points (in their frame L): origin at their midpoint, z along ``z``, x along
    a - b made perpendicular to z, y = z x x. Two points fix a position and one direction; ``z`` (the plane's
    normal, from elsewhere) fixes the rest."""
    p_a, p_b = np.asarray(p_a, float), np.asarray(p_b, float)
    z = np.asarray(z, float)
    if not (np.isfinite(p_a).all() and np.isfinite(p_b).all() and np.isfinite(z).all()):
        raise ServoError("pair_frame: points and normal must be finite")
    z = z / np.linalg.norm(z)
    x = (p_a - p_b) - ((p_a - p_b) @ z) * z
    if np.linalg.norm(x) < 1e-9:
        raise ServoError("pair_frame: the two points lie along the normal")
    x /= np.linalg.norm(x)
    X = np.eye(4)
    X[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    X[:3, 3] = 0.5 * (p_a + p_b)
    return X


def ray_plane_points(xy, X_LC, normal, offset) -> np.ndarray:
    """Where the rays of normalised image points ``xy`` (N x 2) of camera C (at ``X_LC`` in L) meet the plane
    normal . p = offset (in L, m): N x 3 points in L. A monocular stand-in for triangulation where the plane is
    known (a part on the table)."""
    xy = np.asarray(xy, float).reshape(-1, 2)
    X_LC, n = np.asarray(X_LC, float), np.asarray(normal, float)
    d = np.column_stack([xy, np.ones(len(xy))]) @ X_LC[:3, :3].T
    denominator = d @ n
    if (np.abs(denominator) < 1e-9).any():
        raise ServoError("ray_plane_points: a ray runs parallel to the plane")
    s = (offset - X_LC[:3, 3] @ n) / denominator
    if (s <= 0).any():
        raise ServoError("ray_plane_points: the plane lies behind the camera")
    return X_LC[:3, 3] + s[:, None] * d


def probe_sample(xy, seen, z, xy0, seen0, z0, slope, slope_ok, *, min_dz: float, rest: bool = False):
    """One sample of a straight probe (the tool moved along the world's vertical, the features watched): each
    feature's motion per metre of the tool's height (in the image: the parallax a servo's goal needs; or
    triangulated: the world's vertical as the believed rig sees it).

    ``xy``, ``seen`` (N x D features in any consistent unit, N flags) and ``z`` (m, the tool's height) are this
    sample's; ``xy0``, ``seen0``, ``z0`` (N each) every feature's reference, ``slope`` (N x D, per metre) and
    ``slope_ok`` (N) its measurement so far; all start at zero. With ``rest`` the tool stands still before the probe
    (the servo converged): the last sample that sees any feature gives the references (a feature it does not see has
    none), and nothing is measured. In the probe a feature with no reference takes the first sample that sees it;
    each sample that sees it at least ``min_dz`` away measures its slope again (the last, at the probe's end where
    the tool stands still, counts); a sample that does not see it keeps what was measured. So a lost frame (nothing
    seen) at either end costs nothing: trials 22 and 24 of the ``faults`` sweep began their probe on a lost frame,
    took it as the reference and measured nothing. Returns the new (xy0, seen0, z0, slope, slope_ok).
    """
    seen, seen0, slope_ok = (np.asarray(a, float).ravel() > 0.5 for a in (seen, seen0, slope_ok))
    z0 = np.asarray(z0, float).ravel().copy()
    xy, xy0, slope = (np.asarray(a, float) for a in (xy, xy0, slope))
    n = len(seen)
    if not (len(seen0) == len(slope_ok) == len(z0) == n and n > 0 and xy.size == xy0.size == slope.size
            and xy.size % n == 0):
        raise ServoError(f"probe_sample: expected one row per feature (got {xy.size} values for {n} flags, "
                         f"{len(seen0)} references)")
    xy, xy0, slope = (a.reshape(n, -1) for a in (xy, xy0, slope))
    if not min_dz > 0:
        raise ServoError(f"min_dz: must be > 0 (got {min_dz})")
    start = seen if rest else seen & ~seen0
    xy0, z0 = np.where(start[:, None], xy, xy0), np.where(start, z, z0)
    # At rest a frame that sees anything is the reference: a feature it misses has none (an older one, from
    # elsewhere on the servo's way, would mix that motion into the slope); a lost frame keeps the last.
    seen0 = (seen if seen.any() else seen0) if rest else seen0 | start
    dz = z - z0
    measure = seen & seen0 & (np.abs(dz) >= min_dz) & (not rest)
    slope = np.where(measure[:, None], (xy - xy0) / np.where(measure, dz, 1.0)[:, None], slope)
    return xy0, seen0.astype(float), z0, slope, (slope_ok | measure).astype(float)


# Laws as objects: what a visual servo controller (eyehand.systems.servo.visual_servo_controller) runs, after
# ViSP's vpServo. A law sees only its task (features and goals, no images, robots or parts) and, for a law that
# predicts the target's motion in W, the camera's pose there as the controller believes it; it keeps what it
# remembers between samples (an integral, a filter) in a flat state vector that the controller holds.
@dc.dataclass(frozen=True)
class PointTask:
    """N image points of one camera and where they must be seen: normalised, undistorted ``xy`` and
    ``xy_desired`` (N x 2) and the points' depths ``Z``, ``Z_desired`` (N, m)."""

    xy: np.ndarray
    xy_desired: np.ndarray
    Z: np.ndarray
    Z_desired: np.ndarray


@dc.dataclass(frozen=True)
class PoseTask:
    """The target's pose in the camera ``X_CO`` and where it must be, ``X_CO_desired`` (4 x 4, m)."""

    X_CO: np.ndarray
    X_CO_desired: np.ndarray


class IbvsLaw:
    """u = -k L+ e on a :class:`PointTask` of ``num_points`` points (seed 000 eq 28; ViSP's vpServo on
    vpFeaturePoint), the interaction matrix at the ``interaction`` features (:func:`ibvs_twist`). Converged while
    ||e|| (normalised image coordinates) is below ``tol``. No memory."""

    state_size = 0

    def __init__(self, *, num_points: int, gain: float, interaction: str = "current", tol: float = 0.01):
        if interaction not in INTERACTION_CHOICES:
            raise ValueError(f"interaction: must be one of {', '.join(INTERACTION_CHOICES)} (got {interaction!r})")
        if not gain > 0:
            raise ValueError(f"gain: must be > 0 (got {gain})")
        self.gain, self.interaction, self.tol = gain, interaction, tol
        self.error_size = 2 * num_points

    def initial_state(self) -> np.ndarray:
        return np.zeros(0)

    def hold(self, state: np.ndarray) -> np.ndarray:
        return state

    def step(self, task: PointTask, state: np.ndarray, X_WC: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One sample: (v_C = [v; w] in C, e, the new state); the camera's pose ``X_WC`` is not needed."""
        v_C, e = ibvs_twist(task.xy, task.xy_desired, task.Z, task.Z_desired, gain=self.gain,
                            interaction=self.interaction)
        return v_C, e, state

    def converged(self, e: np.ndarray) -> bool:
        return bool(np.linalg.norm(e) < self.tol)


class PbvsPiLaw:
    """Seed 001's PI law (eq 11, :class:`PiLaw`) on a :class:`PoseTask`'s error e = [p; theta u]
    (:func:`pose_error_camera`), with optionally the target's motion predicted and fed forward (``predictor`` =
    (alpha, beta): an alpha-beta filter of the target's pose in W, eyehand.vision.servo.target_motion). Its state:
    the integral (6), then the filter. Converged while |p| <= ``tol_m`` and |theta| <= ``tol_rad``. Without a task
    (the target not seen) it keeps the integral and predicts afresh from the next one."""

    def __init__(self, *, Kp, Ki, period: float, v_max: float, w_max: float, windup_limit=(0.05,) * 3 + (0.2,) * 3,
                 predictor: tuple[float, float] | None = None, tol_m: float = 0.0005, tol_rad: float = np.radians(0.5)):
        if predictor is not None and not (0 < predictor[0] < 1 and 0 < predictor[1] < 2):
            raise ValueError(f"predictor: (alpha, beta) must be in (0, 1) x (0, 2) (got {predictor})")
        self.pi = PiLaw(Kp, Ki, period=period, windup_limit=windup_limit, output_limit=[v_max] * 3 + [w_max] * 3)
        self.period, self.predictor, self.tol_m, self.tol_rad = period, predictor, tol_m, tol_rad
        self.error_size = 6
        self.state_size = 6 + ALPHA_BETA_STATE_SIZE

    def initial_state(self) -> np.ndarray:
        return np.zeros(self.state_size)

    def hold(self, state: np.ndarray) -> np.ndarray:
        return np.concatenate([state[:6], np.zeros(self.state_size - 6)])

    def step(self, task: PoseTask, state: np.ndarray, X_WC: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One sample: (v_C = [v; w] in C, e, the new state); ``X_WC`` (4 x 4, the camera in W) places the
        target in W for the prediction."""
        e = pose_error_camera(task.X_CO, task.X_CO_desired)
        v_C, integral = self.pi.step(e, state[:6])
        motion = state[6:]
        if self.predictor is not None:
            motion = alpha_beta_pose_step(motion, X_WC @ task.X_CO, self.period, *self.predictor)
            v_C = v_C + follow_twist(motion, X_WC[:3, 3], X_WC[:3, :3])
        return v_C, e, np.concatenate([integral, motion])

    def converged(self, e: np.ndarray) -> bool:
        return bool(np.linalg.norm(e[:3]) <= self.tol_m and np.linalg.norm(e[3:]) <= self.tol_rad)
