"""Shared neural-network building blocks of the built-in models (SGNet, CoFE, VRNN).

:class:`MLP` is the reference's multi-layer perceptron: ``Linear`` layers, each but the last
followed by an optional ``LayerNorm`` and an activation; the last ``Linear`` is left linear unless
``last_activation`` is set (SGNet's single-layer ``Linear + LayerNorm + ReLU`` blocks).

:func:`gru_gates` is one step of a ``torch.nn.GRUCell`` given the input-side gate
pre-activations, so a caller can compute the input projection once for many steps (or split it
over the parts of a concatenated input) instead of concatenating tensors inside a loop.

Without autograd (``torch.no_grad``/``torch.inference_mode``, or inputs that need no gradient)
both run their elementwise steps in place on the fresh tensors they create, fewer passes over
memory and fewer allocations, with the same arithmetic (the same operations on the same operands
in the same order, so bit-identical results); with autograd they run the plain out-of-place ops.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor, nn

ACTIVATIONS = {"relu": nn.ReLU, "leaky_relu": nn.LeakyReLU}


class MLP(nn.Sequential):
    """``Linear`` [+ ``LayerNorm``] + activation stack over ``sizes`` (in, hidden..., out).

    With ``activation="leaky_relu"`` (slope 0.01) and ``layer_norm=True`` it is the MLP of the
    reference's VRNN and CoFE; ``MLP([a, b], "relu", layer_norm, last_activation=True)`` is
    one of SGNet's ``Linear + LayerNorm + ReLU`` blocks.
    """

    def __init__(
        self,
        sizes: Sequence[int],
        activation: str = "leaky_relu",
        layer_norm: bool = True,
        last_activation: bool = False,
    ) -> None:
        if len(sizes) < 2:
            raise ValueError(f"an MLP needs at least an input and an output size, got {sizes}")
        if activation not in ACTIVATIONS:
            raise ValueError(f"unknown activation {activation!r}: expected one of "
                             f"{sorted(ACTIVATIONS)}")
        layers: list[nn.Module] = []
        n = len(sizes) - 1
        for i in range(n):
            layers.append(nn.Linear(int(sizes[i]), int(sizes[i + 1])))
            if i < n - 1 or last_activation:
                if layer_norm:
                    layers.append(nn.LayerNorm(int(sizes[i + 1])))
                layers.append(ACTIVATIONS[activation]())
        super().__init__(*layers)

    def forward(self, x: Tensor) -> Tensor:
        return run_layers(list(self), x, self.first.weight)

    @property
    def first(self) -> nn.Linear:
        """The first ``Linear`` layer."""
        return self[0]

    def first_partial(self, x: Tensor, start: int, stop: int, bias: bool) -> Tensor:
        """First layer's contribution of input columns ``start:stop`` (plus its bias if asked).

        ``sum`` of the partials over a split of the input equals ``self.first(cat(parts))``.
        """
        w = self.first.weight[:, start:stop]
        if bias:
            return torch.nn.functional.linear(x, w, self.first.bias)
        return x @ w.t()

    def after_first(self, pre: Tensor) -> Tensor:
        """Run every layer after the first ``Linear`` on its output ``pre``."""
        return run_layers(list(self)[1:], pre, self.first.weight)


def run_layers(layers: list[nn.Module], x: Tensor, weight: Tensor) -> Tensor:
    """``x`` through ``layers``; without autograd an activation runs in place on the fresh
    output of the layer before it (never on ``x`` itself)."""
    if tracks_grad(x, weight):
        for layer in layers:
            x = layer(x)
        return x
    fresh = False
    for layer in layers:
        if fresh and isinstance(layer, nn.LeakyReLU):
            x = torch.nn.functional.leaky_relu_(x, layer.negative_slope)
        elif fresh and isinstance(layer, nn.ReLU):
            x = x.relu_()
        else:
            x, fresh = layer(x), True
    return x


def gru_gates(gi: Tensor, h: Tensor, weight_hh: Tensor | None, bias_hh: Tensor | None,
              gh: Tensor | None = None) -> Tensor:
    """One ``GRUCell`` step from the input gate pre-activations ``gi`` = W_ih x + b_ih.

    Same gate layout (r, z, n) and arithmetic as ``torch.nn.GRUCell``; ``gh`` = W_hh h + b_hh
    when the caller has it already (then ``weight_hh`` and ``bias_hh`` are not read).  ``r`` and
    ``z`` take one sum and one sigmoid over both; without autograd the gates are computed in
    place in the buffer of ``gh`` (the same values; a ``gh`` passed in is overwritten).
    """
    if gh is None:
        gh = torch.nn.functional.linear(h, weight_hh, bias_hh)
    size = h.shape[-1]
    if not tracks_grad(gi, h, gh):
        rz = gh[..., : 2 * size].add_(gi[..., : 2 * size]).sigmoid_()
        n = gh[..., 2 * size :].mul_(rz[..., :size]).add_(gi[..., 2 * size :]).tanh_()
        return (h - n).mul_(rz[..., size:]).add_(n)
    # split, not sliced: a slice back-propagates through a zero tensor of the full size
    i_rz, i_n = gi.split([2 * size, size], dim=-1)
    h_rz, h_n = gh.split([2 * size, size], dim=-1)
    r, z = torch.sigmoid(i_rz + h_rz).chunk(2, dim=-1)
    n = torch.tanh(i_n + r * h_n)
    return n + z * (h - n)


def tracks_grad(*tensors: Tensor) -> bool:
    """Whether autograd records operations on ``tensors`` here."""
    return torch.is_grad_enabled() and any(t.requires_grad for t in tensors)


def count_parameters(module: nn.Module) -> int:
    """Number of trainable scalars of ``module``."""
    return int(sum(p.numel() for p in module.parameters() if p.requires_grad))
