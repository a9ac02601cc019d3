"""The plugins of a run: loaded, options checked, constructed, and named by identity.

A plugin's identity is its registry name plus, when it is built with options that differ from
its defaults, a short hash of its configuration (``cofe`` vs ``cofe_1a2b3c4d``): run directory
names, fingerprints and cache keys all use it, so two configurations never share a directory.
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from t2fpv_bench.api import KINDS, TrainingSpec, plugin_label
from t2fpv_bench.arrays import has_trainable_parameters, is_torch_module_class
from t2fpv_bench.jsonio import content_sha256, plain
from t2fpv_bench.runs.config import RunConfig, RunError

if TYPE_CHECKING:  # the loop imports torch; the command line's parser must not
    from t2fpv_bench.training.loop import StageSettings
    from t2fpv_bench.training.profiles import Profile

_DESCRIPTIONS: dict[type, dict[str, Any]] = {}


def describe(cls: type | None) -> dict[str, Any] | None:
    """``registry.describe_plugin`` (memoised: finding the distribution is slow)."""
    if cls is None:
        return None
    if cls not in _DESCRIPTIONS:
        from t2fpv_bench.registry import describe_plugin

        _DESCRIPTIONS[cls] = describe_plugin(cls)
    return dict(_DESCRIPTIONS[cls])


def config_hash(config: dict[str, Any]) -> str:
    """Short sha256 of a plugin configuration (canonical JSON)."""
    return content_sha256(config)[:8]


def identity_token(obj: Any, defaults: dict[str, Any] | None) -> str:
    """``name`` for a plugin built with its defaults, else ``name_<config hash>``."""
    cls = type(obj)
    name = cls.name or cls.__name__
    config = plain(obj.get_config())
    if defaults is not None and config == plain(defaults):
        return name
    return f"{name}_{config_hash(config)}"


@dataclass
class PluginSet:
    """The three plugin classes of a run and their options."""

    classes: dict[str, type | None]
    options: dict[str, dict[str, Any]]

    @classmethod
    def load(cls, config: RunConfig) -> PluginSet:
        """Load the plugins a config names and check their options against their signatures."""
        names = {"imputer": config.imputer, "corrector": config.corrector,
                 "predictor": config.predictor}
        return cls.from_names(names, {kind: config.options(kind) for kind in KINDS})

    @classmethod
    def from_names(cls, names: dict[str, str | None],
                   options: dict[str, dict[str, Any]]) -> PluginSet:
        """Load the named plugins (kind -> name or None) and check their options (kind ->
        constructor keyword arguments) against their signatures."""
        from t2fpv_bench.registry import load_plugin

        classes: dict[str, type | None] = {}
        out_options: dict[str, dict[str, Any]] = {}
        for kind in KINDS:
            opts = dict(options.get(kind) or {})
            if kind not in names:
                names = {**names, kind: None}
            if names[kind] is None:
                if opts:
                    raise RunError(f"{kind} options given without a {kind}")
                classes[kind], out_options[kind] = None, {}
                continue
            plugin = load_plugin(kind, names[kind])
            params = inspect.signature(plugin.__init__).parameters
            takes_any = any(p.kind is p.VAR_KEYWORD for p in params.values())
            unknown = [k for k in opts if k not in params or k == "self"]
            if unknown and not takes_any:
                known = ", ".join(p for p in params if p != "self") or "none"
                raise RunError(f"{kind} '{plugin.name}' takes no option {', '.join(unknown)} "
                               f"(its options: {known})")
            classes[kind], out_options[kind] = plugin, opts
        return cls(classes, out_options)

    def make(self, kind: str) -> Any:
        """A new instance of the ``kind`` plugin (None when the run has none); whatever its
        constructor raises (a real Ctrl-C aside) becomes a :class:`RunError` naming the plugin,
        its options and the error."""
        plugin = self.classes[kind]
        if plugin is None:
            return None
        try:
            return plugin(**self.options[kind])
        except KeyboardInterrupt:
            raise
        except BaseException as exc:  # noqa: BLE001 - plugin code: any failure (an allocation
            # of a huge option, sys.exit) is the plugin's, said in one line naming it
            from t2fpv_bench.registry import describe_failure

            raise RunError(f"{plugin_label(plugin)} cannot be built with options "
                           f"{self.options[kind]}: {describe_failure(exc)}") from None

    def defaults(self, kind: str) -> dict[str, Any] | None:
        """The configuration of the ``kind`` plugin built without options (None if it
        cannot be built that way)."""
        plugin = self.classes[kind]
        if plugin is None:
            return None
        if not self.options[kind]:
            return self.make(kind).get_config()
        try:
            return plugin().get_config()
        except KeyboardInterrupt:
            raise
        except BaseException:  # noqa: BLE001 - a required option: every configuration is
            return None  # explicit (and a constructor that fails is reported by make)


def trainable(obj: Any) -> bool:
    """True when ``obj`` is a torch module with parameters to train."""
    return has_trainable_parameters(obj)


def stage_owner(corrector: Any, predictor: Any) -> Any:
    """The plugin whose training spec the corrector + predictor stage follows: the
    predictor, else (a fixed predictor after a trainable corrector) the corrector."""
    return predictor if trainable(predictor) or corrector is None else corrector


def stage_spec(corrector: Any, predictor: Any) -> TrainingSpec:
    """The training spec of the corrector + predictor stage (that of :func:`stage_owner`)."""
    return type(stage_owner(corrector, predictor)).training_spec


def imputer_stage_settings(imputer_cls: type | None, profile: Profile) -> StageSettings | None:
    """The settings of the imputer's own stage under ``profile`` (None: it does not train)."""
    if imputer_cls is None or not is_torch_module_class(imputer_cls):
        return None
    return profile.stage_settings(imputer_cls.training_spec, imputer_cls.name, "imputer")
