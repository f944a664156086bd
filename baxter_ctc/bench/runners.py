"""The bench's runners: kinematics primitives (item 1), our methods through run_experiment
(item 2), the ROS realtime rows (item 4), the whole bench and the step profiler."""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import asdict
from typing import Any

import numpy as np

from .settings import (
    EXPERIMENT,
    FAST_T,
    KHZ_T,
    SCHEMA,
    UNITS,
    BenchSettings,
    Progress,
    _cfg,
    _method,
    _run_summary,
    machine_info,
    timing_stats,
)
from .side_by_side import bench_peer
from .table import check_targets

# --------------------------------------------------------------------------------------------
# 1. kinematics primitives


def _time_calls(fn: Callable[[np.ndarray], Any], qs: np.ndarray, warmup: int = 20) -> dict[str, float]:
    """Time fn(q) once per row of qs (after ``warmup`` untimed calls)."""
    for q in qs[:warmup]:
        fn(q)
    clock = time.perf_counter
    out = np.empty(len(qs))
    for i, q in enumerate(qs):
        t0 = clock()
        fn(q)
        out[i] = clock() - t0
    return timing_stats(out)


def bench_kinematics(samples: int, seed: int = 0) -> dict[str, dict[str, float]]:
    """Per-call time of the kinematics primitives at ``samples`` random joint angles in range."""
    from ..controller import build_task

    task = build_task(_cfg())
    kin = task.kinematics
    ee = kin.end_effector
    rng = np.random.default_rng(seed)
    lim = kin.limits
    qs = rng.uniform(lim.lower, lim.upper, size=(max(1, samples), kin.n))

    def fk_jacobian(q: np.ndarray) -> np.ndarray:
        st = kin.state(q)
        p, _ = st.pose(ee)
        return st.point_jacobian(ee.link, p)

    out = {
        "fk": _time_calls(kin.state, qs),
        "fk_ee_jacobian": _time_calls(fk_jacobian, qs),
        "w_b_w_r": _time_calls(lambda q: task.evaluate(q, gradients=False), qs),
        "w_b_w_r_gradients": _time_calls(lambda q: task.evaluate(q, gradients=True), qs),
    }
    try:  # Pinocchio's own pass as Pink runs it, for scale
        import pinocchio as pin

        model = kin.model
        data = model.createData()

        def pin_jacobians(q: np.ndarray) -> None:
            pin.computeJointJacobians(model, data, q)
            pin.updateFramePlacements(model, data)

        out["pinocchio_joint_jacobians"] = _time_calls(pin_jacobians, qs)
    except ImportError:
        pass
    return out


# --------------------------------------------------------------------------------------------
# 2. our methods through run_experiment


def bench_method(method: str, T: float, duration: float) -> dict[str, Any]:
    """One ``run_experiment`` of ``method`` at period T on the scleronomic experiment."""
    from ..experiment import run_experiment

    res = run_experiment(_cfg(method, T), method, duration=duration)
    return {"method": method, **_run_summary(res.metrics, T, duration)}


def bench_methods(s: BenchSettings, progress: Progress | None = None) -> list[dict[str, Any]]:
    """Item 2: every method at 2 ms, at 1 ms and at the thesis' T."""
    out = []
    for method in s.methods:
        for label, T, dur in (
            ("500 Hz", FAST_T, s.fast_duration),
            ("1 kHz", KHZ_T, s.fast_duration),
            ("thesis", _method(method).reference_T(), s.thesis_duration),
        ):
            if progress:
                progress(f"{method} at T = {T * 1e3:g} ms for {dur:g} s")
            try:
                out.append({"label": label, **bench_method(method, T, dur)})
            except Exception as exc:  # one broken method must not lose the rest of the bench
                out.append(
                    {
                        "label": label,
                        "method": method,
                        "T": T,
                        "duration": dur,
                        "error": f"{type(exc).__name__}: {exc}",
                    }
                )
    return out


def bench_batch(s: BenchSettings, progress: Progress | None = None) -> list[dict[str, Any]]:
    """KC's batch real-time factor over the 40 s experiment (thesis T, and 2 ms when asked): the
    median of ``s.batch_repeats`` runs, each run's figure kept beside it."""
    periods = [_method("kc").reference_T()] + ([FAST_T] if s.batch_fast else [])
    out = []
    for T in periods:
        if progress:
            progress(f"batch kc at T = {T * 1e3:g} ms for {s.batch_duration:g} s, {s.batch_repeats} runs")
        try:
            runs = [bench_method("kc", T, s.batch_duration) for _ in range(max(1, s.batch_repeats))]
        except Exception as exc:
            out.append(
                {
                    "method": "kc",
                    "T": T,
                    "duration": s.batch_duration,
                    "error": f"{type(exc).__name__}: {exc}",
                }
            )
            continue
        factors = [float(r["real_time_factor"]) for r in runs]
        out.append(
            {
                "method": "kc",
                "T": T,
                "duration": s.batch_duration,
                "steps": runs[0]["steps"],
                "repeats": len(runs),
                "real_time_factor": float(np.median(factors)),
                "real_time_factors": factors,
                "wall_time": float(np.median([r["wall_time"] for r in runs])),
                "rms_error": runs[0]["rms_error"],
            }
        )
    return out


