"""The comparison with the paper: Kendall's tau-b of our Table III cells against the paper's
(minADE, and minFDE apart), the paper's orderings as carried over / not carried over / not
measurable, only complete 5-fold rows of the paper's protocol or a budget profile counted, the
spread over seeds beside the mean, CoFE's paired interval taken from the report, and all of it
in the leaderboard's outputs and the report.

Every test names the plausible bug it catches; each was checked to fail with that bug planted
once."""

from __future__ import annotations

import inspect
import json
import math
import re
import statistics
from itertools import combinations
from pathlib import Path

import pytest

from t2fpv_bench import cli
from t2fpv_bench.dataset import Dataset
from t2fpv_bench.raw import FOLDS
from t2fpv_bench.reports import leaderboard as lb
from t2fpv_bench.reports import orderings as od
from t2fpv_bench.reports import report as rp
from t2fpv_bench.reports.paper import (
    COFE_VARIANT_DEFAULTS,
    PAPER_TABLE_III,
    PAPER_TABLE_V,
    table5_variant,
)
from t2fpv_bench.reports.protocol import BUDGET_PROFILES
from t2fpv_bench.reports.submissions import Entry
from tests.reports.support import cell_entry, make_run, paper_like_entries

REPO = Path(__file__).resolve().parents[2]


def _compare(entries: list[Entry]) -> dict:
    (group,) = lb.build_groups(entries)
    result = lb.comparison(group)
    assert result is not None
    return result


def _tau_b(x: list[float], y: list[float]) -> float:
    """Kendall's tau-b by its definition, for the tests only."""
    nc = nd = tx = ty = 0
    for i, j in combinations(range(len(x)), 2):
        dx, dy = x[i] - x[j], y[i] - y[j]
        if dx == 0 and dy == 0:
            continue
        if dx == 0:
            tx += 1
        elif dy == 0:
            ty += 1
        elif (dx > 0) == (dy > 0):
            nc += 1
        else:
            nd += 1
    return (nc - nd) / math.sqrt((nc + nd + tx) * (nc + nd + ty))


# Catches: tau computed on minFDE where minADE is asked (or the paper's FDE column used for the
# ADE tau), and n counting cells that are not there.
def test_tau_is_over_the_cells_present_in_both_per_metric() -> None:
    ours_ade = {k: v[0] for k, v in PAPER_TABLE_III.items()}  # the paper's own ADE order
    keys = [k for k in PAPER_TABLE_III if k[0] != "avrnn"]
    # our FDE in the reverse order of our ADE
    entries = [cell_entry(*k, ours_ade[k] + 0.05, 5.0 - ours_ade[k]) for k in keys]
    c = _compare(entries)
    ra = c["rank_agreement"]
    assert ra["min_ade"]["n"] == ra["min_fde"]["n"] == 12 and ra["of"] == 18
    want_ade = _tau_b([ours_ade[k] for k in keys], [PAPER_TABLE_III[k][0] for k in keys])
    want_fde = _tau_b([5.0 - ours_ade[k] for k in keys], [PAPER_TABLE_III[k][1] for k in keys])
    assert ra["min_ade"]["tau"] == pytest.approx(want_ade, abs=1e-12)
    assert ra["min_fde"]["tau"] == pytest.approx(want_fde, abs=1e-12)
    assert ra["min_ade"]["tau"] > 0.9 and ra["min_fde"]["tau"] < -0.5
    summary = od.comparison_tables(c)[0]
    assert "over 12 of 18 cells" in summary.rows[0][2]
    assert [x["cell"] for x in c["cells"]][:2] == ["linear + VRNN", "linear + CoFE + VRNN"]


# Catches: ties broken (tau-a, or ties ranked by order of appearance) instead of tau-b; the
# paper ties at 0.82 (linear + CoFE + SGNet, NAOMI + SGNet) and our numbers tie here too.
def test_tau_b_handles_ties_on_both_sides() -> None:
    keys = [("sgnet", "linear", True), ("sgnet", "naomi", False), ("sgnet", "linear", False),
            ("sgnet", "naomi", True), ("sgnet", "smooth", False)]
    ours = [0.90, 0.95, 0.95, 0.80, 1.10]
    c = _compare([cell_entry(*k, v) for k, v in zip(keys, ours, strict=True)])
    paper = [PAPER_TABLE_III[k][0] for k in keys]
    want = _tau_b(ours, paper)
    assert want != pytest.approx(_tau_b_no_ties(ours, paper))  # the ties matter here
    assert c["rank_agreement"]["min_ade"]["tau"] == pytest.approx(want, abs=1e-12)
    ranks = {x["cell"]: (x["ours_rank"], x["paper_rank"]) for x in c["cells"]}
    assert ranks["NAOMI + SGNet"] == (3, 2) and ranks["linear + SGNet"] == (3, 5)
    assert ranks["linear + CoFE + SGNet"] == (2, 2)


