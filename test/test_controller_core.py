"""The core's command-rate limiter and trajectory clock, as the batch runner and the node use them.

Real runs: the MuJoCo plant and the real methods. The limiter must leave the shipped experiments
exactly as they were (it never binds in normal tracking) and must bind where a start is abrupt;
a hold must pause the trajectory so that the resume does not chase the lost time.
"""

from __future__ import annotations

import numpy as np
import pytest

from baxter_ctc.config import experiment_from_dict, load_experiment
from baxter_ctc.controller import Controller
from baxter_ctc.experiment import plant_settings, run_experiment, sim_settings
from baxter_ctc.plant import Plant
from baxter_ctc.sim import BaxterSim

STRETCHED = [0.0, 0.0, 0.0, 0.02, 0.0, 0.02, 0.0]


def _with(name: str, **robot: object) -> object:
    data = load_experiment(name).to_dict()
    data["robot"].update(robot)
    return experiment_from_dict(data)


@pytest.mark.parametrize("method", ["kc", "sqp"])
def test_default_limit_leaves_the_shipped_results_unchanged(method: str) -> None:
    """scleronomic, full 40 s: the same commands, bit for bit, with the limiter on and off."""
    on = run_experiment(load_experiment("scleronomic"), method)
    off = run_experiment(_with("scleronomic", max_acceleration=None), method)
    assert np.array_equal(on.series.u, off.series.u)
    assert on.metrics["rms_error"] == off.metrics["rms_error"]
    T = on.T
    du = np.abs(np.diff(np.vstack([np.zeros(7), on.series.u[:-1]]), axis=0)) / T
    limit = np.asarray(load_experiment("scleronomic").robot.max_acceleration)
    print(f"\n{method}: largest |du|/T per joint {np.round(du.max(axis=0), 3)} rad/s^2 (limit {limit})")
    # tracking proper stays at half the limit or less; the first period from rest also carries
    # the manipulability objective's null-space motion (issue 8: KC's e0 starts at 5.6 rad/s^2),
    # which the limit must leave alone too (the bit-identical commands above)
    assert np.all(du[1:].max(axis=0) < 0.5 * limit), "the default limit is too close to normal tracking"
    assert np.all(du[0] < limit)


def test_limit_binds_on_an_abrupt_start() -> None:
    """From a stretched arm KC would start at the wrist's speed limit; limited, it ramps."""
    cfg = _with("scleronomic", max_acceleration=[10.0] * 4 + [20.0] * 3)
    data = cfg.to_dict()
    data["initial_joint_angles"] = STRETCHED
    cfg = experiment_from_dict(data)
    free = experiment_from_dict({**data, "robot": {**data["robot"], "max_acceleration": None}})
    r_free = run_experiment(free, "kc", duration=0.5)
    r = run_experiment(cfg, "kc", duration=0.5)
    T = r.T
    step = np.asarray(cfg.robot.max_acceleration) * T
    first_free = np.abs(r_free.series.u[0])
    assert np.any(first_free > step), f"not an abrupt start: {first_free}"
    du = np.abs(np.diff(np.vstack([np.zeros(7), r.series.u[:-1]]), axis=0))
    assert np.all(du <= step + 1e-12)


@pytest.mark.parametrize("method", ["kc", "qp", "sqp"])
def test_the_catch_up_cap_leaves_the_thesis_runs_unchanged(method: str) -> None:
    """scleronomic at the method's thesis T, 10 s: the same commands, bit for bit, with the cap
    (catch_up_acceleration: 25-50 mm at T = 0.05 s, 1.4 mm at QP's 0.012 s) and without it."""
    capped = run_experiment(load_experiment("scleronomic"), method, duration=10.0)
    free = run_experiment(load_experiment("scleronomic", ["catch_up_acceleration=0"]), method, duration=10.0)
    assert np.array_equal(capped.series.u, free.series.u)


def _stalled_run(method: str, a_c: float) -> tuple[float, int]:
    """1 kHz, states two periods old (sim.state_delay), 2.5 s; at 1 s the arm is stopped for 57
    periods without a step (a machine stall: the reference runs on). Returns the largest tip
    error over the last 0.5 s (m) and the degraded steps."""
    T = 0.001
    sets = [f"methods.{method}.T={T}", "sim.state_delay=0.002", f"catch_up_acceleration={a_c}"]
    cfg = load_experiment("scleronomic", sets)
    ctrl = Controller(cfg, method)
    sim = BaxterSim(sim_settings(cfg), cfg.initial_joint_angles)
    plant = Plant(sim, plant_settings(cfg), sim.model.opt.timestep)
    steps = int(round(T / sim.model.opt.timestep))
    ctrl.start(plant.latest().q)
    worst, degraded = 0.0, 0
    for k in range(2500):
        state = plant.latest()
        if 1000 <= k < 1057:
            plant.send(np.zeros(7))
        else:
            out = ctrl.step(state.q, state.step * plant.dt, now=k * T)
            degraded += bool(out.info.degraded)
            plant.send(out.u)
        plant.advance(steps)
        if k >= 2000:  # the true tip against the reference at the sim's own time
            tau = out.t + (k + 1) * T - state.step * plant.dt
            p_e = ctrl.task.kinematics.end_effector_position(sim.q)
            worst = max(worst, float(np.linalg.norm(ctrl.trajectory.position(tau) - p_e)))
    return worst, degraded


