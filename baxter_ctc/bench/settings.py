"""The bench's settings and sample statistics, and the machine it ran on."""

from __future__ import annotations

import os
import platform
import sys
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..config import ExperimentConfig, load_experiment

SCHEMA = "baxter_ctc.bench/1"
EXPERIMENT = "scleronomic"
FAST_T = 0.002
KHZ_T = 0.001
PACKAGES = ("numpy", "scipy", "pin", "pin-pink", "mink", "mujoco", "osqp", "qpsolvers", "daqp")
BLAS_ENV = (
    "OPENBLAS_NUM_THREADS",
    "OMP_NUM_THREADS",
    "MKL_NUM_THREADS",
    "OPENBLAS_CORETYPE",
    "OPENBLAS_VERBOSE",
)

Progress = Callable[[str], None]
UNITS = (
    "times s; T s; errors and drift m; constraint velocity error m/s; W_b, W_r integrated "
    "manipulability (index x s); real_time_factor simulated s per wall s"
)


# --------------------------------------------------------------------------------------------
# settings and statistics


@dataclass(frozen=True)
class BenchSettings:
    """Sample counts and run lengths of one bench."""

    quick: bool = False
    methods: tuple[str, ...] = field(default_factory=lambda: _method_names())
    kinematics_samples: int = 20000
    fast_duration: float = 10.0  # s of each 500 Hz run (item 2)
    thesis_duration: float = 40.0  # s of each thesis-T run (item 2)
    batch_duration: float = 40.0  # s of KC's batch real-time-factor runs
    batch_fast: bool = True  # also KC's 40 s at 2 ms (20000 steps)
    # Runs of each batch figure, reported by their median: one 40 s run at the thesis' T takes
    # 0.2 s, and single runs here ranged 108-203x within minutes (the vCPU's speed, not ours).
    batch_repeats: int = 5
    peer: bool = True
    peer_duration: float = 10.0  # s of the side-by-side at 2 ms (item 3)
    peers: tuple[str, ...] = ("pink", "mink")
    peer_solvers: tuple[str, ...] = ("daqp", "osqp")
    peer_tuned: bool = True  # also our methods with gains for the peer's T (tuned_overrides)
    ros: bool = True

    @classmethod
    def for_mode(cls, quick: bool, **changes: Any) -> BenchSettings:
        """Full (default) or ``--quick`` settings, with explicit changes on top."""
        base = (
            cls(
                quick=True,
                kinematics_samples=2000,
                fast_duration=2.0,
                thesis_duration=6.0,
                batch_duration=40.0,
                batch_fast=False,
                batch_repeats=3,
                peer_duration=2.0,
            )
            if quick
            else cls()
        )
        return _replace(base, **{k: v for k, v in changes.items() if v is not None})


def _method_names() -> tuple[str, ...]:
    from ..methods import method_names

    return method_names()


def _method(name: str):
    from ..methods import registry

    return registry()[name]


def _replace(s: BenchSettings, **changes: Any) -> BenchSettings:
    d = asdict(s)
    d.update(changes)
    d["methods"] = tuple(d["methods"])
    d["peer_solvers"] = tuple(d["peer_solvers"])
    d["peers"] = tuple(d["peers"])
    return BenchSettings(**d)


def timing_stats(samples: Sequence[float] | np.ndarray) -> dict[str, float]:
    """median, p99, max, mean (s) and count of timing samples."""
    from ..metrics import solve_time_stats

    st = solve_time_stats(np.asarray(samples, dtype=float))
    return {
        "median": st["median"],
        "p99": st["p99"],
        "max": st["max"],
        "mean": st["mean"],
        "count": int(st["count"]),
    }


def _cfg(method: str | None = None, T: float | None = None, extra: Sequence[str] = ()) -> ExperimentConfig:
    # The peers (Pink, mink) have no command-rate limiter; at 2 ms ours would ramp the start-up
    # velocity step over a few periods. Off here, so the bench compares like with like.
    overrides = ["robot.max_acceleration=null", *extra]
    if method is not None and T is not None:
        overrides.append(f"methods.{method}.T={T}")
    return load_experiment(EXPERIMENT, overrides)


# --------------------------------------------------------------------------------------------
# machine


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _version(dist: str) -> str | None:
    from importlib import metadata

    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def _blas() -> dict[str, Any]:
    out: dict[str, Any] = {"env": {k: os.environ.get(k) for k in BLAS_ENV}}
    try:
        deps = np.show_config(mode="dicts")["Build Dependencies"]
        out["numpy_blas"] = {k: deps.get(k, {}).get("name") for k in ("blas", "lapack")}
        out["numpy_blas_config"] = deps.get("blas", {}).get("openblas configuration")
    except Exception as exc:  # numpy < 1.26 has no mode="dicts"
        out["numpy_blas"] = f"unknown ({exc})"
    threads = os.environ.get("OPENBLAS_NUM_THREADS")
    out["note"] = (
        "OPENBLAS_NUM_THREADS is unset: OpenBLAS may start one thread per core. The "
        "matrices here are 7x7 and smaller, below OpenBLAS's threading thresholds, so "
        "it should not matter; set OPENBLAS_NUM_THREADS=1 to rule it out."
        if threads is None
        else f"OPENBLAS_NUM_THREADS={threads}"
    )
    return out


def machine_info() -> dict[str, Any]:
    """CPU, cores, load, Python and package versions, BLAS."""
    from .. import __version__

    try:
        affinity = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        affinity = None
    try:
        load = list(os.getloadavg())
    except OSError:
        load = None
    return {
        "cpu_model": _cpu_model(),
        "cores": os.cpu_count(),
        "cores_usable": affinity,
        "load_average_start": load,
        "platform": platform.platform(),
        "python": sys.version.split()[0],
        "versions": {"baxter_ctc": __version__, **{p: _version(p) for p in PACKAGES}},
        "blas": _blas(),
    }


def _run_summary(metrics: dict, T: float, duration: float) -> dict[str, Any]:
    c = metrics.get("constraint") or {}
    return {
        "T": T,
        "duration": duration,
        "steps": int(metrics["solve_time"]["count"]),
        "solve_time": {k: metrics["solve_time"][k] for k in ("median", "p99", "max", "mean")}
        | {"count": int(metrics["solve_time"]["count"])},
        "rms_error": metrics["rms_error"],
        "max_error": metrics["max_error"],
        "constraint_rms_velocity_error": c.get("rms_velocity_error"),
        "constraint_max_drift": c.get("max_drift"),
        "W_b": metrics["W_b"],
        "W_r": metrics["W_r"],
        "fallbacks": metrics["fallbacks"],
        "real_time_factor": metrics["real_time_factor"],
        "wall_time": metrics["wall_time"],
    }
