"""Sampled-data stability of the visual loops: a continuous arm driven by a twist held between camera samples.

Pure numpy/scipy; no Drake. The loop around its goal is linear:

- the arm and its inner loop, x' = A x + B u (continuous; u the commanded tool twist, held by a zero-order hold),
- the features' error, e = C x (for a visual loop, the interaction matrix times the tool's pose deviation),
- a discrete controller sampled every T seconds: z_{k+1} = Ac z_k + Bc e_k, u_k = Cc z_k + Dc e_k,
- the camera's output delay of d whole frames (the controller at t_k sees the image captured at t_{k-d}) and a
  processing latency tau in [0, T) (the twist computed from that image starts tau after t_k).

:func:`closed_loop_matrix` builds the discrete closed loop; its eigenvalues (:func:`spectral_radius`) inside the
unit circle mean the loop is stable, and :func:`critical_gain` finds by bisection the gain scale where the
largest leaves it. In the ideal limit (x' = u, e = x, u = -k e) the error contracts by (1 - kT) per sample and
the boundary is kT < 2 sin(pi / (2 (2d + 1))) (:func:`ideal_critical_gain`): the roots of z^(d+1) - z^d + kT.
"""

import numpy as np
from scipy.linalg import expm


class StabilityError(ValueError):
    """Inputs a stability analysis cannot use (shapes, non-positive period, negative delay)."""


def ideal_critical_gain(T: float, d: int) -> float:
    """The largest k (1/s) for which e_{k+1} = e_k - k T e_{k-d} is stable: 2 sin(pi / (2 (2d + 1))) / T."""
    if not T > 0:
        raise StabilityError(f"T: the sample period must be > 0 (got {T})")
    if d < 0 or int(d) != d:
        raise StabilityError(f"d: the delay must be a whole number of frames >= 0 (got {d})")
    return 2.0 * np.sin(np.pi / (2 * (2 * d + 1))) / T


def ideal_loop_eigenvalues(kT: float, d: int) -> np.ndarray:
    """The roots of z^(d+1) - z^d + kT: the ideal loop's eigenvalues (one per sample of state)."""
    coefficients = np.zeros(d + 2)  # z^(d+1), z^d, ..., z^0
    coefficients[0], coefficients[1] = 1.0, -1.0
    coefficients[d + 1] += kT
    return np.roots(coefficients)


def zoh_discretize(A, B, T: float, tau: float = 0.0):
    """Exact discretisation over T of x' = A x + B u with u held, starting tau after the sample.

    Returns (Phi, Gamma0, Gamma1) with x_{k+1} = Phi x_k + Gamma0 u_k + Gamma1 u_{k-1}: u_{k-1} acts on
    [t_k, t_k + tau), u_k on [t_k + tau, t_{k+1}).
    """
    A, B = np.atleast_2d(np.asarray(A, float)), np.atleast_2d(np.asarray(B, float))
    n, m = B.shape
    if A.shape != (n, n):
        raise StabilityError(f"A: expected {n} x {n} for B of shape {B.shape} (got {A.shape})")
    if not T > 0:
        raise StabilityError(f"T: the sample period must be > 0 (got {T})")
    if not 0 <= tau < T:
        raise StabilityError(f"tau: the latency must be in [0, T) (got {tau} for T = {T})")

    def integral(h):  # (e^{A h}, int_0^h e^{A s} ds B) from one exponential of the augmented matrix
        M = np.zeros((n + m, n + m))
        M[:n, :n], M[:n, n:] = A, B
        E = expm(M * h)
        return E[:n, :n], E[:n, n:]

    Phi, _ = integral(T)
    Phi_late, G_late = integral(T - tau)  # u_k over the last T - tau of the period
    _, G_early = integral(tau)  # u_{k-1} over the first tau, then carried by e^{A (T - tau)}
    return Phi, G_late, Phi_late @ G_early


def stepped_discretize(F, G, h: float, T: float, tau: float = 0.0):
    """:func:`zoh_discretize` for an arm that is itself discrete: x_{n+1} = F x_n + G u_n every step h (a
    discrete plant), with u held over the camera period T and switched tau after the sample.

    T and tau must be whole multiples of h (to 1e-6 of a step). Returns (Phi, Gamma0, Gamma1) with the same
    meaning as :func:`zoh_discretize`: with F = e^{A h} and G = int_0^h e^{A s} ds B both give the same.
    """
    F, G = np.atleast_2d(np.asarray(F, float)), np.atleast_2d(np.asarray(G, float))
    n = F.shape[0]
    if F.shape != (n, n) or G.shape[0] != n:
        raise StabilityError(f"F, G: expected F n x n and G with n rows (got {F.shape} and {G.shape})")
    if not h > 0 or not T > 0:
        raise StabilityError(f"h, T: the plant step and the sample period must be > 0 (got {h}, {T})")
    if not 0 <= tau < T:
        raise StabilityError(f"tau: the latency must be in [0, T) (got {tau} for T = {T})")
    steps, late = T / h, tau / h
    for name, value in (("T", steps), ("tau", late)):
        if abs(value - round(value)) > 1e-6:
            raise StabilityError(f"{name}: must be a whole number of plant steps h = {h} (got {value:.6g} steps)")
    N, m = int(round(steps)), int(round(late))
    powers = [np.eye(n)]
    for _ in range(N):
        powers.append(F @ powers[-1])
    # x_N = F^N x_0 + sum_{j < m} F^(N-1-j) G u_{k-1} + sum_{j >= m} F^(N-1-j) G u_k
    Gamma1 = sum((powers[N - 1 - j] @ G for j in range(m)), np.zeros_like(G))
    Gamma0 = sum((powers[N - 1 - j] @ G for j in range(m, N)), np.zeros_like(G))
    return powers[N], Gamma0, Gamma1


