"""Plugin registry: entry-point discovery, laziness, errors, conflicts, autoload switch."""

from __future__ import annotations

import importlib.metadata
import sys
import textwrap
from pathlib import Path

import pytest

from t2fpv_bench import registry
from t2fpv_bench.errors import PluginError

GOOD_IMPUTER = """
from t2fpv_bench.api import Imputer
from t2fpv_bench.imputers.linear import linear_fill


class Plug(Imputer):
    name = "{name}"
    version = "3.2.1"
    api_version = 1

    def impute(self, batch):
        return linear_fill(batch)
"""


def fake_dist(
    root: Path,
    dist: str,
    entry_points: dict[str, dict[str, str]],
    modules: dict[str, str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Install a fake distribution into ``root`` (a dist-info dir + modules) and put it on
    sys.path; ``entry_points`` maps group -> {name: "module:attr"}."""
    root.mkdir(parents=True, exist_ok=True)
    info = root / f"{dist.replace('-', '_')}-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: 1.0\n")
    lines = []
    for group, eps in entry_points.items():
        lines.append(f"[{group}]")
        lines.extend(f"{name} = {target}" for name, target in eps.items())
    (info / "entry_points.txt").write_text("\n".join(lines) + "\n")
    (info / "top_level.txt").write_text("\n".join(sorted({m.split('.')[0] for m in modules})))
    for module, source in modules.items():
        path = root / (module.replace(".", "/") + ".py")
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(textwrap.dedent(source))
        monkeypatch.delitem(sys.modules, module, raising=False)
    monkeypatch.syspath_prepend(str(root))


def unique(tmp_path: Path, stem: str) -> str:
    """A module name unique to this test (modules are cached in sys.modules)."""
    return f"{stem}_{abs(hash(str(tmp_path))) % 10**8}"


# ---------------------------------------------------------------------------------- discovery


def test_builtins_and_example_package_are_registered() -> None:
    assert {"linear", "smooth", "rts"} <= set(registry.available("imputer"))
    assert {"cv", "sgnet"} <= set(registry.available("predictor"))
    assert "cofe" in registry.available("corrector")
    specs, _ = registry.discover("imputer")
    assert specs["linear"].distribution == "t2fpv-bench" and specs["linear"].builtin
    assert specs["rts"].distribution == "t2fpv-example" and not specs["rts"].builtin
    assert specs["rts"].origin == "t2fpv_example.rts:KalmanRTSImputer"


def test_listing_names_imports_no_plugin_module(tmp_path, monkeypatch) -> None:
    mod = unique(tmp_path, "lazyplug")
    marker = tmp_path / "imported.txt"
    source = f"open({str(marker)!r}, 'w').write('x')\n" + GOOD_IMPUTER.format(name="lazy")
    fake_dist(tmp_path / "site", "lazy-dist", {"t2fpv_bench.imputers": {"lazy": f"{mod}:Plug"}},
              {mod: source}, monkeypatch)
    assert "lazy" in registry.available("imputer")
    registry.discover("imputer")
    assert mod not in sys.modules and not marker.exists()
    cls = registry.load_plugin("imputer", "lazy")
    assert marker.exists() and cls.__module__ == mod
    assert registry.describe_plugin(cls) == {
        "name": "lazy", "kind": "imputer", "version": "3.2.1", "api_version": 1,
        "distribution": "lazy-dist", "origin": f"{mod}:Plug",
    }


def test_load_by_module_path_without_entry_point() -> None:
    cls = registry.load_plugin("predictor", "t2fpv_example.cv:ConstantVelocityPredictor")
    from t2fpv_example.cv import ConstantVelocityPredictor

    assert cls is ConstantVelocityPredictor
    info = registry.describe_plugin(cls)
    assert info["distribution"] == "t2fpv-example"
    assert info["origin"] == "t2fpv_example.cv:ConstantVelocityPredictor"
    assert info["name"] == "cv" and info["kind"] == "predictor" and info["api_version"] == 1
    with pytest.raises(PluginError, match="has no attribute 'Nope'"):
        registry.load_plugin("predictor", "t2fpv_example.cv:Nope")
    with pytest.raises(PluginError, match="No module named 'no_such_pkg_xyz'"):
        registry.load_plugin("predictor", "no_such_pkg_xyz.mod:Cls")


# ------------------------------------------------------------------------------------- errors


def test_unknown_name_suggests_close_names() -> None:
    with pytest.raises(PluginError) as info:
        registry.load_plugin("imputer", "lnear")
    msg = str(info.value)
    assert "unknown imputer plugin 'lnear'" in msg
    assert "did you mean 'linear'?" in msg
    assert "available: " in msg and "smooth" in msg and "rts" in msg


def test_name_of_another_kind_is_pointed_out() -> None:
    with pytest.raises(PluginError, match="'cv' is a predictor plugin"):
        registry.load_plugin("imputer", "cv")


def test_wrong_kind_class_is_a_clear_error() -> None:
    with pytest.raises(PluginError) as info:
        registry.load_plugin("predictor", "t2fpv_example.rts:KalmanRTSImputer")
    assert "is an imputer plugin, not a predictor" in str(info.value)
    assert "t2fpv_bench.imputers" in str(info.value)
    with pytest.raises(PluginError, match="not a plugin class"):
        registry.load_plugin("imputer", "t2fpv_bench.interp:fill_linear")
    with pytest.raises(PluginError, match="unknown plugin kind 'imputers'"):
        registry.available("imputers")


def test_broken_import_is_reported_not_fatal_unless_strict(tmp_path, monkeypatch) -> None:
    mod = unique(tmp_path, "brokenplug")
    fake_dist(tmp_path / "site", "broken-dist",
              {"t2fpv_bench.imputers": {"broken": f"{mod}:Plug"}},
              {mod: "import numpy\nraise ImportError('needs libfoo 2.0')\n"}, monkeypatch)
    plugins, problems = registry.list_plugins()
    names = {(p["kind"], p["name"]) for p in plugins}
    assert {("imputer", "linear"), ("imputer", "rts"), ("predictor", "cv")} <= names
    (problem,) = [p for p in problems if p.name == "broken"]
    assert problem.kind == "imputer" and problem.distribution == "broken-dist"
    assert problem.origin == f"{mod}:Plug"
    assert "ImportError: needs libfoo 2.0" in problem.error
    assert "broken-dist" in problem.error
    with pytest.raises(PluginError, match="needs libfoo 2.0"):
        registry.list_plugins(strict=True)
    with pytest.raises(PluginError, match="cannot be imported: ImportError: needs libfoo"):
        registry.load_plugin("imputer", "broken")
    # the others still load
    assert registry.load_plugin("imputer", "rts").name == "rts"


def test_unsupported_api_version_is_reported(tmp_path, monkeypatch) -> None:
    mod = unique(tmp_path, "futureplug")
    source = GOOD_IMPUTER.format(name="future") + "\nPlug.api_version = 99\n"
    fake_dist(tmp_path / "site", "future-dist",
              {"t2fpv_bench.imputers": {"future": f"{mod}:Plug"}}, {mod: source}, monkeypatch)
    _, problems = registry.list_plugins(["imputer"])
    (problem,) = [p for p in problems if p.name == "future"]
    assert "declares plugin api_version 99" in problem.error
    assert "supports api_version 1" in problem.error
    assert problem.distribution == "future-dist"
    with pytest.raises(PluginError, match="api_version 99"):
        registry.load_plugin("imputer", "future")


def test_same_name_from_two_distributions_names_both(tmp_path, monkeypatch) -> None:
    mod_a, mod_b = unique(tmp_path, "dupa"), unique(tmp_path, "dupb")
    fake_dist(tmp_path / "a", "alpha-plugins", {"t2fpv_bench.imputers": {"twin": f"{mod_a}:Plug",
              "linear": f"{mod_a}:Plug"}}, {mod_a: GOOD_IMPUTER.format(name="twin")}, monkeypatch)
    fake_dist(tmp_path / "b", "beta-plugins", {"t2fpv_bench.imputers": {"twin": f"{mod_b}:Plug"}},
              {mod_b: GOOD_IMPUTER.format(name="twin")}, monkeypatch)
    assert "twin" in registry.available("imputer")
    with pytest.raises(PluginError) as info:
        registry.load_plugin("imputer", "twin")
    msg = str(info.value)
    assert "alpha-plugins" in msg and "beta-plugins" in msg and "'twin'" in msg
    # a third party claiming a built-in name conflicts with t2fpv-bench itself
    with pytest.raises(PluginError, match="t2fpv-bench.*alpha-plugins|alpha-plugins.*t2fpv-bench"):
        registry.load_plugin("imputer", "linear")
    plugins, problems = registry.list_plugins(["imputer"])
    assert {p.name for p in problems} >= {"twin", "linear"}
    assert "smooth" in {p["name"] for p in plugins}


def test_disable_autoload_keeps_builtins_only(tmp_path, monkeypatch) -> None:
    mod = unique(tmp_path, "thirdplug")
    fake_dist(tmp_path / "site", "third-dist",
              {"t2fpv_bench.imputers": {"third": f"{mod}:Plug"}},
              {mod: GOOD_IMPUTER.format(name="third")}, monkeypatch)
    assert "third" in registry.available("imputer")
    monkeypatch.setenv(registry.DISABLE_AUTOLOAD_ENV, "1")
    names = registry.available("imputer")
    assert {"linear", "smooth"} <= set(names)
    assert "third" not in names and "rts" not in names
    assert "cv" not in registry.available("predictor")
    plugins, _ = registry.list_plugins()
    assert {p["distribution"] for p in plugins} == {"t2fpv-bench"}
    with pytest.raises(PluginError, match="T2FPV_BENCH_DISABLE_PLUGIN_AUTOLOAD"):
        registry.load_plugin("imputer", "rts")
    # an explicit path still loads
    assert registry.load_plugin("imputer", "t2fpv_example.rts:KalmanRTSImputer").name == "rts"
    monkeypatch.setenv(registry.DISABLE_AUTOLOAD_ENV, "0")
    assert "rts" in registry.available("imputer")


def test_entry_points_without_distribution(monkeypatch) -> None:
    ep = importlib.metadata.EntryPoint(
        name="bare", value="t2fpv_example.cv:ConstantVelocityPredictor",
        group="t2fpv_bench.predictors")
    real = importlib.metadata.entry_points

    def fake(**kw):
        found = list(real(**kw))
        return found + [ep] if kw.get("group") == "t2fpv_bench.predictors" else found

    monkeypatch.setattr(importlib.metadata, "entry_points", fake)
    specs, conflicts = registry.discover("predictor")
    assert specs["bare"].distribution is None and not conflicts
    assert registry.load_plugin("predictor", "bare").name == "cv"
    # the autoload switch treats an entry point of unknown origin as third-party
    monkeypatch.setenv(registry.DISABLE_AUTOLOAD_ENV, "1")
    assert "bare" not in registry.available("predictor")


def test_unknown_name_without_a_close_one_lists_the_available_after_a_separator() -> None:
    names = registry.available("predictor")
    with pytest.raises(PluginError) as info:
        registry.load_plugin("predictor", "nosuch")
    assert str(info.value).startswith(
        f"unknown predictor plugin 'nosuch'; available: {', '.join(sorted(names))}")
    with pytest.raises(PluginError) as info:
        registry.load_plugin("imputer", "lnear")
    assert "did you mean 'linear'? available: " in str(info.value)
