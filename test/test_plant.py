"""The realistic plant: exact sim-time delays, noise statistics, the seed, the predictor, the guard."""

import math

import numpy as np
import pytest

from baxter_ctc.config import THESIS_Q0, load_experiment
from baxter_ctc.experiment import plant_settings, run_experiment
from baxter_ctc.plant import PRESETS, KinematicArm, Plant, PlantSettings
from baxter_ctc.predictor import StatePredictor
from baxter_ctc.sim import BaxterSim, CommandError, SimSettings

Q0 = np.array(THESIS_Q0)
DT = 0.001


@pytest.fixture(scope="module")
def sim():
    return BaxterSim(SimSettings(), Q0)


def test_a_command_acts_exactly_after_the_command_delay(sim):
    """Sent at step 0 with a 13 ms delay: the servos see zero through step 12 and u from step 13."""
    sim.reset(Q0)
    plant = Plant(sim, PlantSettings(command_delay=0.013), DT)
    u = np.array([0.2, 0, 0, 0, 0, 0, 0])
    plant.send(u)
    for k in range(13):
        assert np.all(sim.command == 0.0), k
        plant.advance(1)
    np.testing.assert_array_equal(sim.command, u)
    assert plant.steps == 13 and plant.arrived == 1


@pytest.mark.parametrize("delay_ms", (7, 10, 20))
def test_a_state_is_delivered_exactly_after_the_state_delay(delay_ms):
    """100 Hz states, d ms late: the state measured at step 10 (q moved by 10 u dt) arrives at
    10 + d; the newest measured at rest before the start is there at once (stamp < 0)."""
    arm = KinematicArm(Q0, [2.0] * 4 + [4.0] * 3, DT)
    plant = Plant(arm, PlantSettings(state_delay=delay_ms * DT, state_rate=100.0), DT)
    u = np.full(7, 0.1)
    plant.send(u)
    history = 10 * math.ceil(delay_ms / 10)
    assert plant.history == history and plant.latest().step == -history
    seen = []
    for k in range(1, 40):
        for s in plant.advance(1):
            seen.append((k, s.step))
            np.testing.assert_allclose(s.q, Q0 + u * max(s.step, 0) * DT, atol=1e-15)
    assert seen == [(j + delay_ms, j) for j in range(-history, 40, 10) if 1 <= j + delay_ms < 40]
    assert seen[0][0] < 10 + delay_ms  # a fresh state at least every 10 ms from the start
    assert plant.latest().step == max(j for _, j in seen)


def test_noise_statistics_over_10000_samples():
    """Mean and standard deviation of the angle and speed noise within 5 % (of sigma) over 1e4 samples."""
    sigma_q, sigma_v = 1e-4, 0.014
    arm = KinematicArm(Q0, [2.0] * 7, DT)
    plant = Plant(
        arm, PlantSettings(state_rate=1000.0, position_noise=sigma_q, velocity_noise=sigma_v, seed=7), DT
    )
    samples = [plant.advance(1)[0] for _ in range(10_000)]
    eq = np.array([s.q for s in samples]) - Q0
    ev = np.array([s.qd for s in samples])
    for e, sigma in ((eq, sigma_q), (ev, sigma_v)):
        assert e.shape == (10_000, 7)
        assert np.all(np.abs(e.mean(axis=0)) <= 0.05 * sigma), e.mean(axis=0)
        assert np.all(np.abs(e.std(axis=0) / sigma - 1.0) <= 0.05), e.std(axis=0)


def test_quantisation_snaps_readings_to_the_encoder_step():
    step = PRESETS["realistic"]["quantisation"]
    arm = KinematicArm(Q0, [2.0] * 7, DT)
    plant = Plant(arm, PlantSettings(state_rate=1000.0, quantisation=step), DT)
    q = plant.advance(1)[0].q
    np.testing.assert_allclose(q / step, np.round(q / step), atol=1e-9)
    assert np.max(np.abs(q - Q0)) <= step / 2 + 1e-15


def test_the_ideal_plant_is_a_pass_through(sim):
    sim.reset(Q0)
    plant = Plant(sim, PlantSettings(), DT)
    assert plant.ideal
    plant.send([0.1] * 7)
    plant.advance(50)
    state = plant.latest()
    np.testing.assert_array_equal(state.q, sim.q)
    assert state.step == 50


