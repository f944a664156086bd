"""The three tracking methods of the thesis behind one interface (see :mod:`.base`)."""

from .base import MethodParams, Reference, StepInfo, TrackingMethod, register, registry

__all__ = ["MethodParams", "Reference", "StepInfo", "TrackingMethod", "register", "registry", "make_method"]


def make_method(name: str, task, params, limits, velocity_limits) -> TrackingMethod:
    methods = registry()
    if name not in methods:
        raise ValueError(f"method: expected one of {', '.join(sorted(methods))}, got {name!r}")
    return methods[name](task, params, limits, velocity_limits)
