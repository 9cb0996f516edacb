"""The Gauss–Newton SQP's active-set steps (core/sqp.py) where their working sets cycle.

With more rows held than joints (the pose and several clearance pairs at their margin) the
active sets can come back to an earlier state. The steps then return what the loop would
return at its iteration cap, without running to it. Checked here against the loops run to
their caps, written out independently: the same step, bit for bit, on random instances
with more rows than joints, where many of them cycle (41 of 60 working sets, 15 bound sets).
"""

from __future__ import annotations

import numpy as np

from gcss_cli.core import sqp


def _bounded_to_cap(rr, rhs, a, h, q, lo, hi):
    """The bound-constrained step's primal active set, every iteration up to its cap."""
    dq, _ = sqp._solve_kkt(rr, rhs, a, h)
    if np.all(q + dq >= lo) and np.all(q + dq <= hi):
        return dq, False
    n = len(q)
    free = ~(((q <= lo) & (rhs < 0)) | ((q >= hi) & (rhs > 0)))
    dq = np.zeros(n)
    scale = 1e-14 * (1.0 + np.abs(rhs).max())
    seen, cycled = set(), False
    for _ in range(3 * n + 3):
        key = free.tobytes() + dq.tobytes()
        cycled |= key in seen
        seen.add(key)
        target, lam = sqp._kkt_step(rr, rhs, a, h, free, dq)
        p = target - dq
        with np.errstate(divide="ignore", invalid="ignore"):
            room = np.where(p < 0, (lo - q - dq) / p, np.where(p > 0, (hi - q - dq) / p, np.inf))
        room = np.where(free, np.maximum(room, 0.0), np.inf)
        i = int(np.argmin(room))
        if room[i] < 1.0:
            dq = dq + room[i] * p
            dq[i] = (lo[i] if p[i] < 0 else hi[i]) - q[i]
            free[i] = False
            continue
        dq = target
        if free.all():
            break
        grad = rr @ dq - rhs + (a.T @ lam if lam.size else 0.0)
        at_lo = q + dq <= lo + 1e-15
        wrong = np.where(~free, np.where(at_lo, -grad, grad), -np.inf)
        i = int(np.argmax(wrong))
        if wrong[i] <= scale:
            break
        free[i] = True
    return dq, cycled


def _clear_to_cap(rr, rhs, a, h, q, lo, hi, c, g, tol):
    """The clearance rows' working set, every iteration up to its cap (bounded steps to theirs)."""
    work = c <= 0.0
    dq = np.zeros(len(q))
    seen, cycled = set(), False
    for _ in range(2 * len(c) + 2):
        cycled |= work.tobytes() in seen
        seen.add(work.tobytes())
        dq, _ = _bounded_to_cap(rr, rhs, np.vstack([a, g[work]]), np.concatenate([h, c[work]]), q, lo, hi)
        lin = c + g @ dq
        out = ~work & (lin < -tol)
        if out.any():
            work[int(np.argmin(np.where(out, lin, np.inf)))] = True
            continue
        if not work.any():
            break
        free = (q + dq > lo + 1e-12) & (q + dq < hi - 1e-12)
        m = np.vstack([-a, g[work]]).T[free]
        mu = np.linalg.lstsq(m, (rr @ dq - rhs)[free], rcond=None)[0][len(h):]
        if mu.min() >= -1e-12 * (1.0 + np.abs(rhs).max()):
            break
        work[np.flatnonzero(work)[int(np.argmin(mu))]] = False
    return dq, cycled


def _instance(rng, n=7):
    b = rng.standard_normal((n, n))
    m, k = int(rng.integers(3, 7)), int(rng.integers(2, 12))  # pose rows, clearance rows
    q = rng.uniform(-1.0, 1.0, n)
    return (b @ b.T + 0.1 * np.eye(n), rng.standard_normal(n), rng.standard_normal((m, n)),
            0.1 * rng.standard_normal(m), q, q - rng.uniform(0.0, 0.3, n), q + rng.uniform(0.0, 0.3, n),
            rng.uniform(-0.05, 0.05, k), rng.standard_normal((k, n)))


def test_cycling_steps_are_the_steps_at_the_iteration_cap():
    rng = np.random.default_rng(0)
    cycles = {"clear": 0, "bounded": 0}
    for _ in range(60):
        rr, rhs, a, h, q, lo, hi, c, g = _instance(rng)
        want, cycled = _clear_to_cap(rr, rhs, a, h, q, lo, hi, c, g, 1e-6)
        cycles["clear"] += cycled
        np.testing.assert_array_equal(sqp._clear_step(rr, rhs, a, h, q, lo, hi, c, g, 1e-6), want)
        rows = np.vstack([a, g]), np.concatenate([h, c])
        want, cycled = _bounded_to_cap(rr, rhs, *rows, q, lo, hi)
        cycles["bounded"] += cycled
        np.testing.assert_array_equal(sqp._bounded_step(rr, rhs, *rows, q, lo, hi), want)
    # the instances do exercise the cycles (else the comparison would prove nothing)
    assert cycles["clear"] > 10 and cycles["bounded"] > 0, cycles


def test_the_cycle_index_is_where_the_sequence_is_at_the_cap():
    """On random maps of a small state set (every sequence of one ends in a cycle): the state
    at the cap, iterated there, is the state at `cycle_index` of the first repeat."""
    rng = np.random.default_rng(1)
    for _ in range(300):
        m = int(rng.integers(1, 12))
        step = rng.integers(0, m, m)
        seq = [int(rng.integers(0, m))]
        cap = int(rng.integers(0, 40))
        while len(seq) <= max(cap, m):
            seq.append(int(step[seq[-1]]))
        first_seen: dict[int, int] = {}
        for repeat, state in enumerate(seq):
            if state in first_seen:
                break
            first_seen[state] = repeat
        first = first_seen[seq[repeat]]
        if cap >= first:
            k = sqp.cycle_index(first, repeat, cap)
            assert k < repeat and seq[k] == seq[cap]