@pytest.mark.parametrize("method", ["kc", "qp"])
def test_after_a_stall_the_capped_feedback_settles(method: str) -> None:
    """The stall of a loaded machine (57 ms, seen once a second in realtime launches), states two
    periods old. Without the cap the feedback asks for more than the rate limiter gives: KC's loop
    is left swinging (4.2 mm over the last 0.5 s measured) and QP spends ~1000 steps degraded;
    with the default cap both are back within 1 um by then without a degraded step (measured:
    0.19 um, 0 steps)."""
    capped = _stalled_run(method, 10.0)
    free = _stalled_run(method, 0.0)
    print(
        f"\n{method}: last 0.5 s max error / degraded steps: capped {capped[0] * 1e6:.2f} um / "
        f"{capped[1]}, uncapped {free[0] * 1e6:.2f} um / {free[1]}"
    )
    assert capped[0] < 1e-6 and capped[1] == 0
    assert free[0] > 1e-3 if method == "kc" else free[1] > 300


@pytest.mark.parametrize("arm", ["stopped", "ran_on"])
def test_resume_re_anchors_the_trajectory_to_the_arm(arm: str) -> None:
    """Stepped for 1 s, then 2 s without steps, then stepped again. If the arm stood still
    (zeros: a stalled sim, ~/hold) the trajectory continues one period after the last step; if
    it ran on under its last command (a controller starved of states) the reference follows the
    arm instead of being dragged back. Either way the first command is within the rate limit."""
    cfg = load_experiment("scleronomic")
    ctrl = Controller(cfg, "kc")
    sim = BaxterSim(sim_settings(cfg), cfg.initial_joint_angles)
    T = ctrl.T
    steps = int(round(T / sim.model.opt.timestep))
    ctrl.start(sim.q)
    k_hold, k_resume = 20, 60
    last, u = None, np.zeros(7)
    for k in range(k_resume + 1):
        if k_hold <= k < k_resume:
            held = ctrl.hold()
            u = held if arm == "stopped" else u
        else:
            out = ctrl.step(sim.q, k * T)
            last = out if k == k_hold - 1 else last
            u = out.u
        sim.set_command(u)
        sim.step(steps)
    gap = (k_resume - k_hold + 1) * T
    paused_error = np.linalg.norm(ctrl.trajectory.position(last.t + T) - out.p_e)
    if arm == "stopped":
        assert out.t == pytest.approx(last.t + T)
        assert np.linalg.norm(out.error) < 2e-3, out.error
    else:
        assert out.t > last.t + 0.8 * gap, (out.t, last.t)
        assert np.linalg.norm(out.error) < 0.5 * paused_error, (out.error, paused_error)
    assert np.all(np.abs(out.u) <= np.asarray(cfg.robot.max_acceleration) * T + 1e-12)


@pytest.mark.parametrize("compensation", ["off", "auto"])
def test_the_trajectory_time_at_a_state_stamp_runs_with_the_stamps(compensation: str) -> None:
    """KC at 1 kHz fed states 0.3-2.9 ms old (as through DDS), held for 30 periods, resumed.
    With prediction each step plans for now, its state's age past the stamp (``ahead``); the
    trajectory time at the stamp, t - ahead, is what the node publishes on a resume. After the
    resume it must advance exactly as the stamps do, or the bag analysis, which maps later stamps
    from that one, compares the arm with the reference of another time: at this trajectory's
    speed the node's first version, which published t itself, moved the bag's reference by the
    resume's age (1.7 ms here), 11-20 um of error in realtime launches where the arm was within
    0.13 um. Without prediction ahead is 0 and nothing moves."""
    cfg = load_experiment("scleronomic", [f"delay_compensation={compensation}", "methods.kc.T=0.001"])
    ctrl = Controller(cfg, "kc")
    sim = BaxterSim(sim_settings(cfg), cfg.initial_joint_angles)
    T = ctrl.T
    steps = int(round(T / sim.model.opt.timestep))
    ctrl.start(sim.q)
    ages = 1e-4 * (3 + (np.arange(200) * 7) % 27)  # 0.3 .. 2.9 ms, in no order
    stamp_taus, k_hold, k_resume = [], 50, 80
    for k in range(200):
        if k_hold <= k < k_resume:
            u = ctrl.hold()
        else:
            out = ctrl.step(sim.q, k * T, now=k * T + ages[k])
            u = out.u
            if k >= k_resume:
                stamp_taus.append((k * T, out.t - out.ahead))
            if compensation == "auto":
                assert out.ahead == pytest.approx(ages[k], abs=1e-12)
            else:
                assert out.ahead == 0.0
        sim.set_command(u)
        sim.step(steps)
    (s_r, tau_r), later = stamp_taus[0], np.array(stamp_taus[1:])
    assert np.max(np.abs((later[:, 1] - tau_r) - (later[:, 0] - s_r))) < 1e-12


