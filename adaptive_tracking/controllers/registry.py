"""The controller registry: name -> controller class, gains class, default-gain rule.

The commands (`paper`, `run`, `bench`), the scenarios and the studies ask this registry instead
of listing controller names, so a new controller is added here once:

    entry = controllers.registry.get("abttc")
    gains, posture, details = entry.default_gains(control_model, q_rest, theta_k0, theta_d0, dt)
    controller = entry.build(control_model, gains, theta_k0, theta_d0, posture=posture)

`default_gains` is the documented rule of `adaptive_tracking.controllers.default_gains`, imported on first
use (it needs the model layer; the controllers themselves know no Pinocchio).
`with_overrides(gains, {"eta": 400.0}, flag)` replaces named gains, refusing unknown names with
the list of the gains there are.
"""

from __future__ import annotations

import dataclasses
import importlib
from dataclasses import dataclass
from typing import Callable

from adaptive_tracking.controllers.abttc import ABTTC
from adaptive_tracking.controllers.ajac import AJAC
from adaptive_tracking.controllers.base import Controller
from adaptive_tracking.exceptions import GainError, ParameterError
from adaptive_tracking.controllers.gains import ABTTCGains, AJACGains


@dataclass(frozen=True)
class ControllerEntry:
    """One registered controller. `default_rule` is 'module:function' of its default-gain rule,
    a function (control_model, q_rest, theta_k0, theta_d0, dt) -> (gains, posture, details)."""

    name: str
    controller_class: type[Controller]
    gains_class: type
    default_rule: str
    description: str

    def default_gains(self, control_model, q_rest, theta_k0, theta_d0, dt: float = 1e-3, **kwargs):
        """(gains, NullSpacePosture | None, details) of this controller's default-gain rule."""
        module_name, function_name = self.default_rule.split(":")
        rule: Callable = getattr(importlib.import_module(module_name), function_name)
        return rule(control_model, q_rest, theta_k0, theta_d0, dt, **kwargs)

    def build(self, control_model, gains=None, theta_k0=None, theta_d0=None, **kwargs) -> Controller:
        """The controller on `control_model` with these gains and initial estimates."""
        return self.controller_class(control_model, gains, theta_k0, theta_d0, **kwargs)

    def gain_names(self) -> list[str]:
        return [field.name for field in dataclasses.fields(self.gains_class)]


_ENTRIES: dict[str, ControllerEntry] = {
    entry.name: entry
    for entry in (
        ControllerEntry("abttc", ABTTC, ABTTCGains, "adaptive_tracking.controllers.default_gains:abttc_default_gains",
                        "the paper's adaptive backstepping tracking controller"),
        ControllerEntry("ajac", AJAC, AJACGains, "adaptive_tracking.controllers.default_gains:ajac_default_gains",
                        "approximate-Jacobian adaptive controller (Cheah, Liu, Slotine 2006)"),
    )
}


def names() -> tuple[str, ...]:
    """The registered controller names, in registration order."""
    return tuple(_ENTRIES)


def get(name: str) -> ControllerEntry:
    """The entry of `name`, or ParameterError listing the registered names."""
    try:
        return _ENTRIES[name]
    except KeyError:
        raise ParameterError(
            f"unknown controller {name!r}: use one of {', '.join(_ENTRIES)}") from None


def with_overrides(gains, overrides: dict | None, flag: str = "--gains"):
    """`gains` with some entries replaced ({'k': 100.0}); an unknown name is refused naming the
    flag and listing the gains there are (values are validated by the gains dataclass)."""
    if not overrides:
        return gains
    known = [field.name for field in dataclasses.fields(gains)]
    unknown = sorted(set(overrides) - set(known))
    if unknown:
        raise GainError(f"{flag}: unknown gain(s) {', '.join(unknown)}; the gains are {', '.join(known)}")
    return dataclasses.replace(gains, **overrides)
