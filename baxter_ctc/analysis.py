"""From a recorded run (joint angles, velocities and commands over time) to the thesis' indexes.

Batch runs and ROS bags both end here: given the samples, the configuration and the method, it
recomputes p_e, w_b, w_r, the constraint velocity A(theta) theta_dot and the drift from the
measured joint angles, so the two paths report comparable numbers by construction.

Time series file (``timeseries.csv``): one row per control period, a header row of column names:
``t`` (s since the start), ``q_1..q_7`` (rad), ``qd_1..qd_7`` (rad/s, measured), ``u_1..u_7``
(rad/s, commanded), ``pd_x pd_y pd_z`` and ``pe_x pe_y pe_z`` (m, F0), ``e_x e_y e_z`` (m,
p_d - p_e), ``vc_k`` (constraint velocity row k, measured, m/s or rad/s), ``vd_k`` (the v_d that
the measured velocity was commanded for: v_d's mean over the period before the sample, as the
controller asks for it), ``drift_k`` (integral of vc_k - vd_k, m or rad), ``w_b``, ``w_r``, ``solve_time`` (s),
``fallback`` (0/1), ``iterations`` and ``degraded`` (0/1, an elastic step).
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import metrics as M
from .config import ExperimentConfig
from .constraints import drift_increments
from .task import TrackingTask
from .trajectories import make_trajectory


@dataclass
class RunSeries:
    """The samples of one run, one row per control period."""

    t: np.ndarray  # (N,)
    q: np.ndarray  # (N, n)
    qd: np.ndarray  # (N, n)
    u: np.ndarray  # (N, n)
    solve_time: np.ndarray  # (N,)
    fallback: np.ndarray  # (N,) bool
    iterations: np.ndarray  # (N,)
    degraded: np.ndarray | None = None  # (N,) bool: an elastic step stood in (methods.degradation)
    #: per sample, (p_e, A, w_b, w_r) as the controller evaluated them at exactly q[k], or None:
    #: derived_series takes these instead of evaluating the task again (the batch runner's record;
    #: a TaskState's p_e, A, w_b and w_r are the same numbers whatever its gradients flag)
    known: list[tuple[np.ndarray, np.ndarray, float, float] | None] | None = None


def derived_series(task: TrackingTask, cfg: ExperimentConfig, s: RunSeries) -> dict[str, np.ndarray]:
    """p_d, p_e, e, constraint velocity, drift, w_b, w_r recomputed from the measured angles."""
    N = s.t.size
    m = task.m
    n = s.q.shape[1]
    p_e = np.empty((N, 3))
    w_b = np.empty(N)
    w_r = np.empty(N)
    A = np.empty((N, m, n))
    kin = task.kinematics
    p0 = kin.end_effector_position(s.q[0])
    traj = make_trajectory(cfg.trajectory, p0)
    p_d = traj.position(s.t)
    cons = task.constraints
    vd = cons.v_d_series(s.t)
    # theta_dot(t_k) results from the command held over [t_k-1, t_k], which was computed for
    # v_d's mean over that period (Simpson, as Controller.reference): compare with that, not
    # with v_d(t_k), which is T/2 ahead (for the rheonomic 0.01 sin t, most of the old figure).
    vd_cmd = vd.copy()
    if N > 1:
        vd_cmd[1:] = (vd[:-1] + 4.0 * cons.v_d_series(0.5 * (s.t[:-1] + s.t[1:])) + vd[1:]) / 6.0
    known = s.known if s.known is not None else [None] * N
    for k in range(N):
        got = known[k]
        if got is None:
            ts = task.evaluate(s.q[k], gradients=False)
            got = (ts.p_e, ts.A, ts.w_b, ts.w_r)
        p_e[k], A[k], w_b[k], w_r[k] = got
    vc = np.matmul(A, s.qd[:, :, None])[:, :, 0]
    drift = np.zeros((N, m))
    if N > 1 and m:
        # drift[k] = drift[k - 1] + increment k, summed in that order (add.accumulate is sequential)
        drift[1:] = drift_increments(A, s.q, vd, s.t)
        drift = np.add.accumulate(drift, axis=0)
    return {
        "p_d": p_d,
        "p_e": p_e,
        "e": p_d - p_e,
        "vc": vc,
        "vd": vd_cmd,
        "vd_instant": vd,
        "drift": drift,
        "w_b": w_b,
        "w_r": w_r,
    }


def compute_metrics(
    task: TrackingTask,
    cfg: ExperimentConfig,
    method: str,
    T: float,
    s: RunSeries,
    p0: Sequence[float] | None = None,
) -> tuple[dict, dict]:
    """metrics.json content and the derived series."""
    d = derived_series(task, cfg, s)
    lim = task.kinematics.limits
    track = M.tracking_indexes(s.t, d["e"])
    out: dict = {
        "experiment": cfg.experiment.name,
        "method": method,
        "T": T,
        "duration": float(s.t[-1] - s.t[0]),
        "samples": int(s.t.size),
        "p0": [float(x) for x in (p0 if p0 is not None else d["p_e"][0])],
    }
    for axis in M.AXES:
        out[axis] = {k: float(v) for k, v in track[axis].items()}
    out["rms_error"] = float(track["rms_error"])
    out["max_error"] = float(track["max_error"])
    out["W_b"] = M.integrated_manipulability(s.t, d["w_b"], "w_b")
    out["W_r"] = M.integrated_manipulability(s.t, d["w_r"], "w_r")
    if task.m:
        c = M.constraint_indexes(s.t, d["vc"] - d["vd"], d["drift"])
        out["constraint"] = {k: float(v) for k, v in c.items()}
        inst = M.constraint_indexes(s.t, d["vc"] - d["vd_instant"], d["drift"])
        out["constraint"]["instantaneous_rms_velocity_error"] = inst["rms_velocity_error"]
        out["constraint"]["instantaneous_max_velocity_error"] = inst["max_velocity_error"]
    else:
        out["constraint"] = None
    st = M.solve_time_stats(s.solve_time)
    out["solve_time"] = {k: float(v) for k, v in st.items()}
    out["fallbacks"] = int(np.count_nonzero(s.fallback))
    out["fallback_fraction"] = float(np.count_nonzero(s.fallback) / max(1, s.t.size))
    dg = s.degraded if s.degraded is not None else np.zeros(s.t.size, dtype=bool)
    out["degraded_steps"] = int(np.count_nonzero(dg))
    out["degraded_time"] = float(np.count_nonzero(dg) * (np.median(np.diff(s.t)) if s.t.size > 1 else 0.0))
    out["degraded_fraction"] = float(np.count_nonzero(dg) / max(1, s.t.size))
    margins = np.minimum(s.q - lim.lower, lim.upper - s.q)
    out["joint_limit_violations"] = int(np.count_nonzero(np.any(margins < 0.0, axis=1)))
    out["min_joint_margin"] = float(margins.min())
    out["max_speed_ratio"] = float(np.max(np.abs(s.u) / lim.velocity)) if s.u.size else 0.0
    finite = all(np.all(np.isfinite(a)) for a in (s.q, s.qd, s.u))
    out["nan_free"] = bool(finite)
    return out, d


def write_timeseries(path: Path, s: RunSeries, d: dict[str, np.ndarray]) -> None:
    n = s.q.shape[1]
    m = d["vc"].shape[1]
    cols = (
        ["t"]
        + [f"q_{i + 1}" for i in range(n)]
        + [f"qd_{i + 1}" for i in range(n)]
        + [f"u_{i + 1}" for i in range(n)]
        + ["pd_x", "pd_y", "pd_z", "pe_x", "pe_y", "pe_z", "e_x", "e_y", "e_z"]
        + [f"vc_{k}" for k in range(m)]
        + [f"vd_{k}" for k in range(m)]
        + [f"drift_{k}" for k in range(m)]
        + ["w_b", "w_r", "solve_time", "fallback", "iterations", "degraded"]
    )
    data = np.column_stack(
        [
            s.t,
            s.q,
            s.qd,
            s.u,
            d["p_d"],
            d["p_e"],
            d["e"],
            d["vc"],
            d["vd"],
            d["drift"],
            d["w_b"],
            d["w_r"],
            s.solve_time,
            s.fallback.astype(float),
            s.iterations,
            (s.degraded if s.degraded is not None else np.zeros(s.t.size)).astype(float),
        ]
    )
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for row in data:
            w.writerow([f"{x:.10g}" for x in row])


def read_timeseries(path: Path) -> dict[str, np.ndarray]:
    """Columns of a ``timeseries.csv`` by name."""
    with open(path) as fh:
        header = next(csv.reader(fh))
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {name: data[:, i] for i, name in enumerate(header)}
