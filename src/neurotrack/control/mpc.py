"""Linear time-varying MPC on the tracking-error dynamics (report eqs. 33, 34), solved by OSQP.

The error e = [e_D, e_L, e_θ] of (33) obeys (34). With the inputs δ = [δv, δω] =
[v − v_d, ω − ω_d] and (34) linearised about the reference (e = 0, δ = 0),

    ė = A(v_d, ω_d) e + B δ,   A = [[0, ω_d, 0], [−ω_d, 0, v_d], [0, 0, 0]],
                                B = [[−1, 0], [0, 0], [0, −1]]

(:func:`neurotrack.control.lqr.error_matrices`). Over a horizon of N stages of length T_m the
pair is discretised exactly (zero-order hold, :func:`zoh_matrices`) about the reference at
t_i = t + i·T_m, and the controller solves, each control period, the sparse QP

    min  Σ_{i<N} T_m (x_iᵀ Q x_i + δ_iᵀ R δ_i) + x_Nᵀ X x_N
    s.t. x_0 = e_0,  x_{i+1} = A_i x_i + B_i δ_i,
         v_min ≤ v_i + δv_i ≤ v_max,  |ω_i + δω_i| ≤ ω_max,
         |(v_i + δv_i) − (v_{i−1} + δv_{i−1})| ≤ a_max·T_m,  same for ω with α_max,

with X the LQR cost-to-go (continuous Riccati equation at the end of the horizon) and the
stage −1 command the one applied last. The command is the first move, v_r = v_d + δv_0,
ω_r = ω_d + δω_0, projected onto the bounds; its rates come from the plan's second move.
See docs/theory.md, "Linear time-varying MPC".

OSQP is the optional extra ``neurotrack[mpc]``; it is imported by :meth:`Mpc.reset`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg
import scipy.sparse as sp
from numba import njit

from neurotrack.control.lqr import error_matrices
from neurotrack.control.protocol import Command, Estimate, ReferenceState
from neurotrack.control.tracking_error import tracking_error
from neurotrack.errors import InputError
from neurotrack.reference import reference_from_config, reference_state

# Below this |ω T| the term (T − sin(ωT)/ω)/ω of B_d is taken from its series: the closed
# form subtracts two numbers that agree to ≈ (ωT)²/6 of their size.
SERIES_BELOW = 1e-3

# The terminal cost's Riccati equation is solved at |v| ≥ V_FLOOR, m/s: at v = ω = 0 the pair
# (A, B) is not stabilisable and X grows without bound (as for the LQR schedule).
V_FLOOR = 0.05

# Reference twists that differ by less than this (m/s, rad/s) count as unchanged: a circle's
# v_d, ω_d vary in the last bits with t, and each change of A_d or X refactorises the KKT.
SAME_TWIST = 1e-12

# The OSQP settings that decide the iterates, pinned so that a run does not depend on the
# installed version's defaults. adaptive_rho_interval > 0 makes the ρ updates iteration-based
# (interval 0 would time them against the factorisation: not reproducible); time_limit is
# left at OSQP's default (10¹⁰ s: off) for the same reason.
OSQP_SETTINGS: dict[str, Any] = {
    "verbose": False,
    "warm_starting": True,
    "polishing": False,
    "adaptive_rho": True,
    "adaptive_rho_interval": 25,
    "check_termination": 10,
    "rho": 0.1,
    "sigma": 1e-6,
    "alpha": 1.6,
    "scaling": 10,
}


def zoh_matrices(v: np.ndarray, omega: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation of the linearised error dynamics, per stage.

    A_d = exp(A T), B_d = ∫₀ᵀ exp(A τ) dτ · B for A, B of
    :func:`neurotrack.control.lqr.error_matrices`, in closed form (c = cos ωT, s = sin ωT):

        A_d = [[c, s, v(1 − c)/ω], [−s, c, v s/ω], [0, 0, 1]],
        B_d = [[−s/ω, −v(T − s/ω)/ω], [(1 − c)/ω, −v(1 − c)/ω²], [0, −T]],

    evaluated without cancellation: s/ω = T sinc, 1 − c = 2 sin²(ωT/2), and
    (T − s/ω)/ω = T² (θ − sin θ)/θ² (θ = ωT) from its series for |θ| < ``SERIES_BELOW``.
    Exact at ω = 0.

    Parameters
    ----------
    v, omega : ndarray, shape (N,)
        Reference speed v_i, m/s, and turn rate ω_i, rad/s, of each stage.
    step : float
        Stage length T, s.

    Returns
    -------
    A_d : ndarray, shape (N, 3, 3)
        State transition over one stage; dimensionless, m/rad in column e_θ.
    B_d : ndarray, shape (N, 3, 2)
        Input matrix over one stage, for δ = [δv m/s, δω rad/s] held over the stage: s, m·s/rad.
    """
    v = np.asarray(v, dtype=float)
    w = np.asarray(omega, dtype=float)
    big_t = float(step)
    theta = w * big_t
    c = np.cos(theta)
    s = np.sin(theta)
    # np.sinc(x) = sin(πx)/(πx), exact 1 at 0.
    s_over_w = big_t * np.sinc(theta / math.pi)
    half = np.sinc(theta / (2.0 * math.pi))
    one_minus_c_over_w2 = 0.5 * big_t**2 * half * half
    one_minus_c_over_w = one_minus_c_over_w2 * w
    small = np.abs(theta) < SERIES_BELOW
    safe = np.where(small, 1.0, theta)
    t2 = theta * theta
    series = theta * (1.0 / 6.0 - t2 * (1.0 / 120.0 - t2 * (1.0 / 5040.0)))
    g = np.where(small, series, (safe - np.sin(safe)) / (safe * safe))
    n = v.size
    a_d = np.zeros((n, 3, 3))
    a_d[:, 0, 0] = c
    a_d[:, 0, 1] = s
    a_d[:, 0, 2] = v * one_minus_c_over_w
    a_d[:, 1, 0] = -s
    a_d[:, 1, 1] = c
    a_d[:, 1, 2] = v * s_over_w
    a_d[:, 2, 2] = 1.0
    b_d = np.zeros((n, 3, 2))
    b_d[:, 0, 0] = -s_over_w
    b_d[:, 1, 0] = one_minus_c_over_w
    b_d[:, 0, 1] = -v * big_t**2 * g
    b_d[:, 1, 1] = -v * one_minus_c_over_w2
    b_d[:, 2, 1] = -big_t
    return a_d, b_d


