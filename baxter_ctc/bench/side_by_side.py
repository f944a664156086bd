"""Item 3: our methods and the peers side by side, advanced step by step in one lock-step harness."""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from ..config import ExperimentConfig
from .settings import FAST_T, BenchSettings, Progress, _cfg, _run_summary, _version, timing_stats

# --------------------------------------------------------------------------------------------
# 3. the peer: Pink, side by side in one lock-step harness


class Stepper(Protocol):
    """A controller under test: joint angles in, joint velocity command out."""

    name: str
    T: float

    def start(self, q0: np.ndarray, duration: float) -> np.ndarray:
        """Reset for a run of ``duration`` s; return p_e(0), where the trajectory is anchored."""

    def step(self, q: np.ndarray, t: float) -> tuple[np.ndarray, float, bool]:
        """(u for [t, t + T), solve time in s, whether a fallback was used)."""


def tuned_overrides(method: str, T: float) -> list[str]:
    """Our methods with gains for the peer's period (names get a "*"): ``tuning.profile: rate``,
    what the shipped controller config and the launcher run at that rate (:mod:`baxter_ctc.tuning`:
    half the error closed each period, the secondary terms ramped in over 1 s, as neither peer
    starts a null-space motion at full speed from rest, and the sim's servos inverted by the
    feed-forward). The unstarred rows keep the thesis' per-period gains."""
    return ["tuning.profile=rate"]


class OursStepper:
    """Our Controller (any registered method) behind the :class:`Stepper` interface."""

    def __init__(self, cfg: ExperimentConfig, method: str, name: str | None = None):
        from ..controller import Controller

        self.ctrl = Controller(cfg, method)
        self.name = name or method
        self.T = self.ctrl.T

    def start(self, q0: np.ndarray, duration: float) -> np.ndarray:
        self.ctrl.duration = duration  # as run_experiment does
        self.ctrl.start(q0)
        assert self.ctrl.p0 is not None
        return self.ctrl.p0

    def step(self, q: np.ndarray, t: float) -> tuple[np.ndarray, float, bool]:
        out = self.ctrl.step(q, t)
        return out.u, out.info.solve_time, out.info.fallback


@dataclass
class LockstepRun:
    """One stepper driving its own MuJoCo sim, advanced one control period at a time.

    The cycle is ``run_experiment``'s: read theta, compute u, hold it for T / dt physics steps;
    the last sample (t = duration) commands zero and is left out of the timing statistics.
    """

    cfg: ExperimentConfig
    stepper: Stepper
    duration: float
    k: int = 0
    error: str | None = None
    t: np.ndarray = field(init=False)
    q: np.ndarray = field(init=False)
    qd: np.ndarray = field(init=False)
    u: np.ndarray = field(init=False)
    solve: np.ndarray = field(init=False)
    step_time: np.ndarray = field(init=False)
    fallback: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        from ..controller import periods
        from ..experiment import sim_settings
        from ..sim import BaxterSim

        self.sim = BaxterSim(sim_settings(self.cfg), self.cfg.initial_joint_angles)
        self.sim.reset(self.cfg.initial_joint_angles)
        T = self.stepper.T
        dt = self.sim.model.opt.timestep
        self.substeps = int(round(T / dt))
        if self.substeps < 1 or abs(self.substeps * dt - T) > 1e-9 * max(1.0, T):
            raise ValueError(f"T = {T} s is not a whole number of physics steps of {dt} s")
        self.N = periods(self.duration, T) + 1
        n = self.sim.n
        self.t = np.empty(self.N)
        self.q = np.empty((self.N, n))
        self.qd = np.empty((self.N, n))
        self.u = np.zeros((self.N, n))
        self.solve = np.zeros(self.N)
        self.step_time = np.zeros(self.N)
        self.fallback = np.zeros(self.N, dtype=bool)
        self.p0 = self.stepper.start(self.sim.q, self.duration)
        self.wall = 0.0

    @property
    def done(self) -> bool:
        return self.k >= self.N or self.error is not None

    def advance(self) -> None:
        """One control period (or the final sample)."""
        k = self.k
        w0 = time.perf_counter()
        t = k * self.stepper.T
        qk = self.sim.q
        self.t[k], self.q[k], self.qd[k] = t, qk, self.sim.qd
        if k < self.N - 1:
            t0 = time.perf_counter()
            u, solve, fb = self.stepper.step(qk, t)
            self.step_time[k] = time.perf_counter() - t0
            self.u[k], self.solve[k], self.fallback[k] = u, solve, fb
            self.sim.set_command(u)
            self.sim.step(self.substeps)
        self.k += 1
        self.wall += time.perf_counter() - w0

    def result(self) -> dict[str, Any]:
        """Metrics computed from the samples exactly as for our runs."""
        if self.error is not None:
            return {
                "name": self.stepper.name,
                "T": self.stepper.T,
                "duration": self.duration,
                "error": self.error,
            }
        from ..analysis import RunSeries, compute_metrics
        from ..controller import build_task

        s = RunSeries(self.t, self.q, self.qd, self.u, self.solve, self.fallback, np.zeros(self.N))
        metrics, _ = compute_metrics(
            build_task(self.cfg), self.cfg, self.stepper.name, self.stepper.T, s, p0=self.p0
        )
        body = slice(0, max(1, self.N - 1))
        metrics["solve_time"] = timing_stats(self.solve[body])
        metrics["wall_time"] = self.wall
        metrics["real_time_factor"] = self.duration / self.wall if self.wall > 0 else math.inf
        out = {"name": self.stepper.name, **_run_summary(metrics, self.stepper.T, self.duration)}
        out["step_time"] = timing_stats(self.step_time[body])
        out["real_time_factor_loop"] = out.pop("real_time_factor")
        out["wall_time_loop"] = out.pop("wall_time")
        return out


