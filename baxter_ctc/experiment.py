"""Batch runs: the MuJoCo sim and a controller in lock-step, deterministic, faster than real time.

Each control period the controller reads the sim's joint angles, computes u for [t, t + T), and
the sim integrates T / dt physics steps under it, exactly the cycle ``sim_node`` runs in
``lockstep`` mode, with no transport in between.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from .analysis import RunSeries, compute_metrics, write_timeseries
from .config import ConfigError, ExperimentConfig
from .controller import Controller, periods
from .metrics import solve_time_stats
from .plant import Plant, PlantSettings
from .sim import BaxterSim, SimSettings


def sim_settings(cfg: ExperimentConfig) -> SimSettings:
    """The sim of the experiment: its ``sim:`` physics and the robot's model and speed limits."""
    return SimSettings.of(cfg.sim, urdf=cfg.robot.urdf, velocity_limits=cfg.robot.velocity_limits)


def plant_settings(cfg: ExperimentConfig) -> PlantSettings:
    """The transport and sensor part of the experiment's `sim` section (the servo lag is the sim's)."""
    return PlantSettings(**{f.name: getattr(cfg.sim, f.name) for f in fields(PlantSettings)})


@dataclass
class RunResult:
    cfg: ExperimentConfig
    method: str
    T: float
    series: RunSeries
    metrics: dict
    derived: dict
    wall_time: float


def run_experiment(
    cfg: ExperimentConfig,
    method: str | None = None,
    *,
    duration: float | None = None,
    progress: Callable[[float], None] | None = None,
    sim: BaxterSim | None = None,
) -> RunResult:
    """Run one experiment in lock-step and compute its metrics."""
    wall0 = time.perf_counter()
    ctrl = Controller(cfg, method)
    T = ctrl.T
    sim = sim or BaxterSim(sim_settings(cfg), cfg.initial_joint_angles)
    sim.reset(cfg.initial_joint_angles)
    dt = sim.model.opt.timestep
    steps, dur = _steps_and_duration(ctrl, dt, cfg.experiment.duration if duration is None else duration)
    ctrl.duration = dur
    N = periods(dur, T) + 1
    n = sim.n
    t_arr = np.empty(N)
    q = np.empty((N, n))
    qd = np.empty((N, n))
    u = np.empty((N, n))
    st = np.empty(N)
    fb = np.zeros(N, dtype=bool)
    dg = np.zeros(N, dtype=bool)
    it = np.zeros(N)
    known: list = [None] * N  # the controller's kinematics where it planned from the true angles
    plant = Plant(sim, plant_settings(cfg), dt)
    s0 = rest_before_start(ctrl, plant, cfg.anchor_rest_time)
    state = plant.latest()
    ctrl.start(state.q)
    s0 = lead_in(ctrl, plant, s0, steps)  # t = 0 is physics step s0
    t0 = sim.time
    for k in range(N):
        t = k * T
        state = plant.latest()  # the newest joint state delivered (the sim's own when ideal)
        stamp = t if plant.ideal else (state.step - s0) * dt
        out = ctrl.step(state.q, stamp, now=t)
        t_arr[k], q[k], qd[k], u[k] = t, sim.q, sim.qd, out.u  # metrics: the true arm
        st[k], fb[k], it[k] = out.info.solve_time, out.info.fallback, out.info.iterations
        dg[k] = out.info.degraded
        ts = out.state
        if ts is not None and ts.q.tobytes() == q[k].tobytes():
            known[k] = (ts.p_e, ts.A, ts.w_b, ts.w_r)
        if k == N - 1:
            break
        plant.send(out.u)
        plant.advance(steps)
        if progress is not None:
            progress((k + 1) / (N - 1))
    assert abs(sim.time - t0 - (N - 1) * T) < 1e-6
    series = RunSeries(t_arr, q, qd, u, st, fb, it, degraded=dg, known=known)
    metrics, derived = compute_metrics(ctrl.task, cfg, ctrl.method_name, T, series, p0=ctrl.p0)
    if N > 1:
        # The last sample is the end of the trajectory: its zero command was not solved for.
        metrics["solve_time"] = {k: float(v) for k, v in solve_time_stats(st[:-1]).items()}
    wall = time.perf_counter() - wall0
    metrics["wall_time"] = wall
    metrics["real_time_factor"] = dur / wall if wall > 0 else float("inf")
    return RunResult(cfg, ctrl.method_name, T, series, metrics, derived, wall)


def rest_before_start(ctrl: Controller, plant: Plant, rest_time: float) -> int:
    """Hold the arm still for ``rest_time`` before t = 0; the controller reads the states delivered.

    Why: the controller anchors the trajectory on the mean of these readings, as a lab holds the
    arm still before a run; one noisy reading would offset the whole trajectory. The physics runs
    under the zero command in force (the arm stays within 1e-17 rad). The ideal plant reads the
    true angles, so it does not rest (its runs stay bit for bit). Returns the steps rested.
    """
    if plant.ideal or rest_time <= 0.0:
        return 0
    for state in plant.advance(int(round(rest_time / plant.dt))):
        ctrl.observe_at_rest(state.q, state.step * plant.dt)
    return plant.steps


def lead_in(ctrl: Controller, plant: Plant, s_start: int, steps: int) -> int:
    """Step the controller for its lead time (:meth:`Controller.lead_time`) before t = 0.

    Its commands there act, after the command delay, from t = 0 on at the latest; the ones that
    would act earlier are zero. Returns the physics step at which the trajectory's t = 0 falls.
    """
    k_lead = int(round(ctrl.lead_time() / ctrl.T))
    s0 = s_start + k_lead * steps
    for k in range(-k_lead, 0):
        state = plant.latest()
        out = ctrl.step(state.q, (state.step - s0) * plant.dt, now=k * ctrl.T)
        plant.send(out.u)
        plant.advance(steps)
    return s0


def _steps_and_duration(ctrl: Controller, dt: float, dur: float) -> tuple[int, float]:
    """Physics steps per control period T (a whole number of them) and the checked duration."""
    T = ctrl.T
    steps = int(round(T / dt))
    if abs(steps * dt - T) > 1e-9 * max(1.0, T):
        raise ValueError(
            f"methods.{ctrl.method_name}.T: {T} s is not a whole number of physics steps of {dt} s"
        )
    if not (dur >= T and np.isfinite(dur)):
        raise ConfigError(f"duration: expected at least one period T = {T} s, got {dur}")
    return steps, dur


def write_run(result: RunResult, out_dir: str | Path, plots: bool = True) -> Path:
    """metrics.json, timeseries.csv, the resolved config.yaml and (optionally) PNG plots."""
    import yaml

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "metrics.json").write_text(json.dumps(result.metrics, indent=2) + "\n")
    write_timeseries(out / "timeseries.csv", result.series, result.derived)
    cfg = result.cfg.to_dict()
    cfg["method"] = result.method
    (out / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    if plots:
        from .plots import plot_run

        plot_run(out)
    return out