def _anchor_error(ctrl: Controller, readings: np.ndarray, q_true: np.ndarray) -> float:
    """|p(0) - FK(true pose)| after the controller read ``readings`` at rest (10 ms apart), in m."""
    for i, q in enumerate(readings):
        ctrl.observe_at_rest(q, 0.01 * i)
    ctrl.start(readings[-1])
    return float(np.linalg.norm(ctrl.p0 - ctrl.task.kinematics.end_effector_position(q_true)))


def test_the_mean_of_n_readings_at_rest_cuts_the_anchor_error_by_sqrt_n() -> None:
    """400 trials of 1 and of 50 readings (1e-4 rad noise, the realistic preset's): the RMS
    anchor error falls by sqrt(50) = 7.1 (within 15 %). One reading alone offsets the whole
    trajectory (issue 13: 0.03 to 0.30 mm over seeds 0-5 of scleronomic_real)."""
    ctrl = Controller(load_experiment("scleronomic_real"), "kc")
    q_true = np.asarray(ctrl.cfg.initial_joint_angles)
    rng = np.random.default_rng(7)
    err = {}
    for n in (1, 50):
        e = [_anchor_error(ctrl, q_true + rng.normal(0.0, 1e-4, (n, 7)), q_true) for _ in range(400)]
        err[n] = float(np.sqrt(np.mean(np.square(e))))
    ratio = err[1] / err[50]
    print(f"\nRMS anchor error: 1 reading {err[1] * 1e3:.4f} mm, 50: {err[50] * 1e3:.4f} mm ({ratio:.2f}x)")
    assert ratio == pytest.approx(np.sqrt(50), rel=0.15)
    assert ctrl.rest_readings == 50


def test_identical_readings_anchor_at_the_first_bit_for_bit() -> None:
    """An ideal plant reads the same angles every time: the anchor is exactly that reading."""
    ctrl = Controller(load_experiment("scleronomic"), "kc")
    q = np.asarray(ctrl.cfg.initial_joint_angles) + 1e-3 / 3  # no exactly representable sum
    for i in range(50):
        ctrl.observe_at_rest(q.copy(), 0.002 * i)
    assert ctrl.anchor_angles(q).tobytes() == q.tobytes()
    ctrl.start(q)
    assert ctrl.p0.tobytes() == ctrl.task.kinematics.end_effector_position(q).tobytes()


def test_the_rest_window_keeps_the_last_rest_time_of_still_readings() -> None:
    """Readings older than anchor_rest_time before the newest, or taken while the arm still moved
    (beyond REST_TOLERANCE of the start reading), stay out of the mean; 0 s: the start reading."""
    ctrl = Controller(load_experiment("scleronomic_real", ["anchor_rest_time=0.1"]), "kc")
    q = np.asarray(ctrl.cfg.initial_joint_angles)
    for i in range(30):  # 0.3 s at 100 Hz; the first 10 readings moving, then still at q + 1e-5
        ctrl.observe_at_rest(q + (0.01 * (10 - i) if i < 10 else 1e-5), 0.01 * i)
    ctrl.observe_at_rest(q + 1e-5, 0.29)  # a repeated stamp counts once
    np.testing.assert_allclose(ctrl.anchor_angles(q), q + 1e-5, rtol=0, atol=1e-15)
    assert ctrl.rest_readings == 11  # 0.19 .. 0.29 s
    for i in range(11):
        ctrl.observe_at_rest(q + 0.01 * (11 - i), 0.3 + 0.01 * i)  # the window now only moving
    assert ctrl.anchor_angles(q + 1e-5).tobytes() == (q + 1e-5).tobytes() and ctrl.rest_readings == 0
    off = Controller(load_experiment("scleronomic_real", ["anchor_rest_time=0"]), "kc")
    off.observe_at_rest(q + 1e-4, 0.0)
    assert off.anchor_angles(q).tobytes() == q.tobytes()