def run_interleaved(runs: Sequence[LockstepRun]) -> None:
    """Advance all runs one period each, in turn, until all are done (a run that raises stops)."""
    while not all(r.done for r in runs):
        for r in runs:
            if not r.done:
                try:
                    r.advance()
                except Exception as exc:
                    r.error = f"{type(exc).__name__} at step {r.k}: {exc}"


RATIO_KEYS = (
    ("step_time", "median"),
    ("step_time", "p99"),
    ("step_time", "max"),
    ("solve_time", "median"),
    ("solve_time", "p99"),
    ("solve_time", "max"),
    ("rms_error", None),
    ("max_error", None),
    ("constraint_rms_velocity_error", None),
    ("W_r", None),
)


def _ratio(a: float | None, b: float | None) -> float | None:
    if a is None or b is None or not math.isfinite(a) or not math.isfinite(b) or b == 0:
        return None
    return a / b


def _get(run: dict, key: str, sub: str | None) -> float | None:
    v = run.get(key)
    return v.get(sub) if sub is not None and isinstance(v, dict) else v


def _peer_setup(kind: str, peers: list[Any]) -> dict[str, Any]:
    """How a peer was set up (tasks, constraints, limits, backends), for the JSON and the README."""
    first = next(p for p in peers if p.name.startswith(kind))
    return {
        **{k: v for k, v in first.settings.items() if k != "solver"},
        "version": _version("pin-pink" if kind == "pink" else kind),
        "solvers": {p.solver: p.solver_kwargs for p in peers if p.name.startswith(kind)},
        "tasks": [repr(t) for t in first.tasks],
        "constraints": [repr(c) for c in first.constraints],
        "limits": [
            type(lim).__name__ + ("(gain=1.0)" if "Configuration" in type(lim).__name__ else "")
            for lim in first.limits
        ],
        "doc": " ".join((type(first).__doc__ or "").split()),
    }


def bench_peer(s: BenchSettings, T: float = FAST_T, progress: Progress | None = None) -> dict[str, Any]:
    """Item 3: the peers (Pink and mink, one run per QP backend) and our methods at period T,
    interleaved in one process."""
    from .peers import PEERS, peer_available

    kinds = [k for k in s.peers if peer_available(k)[0]]
    missing = {k: peer_available(k)[1] for k in s.peers if k not in kinds}
    if not kinds:
        return {"available": False, "reason": "; ".join(missing.values()) or "no peer selected"}
    if not s.peer_solvers:
        return {"available": False, "reason": "no QP backend selected for the peers"}
    if progress:
        progress(
            f"peers: {', '.join(kinds)} ({', '.join(s.peer_solvers)}) and {', '.join(s.methods)} at "
            f"T = {T * 1e3:g} ms for {s.peer_duration:g} s, interleaved"
        )
    peers = [PEERS[k](_cfg(), T, solver=solver) for k in kinds for solver in s.peer_solvers]
    runs = [LockstepRun(_cfg(), p, s.peer_duration) for p in peers]
    thesis = ["tuning.profile=thesis"]  # the unstarred rows: the thesis' per-period gains
    runs += [LockstepRun(_cfg(m, T), OursStepper(_cfg(m, T, thesis), m), s.peer_duration) for m in s.methods]
    if s.peer_tuned:
        runs += [
            LockstepRun(
                _cfg(m, T), OursStepper(_cfg(m, T, tuned_overrides(m, T)), m, f"{m}*"), s.peer_duration
            )
            for m in s.methods
        ]
    p0_gap = max(float(np.max(np.abs(r.p0 - runs[0].p0))) for r in runs)
    run_interleaved(runs)
    results = [r.result() for r in runs]
    peer_runs = [r for r in results[: len(peers)] if "error" not in r]
    ours = [r for r in results[len(peers) :] if "error" not in r]
    ratios = {
        pr["name"]: {
            res["name"]: {
                (k if sub is None else f"{k}_{sub}"): _ratio(_get(res, k, sub), _get(pr, k, sub))
                for k, sub in RATIO_KEYS
            }
            for res in ours
        }
        for pr in peer_runs
    }
    setup: dict[str, Any] = {kind: _peer_setup(kind, peers) for kind in kinds}
    setup["p0_difference_m"] = p0_gap
    return {
        "available": True,
        "T": T,
        "duration": s.peer_duration,
        "peers": kinds,
        "unavailable": missing,
        "setup": setup,
        "runs": results,
        "ratios_ours_over_peer": ratios,
        "tuned": {m: tuned_overrides(m, T) for m in s.methods} if s.peer_tuned else {},
        "timing_note": (
            "step_time: joint angles in to command out (ours: Controller.step incl. "
            "task evaluation; peers: Configuration.update + solve_ik). solve_time: ours "
            "the method's solve(); peers solve_ik (their task Jacobians, QP build, solve)."
        ),
    }
