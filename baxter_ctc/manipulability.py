"""Manipulability indexes w, w_b, w_r (thesis (2.49), (2.68), (2.69)) and their exact gradients.

w(J) = sqrt(det(J J^T)). For a rotation of the rows (body vs world axes) det(J J^T) is unchanged,
so w_b may be computed from the world-aligned Jacobian of F_b's origin.

w_r uses the well-posed constrained Jacobian. The thesis' J_r = [J_e1 J_b^+ N(D Phi_cb), J_e2]
(2.48) needs J_b square and invertible; instead we take N_A, an orthonormal basis of ker A (A the
stacked constraint Jacobian over all n joints), and J_r = S J_e N_A (6 x (n - m) for one
constraint on joints 1..b, as in the thesis). Because N_A N_A^T = Q = I - A^+ A,

    J_r J_r^T = S J_e Q J_e^T S^T,

which does not depend on the basis chosen and is smooth wherever A has full row rank. Gradients
follow from d log det M = tr(M^-1 dM) and the derivative of the projector,
dQ = -(X + X^T) with X = A^+ dA Q.
"""

from __future__ import annotations

import math
import os

import numpy as np

from .kernels import constrained_manipulability_gradient_3, manipulability_gradient_3

#: Below this w the gradient of sqrt(det) is unbounded; we report 0 instead of inf.
SINGULAR_W = 1e-12


def manipulability(J: np.ndarray) -> float:
    """w(J) = sqrt(det(J J^T)); 0 when J has more rows than columns."""
    r, c = J.shape
    if r > c:
        return 0.0
    if r == 3:  # the compiled loop, with no derivatives to contract
        return manipulability_gradient_3(J, np.empty((0, 3, c)), SINGULAR_W)[0]
    d, _ = det_and_solve(J @ J.T)
    return math.sqrt(d) if d > 0.0 else 0.0


def manipulability_and_gradient(J: np.ndarray, dJ: np.ndarray) -> tuple[float, np.ndarray]:
    """w(J) and dw/dtheta given dJ/dtheta_i stacked as (n, rows, cols).

    dw/dtheta_i = w tr(J^T M^-1 dJ_i), M = J J^T.
    """
    n = dJ.shape[0]
    r, c = J.shape
    if r > c:
        return 0.0, np.zeros(n)
    if r == 3:  # position-only tracking: the compiled loop (baxter_ctc.kernels)
        return manipulability_gradient_3(J, dJ, SINGULAR_W)
    d, G = det_and_solve(J @ J.T, J)  # G = M^-1 J
    w = math.sqrt(d) if d > 0.0 else 0.0
    if w < SINGULAR_W:
        return w, np.zeros(n)
    return w, w * (dJ.reshape(n, -1) @ G.ravel())


