"""What a run record says about the method it ran: its identity apart from the seed
(:func:`method_key`), its label (:func:`method_label`), its training settings flattened for
telling two methods of one name apart, its plugins' names, and what its folds cost."""

from __future__ import annotations

import hashlib
from typing import Any

from t2fpv_bench.jsonio import dumps


def method_key(rec: dict[str, Any]) -> str:
    """What a run evaluated apart from its seed: plugins (name, version, distribution), their
    configuration and options, the training settings (lr, schedule, epochs, ...), the profile
    and the dataset, as a short hash."""
    plugins = {k: None if v is None else {n: v.get(n) for n in ("name", "version",
                                                                "distribution")}
               for k, v in rec["plugins"].items()}
    ident = {"plugins": plugins, "config": rec["plugin_config"],
             "options": rec.get("plugin_options", {}), "training": rec.get("training", {}),
             "profile": rec["profile"], "dataset": rec["dataset"]["content_hash"]}
    return "run:" + hashlib.sha256(dumps(ident, indent=None, sort_keys=True).encode()
                                   ).hexdigest()[:16]


def method_settings(rec: dict[str, Any]) -> dict[str, Any]:
    """A run's training settings and plugin configuration, flattened to ``training.<key>`` and
    ``config.<kind>.<key>`` (values as compact JSON text)."""
    out: dict[str, Any] = {}

    def walk(prefix: str, value: Any) -> None:
        if isinstance(value, dict) and value:
            for k in sorted(value):
                walk(f"{prefix}.{k}", value[k])
        else:
            out[prefix] = dumps(value, indent=None, sort_keys=True)

    walk("training", rec.get("training", {}))
    walk("config", rec.get("plugin_config", {}))
    return out


def differing_settings(settings: list[dict[str, Any]]) -> list[str]:
    """The keys (in sorted order) whose values are not the same in every one of ``settings``
    (a key missing from one counts as differing)."""
    keys = sorted({k for s in settings for k in s})
    return [k for k in keys if len({s.get(k, "<none>") for s in settings}) > 1]


def plugin_names(rec: dict[str, Any]) -> list[str]:
    """The registry names of a run record's plugins (the keys of a profile's per-model
    settings)."""
    return [str(p["name"]) for p in (rec.get("plugins") or {}).values()
            if isinstance(p, dict) and "name" in p]


def run_compute(rec: dict[str, Any]) -> dict[str, Any]:
    """What a run record's folds cost, summed over them: ``train_s`` (the corrector and
    predictor stages), ``imputer_s`` (a trained imputer's stage), ``test_s`` (inference and
    scoring), with the ``threads`` and ``device`` they ran on (None where not recorded)."""
    folds = rec["folds"].values()
    env = rec.get("environment") or {}
    return {"train_s": float(sum(f.get("train_time_s", 0.0) for f in folds)),
            "imputer_s": float(sum((f.get("imputer_stage") or {}).get("train_time_s", 0.0)
                                   for f in folds)),
            "test_s": float(sum(f.get("test_time_s", 0.0) for f in folds)),
            "threads": env.get("threads"), "device": rec.get("device", env.get("device"))}


def plugin_label(plugin: dict[str, Any] | None, options: dict[str, Any] | None) -> str:
    """``name`` of a recorded plugin, with its non-default options as ``name[k=v,...]``."""
    if plugin is None:
        return "none"
    opts = ",".join(f"{k}={v}" for k, v in sorted((options or {}).items()))
    return f"{plugin['name']}[{opts}]" if opts else str(plugin["name"])


def method_label(rec: dict[str, Any]) -> str:
    """``imputer + corrector + predictor`` of a run record (``+`` joins; no corrector is left
    out)."""
    opts = rec.get("plugin_options", {})
    parts = [plugin_label(rec["plugins"]["imputer"], opts.get("imputer"))]
    if rec["plugins"]["corrector"] is not None:
        parts.append(plugin_label(rec["plugins"]["corrector"], opts.get("corrector")))
    parts.append(plugin_label(rec["plugins"]["predictor"], opts.get("predictor")))
    return " + ".join(parts)
