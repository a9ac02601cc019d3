"""Array helpers shared by the harness: numpy views of torch tensors, torch-plugin tests.

None of them imports torch: a tensor is recognised by its type's module, and a torch plugin
only when torch has already been imported (a torch plugin's module imports it).
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np


def is_tensor(value: Any) -> bool:
    """True for a torch tensor (without importing torch)."""
    return type(value).__module__.startswith("torch") and hasattr(value, "detach")


def to_numpy(value: Any) -> np.ndarray:
    """A numpy array of ``value``: a torch tensor is detached and copied to the CPU."""
    if is_tensor(value):
        return value.detach().cpu().numpy()
    return np.asarray(value)


def is_torch_module_class(cls: Any) -> bool:
    """True when ``cls`` is a ``torch.nn.Module`` subclass (a trainable plugin class)."""
    torch = sys.modules.get("torch")
    return torch is not None and isinstance(cls, type) and issubclass(cls, torch.nn.Module)


def is_torch_module(obj: Any) -> bool:
    """True when ``obj`` is a ``torch.nn.Module`` instance."""
    return is_torch_module_class(type(obj))


def has_trainable_parameters(obj: Any) -> bool:
    """True when ``obj`` is a torch module with at least one parameter that requires grad."""
    return is_torch_module(obj) and any(p.requires_grad for p in obj.parameters())
