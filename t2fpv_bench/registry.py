"""Plugin discovery and loading through entry points.

Every plugin, built-in or third-party, is a class registered under one of three entry-point
groups (:data:`GROUPS`): ``t2fpv_bench.imputers``, ``t2fpv_bench.correctors`` and
``t2fpv_bench.predictors``.  The built-ins are registered in t2fpv-bench's own
``pyproject.toml``, so they are found exactly like a third party's.

Discovery is lazy: :func:`available` reads only the installed packages' metadata and imports no
plugin module; a module is imported when its plugin is loaded (:func:`load_plugin`) or listed
with its version (:func:`list_plugins`).  A plugin that cannot be imported, declares an
unsupported ``api_version``, is of the wrong kind, or claims a name another distribution also
claims is reported as a :class:`PluginProblem` (distribution, origin and reason) without
affecting the others; ``strict=True`` turns any problem into a :class:`PluginError`.  Whatever a
plugin's import raises counts as such a problem, ``SystemExit`` included (only a real
``KeyboardInterrupt`` passes through).

Setting ``T2FPV_BENCH_DISABLE_PLUGIN_AUTOLOAD=1`` restricts discovery to the entry points of the
``t2fpv-bench`` distribution itself (the built-ins); ``pkg.module:Class`` paths still load.
"""

from __future__ import annotations

import difflib
import importlib
import importlib.metadata as metadata
import os
import re
import sys
from dataclasses import asdict, dataclass
from typing import Any

from t2fpv_bench.api import INFERENCE_METHODS, KIND_BASES, KINDS, SUPPORTED_API_VERSIONS
from t2fpv_bench.errors import PluginError

#: Entry-point group of every plugin kind.
GROUPS: dict[str, str] = {kind: f"t2fpv_bench.{kind}s" for kind in KINDS}
#: The distribution whose entry points are the built-in plugins.
BUILTIN_DISTRIBUTION = "t2fpv-bench"
#: Environment variable that, when set to a true value, loads built-in plugins only.
DISABLE_AUTOLOAD_ENV = "T2FPV_BENCH_DISABLE_PLUGIN_AUTOLOAD"


@dataclass(frozen=True)
class PluginSpec:
    """One registered plugin, not yet imported."""

    kind: str
    name: str
    origin: str
    distribution: str | None

    @property
    def builtin(self) -> bool:
        """True when the plugin is registered by t2fpv-bench itself."""
        return _normalize(self.distribution) == BUILTIN_DISTRIBUTION

    def load(self) -> type:
        """Import and validate the plugin class; raise :class:`PluginError` on any problem."""
        label = f"{self.kind} plugin {self.name!r} ({self.origin}) from {_dist_label(self)}"
        cls = _import_origin(self.origin, label)
        _validate_isolated(cls, self.kind, label)
        return cls

    def refers_to(self, cls: type) -> bool:
        """True when this entry point names ``cls`` (checked without importing anything)."""
        module, _, attr = (part.strip() for part in self.origin.partition(":"))
        if (module, attr) == (cls.__module__, cls.__qualname__):
            return True
        obj: Any = sys.modules.get(module)
        for part in attr.split(".") if obj is not None else ():
            obj = getattr(obj, part, None)
        return obj is cls


@dataclass(frozen=True)
class PluginProblem:
    """A plugin that could not be loaded, and why."""

    kind: str
    name: str
    distribution: str | None
    origin: str
    error: str

    def as_dict(self) -> dict[str, Any]:
        """Return the problem as a JSON-ready dict."""
        return asdict(self)

    def __str__(self) -> str:
        return self.error


def autoload_disabled() -> bool:
    """True when :data:`DISABLE_AUTOLOAD_ENV` asks for built-in plugins only."""
    value = os.environ.get(DISABLE_AUTOLOAD_ENV, "").strip().lower()
    return value not in ("", "0", "false", "no")


