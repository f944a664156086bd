"""Issue 8: the manipulability objectives do something, scale-free, and every thesis setting runs.

All runs are real batch runs (MuJoCo sim and the method in lock-step) of the shipped experiment
files; the figures are the issue's acceptance figures, over shorter durations where noted.
"""

import logging
import multiprocessing
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

from baxter_ctc.baseline import baseline_metrics, manipulability_gain, w_b_ceiling
from baxter_ctc.config import load_experiment
from baxter_ctc.controller import Controller, build_task
from baxter_ctc.experiment import run_experiment
from baxter_ctc.manipulability import index_peaks, normalised

CEILING_W_B = 1.6425e-4  # max w_b of Baxter's F_4 (baxter.md)


def _accurate(m, rms=0.2e-3, cv=1e-3):
    for axis in "xyz":
        assert m[axis]["rms"] <= rms, (axis, m[axis]["rms"])
    assert m["nan_free"] and m["joint_limit_violations"] == 0
    if m["constraint"]:
        assert m["constraint"]["rms_velocity_error"] <= cv


def test_peak_reference_is_the_known_maximum_and_normalising_is_scale_free():
    task = build_task(load_experiment("scleronomic"))
    peak_b, peak_r = index_peaks(task)
    assert peak_b == pytest.approx(CEILING_W_B, rel=1e-3)
    assert 0.1 < peak_r < 1.0
    g = np.array([1e-4, -2e-4, 0.0])
    for form, ref in (("peak", peak_b), ("log", 1.0)):
        # scaling the index (another link or robot) leaves the normalised gradient unchanged
        a = normalised(1e-4, g, form, ref)[1]
        b = normalised(1e-2, 100 * g, form, 100 * ref)[1]
        np.testing.assert_allclose(a, b)


def test_scleronomic_sqp_alpha_0_reaches_the_w_b_ceiling():
    r = run_experiment(load_experiment("scleronomic", ["methods.sqp.alpha=0"]), "sqp")
    m = r.metrics
    assert m["W_b"] >= 0.97 * 40 * CEILING_W_B
    _accurate(m)
    assert m["fallbacks"] == 0


def test_scleronomic_sqp_alpha_1_raises_w_r():
    r = run_experiment(load_experiment("scleronomic", ["methods.sqp.alpha=1"]), "sqp")
    m = r.metrics
    assert m["W_r"] >= 6.7
    _accurate(m)
    assert m["fallbacks"] == 0


@pytest.mark.parametrize("method", ["kc", "qp"])
def test_scleronomic_kc_and_qp_shipped_weights_beat_the_minimum_norm_run(method):
    cfg = load_experiment("scleronomic")
    r = run_experiment(cfg, method)
    m = r.metrics
    assert m["W_b"] >= 6.30e-3
    _accurate(m)
    base = baseline_metrics(cfg, method, m["duration"])
    gain = manipulability_gain(m, base, w_b_ceiling(build_task(cfg), m["duration"]))
    assert gain["delta_W_b_pct"] >= 10.0
    assert gain["W_b_of_ceiling_pct"] <= 100.0 + 1e-6


def test_rheonomic_sqp_shipped_alpha_beats_its_minimum_norm_run_in_both_indexes():
    cfg = load_experiment("rheonomic")
    m = run_experiment(cfg, "sqp").metrics
    base = baseline_metrics(cfg, "sqp", m["duration"])
    assert m["W_b"] > base["W_b"] and m["W_r"] > base["W_r"]
    assert m["W_b"] >= 1.0e-3
    _accurate(m)
    fb = run_experiment(load_experiment("rheonomic_feedback"), "sqp").metrics
    assert fb["constraint"]["max_drift"] <= 0.1e-3


@pytest.mark.parametrize("method", ["kc", "qp", "sqp"])
@pytest.mark.parametrize("b", [2, 3, 4, 5, 6])
def test_shipped_gains_work_at_any_constraint_and_manipulability_link(method, b):
    """The weights are scale-free: the same values at b = 2..6 (w_b spans orders of magnitude).
    At b = 6 the point is put 50 mm along z of F_6: 50 mm along its x, the wrist's axis, the
    constraint takes away a direction the gripper needs (w_r = 0 even for a minimum-norm run)."""
    offset = "[0.0, 0.0, 0.05]" if b == 6 else "[0.05, 0.0, 0.0]"
    cfg = load_experiment(
        "scleronomic",
        [f"constraints.0.link={b}", f"manipulability.link={b}", f"constraints.0.offset={offset}"],
    )
    m = run_experiment(cfg, method, duration=10.0).metrics
    _accurate(m, rms=0.5e-3)
    assert m["max_error"] <= 5e-3
    assert m["fallbacks"] <= 0.01 * m["samples"]


# -- every setting that switches back to the thesis, on the scleronomic experiment -------------

