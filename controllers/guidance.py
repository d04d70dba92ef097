"""High-level guidance of the swarm centroid (report §III-C, §IV-E.1-3, Algorithm 1): from each
agent's beliefs to its goal, the point the avoidance and low-level control
(:mod:`controllers.avoidance`) steer it toward.

Every agent i with the canopy open, on its own beliefs:

1. its estimate of the swarm centroid, c_i = the arithmetic mean of the horizontal positions of
   the agents it knows (itself included) and of those it saw land (a landed agent is kept where
   it was last seen once it is out of range: it no longer moves, and forgetting it would move
   the estimate);
2. the LQR on the fictitious centroid, eq. (4): x_{k+1} = x_k + dt u_k, x = c - target, with
   the cost (5) J = sum_k x_k' S x_k + u_k' R u_k; u_c = -K x with either
   - ``horizon = "infinite"``: the steady-state gain (python-control ``dlqr``, as the original), or
   - ``horizon = "to-ground"``: the time-varying gain K_t of (6), with r = ceil(z_i / (v dt))
     steps to go (z_i the agent's altitude, v its current sink rate), from the backward
     Riccati recursion P_0 = S (the landing error x_N' S x_N closes the sum; without it the last
     input would be zero), K_r = (R + B'P_{r-1}B)^-1 B'P_{r-1}A,
     P_r = S + A'P_{r-1}(A - B K_r);
   the desired centroid is c_d = c_i + b u_c. Once agents have landed only the others move the
   centroid: with m of the n agents i knows still airborne, applying u to each of them moves the
   centroid by (m/n) dt u, so the model's input matrix is B = b I, b = dt m / n (the report's
   model (4), b = dt, holds until the first landing);
3. the goal:
   - ``mode = "same"`` (same control, §III-C.1): the agent applies the centroid's input,
     goal = p_i + dt u_c (with the airborne share b, the landed agents are made up for);
   - ``mode = "ik"`` (inverse kinematics, §III-C.2, Algorithm 1): the positions x of the agents
     i knows and believes still airborne minimize
         E(x) = |c_d - f(x)|^2 + w^2 |x_d - x|^2 + beta^2 |x - x0|^2,
     f the centroid of all known agents (the landed ones fixed), J = df/dx = (1/n)[I2 ... I2],
     x_d the postural targets (every agent toward the desired centroid, or toward the target:
     ``postural_target``), x0 the believed positions now; by damped least squares
         dx = (J'J + (w^2 + beta^2) I)^-1 (J' e_c + w^2 e_x + beta^2 (x0 - x)),
     with beta_j^2 = beta^2 T / T_j (``ik_share = "time-to-ground"``: T_j the agent's time left
     to the ground, T their mean, so that the agents with the most time take the largest share
     of the correction; ``"uniform"``: beta_j = beta),
     x <- x + alpha dx with a backtracking line search on E (alpha = 1 first), until the step is
     below ``ik_tolerance_m`` or after ``ik_max_iterations``; goal = agent i's own new position.
     In the null space of J (the shape of the formation) the solution moves each agent the
     fraction w^2 / (w^2 + beta^2) of the way to its postural target; along the centroid the
     primary task dominates (its residual is about n (w^2 + beta^2) times the distances);
   - ``mode = "direct"`` (the baseline): goal = the target.
4. the postural weight grows as the centroid nears the target, exponentially, as the report says:
   w = w_max exp(-|c_i - target| / L) (``postural_schedule = "distance"``); the original's
   logistic in the time since opening, w = 2 w_max (1 / (1 + exp(-r t)) - 0.5), is
   ``postural_schedule = "time"``;
5. the goal is moved to the nearest point outside the discs of radius ``landed_clearance_m``
   + ``landed_push_m`` round the agents believed landed (:func:`keep_clear`): a goal on a
   landed canopy cannot be reached, and one on the edge of the avoidance's keep-out (which
   grows by the wind's push over the agent's response time, the cells' ``landed_push_m``; not
   in the report) would park the agent where a gust carries it in.

The landing plan (``slots``; not in the report; issue 17). An agent learns of a landed canopy
only within the sensing range, R_cv = 50 m: above 50 m it cannot see where the others landed,
and with the report's guidance every agent steers its neighbourhood's centroid onto the one
target point, so the late agents come down into the crowd of the early ones. In the report's
Fig 4 wind (σ = 3 m/s) they learnt, 50 m up, that they were inside a ring of canopies whose
keep-outs (the wind's push over the response time: ~34 m) left no room, and 1.5–2 % of the
13-agent runs ended in a collision there. With a plan, every agent has a landing slot, an
offset o_j from the target (:func:`landing_slots`: a hexagonal lattice, summing to zero;
:func:`assign_slots`: the release layout kept), known before the release, and the guidance
above runs unchanged on the positions less the slots, x_j - o_j: the centroid of those is the
swarm's centroid whenever the agent knows every agent (the slots sum to zero), a lone agent
steers x_i - o_i onto the target (its own slot), and the postural task of the IK pulls the
formation onto the lattice instead of onto one point. The goals come back as x + o_i; the
landed canopies are kept clear where they are. The centroid and desired centroid outputs are
then those of x - o (the slot coordinates). Same control moves every agent by the centroid's
input, so it keeps the release layout whatever the plan.

Differences from the original MATLAB code (reference notes §2.8, bugs 9 and 10), on purpose:

- the finite-horizon gain of the report is implemented (the original used only ``dlqr``; its
  ``lqr_finite.m`` used P_j on both sides of the recursion and was never called);
- the IK stops on its own convergence (step below a tolerance) with an iteration cap; the
  original stopped when |e_c|^2 < 0.1 OR |e_x|^2 < 10 with no cap, which left a lone agent
  about 3 m short of the target (Table I row 1: 2.99 m with IK, 0.01 m without);
- the damping beta and the postural weight w are separate (the report's Algorithm 1 writes w^2 in
  both places, so the formation would collapse onto the postural targets in one iteration
  whatever w), and the damping is a proper term of E, so the IK has a unique minimizer; the
  postural weight schedule depends on the centroid's distance by default (time as an option);
- the centroid is the arithmetic mean (what the mission and Table I measure), not the
  precision-weighted mean of the localization's ``centroid`` output (still logged), which leans
  toward the agent itself;
- the centroid the IK moves and the centroid the LQR steers are the same (the original's IK used
  the unweighted mean of the seen agents while its LQR used the precision-weighted ĉ_i), and
  agents believed landed stay fixed in it (their columns are not in J).

Computation (issue 16). :meth:`Guidance.step` treats the guided agents together, on arrays of
their rows of the swarm ((guided, N): whom each has seen, where, who is landed and who moves),
and gives what one agent at a time gave (tests/controllers/oracle_guidance.py) to the bit: it
does the same floating-point operations, only on more numbers per numpy call:

- the sums over an agent's rows are numpy's sums of its own rows in order, with zeros added
  where it has seen no one (exact); a sum that numpy would split differently (the mean time
  left, over a contiguous row) is taken per number of rows m, unless it has one or two terms;
- the IK problems of all agents (:func:`_ik_batch`) are laid out in zero-padded arrays, in the
  order of their m; every iteration and line-search step runs over the problems still running,
  and the energies, whose comparison decides the line search, are the BLAS dots of each
  problem's own 2m numbers (numpy's vecdot, one call per run of the same m), as np.vdot gave;
- the gains are tables per airborne share (:meth:`Guidance.gain`); a table grows by going on
  with the Riccati recursion from its last P, and for weights that are multiples of I the
  recursion is predicted with scalars, up to its fixed point, then checked step by step with
  the same numpy operations done over the stack at once (:func:`_riccati`);
- the goals are kept clear of the landed discs (:func:`keep_clear`) only for the agents whose
  goal is in one, which are the only ones keep_clear would move. keep_clear is the exact
  nearest clear point (:mod:`controllers.clearance`); it replaced pushes out of one disc after
  another, which in a dense landing bounced between the discs up to a cap (two thirds of a
  1000-agent flight's time) and could stop inside one.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from .clearance import nearest_clear
from .model import OnboardModel
from .signals import GuidanceInputs
from .voronoi import believed_landed

__all__ = [
    "GuidanceConfig",
    "GuidanceOutput",
    "Guidance",
    "dlqr_gain",
    "finite_horizon_gains",
    "ik_solve",
    "IkResult",
    "postural_weight",
    "keep_clear",
    "landing_slots",
    "assign_slots",
    "weight_matrix",
]

MODES = ("ik", "same", "direct")


def weight_matrix(value: float | np.ndarray, name: str, *, definite: bool = True) -> np.ndarray:
    """An LQR weight as a symmetric 2x2 matrix: a number (times I2) or a 2x2 matrix, symmetric,
    positive definite (semi-definite when ``definite`` is False).

    Raises ValueError naming ``name`` otherwise (also used by the scenario's validation).
    """
    m = np.asarray(value, float)
    if m.ndim == 0:
        m = float(m) * np.eye(2)
    if m.shape != (2, 2) or not np.all(np.isfinite(m)):
        raise ValueError(f"{name} must be a number or a 2x2 matrix, not {value!r}")
    if not np.allclose(m, m.T):
        raise ValueError(f"{name} = {value}: the matrix must be symmetric")
    m = 0.5 * (m + m.T)
    lowest = float(np.min(np.linalg.eigvalsh(m)))
    if lowest <= 0 if definite else lowest < 0:
        kind = "definite" if definite else "semi-definite"
        raise ValueError(f"{name} = {value}: the matrix must be positive {kind}")
    return m


def dlqr_gain(dt: float, S: np.ndarray, R: np.ndarray) -> np.ndarray:
    """The infinite-horizon gain K (u = -K x) of x+ = x + dt u, cost (5); python-control."""
    import control

    K, _, _ = control.dlqr(np.eye(2), dt * np.eye(2), S, R)
    return np.asarray(K, float)


def finite_horizon_gains(dt: float, S: np.ndarray, R: np.ndarray, steps: int,
                         terminal: np.ndarray | None = None) -> np.ndarray:  # fmt: skip
    """Time-varying LQR gains of x+ = x + dt u for a horizon of ``steps`` inputs.

    Returns K (steps, 2, 2) where K[r - 1] is the gain to apply with r inputs to go
    (u = -K[r-1] x), minimizing sum_{k<N} x_k'S x_k + u_k'R u_k + x_N' S_N x_N with S_N =
    ``terminal`` (default S).
    """
    if steps < 1:
        raise ValueError("steps must be >= 1")
    S, R = weight_matrix(S, "S", definite=False), weight_matrix(R, "R")
    P = S if terminal is None else weight_matrix(terminal, "terminal", definite=False)
    return _riccati(dt, S, R, P, steps)[0]


def _bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a).view(np.int64)


def _riccati(dt: float, S: np.ndarray, R: np.ndarray, P: np.ndarray, steps: int
             ) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """``steps`` steps of the backward recursion from P (S, R validated): the gains K (steps,
    2, 2) and the P after the last, K_r = (R + B'P_{r-1}B)^-1 B'P_{r-1}A, P_r = S +
    A'P_{r-1}(A - B K_r), symmetrized.

    Each step is the same numpy operations (the 2x2 products and LAPACK's solve) as one step
    alone. When S, R and P are diagonal (the weights multiples of I), the P of every step are
    first predicted with scalar arithmetic, up to a fixed point (a P that the step gives back),
    then every step is done on its predicted P at once (the numpy operations over the stack);
    the prediction is kept where each step's P is its successor's to the bit (so that the steps
    are the sequential ones), the steps after a fixed point that the steps confirm repeat it,
    and the recursion goes on one step at a time from the first step that is not predicted.
    """
    A, B = np.eye(2), dt * np.eye(2)
    out = np.empty((steps, 2, 2))
    done = 0
    if steps > 1 and not any(m[0, 1] or m[1, 0] for m in (S, R, P)):
        (s0, s1), (r0, r1), (p0, p1) = (np.diag(m).tolist() for m in (S, R, P))
        diag = []
        for _ in range(steps):  # the 2x2 steps of diagonal matrices, entry by entry
            diag.append((p0, p1))
            h0, h1 = dt * p0, dt * p1
            k0, k1 = h0 * (1.0 / (r0 + h0 * dt)), h1 * (1.0 / (r1 + h1 * dt))
            p0, p1 = s0 + p0 * (1.0 - dt * k0), s1 + p1 * (1.0 - dt * k1)
            if (p0, p1) == diag[-1]:
                break
        length = len(diag)
        predicted = np.zeros((length, 2, 2))
        predicted[:, [0, 1], [0, 1]] = diag
        predicted[0] = P
        K = np.linalg.solve(R + B.T @ predicted @ B, B.T @ predicted @ A)
        after = S + A.T @ predicted @ (A - B @ K)
        after = 0.5 * (after + after.swapaxes(1, 2))
        wrong = np.any(_bits(after[:-1]) != _bits(predicted[1:]), axis=(1, 2)).nonzero()[0]
        done = length if not len(wrong) else int(wrong[0]) + 1
        out[:done] = K[:done]
        P = after[done - 1]
        if done == length < steps and np.array_equal(_bits(P), _bits(predicted[-1])):
            out[done:] = K[-1]  # a fixed point: the steps after it are the same step
            done = steps
    for r in range(done, steps):
        K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        P = S + A.T @ P @ (A - B @ K)
        P = 0.5 * (P + P.T)
        out[r] = K
    return out, P


def postural_weight(schedule: str, w_max: float, distance_m: float, scale_m: float,
                    since_open_s: float, rate_per_s: float) -> float:  # fmt: skip
    """The postural weight w: exponential in the centroid's distance, or the original's logistic
    in the time since the canopy opened."""
    if schedule == "distance":
        return w_max * math.exp(-max(distance_m, 0.0) / scale_m)
    if schedule == "time":
        return 2.0 * w_max * (1.0 / (1.0 + math.exp(-rate_per_s * max(since_open_s, 0.0))) - 0.5)
    raise ValueError(f"postural_schedule must be distance or time, not {schedule!r}")


def landing_slots(n: int, spacing_m: float) -> np.ndarray:
    """(n, 2): the landing plan's slots, offsets from the target. The ``n`` points of a
    hexagonal lattice of ``spacing_m`` nearest its centre (ties by angle from +x, so the choice
    is deterministic and, for 1, 7, 13, 19, ... points, whole rings), shifted by their mean so
    that they sum to zero: the centroid of agents on their slots is the target."""
    if int(n) != n or n < 1:
        raise ValueError(f"the number of slots must be an integer >= 1, not {n!r}")
    if not (math.isfinite(spacing_m) and spacing_m > 0):
        raise ValueError(f"the slot spacing must be > 0, not {spacing_m!r}")
    k = int(math.ceil(math.sqrt(n))) + 2  # rings enough: the lattice within k covers n points
    i, j = np.meshgrid(np.arange(-k, k + 1), np.arange(-k, k + 1), indexing="ij")
    pts = np.stack([i + 0.5 * j, (math.sqrt(3.0) / 2.0) * j], axis=-1).reshape(-1, 2)
    radius = np.round(np.hypot(pts[:, 0], pts[:, 1]), 9)
    angle = np.round(np.mod(np.arctan2(pts[:, 1], pts[:, 0]), 2 * math.pi), 9)
    order = np.lexsort((angle, radius))[: int(n)]
    slots = spacing_m * pts[order]
    return slots - slots.mean(axis=0)


def assign_slots(release_xy: np.ndarray, slots: np.ndarray) -> np.ndarray:
    """(n, 2): ``slots`` in the order of the agents, agent j's slot in row j. The assignment
    minimizes the sum of the squared distances between the agents' release offsets (their
    positions less their mean) and the slots (scipy's ``linear_sum_assignment``): it keeps the
    swarm's layout (whoever is released east lands east), and with squared costs the straight
    paths from the release layout, shrunk onto the slots, do not cross."""
    from scipy.optimize import linear_sum_assignment

    a = np.asarray(release_xy, float).reshape(-1, 2)
    b = np.asarray(slots, float).reshape(-1, 2)
    if len(a) != len(b):
        raise ValueError(f"{len(a)} agents for {len(b)} slots")
    a = a - a.mean(axis=0)
    cost = ((a[:, None, :] - b[None, :, :]) ** 2).sum(axis=2)
    rows, cols = linear_sum_assignment(cost)
    out = np.empty_like(b)
    out[rows] = b[cols]
    return out


def keep_clear(goal: np.ndarray, position: np.ndarray, taken: np.ndarray,
               clearance: float) -> np.ndarray:  # fmt: skip
    """The goal moved to the nearest point at least ``clearance`` from every landing spot
    already taken (:func:`controllers.clearance.nearest_clear`): unchanged when it is clear;
    out of one disc radially; into the nearest corner between overlapping ones; off a spot it
    lies on, on the side of the agent's ``position``.

    (Before: pushed radially out of the disc it was deepest in, again while it lay in one, up to
    a cap; in a field of overlapping discs the pushes bounced between them and could stop
    inside one, where the avoidance's keep-out then held the agent on the edge of the crowd
    while its goal lay within it.)"""
    return nearest_clear(goal, np.asarray(taken, float).reshape(-1, 2), clearance,
                         toward=position)  # fmt: skip


@dataclass(frozen=True)
class IkResult:
    x: np.ndarray  # (m, 2) the new positions of the movable agents
    centroid_error_m: float  # |c_d - f(x)| at the end
    iterations: int
    converged: bool


def ik_solve(x0: np.ndarray, fixed: np.ndarray, desired: np.ndarray, postural: np.ndarray,
             w: float, beta: float | np.ndarray, tolerance_m: float = 1e-6,
             max_iterations: int = 50, alpha: float = 1.0) -> IkResult:  # fmt: skip
    """Algorithm 1: damped least squares on the centroid task plus the postural task.

    x0 : (m, 2) movable agents now; fixed : (f, 2) agents that do not move (landed), part of the
    centroid; desired : (2,) desired centroid c_d; postural : (m, 2) postural targets x_d, or
    (2,) one for all;
    w : postural weight; beta : damping (> 0), one for all or (m,) one per agent (an agent with a
    larger damping takes a smaller share of the centroid's correction, in inverse proportion to
    beta_j^2); alpha : the first step of the line search.

    The normal matrix D + 11'/n^2 (per coordinate) with J = (1/n)[I2 ... I2] (n = m + f) and
    D = diag(w^2 + beta_j^2) is inverted in closed form (Sherman-Morrison):
    (D + a 11')^-1 g = D^-1 g - D^-1 1 (a 1'D^-1 g) / (1 + a 1'D^-1 1), a = 1/n^2.
    """
    return ik_solves([x0], [fixed], [desired], [postural], [w], [beta], tolerance_m,
                     max_iterations, alpha)[0]  # fmt: skip


def ik_solves(x0: Sequence[np.ndarray], fixed: Sequence[np.ndarray],
              desired: Sequence[np.ndarray], postural: Sequence[np.ndarray],
              w: Sequence[float], beta: Sequence[float | np.ndarray], tolerance_m: float = 1e-6,
              max_iterations: int = 50, alpha: float = 1.0) -> list[IkResult]:  # fmt: skip
    """:func:`ik_solve` of A problems at once (item a of every sequence is problem a's), each
    result as ik_solve gives it, to the bit: the problems are laid out in zero-padded arrays,
    in the order of their numbers of movable agents, and solved by :func:`_ik_batch`.
    """
    count = len(x0)
    if not count:
        return []
    x0_k = [np.asarray(v, float) for v in x0]
    fixed_k = [np.asarray(v, float).reshape(-1, 2) for v in fixed]
    rows = np.array([len(v) for v in x0_k])
    if not np.all(rows > 0):
        raise ValueError("no movable agent")
    size = int(rows.max())
    order = np.argsort(rows, kind="stable")  # problem order[j] is row j of the arrays
    start, post = np.zeros((count, size, 2)), np.zeros((count, size, 2))
    b2s = np.zeros((count, size, 1))
    scalar = np.zeros(count, bool)
    for j, k in enumerate(order.tolist()):
        m = rows[k]
        beta_k = np.asarray(beta[k], float)
        if beta_k.ndim and beta_k.shape != (m,):
            raise ValueError(f"beta must be a number or have shape ({m},), not {beta_k.shape}")
        if not np.all(beta_k > 0):
            raise ValueError("beta must be > 0")
        start[j, :m] = x0_k[k]
        post[j, :m] = np.asarray(postural[k], float)
        if beta_k.ndim:
            b2s[j, :m, 0] = beta_k * beta_k
        else:
            b2s[j, :m] = float(beta_k) ** 2
            scalar[j] = True
    n = np.array([m + len(f) for m, f in zip(rows.tolist(), fixed_k, strict=True)])[order]
    w_k = np.array([float(v) for v in w])[order]
    fixed_sum = np.array([f.sum(axis=0) for f in fixed_k])[order]
    want = np.array([np.asarray(d, float) for d in desired])[order]
    x, error, iterations, converged = _ik_batch(start, rows[order], fixed_sum, n, want, post,
                                                w_k * w_k, b2s, scalar, tolerance_m,
                                                max_iterations, alpha)  # fmt: skip
    out: list[IkResult] = [None] * count  # type: ignore[list-item]
    for j, k in enumerate(order.tolist()):
        out[k] = IkResult(x=x[j, : rows[k]].copy(), centroid_error_m=float(error[j]),
                          iterations=int(iterations[j]), converged=bool(converged[j]))  # fmt: skip
    return out


# the ufuncs' reductions called directly (ndarray.sum, .all, ... are Python wrappers of them)
_add, _max = np.add.reduce, np.maximum.reduce
_all, _any = np.logical_and.reduce, np.logical_or.reduce


def _matmul_dots(u: np.ndarray, v: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """np.vecdot for numpy < 2: a row times a column in matmul is the same BLAS dot."""
    dots = np.matmul(u[..., None, :], v[..., :, None])[..., 0, 0]
    if out is None:
        return dots
    out[...] = dots
    return out


#: (..., L) by (..., L) -> (...): u . v along the last axis, each as np.vdot / ndarray.dot gives
#: it (numpy's vecdot is the same BLAS dot, row by row)
_dots = getattr(np, "vecdot", _matmul_dots)


def _row_sum(x: np.ndarray) -> np.ndarray:
    """x.sum(axis=1) of (A, M, 2): numpy adds the rows in order, as here for M <= 4."""
    size = x.shape[1]
    if size > 4:
        return _add(x, 1)
    total = x[:, 0]
    for j in range(1, size):
        total = total + x[:, j]
    return total


def _groups(rows: np.ndarray) -> list[tuple[int, slice]]:
    """(m, the problems with m rows) for every m in ``rows``, sorted: runs of the same m."""
    if rows[0] == rows[-1]:
        return [(int(rows[0]), slice(0, len(rows)))]
    edges = [0, *((rows[1:] != rows[:-1]).nonzero()[0] + 1).tolist(), len(rows)]
    return [(int(rows[a]), slice(a, b)) for a, b in zip(edges[:-1], edges[1:], strict=False)]


def _ik_batch(start: np.ndarray, rows: np.ndarray, fixed_sum: np.ndarray, n: np.ndarray,
              want: np.ndarray, post: np.ndarray, w2: np.ndarray, b2s: np.ndarray,
              scalar: np.ndarray, tolerance_m: float, max_iterations: int, alpha: float
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """The damped least squares of :func:`ik_solve` on A problems laid out in arrays; returns
    (x (A, M, 2), centroid error (A,), iterations (A,), converged (A,)).

    The problems come in the order of their m (``rows``, non-decreasing).
    start, post : (A, M, 2) x0 and the postural targets of problem a in rows [0, rows[a]), zero
    below; fixed_sum : (A, 2) the sum of the fixed agents; n : (A,) all agents; want : (A, 2)
    c_d; w2 : (A,) w^2; b2s : (A, M, 1) beta_j^2, zero below the rows; scalar : (A,) whether
    the problem's beta is one number (D^-1's sum is then m / (w^2 + beta^2), else summed).

    Every step runs over the problems still running at once, with ik_solve's arithmetic
    operation for operation. The zero rows stay zero (their D^-1 is zero), so that the sums
    over each problem's agents are numpy's sums of its (m, 2) array (along the rows, in order)
    with zeros added; the energies, whose comparison decides the line search, are the same
    dot products as for one problem (BLAS dots of the problem's own 2m numbers: the problems
    with the same m go together). The residuals e_c, e_x and beta^2 (x0 - x) of an energy are
    those of the gradient at the same x, and are kept for it. Each problem stops on its own
    (converged, or ``max_iterations``).
    """
    count, size = start.shape[:2]
    n_k = n.astype(float)[:, None]
    a_k = (1.0 / (n * n))[:, None]
    w2_3 = w2[:, None, None]
    if rows[0] == size:
        invs = 1.0 / (w2_3 + b2s)  # D^-1
    else:
        valid = (np.arange(size)[None, :] < rows[:, None])[:, :, None]
        invs = np.divide(1.0, w2_3 + b2s, out=np.zeros(b2s.shape), where=valid)
    groups = _groups(rows)
    if _all(scalar):
        denom = 1.0 + a_k * rows[:, None] * invs[:, 0]
    else:
        if size <= 2:  # one or two numbers (and zeros): their sum is the same in any order
            inv_sum = invs[:, 0, 0] if size == 1 else invs[:, 0, 0] + invs[:, 1, 0]
        else:
            inv_sum = np.empty(count)
            for m, which in groups:  # as numpy sums one problem's (m, 1) array
                inv_sum[which] = _add(invs[which, :m, 0], 1)
        denom = 1.0 + a_k[:, 0] * inv_sum
        if _any(scalar):
            denom = np.where(scalar, 1.0 + a_k[:, 0] * rows * invs[:, 0, 0], denom)
        denom = denom[:, None]
    # the problems' constants, of the problems in ``live`` (gathered when it shrinks)
    const = (rows, want, fixed_sum, n_k, post, start, b2s, w2, w2_3, invs, a_k, denom)

    def buffers(k: int, groups: list) -> tuple:
        """Room for the residuals of k problems, W = (e_x, beta^2 (x0 - x), x0 - x) (zero to
        start with), the factors of the energies' two dots being W[:2] and W[::2], and for
        the dots; the views of each run of m."""
        w, dots = np.zeros((3, k, size, 2)), np.empty((2, k))
        flat = w.reshape(3, k, -1)
        parts = [(flat[:2, sub, : 2 * m], flat[::2, sub, : 2 * m], dots[:, sub])
                 for m, sub in groups]  # fmt: skip
        return w[0], w[1], w[2], dots[0], dots[1], parts

    def evaluate(x: np.ndarray, c: tuple, room: tuple, first: bool = False) -> tuple:
        """E(x) of the problems c, |e_c|^2, and the residuals e_c, e_x and beta^2 (x0 - x)
        (views of ``room``, the problems' :func:`buffers`; ``first``: x = x0, where x0 - x
        and beta^2 (x0 - x) are +0 as the buffers start)."""
        _, want, fixed, n_, post, start, b2, w2, *_ = c
        e_x, pulled, back, postural, damping, parts = room
        e_c = want - (_row_sum(x) + fixed) / n_
        np.subtract(post, x, out=e_x)
        if not first:  # the dot of (x - x0) with beta^2 (x - x0), signs and all
            np.subtract(start, x, out=back)
            np.multiply(b2, back, out=pulled)
        for a, b, out in parts:
            _dots(a, b, out=out)
        centroid = _dots(e_c, e_c)
        energy = centroid + w2 * postural
        energy += damping
        return energy, centroid, e_c, e_x, pulled

    room = buffers(count, groups)
    e_now, centroid, e_c, e_x, pulled = evaluate(start, const, room, first=True)
    iterations = np.zeros(count, int)
    converged = np.zeros(count, bool)
    error2 = np.empty(count)  # |e_c|^2 at the end
    live, c, x, x_l, it = np.arange(count), const, start, start, 0
    while True:  # over the problems still running (``live``), all at the same iteration
        it += 1
        rows_l, _, _, n_l, _, _, _, _, w2_l, invs_l, a_l, denom_l = c
        # J'e_c + w^2 e_x + beta^2 (x0 - x)
        g = (e_c / n_l)[:, None, :] + w2_l * e_x
        g += pulled
        dg = invs_l * g
        dx = dg - invs_l * (a_l * _row_sum(dg) / denom_l)[:, None, :]
        trial = x_l + dx if alpha == 1.0 else x_l + float(alpha) * dx  # 1.0 dx is dx
        e_trial, centroid, e_c, e_x, pulled = evaluate(trial, c, room)
        if alpha >= 1e-6 and not _all(e_trial <= e_now):
            # backtracking: the step halved while the energy grows
            searching = ~(e_trial <= e_now)
            step = np.full(len(live), float(alpha))
            while _any(searching):
                now = searching.nonzero()[0]
                step[now] *= 0.5
                trial[now] = x_l[now] + step[now, None, None] * dx[now]
                sub = _groups(rows_l[now])
                (e_trial[now], centroid[now], e_c[now], e_x[now],
                 pulled[now]) = evaluate(trial[now], tuple(v[now] for v in c),
                                         buffers(len(now), sub))  # fmt: skip
                done = (e_trial[now] <= e_now[now]) | (step[now] < 1e-6)
                searching[now[done]] = False
        if len(live) == count:
            x = trial
        else:
            x[live] = trial
        stop = _max(np.abs(trial - x_l).reshape(len(trial), -1), 1) < tolerance_m
        if it >= max_iterations or _all(stop):
            iterations[live], converged[live], error2[live] = it, stop, centroid
            break
        if not _any(stop):
            x_l, e_now = trial, e_trial
            continue
        ended = live[stop]
        iterations[ended], converged[ended], error2[ended] = it, True, centroid[stop]
        keep = (~stop).nonzero()[0]
        live, c = live[keep], tuple(v[keep] for v in c)
        groups = _groups(c[0])
        room = buffers(len(keep), groups)
        x_l, e_now = trial[keep], e_trial[keep]
        e_c, e_x, pulled = e_c[keep], e_x[keep], pulled[keep]
    return x, np.sqrt(error2), iterations, converged


@dataclass(frozen=True)
class GuidanceConfig:
    """Parameters of the guidance (validated once)."""

    mode: str  # "ik" | "same" | "direct"
    target_xy: tuple[float, float]
    dt: float = 1.0
    state_weight: float | tuple = 50.0  # S (number = times I2), report §IV-E.1 / original
    input_weight: float | tuple = 0.1  # R
    horizon: str = "to-ground"  # "to-ground" | "infinite"
    postural_target: str = "centroid"  # "centroid" (desired centroid) | "target"
    postural_schedule: str = "distance"  # "distance" | "time"
    postural_weight: float = 1e-3  # w_max
    postural_distance_m: float = 100.0  # L of w = w_max exp(-d / L)
    postural_rate_per_s: float = 0.05  # r of the time schedule (original 0.05)
    damping: float = 1e-3  # beta (original 1e-3)
    ik_tolerance_m: float = 1e-6
    ik_max_iterations: int = 50
    landed_clearance_m: float = 15.0  # goals are kept this far from agents believed landed
    #: the wind's push over the agent's response time (the cells' landed_push_m, from
    #: OnboardModel.landed_push_m), added to landed_clearance_m
    landed_push_m: float = 0.0
    ik_share: str = "time-to-ground"  # "time-to-ground" | "uniform": who corrects the centroid
    #: the landing plan: agent j's slot, its offset from the target (N rows of (x, y); empty:
    #: no plan, the report's guidance); the guidance then steers x_j - slot_j (module docstring)
    slots: tuple[tuple[float, float], ...] = ()
    #: the onboard model: the open sink rate (time to the ground), the landed rule and κ (who
    #: is fixed in the IK: believed at or below landed_altitude_m + κ σ_z)
    model: OnboardModel = field(default_factory=OnboardModel)

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, not {self.mode!r}")
        if self.horizon not in ("to-ground", "infinite"):
            raise ValueError(f"horizon must be to-ground or infinite, not {self.horizon!r}")
        if self.postural_target not in ("centroid", "target"):
            raise ValueError(
                f"postural_target must be centroid or target, not {self.postural_target!r}"
            )
        if self.ik_share not in ("time-to-ground", "uniform"):
            raise ValueError(f"ik_share must be time-to-ground or uniform, not {self.ik_share!r}")
        if self.postural_schedule not in ("distance", "time"):
            raise ValueError(
                f"postural_schedule must be distance or time, not {self.postural_schedule!r}"
            )
        if not isinstance(self.model, OnboardModel):
            raise ValueError("model must be an OnboardModel")
        for name in ("dt", "postural_distance_m", "damping", "ik_tolerance_m"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0")
        for name in (
            "postural_weight",
            "postural_rate_per_s",
            "landed_clearance_m",
            "landed_push_m",
        ):
            if not getattr(self, name) >= 0:  # also NaN
                raise ValueError(f"{name} must be >= 0")
        target = np.asarray(self.target_xy, float)
        if target.shape != (2,) or not np.all(np.isfinite(target)):
            raise ValueError(f"target_xy must be two finite numbers, not {self.target_xy!r}")
        if not isinstance(self.ik_max_iterations, (int, np.integer)):
            raise ValueError("ik_max_iterations must be an integer")
        if self.ik_max_iterations < 1:
            raise ValueError("ik_max_iterations must be >= 1")
        weight_matrix(self.state_weight, "state_weight", definite=False)
        weight_matrix(self.input_weight, "input_weight")
        if self.slots:
            slots = np.asarray(self.slots, float)
            if slots.ndim != 2 or slots.shape[1] != 2 or not np.all(np.isfinite(slots)):
                raise ValueError("slots must be rows of two finite numbers")

    @property
    def S(self) -> np.ndarray:
        return weight_matrix(self.state_weight, "state_weight", definite=False)

    @property
    def R(self) -> np.ndarray:
        return weight_matrix(self.input_weight, "input_weight")


@dataclass
class GuidanceOutput:
    """The step's guidance; N agents (rows of agents not guided hold their own position)."""

    mode: str
    goals: np.ndarray  # (N, 2) the goal handed to the avoidance / low level
    centroid: np.ndarray  # (N, 2) each agent's centroid estimate c_i
    desired_centroid: np.ndarray  # (N, 2) c_d = c_i + dt share u_c
    input: np.ndarray  # (N, 2) u_c, the centroid's input
    gain: np.ndarray  # (N,) K[0, 0] used (the gains are isotropic for S, R multiples of I)
    horizon_steps: np.ndarray  # (N,) steps to go (0: infinite horizon)
    weight: np.ndarray  # (N,) postural weight w (IK)
    iterations: np.ndarray  # (N,) IK iterations
    ik_error_m: np.ndarray  # (N,) |c_d - f(x)| after the IK
    guided: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))  # (N,) canopy open
    share: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (N,) airborne share m/n


@dataclass
class Guidance:
    """The guidance block of N agents. State: each agent's opening time (time schedule)."""

    cfg: GuidanceConfig
    _opened_s: dict[int, float] = field(default_factory=dict)
    #: landed memory: _landed_xy[i, j] where agent i last believed agent j on the ground
    _landed_xy: np.ndarray | None = None
    _landed: np.ndarray | None = None
    _gains: dict[float, np.ndarray] = field(default_factory=dict)
    _K_inf: dict[float, np.ndarray] = field(default_factory=dict)
    #: the Riccati P after the last gain of each table in _gains
    _last_P: dict[float, np.ndarray] = field(default_factory=dict)

    @functools.cached_property
    def _slots(self) -> np.ndarray | None:
        """cfg.slots as an (N, 2) array, None without a landing plan."""
        return np.asarray(self.cfg.slots, float) if self.cfg.slots else None

    def gain(self, steps_to_go: int, share: float = 1.0) -> np.ndarray:
        """The gain with ``steps_to_go`` inputs left (0 or "infinite" horizon: steady state) for
        the centroid model x+ = x + dt share u (``share``: the fraction of the agents that move)."""
        cfg = self.cfg
        key = round(float(share), 12)
        if cfg.horizon == "infinite" or steps_to_go <= 0:
            if key not in self._K_inf:
                self._K_inf[key] = dlqr_gain(cfg.dt * share, cfg.S, cfg.R)
            return self._K_inf[key]
        gains = self._gains.get(key)
        if gains is None or len(gains) < steps_to_go:
            # the table grows (doubling) by going on with the recursion from its last P
            have = 0 if gains is None else len(gains)
            size = max(steps_to_go, 2 * have, 64)
            last = self._last_P.get(key)
            last = cfg.S if last is None else last
            more, self._last_P[key] = _riccati(cfg.dt * share, cfg.S, cfg.R, last, size - have)
            gains = self._gains[key] = more if gains is None else np.concatenate([gains, more])
        return gains[steps_to_go - 1]

    def _gains_for(self, share: float, steps_to_go: np.ndarray) -> np.ndarray:
        """(k, 2, 2): the gains :meth:`gain` gives at this share for each of ``steps_to_go``
        (all the steady-state one with the infinite horizon)."""
        if self.cfg.horizon == "infinite":
            return np.broadcast_to(self.gain(0, share), (len(steps_to_go), 2, 2))
        table, top = self._gains.get(round(float(share), 12)), int(_max(steps_to_go))
        if table is None or len(table) < top:
            self.gain(top, share)  # the table far enough
            table = self._gains[round(float(share), 12)]
        return table[steps_to_go - 1]

    def _remember_landed(self, mean: np.ndarray, known: np.ndarray, cov: np.ndarray | None
                         ) -> None:  # fmt: skip
        """Remember where each agent believed the others landed (they no longer move)."""
        n = len(known)
        if self._landed is None or self._landed.shape != (n, n):
            self._landed = np.zeros((n, n), bool)
            self._landed_xy = np.zeros((n, n, 2))
        model = self.cfg.model
        assert self._landed_xy is not None
        # few beliefs (an eighth of N^2 or less) in a swarm of some tens: those only (the
        # gathers cost more than they save in a small swarm)
        if cov is not None and n >= 32 and 8 * int(_add(known, None)) < n * n:
            i, j = known.nonzero()
            down = believed_landed(mean[i, j, 2], cov[i, j], model.landed_altitude_m, model.kappa)
            down &= i != j  # not oneself
            if _any(down):
                i, j = i[down], j[down]
                self._landed[i, j] = True
                self._landed_xy[i, j] = mean[i, j, :2]
            return
        down = known & believed_landed(mean[:, :, 2], cov, model.landed_altitude_m, model.kappa)
        down.flat[:: n + 1] = False  # not oneself
        if _any(down, None):
            self._landed |= down
            self._landed_xy[down] = mean[down][:, :2]

    def _inverse_kinematics(self, t_s: float, ids: np.ndarray, mean: np.ndarray, xy: np.ndarray,
                            seen_count: np.ndarray, movable: np.ndarray, movable_count: np.ndarray,
                            off: np.ndarray, c_d: np.ndarray, target: np.ndarray,
                            any_landed: bool, out: tuple[np.ndarray, ...]) -> None:  # fmt: skip
        """The IK of the guided agents ``ids`` (rows of movable, ..., columns of xy; ``off`` =
        c - target; ``any_landed``: whether they have seen an agent land): their goals (own new
        positions), postural weights, iterations and centroid errors, written in the rows
        ``ids`` of the arrays ``out``.

        Agent i's problem is :func:`ik_solve`'s with x0 its movable columns in order and the
        seen landed ones fixed, laid out as :func:`ik_solves` lays it out (rows [0, m), zeros
        below; the problems in the order of their m) and solved by :func:`_ik_batch`.
        """
        cfg = self.cfg
        count = len(ids)
        order = movable_count.argsort(kind="stable")  # problem j is agent ids[order[j]]
        agent, rows = ids[order], movable_count[order]
        size = int(rows[-1])
        # the movable columns of every problem, in order: (problem, column) row-major
        r, col = movable[order].nonzero()
        pos = np.arange(len(r)) - (rows.cumsum() - rows)[r]  # the row in its problem
        mine = col == agent[r]
        me = pos[mine]  # each problem's own row (one each, in problem order, if it knows itself)
        if len(me) != count:  # at most one own row per problem
            raise ValueError("an agent guided by the IK must know itself")
        start = np.zeros((count, size, 2))
        start[r, pos] = xy[col, order[r]]
        if not any_landed:  # nothing fixed
            fixed_sum = np.zeros((count, 2))
        else:  # the seen landed agents, in order (xy is 0 where not seen)
            fixed, kept = np.empty((len(xy), count, 2)), movable[order].T
            xy_o = xy[:, order]
            fixed[:, :, 0] = np.where(kept, 0.0, xy_o[:, :, 0])
            fixed[:, :, 1] = np.where(kept, 0.0, xy_o[:, :, 1])
            fixed_sum = _add(fixed, 0)
        c_d = c_d[order]
        post = np.zeros((count, size, 2))
        post[r, pos] = target if cfg.postural_target == "target" else c_d[r]
        distance = np.sqrt(_dots(off, off))[order]  # what np.linalg.norm(c - target) gives
        if cfg.postural_schedule == "distance":
            w = cfg.postural_weight * np.array(
                [math.exp(v) for v in (-np.maximum(distance, 0.0) / cfg.postural_distance_m
                                       ).tolist()])  # fmt: skip
        else:
            w = np.array([postural_weight(cfg.postural_schedule, cfg.postural_weight, d,
                                          cfg.postural_distance_m, t_s - self._opened_s[i],
                                          cfg.postural_rate_per_s)
                          for d, i in zip(distance.tolist(), agent.tolist(), strict=True)])
        b2s = np.zeros((count, size, 1))
        if cfg.ik_share == "time-to-ground":
            # each agent's share of the correction in proportion to its time left; the mean
            # time left summed as numpy sums each agent's own (m,) array
            z = np.maximum(mean[agent[r], col, 2], 0.0)
            t_valid = np.maximum(z / cfg.model.sink_open_mps, cfg.dt)
            if size <= 2:  # one or two numbers: their sum is the same in any order
                total = np.bincount(r, t_valid, count)
                beta = cfg.damping * np.sqrt((total / rows)[r] / t_valid)
                b2s[r, pos, 0] = beta * beta
            else:
                t_left = np.zeros((count, size))
                t_left[r, pos] = t_valid
                for m, which in _groups(rows):  # the problems of the same m together
                    t_m = t_left[which, :m]
                    beta = cfg.damping * np.sqrt(_add(t_m, 1)[:, None] / m / t_m)
                    b2s[which, :m, 0] = beta * beta
            scalar = np.zeros(count, bool)
        else:
            b2s[r, pos] = float(cfg.damping) ** 2
            scalar = np.ones(count, bool)
        x, error, iterations, _ = _ik_batch(
            start, rows, fixed_sum, seen_count[order], c_d, post, w * w, b2s, scalar,
            cfg.ik_tolerance_m, cfg.ik_max_iterations, 1.0,
        )  # fmt: skip
        goals, weight, its, ik_err = out
        goals[agent], weight[agent], its[agent], ik_err[agent] = (
            x[np.arange(count), me], w, iterations, error)  # fmt: skip

    def step(self, t_s: float, inputs: GuidanceInputs) -> GuidanceOutput:
        """Goals for the next step, at time ``t_s`` (the inputs: :class:`controllers.signals.
        GuidanceInputs`).

        An agent believed landed stays in the centroid of the agents that saw it land, at the
        place they last saw it, also once it is out of their sensing range (its belief would
        otherwise be dropped and the centroid would forget it).
        """
        cfg = self.cfg
        phase, sink_mps = np.asarray(inputs.phase), inputs.sink_mps
        beliefs = inputs.beliefs
        mean, known, cov = beliefs.mean, beliefs.known, beliefs.cov
        n = len(phase)
        if beliefs.n != n:
            raise ValueError(f"beliefs of {beliefs.n} agents for {n} phases")
        own = mean.diagonal(0, 0, 1).T  # (N, 3): each agent's belief of itself
        self._remember_landed(mean, known, cov)
        assert self._landed is not None and self._landed_xy is not None
        target = np.asarray(cfg.target_xy, float)
        slots = self._slots
        if slots is not None and len(slots) != n:
            raise ValueError(f"a landing plan of {len(slots)} slots for {n} agents")
        guided = phase == 2
        ids = guided.nonzero()[0]
        count = len(ids)
        every = count == n
        goals = own[:, :2].copy()
        horizon = np.zeros(n, int)
        weight, ik_err = np.zeros(n), np.zeros(n)
        iterations = np.zeros(n, int)
        if not every:  # the rows of the agents not guided
            centroid, desired, u = goals.copy(), goals.copy(), np.zeros((n, 2))
            gain, shares = np.zeros(n), np.ones(n)
        if count:
            for i in ids.tolist():
                self._opened_s.setdefault(i, t_s)
            # every guided agent's row of the swarm, over all N columns: who it has seen
            # (known, or seen land), who is landed and who moves, and where: xy[j, k], agent
            # j as guided agent k believes it (zero where not seen: the landed memory is zero
            # where nothing landed), so that the sums over the agents an agent has seen are
            # a reduction over the first axis, numpy's sum of the agent's rows in order
            sel = slice(None) if every else ids
            landed = self._landed[sel]
            known_t, mean_t = known[sel].T, mean[sel].transpose(1, 0, 2)
            landed_t = self._landed_xy[sel].transpose(1, 0, 2)
            xy = np.empty((n, count, 2))  # built coordinate by coordinate: faster
            xy[:, :, 0] = np.where(known_t, mean_t[:, :, 0], landed_t[:, :, 0])
            xy[:, :, 1] = np.where(known_t, mean_t[:, :, 1], landed_t[:, :, 1])
            seen = known[sel] | landed
            any_landed = bool(_any(landed, None))
            real = xy  # the landed canopies where they are, for keep_clear
            if slots is not None:  # the landing plan: every agent seen as x_j - slot_j
                xy = np.empty_like(real)
                for a in (0, 1):
                    xy[:, :, a] = real[:, :, a] - np.where(seen.T, slots[:, a, None], 0.0)
            movable = seen & ~landed if any_landed else seen  # never landed in one's own row
            seen_count = _add(seen, 1)
            movable_count = _add(movable, 1) if any_landed else seen_count
            c = _add(xy, 0) / seen_count[:, None]  # numpy's row order, zeros added
            if cfg.horizon == "to-ground":
                sink = cfg.model.sink_open_mps if sink_mps is None else np.asarray(sink_mps, float)
                if getattr(sink, "ndim", 0):
                    sink = (sink if sink.shape == (n,) else np.broadcast_to(sink, (n,)))[sel]
                rate = np.maximum(sink, 1e-3)
                steps = np.ceil(np.maximum(own[sel, 2], 0.0) / (rate * cfg.dt) - 1e-9)
                if not _all(np.isfinite(steps)):
                    raise ValueError("the time to the ground must be finite")
                horizon[sel] = np.maximum(steps, 1.0)
            if cfg.mode == "direct" or not any_landed:
                share, values = np.ones(count), [1.0]  # m / n = 1.0 exactly when none landed
            else:
                share = movable_count / seen_count
                values = np.unique(share).tolist()
            if len(values) == 1:  # the gains per share, all steps to go at once
                K = self._gains_for(values[0], horizon[sel])
            else:
                K = np.empty((count, 2, 2))
                for value in values:
                    rows = share == value
                    K[rows] = self._gains_for(value, horizon[sel][rows])
            off = c - target
            u_c = np.matmul(-K, off[:, :, None]).reshape(count, 2)  # what -K @ (c - target) gives
            # c + dt share u (dt 1.0 = dt: the same numbers when no one landed)
            c_d = c + (cfg.dt * u_c if len(values) == 1 and values[0] == 1.0
                       else (cfg.dt * share)[:, None] * u_c)  # fmt: skip
            if every:
                centroid, desired, u, gain, shares = c, c_d, u_c, K[:, 0, 0].copy(), share
            else:
                centroid[sel], desired[sel], u[sel], gain[sel], shares[sel] = (
                    c, c_d, u_c, K[:, 0, 0], share)  # fmt: skip
            mine = 0.0 if slots is None else slots[sel]  # each guided agent's own slot
            if cfg.mode == "direct":
                goals[sel] = target + mine
            elif cfg.mode == "same":
                goals[sel] = own[sel, :2] + cfg.dt * u_c
            else:
                self._inverse_kinematics(t_s, ids, mean, xy, seen_count, movable, movable_count,
                                         off, c_d, target, any_landed,
                                         (goals, weight, iterations, ik_err))  # fmt: skip
                if slots is not None:  # back from the slot coordinates
                    goals[sel] += mine
            if cfg.landed_clearance_m > 0 and any_landed:
                # the goal stays clear of the landed canopies by the wind's push too, so that
                # an agent holding its goal is not parked on the avoidance's keep-out boundary
                clearance = cfg.landed_clearance_m + cfg.landed_push_m
                d = goals[sel][None, :, :] - real
                r2 = np.where(landed.T, d[:, :, 0] * d[:, :, 0] + d[:, :, 1] * d[:, :, 1], np.inf)
                # keep_clear returns the goal unchanged when it is in no disc
                for k in (np.minimum.reduce(r2, 0) < clearance * clearance).nonzero()[0].tolist():
                    i = int(ids[k])
                    goals[i] = keep_clear(goals[i], own[i, :2], real[landed[k], k], clearance)
        elif every:  # no agent at all
            centroid, desired, u = goals.copy(), goals.copy(), np.zeros((n, 2))
            gain, shares = np.zeros(n), np.ones(n)
        return GuidanceOutput(mode=cfg.mode, goals=goals, centroid=centroid,
                              desired_centroid=desired, input=u, gain=gain,
                              horizon_steps=horizon, weight=weight, iterations=iterations,
                              ik_error_m=ik_err, guided=guided, share=shares)  # fmt: skip
