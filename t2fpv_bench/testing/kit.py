"""Checks as objects: iterate, run, parametrise with pytest."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Any

from t2fpv_bench.testing.checks import _CHECKS, CHECK_NAMES
from t2fpv_bench.testing.subject import (
    Check,
    ConformanceError,
    _bind,
    _declared_kind,
    _plugin_label,
    _Subject,
)


@dataclass(frozen=True)
class CheckResult:
    """Outcome of one check; ``expected_failure`` is the plugin's declared reason when the
    plugin says it fails this check (the check still runs)."""

    name: str
    passed: bool
    message: str = ""
    expected_failure: str | None = None


def iter_checks(
    obj_or_cls: Any, kind: str | None = None, name: str | None = None
) -> Iterator[Check]:
    """Yield the conformance checks of one plugin (class or instance), in order.

    ``kind`` defaults to the plugin's declared kind; ``name`` is the name it is registered
    under (the ``metadata`` check then requires the plugin's own ``name`` to match).
    """
    kind = kind or _declared_kind(obj_or_cls)
    label = name or _plugin_label(obj_or_cls)
    subject = _Subject.factory(obj_or_cls)
    expected = expected_failures(obj_or_cls, kind)
    for check_name, func in _CHECKS[kind]:
        yield Check(check_name, kind, label, _bind(func, subject, kind, name),
                    expected.get(check_name))


def expected_failures(obj_or_cls: Any, kind: str | None = None) -> dict[str, str]:
    """The plugin's ``expected_failed_checks`` (check name -> reason), validated: every name
    must be a check of its kind and every reason a non-empty string."""
    cls = obj_or_cls if isinstance(obj_or_cls, type) else type(obj_or_cls)
    kind = kind or _declared_kind(obj_or_cls)
    declared = getattr(cls, "expected_failed_checks", {}) or {}
    names = CHECK_NAMES[kind]
    if not isinstance(declared, dict):
        raise ConformanceError("metadata", "expected_failed_checks must be a dict of check "
                               "name -> reason")
    for check_name, reason in declared.items():
        if check_name not in names:
            raise ConformanceError(
                "metadata", f"expected_failed_checks names {check_name!r}, which is not a "
                f"{kind} check (checks: {', '.join(names)})")
        if not isinstance(reason, str) or not reason.strip():
            raise ConformanceError(
                "metadata", f"expected_failed_checks[{check_name!r}] needs a reason (a "
                "non-empty string)")
    return dict(declared)


def run_checks(
    obj_or_cls: Any, kind: str | None = None, name: str | None = None,
    on_check: Callable[[str, CheckResult | None], None] | None = None,
) -> list[CheckResult]:
    """Run every check of one plugin; return the results (failures do not stop the run).
    ``on_check(name, None)`` is called as each check starts and ``on_check(name, result)``
    as it ends (``plugins doctor`` times them)."""
    results = []
    for check in iter_checks(obj_or_cls, kind, name):
        if on_check is not None:
            on_check(check.name, None)
        try:
            check()
        except ConformanceError as exc:
            results.append(CheckResult(check.name, False, exc.detail, check.expected_failure))
        else:
            results.append(CheckResult(check.name, True, "", check.expected_failure))
        if on_check is not None:
            on_check(check.name, results[-1])
    return results


def check_plugin(obj_or_cls: Any, kind: str | None = None) -> None:
    """Run every check of a plugin of any kind; raise :class:`ConformanceError` on the first
    failure.  A check the plugin declares in ``expected_failed_checks`` is skipped."""
    for check in iter_checks(obj_or_cls, kind):
        if check.expected_failure is None:
            check()


def check_imputer(obj_or_cls: Any) -> None:
    """Run every imputer check; raise :class:`ConformanceError` on the first failure."""
    check_plugin(obj_or_cls, "imputer")


def check_corrector(obj_or_cls: Any) -> None:
    """Run every corrector check; raise :class:`ConformanceError` on the first failure."""
    check_plugin(obj_or_cls, "corrector")


def check_predictor(obj_or_cls: Any) -> None:
    """Run every predictor check; raise :class:`ConformanceError` on the first failure."""
    check_plugin(obj_or_cls, "predictor")


def parametrize_with_checks(plugins: Iterable[Any]) -> Any:
    """A ``pytest.mark.parametrize("check", ...)`` over every check of every plugin given."""
    import pytest

    checks = [c for p in plugins for c in iter_checks(p)]
    params = [pytest.param(c, id=c.id, marks=pytest.mark.xfail(reason=c.expected_failure,
                                                                strict=False))
              if c.expected_failure else pytest.param(c, id=c.id) for c in checks]
    return pytest.mark.parametrize("check", params)


def builtin_plugins() -> list[tuple[str, str, type]]:
    """(kind, name, class) of every plugin the ``t2fpv-bench`` distribution registers through
    its entry points: a new built-in is covered by the kit once it has its entry-point line."""
    from t2fpv_bench.api import KINDS
    from t2fpv_bench.registry import discover, load_plugin

    out = []
    for kind in KINDS:
        specs, conflicts = discover(kind)
        for name in sorted(specs):
            if specs[name].builtin:
                out.append((kind, name, load_plugin(kind, name)))
    return out


def parametrize_builtins() -> Any:
    """``pytest.mark.parametrize("check", ...)`` over every check of every built-in plugin,
    each checked under its registered name."""
    import pytest

    params = []
    for kind, name, cls in builtin_plugins():
        for c in iter_checks(cls, kind, name):
            marks = (pytest.mark.xfail(reason=c.expected_failure, strict=False)
                     if c.expected_failure else ())
            params.append(pytest.param(c, id=f"{kind}-{c.id}", marks=marks))
    return pytest.mark.parametrize("check", params)
