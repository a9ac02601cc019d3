"""Matrix-product FLOPs of a callable, counted two independent ways, for the benchmarks.

``count_flops`` uses ``torch.utils.flop_counter.FlopCounterMode`` with ``aten.addmm_`` and
``aten.baddbmm_`` registered under the formulas of their out-of-place forms: torch's table has
no entry for the in-place products, which SGNet's decoder and the VRNNs' rollout use for much
of their work (without them the counter sees 0.013 instead of 0.034 GFLOP per SGNet agent at
inference, and misses the K = 20 best-of-many search of SGNet's training step).

``profiled_products`` reads the shape and count of every ``mm`` / ``addmm`` / ``addmm_`` call
from torch's profiler; the benchmarks check that both give the same total, so a product that
one of them misses or counts twice shows up as a failed benchmark rather than a wrong rate.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch.utils.flop_counter import FlopCounterMode


def _inplace_addmm(self_shape, a_shape, b_shape, *args, **kwargs) -> int:
    return 2 * a_shape[0] * a_shape[1] * b_shape[1]


def _inplace_baddbmm(self_shape, a_shape, b_shape, *args, **kwargs) -> int:
    return 2 * a_shape[0] * a_shape[1] * a_shape[2] * b_shape[2]


def count_flops(fn: Callable[[], object]) -> int:
    """FLOPs of the matrix products ``fn()`` runs (forward and, if it runs one, backward)."""
    counter = FlopCounterMode(display=False, custom_mapping={
        torch.ops.aten.addmm_: _inplace_addmm, torch.ops.aten.baddbmm_: _inplace_baddbmm})
    with counter:
        fn()
    return counter.get_total_flops()


#: Profiler event name -> the positions of its two matrix operands.
_PRODUCTS = {"aten::mm": (0, 1), "aten::addmm": (1, 2), "aten::addmm_": (1, 2)}


def profiled_products(fn: Callable[[], object]) -> dict[tuple[int, int, int], int]:
    """``(m, k, n) -> calls`` of every 2-D matrix product ``fn()`` makes, from torch's profiler."""
    with torch.profiler.profile(record_shapes=True) as prof:
        fn()
    shapes: dict[tuple[int, int, int], int] = {}
    for e in prof.events():
        where = _PRODUCTS.get(e.name)
        if where is None or len(e.input_shapes) <= where[1]:
            continue
        (m, k), (_, n) = e.input_shapes[where[0]], e.input_shapes[where[1]]
        shapes[(m, k, n)] = shapes.get((m, k, n), 0) + 1
    return shapes


def product_flops(shapes: dict[tuple[int, int, int], int]) -> int:
    """Total FLOPs (2 m k n per call) of :func:`profiled_products`' shapes."""
    return sum(2 * m * k * n * c for (m, k, n), c in shapes.items())