THESIS_SETTINGS = [
    ("sqp", ["methods.sqp.damping=0"], 40.0),
    ("sqp", ["methods.sqp.normalisation=raw", "methods.sqp.damping=0"], 40.0),
    ("sqp", ["methods.sqp.constraint_at=end"], 40.0),
    ("sqp", ["methods.sqp.settle_time=0"], 40.0),
    ("sqp", ["methods.sqp.solver=slsqp"], 10.0),
    ("qp", ["methods.qp.normalisation=raw", "methods.qp.alpha_b=10"], 40.0),
    ("qp", ["methods.qp.derivatives=thesis"], 2.0),
    ("kc", ["methods.kc.normalisation=raw", "methods.kc.k_b=1000"], 40.0),
    ("kc", ["methods.kc.velocity_limiting=clip"], 40.0),
]


@pytest.mark.parametrize(
    "method,settings,duration",
    THESIS_SETTINGS,
    ids=[" ".join(p[1]) for p in THESIS_SETTINGS],
)
def test_thesis_setting_runs(method, settings, duration):
    m = run_experiment(load_experiment("scleronomic", settings), method, duration=duration).metrics
    _accurate(m)
    assert m["fallbacks"] == 0 and m["degraded_steps"] <= 0.01 * m["samples"]


def _replay_with_slsqp(sets: list[str], extra: list[str], q, t, u, k0: int = 0, k1: int | None = None):
    """Steps k0..k1-1 of a run (its states q, times t, commands u) solved again by SLSQP on the
    same measured state and command in force, from a fresh controller.

    A step depends only on those, so a chunk gives the same commands bit for bit as the whole
    replay (checked 2026-12-25: steps 40-69 alone against 0-69, difference 0.0).
    Yields (k, SLSQP's command, the method, the task state at theta_k)."""
    ctrl = Controller(load_experiment("scleronomic", sets + ["methods.sqp.solver=slsqp", *extra]), "sqp")
    ctrl.start(q[0])
    for k in range(k0, t.size - 1 if k1 is None else k1):
        ctrl.limiter.u_prev = u[k - 1].copy() if k else np.zeros(7)  # the command in force
        yield k, ctrl.step(q[k], t[k]).u, ctrl.method, ctrl.method.task.evaluate(q[k])


def _slsqp_chunk(sets: list[str], extra: list[str], q, t, u, k0: int, k1: int) -> list[tuple]:
    """:func:`_replay_with_slsqp` over k0..k1-1 in a worker process: (SLSQP's command, max |J_e|
    and max |A| in column 7), which pickle where the method and task state would not."""
    return [
        (u_k, float(np.max(np.abs(ts.J_e[:3, 6]))), float(np.max(np.abs(ts.A[:, 6]))))
        for _, u_k, _, ts in _replay_with_slsqp(sets, extra, q, t, u, k0, k1)
    ]


def test_damping_0_with_the_default_solver_gives_slsqps_commands():
    """Issue 8: the undamped objective (damping 0, everything else shipped) with our SQP loop:
    no fallback, and replayed step by step on its own states SLSQP (converged tightly: up to 500
    iterations, ftol 1e-16) gives the same command within 1e-4 rad/s at every step of the 40 s.
    (At 100 iterations and ftol 1e-15 SLSQP stopped 1.2e-4 short at step 716 once the sim's stop
    easing moved the run's first steps; 500 iterations land 5e-9 from our command there.)

    Joint 7 is left out of the comparison because no solver can pin it down: the gripper point
    lies on w2's axis, so its column of J_e and of A is zero (checked) and u_7 changes neither
    the tracking, the constraint nor w_b, w_r. The undamped optimum is a segment in u_7; SLSQP
    stops anywhere on it (up to the trust region's 0.1 rad/s), our loop keeps u_7 where it was.

    The replay is the suite's costliest part (SLSQP's line search evaluates the task about 1260
    times a step at this ftol: 156 s for the 800 steps in one process), so its chunks run in two
    processes, every step still compared."""
    sets = ["methods.sqp.damping=0"]
    extra = ["methods.sqp.max_iter=500", "methods.sqp.ftol=1e-16"]
    r = run_experiment(load_experiment("scleronomic", sets), "sqp")
    assert r.metrics["fallbacks"] == 0 and r.metrics["degraded_steps"] == 0
    s = r.series
    n = s.t.size - 1
    bounds = np.linspace(0, n, 9).astype(int)
    with ProcessPoolExecutor(max_workers=2, mp_context=multiprocessing.get_context("spawn")) as pool:
        chunks = [
            pool.submit(_slsqp_chunk, sets, extra, s.q, s.t, s.u, int(a), int(b))
            for a, b in zip(bounds[:-1], bounds[1:])
        ]
        replay = [row for c in chunks for row in c.result()]
    assert len(replay) == n
    worst = 0.0
    for k, (u, je7, a7) in enumerate(replay):
        assert je7 < 1e-12 and a7 < 1e-12, k
        worst = max(worst, float(np.max(np.abs(u[:6] - s.u[k, :6]))))
        assert worst <= 1e-4, (k, u - s.u[k])
    assert np.max(np.abs(s.u[:, 6])) < 1e-9  # the undetermined u_7 never moves from rest
    print(f"\nlargest |u_osqp - u_slsqp| over joints 1-6, {n} steps: {worst:.2e} rad/s")