def test_a_bad_command_is_refused_when_sent(sim):
    sim.reset(Q0)
    plant = Plant(sim, PlantSettings(command_delay=0.01), DT)
    with pytest.raises(CommandError, match="not finite"):
        plant.send([float("nan")] + [0.0] * 6)
    with pytest.raises(CommandError, match="above its speed limit"):
        plant.send([1e6] + [0.0] * 6)
    plant.advance(20)
    assert plant.arrived == 0 and np.all(sim.command == 0.0)


def test_predictor_matches_the_present_angles_to_1e_9():
    """Known delays (20 ms each way, 100 Hz states), no noise, a perfect velocity-source arm: the
    prediction of theta(now + d_c) equals the arm's angles when the command arrives, to 1e-9."""
    T, d_c, d_s = 0.01, 0.02, 0.02
    arm = KinematicArm(Q0, [2.0] * 4 + [4.0] * 3, DT)
    plant = Plant(arm, PlantSettings(command_delay=d_c, state_delay=d_s, state_rate=100.0), DT)
    pred = StatePredictor(7, d_c)
    rng = np.random.default_rng(1)
    predictions = {}
    worst = 0.0
    for k in range(200):
        now = k * T
        state = plant.latest()
        q_hat = pred.predict(state.q, state.step * DT, now + d_c, T)
        predictions[k + round(d_c / T)] = q_hat
        if k in predictions and k >= round(d_c / T):
            worst = max(worst, float(np.max(np.abs(predictions[k] - arm.q))))
        u = 0.3 * np.sin(0.05 * k + np.arange(7)) + 0.01 * rng.standard_normal(7)
        pred.record(now, u)
        plant.send(u)
        plant.advance(round(T / DT))
    assert len(predictions) == 200
    assert worst <= 1e-9, worst


def test_predictor_with_servo_lag_beats_the_stale_state_on_mujoco(sim):
    """On the MuJoCo arm with a 10 ms servo lag, 10 ms each way: the prediction is at least 10x
    closer to the angles when the command arrives than the 10 ms old state itself."""
    T, d_c, d_s = 0.01, 0.01, 0.01
    s = BaxterSim(SimSettings(servo_lag=0.01), Q0)
    plant = Plant(s, PlantSettings(command_delay=d_c, state_delay=d_s, state_rate=100.0), DT)
    pred = StatePredictor(7, d_c, servo_lag=0.01)
    pending = {}
    worst, stale = 0.0, 0.0
    for k in range(300):
        state = plant.latest()
        q_hat = pred.predict(state.q, state.step * DT, k * T + d_c, T)
        pending[k + 1] = (q_hat, state.q)
        if k in pending and k > 1:
            worst = max(worst, float(np.max(np.abs(pending[k][0] - s.q))))
            stale = max(stale, float(np.max(np.abs(pending[k][1] - s.q))))
        u = 0.2 * np.sin(0.02 * k + np.arange(7))
        pred.record(k * T, u)
        plant.send(u)
        plant.advance(10)
    print(f"\npredictor on MuJoCo: worst {worst:.2e} rad, the stale state's {stale:.2e} rad")
    assert worst * 10 <= stale, (worst, stale)


def _bag(cfg, method="kc", duration=0.5):
    r = run_experiment(cfg, method, duration=duration)
    return np.concatenate([r.series.q, r.series.u], axis=1)


def test_same_seed_identical_runs_other_seed_different():
    base = load_experiment("scleronomic_real")
    a = _bag(base)
    b = _bag(load_experiment("scleronomic_real"))
    c = _bag(load_experiment("scleronomic_real", ["sim.seed=1"]))
    np.testing.assert_array_equal(a, b)
    assert np.max(np.abs(a - c)) > 1e-7


def test_the_realistic_preset_fills_what_the_file_leaves_open():
    cfg = load_experiment("scleronomic_real", ["sim.command_delay=0.02"])
    assert cfg.sim.command_delay == 0.02 and cfg.sim.state_delay == PRESETS["realistic"]["state_delay"]
    ps = plant_settings(cfg)
    assert ps.state_rate == 100.0 and not ps.ideal
    ideal = load_experiment("scleronomic")
    assert plant_settings(ideal).ideal and ideal.sim.servo_lag == 0.0 and ideal.delay_compensation == "off"


@pytest.mark.parametrize(
    "value, ok",
    [("off", "off"), (False, "off"), ("auto", "auto"), (0.02, 0.02), ("of", None), (-0.1, None), (2.0, None)],
)
def test_delay_compensation_setting(value, ok):
    from baxter_ctc.config import ConfigError

    if ok is None:
        with pytest.raises(ConfigError, match="delay_compensation"):
            load_experiment("scleronomic", {"delay_compensation": value})
    else:
        assert load_experiment("scleronomic", {"delay_compensation": value}).delay_compensation == ok