@dataclass(frozen=True)
class MpcSettings:
    """Horizon, weights, bounds and solver tolerances of :class:`Mpc`.

    Attributes
    ----------
    horizon : int
        N, number of stages (≥ 1).
    step : float
        T_m, stage length, s (> 0).
    q : tuple of 3 float
        Diagonal of Q on (e_D m, e_L m, e_θ rad), 1/(m²·s), 1/(rad²·s) per unit time (≥ 0).
    r : tuple of 2 float
        Diagonal of R on (δv m/s, δω rad/s), s/m², s/rad² per unit time (> 0).
    v_min, v_max : float
        Box on the commanded speed v_r, m/s (v_min ≤ v_max; may be infinite).
    omega_max : float
        Bound on |ω_r|, rad/s (≥ 0; may be infinite).
    accel_max, angular_accel_max : float
        Bounds on |v̇_r| and |ω̇_r| between successive commands, m/s², rad/s² (≥ 0).
    eps : float
        OSQP's absolute and relative tolerance (eps_abs = eps_rel, > 0).
    max_iter : int
        OSQP's iteration cap per solve (≥ 1).
    """

    horizon: int = 30
    step: float = 0.05
    q: tuple[float, float, float] = (4.0, 6.25, 1.0)
    r: tuple[float, float] = (1.0, 1.0)
    v_min: float = 0.0
    v_max: float = 1.0
    omega_max: float = 2.5
    accel_max: float = 2.5
    angular_accel_max: float = 3.2
    eps: float = 1e-4
    max_iter: int = 4000

    def __post_init__(self) -> None:
        # Frozen: normalise the weights to tuples of floats through object.__setattr__.
        object.__setattr__(self, "q", tuple(float(x) for x in self.q))
        object.__setattr__(self, "r", tuple(float(x) for x in self.r))
        problems = []
        if int(self.horizon) != self.horizon or self.horizon < 1:
            problems.append(f"horizon must be a whole number ≥ 1, got {self.horizon}")
        if not (math.isfinite(self.step) and self.step > 0.0):
            problems.append(f"step must be > 0 s, got {self.step}")
        if len(self.q) != 3 or not all(math.isfinite(x) and x >= 0.0 for x in self.q):
            problems.append(f"q must be 3 finite weights ≥ 0, got {list(self.q)}")
        if len(self.r) != 2 or not all(math.isfinite(x) and x > 0.0 for x in self.r):
            problems.append(f"r must be 2 finite weights > 0, got {list(self.r)}")
        if math.isnan(self.v_min) or math.isnan(self.v_max) or self.v_min > self.v_max:
            problems.append(f"need v_min ≤ v_max, got {self.v_min}, {self.v_max}")
        for name in ("omega_max", "accel_max", "angular_accel_max"):
            value = getattr(self, name)
            if math.isnan(value) or value < 0.0:
                problems.append(f"{name} must be ≥ 0, got {value}")
        if not (math.isfinite(self.eps) and self.eps > 0.0):
            problems.append(f"eps must be > 0, got {self.eps}")
        if int(self.max_iter) != self.max_iter or self.max_iter < 1:
            problems.append(f"max_iter must be a whole number ≥ 1, got {self.max_iter}")
        if problems:
            raise InputError("mpc settings: " + "; ".join(problems))

    @classmethod
    def from_scenario(cls, scenario: Any) -> MpcSettings:
        """The settings of a scenario: ``[controller.mpc]`` and ``[controller]``'s shared bounds.

        Parameters
        ----------
        scenario : Scenario
            Reads ``controller.mpc.horizon, step, q, r, eps_abs, max_iter`` and
            ``controller.v_min, v_max, omega_max, accel_max, angular_accel_max``.
        """
        c = scenario.controller
        m = c.mpc
        return cls(
            horizon=int(m.horizon),
            step=float(m.step),
            q=tuple(m.q),
            r=tuple(m.r),
            v_min=float(c.v_min),
            v_max=float(c.v_max),
            omega_max=float(c.omega_max),
            accel_max=float(c.accel_max),
            angular_accel_max=float(c.angular_accel_max),
            eps=float(m.eps_abs),
            max_iter=int(m.max_iter),
        )