def discover(kind: str) -> tuple[dict[str, PluginSpec], dict[str, list[PluginSpec]]]:
    """Return the registered plugins of one kind without importing them.

    The first dict maps each name to its spec; the second maps every name claimed by two or
    more distributions to all of their specs (such names are in neither dict twice).
    """
    group = _group(kind)
    only_builtin = autoload_disabled()
    claims: dict[str, list[PluginSpec]] = {}
    for ep in metadata.entry_points(group=group):
        dist = getattr(ep, "dist", None)
        spec = PluginSpec(kind, ep.name, ep.value, dist.name if dist is not None else None)
        if only_builtin and not spec.builtin:
            continue
        same = claims.setdefault(ep.name, [])
        # the same distribution may be visible twice on sys.path (an editable install and its
        # egg-info); only a claim by another distribution or another target is a conflict
        if not any(_normalize(s.distribution) == _normalize(spec.distribution)
                   and s.origin == spec.origin for s in same):
            same.append(spec)
    specs = {n: s[0] for n, s in claims.items() if len(s) == 1}
    conflicts = {n: s for n, s in claims.items() if len(s) > 1}
    return specs, conflicts


def available(kind: str) -> list[str]:
    """Return the sorted names of the registered plugins of one kind (imports nothing)."""
    specs, conflicts = discover(kind)
    return sorted(set(specs) | set(conflicts))


def load_plugin(kind: str, name_or_path: str) -> type:
    """Return the plugin class registered as ``name_or_path`` or found at ``pkg.module:Class``.

    Raises :class:`PluginError` naming the plugin, its distribution and what was expected when
    the name is unknown (with the closest names), claimed by two distributions, cannot be
    imported, is of another kind, or declares an unsupported ``api_version``.
    """
    _group(kind)
    if ":" in name_or_path:
        return _load_path(kind, name_or_path)
    specs, conflicts = discover(kind)
    if name_or_path in conflicts:
        raise PluginError(_conflict_message(kind, name_or_path, conflicts[name_or_path]))
    spec = specs.get(name_or_path)
    if spec is None:
        raise PluginError(_unknown_message(kind, name_or_path, sorted(set(specs) | set(conflicts))))
    return spec.load()


def describe_plugin(cls: type) -> dict[str, Any]:
    """Return ``{name, kind, version, api_version, distribution, origin}`` of a plugin class.

    ``name``, ``distribution`` and ``origin`` are those of the entry point that registers the
    class (the one named like the class's own ``name`` when there are several); for a class no
    entry point registers, the class's own ``name``, the distribution that installed its module
    (``None`` when there is none) and ``module:qualname``.
    """
    cls = cls if isinstance(cls, type) else type(cls)
    own_name = str(getattr(cls, "name", "") or cls.__name__)
    kind = getattr(cls, "kind", None)
    hits: list[PluginSpec] = []
    if kind in GROUPS:
        specs, conflicts = discover(kind)
        claims = [*specs.values(), *(s for c in conflicts.values() for s in c)]
        hits = sorted((s for s in claims if s.refers_to(cls)),
                      key=lambda s: (s.name != own_name, s.name))
    if hits:
        name, origin, distribution = hits[0].name, hits[0].origin, hits[0].distribution
    else:
        name, origin = own_name, f"{cls.__module__}:{cls.__qualname__}"
        distribution = distribution_of_module(cls.__module__)
    return {
        "name": name,
        "kind": getattr(cls, "kind", None),
        "version": str(getattr(cls, "version", "")),
        "api_version": getattr(cls, "api_version", None),
        "distribution": distribution,
        "origin": origin,
    }