def test_a_delay_between_physics_steps_is_refused(sim):
    with pytest.raises(ValueError, match="sim.command_delay"):
        Plant(sim, PlantSettings(command_delay=0.0105), DT)


# -- the guard that cannot be beaten (issue 10) ------------------------------------------------
NEUTRAL = [0.0, -0.55, 0.0, 0.75, 0.0, 1.26, 0.0]


def _cases():
    for pose in ("thesis", "neutral"):
        for d in (+1, -1):
            yield pose, d, None
            for j in range(7):
                yield pose, d, j


@pytest.mark.parametrize("servo_lag", (0.0, 0.01))
def test_full_speed_toward_every_limit_for_2_s_stays_inside(servo_lag):
    """Every joint alone and all together at their speed limits toward each angle limit, from two
    poses, 2 s each, measured at every physics step: within the limit (1 mrad tolerance; in fact
    none passes it) and at most 1.02 x the speed limit."""
    s = BaxterSim(SimSettings(servo_lag=servo_lag), Q0)
    lim, v = s.limits, s.velocity_limits
    worst_past, worst_speed = -np.inf, 0.0
    for pose, d, j in _cases():
        s.reset(Q0 if pose == "thesis" else NEUTRAL)
        u = d * v if j is None else np.where(np.arange(7) == j, d * v, 0.0)
        s.set_command(u)
        for _ in range(2000):
            s.step(1)
            q = s.q
            worst_past = max(worst_past, float(np.max(np.maximum(q - lim.upper, lim.lower - q))))
            worst_speed = max(worst_speed, float(np.max(np.abs(s.qd) / v)))
    print(
        f"\nservo_lag {servo_lag}: worst past a limit {worst_past * 1e3:.3f} mrad, "
        f"worst speed {worst_speed:.4f} x limit"
    )
    assert worst_past <= 1e-3
    assert worst_speed <= 1.02


def test_a_1e6_command_is_refused_and_the_arm_stays_put(sim):
    sim.reset(Q0)
    for sign in (+1, -1):
        with pytest.raises(CommandError, match="above its speed limit"):
            sim.set_command(np.full(7, sign * 1e6))
    sim.step(2000)
    assert np.max(np.abs(sim.q - Q0)) < 1e-6 and sim.limits.within(sim.q)


def test_a_joint_pushed_past_a_limit_is_driven_back():
    s = BaxterSim(SimSettings(), Q0)
    s.data.qpos[s._qadr[1]] = s.limits.lower[1] - 0.002  # as if another joint's reaction pushed it
    s.set_command(np.zeros(7))
    s.step(300)
    assert s.q[1] >= s.limits.lower[1], s.q[1] - s.limits.lower[1]
    assert math.isfinite(s.q[1])


def test_report_sets_realistic_runs_against_the_robot_tables_only(tmp_path):
    """A scleronomic_real SQP run (alpha = 0.90, Table 4.8's robot column) in the report: the main
    table has the real robot's row with the IAE verdict, and no Gazebo row."""
    from baxter_ctc.experiment import write_run
    from baxter_ctc.report import thesis_matches, write_report

    rows, exact = thesis_matches("scleronomic_real", "sqp", {"alpha": 0.9}, "robot")
    assert exact and [(r["table"], r["setting"]) for r in rows] == [("4.8", "robot")]
    run = tmp_path / "sqp_real"
    write_run(run_experiment(load_experiment("scleronomic_real"), "sqp", duration=1.0), run, plots=False)
    md = write_report([run], tmp_path / "report", maps=False).read_text()
    main = md.split("## Main table")[1].split("## Runs")[0]
    assert "4.8 real robot: SQP alpha=0.9" in main and "Gazebo simulation:" not in main
    assert "realistic plant; IAE below the robot's on every axis" in main


@pytest.mark.parametrize(
    "key, value", [("sim.command_delay", 0.0105), ("sim.state_delay", 0.0004), ("sim.state_rate", 300.0)]
)
def test_plant_timing_between_physics_steps_is_a_one_line_config_error(key, value):
    from baxter_ctc.config import ConfigError

    with pytest.raises(ConfigError, match=key.replace(".", r"\.") + ".*whole number of physics steps"):
        load_experiment("scleronomic_real", [f"{key}={value}"])


