"""Forward kinematics: muscle lengths -> mandible pose, Newton-type of order k.

Order 2 is Newton (paper, Eq. 5). Order 3 is Darvishi-Barati (Eq. 13-14):
one Jacobian, one factorisation and two residuals per iteration. Order k in
general takes k-1 substeps that reuse the same factorisation, which raises the
order by one per substep (Li et al., the paper's ref. 41); the paper goes to
the fifth order.

All frames are solved together with stacked linear algebra; a frame stops
being updated (and counted) once it has a status. The factorisation is a
batched LU-based inverse (numpy.linalg.inv), computed once per iteration and
applied to each substep's residual as a matrix-vector product.

Safeguards the paper lacks:
- stop rules in consistent units beside Eq. 16 (``STOP_RULES``);
- fallback: when a step raises a frame's residual (the higher orders have a
  smaller basin than Newton, and Newton itself can overshoot), the step is
  undone and the frame continues with Levenberg-Marquardt, which falls back
  towards scaled gradient descent where the Jacobian is near singular.
  ``fallback`` records it. Measured on 2000 jaw-workspace poses solved from
  the closed pose: without fallback orders 2/3/5/8 converge on 1984/1836/
  1405/1287, with it on 1998/2000/2000/1997 (step halving on Newton's
  direction instead did worse than plain Newton: 1973 at order 2);
- a per-frame status instead of an exception (``STATUSES``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .kinematics import residual, residual_and_jacobian

STATUSES = (
    "converged",  # the stop rule was met
    "max_iterations",  # still running when the iteration cap was reached
    "diverged",  # non-finite or runaway pose (possible only with fallback off)
    "singular",  # Jacobian 1-norm condition number above COND_MAX
    "stagnated",  # the step stopped shrinking at round-off before reaching tol
    "no_solution",  # Levenberg-Marquardt cannot lower a non-zero residual: unreachable
    "invalid_input",  # NaN lengths or guess: the frame was not solved
)
_RUNNING = -1
CODE = {name: i for i, name in enumerate(STATUSES)}

STOP_RULES = {
    "step": "Eq. 16: infinity norm of the step in X, metres and radians mixed (the paper's)",
    "scaled": "infinity norm of the step with angles times the platform radius: metres",
    "residual": "largest leg-length error |F(X)|, metres",
}
ORDERS = range(2, 9)
COND_MAX = 1e12
# Below this many ulps of the pose (or of the lengths) a step or a residual is round-off.
ROUNDOFF_ULPS = 1e3
MU_START, MU_MIN, MU_MAX = 1e-3, 1e-12, 1e12
# Per-frame mode: the order asked for, or (after a fallback) Levenberg-Marquardt.
_HIGH, _DAMPED = 0, 1


@dataclass
class FKResult:
    """Per-frame solution and diagnostics. Poses are SI (m, rad).

    pose : (T, 6) float
    iterations : (T,) int -- iterations taken (each: one Jacobian, order-1 substeps)
    residual : (T,) float, metres -- max |leg-length error| at the returned pose
    status : (T,) str -- one of STATUSES
    fallback : (T,) bool -- the frame switched to Levenberg-Marquardt
    cond : (T,) float -- 1-norm condition number of the last Jacobian
    history : list of (T, 6) arrays -- the iterates, when recorded
    """

    pose: np.ndarray
    iterations: np.ndarray
    residual: np.ndarray
    status: np.ndarray
    fallback: np.ndarray
    cond: np.ndarray
    settings: dict
    history: list = field(default_factory=list)

    @property
    def converged(self) -> np.ndarray:
        return self.status == "converged"


def _inverse(J: np.ndarray):
    """Batched inverse and 1-norm condition number; exactly singular frames get inf."""
    try:
        Jinv = np.linalg.inv(J)
    except np.linalg.LinAlgError:
        sv = np.linalg.svd(J, compute_uv=False)
        exact = ~(sv[:, -1] > np.finfo(float).eps * sv[:, 0])
        J = J.copy()
        J[exact] = np.eye(J.shape[-1])
        Jinv = np.linalg.inv(J)
        cond = np.linalg.norm(J, 1, axis=(1, 2)) * np.linalg.norm(Jinv, 1, axis=(1, 2))
        cond[exact] = np.inf
        return Jinv, cond
    cond = np.linalg.norm(J, 1, axis=(1, 2)) * np.linalg.norm(Jinv, 1, axis=(1, 2))
    return Jinv, np.where(np.isfinite(cond), cond, np.inf)


def _matvec(A, x):
    return np.einsum("tij,tj->ti", A, x)


def step_norm(step: np.ndarray, stop: str, radius: float) -> np.ndarray:
    """Per-frame size of a step under a stop rule (m or m/rad mixed): (T,)."""
    if stop == "scaled":
        return np.maximum(np.abs(step[:, :3]).max(1), radius * np.abs(step[:, 3:]).max(1))
    return np.abs(step).max(1)


def wrap_angles(X: np.ndarray) -> np.ndarray:
    out = X.copy()
    out[:, 3:] = (out[:, 3:] + np.pi) % (2 * np.pi) - np.pi
    return out


def solve_fk(
    lengths: np.ndarray,
    skull: np.ndarray,
    mandible: np.ndarray,
    guess: np.ndarray,
    *,
    order: int = 3,
    tol: float = 1e-10,
    stop: str = "step",
    max_iter: int = 50,
    fallback: bool = True,
    radius: float | None = None,
    record: bool = False,
) -> FKResult:
    """Solve F(X) = 0 (Eq. 7) for every frame.

    Parameters
    ----------
    lengths : (T, 6) float, metres -- leg lengths; NaN rows become invalid_input
    skull, mandible : (6, 3) float, metres
    guess : (T, 6) or (6,) float, m/rad -- initial poses
    order : int in 2..8 -- convergence order (2 Newton, 3 Darvishi-Barati)
    tol : float -- stop tolerance in the unit of ``stop`` (see STOP_RULES)
    stop : "step" | "scaled" | "residual"
    max_iter : int -- iteration cap
    fallback : bool -- Levenberg-Marquardt for frames whose residual grows
    radius : float, metres -- angle-to-length scale of the "scaled" rule
        (default: mean |b_i|)
    record : bool -- keep every iterate in ``history`` (for convergence plots)
    """
    if order not in ORDERS:
        raise ValueError(f"order must be in 2..8, got {order}")
    if stop not in STOP_RULES:
        raise ValueError(f"stop must be one of {sorted(STOP_RULES)}, got {stop!r}")
    lengths = np.atleast_2d(np.asarray(lengths, dtype=float))
    T = lengths.shape[0]
    X = np.array(np.broadcast_to(guess, (T, 6)), dtype=float)
    if radius is None:
        radius = float(np.mean(np.linalg.norm(mandible, axis=1)))
    runaway = 10.0 * (np.abs(skull).max() + np.abs(mandible).max() + np.nanmax(lengths, initial=0))
    eps = np.finfo(float).eps

    code = np.full(T, _RUNNING)
    code[~(np.isfinite(lengths).all(1) & np.isfinite(X).all(1))] = CODE["invalid_input"]
    iterations = np.zeros(T, dtype=int)
    mode = np.full(T, _HIGH)
    mu = np.full(T, MU_START)
    cond = np.full(T, np.nan)
    prev_res = np.full(T, np.inf)
    prev_step = np.full(T, np.inf)
    X_prev = X.copy()
    history = [X.copy()] if record else []
    # Round-off level of a leg-length residual, per frame.
    res_floor = ROUNDOFF_ULPS * eps * np.where(np.isfinite(lengths), lengths, 0).max(1)

    for _ in range(max_iter):
        idx = np.flatnonzero(code == _RUNNING)
        if idx.size == 0:
            break
        L = lengths[idx]
        F, J = residual_and_jacobian(X[idx], L, skull, mandible)
        res = np.abs(F).max(1)

        if fallback:
            # A step that raised the residual (the higher orders have a smaller basin
            # than Newton) is undone, and the frame goes on with Levenberg-Marquardt.
            back = (mode[idx] == _HIGH) & ~(res <= prev_res[idx]) & (res > res_floor[idx])
            if back.any():
                g = idx[back]
                mode[g] = _DAMPED
                X[g] = X_prev[g]
                F[back], J[back] = residual_and_jacobian(X[g], lengths[g], skull, mandible)
                res[back] = np.abs(F[back]).max(1)

        bad = ~np.isfinite(res) | (np.abs(X[idx, :3]).max(1) > runaway)
        code[idx[bad]] = CODE["diverged"]

        if stop == "residual":
            done = ~bad & (res < tol)
            code[idx[done]] = CODE["converged"]
            bad |= done

        Jinv, c = _inverse(np.where(bad[:, None, None], np.eye(6), J) if bad.any() else J)
        cond[idx] = c
        sing = ~bad & (c > COND_MAX)
        code[idx[sing]] = CODE["singular"]
        keep = ~(bad | sing)
        idx, F, J, Jinv, L, res = idx[keep], F[keep], J[keep], Jinv[keep], L[keep], res[keep]
        if idx.size == 0:
            continue

        # Eq. 5 (k = 2), Eq. 13-14 (k = 3), and k-1 frozen-Jacobian substeps in general.
        step = -_matvec(Jinv, F)
        hi = mode[idx] == _HIGH
        if hi.any() and order > 2:
            Jh, x0 = Jinv[hi], X[idx[hi]]
            y = x0 + step[hi]
            for _sub in range(order - 2):
                y = y - _matvec(Jh, residual(y, L[hi], skull, mandible))
            step[hi] = y - x0
        lo = mode[idx] == _DAMPED
        if lo.any():
            m = mu[idx[lo]]
            step[lo], failed = _levenberg_marquardt_step(
                X[idx[lo]],
                F[lo],
                J[lo],
                step[lo],
                L[lo],
                skull,
                mandible,
                res_floor[idx[lo]],
                m,
            )
            mu[idx[lo]] = m
            if failed.any():
                f = np.flatnonzero(lo)[failed]
                code[idx[f]] = CODE["no_solution"]
                step[f] = 0.0

        moving = code[idx] == _RUNNING
        res_before = prev_res[idx]
        X_prev[idx] = X[idx]
        prev_res[idx] = res
        X[idx[moving]] += step[moving]
        iterations[idx[moving]] += 1
        if record:
            history.append(X.copy())

        snorm = step_norm(step, stop, radius)
        roundoff = ROUNDOFF_ULPS * eps * np.maximum(1.0, np.abs(X[idx]).max(1))
        if stop != "residual":
            conv = moving & (snorm < tol)
            code[idx[conv]] = CODE["converged"]
            moving &= ~conv
        # Stagnation: at round-off, and no longer shrinking (the step, or for the
        # residual rule the residual too).
        stalled = moving & (snorm <= roundoff)
        if stop == "residual":
            stalled &= (res <= res_floor[idx]) & (res >= 0.5 * res_before)
        else:
            stalled &= snorm >= 0.5 * prev_step[idx]
        code[idx[stalled]] = CODE["stagnated"]
        prev_step[idx] = snorm
        runaway_now = moving & ~(np.isfinite(X[idx]).all(1))
        code[idx[runaway_now]] = CODE["diverged"]

    code[code == _RUNNING] = CODE["max_iterations"]
    final_res = np.abs(residual(X, lengths, skull, mandible)).max(1)
    status = np.asarray(STATUSES, dtype=object)[code]
    X[code == CODE["invalid_input"]] = np.nan
    settings = {
        "order": order,
        "tol": tol,
        "stop": stop,
        "stop_rule": STOP_RULES[stop],
        "max_iter": max_iter,
        "fallback": fallback,
        "radius_m": radius,
        "cond_max": COND_MAX,
    }
    return FKResult(
        wrap_angles(X), iterations, final_res, status, mode != _HIGH, cond, settings, history
    )


def _levenberg_marquardt_step(X, F, J, newton, L, skull, mandible, res_floor, mu):
    """One Levenberg-Marquardt step per frame: (J'J + mu diag(J'J)) dx = -J'F.

    mu (per frame, updated in place) rises until ||F||^2 decreases and falls
    after a success, so the step turns from Newton towards scaled gradient
    descent near singular or unreachable configurations. Frames whose residual
    is already at round-off take the plain Newton step, for the stop rule to
    judge. Returns the steps (n, 6) and a mask of frames for which no mu up to
    MU_MAX lowered the residual.
    """
    phi0 = np.einsum("ti,ti->t", F, F)
    JtJ = np.einsum("tki,tkj->tij", J, J)
    g = np.einsum("tki,tk->ti", J, F)
    diag = np.einsum("tii->ti", JtJ)
    step = newton.copy()
    accepted = np.abs(F).max(1) <= res_floor
    while True:
        todo = np.flatnonzero(~accepted & (mu <= MU_MAX))
        if todo.size == 0:
            break
        A = JtJ[todo] + mu[todo, None, None] * (diag[todo, :, None] * np.eye(6))
        dx = -np.linalg.solve(A, g[todo][..., None])[..., 0]
        Ft = residual(X[todo] + dx, L[todo], skull, mandible)
        ok = np.einsum("ti,ti->t", Ft, Ft) < phi0[todo]
        step[todo[ok]] = dx[ok]
        accepted[todo[ok]] = True
        mu[todo[ok]] = np.maximum(mu[todo[ok]] / 3, MU_MIN)
        mu[todo[~ok]] *= 4
    return step, ~accepted


def solve_fk_sequential(
    lengths: np.ndarray, skull: np.ndarray, mandible: np.ndarray, first_guess: np.ndarray, **kw
) -> FKResult:
    """Warm start: each frame starts from the previous frame's solution.

    Sequential by nature, so this loops over frames (each a batch of one). A
    frame that does not converge hands on the last converged pose instead.
    """
    lengths = np.atleast_2d(np.asarray(lengths, dtype=float))
    T = lengths.shape[0]
    guess = np.asarray(first_guess, dtype=float).reshape(6)
    parts = []
    for i in range(T):
        r = solve_fk(lengths[i : i + 1], skull, mandible, guess, **kw)
        parts.append(r)
        if r.status[0] == "converged":
            guess = r.pose[0]
    return FKResult(
        np.concatenate([p.pose for p in parts]),
        np.concatenate([p.iterations for p in parts]),
        np.concatenate([p.residual for p in parts]),
        np.concatenate([p.status for p in parts]),
        np.concatenate([p.fallback for p in parts]),
        np.concatenate([p.cond for p in parts]),
        parts[0].settings if parts else {},
    )