@njit(cache=True, forceinline=False)
def reference_twists(ref, t0, step, n):
    """The reference twist at the stage times t0 + i·step, i = 0 … n (report eqs. 35, 36).

    Parameters
    ----------
    ref : Reference
        The compiled reference record.
    t0 : float
        Time of stage 0, s.
    step : float
        Stage length, s.
    n : int
        Number of stages.

    Returns
    -------
    ndarray, shape (n + 1, 2)
        Rows (v_d m/s, ω_d rad/s).
    """
    out = np.empty((n + 1, 2))
    for i in range(n + 1):
        state = reference_state(ref, t0 + i * step)
        out[i, 0] = state[3]
        out[i, 1] = state[4]
    return out


@njit(cache=True, forceinline=False)
def _gain(b, r, x):
    """K = R⁻¹BᵀX for diagonal R = diag(r), shape (2, 3)."""
    k = np.zeros((2, 3))
    for i in range(2):
        for j in range(3):
            acc = 0.0
            for m in range(3):
                acc += b[m, i] * x[m, j]
            k[i, j] = acc / r[i]
    return k


@njit(cache=True, forceinline=False)
def _hurwitz3(c):
    """Whether every eigenvalue of a 3 × 3 matrix has a negative real part (Routh–Hurwitz).

    The characteristic polynomial s³ + p₂s² + p₁s + p₀ (p₂ = −tr C, p₁ = sum of the principal
    2 × 2 minors, p₀ = −det C) is Hurwitz iff p₂ > 0, p₀ > 0 and p₂p₁ > p₀.
    """
    p2 = -(c[0, 0] + c[1, 1] + c[2, 2])
    p1 = (
        c[0, 0] * c[1, 1]
        - c[0, 1] * c[1, 0]
        + c[0, 0] * c[2, 2]
        - c[0, 2] * c[2, 0]
        + c[1, 1] * c[2, 2]
        - c[1, 2] * c[2, 1]
    )
    p0 = -(
        c[0, 0] * (c[1, 1] * c[2, 2] - c[1, 2] * c[2, 1])
        - c[0, 1] * (c[1, 0] * c[2, 2] - c[1, 2] * c[2, 0])
        + c[0, 2] * (c[1, 0] * c[2, 1] - c[1, 1] * c[2, 0])
    )
    return p2 > 0.0 and p0 > 0.0 and p2 * p1 > p0


