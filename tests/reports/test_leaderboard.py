"""The leaderboard: ranked by average minADE, ties sharing a rank, seeds pooled (and only
seeds: training settings make another row), rows labelled by what they are, the paper's
number only beside complete 5-fold rows, harness baselines in every group of their dataset,
other datasets/profiles/folds grouped apart, stale datasets said so, what the entries store
shown, results/ replaced all at once (never by empty pages), injected markup escaped."""

from __future__ import annotations

import hashlib
import json
import math
import shutil
import statistics
from pathlib import Path

import pytest

from t2fpv_bench import cli
from t2fpv_bench.dataset.format import BUILDER_VERSION
from t2fpv_bench.raw import FOLDS
from t2fpv_bench.reports import leaderboard as lb
from t2fpv_bench.reports.baselines import dataset_family
from t2fpv_bench.reports.groups import BEV_REFERENCE
from t2fpv_bench.reports.methods import collect_runs, group_methods, method_average
from t2fpv_bench.reports.protocol import BUDGET_PROFILES, protocol_label
from t2fpv_bench.reports.submissions import (
    Entry,
    EntryError,
    load_entries,
    record_entry,
    write_entry,
)
from t2fpv_bench.training.profiles import PROFILES
from tests.reports.support import cell_entry, make_run

REPO = Path(__file__).resolve().parents[2]
HASH_A, HASH_B = "a" * 64, "b" * 64


def _submit_all(runs: list[Path], subs: Path) -> None:
    for i, r in enumerate(runs):
        rec, name = record_entry(r)
        write_entry(rec, subs, f"{i}-{name}")


def _entry(name: str, ade: float | dict[str, float], folds: tuple[str, ...] = FOLDS,
           dataset: str = HASH_A, profile: str = "paper", seed: int | None = None,
           method: str | None = None, builder: int | None = BUILDER_VERSION,
           kind: str = "external", sha: str | None = None, meta: dict | None = None) -> Entry:
    """An entry view with hand-set numbers: minADE ``ade`` per fold, minFDE twice that."""
    per = ade if isinstance(ade, dict) else dict.fromkeys(folds, ade)
    return Entry(name=name, kind=kind, path=Path(f"{name}-{seed}.json"),
                 method=method or f"{kind}:{name}", seed=seed, profile=profile,
                 dataset_hash=dataset, dataset_source="sim",
                 folds={f: {"min_ade": per[f], "min_fde": 2 * per[f]} for f in folds},
                 predictions_sha256={"all": sha or hashlib.sha256(
                     f"{name}{seed}".encode()).hexdigest()},
                 builder_version=builder, meta=meta or {})


