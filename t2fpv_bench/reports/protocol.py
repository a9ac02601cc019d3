"""What a leaderboard row's numbers are: the paper's protocol, a budget profile standing in for
it, a smoke run or partial folds; and the profiles an entry may be ranked under.

Profile names are the runner's (:data:`t2fpv_bench.training.profiles.PROFILES`): ``paper`` is
the paper's protocol everywhere, for runs and external entries alike.  An external entry may
instead declare ``custom`` with its training budget described in words.
"""

from __future__ import annotations

from typing import Any

from t2fpv_bench.errors import BenchError
from t2fpv_bench.raw import FOLDS
from t2fpv_bench.training.profiles import PROFILES

#: The profile of the paper's protocol (the reference training budget).
PAPER_PROFILE = "paper"
#: Profiles documented (docs/running.md) as standing in for the paper's budget on a CPU; the one
#: place to add one (``fast``: a quarter of the reference steps or less, checked against
#: ``paper`` runs in docs/running.md).
BUDGET_PROFILES: frozenset[str] = frozenset({"fast"})
#: The profile that only checks that a combination runs.
SMOKE_PROFILE = "smoke"
#: The profile name of an external entry trained under a budget of its own (described).
CUSTOM_PROFILE = "custom"
#: The profile name of the harness baselines (untrained plugins): they join every group of
#: their dataset.
UNTRAINED_PROFILE = "untrained"
#: The profile definition of the harness baselines.
UNTRAINED_DEFINITION = {"name": UNTRAINED_PROFILE,
                        "description": "no training: the plugins' defaults, scored by the "
                                       "harness"}
#: Longest budget description of a ``custom`` profile.
MAX_BUDGET_CHARS = 500


def protocol_label(profile: str, folds: tuple[str, ...]) -> str:
    """What a row of ``profile`` averaged over ``folds`` is: ``partial folds`` (not all five),
    ``smoke``, ``paper protocol``, ``budget profile``, ``untrained``, ``custom budget``, else
    ``<profile> profile``."""
    if tuple(folds) != FOLDS:
        return "partial folds"
    if profile == SMOKE_PROFILE:
        return "smoke"
    if profile == PAPER_PROFILE:
        return "paper protocol"
    if profile in BUDGET_PROFILES:
        return "budget profile"
    if profile == UNTRAINED_PROFILE:
        return "untrained"
    if profile == CUSTOM_PROFILE:
        return "custom budget"
    return f"{profile} profile"


def profile_rank(profile: str) -> tuple[int, str]:
    """Sort key of a profile's groups: the paper's protocol, the budget profiles, the other
    runner profiles in their order, then custom and any other name."""
    if profile == PAPER_PROFILE:
        return (0, "")
    if profile in BUDGET_PROFILES:
        return (1, profile)
    names = [p for p in PROFILES if p != PAPER_PROFILE and p not in BUDGET_PROFILES]
    if profile in names:
        return (2 + names.index(profile), "")
    return (2 + len(names), profile)


def entry_profile(name: str, budget: str | None = None) -> dict[str, Any]:
    """The definition of the profile an external entry is ranked under: a runner profile's
    fields, or ``{"name": "custom", "description": budget}``; anything else is a
    :class:`~t2fpv_bench.errors.BenchError` listing the choices."""
    if name == CUSTOM_PROFILE:
        text = (budget or "").strip()
        if not text:
            raise BenchError("--profile custom needs --budget TEXT: the training budget in "
                             "words (epochs, steps, data, model selection)")
        if len(text) > MAX_BUDGET_CHARS or not text.isprintable():
            raise BenchError(f"--budget: expected at most {MAX_BUDGET_CHARS} printable "
                             f"characters, got {len(text)}")
        return {"name": CUSTOM_PROFILE, "description": text}
    if budget is not None:
        raise BenchError(f"--budget describes a custom profile; profile {name!r} is defined "
                         "by the runner")
    if name not in PROFILES:
        raise BenchError(f"unknown profile {name!r}: expected one of "
                         f"{', '.join([*PROFILES, CUSTOM_PROFILE])} (custom with --budget)")
    return PROFILES[name].to_dict()
