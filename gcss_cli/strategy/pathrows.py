"""The whole-path problem's constraint rows in the order IPOPT sees them, their bounds and
the constraint Jacobian's sparse layout, and the first-order optimality at a solution.

The rows g are, in order: each waypoint's rows (its pose residuals, then the exact-axis
conditions when the axis is held exactly), the joint steps ((N−1)·n), the Kj steps when
scheduled, the linear rows (`PathNLP.linear`), then the clearance rows. The Jacobian is
block-banded: one block per waypoint and the constant ±1 of the steps.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from gcss_cli.core.verify import CLEAR_TOL
from gcss_cli.strategy import pathnlp
from gcss_cli.strategy.pathnlp import Frame, PathNLP

# The joint steps are held this fraction inside their bounds: where IPOPT stops at its
# iteration limit a little off the pose, the projection onto the pose afterwards moves a
# step by a few 1e-6 of its bound (on the 106° corner from seed 3 that lost an exact-axis
# solution at 1.000001-1.000005× the bound)
STEP_ROOM = 1e-5


@dataclass(frozen=True)
class Layout:
    """Where the constraint rows g and their Jacobian's entries are (`jacobian_layout`)."""

    n_g: int  # the number of rows
    linear: Any | None  # the linear rows L (scipy COO, (r, N·n)), None without
    clear_rows: np.ndarray  # (R,2) the (waypoint, pair) rows of the clearance constraints
    sparsity: Any  # casadi.Sparsity of the Jacobian (n_g × number of variables)
    order: np.ndarray  # the column-major (casadi's) order of the triplets below
    constant: np.ndarray  # the Jacobian entries that do not depend on x (steps, linear rows)


def waypoint_rows(p: PathNLP, x: np.ndarray, exact_axis: list[Frame] | None) -> tuple[np.ndarray, np.ndarray]:
    """(values, Jacobian blocks) of the rows of each waypoint: the pose residuals, then the
    exact-axis conditions when `exact_axis` gives a frame per waypoint.

    Args:
        p: the problem.
        x: its variables.
        exact_axis: a frame per waypoint (`ellipse.exact_frame`), or None.

    Returns:
        (values (N·k,), Jacobian blocks in each waypoint's joints (N,k,n)), k rows a waypoint.
    """
    h, a = pathnlp.pose_constraints(p, x)
    assert a is not None  # asked with its Jacobian
    if exact_axis is not None:
        e, de, _ = pathnlp.exact_axis_constraints(p, x, exact_axis)
        h = np.concatenate([h.reshape(p.n_wp, len(p.pose_idx)), e], axis=1).ravel()
        a = np.concatenate([a, de], axis=1)
    return h, a


def waypoint_row_bounds(p: PathNLP, x0: np.ndarray, exact_axis: list[Frame] | None) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds of one waypoint's rows: the pose residuals = 0, then the exact-axis
    equalities = 0 and its margins ≥ 0 (their count read at the variables x0).
    """
    lb, ub = np.zeros(len(p.pose_idx)), np.zeros(len(p.pose_idx))
    if exact_axis is None:
        return lb, ub
    e0, _, n_eq = pathnlp.exact_axis_constraints(p, x0, exact_axis)
    n_in = e0.shape[1] - n_eq
    return np.r_[lb, np.zeros(n_eq + n_in)], np.r_[ub, np.zeros(n_eq), np.full(n_in, np.inf)]


def stop_slack(p: PathNLP, k: int, n_clear: int, pose_tol: float) -> np.ndarray:
    """(n_g,) in the rows' order (`bounds`): how far beyond its bounds each row may be where
    a solve with the axis held exactly stops at a stall (`wholepath.FeasibilityStall`) and its
    point is still kept as a trajectory: the pose residuals `pose_tol` [m, rad] (a few Newton
    steps restore the pose), the exact-axis conditions inf (the rows the stall follows), the
    steps STEP_ROOM of their bound (the room they are held inside it), the clearance
    CLEAR_TOL [m]; k rows per waypoint, the first of them the pose's.
    """
    per_wp = np.r_[np.full(len(p.pose_idx), pose_tol), np.full(k - len(p.pose_idx), np.inf)]
    parts = [np.tile(per_wp, p.n_wp), STEP_ROOM * p.step.ravel()]
    if p.scheduled:
        parts.append(np.zeros((p.n_wp - 1) * p.kin.n))
    if p.linear is not None:
        parts.append(STEP_ROOM * np.asarray(p.linear[1], dtype=float))
    parts.append(np.full(n_clear, CLEAR_TOL))
    return np.concatenate(parts)


def jacobian_layout(p: PathNLP, k: int, clear_rows: np.ndarray, nx: int) -> Layout:
    """The constraint rows' layout: g = (k rows per waypoint, joint steps ((N−1)·n)[, Kj steps],
    the linear rows, the clearance rows `clear_rows` ((R,2) of (waypoint, pair),
    `pathnlp.clearance_pairs`)), evaluated by one callback with its sparse Jacobian over the
    nx variables, so casadi differentiates nothing itself.
    """
    import casadi as ca

    n, nw = p.kin.n, p.n_wp
    diff = difference_matrix(nw, n)
    blocks = [pose_pattern(nw, k, n), (diff.row + nw * k, diff.col, diff.data)]
    if p.scheduled:
        blocks.append((diff.row + nw * k + (nw - 1) * n, diff.col + nw * n, diff.data))
    n_g = nw * k + (nw - 1) * n * (2 if p.scheduled else 1)
    lin = None if p.linear is None else p.linear[0].tocoo()
    if lin is not None:
        blocks.append((lin.row + n_g, lin.col, lin.data))
        n_g += lin.shape[0]
    # the clearance rows come last, after the rows above: d − margin ≥ 0
    blocks.append((n_g + np.repeat(np.arange(len(clear_rows)), n),
                   (clear_rows[:, :1] * n + np.arange(n)).ravel(), None))
    n_g += len(clear_rows)
    rows = np.concatenate([b[0] for b in blocks])
    cols = np.concatenate([b[1] for b in blocks])
    jac_sparsity = ca.Sparsity.triplet(n_g, nx, rows.tolist(), cols.tolist())
    order = np.lexsort((rows, cols))  # casadi stores column-major
    constant = np.concatenate([b[2] for b in blocks[1:-1]])
    return Layout(n_g, lin, clear_rows, jac_sparsity, order, constant)


def bounds(p: PathNLP, per_wp_lb: np.ndarray, per_wp_ub: np.ndarray,
           n_clear: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(lbg, ubg, lbx, ubx) of the whole-path problem, in the rows' order: the rows of each
    waypoint (`per_wp_lb/ub`), the joint steps within their bounds less STEP_ROOM, the Kj steps
    and bounds when scheduled, the linear rows, then the n_clear clearance rows (≥ 0).
    """
    nw = p.n_wp
    lbg = [np.tile(per_wp_lb, nw), -(1.0 - STEP_ROOM) * p.step.ravel()]
    ubg = [np.tile(per_wp_ub, nw), (1.0 - STEP_ROOM) * p.step.ravel()]
    lbx = [np.tile(p.lower, nw)]
    ubx = [np.tile(p.upper, nw)]
    if p.scheduled:
        assert p.kj_rate is not None and p.kj_bounds is not None  # both set on a scheduled problem
        scale = pathnlp.kj_scale(p)
        lbg.append(-(p.kj_rate / scale).ravel())
        ubg.append((p.kj_rate / scale).ravel())
        lbx.append(np.tile(p.kj_bounds[:, 0] / scale, nw))
        ubx.append(np.tile(p.kj_bounds[:, 1] / scale, nw))
    if p.linear is not None:
        lbg.append(-(1.0 - STEP_ROOM) * p.linear[1])
        ubg.append((1.0 - STEP_ROOM) * p.linear[1])
    lbg.append(np.zeros(n_clear))
    ubg.append(np.full(n_clear, np.inf))
    return np.concatenate(lbg), np.concatenate(ubg), np.concatenate(lbx), np.concatenate(ubx)