@njit(cache=True, forceinline=False)
def newton_kleinman(a, b, q, r, x, iterations):
    """Newton–Kleinman iterations for the continuous Riccati equation, from a stabilising X.

    Each iteration takes K = R⁻¹BᵀX, C = A − BK and solves the Lyapunov equation
    CᵀX' + X'C = −(Q + KᵀRK) as a 9 × 9 linear system in the entries of X' (row-major).
    From a stabilising start the iterates stay stabilising and converge quadratically
    (Kleinman 1968).

    Parameters
    ----------
    a : ndarray, shape (3, 3)
    b : ndarray, shape (3, 2)
    q : ndarray, shape (3,)
        Diagonal of Q.
    r : ndarray, shape (2,)
        Diagonal of R (> 0).
    x : ndarray, shape (3, 3)
        Start, symmetric.
    iterations : int
        Most iterations.

    Returns
    -------
    x : ndarray, shape (3, 3)
        The last iterate, symmetrised; the iterations stop once the largest change is
        ≤ 1e-14·(1 + max |X|).
    ok : bool
        Whether the start and the result are stabilising (A − BK Hurwitz) and the result's
        Riccati residual is ≤ 1e-12·(1 + max q) entrywise. If not, use another method.
    """
    x = x.copy()
    if not _hurwitz3(a - b @ _gain(b, r, x)):
        return x, False
    for _ in range(iterations):
        k = _gain(b, r, x)
        c = a - b @ k
        lhs = np.zeros((9, 9))
        rhs = np.zeros(9)
        for i in range(3):
            for j in range(3):
                row = 3 * i + j
                for m in range(3):
                    lhs[row, 3 * m + j] += c[m, i]
                    lhs[row, 3 * i + m] += c[m, j]
                acc = q[i] if i == j else 0.0
                for m in range(2):
                    acc += k[m, i] * r[m] * k[m, j]
                rhs[row] = -acc
        x_new = np.linalg.solve(lhs, rhs).reshape((3, 3))
        x_new = 0.5 * (x_new + x_new.T)
        change = np.max(np.abs(x_new - x))
        x = x_new
        if change <= 1e-14 * (1.0 + np.max(np.abs(x))):
            break
    k = _gain(b, r, x)
    residual = a.T @ x + x @ a - (b @ k).T @ x
    for i in range(3):
        residual[i, i] += q[i]
    ok = np.max(np.abs(residual)) <= 1e-12 * (1.0 + np.max(q)) and _hurwitz3(a - b @ k)
    return x, ok


def terminal_cost(
    v_d: float,
    omega_d: float,
    q: np.ndarray,
    r: np.ndarray,
    v_floor: float = V_FLOOR,
    start: np.ndarray | None = None,
) -> np.ndarray:
    """The LQR cost-to-go X at a reference twist (continuous algebraic Riccati equation).

    Without ``start``: scipy's ``solve_continuous_are``. With ``start`` (X at a nearby twist):
    :func:`newton_kleinman` from it, and scipy's solution if that reports failure. Between
    neighbouring control periods three iterations reach 1e-14, about two orders of magnitude
    cheaper than scipy's Schur method (benchmarks/bench_mpc.py times both).

    Parameters
    ----------
    v_d, omega_d : float
        Reference twist at the end of the horizon, m/s, rad/s; |v_d| is raised to ``v_floor``
        (keeping its sign, + at 0), where the pair (A, B) is not stabilisable.
    q : ndarray, shape (3,)
        Diagonal of Q.
    r : ndarray, shape (2,)
        Diagonal of R.
    v_floor : float
        Smallest |v_d| used, m/s.
    start : ndarray, shape (3, 3), optional
        Initial guess for the Newton–Kleinman iterations.

    Returns
    -------
    ndarray, shape (3, 3)
        Symmetric X ≥ 0 with AᵀX + XA − XBR⁻¹BᵀX + Q = 0, the stabilising solution.
    """
    v_eff = math.copysign(max(abs(v_d), v_floor), v_d)
    a, b = error_matrices(v_eff, omega_d)
    if start is not None:
        x, ok = newton_kleinman(a, b, q, r, np.asarray(start, dtype=float), 8)
        if ok:
            return x
    x = scipy.linalg.solve_continuous_are(a, b, np.diag(q), np.diag(r))
    return 0.5 * (x + x.T)