def closed_loop_matrix(Phi, Gamma0, Gamma1, C, controller, d: int) -> np.ndarray:
    """The discrete closed loop's state matrix.

    Args:
        Phi, Gamma0, Gamma1: the held arm over one period (see :func:`zoh_discretize`).
        C: the error map, e = C x (m x n).
        controller: (Ac, Bc, Cc, Dc) of the discrete controller from e to u, or a single matrix Dc (u = Dc e).
        d: whole frames of camera delay.

    Returns:
        The matrix of the state [x_k; e_{k-1}; ...; e_{k-d}; z_k; u_{k-1}] (u_{k-1} only with a latency; the
        loop is stable when its spectral radius is below 1).
    """
    Phi, Gamma0, Gamma1, C = (np.atleast_2d(np.asarray(a, float)) for a in (Phi, Gamma0, Gamma1, C))
    n, m_u = Gamma0.shape
    m_e = C.shape[0]
    if C.shape[1] != n:
        raise StabilityError(f"C: expected {n} columns (got shape {C.shape})")
    if d < 0 or int(d) != d:
        raise StabilityError(f"d: the delay must be a whole number of frames >= 0 (got {d})")
    if isinstance(controller, tuple):
        Ac, Bc, Cc, Dc = (np.atleast_2d(np.asarray(a, float)) for a in controller)
    else:
        Dc = np.atleast_2d(np.asarray(controller, float))
        Ac, Bc, Cc = np.zeros((0, 0)), np.zeros((0, m_e)), np.zeros((m_u, 0))
    if Dc.shape != (m_u, m_e):
        raise StabilityError(f"controller: Dc must be {m_u} x {m_e} (got {Dc.shape})")
    n_z = Ac.shape[0]
    n_u = m_u if np.any(Gamma1) else 0  # u_{k-1} is state only when a latency carries it into the period
    size = n + d * m_e + n_z + n_u
    M = np.zeros((size, size))
    ix = slice(0, n)
    iz = slice(n + d * m_e, n + d * m_e + n_z)
    iu = slice(n + d * m_e + n_z, size)

    def e_seen_rows():
        """The error the controller uses at k, as rows over the state: C x_k, or the oldest delayed one."""
        rows = np.zeros((m_e, size))
        if d == 0:
            rows[:, ix] = C
        else:
            rows[:, n + (d - 1) * m_e:n + d * m_e] = np.eye(m_e)
        return rows

    E = e_seen_rows()
    U = Dc @ E  # u_k = Cc z_k + Dc e_seen
    U[:, iz] += Cc
    M[ix, :] = Phi @ np.eye(size)[ix, :] + Gamma0 @ U
    if n_u:
        M[ix, iu] += Gamma1
    if d > 0:  # the delay line: e_k = C x_k enters, the others move down
        M[n:n + m_e, ix] = C
        for j in range(1, d):
            M[n + j * m_e:n + (j + 1) * m_e, n + (j - 1) * m_e:n + j * m_e] = np.eye(m_e)
    M[iz, :] = Bc @ E
    M[iz, iz] += Ac
    if n_u:
        M[iu, :] = U
    return M


def spectral_radius(M) -> float:
    """The largest eigenvalue modulus of M (0 for an empty matrix)."""
    M = np.atleast_2d(np.asarray(M, float))
    return float(np.max(np.abs(np.linalg.eigvals(M)))) if M.size else 0.0


def critical_gain(matrix_of_gain, *, low: float, high: float, rel_tol: float = 1e-9) -> float:
    """The gain g in [low, high] where ``spectral_radius(matrix_of_gain(g))`` crosses 1, by bisection.

    The loop must be stable at ``low`` and unstable at ``high``.
    """
    if not 0 <= low < high:
        raise StabilityError(f"low, high: need 0 <= low < high (got {low}, {high})")
    if spectral_radius(matrix_of_gain(low)) >= 1.0:
        raise StabilityError(f"low: the loop is not stable at gain {low}")
    if spectral_radius(matrix_of_gain(high)) < 1.0:
        raise StabilityError(f"high: the loop is still stable at gain {high}; raise it")
    while high - low > rel_tol * high:
        mid = 0.5 * (low + high)
        if spectral_radius(matrix_of_gain(mid)) < 1.0:
            low = mid
        else:
            high = mid
    return 0.5 * (low + high)