# --------------------------------------------------------------------------------------------
# 4. ROS controller rates


def bench_ros(quick: bool) -> dict[str, Any]:
    """Item 4: the controller node in realtime at 100 Hz, 500 Hz and 1 kHz for each realtime method
    (``baxter_ctc.launch.bench_realtime``): achieved rate, p99 of |period - T|, the share of
    missed periods and the joint-state-to-command latency."""
    from ..launch import bench_realtime

    try:
        out = bench_realtime(quick)
    except Exception as exc:  # a ROS failure must not lose the rest of the bench
        return {"available": False, "reason": f"failed: {type(exc).__name__}: {exc}"}
    return {"available": True, **(out or {})}


def run_bench(s: BenchSettings, progress: Progress | None = None) -> dict[str, Any]:
    """Run every part of the bench that ``s`` enables; the JSON-ready result."""
    t0 = time.perf_counter()
    result: dict[str, Any] = {
        "schema": SCHEMA,
        "experiment": EXPERIMENT,
        "settings": asdict(s),
        "units": UNITS,
        "machine": machine_info(),
    }
    if s.kinematics_samples > 0:
        if progress:
            progress(f"kinematics primitives, {s.kinematics_samples} calls each")
        result["kinematics"] = bench_kinematics(s.kinematics_samples)
    result["methods"] = bench_methods(s, progress) if s.methods else []
    result["batch"] = bench_batch(s, progress) if s.batch_duration > 0 else []
    result["peer"] = bench_peer(s, progress=progress) if s.peer else None
    result["ros"] = bench_ros(s.quick) if s.ros else None
    result["targets"] = check_targets(result)
    try:
        result["machine"]["load_average_end"] = list(os.getloadavg())
    except OSError:
        result["machine"]["load_average_end"] = None
    result["elapsed"] = time.perf_counter() - t0
    return result


def _pick_profiler(profiler: str) -> str:
    """ "auto": pyinstrument if installed, else cProfile."""
    if profiler != "auto":
        return profiler
    try:
        import pyinstrument  # noqa: F401
    except ImportError:
        return "cprofile"
    return "pyinstrument"


def _make_profiler(profiler: str) -> tuple[Any, Callable[[], Any], Callable[[], Any]]:
    """(profiler, enable, disable) for "pyinstrument" or "cprofile"."""
    if profiler == "pyinstrument":
        from pyinstrument import Profiler

        prof = Profiler(interval=5e-4)
        return prof, prof.start, prof.stop
    import cProfile

    prof = cProfile.Profile()
    return prof, prof.enable, prof.disable


def profile_steps(
    method: str,
    T: float = FAST_T,
    steps: int = 200,
    warmup: float = 0.5,
    top: int = 25,
    sort: str = "tottime",
    profiler: str = "auto",
) -> str:
    """Profile ``steps`` Controller.step calls of ``method`` at period T, after ``warmup`` s of
    the scleronomic run in the sim (so warm starts and u_prev are realistic); the sim is not
    profiled. ``profiler``: "pyinstrument" (sampling, wall time, call tree),
    "cprofile" (deterministic; its per-call overhead inflates small functions and it misattributes
    time spent in some C extensions, e.g. OSQP's update), or "auto" (pyinstrument if installed)."""
    from ..controller import Controller, periods
    from ..experiment import sim_settings
    from ..sim import BaxterSim

    profiler = _pick_profiler(profiler)
    cfg = _cfg(method, T)
    ctrl = Controller(cfg, method)
    sim = BaxterSim(sim_settings(cfg), cfg.initial_joint_angles)
    sub = int(round(T / sim.model.opt.timestep))
    ctrl.duration = warmup + (steps + 2) * T
    ctrl.start(sim.q)
    k0 = periods(warmup, T)
    for k in range(k0):
        sim.set_command(ctrl.step(sim.q, k * T).u)
        sim.step(sub)
    prof, enable, disable = _make_profiler(profiler)
    wall = []
    for j in range(steps):
        q = sim.q
        t0 = time.perf_counter()
        enable()
        out = ctrl.step(q, (k0 + j) * T)
        disable()
        wall.append(time.perf_counter() - t0)
        sim.set_command(out.u)
        sim.step(sub)
    head = (
        f"{method} at T = {T * 1e3:g} ms, {profiler}: {steps} Controller.step calls after {warmup:g} s; "
        f"median {np.median(wall) * 1e3:.3f} ms per step under the profiler\n"
    )
    if profiler == "pyinstrument":
        return head + prof.output_text(unicode=False, color=False, show_all=False)
    import io
    import pstats

    buf = io.StringIO()
    pstats.Stats(prof, stream=buf).strip_dirs().sort_stats(sort).print_stats(top)
    return head + buf.getvalue()