def list_plugins(
    kinds: tuple[str, ...] | list[str] | None = None, strict: bool = False
) -> tuple[list[dict[str, Any]], list[PluginProblem]]:
    """Import every registered plugin and return ``(descriptions, problems)``.

    Descriptions are :func:`describe_plugin` dicts sorted by kind (pipeline order) and name.
    With ``strict=True`` the first problem raises :class:`PluginError` instead.
    """
    plugins: list[dict[str, Any]] = []
    problems: list[PluginProblem] = []
    for kind in kinds or KINDS:
        specs, _ = discover(kind)
        loaded, found = load_all(kind)
        for name, cls in loaded.items():
            spec = specs[name]
            plugins.append({**describe_plugin(cls), "name": name, "origin": spec.origin,
                            "distribution": spec.distribution})
        problems.extend(found)
    if strict and problems:
        head = f"{len(problems)} plugin problems: " if len(problems) > 1 else ""
        raise PluginError(head + "; ".join(p.error for p in problems))
    return plugins, problems


def load_all(kind: str) -> tuple[dict[str, type], list[PluginProblem]]:
    """Import every registered plugin of one kind: ``({name: class}, problems)``."""
    specs, conflicts = discover(kind)
    loaded: dict[str, type] = {}
    problems: list[PluginProblem] = []
    for name in sorted(set(specs) | set(conflicts)):
        if name in conflicts:
            problems.append(
                PluginProblem(
                    kind,
                    name,
                    ", ".join(_dist_label(s) for s in conflicts[name]),
                    ", ".join(s.origin for s in conflicts[name]),
                    _conflict_message(kind, name, conflicts[name]),
                )
            )
            continue
        spec = specs[name]
        try:
            loaded[name] = spec.load()
        except PluginError as exc:
            problems.append(PluginProblem(kind, name, spec.distribution, spec.origin, str(exc)))
    return loaded, problems


def find_plugin(name_or_path: str) -> list[tuple[str, str]]:
    """Return the ``(kind, name)`` pairs a bare name or ``pkg.module:Class`` refers to.

    A bare name is looked up in every group; a path is imported to read its ``kind``.  Raises
    :class:`PluginError` (with the closest names) when nothing matches.
    """
    if ":" in name_or_path:
        cls = _import_origin(name_or_path, f"plugin {name_or_path}")
        kind = getattr(cls, "kind", None)
        if kind not in KINDS:
            raise PluginError(
                f"plugin {name_or_path} declares no kind: expected a subclass of "
                "t2fpv_bench.api.Imputer, Corrector or Predictor"
            )
        return [(kind, name_or_path)]
    hits = [(kind, name_or_path) for kind in KINDS if name_or_path in available(kind)]
    if not hits:
        every = sorted({n for kind in KINDS for n in available(kind)})
        raise PluginError(_unknown_message("", name_or_path, every))
    return hits


def validate_plugin_class(cls: Any, kind: str, label: str) -> None:
    """Raise :class:`PluginError` unless ``cls`` is a plugin class of ``kind`` this API loads."""
    if not isinstance(cls, type):
        raise PluginError(f"{label} is a {type(cls).__name__}, not a plugin class")
    declared = getattr(cls, "kind", None)
    if declared in KINDS and declared != kind:
        raise PluginError(
            f"{label} is {_article(declared)} {declared} plugin, not {_article(kind)} {kind} "
            f"(register it under entry-point group {GROUPS[declared]!r})"
        )
    if declared != kind:
        raise PluginError(
            f"{label} is not {_article(kind)} {kind} plugin: expected a subclass of "
            f"t2fpv_bench.api.{KIND_BASES[kind].__name__} (kind = {kind!r})"
        )
    api_version = getattr(cls, "api_version", None)
    if api_version not in SUPPORTED_API_VERSIONS:
        supported = ", ".join(str(v) for v in sorted(SUPPORTED_API_VERSIONS))
        raise PluginError(
            f"{label} declares plugin api_version {api_version!r}; this t2fpv-bench "
            f"supports api_version {supported}"
        )
    method = INFERENCE_METHODS[kind]
    if not callable(getattr(cls, method, None)):
        raise PluginError(f"{label} has no {method}() method, which every {kind} implements")


