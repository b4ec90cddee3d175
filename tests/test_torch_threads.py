"""Simulation work runs torch at one thread and gives the caller its thread count back."""

from __future__ import annotations

import pytest
import torch

from mimictouch_drake.torch_threads import OneTorchThread


def test_one_torch_thread_inside_the_block_and_the_count_restored_after_an_error():
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        with pytest.raises(RuntimeError, match="inside"):
            with OneTorchThread():
                assert torch.get_num_threads() == 1
                raise RuntimeError("inside")
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)
