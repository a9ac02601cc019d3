"""Every built-in plugin passes the conformance kit, found through the registry: a new built-in
is covered once it has its module and its entry-point line, with nothing to list here."""

from __future__ import annotations

import pytest

from t2fpv_bench.testing import builtin_plugins, iter_checks, parametrize_builtins
from tests.test_registry import fake_dist, unique

PAPER_BUILTINS = {("imputer", "linear"), ("imputer", "smooth"), ("imputer", "naomi"),
                  ("corrector", "cofe"), ("predictor", "vrnn"), ("predictor", "avrnn"),
                  ("predictor", "sgnet")}
#: Built-ins beyond the paper's (docs/egofix.md).
EXTRA_BUILTINS = {("corrector", "egofix")}


@parametrize_builtins()
def test_builtin_conforms(check) -> None:
    check()


def test_the_seven_paper_builtins_and_egofix_are_registered() -> None:
    assert {(kind, name) for kind, name, _ in builtin_plugins()} == PAPER_BUILTINS | EXTRA_BUILTINS


def test_a_new_builtin_needs_only_its_module_and_entry_point(tmp_path, monkeypatch) -> None:
    mod = unique(tmp_path, "throwaway_builtin")
    fake_dist(tmp_path, "t2fpv-bench", {"t2fpv_bench.imputers": {"throwaway": f"{mod}:Fill"}},
              {mod: """
                  import numpy as np
                  from t2fpv_bench.api import Imputer
                  from t2fpv_bench.interp import fill_linear

                  class Fill(Imputer):
                      name = "throwaway"
                      version = "0"
                      api_version = 1

                      def impute(self, batch):
                          return fill_linear(np.asarray(batch.obs), np.asarray(batch.valid))
              """}, monkeypatch)
    found = {(kind, name): cls for kind, name, cls in builtin_plugins()}
    assert ("imputer", "throwaway") in found
    mark = parametrize_builtins()
    ids = [p.id for p in mark.args[1]]
    names = [c.name for c in iter_checks(found["imputer", "throwaway"], "imputer", "throwaway")]
    assert [f"imputer-throwaway-{n}" for n in names] == [i for i in ids if "throwaway" in i]
    for param in mark.args[1]:
        if "throwaway" in param.id:
            param.values[0]()  # the throwaway plugin conforms


def test_declared_expected_failure_is_reported_not_raised() -> None:
    from t2fpv_bench.imputers.linear import LinearImputer
    from t2fpv_bench.testing import ConformanceError, check_imputer, run_checks

    class Moves(LinearImputer):
        name = "moves"
        version = "0"
        api_version = 1
        expected_failed_checks = {c: "returns shifted points on purpose" for c in
                                  ("keeps_observed", "ego_only_scenes", "three_valid_points")}

        def impute(self, batch):
            return super().impute(batch) + 1.0

    check_imputer(Moves)  # the declared failure is skipped
    result = {r.name: r for r in run_checks(Moves)}["keeps_observed"]
    assert not result.passed and result.expected_failure == "returns shifted points on purpose"

    class Wrong(Moves):
        expected_failed_checks = {"no_such_check": "x"}

    with pytest.raises(ConformanceError, match="not a imputer check|not an imputer check"):
        check_imputer(Wrong)