def _chatter(cfg, method: str, duration: float) -> float:
    u = run_experiment(cfg, method, duration=duration).series.u[:-1]
    return float(np.sqrt(np.mean(np.diff(u, axis=0) ** 2)))


def test_noise_does_not_turn_into_command_chatter():
    """SQP (the dead-beat method, the most exposed) on scleronomic_real for 3 s: the RMS change of
    the command per period with the preset's noise is at most 3x the noise-free run's, and the
    filter is what keeps it there: without it the noise adds at least twice what it adds with it.
    (Measured after the manipulability objective of issue 8: 2.83e-3 with the filter, 2.77e-3
    without noise, 8.90e-3 without the filter; before that objective the unfiltered run was
    over 10x the noise-free one.)"""
    quiet = ["sim.position_noise=0", "sim.velocity_noise=0", "sim.quantisation=0"]
    noisy = _chatter(load_experiment("scleronomic_real"), "sqp", 3.0)
    clean = _chatter(load_experiment("scleronomic_real", quiet), "sqp", 3.0)
    raw = _chatter(load_experiment("scleronomic_real", ["state_filter_time=0"]), "sqp", 3.0)
    print(f"\nSQP chatter: noise {noisy:.3e}, no noise {clean:.3e}, noise without the filter {raw:.3e} rad/s")
    assert noisy <= 3.0 * clean
    assert raw - clean > 2.0 * (noisy - clean) and raw > 2.0 * clean


def test_rheonomic_qp_does_not_chatter_through_the_singular_start():
    """QP on rheonomic_real for 2 s, through theta_3 = pi/2 (w_b = 0 at 0.5-0.65 s): with the
    preset's noise the command's RMS change per period is at most 1.5x the noise-free run's.
    (Measured: 1.00x, 3.04e-3 rad/s both; with the exact w_b Hessian, whose eigenvalues reach
    2e7 at that kink, 8.56e-3 against 3.64e-3, 2.35x; 16e-3 against 3.9e-3 over 0.5-1 s.)"""
    quiet = ["sim.position_noise=0", "sim.velocity_noise=0", "sim.quantisation=0"]
    noisy = _chatter(load_experiment("rheonomic_real"), "qp", 2.0)
    clean = _chatter(load_experiment("rheonomic_real", quiet), "qp", 2.0)
    print(f"\nrheonomic QP chatter: noise {noisy:.3e}, no noise {clean:.3e} rad/s")
    assert noisy <= 1.5 * clean


def _steady_rms(cfg, method: str, duration: float, after: float = 1.0) -> float:
    """3-D RMS tracking error of the true arm (mm) after the start transient."""
    r = run_experiment(cfg, method, duration=duration)
    e = np.asarray(r.derived["e"])[r.series.t > after]
    return 1e3 * float(np.sqrt(np.mean(np.sum(e**2, axis=1))))


SQP_DELAY_XFAIL = pytest.mark.xfail(
    strict=True,
    reason="SQP, 6 s: 0.0128 mm with compensation, 0.0197 without (1.55x); its error without any "
    "delay is 0.0093 mm, so even a perfect predictor reaches only 2.1x (issue 13 stays open)",
)


@pytest.mark.parametrize("method", ["kc", "qp", pytest.param("sqp", marks=SQP_DELAY_XFAIL)])
def test_compensation_halves_the_error_of_a_20_ms_delay_each_way(method):
    """scleronomic_real, 20 ms each way, noise off, 6 s: after the first second (the dead time's
    start, when the arm cannot move while the trajectory starts at speed, is the same with and
    without) the RMS error with compensation is at most half of that without. Measured over
    10 s: KC 0.0138 / 0.0293 mm (2.13x), QP 0.0158 / 0.0423 (2.67x). With noise, or over the
    whole run (the start included), or on rheonomic_real, the ratio is below 2 (README)."""
    sets = ["sim.command_delay=0.02", "sim.state_delay=0.02", "sim.position_noise=0"]
    sets += ["sim.velocity_noise=0", "sim.quantisation=0"]
    on = _steady_rms(load_experiment("scleronomic_real", sets), method, 6.0)
    off = _steady_rms(load_experiment("scleronomic_real", sets + ["delay_compensation=off"]), method, 6.0)
    print(f"\n{method}: RMS after 1 s with compensation {on:.4f} mm, without {off:.4f} mm ({off / on:.2f}x)")
    assert 2.0 * on <= off