def stationarity(p: PathNLP, x: np.ndarray, pose_jac: np.ndarray, lam_g: np.ndarray, lam_x: np.ndarray,
                 axis: bool = True) -> float:
    """‖∇f + J_gᵀ λ_g + λ_x‖∞: the first-order optimality (KKT) residual at x, for the
    multipliers of the constraints g = (pose residuals, joint steps[, Kj steps][, linear rows])
    and of the bounds (the clearance rows' share comes with `lam_x`), computed here from the
    problem's own derivatives.

    Args:
        p: the problem.
        x: the variables at the solution.
        pose_jac: the waypoints' row Jacobian blocks (N,k,n) (`waypoint_rows`).
        lam_g: the multipliers of g without the clearance rows.
        lam_x: the bounds' multipliers (len(x),), plus the clearance rows' J_cᵀ λ_c.
        axis: whether the axis term is part of the objective (as `objective_and_gradient`).

    Returns:
        The largest absolute entry of the Lagrangian's gradient.
    """
    n, nw, k = p.kin.n, p.n_wp, pose_jac.shape[1]  # k: nonlinear constraint rows per waypoint
    grad = pathnlp.objective_and_gradient(p, x, axis=axis)[1].copy()
    lam_h = lam_g[: nw * k].reshape(nw, k)
    grad[: nw * n] += np.einsum("wkn,wk->wn", pose_jac, lam_h).ravel()
    blocks = [(0, lam_g[nw * k: nw * k + (nw - 1) * n])]
    if p.scheduled:
        blocks.append((nw * n, lam_g[nw * k + (nw - 1) * n: nw * k + 2 * (nw - 1) * n]))
    for start, lam in blocks:  # d_k = x_{k+1} − x_k: ∂/∂x_{k+1} = +λ_k, ∂/∂x_k = −λ_k
        lam = lam.reshape(nw - 1, n)
        part = np.zeros((nw, n))
        part[1:] += lam
        part[:-1] -= lam
        grad[start: start + nw * n] += part.ravel()
    if p.linear is not None:
        grad[: nw * n] += p.linear[0].T @ lam_g[len(lam_g) - p.linear[0].shape[0]:]
    return float(np.abs(grad + lam_x).max())


def pose_pattern(nw: int, k: int, n: int) -> tuple[np.ndarray, np.ndarray, None]:
    """(rows, cols, None) of the block-diagonal pose Jacobian: waypoint w's k rows × its n columns."""
    rows = np.repeat(np.arange(nw * k), n)
    cols = np.broadcast_to(np.arange(nw)[:, None, None] * n + np.arange(n)[None, None, :], (nw, k, n)).ravel()
    return rows, cols, None


def difference_matrix(nw: int, n: int) -> Any:
    """D with (D x)_k = x_{k+1} − x_k for x the N stacked n-vectors (scipy COO, (N−1)·n × N·n)."""
    from scipy.sparse import coo_matrix

    r = np.arange((nw - 1) * n)
    values = np.r_[-np.ones(len(r)), np.ones(len(r))]
    return coo_matrix((values, (np.r_[r, r], np.r_[r, r + n])), shape=((nw - 1) * n, nw * n))