def projector(A: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Q = I - A^+ A and A^+ = A^T (A A^T)^-1 (A full row rank, as the constraint checks ensure
    away from singular configurations; the SVD-based pinv is the fallback there)."""
    m = A.shape[0]
    if m == 0:
        return np.eye(n), np.zeros((n, 0))
    G = A @ A.T
    Ap = None
    if m == 1:  # one constraint row, the thesis' case: no factorisation needed
        if G[0, 0] > 0.0:
            Ap = A.T / G[0, 0]
    else:
        try:
            d = np.linalg.cholesky(G).diagonal()  # fails when A loses row rank
            if d.min() ** 2 >= 1e-12 * G.diagonal().max():
                Ap = np.linalg.solve(G, A).T
        except np.linalg.LinAlgError:
            pass
    if Ap is None:
        Ap = np.linalg.pinv(A)
    return identity(n) - Ap @ A, Ap


_EYES: dict[int, np.ndarray] = {}


def identity(n: int) -> np.ndarray:
    """I_n, built once per n (read-only: callers add or subtract it, never write to it); the
    projector and SQP's loop use it every step."""
    e = _EYES.get(n)
    if e is None:
        e = _EYES[n] = np.eye(n)
        e.flags.writeable = False
    return e


def det_and_solve(M: np.ndarray, B: np.ndarray | None = None) -> tuple[float, np.ndarray | None]:
    """(det M, M^-1 B) for a small symmetric positive semidefinite M; None for M^-1 B when det <= 0
    or B is None.

    For 3 x 3 (position-only tracking) the inverse comes from the cofactors, the cross products
    of M's rows r1 x r2, r2 x r0, r0 x r1, taken in Python floats from one ``tolist``: nine
    scalars cost less than the numpy calls (the same products and differences as a numpy cross,
    so the same numbers), where det and solve would be two LAPACK round trips.
    """
    if M.shape == (3, 3):
        (a, b, c), (d, e, f), (g, h, i) = M.tolist()
        rows = [e * i - f * h, f * g - d * i, d * h - e * g]  # r1 x r2
        rows += [h * c - i * b, i * a - g * c, g * b - h * a]  # r2 x r0
        rows += [b * f - c * e, c * d - a * f, a * e - b * d]  # r0 x r1
        C = np.array(rows).reshape(3, 3)
        det = float(M[0] @ C[0])  # numpy's dot, as the cross-product form had it (its rounding)
        return det, (C.T @ B) / det if det > 0.0 and B is not None else None
    d = float(np.linalg.det(M))
    return d, np.linalg.solve(M, B) if d > 0.0 and B is not None else None


def constrained_manipulability(Je: np.ndarray, A: np.ndarray) -> float:
    """w_r = sqrt(det(Je Q Je^T)) with Je the selected rows of the end-effector Jacobian."""
    n = Je.shape[1]
    if Je.shape[0] == 3 and A.shape[0] <= 1:  # the compiled loop, unless A's row is zero
        done, w, _ = constrained_manipulability_gradient_3(
            Je, np.empty((0, 3, n)), A, np.empty((0, A.shape[0], n)), SINGULAR_W
        )
        if done:
            return w
    Q, _ = projector(A, Je.shape[1])
    if Je.shape[0] > Je.shape[1] - A.shape[0]:
        return 0.0
    d, _ = det_and_solve(Je @ Q @ Je.T)
    return math.sqrt(d) if d > 0.0 else 0.0


def constrained_manipulability_and_gradient(
    Je: np.ndarray, dJe: np.ndarray, A: np.ndarray, dA: np.ndarray
) -> tuple[float, np.ndarray]:
    """w_r and dw_r/dtheta.

    dw_r/dtheta_i = w_r [ <M^-1 Je Q, dJe_i> - <(A^+)^T B Q, dA_i> ], B = Je^T M^-1 Je,
    from tr(M^-1 dM) with dM = dJe Q Je^T + Je Q dJe^T + Je dQ Je^T.
    """
    n = Je.shape[1]
    if Je.shape[0] == 3 and A.shape[0] <= 1:  # the compiled loop, unless A's row is zero
        done, w, g = constrained_manipulability_gradient_3(Je, dJe, A, dA, SINGULAR_W)
        if done:
            return w, g
    Q, Ap = projector(A, n)
    if Je.shape[0] > n - A.shape[0]:
        return 0.0, np.zeros(dJe.shape[0])
    d, MinvJ = det_and_solve(Je @ Q @ Je.T, Je)  # M^-1 Je
    w = math.sqrt(d) if d > 0.0 else 0.0
    if w < SINGULAR_W:
        return w, np.zeros(dJe.shape[0])
    nq = dJe.shape[0]
    g = dJe.reshape(nq, -1) @ (MinvJ @ Q).ravel()
    if A.shape[0]:
        B = Je.T @ MinvJ
        g = g - dA.reshape(nq, -1) @ (Ap.T @ B @ Q).ravel()
    return w, w * g


def constrained_jacobian(Je: np.ndarray, A: np.ndarray) -> np.ndarray:
    """J_r = Je N_A: maps the free velocities u_f to the end-effector (well-posed (2.48))."""
    from .constraints import null_space_basis

    return Je @ null_space_basis(A, Je.shape[1])


# -- scale-free objectives ----------------------------------------------------------------------
# The raw indexes carry units (m^3 for a position Jacobian of three rows) and their size depends on
# the link, the point, the configuration and the robot: w_b of Baxter's F_4 peaks at 1.64e-4, of
# F_5 it is about 1e-2. A gain on grad w therefore means nothing by itself. The methods use a
# normalised index F(w) (setting ``normalisation``):
#
# - ``peak`` (default): F = w / w_max, w_max the largest value of the index over the joint ranges
#   (found once per task by a multi-start search, cached). F is the fraction of the best the arm
#   can reach, in [0, 1] for any link, point, configuration or robot, so a weight means the same
#   everywhere, and alpha in (1 - alpha) F_b + alpha F_r trades fractions of the attainable. Its
#   gradient stays finite at singular configurations, so one index cannot drown the other
#   there. The same w_max gives the W_b ceiling of a run (duration x max w_b).
# - ``log``: F = log w, invariant to any constant factor on w too and needing no reference, but
#   unbounded at a singularity: on the rheonomic experiment, whose start is singular for w_b,
#   log w_b's gradient decides alone which way the arm leaves, and no alpha then raised both W_b
#   and W_r above the minimum-norm run (measured: alpha 0.33 gives W_b 1.87e-3 but W_r 1.19
#   against 1.54; alpha 0.99 W_r 1.55 but W_b 2.7e-4 against 2.8e-4).
# - ``raw``: F = w, the thesis' form (gains on grad w itself).
#
# w(theta_0) was not chosen as the reference because it is 0 at a singular start.

#: The choices of every method's ``normalisation`` setting.
NORMALISATIONS: tuple[str, ...] = ("peak", "log", "raw")


def normalised(w: float, grad: np.ndarray, form: str, peak: float = 1.0) -> tuple[float, np.ndarray]:
    """(F, grad F) of the index w for ``form`` (module notes); ``peak`` is w_max for ``peak``.
    At a singular w (below SINGULAR_W) log w is taken at SINGULAR_W and its gradient as zero."""
    if form == "raw":
        return w, grad
    if form == "peak":
        return w / peak, grad / peak
    if w < SINGULAR_W:
        return float(np.log(SINGULAR_W)), np.zeros_like(grad)
    return float(np.log(w)), grad / w


def normalised_hessian(w: float, grad: np.ndarray, H: np.ndarray, form: str, peak: float = 1.0) -> np.ndarray:
    """Hessian of F from w's: H / w_max, or d2 log w = H / w - g g^T / w^2."""
    if form == "raw":
        return H
    if form == "peak":
        return H / peak
    if w < SINGULAR_W:
        return np.zeros_like(H)
    return H / w - np.outer(grad, grad) / w**2


def _task_key(task) -> str:
    """A text that identifies what the indexes of ``task`` depend on (robot, links, constraints)."""
    import hashlib

    kin = task.kinematics
    lo, hi = np.asarray(kin.limits.lower, float), np.asarray(kin.limits.upper, float)
    # the geometry by its fingerprint: joint origins and axes at two fixed configurations
    shape = [
        np.round(np.concatenate([np.ravel(getattr(st, a)) for a in ("o", "z") if hasattr(st, a)]), 9).tolist()
        for st in (kin.state(0.5 * (lo + hi)), kin.state(lo + 0.3 * (hi - lo)))
    ]
    shape.append(np.round(kin.end_effector_position(lo + 0.3 * (hi - lo)), 9).tolist())
    parts = [
        repr(shape),
        repr(kin.joint_names),
        repr(getattr(kin.end_effector, "link", "")),
        str(task.b),
        task.selection,
        repr(np.round(np.asarray(kin.limits.lower), 9).tolist()),
        repr(np.round(np.asarray(kin.limits.upper), 9).tolist()),
    ]
    # the constraints by what w_r sees of them, whatever their type: A at the same two configurations
    for q in (0.5 * (lo + hi), lo + 0.3 * (hi - lo)):
        parts.append(repr(np.round(task.evaluate(q, gradients=False).A, 9).tolist()))
    return hashlib.sha256("|".join(parts).encode()).hexdigest()[:24]


def cache_dir():
    """Where computed references and baselines are cached ($BAXTER_CTC_CACHE, else ~/.cache/baxter_ctc)."""
    import os
    from pathlib import Path

    return Path(os.environ.get("BAXTER_CTC_CACHE") or Path.home() / ".cache" / "baxter_ctc")


_PEAKS: dict[str, tuple[float, float]] = {}


def index_peaks(task, starts: int = 4, seed: int = 0) -> tuple[float, float]:
    """(max w_b, max w_r) over the joint ranges: the references of ``normalisation: peak``.

    Multi-start L-BFGS-B on the exact gradients from the middle of the ranges and ``starts``
    seeded random configurations: a local search, so a lower bound of the true maxima (for
    Baxter's F_4 it finds the known 1.6425e-4). Cached in memory and on disk (:func:`cache_dir`),
    as the search takes about a second."""
    import json

    known = getattr(task, "_index_peaks", None)
    if known is not None:
        return known
    key = _task_key(task)
    if key in _PEAKS:
        task._index_peaks = _PEAKS[key]
        return _PEAKS[key]
    path = cache_dir() / "peaks.json"
    try:
        stored = json.loads(path.read_text())
    except (OSError, ValueError):
        stored = {}
    if key in stored:
        _PEAKS[key] = task._index_peaks = tuple(stored[key])  # type: ignore[assignment]
        return _PEAKS[key]
    peaks = _search_peaks(task, starts, seed)
    _PEAKS[key] = task._index_peaks = peaks
    stored[key] = list(peaks)
    write_cache_json(path, stored)
    return peaks


def write_cache_json(path, data) -> None:
    """Write a cache file atomically (a temporary file renamed); a read-only home only costs
    the computation next time."""
    import json

    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(json.dumps(data, indent=1))
        tmp.replace(path)
    except OSError:
        pass


#: A peak below this is an index that vanishes everywhere (for instance w_b of F_3, whose origin
#: lies on joint 3's axis): its normalised form is then 0, with no gradient, at any configuration.
DEGENERATE_PEAK = 1e-8


def peaks_for(task, form: str) -> tuple[float, float]:
    """The (w_b, w_r) references of ``form``: the peaks for ``peak`` (inf for a degenerate
    index, which then drops out of the objective), else unused ones."""
    if form != "peak":
        return 1.0, 1.0
    pb, pr = index_peaks(task)
    return (pb if pb >= DEGENERATE_PEAK else np.inf), (pr if pr >= DEGENERATE_PEAK else np.inf)


def _search_peaks(task, starts: int, seed: int) -> tuple[float, float]:
    from scipy.optimize import minimize

    lim = task.kinematics.limits
    lo, hi = np.asarray(lim.lower, float), np.asarray(lim.upper, float)
    rng = np.random.default_rng(seed)
    x0s = [0.5 * (lo + hi)] + [lo + (hi - lo) * rng.random(lo.size) for _ in range(starts)]
    peaks = []
    for which in ("w_b", "w_r"):

        def fun(q):
            s = task.evaluate(q)
            return -getattr(s, which), -getattr(s, "grad_" + which)

        best = 0.0
        for x in x0s:
            res = minimize(
                fun, x, jac=True, method="L-BFGS-B", bounds=list(zip(lo, hi)), options={"maxiter": 200}
            )
            best = max(best, -float(res.fun))
        peaks.append(best)
    return peaks[0], peaks[1]


def check_loop_gain(key: str, gains, T: float, warn_above: float = 1.0, bound: float = 2.0) -> None:
    """Reject a proportional gain K with K T >= 2 (the sampled loop e_k+1 = (1 - K T) e_k diverges),
    warn above K T = 1 (it overshoots: each period flips the error's sign); the message names the
    key, the value and the bound."""
    import logging

    vals = list(gains) if isinstance(gains, (list, tuple)) else [gains]
    for i, k in enumerate(vals):
        name = f"{key}[{i}]" if isinstance(gains, (list, tuple)) else key
        if k * T >= bound:
            raise ValueError(
                f"{name}: {k:g} 1/s at T = {T:g} s gives K T = {k * T:.3g}, which is "
                f"unstable (needs K T < {bound:g}, i.e. K < {bound / T:.4g} 1/s)"
            )
        if k * T > warn_above:
            logging.getLogger("baxter_ctc.methods").warning(
                "%s: %g 1/s at T = %g s gives K T = %.3g > %g: the error overshoots each period",
                name,
                k,
                T,
                k * T,
                warn_above,
            )


def gain_at(gain, T: float, gain_period: float):
    """The gain applied at period T for a gain stated at T_0 = ``gain_period``: K T_0 / T, which
    keeps the per-period fraction K T_0 of the error closed each period (so the thesis' values
    apply unchanged at the thesis' T); ``gain_period`` 0 takes K in 1/s as given."""
    if gain_period <= 0.0:
        return gain
    f = gain_period / T
    return [k * f for k in gain] if isinstance(gain, (list, tuple)) else gain * f