QUIET_20_MS = ["sim.command_delay=0.02", "sim.state_delay=0.02", "sim.position_noise=0"]
QUIET_20_MS += ["sim.velocity_noise=0", "sim.quantisation=0"]


@pytest.mark.parametrize("method", ["kc", "qp", "sqp"])
def test_compensation_halves_the_whole_runs_error_start_included(method):
    """scleronomic_real, 20 ms each way, noise off, 6 s, the start included: with compensation the
    first commands go out 20 ms before t = 0 (Controller.lead_time), so the arm no longer stands
    still while the trajectory starts at speed. Measured: KC 0.0232 / 0.0900 mm (3.9x), QP 0.0525
    / 0.1315 (2.5x), SQP 0.0260 / 0.0843 (3.2x); without the lead-in the ratio was 1.44-1.71."""
    on = _steady_rms(load_experiment("scleronomic_real", QUIET_20_MS), method, 6.0, after=-1.0)
    off_cfg = load_experiment("scleronomic_real", QUIET_20_MS + ["delay_compensation=off"])
    off = _steady_rms(off_cfg, method, 6.0, after=-1.0)
    print(f"\n{method}: whole-run RMS with compensation {on:.4f} mm, without {off:.4f} mm ({off / on:.2f}x)")
    assert 2.0 * on <= off


@pytest.mark.parametrize(("delay", "lead", "first_planned"), [(0.02, 0.02, 0.0), (0.015, 0.02, 0.005)])
def test_the_first_command_is_planned_to_act_at_t_0(delay, lead, first_planned):
    """The controller steps ceil(d_c / T) periods before t = 0; a command that would act before
    t = 0 is a hold (zero, the trajectory not started), the first other one is planned for the
    time it acts, d_c after its issue, within a period of t = 0."""
    from baxter_ctc.controller import Controller

    cfg = load_experiment("scleronomic_real", [f"sim.command_delay={delay}", "sim.state_delay=0.01"])
    ctrl = Controller(cfg, "kc")
    assert ctrl.lead_time() == pytest.approx(lead)
    ctrl.start(Q0)
    outs = [ctrl.step(Q0, now - 0.01, now=now) for now in (-0.02, -0.01)]
    held = [o for o in outs if o.info.status == "lead-in"]
    moving = [o for o in outs if o.info.status != "lead-in"]
    assert all(not np.any(o.u) for o in held) and len(held) == (1 if first_planned else 0)
    assert moving[0].t == pytest.approx(first_planned) and np.any(moving[0].u)
    off = Controller(load_experiment("scleronomic_real", ["delay_compensation=off"]), "kc")
    assert off.lead_time() == 0.0  # nothing is known of the delay: no lead
    assert Controller(load_experiment("scleronomic"), "kc").lead_time() == 0.0  # the ideal plant


def test_the_anchor_at_rest_keeps_every_seed_accurate():
    """scleronomic_real KC, 8 s, seeds 0-3: the 3-D RMS error of the true arm is at most 0.06 mm
    for each seed. The controller anchors the trajectory on the mean of 1 s of readings at rest
    (anchor_rest_time); anchored on its first noisy reading, the trajectory was offset by up to
    0.30 mm for the whole run (seed 3, 40 s: 0.306 mm RMS; 0.036 mm at the true pose)."""
    rms = []
    for seed in range(4):
        r = run_experiment(load_experiment("scleronomic_real", [f"sim.seed={seed}"]), "kc", duration=8.0)
        rms.append(r.metrics["rms_error"] * 1e3)
    print(f"\n3-D RMS per seed: {np.round(rms, 4)} mm")
    assert max(rms) <= 0.06


def test_the_constraint_drift_counts_from_the_rest_mean_too():
    """scleronomic_real KC with constraint feedback (k_c = 2), 8 s, seeds 0-3: the true arm's
    max drift stays at most 0.015 mm. The controller's drift estimate starts from the same rest
    mean as the trajectory; counted from the first noisy reading, the feedback held the
    constraint at that reading's offset (40 s: up to 0.049 mm; 0.006-0.011 mm from the mean)."""
    drift = []
    for seed in range(4):
        sets = [f"sim.seed={seed}", "constraints.0.feedback_gain=2"]
        r = run_experiment(load_experiment("scleronomic_real", sets), "kc", duration=8.0)
        drift.append(r.metrics["constraint"]["max_drift"] * 1e3)
    print(f"\nmax drift per seed: {np.round(drift, 4)} mm")
    assert max(drift) <= 0.015