def _tau_b_no_ties(x: list[float], y: list[float]) -> float:
    """tau-a: (concordant - discordant) over all pairs, what a tie-blind version gives."""
    n = len(x)
    s = sum((x[i] - x[j]) * (y[i] - y[j]) > 0 for i, j in combinations(range(n), 2)) - sum(
        (x[i] - x[j]) * (y[i] - y[j]) < 0 for i, j in combinations(range(n), 2))
    return s / (n * (n - 1) / 2)


# Catches: a partial-fold, smoke, custom or other-profile row counted (only complete 5-fold rows
# of the paper's protocol or a budget profile count).
def test_only_complete_rows_of_the_paper_protocol_or_a_budget_profile_count() -> None:
    assert _compare(paper_like_entries())["rank_agreement"]["min_ade"]["n"] == 18
    for profile in sorted(BUDGET_PROFILES):
        c = _compare(paper_like_entries(profile=profile))
        assert c["label"] == "budget profile" and len(c["cells"]) == 18
    for profile in ("smoke", "quick", "custom"):
        (group,) = lb.build_groups(paper_like_entries(profile=profile))
        assert lb.comparison(group) is None
        assert "no comparison with the paper" in lb.no_comparison(group)
    four = FOLDS[:4]
    (group,) = lb.build_groups(paper_like_entries(folds=four))
    assert lb.comparison(group) is None and lb.no_comparison(group).startswith(
        "no comparison with the paper: averaged over eth, hotel, univ, zara1 only")
    # rows pooled by the report over fewer folds (a seed stopped early) are left out, said so
    cands = [od.Candidate(lb.run_fields(e), od.Measured(e.name, 1.0, 2.0),
                          four if e.plugins["predictor"]["name"] == "vrnn" else FOLDS)
             for e in paper_like_entries()]
    c = od.compare("paper", cands)
    assert len(c["cells"]) == 12 and not any("VRNN" in x["cell"] and "A-VRNN" not in x["cell"]
                                             for x in c["cells"])
    assert sum("averaged over eth, hotel, univ, zara1 only" in n for n in c["left_out"]) == 6
    assert od.compare("smoke", cands) is None


# Catches: a flipped sign of the CoFE effect (without minus with), so that CoFE hurting reads
# as CoFE helping.
def test_cofe_helps_is_decided_by_with_minus_without() -> None:
    entries = [e for e in paper_like_entries(skip=("avrnn",)) if e.name != "smooth + cofe + vrnn"]
    entries.append(cell_entry("vrnn", "smooth", True, PAPER_TABLE_III[("vrnn", "smooth", False)][0]
                         + 0.3))  # CoFE hurts smooth + VRNN
    c = _compare(entries)
    by = {(x["predictor"], x["imputer"]): x for x in c["cofe"]}
    hurt = by[("vrnn", "smooth")]
    assert hurt["verdict"] == od.NOT_CARRIED and hurt["difference"] == pytest.approx(0.2)
    assert hurt["basis"] == od.UNPAIRED and hurt["interval"] is None
    helped = by[("sgnet", "linear")]
    assert helped["verdict"] == od.CARRIED and helped["difference"] == pytest.approx(-0.18)
    assert helped["paper"]["difference"] == pytest.approx(-0.18)
    assert c["summary"]["cofe"] == {"verdict": od.NOT_CARRIED, "counts": {
        od.CARRIED: 5, od.NOT_CARRIED: 1, od.NOT_MEASURABLE: 3}}