# -- the soft start of the secondary objective (manipulability.ramp_time) ----------------------


def _first_command(method: str, *overrides: str) -> np.ndarray:
    from baxter_ctc.bench.settings import _cfg

    cfg = _cfg(method, 0.002, ["tuning.profile=thesis", *overrides])  # the soft start by itself
    ctrl = Controller(cfg, method)
    return ctrl.step(np.asarray(cfg.initial_joint_angles, dtype=float), 0.0).u


def test_soft_start_weight() -> None:
    from baxter_ctc.controller import soft_start_weight

    assert soft_start_weight(0.0, 0.002, 0.0) == 1.0  # off
    assert soft_start_weight(0.0, 0.002, 1.0) == pytest.approx(0.002)
    assert soft_start_weight(0.498, 0.002, 1.0) == pytest.approx(0.5)
    assert soft_start_weight(5.0, 0.002, 1.0) == 1.0
    assert soft_start_weight(-0.01, 0.002, 1.0) == 0.0  # a lead-in before t = 0
    # a ramp no longer than the thesis' shortest T (12 ms) leaves its first command unchanged
    assert soft_start_weight(0.0, 0.012, 0.012) == 1.0


def test_soft_start_scales_kc_null_space_motion() -> None:
    """KC's command is linear in mu: with the weight s at the first period it is u_mn + s (u - u_mn)."""
    mn = _first_command("kc", "methods.kc.k_b=0", "methods.kc.k_r=0", "methods.kc.k_q=0")
    full = _first_command("kc")
    ramped = _first_command("kc", "manipulability.ramp_time=0.008")  # s = T / tau_r = 0.25
    assert np.linalg.norm(full - mn) > 1e-3  # the null-space motion is there to scale
    np.testing.assert_allclose(ramped, mn + 0.25 * (full - mn), rtol=0, atol=1e-12)


@pytest.mark.parametrize("method", ["qp", "sqp"])
def test_soft_start_at_zero_weight_is_the_minimum_norm_step(method: str) -> None:
    from baxter_ctc.bench.settings import _cfg
    from baxter_ctc.methods import registry

    q0 = np.asarray(load_experiment("scleronomic").initial_joint_angles, dtype=float)
    mn_overrides = [f"methods.{method}.{k}={v}" for k, v in registry()[method].MIN_NORM.items()]
    thesis = "tuning.profile=thesis"  # the soft start by itself, not the rate profile's
    mn = Controller(_cfg(method, 0.002, [thesis, *mn_overrides]), method).step(q0, 0.0).u
    ctrl = Controller(_cfg(method, 0.002, [thesis]), method)
    full = ctrl.step(q0, 0.0).u
    ctrl = Controller(_cfg(method, 0.002, [thesis, "manipulability.ramp_time=60"]), method)  # s = 3.3e-5
    ramped = ctrl.step(q0, 0.0).u
    assert np.linalg.norm(full - mn) > 1e-3
    print(
        f"\n{method}: |ramped - mn| {np.linalg.norm(ramped - mn):.3g}, |full - mn| {np.linalg.norm(full - mn):.3g}"
    )
    assert np.linalg.norm(ramped - mn) < 5e-4 * np.linalg.norm(full - mn)


def test_soft_start_removes_the_start_transient() -> None:
    """At 2 ms with dead-beat gains (the bench's kc*), the full-strength null-space step from rest
    is most of the first 0.1 s' tip error; ramped in over 1 s it is gone (measured 30 -> 5 um)."""
    from baxter_ctc.bench.settings import _cfg
    from baxter_ctc.bench.side_by_side import LockstepRun, OursStepper, run_interleaved

    gains = ["tuning.profile=thesis", "methods.kc.K_p=[500,500,500]", "methods.kc.gain_period=0"]  # K_p T = 1
    rms = []
    for ramp in ("0", "1"):
        cfg = _cfg("kc", 0.002, [*gains, f"manipulability.ramp_time={ramp}"])
        run = LockstepRun(cfg, OursStepper(cfg, "kc"), 0.1)
        run_interleaved([run])
        rms.append(float(run.result()["rms_error"]))  # 3-D RMS of the true arm's tip error
    print(f"\nfirst 0.1 s RMS tip error: full start {rms[0] * 1e6:.2f} um, ramped {rms[1] * 1e6:.2f} um")
    assert rms[1] < 0.3 * rms[0]
