"""The control loop's shortcuts give the numbers of the general paths, bit for bit.

The shipped results are compared digit by digit (README) and the rheonomic QP amplifies round-off,
so a fast path that is merely close would change them. Real trajectories, signals, MuJoCo runs.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from baxter_ctc.analysis import derived_series
from baxter_ctc.config import load_experiment
from baxter_ctc.controller import build_task
from baxter_ctc.experiment import run_experiment
from baxter_ctc.trajectories import make_signal, make_trajectory

P0 = [0.6, -0.3, 0.2]
TRAJECTORIES = [
    {"type": "thesis_4_9"},
    {"type": "thesis_4_15", "amplitude": [0.02, -0.05, 0.01], "period": 7.5},
    {"type": "circle", "radius": 0.05, "period": 7.0, "normal": [0.3, 1.0, 2.0]},
    {"type": "line", "displacement": [0.1, -0.2, 0.05], "duration": 3.0},
    {"type": "hold"},
]
SIGNALS = [
    0.01,
    [0.0, 0.02],
    {"type": "sinusoid", "amplitude": 0.01, "omega": 1.0},
    {"type": "sinusoid", "amplitude": [0.01, 0.3], "omega": [1.0, 2.0], "phase": [0.1, -1.0], "offset": 0.2},
]
TIMES = np.concatenate([np.arange(0.0, 41.0, 0.05), np.random.default_rng(5).uniform(-5.0, 60.0, 400)])


def _same(a: object, b: object) -> bool:
    return np.asarray(a, dtype=float).tobytes() == np.asarray(b, dtype=float).tobytes()


@pytest.mark.parametrize("spec", TRAJECTORIES, ids=lambda s: s["type"])
def test_a_float_time_gives_the_array_path_numbers(spec: dict) -> None:
    traj = make_trajectory(spec, P0)
    P, V = traj.position(TIMES), traj.velocity(TIMES)
    for k, t in enumerate(TIMES.tolist()):
        assert _same(traj.position(t), P[k]), t
        assert _same(traj.velocity(t), V[k]), t


@pytest.mark.parametrize("spec", SIGNALS, ids=str)
def test_a_signal_at_a_float_time_gives_the_array_path_numbers(spec: object) -> None:
    sig = make_signal(spec)
    values, rates = sig.value(TIMES), sig.derivative(TIMES)
    for k, t in enumerate(TIMES.tolist()):
        assert _same(sig.value(t), values[k]), t
        assert _same(sig.derivative(t), rates[k]), t
    assert isinstance(sig.value(1.0), float) == (sig.shape == ())


def test_a_float_time_is_checked_like_an_array() -> None:
    traj = make_trajectory({"type": "thesis_4_9"}, P0)
    for bad in (float("nan"), float("inf")):
        with pytest.raises(ValueError, match="t: expected finite times"):
            traj.position(bad)
        with pytest.raises(ValueError, match="t: expected finite times"):
            make_signal({"type": "sinusoid", "amplitude": 0.01, "omega": 1.0}).value(bad)


@pytest.mark.parametrize("name", ["rheonomic", "scleronomic_real"])
def test_the_batch_metrics_reuse_only_the_controllers_exact_kinematics(name: str) -> None:
    """The batch hands the metrics the kinematics the controller evaluated at the very angles
    the metrics use; recomputing them all gives the same series, bit for bit."""
    cfg = load_experiment(name)
    result = run_experiment(cfg, "qp", duration=2.0)
    known = result.series.known
    assert known is not None and len(known) == result.series.t.size
    reused = sum(k is not None for k in known)
    # ideal plant: the controller plans from the true angles every period; with the real arm's
    # delays it plans from a delayed, predicted state, which the metrics must not take
    assert reused == (len(known) if name == "rheonomic" else 0)
    fresh = derived_series(build_task(cfg), cfg, dataclasses.replace(result.series, known=None))
    assert fresh.keys() == result.derived.keys()
    for key, value in fresh.items():
        assert _same(value, result.derived[key]), key


@pytest.mark.parametrize("a_max", [None, 8.0])
def test_compiled_limit_bounds_give_the_array_forms_numbers(a_max: float | None) -> None:
    """The compiled bounds (methods._bounds) against the array form, bit for bit (signed zeros
    included), over angles inside, past and exactly at the planning limits, read from a read-only
    strided view as well; a NaN angle takes the array form."""
    from baxter_ctc.controller import Controller

    ctrl = Controller(load_experiment("scleronomic"), "sqp")
    m = ctrl.method
    m.set_rate_limit(a_max)
    lo, hi = m.limits.lower, m.limits.upper
    rng = np.random.default_rng(3)
    for k in range(3000):
        q = rng.uniform(lo - 0.1, hi + 0.1)
        if k % 3 == 0:
            j = rng.integers(7)
            q[j] = (lo if k % 2 else hi)[j]
        if k % 5 == 0:  # a column of a read-only table: strided, not writeable
            table = np.repeat(q[:, None], 2, axis=1)
            table.flags.writeable = False
            q = table[:, 1]
        if k == 7:
            q = q.copy()
            q[2] = np.nan
        fast = m.limit_bounds(q)
        slow = m._limit_bounds_arrays(q, m.T)
        assert all(f.tobytes() == s.tobytes() for f, s in zip(fast, slow)), q


def _awkward(rng: np.random.Generator, n: int) -> np.ndarray:
    """Random values with exact ties, signed zeros and now and then a NaN."""
    x = rng.normal(size=n)
    x[rng.random(n) < 0.2] = 0.0
    x[rng.random(n) < 0.2] *= -0.0
    if rng.random() < 0.1:
        x[rng.integers(n)] = np.nan
    return x


def test_sqps_compiled_step_arithmetic_gives_the_numpy_forms_bits() -> None:
    """SQP's trust region, scaled step problem and clamped iterate (methods._bounds) against the
    numpy expressions they replace, over ties, signed zeros and NaN (which must stay NaN: a NaN
    command is caught downstream, a clamped one would not be)."""
    from baxter_ctc.methods._bounds import scaled_step_problem_into, step_within_into, trust_region_into

    rng = np.random.default_rng(8)
    n = 7
    nan_seen = 0
    for _ in range(3000):
        lo, hi, u, du = (_awkward(rng, n) for _ in range(4))
        hi = np.where(rng.random(n) < 0.2, lo, hi)  # ties between the bounds
        eps = float(rng.choice([0.0, 0.1, 2.0]))
        tlo, thi = np.empty(n), np.empty(n)
        ok = trust_region_into(lo, hi, u, eps, tlo, thi)
        want_lo, want_hi = np.maximum(lo, u - eps), np.minimum(hi, u + eps)
        assert _same(tlo, want_lo) and _same(thi, want_hi) and ok == bool((want_lo <= want_hi).all())
        out = np.empty(n)
        biggest = step_within_into(u, du, lo, hi, out)
        assert _same(out, np.minimum(np.maximum(u + du, lo), hi))
        assert _same(biggest, np.abs(du).max())
        nan_seen += bool(np.isnan(biggest))
        B = rng.normal(size=(n, n))
        B[rng.random((n, n)) < 0.3] = -0.0
        rho = float(rng.uniform(1e-3, 2.0))
        P, g_s, lo_s, hi_s = np.empty((n, n)), np.empty(n), np.empty(n), np.empty(n)
        scale = scaled_step_problem_into(B, rho, du, lo, hi, u, P, g_s, lo_s, hi_s)
        want = B + rho * np.eye(n)
        want_scale = float(want.diagonal().max())
        assert _same(scale, want_scale) and _same(P, want / want_scale) and _same(g_s, du / want_scale)
        assert _same(lo_s, lo - u) and _same(hi_s, hi - u)
    assert nan_seen > 50


def test_velocity_bounds_are_reused_only_at_the_same_angles_command_and_settings() -> None:
    from baxter_ctc.controller import Controller

    m = Controller(load_experiment("scleronomic"), "sqp").method
    q = np.array(load_experiment("scleronomic").initial_joint_angles)
    first = m.velocity_bounds(q)
    assert m.velocity_bounds(q.copy()) is first  # the same numbers: the same (read-only) arrays
    assert not first[0].flags.writeable and not first[1].flags.writeable
    for change in (
        lambda: setattr(m, "u_prev", m.u_prev + 0.01),
        lambda: m.set_rate_limit(2.0),
        lambda: m.update_params(dataclasses.replace(m.params, T=0.02)),
    ):
        change()
        fresh = m._velocity_bounds(q)
        got = m.velocity_bounds(q)
        assert got is not first and all(np.array_equal(g, f) for g, f in zip(got, fresh))
        first = got
    moved = m.velocity_bounds(q + 0.05)
    assert moved is not first and all(
        np.array_equal(g, f) for g, f in zip(moved, m._velocity_bounds(q + 0.05))
    )


def test_the_contact_pipeline_off_changes_no_number() -> None:
    """No geom collides, so MuJoCo's disabled contact pipeline leaves every state bit for bit."""
    import mujoco

    from baxter_ctc.sim import BaxterSim

    q0 = load_experiment("scleronomic").initial_joint_angles
    runs = []
    for off in (True, False):
        sim = BaxterSim(q0=q0)
        if not off:
            sim.model.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
        states = []
        for k in range(40):
            sim.set_command(0.3 * np.sin(0.2 * k + np.arange(7)))
            sim.step(50)
            states.append(sim.measurement())
        runs.append(np.array(states))
    assert np.array_equal(runs[0], runs[1])