def test_raw_undamped_objective_osqp_is_never_worse_than_slsqp():
    """The thesis' raw undamped form at alpha 0: gradients of about 1e-4 leave the optimum
    determined only to about 1e-3 rad/s in u by double-precision objective values, so the
    commands are compared by their objective: SLSQP's is nowhere better than ours."""
    sets = ["methods.sqp.normalisation=raw", "methods.sqp.damping=0", "methods.sqp.alpha=0"]
    r = run_experiment(load_experiment("scleronomic", sets), "sqp", duration=10.0)
    assert r.metrics["fallbacks"] == 0 and r.metrics["degraded_steps"] <= 0.01 * r.metrics["samples"]
    s = r.series
    for k, u, m, _ in _replay_with_slsqp(sets, ["methods.sqp.max_iter=100"], s.q, s.t, s.u):
        F = [m._objective(m.task.evaluate(s.q[k] + v * m.T))[0] for v in (u, s.u[k])]
        assert F[1] >= F[0] - 1e-9 * abs(F[0]), (k, F)


def test_constraint_point_out_of_reach_degrades_with_a_warning(caplog):
    """The rheonomic v_d of 0.04 sin t asks the elbow point to travel 80 mm along its own x axis:
    beyond the arm while tracking (the minimum-norm way is to straighten the elbow, where A, the
    point's velocity along x, vanishes). One warning line names the time, w_r and the cause;
    steps are elastic (marked degraded, counted in metrics.json), not a fallback storm, nothing
    is NaN, and the constraint holds: the tracking gives way instead. Measured (2026-12-15): max
    drift 1.1 mm of the 80 mm asked for (57 mm before the conditioning guard), constraint
    velocity RMS 0.9 mm/s (v_d up to 40 mm/s), no fallback, 69 of 241 steps degraded, largest
    tracking error 0.17 m; 0.7 to 1.5 mm of drift with damping 0.3, alpha 0.7, SLSQP or
    amplitudes 0.05 and 0.06."""
    cfg = load_experiment("rheonomic", ["constraints.0.v_d.amplitude=0.04"])
    with caplog.at_level(logging.WARNING, logger="baxter_ctc.methods"):
        m = run_experiment(cfg, "sqp").metrics
    lines = [r.getMessage() for r in caplog.records if "tracking degraded" in r.getMessage()]
    assert lines and all("t = " in ln and "w_r = " in ln for ln in lines)
    assert m["nan_free"] and m["joint_limit_violations"] == 0
    assert m["fallbacks"] <= 0.01 * m["samples"]
    assert m["degraded_time"] > 0.0 and m["degraded_steps"] > 0
    assert m["constraint"]["max_drift"] <= 3e-3, m["constraint"]["max_drift"]
    assert m["constraint"]["rms_velocity_error"] <= 2e-3, m["constraint"]["rms_velocity_error"]


@pytest.mark.parametrize("method", ["kc", "qp"])
def test_constraint_point_out_of_reach_kc_and_qp_keep_the_constraint(method):
    """The same 80 mm request with KC and QP: their steps carry the conditioning guard too (QP as a
    row, KC by handing a step that breaks it to the elastic step). Measured (2026-12-15): max drift
    2.9 mm (KC) and 1.2 mm (QP), was 46 and 19 mm; the tracking error stays at 1.3 and 0.4 mm."""
    cfg = load_experiment("rheonomic", ["constraints.0.v_d.amplitude=0.04"])
    m = run_experiment(cfg, method).metrics
    assert m["nan_free"] and m["joint_limit_violations"] == 0
    assert m["fallbacks"] <= 0.01 * m["samples"]
    assert m["constraint"]["max_drift"] <= 5e-3, m["constraint"]["max_drift"]
    assert m["constraint"]["rms_velocity_error"] <= 2e-3, m["constraint"]["rms_velocity_error"]
    assert m["max_error"] <= 5e-3, m["max_error"]


def test_unstable_gain_is_rejected_naming_key_value_and_bound():
    from baxter_ctc.config import ConfigError

    with pytest.raises(ConfigError, match=r"methods\.kc\.K_p\[1\]: 50 1/s at T = 0\.05 s .* K T < 2"):
        load_experiment("scleronomic", ["methods.kc.K_p=[2.5, 50, 3]"])
    with pytest.raises(ConfigError, match=r"methods\.qp\.k_1: 200 1/s at T = 0\.012 s"):
        load_experiment("scleronomic", ["methods.qp.k_1=200"])
    load_experiment("scleronomic", ["methods.kc.K_p=[2.5, 39, 3]"])  # K T = 1.95: allowed, warned