# Catches: a missing cell counted as "not carried over" instead of "not measurable", and the
# converse: a predictor beaten by a measured one called not measurable because a third is
# missing.
def test_a_missing_cell_is_not_measurable() -> None:
    entries = [e for e in paper_like_entries(skip=("avrnn",))
               if e.name not in ("naomi + sgnet", "smooth + vrnn")]
    entries.append(cell_entry("vrnn", "smooth", False, 0.5))  # VRNN beats SGNet in smooth's column
    c = _compare(entries)
    cols = {x["column"]: x for x in c["predictors"]}
    assert cols["linear"]["verdict"] == od.NOT_MEASURABLE  # A-VRNN missing, SGNet leads VRNN
    assert cols["linear"]["missing"] == ["linear + A-VRNN"]
    assert cols["smooth"]["verdict"] == od.NOT_CARRIED  # beaten, whatever A-VRNN would do
    assert cols["smooth"]["beaten_or_tied_by"] == ["VRNN"]
    assert cols["NAOMI"]["verdict"] == od.NOT_MEASURABLE  # the paper's best itself missing
    rows = {x["row"]: x for x in c["imputers"]}
    assert rows["SGNet without CoFE"]["verdict"] == od.NOT_MEASURABLE
    assert rows["A-VRNN with CoFE"]["verdict"] == od.NOT_MEASURABLE
    assert rows["VRNN with CoFE"]["verdict"] == od.CARRIED
    cofe = {(x["predictor"], x["imputer"]): x for x in c["cofe"]}
    assert cofe[("sgnet", "naomi")]["verdict"] == od.NOT_MEASURABLE
    assert cofe[("sgnet", "naomi")]["missing"] == ["NAOMI + SGNet"]
    assert c["summary"]["predictors"]["verdict"] == od.NOT_CARRIED


# Catches: ties broken in an ordering (equal read as lower): the paper's best must be strictly
# lower than each other to carry over.
def test_a_tie_is_not_an_ordering_carried_over() -> None:
    entries = [cell_entry("vrnn", "linear", False, 1.0), cell_entry("avrnn", "linear", False, 1.2),
               cell_entry("sgnet", "linear", False, 1.0)]
    col = {x["column"]: x for x in _compare(entries)["predictors"]}["linear"]
    assert col["verdict"] == od.NOT_CARRIED and col["beaten_or_tied_by"] == ["VRNN"]
    assert col["lead"] == 0.0
    off, on = cell_entry("sgnet", "naomi", False, 0.9), cell_entry("sgnet", "naomi", True, 0.9)
    cofe = {(x["predictor"], x["imputer"]): x for x in _compare([off, on])["cofe"]}
    assert cofe[("sgnet", "naomi")]["verdict"] == od.NOT_CARRIED


# Catches: the spread of the wrong thing beside the mean (ddof=0, the spread over folds, or
# minADE's spread shown for minFDE).
def test_the_spread_over_seeds_stands_beside_the_mean() -> None:
    a = {f: 1.0 for f in FOLDS}
    b = {**a, "eth": 2.0}  # per-seed averages 1.0 and 1.2
    entries = [cell_entry("sgnet", "linear", False, a, fde=2.0, seed=1),
               cell_entry("sgnet", "linear", False, b, fde=3.0, seed=2)]
    c = _compare(entries)
    (x,) = c["cells"]
    assert x["ours"]["seeds"] == [1, 2]
    assert x["ours"]["min_ade"] == pytest.approx(1.1)
    assert x["ours"]["ade_std"] == pytest.approx(statistics.stdev([1.0, 1.2]))
    assert x["ours"]["fde_std"] == pytest.approx(statistics.stdev([2.0, 3.0]))
    cofe = {(r[0], r[1]): r for r in od.comparison_tables(c)[2].rows}
    assert cofe[("SGNet", "linear")][2] == "1.100±0.141"
    single = _compare([cell_entry("sgnet", "linear", False, 1.0)])["cells"][0]["ours"]
    assert single["ade_std"] is None and single["fde_std"] is None


