"""Torch's intra-op threads for simulation work: one.

A policy step evaluates small networks (the encoders, the residual's actor) on one frame; more
than one torch thread buys nothing there, and on a loaded 2-core machine OpenMP's threads wait for
each other whenever one of them is not scheduled (measured: a SAC update took 48 ms at one thread
and 827 ms at two; a serial kNN rollout several times its usual time). Worker processes set one
thread for good; `OneTorchThread` does it for a block in the calling process and restores the
count afterwards.
"""

from __future__ import annotations

import sys
from collections.abc import Iterator
from contextlib import contextmanager


@contextmanager
def OneTorchThread() -> Iterator[None]:
    """Torch at one thread inside the block (nothing to do when torch is not imported)."""
    torch = sys.modules.get("torch")
    if torch is None:
        yield
        return
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)
