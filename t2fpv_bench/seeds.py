"""What a random seed may be, for every command that takes one (``run``, ``impute``, ``grid``,
``predict``): one rule, so that a seed one command accepts is never refused by another."""

from __future__ import annotations

from typing import Any

from t2fpv_bench.errors import BenchError

#: Largest seed: torch's, numpy's and the record's integers all hold it (int64).
MAX_SEED = 2**63 - 1


def check_seed(seed: Any, flag: str = "--seed") -> int:
    """``seed`` as an int when it is an integer in ``0 .. MAX_SEED``; else raise
    :class:`~t2fpv_bench.errors.BenchError` naming ``flag`` and the range expected."""
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= MAX_SEED:
        raise BenchError(f"{flag} {seed}: expected an integer from 0 to {MAX_SEED} (2**63 - 1)")
    return int(seed)

