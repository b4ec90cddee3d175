"""The LCM bus and the clock that stamps messages on it."""

from __future__ import annotations

import time

from pydrake.lcm import DrakeLcm
from pydrake.systems.framework import Context

CLOCKS = ("wall", "simulation")


def MakeLcm(url: str) -> DrakeLcm:
    """A DrakeLcm on `url` ("memq://" in-process; "udpm://239.255.76.67:7667?ttl=0" this host)."""
    try:
        return DrakeLcm(url)
    except RuntimeError as e:
        raise RuntimeError(f"hardware.lcm_url: could not open LCM on '{url}' ({e}); check the "
                           "URL and that the network interface allows multicast "
                           "(e.g. `sudo ip route add 224.0.0.0/4 dev lo` for ttl=0)") from None


def NowMicros(clock: str, context: Context) -> int:
    """The time stamp of a message sent now: microseconds since the epoch on the "wall" clock
    (what Drake's Franka driver compares with its own clock) or of the diagram's time on the
    "simulation" clock."""
    if clock == "wall":
        return time.time_ns() // 1000
    if clock == "simulation":
        return int(round(context.get_time() * 1e6))
    raise ValueError(f"clock: expected one of {list(CLOCKS)}, got '{clock}'")