class _Layout:
    """Sizes and offsets of the sparse QP for a horizon N (z and constraint rows)."""

    def __init__(self, horizon: int) -> None:
        n = horizon
        self.n = n
        self.nx = 3 * (n + 1)  # x_0 … x_N
        self.nz = self.nx + 2 * n  # then δ_0 … δ_{N−1}
        self.r_init = 0  # 3 rows: x_0 = e_0
        self.r_dyn = 3  # 3N rows: A_i x_i + B_i δ_i − x_{i+1} = 0
        self.r_box = 3 + 3 * n  # 2N rows: bounds on v_i + δv_i, ω_i + δω_i
        self.r_rate = 3 + 5 * n  # 2N rows: differences of successive commands
        self.m = 3 + 7 * n

    def x(self, i: int) -> int:
        return 3 * i

    def d(self, i: int) -> int:
        return self.nx + 2 * i


def _csc_with_map(rows: np.ndarray, cols: np.ndarray, values: np.ndarray, shape: tuple[int, int]):
    """A CSC matrix with sorted indices and, for each given entry, its position in ``data``.

    Every entry is stored, zeros included, so the pattern does not depend on the values.
    """
    ids = np.arange(1, rows.size + 1, dtype=float)
    mat = sp.coo_matrix((ids, (rows, cols)), shape=shape).tocsc()
    mat.sort_indices()
    order = mat.data.astype(np.int64) - 1  # entry id of each data slot
    position = np.empty(rows.size, dtype=np.int64)
    position[order] = np.arange(rows.size)
    mat.data = values[order].astype(float)
    return mat, position


# The entries of A_d and B_d that vary with (v_i, ω_i), in the order the Ax update writes them;
# A_d[2, 2] = 1 and B_d[2, 1] = −T are constant, the rest of the third rows is zero.
_A_ENTRIES = ((0, 0), (0, 1), (0, 2), (1, 0), (1, 1), (1, 2))
_B_ENTRIES = ((0, 0), (1, 0), (0, 1), (1, 1))