@pytest.fixture(scope="module")
def subs(grid: Path, tiny_report_ds: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    extra = tmp_path_factory.mktemp("extra")
    five = tmp_path_factory.mktemp("five")
    runs = sorted(grid.iterdir()) + [
        make_run(extra, tiny_report_ds, imputer="smooth", predictor="sgnet", folds=("eth",
                                                                                    "hotel"),
                 base=2.0),
        make_run(extra, tiny_report_ds, folds=("eth", "hotel"), profile="smoke", base=0.1),
        make_run(extra, tiny_report_ds, folds=("eth",), base=0.2),
        make_run(extra, tiny_report_ds, predictor_name="<script>alert(1)</script>",
                 predictor_distribution="evil", folds=("eth", "hotel"), base=1.5),
        make_run(five, tiny_report_ds, corrector="cofe", seed=1, folds=FOLDS, profile="paper",
                 base=0.9),
        make_run(five, tiny_report_ds, corrector="cofe", seed=2, folds=FOLDS, profile="paper",
                 base=0.9),
        make_run(five, tiny_report_ds, imputer="smooth", predictor="sgnet", folds=FOLDS,
                 base=2.1),
    ]
    out = tmp_path_factory.mktemp("subs")
    _submit_all(runs, out)
    return out


def _by_key(groups: list[lb.Group]) -> dict[tuple[str, tuple[str, ...]], lb.Group]:
    return {(g.profile, g.folds): g for g in groups}


def test_ranking_seeds_labels_and_paper_rows(subs: Path) -> None:
    groups = lb.build_groups(load_entries(subs))
    assert (groups[0].profile, groups[0].folds) == ("paper", FOLDS)  # the paper's protocol first
    by = _by_key(groups)
    paper = by[("paper", FOLDS)]
    cofe = paper.rows[0]
    assert cofe.name == "linear + cofe + vrnn" and cofe.seeds == [1, 2]
    assert cofe.label == "paper protocol" and cofe.kind == "run" and cofe.cell is not None
    per_seed = [sum(e.folds[f]["min_ade"] for f in FOLDS) / 5 for e in cofe.entries]
    assert cofe.min_ade == pytest.approx(sum(per_seed) / 2)
    table = lb.ranking_table(paper)
    assert [r[2] for r in table.rows] == ["run", "paper"]
    assert table.rows[1][-5:-3] == ["1.31", "1.84"] and table.rows[1][3] == "paper's number"
    quick5 = by[("quick", FOLDS)]
    assert [r.label for r in quick5.rows] == ["quick profile"]
    assert [r[2] for r in lb.ranking_table(quick5).rows] == ["run", "paper"]  # beside it
    partial = by[("quick", ("eth", "hotel"))]
    names = [r.name for r in partial.rows]
    assert names[0] == "linear + cofe + vrnn" and names[-1] == "smooth + sgnet"
    assert [r.min_ade for r in partial.rows] == sorted(r.min_ade for r in partial.rows)
    assert {r.label for r in partial.rows} == {"partial folds"}
    assert all(r.cell is None for r in partial.rows)  # never the paper's number beside them
    assert "paper" not in [r[2] for r in lb.ranking_table(partial).rows]
    assert lb.table3(partial) is None and lb.table3(paper) is not None
    assert by[("smoke", ("eth", "hotel"))].label == "partial folds"
    assert "another training profile (smoke, not paper)" in " ".join(
        by[("smoke", ("eth", "hotel"))].differs)
    assert "averaged over other folds (eth, not eth, hotel, univ, zara1, zara2)" in " ".join(
        by[("quick", ("eth",))].differs)
    texts = lb.render_outputs(groups, "subs")
    assert not any("reproduced" in t for t in texts.values())


def test_protocol_labels_say_what_a_row_is() -> None:
    assert protocol_label("paper", FOLDS) == "paper protocol"
    assert {protocol_label(p, FOLDS) for p in BUDGET_PROFILES} == {"budget profile"}
    assert protocol_label("smoke", FOLDS) == "smoke"
    assert protocol_label("quick", FOLDS) == "quick profile"
    assert protocol_label("paper", ("eth", "hotel", "univ", "zara1")) == "partial folds"
    assert protocol_label("untrained", FOLDS) == "untrained"


def test_training_settings_make_another_row(tiny_report_ds: Path, tmp_path: Path) -> None:
    runs = [make_run(tmp_path / "runs", tiny_report_ds, seed=1),
            make_run(tmp_path / "runs", tiny_report_ds, seed=2),
            make_run(tmp_path / "runs", tiny_report_ds, seed=2, lr=0.01, base=1.1)]
    _submit_all(runs, tmp_path / "subs")
    (group,) = lb.build_groups(load_entries(tmp_path / "subs"))
    rows = {r.name: r.seeds for r in group.rows}
    assert rows == {"linear + vrnn (training.lr=1e-05)": [1, 2],
                    "linear + vrnn (training.lr=0.01)": [2]}
    # the report's methods: the same split, the same labels
    methods = {m.label: m.seeds for m in group_methods(collect_runs([tmp_path / "runs"]))}
    assert methods == rows


def test_ties_share_a_rank() -> None:
    (group,) = lb.build_groups([_entry("b", 1.0), _entry("a", 1.0), _entry("c", 2.0),
                                _entry("d", 2.5)])
    assert [(r.name, r.rank) for r in group.rows] == [("a", 1), ("b", 1), ("c", 3), ("d", 4)]


def test_groups_respect_the_dataset_hash() -> None:
    groups = lb.build_groups([_entry("x", 1.0, dataset=HASH_A), _entry("y", 2.0, dataset=HASH_A),
                              _entry("z", 0.5, dataset=HASH_B)])
    assert [(g.dataset_hash, [r.name for r in g.rows]) for g in groups] == [
        (HASH_A, ["x", "y"]), (HASH_B, ["z"])]
    assert groups[1].differs == ["another dataset (bbbbbbbbbbbb, not aaaaaaaaaaaa): other "
                                 "test agents"]


def test_the_seed_spread_is_the_sample_standard_deviation(grid: Path) -> None:
    folds = ("eth", "hotel")
    seeds = [_entry("m", {"eth": 1.0, "hotel": 1.0}, folds, seed=1, method="run:m", kind="run"),
             _entry("m", {"eth": 1.0, "hotel": 2.0}, folds, seed=2, method="run:m", kind="run")]
    (group,) = lb.build_groups(seeds)
    row = group.rows[0]
    # per-seed averages 1.0 and 1.5: sample std 0.5 / sqrt(2) (ddof=0 would give 0.25)
    assert row.ade_std == pytest.approx(0.5 / math.sqrt(2), abs=1e-12)
    assert row.min_ade == pytest.approx(1.25, abs=1e-12)
    # the report's methods: the same spread over the two seeds of linear + vrnn
    method = next(m for m in group_methods(collect_runs([grid])) if not m.cofe)
    per_seed = [statistics.mean(r.folds[f]["test"]["min_ade"] for f in folds)
                for r in method.runs]
    mean, std = method_average(method, lambda fr: fr["test"]["min_ade"])
    assert std == pytest.approx(statistics.stdev(per_seed), rel=1e-12)
    assert mean == pytest.approx(statistics.mean(per_seed), rel=1e-12)


def test_baselines_join_every_group_of_their_dataset() -> None:
    base = _entry("linear + cv (harness baseline)", {"eth": 1.0, "hotel": 2.0, "univ": 3.0,
                                                     "zara1": 4.0, "zara2": 5.0},
                  profile="untrained", kind="baseline", method="baseline:linear+cv")
    groups = lb.build_groups([_entry("m", 2.5), _entry("q", 1.0, ("eth", "hotel"),
                                                       profile="quick"),
                              _entry("z", 1.0, dataset=HASH_B), base])
    by = {(g.dataset_hash, g.profile, g.folds): g for g in groups}
    five = by[(HASH_A, "paper", FOLDS)]
    assert [(r.name, r.rank, r.min_ade) for r in five.rows] == [
        ("m", 1, 2.5), ("linear + cv (harness baseline)", 2, 3.0)]
    # catches: the baseline labelled with what the group's trained rows are ("paper
    # protocol", "budget profile"), which its untrained numbers are not
    assert [r.label for r in five.rows] == ["paper protocol", "untrained"]
    two = by[(HASH_A, "quick", ("eth", "hotel"))]
    assert [(r.kind, r.min_ade) for r in two.rows] == [("external", 1.0), ("baseline", 1.5)]
    assert [r.label for r in two.rows] == ["partial folds"] * 2
    # catches: the baseline's row labelled with the group's training profile (it trained
    # under none), in the ranking table and in the CSV of every group
    table = lb.ranking_table(two)
    prof = table.columns.index("profile")
    assert [row[prof] for row in table.rows] == ["quick", "untrained"]
    assert lb._csv_all([two]).splitlines()[-1].split(",")[-4] == "untrained"
    assert [r.name for r in by[(HASH_B, "paper", FOLDS)].rows] == ["z"]  # another dataset
    (alone,) = lb.build_groups([base])  # no other entry on its dataset: a group of its own
    assert alone.label == "untrained" and alone.rows[0].min_ade == 3.0
    # only partial-fold groups on its dataset: the baseline still gets its 5-fold group, and
    # a sim group leads a bev one (catches: the baseline's 5-fold average shown nowhere once
    # any run of its dataset exists, the first group taken from another source)
    bev = _entry("cv bev", 0.5, dataset="0" * 64, profile="untrained", kind="baseline",
                 method="baseline:bev")
    bev.dataset_source = "bev"
    part = lb.build_groups([bev, _entry("q", 1.0, ("univ",), profile="fast"), base])
    first = part[0]
    assert (first.dataset_hash, first.profile, first.folds) == (HASH_A, "untrained", FOLDS)
    assert [(r.kind, r.min_ade) for r in first.rows] == [("baseline", 3.0)]
    univ = next(g for g in part if g.folds == ("univ",))
    assert [(r.kind, r.min_ade) for r in univ.rows] == [("external", 1.0), ("baseline", 3.0)]


def test_a_bev_baseline_of_the_same_family_stands_beside_the_sim_groups() -> None:
    def base(dataset: str, source: str, family: str, ade: float) -> Entry:
        e = _entry(f"cv {source} {family}", ade, dataset=dataset, profile="untrained",
                   kind="baseline", method=f"baseline:{dataset}")
        e.dataset_source, e.family = source, family
        return e

    groups = lb.build_groups([_entry("m", 2.0), _entry("q", 1.0, ("eth", "hotel"),
                                                       profile="quick"),
                              base(HASH_A, "sim", "f" * 64, 3.0),
                              base(HASH_B, "bev", "f" * 64, 0.5),
                              base("c" * 64, "bev", "e" * 64, 0.1)])  # another family
    by = {(g.dataset_hash, g.profile): g for g in groups}
    for key in ((HASH_A, "paper"), (HASH_A, "quick")):
        refs = by[key].references
        assert [(r.name, r.kind, r.min_ade) for r in refs] == [(f"cv bev {'f' * 64}",
                                                                 "reference", 0.5)]
        assert by[key].rows[-1].kind == "baseline"  # the sim baseline is ranked, bev is not
        table = lb.ranking_table(by[key])
        assert table.rows[-1][:4] == [None, f"cv bev {'f' * 64}", "reference", BEV_REFERENCE]
    assert by[(HASH_B, "untrained")].references == []  # its own group, nothing beside it
    manifest = {"raw_values": {"a": "1"}, "seed": 0}

    class Fake:
        def __init__(self, source: str) -> None:
            self.manifest, self.builder_version = {**manifest, "source": source}, 4

    assert dataset_family(Fake("sim")) == dataset_family(Fake("bev"))


def test_stale_groups_say_so(tmp_path: Path) -> None:
    groups = lb.build_groups([_entry("old", 0.5, dataset=HASH_B, builder=1),
                              _entry("new", 1.0)])
    assert [g.dataset_hash for g in groups] == [HASH_A, HASH_B]  # current datasets first
    assert groups[0].stale is None
    assert groups[1].stale == (f"dataset of builder 1, no longer built by this version "
                               f"(builder {BUILDER_VERSION})")
    texts = lb.render_outputs(groups, "subs")
    for name in ("leaderboard.html", "leaderboard.md"):
        assert texts[name].count("Stale: dataset of builder 1, no longer built") == 1
    assert json.loads(texts["leaderboard.json"])["groups"][1]["stale"] == groups[1].stale
    committed = [g for g in lb.build_groups(load_entries(REPO / "submissions"))
                 if any(r.kind == "run" for r in g.rows)]
    old = [g for g in committed if g.dataset_hash.startswith("b0f2a05a")]  # builder 1's runs
    assert old and all(g.stale and "builder 1," in g.stale for g in old)
    assert all(g.stale is None for g in committed if g not in old)  # builder 4's runs


def test_the_same_predictions_under_two_names_are_flagged() -> None:
    (group,) = lb.build_groups([_entry("mine", 1.0, sha="f" * 64), _entry("copy", 1.2,
                                                                         sha="f" * 64),
                                _entry("other", 1.1)])
    flags = {r.name: r.flags for r in group.rows}
    assert flags["mine"] == ["same predictions file (sha256 ffffffffffff...) as copy-None.json"]
    assert flags["copy"] == ["same predictions file (sha256 ffffffffffff...) as mine-None.json"]
    assert flags["other"] == []
    assert "copy: same predictions file" in " ".join(lb.ranking_table(group).notes)


def test_what_the_entries_store_is_shown(subs: Path, tmp_path: Path) -> None:
    entries = load_entries(subs)
    ext = _entry("ext", 0.9, meta={"paper": "https://arxiv.org/abs/2306.07264",
                                   "code": "javascript:alert(1)", "x": "http://"})
    ext.submitted, ext.package_version = "2026-01-31T12:00:00+00:00", "9.9.9"
    ext.git_commit, ext.git_dirty = "0123456789abcdef", True
    groups = lb.build_groups(entries + [ext])
    texts = lb.render_outputs(groups, "subs")
    html, md = texts["leaderboard.html"], texts["leaderboard.md"]
    assert '<a href="https://arxiv.org/abs/2306.07264" rel="noopener noreferrer nofollow">' in html
    assert 'href="javascript' not in html and "code: javascript:alert(1)" in html
    assert 'href="http://"' not in html
    assert html.count("<a href=") == 1
    for text in (html, md):
        assert "2026-01-31T12:00:00+00:00" in text and "9.9.9" in text
        assert "0123456789ab (dirty)" in text and "not recorded" in text  # runs: no date
        assert f"builder {BUILDER_VERSION}, {entries[0].dataset_hash[:12]}" in text
        assert f"profile paper: {PROFILES['paper'].description}" in text
    assert lb.meta_link("https://x.org/a?b=1") == "https://x.org/a?b=1"
    for bad in ("javascript:alert(1)", "http://", "https://a b", "data:text/html,x",
                "ftp://x.org", "https://x.org/\"onmouseover=1", "https:///etc/passwd"):
        assert lb.meta_link(bad) is None


def test_outputs_are_written_and_markup_is_escaped(subs: Path, tmp_path: Path) -> None:
    out = tmp_path / "results"
    lb.write_leaderboard(load_entries(subs), out)
    assert sorted(p.name for p in out.iterdir()) == sorted(lb.OUTPUTS)
    html = (out / "leaderboard.html").read_text()
    assert "<script>alert(1)</script>" not in html and "<script" not in html
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in html
    assert "Not ranked together with group 1" in html and "another training profile" in html
    assert "Content-Security-Policy" in html and "http://" not in html.replace(
        "http://www.w3.org", "")
    tex = (out / "table3.tex").read_text()
    assert "\\begin{tabular}" in tex and "SGNet & ours & -- & -- & 2.300/2.300 & --" in tex
    assert "VRNN & paper & 1.51/2.08 & 1.31/1.84 &" in tex and "*" not in tex  # 5-fold only
    csv = (out / "leaderboard.csv").read_text().splitlines()
    assert csv[0].startswith("group,rank,entry,kind,label,seeds,eth minADE")
    data = json.loads((out / "leaderboard.json").read_text())
    assert len(data["groups"]) == 5
    assert "| rank | entry |" in (out / "leaderboard.md").read_text()


def test_results_are_never_half_written(subs: Path, tmp_path: Path, monkeypatch) -> None:
    out = tmp_path / "results"
    out.mkdir()
    (out / "leaderboard.md").write_text("old")
    (out / "keep.txt").write_text("mine")
    real = lb.render_outputs

    def broken(*a, **k):
        texts = real(*a, **k)
        texts["table3.tex"] = object()  # fails while writing, after other files were written
        return texts

    monkeypatch.setattr(lb, "render_outputs", broken)
    with pytest.raises(TypeError):
        lb.write_leaderboard(load_entries(subs), out)
    assert (out / "leaderboard.md").read_text() == "old"
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt", "leaderboard.md"]
    assert [p.name for p in tmp_path.iterdir()] == ["results"]  # no temporary left
    monkeypatch.setattr(lb, "render_outputs", real)
    lb.write_leaderboard(load_entries(subs), out)
    assert (out / "keep.txt").read_text() == "mine"
    assert (out / "leaderboard.md").read_text().startswith("# Leaderboard")


def test_an_empty_submissions_folder_never_replaces_a_leaderboard(subs: Path, tmp_path: Path,
                                                                 capsys) -> None:
    out = tmp_path / "results"
    lb.write_leaderboard(load_entries(subs), out)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(lb.OutputError, match=r"empty holds no entry \(\*\.json\); refusing to "
                                             "replace the leaderboard in .* --force"):
        lb.write_leaderboard(load_entries(empty), out, source=str(empty))
    assert cli.main(["leaderboard", str(empty), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--force" in err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty", "results"]
    assert cli.main(["leaderboard", str(empty), "--out", str(out), "--force"]) == 0
    assert "No entries." in (out / "leaderboard.html").read_text()
    fresh = tmp_path / "fresh"  # nothing to replace: empty pages are fine
    assert cli.main(["leaderboard", str(empty), "--out", str(fresh)]) == 0
    assert (fresh / "leaderboard.html").is_file()


def test_the_same_run_twice_is_refused(grid: Path, tmp_path: Path) -> None:
    run = next(iter(sorted(grid.iterdir())))
    rec, name = record_entry(run)
    path = write_entry(rec, tmp_path, name)
    with pytest.raises(EntryError, match="same predictions file"):
        write_entry(rec, tmp_path, name + "-copy")
    shutil.copy(path, tmp_path / "copy.json")  # placed by hand
    with pytest.raises(EntryError, match="are the same run"):
        lb.build_groups(load_entries(tmp_path))


def test_a_profile_defined_otherwise_names_what_differs() -> None:
    from t2fpv_bench.training.profiles import PROFILES

    paper = PROFILES["paper"].to_dict()
    old = {**paper, "epochs": 100, "description": "older words"}
    a, b = cell_entry("sgnet", "linear", False, 1.0), cell_entry("vrnn", "linear", False, 1.2)
    a.profile_definition, b.profile_definition = old, {**paper}
    base = _entry("linear + cv (harness baseline)", 1.5, profile="untrained", kind="baseline",
                  method="baseline:linear+cv", dataset="a" * 64)
    base.profile_definition = {"name": "untrained", "epochs": None}
    (group, *_) = [g for g in lb.build_groups([a, b, base]) if g.profile == "paper"]
    notes = lb.stored_table(group).notes
    # Catches: the note without the field that differs; the baseline (another profile by
    # design) flagged as a paper entry defined otherwise; words (description) counted.
    assert notes == [f"{b.path.name}: profile paper defined otherwise (this entry / the group: "
                     "epochs: None / 100) (None: each model's reference setting)"]
    b.profile_definition = {**old, "description": "other words"}
    assert lb.stored_table(lb.build_groups([a, b])[0]).notes == []


def test_a_run_entry_says_what_it_cost(subs: Path) -> None:
    entries = load_entries(subs)
    run = next(e for e in entries if e.kind == "run")
    rec = json.loads(run.path.read_text())
    folds = rec["folds"].values()
    # Catches: one fold's time taken for the run's, train and test swapped, a baseline or an
    # external entry given a cost it never recorded.
    assert run.compute["train_s"] == pytest.approx(sum(f["train_time_s"] for f in folds))
    assert run.compute["test_s"] == pytest.approx(sum(f["test_time_s"] for f in folds))
    assert _entry("ext", 0.9).compute is None
    run.compute = {"train_s": 5472.0, "imputer_s": 0.0, "test_s": 1116.0, "threads": 1,
                   "device": "cpu"}
    (group,) = [g for g in lb.build_groups([run]) if g.rows]
    row = next(r for r in lb.stored_table(group).rows if r[1] == run.path.name)
    assert row[-2] == "train 1.52 h + test 0.31 h (1 thread, cpu)"
    run.compute = {**run.compute, "imputer_s": 1800.0, "threads": 2}
    row = next(r for r in lb.stored_table(lb.build_groups([run])[0]).rows)
    assert row[-2] == "imputer 0.50 h + train 1.52 h + test 0.31 h (2 threads, cpu)"
