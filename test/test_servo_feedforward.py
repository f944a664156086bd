"""The servo feed-forward (baxter_ctc.servo_feedforward) against real MuJoCo and real lockstep runs."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from baxter_ctc.bench.settings import _cfg
from baxter_ctc.bench.side_by_side import LockstepRun, OursStepper, run_interleaved, tuned_overrides
from baxter_ctc.controller import Controller
from baxter_ctc.experiment import sim_settings
from baxter_ctc.servo_feedforward import feedforward_into
from baxter_ctc.sim import BaxterSim

T = 0.002
#: the feed-forward by itself (the rate profile, the default at 2 ms, would set its gain)
THESIS = "tuning.profile=thesis"


def test_the_inertia_is_mujocos_at_the_arm_joints() -> None:
    """M(theta) + armature from Pinocchio is the sim's own mass matrix, so g = 1 inverts its servos."""
    cfg = _cfg("kc", T, [THESIS, "servo_feedforward=1"])
    ff = Controller(cfg, "kc").feedforward
    sim = BaxterSim(sim_settings(cfg), cfg.initial_joint_angles)
    lim = sim.limits
    full = np.zeros((sim.model.nv, sim.model.nv))
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = rng.uniform(lim.lower + 0.05, lim.upper - 0.05)
        sim.data.qpos[sim._qadr] = q
        mujoco.mj_forward(sim.model, sim.data)
        mujoco.mj_fullM(sim.model, sim.data, full)
        np.testing.assert_allclose(ff.inertia(q), full[np.ix_(sim._dadr, sim._dadr)], rtol=0, atol=1e-12)


def test_gain_zero_sends_the_plan_and_gain_one_the_model_torque() -> None:
    cfg = _cfg("kc", T, [THESIS, "servo_feedforward=1"])
    ctrl = Controller(cfg, "kc")
    ff = ctrl.feedforward
    q = np.asarray(cfg.initial_joint_angles, dtype=float)
    v, v_prev = np.full(7, 0.02), np.zeros(7)
    wide = (np.full(7, -10.0), np.full(7, 10.0))
    u = ff.command(q, v, v_prev, wide)
    kv = np.asarray(cfg.sim.kv)
    # kv (u - v) T is the torque impulse M (v - v_prev) of the planned change of speed
    np.testing.assert_allclose(kv * (u - v) * T, ff.inertia(q) @ (v - v_prev), rtol=1e-12)
    off = Controller(_cfg("kc", T, [THESIS]), "kc").feedforward
    assert off.command(q, v, v_prev, wide) is v


def test_the_compiled_command_is_the_numpy_formula() -> None:
    """feedforward_into against clip(v + g (M + diag(armature)) (v - v_prev)) from numpy, with CRBA's
    upper triangle only (its lower one is garbage here), clipping on both sides and a NaN."""
    rng = np.random.default_rng(7)
    for _ in range(50):
        B = rng.normal(size=(7, 7))
        M = B @ B.T
        upper = np.triu(M) + np.tril(rng.normal(size=(7, 7)), -1)
        arm, gain = rng.uniform(0, 1, 7), rng.uniform(0, 100, 7)
        v, v_prev = rng.normal(size=7), rng.normal(size=7)
        lo, hi = -rng.uniform(0.1, 3, 7), rng.uniform(0.1, 3, 7)
        want = np.clip(v + gain * ((M + np.diag(arm)) @ (v - v_prev)), lo, hi)
        got = np.empty(7)
        assert feedforward_into(upper, arm, gain, v, v_prev, lo, hi, got)
        np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-13)
    v[3] = np.nan
    assert not feedforward_into(upper, arm, gain, v, v_prev, lo, hi, got)


def test_the_command_stays_within_the_planned_bounds() -> None:
    """A large change of plan next to an angle limit: the feed-forward is clipped, never past it."""
    cfg = _cfg("kc", T, [THESIS, "servo_feedforward=2"])
    ctrl = Controller(cfg, "kc")
    lim = ctrl.method.limits
    q = np.asarray(cfg.initial_joint_angles, dtype=float)
    q[0] = lim.upper[0] - 1e-4  # 0.1 mrad from the limit: at most 0.05 rad/s toward it
    bounds = ctrl.method.limit_bounds(q)
    v = np.clip(np.full(7, 0.5), *bounds)
    u = ctrl.feedforward.command(q, v, -v, bounds)
    assert np.all(u >= bounds[0]) and np.all(u <= bounds[1])
    assert u[0] == pytest.approx(bounds[1][0]) and q[0] + u[0] * T <= lim.upper[0] + 1e-15


def test_the_plan_is_unchanged_and_a_stop_is_not_fed_forward() -> None:
    """The feed-forward changes what the servos get, not what the method plans (v_c = A u_plan)."""
    runs = []
    for gain in ("0", "1"):
        cfg = _cfg("kc", T, [THESIS, f"servo_feedforward={gain}"])
        ctrl = Controller(cfg, "kc")
        ctrl.duration = 4 * T
        q = np.asarray(cfg.initial_joint_angles, dtype=float)
        runs.append([ctrl.step(q + 1e-3 * k, k * T) for k in range(5)])
    for off, on in zip(*runs):
        np.testing.assert_array_equal(on.v_c, off.v_c)
    assert all(np.linalg.norm(on.u - off.u) > 1e-6 for off, on in zip(*runs) if not on.finished)
    assert runs[1][-1].finished and np.all(runs[1][-1].u == 0.0)


def _errors(cfg, duration: float) -> tuple[float, float]:
    """(RMS 3-D tip error, RMS constraint velocity error A theta_dot - v_d) of a lockstep run."""
    run = LockstepRun(cfg, OursStepper(cfg, cfg.method), duration)
    run_interleaved([run])
    res = run.result()
    return float(res["rms_error"]), float(res["constraint_rms_velocity_error"])


@pytest.mark.parametrize("method", ["kc", "qp"])
def test_the_feed_forward_cuts_both_errors_at_2_ms(method: str) -> None:
    """The bench's * set-up at 2 ms, 0.5 s: the servos' lag behind each change of plan is most of
    both errors (measured over 10 s: tip 0.55 -> 0.15 um, constraint 13-14 -> 0.7-0.9 um/s)."""
    base = [f"method={method}", *tuned_overrides(method, T)]
    off = _errors(_cfg(method, T, [*base, "tuning.servo_feedforward=0"]), 0.5)
    on = _errors(_cfg(method, T, [*base, "tuning.servo_feedforward=1"]), 0.5)
    print(
        f"\n{method}: tip {off[0] * 1e6:.3f} -> {on[0] * 1e6:.3f} um, A.qd {off[1] * 1e6:.2f} -> {on[1] * 1e6:.2f} um/s"
    )
    assert on[0] < 0.4 * off[0] and on[1] < 0.2 * off[1]