class Mpc:
    """Linear time-varying MPC of the tracking error, the :class:`~.protocol.Controller` protocol.

    Parameters
    ----------
    settings : MpcSettings, optional
        If given, used instead of :meth:`MpcSettings.from_scenario` at each :meth:`reset`.

    Attributes
    ----------
    stats : dict
        Since the last reset: ``solves`` (OSQP calls), ``iterations`` (their ADMM iterations,
        summed), ``fallbacks`` (calls whose QP was not solved, answered from the previous plan
        shifted), ``solve_time`` (wall time in OSQP's solve, s, summed; informative only, no
        output depends on it).

    Notes
    -----
    Deterministic: the same scenario and the same sequence of calls give the same commands bit
    for bit (OSQP's iterates depend only on the data and the pinned ``OSQP_SETTINGS``).
    """

    def __init__(self, settings: MpcSettings | None = None) -> None:
        self._fixed_settings = settings
        self.settings: MpcSettings | None = None
        self.stats: dict[str, float] = {}
        self._solver: Any = None

    # ----------------------------------------------------------------- set-up

    def reset(self, scenario: Any) -> None:
        """Read the settings and the reference of ``scenario`` and set the QP up once.

        Parameters
        ----------
        scenario : Scenario
            Reads ``reference`` and (unless settings were given) ``controller`` (see
            :meth:`MpcSettings.from_scenario`).

        Raises
        ------
        InputError
            If ``osqp`` is not installed, or the settings are invalid.
        """
        try:
            import osqp  # optional extra neurotrack[mpc]: only this controller needs it
        except ImportError as exc:
            raise InputError(
                "controller.kind = 'mpc' needs the OSQP solver, which is not installed: "
                "pip install neurotrack[mpc]"
            ) from exc
        st = self._fixed_settings or MpcSettings.from_scenario(scenario)
        self.settings = st
        self._ref = reference_from_config(scenario.reference)
        n, big_t = st.horizon, st.step
        lay = _Layout(n)
        self._lay = lay
        self._q = np.array(st.q)
        self._r = np.array(st.r)

        # Cost ½ zᵀPz with P = 2·blockdiag(T Q, …, T Q, X, T R, …, T R), upper triangle.
        p_rows, p_cols, p_vals = [], [], []
        for i in range(n):
            for k in range(3):
                p_rows.append(lay.x(i) + k)
                p_cols.append(lay.x(i) + k)
                p_vals.append(2.0 * big_t * st.q[k])
            for k in range(2):
                p_rows.append(lay.d(i) + k)
                p_cols.append(lay.d(i) + k)
                p_vals.append(2.0 * big_t * st.r[k])
        x_entries = [(a, b) for b in range(3) for a in range(b + 1)]
        first_x = len(p_rows)
        for a, b in x_entries:
            p_rows.append(lay.x(n) + a)
            p_cols.append(lay.x(n) + b)
            p_vals.append(0.0)
        p_mat, p_pos = _csc_with_map(
            np.array(p_rows), np.array(p_cols), np.array(p_vals), (lay.nz, lay.nz)
        )
        self._x_entries = np.array(x_entries)
        self._px_idx = p_pos[first_x:]

        # Constraints, with every entry of A_d and B_d that may vary stored (index map).
        a_rows, a_cols, a_vals = [], [], []

        def put(r: int, c: int, val: float) -> int:
            a_rows.append(r)
            a_cols.append(c)
            a_vals.append(val)
            return len(a_rows) - 1

        for k in range(3):
            put(lay.r_init + k, lay.x(0) + k, 1.0)
        varying = np.empty((n, len(_A_ENTRIES) + len(_B_ENTRIES)), dtype=np.int64)
        for i in range(n):
            row = lay.r_dyn + 3 * i
            for j, (a, b) in enumerate(_A_ENTRIES):
                varying[i, j] = put(row + a, lay.x(i) + b, 0.0)
            put(row + 2, lay.x(i) + 2, 1.0)
            for j, (a, b) in enumerate(_B_ENTRIES):
                varying[i, len(_A_ENTRIES) + j] = put(row + a, lay.d(i) + b, 0.0)
            put(row + 2, lay.d(i) + 1, -big_t)
            for k in range(3):
                put(row + k, lay.x(i + 1) + k, -1.0)
            for k in range(2):
                put(lay.r_box + 2 * i + k, lay.d(i) + k, 1.0)
                put(lay.r_rate + 2 * i + k, lay.d(i) + k, 1.0)
                if i > 0:
                    put(lay.r_rate + 2 * i + k, lay.d(i - 1) + k, -1.0)
        a_mat, a_pos = _csc_with_map(
            np.array(a_rows), np.array(a_cols), np.array(a_vals), (lay.m, lay.nz)
        )
        self._ax_idx = a_pos[varying.ravel()]
        self._ax = a_mat.data.copy()

        # Placeholder data for the set-up; the first command() call writes the real values.
        self._ax_key: np.ndarray | None = None
        self._x_key: tuple[float, float] | None = None
        self._x_terminal: np.ndarray | None = None
        self._solver = osqp.OSQP()
        lo = np.zeros(lay.m)
        hi = np.zeros(lay.m)
        self._solver.setup(
            p_mat,
            np.zeros(lay.nz),
            a_mat,
            lo,
            hi,
            eps_abs=st.eps,
            eps_rel=st.eps,
            max_iter=int(st.max_iter),
            **OSQP_SETTINGS,
        )
        self._z = np.zeros(lay.nz)
        self._y = np.zeros(lay.m)
        self._last: tuple[float, float, float] | None = None  # (t, v_r, ω_r) applied last
        self.stats = {"solves": 0, "iterations": 0, "fallbacks": 0, "solve_time": 0.0}

    # -------------------------------------------------------------- per call

    def _matrix_updates(self, v: np.ndarray, w: np.ndarray, v_n: float, w_n: float) -> dict:
        """The changes of the QP's matrices for this window, as ``OSQP.update`` arguments.

        A_d, B_d of every stage go into the constraint data (through the index map), the
        terminal cost 2X at the last stage's twist into P; each is skipped when its twists
        moved by ≤ ``SAME_TWIST``. Both in one update: one KKT refactorisation.
        """
        kwargs: dict[str, np.ndarray] = {}
        key = np.concatenate([v, w])
        if self._ax_key is None or np.max(np.abs(key - self._ax_key)) > SAME_TWIST:
            a_d, b_d = zoh_matrices(v, w, self.settings.step)  # type: ignore[union-attr]
            values = np.empty((v.size, len(_A_ENTRIES) + len(_B_ENTRIES)))
            for j, (a, b) in enumerate(_A_ENTRIES):
                values[:, j] = a_d[:, a, b]
            for j, (a, b) in enumerate(_B_ENTRIES):
                values[:, len(_A_ENTRIES) + j] = b_d[:, a, b]
            self._ax[self._ax_idx] = values.ravel()
            kwargs["Ax"] = self._ax
            self._ax_key = key
        x_key = self._x_key
        if x_key is None or max(abs(v_n - x_key[0]), abs(w_n - x_key[1])) > SAME_TWIST:
            x = terminal_cost(v_n, w_n, self._q, self._r, start=self._x_terminal)
            kwargs["Px"] = 2.0 * x[self._x_entries[:, 0], self._x_entries[:, 1]]
            kwargs["Px_idx"] = self._px_idx
            self._x_key = (v_n, w_n)
            self._x_terminal = x
        return kwargs

    def _shifted(self, stages: int) -> tuple[np.ndarray, np.ndarray]:
        """The previous primal and dual solution moved on by ``stages`` stages (last repeated)."""
        if stages == 0:
            return self._z.copy(), self._y.copy()
        lay = self._lay
        n = lay.n

        def shift(block: np.ndarray) -> np.ndarray:
            out = np.empty_like(block)
            out[: len(block) - stages] = block[stages:]
            out[len(block) - stages :] = block[-1]
            return out

        z = np.concatenate(
            [
                shift(self._z[: lay.nx].reshape(n + 1, 3)).ravel(),
                shift(self._z[lay.nx :].reshape(n, 2)).ravel(),
            ]
        )
        y = self._y
        y_new = np.concatenate(
            [
                y[: lay.r_dyn],
                shift(y[lay.r_dyn : lay.r_box].reshape(n, 3)).ravel(),
                shift(y[lay.r_box : lay.r_rate].reshape(n, 2)).ravel(),
                shift(y[lay.r_rate :].reshape(n, 2)).ravel(),
            ]
        )
        return z, y_new

    def command(self, t: float, estimate: Estimate, reference: ReferenceState) -> Command:
        """The first move of the MPC plan at time t, projected onto the bounds.

        Parameters
        ----------
        t : float
            Time, s; calls come at increasing times.
        estimate : Estimate
            The robot as the controller sees it (pose m, m, rad; twist m/s, rad/s).
        reference : ReferenceState
            The reference at t; stages 1 … N read the scenario's reference at t + i·T_m.

        Returns
        -------
        Command
            (v_r, ω_r, v̇_r, ω̇_r), m/s, rad/s, m/s², rad/s². v_r ∈ [v_min, v_max],
            |ω_r| ≤ ω_max, and |v_r − v_prev| ≤ a_max·(t − t_prev), |ω_r − ω_prev| ≤
            α_max·(t − t_prev) relative to the previous call's command (the first call: the
            estimated twist clipped to the box, over T_m). The rates are the plan's
            (v_1 − v_r)/T_m, (ω_1 − ω_r)/T_m, clipped to ±a_max, ±α_max and so that the ramp
            v_r + v̇_r·s stays in the box for s ≤ T_m.

        Raises
        ------
        RuntimeError
            If :meth:`reset` was not called.
        """
        if self._solver is None or self.settings is None:
            raise RuntimeError("Mpc.command() before reset()")
        st, lay = self.settings, self._lay
        n, big_t = st.horizon, st.step

        if self._last is None:
            v_prev = min(max(float(estimate.v), st.v_min), st.v_max)
            w_prev = min(max(float(estimate.omega), -st.omega_max), st.omega_max)
            if not math.isfinite(v_prev):
                v_prev = min(max(0.0, st.v_min), st.v_max)
            if not math.isfinite(w_prev):
                w_prev = 0.0
            elapsed, stages = big_t, 0
        else:
            t_prev, v_prev, w_prev = self._last
            elapsed = max(float(t) - t_prev, 0.0)
            ratio = elapsed / big_t
            whole = round(ratio)
            # The plan moves on by whole stages only; otherwise it is reused as it is.
            stages = min(int(whole), n) if whole >= 1 and abs(ratio - whole) < 1e-9 else 0
        # No time elapsed, no change allowed (also keeps ∞·0 out of the bounds).
        dv_max = st.accel_max * elapsed if elapsed > 0.0 else 0.0
        dw_max = st.angular_accel_max * elapsed if elapsed > 0.0 else 0.0

        window = reference_twists(self._ref, float(t), big_t, n)
        window[0] = reference.v, reference.omega
        v, w = window[:n, 0], window[:n, 1]
        e0 = tracking_error(
            estimate.x, estimate.y, estimate.theta, reference.x, reference.y, reference.theta
        )

        z_ws, y_ws = self._shifted(stages)
        lo = np.zeros(lay.m)
        hi = np.zeros(lay.m)
        lo[:3] = hi[:3] = e0
        lo[lay.r_box : lay.r_rate : 2] = st.v_min - v
        hi[lay.r_box : lay.r_rate : 2] = st.v_max - v
        lo[lay.r_box + 1 : lay.r_rate : 2] = -st.omega_max - w
        hi[lay.r_box + 1 : lay.r_rate : 2] = st.omega_max - w
        # Rate rows: stage 0 against the command applied last, stage i against stage i − 1.
        dv_stage = st.accel_max * big_t
        dw_stage = st.angular_accel_max * big_t
        lo[lay.r_rate] = v_prev - dv_max - v[0]
        hi[lay.r_rate] = v_prev + dv_max - v[0]
        lo[lay.r_rate + 1] = w_prev - dw_max - w[0]
        hi[lay.r_rate + 1] = w_prev + dw_max - w[0]
        lo[lay.r_rate + 2 :: 2] = v[:-1] - v[1:] - dv_stage
        hi[lay.r_rate + 2 :: 2] = v[:-1] - v[1:] + dv_stage
        lo[lay.r_rate + 3 :: 2] = w[:-1] - w[1:] - dw_stage
        hi[lay.r_rate + 3 :: 2] = w[:-1] - w[1:] + dw_stage

        solved = False
        if np.isfinite(window).all() and np.isfinite(e0).all() and math.isfinite(t):
            changes = self._matrix_updates(v, w, float(window[n, 0]), float(window[n, 1]))
            self._solver.update(l=lo, u=hi, **changes)
            self._solver.warm_start(x=z_ws, y=y_ws)
            started = time.perf_counter()
            res = self._solver.solve(raise_error=False)
            self.stats["solve_time"] += time.perf_counter() - started
            self.stats["solves"] += 1
            self.stats["iterations"] += int(res.info.iter)
            solved = res.info.status_val == 1  # OSQP_SOLVED; anything else: fall back
            if solved:
                z = np.array(res.x, dtype=float)
                y = np.array(res.y, dtype=float)
                solved = bool(np.isfinite(z).all() and np.isfinite(y).all())
        if not solved:
            self.stats["fallbacks"] += 1
            z, y = z_ws, y_ws
        self._z, self._y = z, y

        d0 = z[lay.d(0) : lay.d(0) + 2]
        # The plan's command at t + T_m (with N = 1 the first move, held, at stage 1's twist).
        d1 = z[lay.d(1) : lay.d(1) + 2] if n > 1 else d0
        v1_d, w1_d = window[1, 0] + d1[0], window[1, 1] + d1[1]
        v_r = _clip(v[0] + d0[0], max(st.v_min, v_prev - dv_max), min(st.v_max, v_prev + dv_max))
        w_r = _clip(
            w[0] + d0[1], max(-st.omega_max, w_prev - dw_max), min(st.omega_max, w_prev + dw_max)
        )
        v_dot = _clip(
            (v1_d - v_r) / big_t,
            max(-st.accel_max, (st.v_min - v_r) / big_t),
            min(st.accel_max, (st.v_max - v_r) / big_t),
        )
        w_dot = _clip(
            (w1_d - w_r) / big_t,
            max(-st.angular_accel_max, (-st.omega_max - w_r) / big_t),
            min(st.angular_accel_max, (st.omega_max - w_r) / big_t),
        )
        self._last = (float(t), v_r, w_r)
        return Command(v_r, w_r, v_dot, w_dot)


def _clip(x: float, lo: float, hi: float) -> float:
    """x clipped to [lo, hi] as a Python float (NaN goes to lo: the output stays in bounds)."""
    x = float(x)
    if not x >= lo:
        return float(lo)
    return float(min(x, hi))
