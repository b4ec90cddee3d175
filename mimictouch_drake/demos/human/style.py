"""How one simulated human demonstration goes: its kind (nominal, sub-optimal, or one of two ways of
failing) and its manner (speed, tilt, approach, hesitations), drawn from the demo's seed."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

NOMINAL, SUBOPTIMAL, CARELESS, QUITTER = range(4)
KIND_NAMES = ("nominal", "suboptimal", "careless", "quitter")
# The kinds meant to fail: careless skips the sliding and straightens where it touched; quitter
# gives up after a short slide.
FAILING_KINDS = (CARELESS, QUITTER)


@dataclass
class HumanStyle:
    """One demonstration's manner, drawn from its seed (`draw_style`)."""

    kind: int = NOMINAL
    speed: float = 1.0  # scales every speed
    tilt: float = np.radians(15.0)  # rad, how far the peg is tilted before touching the rim
    gap: float = 0.005  # m, how far outside the seen rim the lowest edge first comes down
    azimuth_noise: float = 0.0  # rad, of the slide direction
    hesitations: tuple = (0.0, 0.0, 0.0)  # s, pauses after reach, after touch, before pushing
    detour: tuple = (0.0, 0.0)  # m, a wandering waypoint during the first 1 s of the reach
    give_up_travel: float = 0.05  # m of sliding without a drop before giving up


def draw_kind(rng: np.random.Generator, *, failure_share: float, suboptimal_share: float) -> int:
    """A failing kind (careless or quitter, equally often) with probability `failure_share`, a
    sub-optimal one with `suboptimal_share`, nominal otherwise."""
    r = rng.uniform()
    if r < failure_share:
        return CARELESS if rng.uniform() < 0.5 else QUITTER
    if r < failure_share + suboptimal_share:
        return SUBOPTIMAL
    return NOMINAL


def draw_style(rng: np.random.Generator, kind: int) -> HumanStyle:
    style = HumanStyle(kind=kind, speed=rng.uniform(0.7, 0.95), tilt=np.radians(rng.uniform(12, 20)),
                       gap=rng.uniform(0.003, 0.007), azimuth_noise=np.radians(rng.normal(0, 10)),
                       hesitations=tuple(rng.uniform(0.0, 0.25, 3) * (rng.uniform(size=3) < 0.5)))
    if kind == SUBOPTIMAL:
        # Unnecessary motions that still finish in time (the paper's sub-optimal demos): a
        # wandering detour on the way, a little slower, longer pauses.
        style.speed *= rng.uniform(0.9, 1.0)
        style.detour = tuple(rng.uniform(-0.04, 0.04, 2))
        style.hesitations = tuple(h + rng.uniform(0.0, 0.15) for h in style.hesitations)
    elif kind == QUITTER:
        style.give_up_travel = rng.uniform(0.005, 0.012)
    return style
