"""The built-in predictors as an earlier commit had them, loaded from git beside today's code,
so that a benchmark can time both in one run (``bench_inference.py``, ``bench_models.py``).

Each model file of the commit is executed as a private module (``_base_<commit>_<name>``) with
its imports of ``t2fpv_bench.nn`` and of the VRNN module redirected to the same commit's files,
so the old model runs the old building blocks too.  Outside a git checkout holding the commit
the caller's test is skipped.
"""

from __future__ import annotations

import subprocess
import sys
import types
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: The module each built-in predictor class lives in.
MODULES = {"sgnet": ("sgnet", "SGNetPredictor"), "vrnn": ("vrnn", "VRNNPredictor"),
           "avrnn": ("avrnn", "AVRNNPredictor")}


def _source(commit: str, path: str) -> str:
    try:
        return subprocess.run(["git", "-C", str(ROOT), "show", f"{commit}:{path}"],
                              capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip(f"the base code needs a git checkout holding commit {commit}")


def _module(commit: str, path: str, name: str, rename: dict[str, str]) -> types.ModuleType:
    full = f"_base_{commit}_{name}"
    if full in sys.modules:
        return sys.modules[full]
    src = _source(commit, path)
    for old, new in rename.items():
        src = src.replace(old, new)
    mod = types.ModuleType(full)
    sys.modules[full] = mod
    exec(compile(src, f"{commit}:{path}", "exec"), mod.__dict__)  # noqa: S102
    return mod


def base_class(model: str, commit: str) -> type:
    """The predictor class ``model`` (``sgnet``, ``vrnn``, ``avrnn``) of ``commit``."""
    nn_mod = _module(commit, "t2fpv_bench/nn.py", "nn", {})
    rename = {"from t2fpv_bench.nn import": f"from {nn_mod.__name__} import"}
    if model == "avrnn":
        vrnn = _module(commit, "t2fpv_bench/predictors/vrnn.py", "vrnn", rename)
        rename["from t2fpv_bench.predictors.vrnn import"] = f"from {vrnn.__name__} import"
    file, cls = MODULES[model]
    return getattr(_module(commit, f"t2fpv_bench/predictors/{file}.py", file, rename), cls)