# Catches: a Table V variant read off the wrong option (stage and replace swapped, CoFE's
# defaults wrong), reversed pairs not reported, or another CoFE mode / corrector counted.
def test_table5_order_of_the_cofe_variants() -> None:
    v = {"none": 1.2, "separate/all": 1.3, "separate/missing": 1.1, "joint/all": 1.0,
         "joint/missing": 0.9}  # the paper's order

    def entries(values: dict[str, float]) -> list[Entry]:
        out = []
        for key, ade in values.items():
            if key == "none":
                out.append(cell_entry("sgnet", "linear", False, ade))
                continue
            stage, replace = key.split("/")
            opts = {k: x for k, x in (("stage", stage), ("replace", replace))
                    if x != COFE_VARIANT_DEFAULTS[k]}
            out.append(cell_entry("sgnet", "linear", True, ade, options=opts))
        return out

    t5 = _compare(entries(v))["table5"]
    assert t5["verdict"] == od.CARRIED and t5["pairs"] == {"held": 10, "reversed": 0,
                                                          "missing": 0}
    assert [r["ours_rank"] for r in t5["rows"]] == [r["paper_rank"] for r in t5["rows"]]
    assert t5["rank_agreement"]["tau"] == pytest.approx(1.0)
    swapped = {**v, "separate/missing": 1.25}  # now behind no CoFE
    t5 = _compare(entries(swapped))["table5"]
    assert t5["verdict"] == od.NOT_CARRIED and t5["reversed"] == [
        ["trained separately, only missing points", "no CoFE"]]
    t5 = _compare(entries({k: x for k, x in v.items() if k != "joint/all"}))["table5"]
    assert t5["verdict"] == od.NOT_MEASURABLE and t5["missing"] == ["E2E, every point"]
    # another mode, another corrector, or SGNet + smooth: no Table V row
    base = lb.run_fields(cell_entry("sgnet", "linear", True, 1.0))
    assert table5_variant(base) == "joint/missing"
    assert table5_variant({**base, "plugin_options": {"corrector": {"mode": "e2e"}}}) is None
    assert table5_variant({**base, "plugin_options": {"corrector": {"replace": "all"}}}) == (
        "joint/all")
    assert table5_variant({**base, "plugin_options": {"corrector": {"stage": "separate"}}}) == (
        "separate/missing")
    assert table5_variant(lb.run_fields(cell_entry("sgnet", "smooth", True, 1.0))) is None


# Catches: COFE_VARIANT_DEFAULTS drifting from CoFE's constructor (a default run would land
# in another Table V row).
def test_the_variant_defaults_are_cofes() -> None:
    from t2fpv_bench.correctors.cofe import CoFE

    params = inspect.signature(CoFE.__init__).parameters
    assert {k: params[k].default for k in COFE_VARIANT_DEFAULTS} == COFE_VARIANT_DEFAULTS


# Catches: a typo in the Table V constant (two rows' numbers swapped) against
# docs/reference.md, and Table V's E2E-only-missing / no-CoFE rows disagreeing with Table III.
def test_table5_constant_matches_the_reference_page() -> None:
    text = " ".join((REPO / "docs" / "reference.md").read_text().split())
    found = re.search(r"no CoFE (\S+)/(\S+); trained separately, replacing every point "
                      r"(\S+)/(\S+); separately, only missing points (\S+)/(\S+); E2E, every "
                      r"point (\S+)/(\S+); E2E, only missing points (\S+)/(\S+)\.", text)
    assert found, "docs/reference.md lost Table V's sentence"
    nums = [float(x) for x in found.groups()]
    keys = ["none", "separate/all", "separate/missing", "joint/all", "joint/missing"]
    assert {k: (nums[2 * i], nums[2 * i + 1]) for i, k in enumerate(keys)} == PAPER_TABLE_V
    assert PAPER_TABLE_V["none"] == PAPER_TABLE_III[("sgnet", "linear", False)]
    assert PAPER_TABLE_V["joint/missing"] == PAPER_TABLE_III[("sgnet", "linear", True)]


# Catches: two rows of one cell (another lr) both counted or one picked arbitrarily.
def test_two_rows_of_one_cell_leave_it_out() -> None:
    entries = [cell_entry("sgnet", "linear", False, 1.0, lr="1e-4"),
               cell_entry("sgnet", "linear", False, 0.5, lr="1e-3"),
               cell_entry("sgnet", "naomi", False, 0.9)]
    c = _compare(entries)
    assert [x["cell"] for x in c["cells"]] == ["NAOMI + SGNet"]
    assert c["left_out"] == [  # said once, though the cell is Table V's 'no CoFE' too
        "2 rows are linear + SGNet (linear + sgnet (training.lr=1e-3); linear + sgnet "
        "(training.lr=1e-4)): left out, as none of them is the one to compare"]
    assert c["table5"]["rows"][0]["ours"] is None


