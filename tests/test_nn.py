"""The shared building blocks: the GRU step and the MLP give the same values with and without
autograd (without it they compute in place), and never write into their inputs."""

from __future__ import annotations

import pytest
import torch

from t2fpv_bench.nn import MLP, gru_gates


def _gates_inputs(seed: int = 0):
    gen = torch.Generator().manual_seed(seed)
    cell = torch.nn.GRUCell(24, 16)
    x, h = torch.randn(37, 24, generator=gen), torch.randn(37, 16, generator=gen)
    return cell, x, h


def test_gru_gates_is_a_gru_cell_step() -> None:
    cell, x, h = _gates_inputs()
    gi = torch.nn.functional.linear(x, cell.weight_ih, cell.bias_ih)
    with torch.no_grad():
        torch.testing.assert_close(gru_gates(gi, h, cell.weight_hh, cell.bias_hh), cell(x, h),
                                   rtol=1e-6, atol=1e-6)


def test_gru_gates_in_place_path_is_the_autograd_path() -> None:
    """Bit-identical with and without autograd, with ``gh`` given or computed; the in-place
    path leaves ``gi`` and ``h`` alone (catches r and z swapped in the fused sum, a gate read
    from the wrong slice, or a write into an input)."""
    cell, x, h = _gates_inputs(1)
    gi = torch.nn.functional.linear(x, cell.weight_ih, cell.bias_ih).detach()
    gh = torch.nn.functional.linear(h, cell.weight_hh, cell.bias_hh).detach()
    tracked = gru_gates(gi.requires_grad_(), h, cell.weight_hh, cell.bias_hh)
    assert tracked.requires_grad
    gi = gi.detach()
    gi_before, h_before = gi.clone(), h.clone()
    with torch.no_grad():
        fast = gru_gates(gi, h, cell.weight_hh, cell.bias_hh)
        given = gru_gates(gi, h, None, None, gh=gh.clone())
    assert torch.equal(fast, tracked.detach()) and torch.equal(given, fast)
    assert torch.equal(gi, gi_before) and torch.equal(h, h_before)


@pytest.mark.parametrize("activation, layer_norm", [("leaky_relu", True), ("leaky_relu", False),
                                                    ("relu", True)])
def test_mlp_in_place_activations(activation: str, layer_norm: bool) -> None:
    """Without autograd the activations run in place: the same values, and ``after_first``
    never writes into the tensor it is given, even when an activation follows the first layer
    directly (``layer_norm=False``)."""
    torch.manual_seed(0)
    mlp = MLP([6, 12, 12, 3], activation, layer_norm)
    x = torch.randn(9, 6)
    pre = mlp.first(x).detach()
    tracked, tracked_rest = mlp(x), mlp.after_first(pre)
    before = pre.clone()
    with torch.no_grad():
        fast, fast_rest = mlp(x), mlp.after_first(pre)
    assert torch.equal(fast, tracked.detach()) and torch.equal(fast_rest, tracked_rest.detach())
    assert torch.equal(pre, before)