def distribution_of_module(module: str) -> str | None:
    """Return the installed distribution that provides ``module``'s top-level package."""
    top = module.split(".", 1)[0]
    names = metadata.packages_distributions().get(top) or []
    unique = sorted({_normalize(n) for n in names})
    return names[0] if len(unique) == 1 else (", ".join(unique) or None)


def _load_path(kind: str, path: str) -> type:
    label = f"{kind} plugin {path}"
    cls = _import_origin(path, label)
    _validate_isolated(cls, kind, label)
    return cls


def _validate_isolated(cls: Any, kind: str, label: str) -> None:
    """:func:`validate_plugin_class`, with whatever the class's own attribute code raises
    (a metaclass property, say) reported as a :class:`PluginError` too."""
    try:
        validate_plugin_class(cls, kind, label)
    except (PluginError, KeyboardInterrupt):
        raise
    except BaseException as exc:  # noqa: BLE001 - plugin code
        raise PluginError(f"{label} cannot be inspected: {describe_failure(exc)}") from None


def _import_origin(origin: str, label: str) -> Any:
    module_name, _, attr = origin.partition(":")
    module_name, attr = module_name.strip(), attr.strip()
    if not module_name or not attr:
        raise PluginError(f"{label}: expected 'package.module:Class', got {origin!r}")
    try:
        obj: Any = importlib.import_module(module_name)
    except KeyboardInterrupt:
        raise
    except BaseException as exc:  # noqa: BLE001 - SystemExit too: any import failure is the plugin's
        raise PluginError(f"{label} cannot be imported: {describe_failure(exc)}") from None
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise PluginError(
                f"{label} cannot be imported: module {module_name!r} has no attribute {attr!r}"
            ) from None
        except KeyboardInterrupt:
            raise
        except BaseException as exc:  # noqa: BLE001 - a module __getattr__ is plugin code too
            raise PluginError(
                f"{label} cannot be imported: reading {attr!r} of {module_name!r} failed: "
                f"{describe_failure(exc)}"
            ) from None
    return obj


def describe_failure(exc: BaseException) -> str:
    """One line naming what third-party code raised (``sys.exit(...)`` for a SystemExit)."""
    if isinstance(exc, SystemExit):
        return f"it called sys.exit({exc.code!r})"
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _group(kind: str) -> str:
    if kind not in GROUPS:
        raise PluginError(f"unknown plugin kind {kind!r}: expected one of {', '.join(KINDS)}")
    return GROUPS[kind]


def _normalize(name: str | None) -> str | None:
    return re.sub(r"[-_.]+", "-", name).lower() if name else name


def _dist_label(spec: PluginSpec) -> str:
    return f"distribution {spec.distribution}" if spec.distribution else "an unknown distribution"


def _article(word: str) -> str:
    return "an" if word[:1] in "aeiou" else "a"


def _conflict_message(kind: str, name: str, specs: list[PluginSpec]) -> str:
    claims = "; ".join(f"{s.distribution or '<unknown>'} ({s.origin})" for s in specs)
    return (
        f"{kind} plugin name {name!r} is claimed by more than one distribution: {claims}; "
        "uninstall one of them or load a class by path (package.module:Class)"
    )


def _unknown_message(kind: str, name: str, names: list[str]) -> str:
    what = f"{kind} plugin" if kind else "plugin"
    msg = f"unknown {what} {name!r}"
    close = difflib.get_close_matches(name, names, n=3, cutoff=0.6)
    if close:
        msg += f"; did you mean {' or '.join(repr(c) for c in close)}?"
    if kind:
        elsewhere = [k for k in KINDS if k != kind and name in available(k)]
        if elsewhere:
            msg += f" ({name!r} is {_article(elsewhere[0])} {elsewhere[0]} plugin)"
    sep = " " if msg.endswith("?") else "; "  # after a question, a new clause; else a "; "
    msg += f"{sep}available: {', '.join(names) if names else '(none)'}"
    if autoload_disabled():
        msg += f" (third-party plugins are off: {DISABLE_AUTOLOAD_ENV} is set)"
    return msg
