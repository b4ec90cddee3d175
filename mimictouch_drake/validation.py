"""The checks every configuration section uses, and the one error they raise.

Each config dataclass (the scenario's sections, and the configs beside their systems, such as
`TactileSensorConfig`) validates itself with these, so a bad value is reported as
`section.field: what was expected, what was given`.
"""

import math
from collections.abc import Sequence


class ScenarioError(ValueError):
    """A scenario field is missing, unknown, of the wrong type or out of range."""


def require(condition: bool, name: str, message: str) -> None:
    """Raises ScenarioError("name: message") unless `condition`."""
    if not condition:
        raise ScenarioError(f"{name}: {message}")


def require_vector(value: Sequence[float], size: int, name: str) -> None:
    """`value` holds exactly `size` finite numbers."""
    require(len(value) == size, name, f"expected {size} numbers, got {len(value)}")
    require(all(math.isfinite(x) for x in value), name, "every entry must be finite")


def require_positive(config: object, keys: Sequence[str], name: str) -> None:
    """Each of `config`'s fields `keys` is a finite number > 0."""
    for key in keys:
        value = getattr(config, key)
        require(math.isfinite(value) and value > 0, f"{name}.{key}", f"must be > 0, got {value}")



def RequirePolicyRate(system: str, demo_rate_hz: float, rate: float, *, learned: str,
                      fix: str) -> None:
    """A policy runs at `rate` Hz on what was learned from `demo_rate_hz` Hz demonstrations (each
    action one 1/demo_rate_hz s step): ValueError unless `rate` > 0 and the two agree. `learned`
    and `fix` phrase the message ("the library holds", "build the library from")."""
    if not rate > 0:
        raise ValueError(f"{system}: rate must be > 0 Hz, got {rate}")
    if abs(demo_rate_hz - rate) > 1e-9 * rate:
        raise ValueError(f"{system}: {learned} {demo_rate_hz:g} Hz demonstrations (each action "
                         f"one 1/{demo_rate_hz:g} s step) and the policy runs at {rate:g} Hz: "
                         f"its actions would be replayed {rate / demo_rate_hz:g} times as fast; "
                         f"{fix} {rate:g} Hz demonstrations")