# Catches: the comparison wired into one output only (it must be in the Markdown, the HTML,
# the JSON and the printed text), or shown for a group that does not count.
def test_the_leaderboard_outputs_hold_the_comparison(tmp_path: Path, capsys,
                                                      monkeypatch) -> None:
    from t2fpv_bench.reports import submissions

    entries = paper_like_entries(skip=("avrnn",)) + paper_like_entries(profile="quick")
    monkeypatch.setattr(submissions, "load_entries", lambda _: entries)
    assert cli.main(["leaderboard", "subs", "--out", str(tmp_path / "results")]) == 0
    printed = capsys.readouterr().out
    assert "(a) CoFE lowers minADE for each predictor x imputer" in printed
    assert "no comparison with the paper: quick profile rows" in printed
    data = json.loads((tmp_path / "results" / "leaderboard.json").read_text())
    paper, quick = data["groups"]
    assert paper["profile"] == "paper" and paper["comparison"]["summary"]["cofe"][
        "verdict"] == od.NOT_MEASURABLE
    assert paper["comparison"]["rank_agreement"]["min_ade"]["n"] == 12
    assert quick["comparison"] is None and "quick profile" in quick["comparison_note"]
    md = (tmp_path / "results" / "leaderboard.md").read_text()
    assert md.count("### Comparison with the paper") == 1 and "over 12 of 18 cells" in md
    assert "No comparison with the paper: quick profile rows" in md
    html = (tmp_path / "results" / "leaderboard.html").read_text()
    assert 'id="compare-1-1"' in html and "over 12 of 18 cells" in html
    assert 'id="compare-2-1"' not in html


# Catches: the report's CoFE difference not the paired one it computed (recomputed, unpaired
# although the predictions are there, or the pair of a CoFE variant taken for the faithful
# CoFE's), and the comparison missing from the report's page and --json.
def test_the_report_pairs_cofe_with_its_own_bootstrap(tiny_report_ds: Path, tmp_path: Path,
                                                      capsys) -> None:
    root = tmp_path / "runs"
    for seed in (1, 2):
        make_run(root, tiny_report_ds, seed=seed, folds=FOLDS, profile="paper")
        make_run(root, tiny_report_ds, corrector="cofe", seed=seed, folds=FOLDS,
                 profile="paper")
    make_run(root, tiny_report_ds, corrector="cofe", seed=1, folds=FOLDS, profile="paper",
             corrector_options={"stage": "separate"}, base=1.6)  # CoFE variant: worse
    make_run(root, tiny_report_ds, seed=1, folds=("eth",), profile="quick")
    ctx = rp.build_report([root], Dataset.open(tiny_report_ds))
    (c,) = ctx["comparison_data"]
    item = next(x for x in c["cofe"] if (x["predictor"], x["imputer"]) == ("vrnn", "linear"))
    effect = next(e for e in ctx["cofe_data"] if e["corrector"] == "cofe")
    assert item["basis"] == od.PAIRED and item["verdict"] == od.CARRIED
    assert item["difference"] == effect["average"]["mean"]
    assert item["interval"] == {"lo": effect["average"]["lo"], "hi": effect["average"]["hi"],
                                "level": 0.95, "unit": "block", "seeds": [1, 2]}
    assert item["difference"] == pytest.approx(item["with"]["min_ade"] -
                                               item["without"]["min_ade"])
    assert [x["cell"] for x in c["cells"]] == ["linear + VRNN", "linear + CoFE + VRNN"]
    assert ctx["comparison_notes"] == [
        "profile quick: no comparison with the paper: quick profile rows are neither the "
        "paper's protocol nor a budget profile, the only rows that count"]
    # without the dataset: the difference of the averages, marked unpaired
    (plain,) = rp.build_report([root])["comparison_data"]
    unpaired = next(x for x in plain["cofe"] if x["predictor"] == "vrnn"
                    and x["imputer"] == "linear")
    assert unpaired["basis"] == od.UNPAIRED and unpaired["interval"] is None
    out = tmp_path / "report.html"
    assert cli.main(["report", str(root), "--dataset", str(tiny_report_ds), "--out", str(out),
                     "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["comparison"][0]["cofe"][0]["basis"] == od.PAIRED
    page = out.read_text()
    assert 'id="comparison"' in page and 'id="compare-1"' in page
    assert any(t["title"].startswith("Comparison with the paper") for t in printed["tables"])
