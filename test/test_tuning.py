"""The tuning profiles (baxter_ctc.tuning): the thesis' gains at the thesis' T, gains for the rate
elsewhere, checked on the settings and on real lockstep runs of MuJoCo."""

from __future__ import annotations

import pytest

from baxter_ctc.config import ConfigError, load_experiment
from baxter_ctc.controller import Controller
from baxter_ctc.experiment import run_experiment
from baxter_ctc.methods import registry
from baxter_ctc.tuning import owned_keys, rate_profile_applies, stated_period, tuned

FAST = 0.002


def _cfg(method: str, T: float | None, *extra: str):
    sets = [f"methods.{method}.T={T}"] if T is not None else []
    return load_experiment("scleronomic", [*sets, "robot.max_acceleration=null", *extra])


def _loop_fraction(ctrl: Controller) -> float:
    """The share of the tracking error the method's feedback closes each period."""
    p, T = ctrl.method.params, ctrl.T
    if ctrl.method_name == "sqp":
        return min(1.0, T / p.settle_time) if p.settle_time > 0 else 1.0
    gain = p.k_1 if ctrl.method_name == "qp" else min(p.K_p)
    period = getattr(p, "gain_period", 0.0)
    return gain * (period if period > 0 else T)


@pytest.mark.parametrize("method", ["kc", "qp", "sqp", "dls"])
def test_auto_keeps_the_thesis_settings_at_the_stated_period(method: str) -> None:
    """At the period a method's gains are stated for, ``auto`` is the experiment itself: the
    README's results table cannot move."""
    cfg = _cfg(method, None)
    assert cfg.tuning.profile == "auto"
    assert cfg.method_params(method).T == pytest.approx(stated_period(method))
    assert tuned(cfg, method) is cfg
    assert not owned_keys(cfg, method)


@pytest.mark.parametrize("method", ["kc", "qp", "sqp", "dls"])
@pytest.mark.parametrize("T", [0.01, 0.002, 0.001])
def test_auto_at_a_faster_rate_closes_half_the_error_each_period(method: str, T: float) -> None:
    ctrl = Controller(_cfg(method, T), method)
    assert _loop_fraction(ctrl) == pytest.approx(0.5, rel=1e-12)
    assert ctrl.cfg.manipulability.ramp_time == 1.0
    assert ctrl.cfg.servo_feedforward == 1.0
    thesis = Controller(_cfg(method, T, "tuning.profile=thesis"), method)
    assert thesis.cfg.manipulability.ramp_time == 0.0 and thesis.cfg.servo_feedforward == 0.0
    if method != "sqp":  # SQP's stated tau_e = 20 ms keeps 0.9 at 2 ms: slower, not faster
        assert _loop_fraction(thesis) < 0.2


def test_the_fraction_and_the_profile_are_validated_by_name() -> None:
    for bad in ("0", "1.5", "-0.1"):
        with pytest.raises(ConfigError, match="tuning.feedback_fraction"):
            _cfg("kc", FAST, f"tuning.feedback_fraction={bad}")
    with pytest.raises(ConfigError, match="tuning.profile"):
        _cfg("kc", FAST, "tuning.profile=fast")
    with pytest.raises(ConfigError, match="tuning.profil"):
        _cfg("kc", FAST, "tuning.profil=rate")


@pytest.mark.parametrize(
    "key", ["manipulability.ramp_time=0.3", "servo_feedforward=0.5", "methods.kc.K_p=[5,5,5]"]
)
def test_a_setting_the_rate_profile_replaces_is_refused_not_ignored(key: str) -> None:
    """At 2 ms under auto these would be replaced without a word; the error names the key."""
    with pytest.raises(ConfigError, match=key.split("=")[0].replace(".", r"\.")):
        Controller(_cfg("kc", FAST, key), "kc")
    Controller(_cfg("kc", FAST, key, "tuning.profile=thesis"), "kc")  # kept as given
    Controller(_cfg("kc", None, key), "kc")  # at the thesis' T auto is thesis


def test_the_rate_profile_owns_the_gains_it_sets() -> None:
    """Under the rate profile a live change of K_p would not act, so the node refuses it by these keys."""
    cfg = _cfg("kc", FAST)
    assert owned_keys(cfg, "kc") == {
        "methods.kc.K_p",
        "methods.kc.gain_period",
        "manipulability.ramp_time",
        "servo_feedforward",
    }
    assert "methods.sqp.settle_time" in owned_keys(_cfg("sqp", FAST), "sqp")
    assert rate_profile_applies("rate", "kc", 0.05) and not rate_profile_applies("thesis", "kc", FAST)


def test_a_live_update_keeps_the_profiles_gains() -> None:
    ctrl = Controller(_cfg("kc", FAST), "kc")
    changed = load_experiment("scleronomic", ["methods.kc.T=0.002", "methods.kc.k_b=0.7"])
    ctrl.update_method_params(changed.method_params("kc"))
    assert ctrl.method.params.k_b == 0.7
    assert _loop_fraction(ctrl) == pytest.approx(0.5)


@pytest.mark.parametrize("method", ["kc", "qp"])
def test_the_rate_profile_tracks_far_closer_at_2_ms(method: str) -> None:
    """1 s at 2 ms in lockstep: the thesis' per-period gains trail the path; the rate profile does
    not (measured over 10 s: KC 7.7 -> 0.28 um, QP 7.7 -> 0.27 um, constraint 71-73 -> 0.7-0.9 um/s)."""
    rms = {}
    for profile in ("thesis", "auto"):
        r = run_experiment(_cfg(method, FAST, f"tuning.profile={profile}"), method, duration=1.0)
        rms[profile] = (r.metrics["rms_error"], r.metrics["constraint"]["rms_velocity_error"])
    print(f"\n{method}: thesis {rms['thesis']}, auto {rms['auto']}")
    assert rms["auto"][0] < 0.2 * rms["thesis"][0]
    assert rms["auto"][1] < 0.2 * rms["thesis"][1]


def test_dead_beat_diverges_with_one_period_of_delay_and_one_half_holds() -> None:
    """Why c = 1/2: joint states one period late (sim.state_delay = T), KC at 2 ms for 0.5 s.
    Measured over 1 s: c = 1 reached 4.6 mm RMS, c = 1/2 1.5 um (0.52 um without the delay)."""
    rms = {}
    for c in ("1", "0.5"):
        cfg = _cfg(
            "kc", FAST, "tuning.profile=rate", f"tuning.feedback_fraction={c}", f"sim.state_delay={FAST}"
        )
        rms[c] = run_experiment(cfg, "kc", duration=0.5).metrics["rms_error"]
    print(f"\nRMS with one period of delay: c = 1 {rms['1'] * 1e6:.1f} um, c = 1/2 {rms['0.5'] * 1e6:.2f} um")
    assert rms["0.5"] < 5e-6
    assert rms["1"] > 20 * rms["0.5"]


def test_every_method_declares_its_rate_settings() -> None:
    """A registered method without feedback settings for the rate profile would silently keep the
    thesis' gains at 1 kHz."""
    for name, cls in registry().items():
        assert cls.rate_settings(FAST, 0.5), name
