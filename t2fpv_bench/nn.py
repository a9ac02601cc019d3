"""Shared neural-network building blocks of the built-in models (SGNet, CoFE, VRNN).

:class:`MLP` is the reference's multi-layer perceptron: ``Linear`` layers, each but the last
followed by an optional ``LayerNorm`` and an activation; the last ``Linear`` is left linear unless
``last_activation`` is set (SGNet's single-layer ``Linear + LayerNorm + ReLU`` blocks).

:func:`gru_gates` is one step of a ``torch.nn.GRUCell`` given the input-side gate
pre-activations, so a caller can compute the input projection once for many steps (or split it
over the parts of a concatenated input) instead of concatenating tensors inside a loop.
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
        for layer in list(self)[1:]:
            pre = layer(pre)
        return pre


def gru_gates(gi: Tensor, h: Tensor, weight_hh: Tensor, bias_hh: Tensor) -> Tensor:
    """One ``GRUCell`` step from the input gate pre-activations ``gi`` = W_ih x + b_ih.

    Same gate layout (r, z, n) and arithmetic as ``torch.nn.GRUCell``.
    """
    gh = torch.nn.functional.linear(h, weight_hh, bias_hh)
    i_r, i_z, i_n = gi.chunk(3, dim=-1)
    h_r, h_z, h_n = gh.chunk(3, dim=-1)
    r = torch.sigmoid(i_r + h_r)
    z = torch.sigmoid(i_z + h_z)
    n = torch.tanh(i_n + r * h_n)
    return n + z * (h - n)


def count_parameters(module: nn.Module) -> int:
    """Number of trainable scalars of ``module``."""
    return int(sum(p.numel() for p in module.parameters() if p.requires_grad))
