"""Gains for the rate: the feedback, soft start and servo feed-forward a run uses at its period.

The thesis states each method's gains for its own period (KC and SQP at T = 0.05 s, QP at
0.012 s). Profile ``thesis`` keeps them, following T by each method's per-period rule, so a
thesis run is unchanged to the bit. At 500 Hz and 1 kHz that rule closes only K_p T = 0.125-0.19
(KC) or k_1 T = 0.072 (QP) of the tracking error per period, and the arm trails by many periods.

Profile ``rate`` sets the loop by the period instead:

* the feedback closes the fraction c = ``feedback_fraction`` of the tracking error each period:
  K_p = k_1 = c / T, and SQP's prediction keeps 1 - c of it (``settle_time`` T / c);
* the secondary objective ramps in over ``ramp_time`` (no null-space velocity step from rest);
* the servo feed-forward runs with gain ``servo_feedforward`` (the sim's modelled servos).

Why c = 1/2 and not the peers' dead-beat c = 1: a joint state one period old, as between nodes
in realtime, turns the loop into e_k+1 = e_k - c e_k-1, whose poles have modulus sqrt(c). At c = 1
that is the edge of stability, and the servos' own lag pushes it over. Measured in lockstep at
2 ms (KC, 2 s, states 0-3 periods late): c = 1 diverges at one period (4.6 mm RMS within 1 s);
c = 1/2 tracks within 0.50, 1.13 and 4.86 um at 0-2 periods and diverges at 3; the thesis rule
stays at 17-26 um whatever the delay. A lower c buys margin for a longer delay (c = 1/3: 0.73 to
6.2 um up to 3 periods) at the price of lag.

Profile ``auto``, the default, is ``rate`` when T is shorter than the period the method's gains
are stated for (its thesis T, or its default T for a method the thesis does not have) and
``thesis`` otherwise: the thesis' runs keep the thesis' gains (the README's results table), while
100 Hz, 500 Hz and 1 kHz get gains for their rate, in the batch, the nodes and the launcher alike.
The realistic-plant experiments and ``config/real_baxter.yaml`` ask for ``thesis``: they are the
thesis' robot gains, and the rate profile's feed-forward models the sim's servos, not the robot's.
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from .schema import ConfigError, setting

if TYPE_CHECKING:
    from .config import ExperimentConfig

PROFILES = ("thesis", "rate", "auto")


@dataclass
class TuningSection:
    """The experiment's ``tuning:`` (module notes)."""

    profile: str = setting(
        "auto",
        doc="thesis: each method's gains as stated, following T by its per-period rule (the "
        "thesis' values at the thesis' T); rate: the gains below for the period run; auto: rate "
        "when T is shorter than the period the method's gains are stated for, else thesis",
        choices=PROFILES,
    )
    feedback_fraction: float = setting(
        0.5,
        doc="c: rate profile, the share of the tracking error the feedback closes each period "
        "(K_p = k_1 = c / T; SQP keeps 1 - c); 1 is dead-beat, which rings with a period of delay",
        lo=0.0,
        lo_open=True,
        hi=1.0,
    )
    ramp_time: float = setting(
        1.0,
        doc="rate profile: manipulability.ramp_time, the soft start of the secondary objective",
        unit="s",
        lo=0.0,
        hi=60.0,
    )
    servo_feedforward: float = setting(
        1.0,
        doc="rate profile: servo_feedforward, the gain of the servo feed-forward (0 for servos "
        "the sim does not model)",
        lo=0.0,
        hi=2.0,
    )


def stated_period(method: str) -> float:
    """The period a method's gains are stated for: its thesis T, or its default T."""
    from .methods import registry

    return registry()[method].reference_T()


def rate_profile_applies(profile: str, method: str, T: float) -> bool:
    """Whether ``profile`` means the rate profile for ``method`` at period T."""
    if profile == "auto":
        return T < stated_period(method) * (1.0 - 1e-9)
    return profile == "rate"


def rate_method_settings(method: str, T: float, fraction: float) -> dict[str, Any]:
    """The method's feedback settings that close ``fraction`` of the error per period at T."""
    from .methods import registry

    return registry()[method].rate_settings(T, fraction)


def tuned_params(cfg: ExperimentConfig, method: str, params: Any) -> Any:
    """``params`` (the method's settings) with the rate profile's feedback, if it applies."""
    t = cfg.tuning
    if not rate_profile_applies(t.profile, method, params.T):
        return params
    return dataclasses.replace(params, **rate_method_settings(method, params.T, t.feedback_fraction))


def tuned(cfg: ExperimentConfig, method: str) -> ExperimentConfig:
    """The experiment as ``method`` runs it: ``cfg`` itself under the thesis profile, else a copy
    whose method settings, soft start and servo feed-forward are the rate profile's.

    A setting the profile replaces, given a value other than its default, is a ConfigError naming
    it: it would otherwise be silently ignored."""
    replaced = _replaced_settings(cfg, method)
    if not replaced:
        return cfg
    for key, (value, default) in replaced.items():
        if value != default:
            raise ConfigError(
                f"{key}: {value} is replaced by tuning.profile {cfg.tuning.profile} at "
                f"T = {cfg.method_params(method).T:g} s (the rate profile: tuning.feedback_fraction, "
                "tuning.ramp_time, tuning.servo_feedforward); set those, or tuning.profile: thesis "
                "to use this value"
            )
    out = copy.copy(cfg)
    out.methods = {**cfg.methods, method: tuned_params(cfg, method, cfg.method_params(method))}
    out.manipulability = dataclasses.replace(cfg.manipulability, ramp_time=cfg.tuning.ramp_time)
    out.servo_feedforward = cfg.tuning.servo_feedforward
    return out


def owned_keys(cfg: ExperimentConfig, method: str) -> set[str]:
    """The dotted settings the rate profile sets for ``method`` (empty under the thesis profile):
    a live change of one of them would not act, so the node refuses it."""
    return set(_replaced_settings(cfg, method))


def _replaced_settings(cfg: ExperimentConfig, method: str) -> dict[str, tuple[Any, Any]]:
    """Each setting the rate profile replaces for ``method``: key -> (value given, schema default);
    empty when the profile does not apply."""
    params = cfg.method_params(method)
    if not rate_profile_applies(cfg.tuning.profile, method, params.T):
        return {}
    method_defaults = type(params)()
    out = {
        f"methods.{method}.{k}": (getattr(params, k), getattr(method_defaults, k))
        for k in rate_method_settings(method, params.T, 1.0)
    }
    out["manipulability.ramp_time"] = (cfg.manipulability.ramp_time, type(cfg.manipulability)().ramp_time)
    top = {f.name: f.default for f in dataclasses.fields(cfg)}
    out["servo_feedforward"] = (cfg.servo_feedforward, top["servo_feedforward"])
    return out
