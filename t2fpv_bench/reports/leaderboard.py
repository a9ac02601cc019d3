"""The leaderboard: entries of ``submissions/`` ranked by average minADE, written to ``results/``.

The groups and their ranked rows come from :mod:`t2fpv_bench.reports.groups` (same dataset,
profile and folds; one row per method, seeds pooled; the harness baselines in every group of
their dataset); this module renders them: the ranking table per group, the paper's Table III
layout, the comparison with the paper, what the entries store, and the output files.

Rows are labelled by what they are (:func:`~t2fpv_bench.reports.protocol.protocol_label`:
``paper protocol``, ``budget profile``, ``smoke``, ``partial folds``, ...).  A complete 5-fold row
of the paper's built-in plugins with their faithful defaults is followed by the paper's Table III
number, marked ``paper``; rows averaged over fewer folds never are.

:func:`write_leaderboard` writes ``leaderboard.html``, ``leaderboard.md``, ``leaderboard.csv``,
``leaderboard.json`` and ``table3.tex`` into a temporary sibling directory and then swaps it in,
so ``results/`` is never half-written; an empty set of entries never replaces a leaderboard
without ``force``.
"""

from __future__ import annotations

import os
import re
import shutil
from dataclasses import replace
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from t2fpv_bench import __version__
from t2fpv_bench.atomic import hide_temporary, temp_sibling
from t2fpv_bench.errors import OutputError, os_error_line
from t2fpv_bench.jsonio import dumps
from t2fpv_bench.raw import FOLDS
from t2fpv_bench.reports.groups import (
    Group,
    Row,
    build_groups,
    definitions_agree,
    run_fields,
)
from t2fpv_bench.reports.html import HtmlTable, render
from t2fpv_bench.reports.identity import plugin_label
from t2fpv_bench.reports.orderings import (
    Candidate,
    Measured,
    compare,
    compared,
    comparison_note,
    comparison_tables,
)
from t2fpv_bench.reports.paper import PAPER_TABLE_III, cell_name, faithful_cell, table5_variant
from t2fpv_bench.reports.submissions import Entry
from t2fpv_bench.reports.table3 import Cell, table3_layout
from t2fpv_bench.tables import Table, md_escape
from t2fpv_bench.training.profiles import view_differences

#: Files :func:`write_leaderboard` writes.
OUTPUTS = ("leaderboard.html", "leaderboard.md", "leaderboard.csv", "leaderboard.json",
           "table3.tex")



def _row_profile(r: Row, group: Group) -> str:
    """The profile a row's entries were made under: the group's, but ``untrained`` for the
    harness baseline that every group of its dataset shows."""
    return r.entries[0].profile if r.entries else group.profile


def ranking_table(group: Group, wide: bool = False) -> Table:
    """The group's ranking.  Compact (``wide=False``): one ``minADE/minFDE`` text cell per
    fold; wide: numeric ``<fold> minADE`` and ``<fold> minFDE`` columns (CSV, JSON).  A
    complete 5-fold row of a Table III cell is followed by a ``paper`` row (5-fold average,
    not ranked); ``label`` says what each row's numbers are; a row's flags are notes."""
    fold_cols: list[str] = []
    for f in group.folds:
        fold_cols += [f"{f} minADE", f"{f} minFDE"] if wide else [f]
    cols = ["rank", "entry", "kind", "label", "seeds", *fold_cols, "avg minADE", "avg minFDE",
            "std ADE", "profile", "dataset"]
    table = Table(cols, title=group.title, digits=3)
    table.align = ["r", "l", "l", "l", "l", *["r"] * (len(fold_cols) + 3), "l", "l"]
    for r in group.rows:
        cells: list[Any] = []
        for f in group.folds:
            ade, fde = r.folds[f]
            cells += [ade, fde] if wide else [f"{ade:.3f}/{fde:.3f}"]
        seeds = ",".join(map(str, r.seeds)) or "-"
        table.add(r.rank, r.name, r.kind, r.label, seeds, *cells, r.min_ade, r.min_fde,
                  r.ade_std, _row_profile(r, group), group.dataset_hash[:12])
        if r.cell is not None:
            pade, pfde = PAPER_TABLE_III[r.cell]
            shown = (pade, pfde) if wide else (f"{pade:.2f}", f"{pfde:.2f}")  # as printed
            table.add(None, f"{cell_name(r.cell)} (paper, Table III)", "paper",
                      "paper's number", "-", *[None] * len(fold_cols), *shown, None,
                      "paper", "T2FPV-ETH")
        table.notes += [f"{r.name}: {flag}" for flag in r.flags]
    for r in group.references:
        cells = []
        for f in group.folds:
            ade, fde = r.folds[f]
            cells += [ade, fde] if wide else [f"{ade:.3f}/{fde:.3f}"]
        table.add(None, r.name, r.kind, r.label, "-", *cells, r.min_ade, r.min_fde, None,
                  r.entries[0].profile, r.entries[0].dataset_hash[:12])
    if group.folds != FOLDS:
        table.notes.append(f"averages over {', '.join(group.folds)} only; the paper's are "
                           "over all 5 folds (no paper number beside partial folds)")
    if group.stale:
        table.notes.append(group.stale)
    return table


def table3(group: Group) -> tuple[Table, list[int]] | None:
    """The paper's Table III layout (:func:`~t2fpv_bench.reports.table3.table3_layout`) of the
    group's runs, with the indices of its paper rows; None for a group averaged over fewer than
    the five folds (the paper's numbers stand only beside 5-fold averages) or without a run (an
    external entry names no plugins, so it has no place in the layout)."""
    if group.folds != FOLDS:
        return None
    cells = []
    for r in group.rows:
        e = r.entries[0]
        if e.kind != "run" or e.plugins is None:
            continue
        opts = e.plugin_options or {}
        corr = e.plugins.get("corrector")
        cells.append(Cell(plugin_label(e.plugins["predictor"], opts.get("predictor")),
                          plugin_label(e.plugins["imputer"], opts.get("imputer")),
                          None if corr is None else plugin_label(corr, opts.get("corrector")),
                          r.min_ade, r.min_fde, group.folds, r.cell))
    if not cells:
        return None
    return table3_layout(cells, f"Table III layout: minADE/minFDE; {group.title}")


def comparison(group: Group) -> dict[str, Any] | None:
    """How the group's runs compare with the paper
    (:func:`~t2fpv_bench.reports.orderings.compare`: rank agreement with Table III, the
    paper's orderings); None unless the group holds complete 5-fold rows of the paper's
    protocol or of a budget profile.  The leaderboard holds records only, not the predictions
    files, so CoFE's differences are unpaired."""
    if not compared(group.profile, group.folds):
        return None
    return compare(group.profile, [
        Candidate(run_fields(r.entries[0]), Measured(r.name, r.min_ade, r.min_fde, r.ade_std,
                                                     r.fde_std, tuple(r.seeds)), group.folds)
        for r in group.rows if r.kind == "run" and r.entries[0].plugins is not None])


def no_comparison(group: Group) -> str | None:
    """Why a group holding runs of the paper's cells gets no comparison (None otherwise)."""
    if compared(group.profile, group.folds):
        return None
    if not any(r.kind == "run" and r.entries[0].plugins is not None and (
            faithful_cell(run_fields(r.entries[0])) or table5_variant(run_fields(r.entries[0])))
               for r in group.rows):
        return None
    return comparison_note(group.profile, group.folds)


def meta_link(value: str) -> str | None:
    """``value`` as a link target when it is an ``http(s)://host...`` URL without spaces or
    quotes, else None (shown as text only)."""
    if not re.fullmatch(r"https?://[^\s<>\"'`\\]+", value):
        return None
    return value if urlsplit(value).netloc else None  # a host: not https:///path


def _git(e: Entry) -> str:
    if not e.git_commit:
        return "-"
    return f"{e.git_commit[:12]}{' (dirty)' if e.git_dirty else ''}"


def _meta_text(meta: dict[str, str]) -> str:
    return "; ".join(f"{k}={v}" for k, v in sorted(meta.items())) or "-"


def _hours(seconds: float) -> str:
    return f"{seconds / 3600:.2f} h"


def _compute_text(e: Entry) -> str:
    """A run's cost in words: ``train 1.52 h + test 0.31 h (1 thread, cpu)``, with the
    imputer's stage where it trained; ``-`` for other entries."""
    c = e.compute
    if c is None:
        return "-"
    parts = ([f"imputer {_hours(c['imputer_s'])}"] if c.get("imputer_s") else []) + [
        f"train {_hours(c['train_s'])}", f"test {_hours(c['test_s'])}"]
    threads = c.get("threads")
    where = ", ".join(x for x in (
        None if threads is None else f"{threads} thread{'s' if threads != 1 else ''}",
        c.get("device")) if x)
    return " + ".join(parts) + (f" ({where})" if where else "")


def stored_table(group: Group) -> Table:
    """What each entry of the group stores: file, kind, seed, submission date, harness
    version, dataset version (builder and hash), git commit (dirty flag), wall time (a run's
    train and test time over its folds) and ``--meta``."""
    table = Table(["entry", "file", "kind", "seed", "submitted", "harness", "dataset",
                   "git commit", "wall time", "meta"], title="What the entries store",
                  align=["l"] * 10)
    for r in group.rows:
        for e in r.entries:
            builder = "?" if e.builder_version is None else e.builder_version
            table.add(r.name, e.path.name, e.kind, e.seed, e.submitted or "not recorded",
                      e.package_version or "-", f"builder {builder}, {e.dataset_hash[:12]}",
                      _git(e), _compute_text(e), _meta_text(e.meta))
            if e.profile == group.profile and not definitions_agree(
                    e.profile_definition, group.profile_definition):
                differs = view_differences(e.profile_definition, group.profile_definition)
                none = " (None: each model's reference setting)" if any(
                    "None" in d for d in differs) else ""
                table.notes.append(f"{e.path.name}: profile {e.profile} defined otherwise "
                                   f"(this entry / the group: {'; '.join(differs)}){none}")
    return table


def profile_line(group: Group) -> str:
    """The group's profile definition in one line."""
    d = group.profile_definition or {}
    desc = d.get("description")
    return f"profile {group.profile}: {desc}" if desc else f"profile {group.profile}"


def leaderboard_data(groups: list[Group]) -> dict[str, Any]:
    """A JSON-ready description of the leaderboard: per group what it is (dataset, builder,
    staleness, profile and its definition, label, folds, what sets it apart), its ranked
    ``rows`` (each with its ``seeds`` and ``entries`` as lists, per-fold and average numbers,
    label and flags), apart from them the ``paper_rows`` (the paper's Table III number beside
    the row of rank ``beside_rank``) and the unranked ``references``, what the entries
    store, and the ``comparison`` with the paper (:func:`comparison`, or None with a
    ``comparison_note`` saying why where the group has runs of the paper's cells)."""
    def row(r: Row) -> dict[str, Any]:
        return {"rank": r.rank or None, "entry": r.name, "kind": r.kind, "label": r.label,
                "seeds": r.seeds, "entries": [e.path.name for e in r.entries],
                "folds": {f: {"min_ade": a, "min_fde": d} for f, (a, d) in r.folds.items()},
                "min_ade": r.min_ade, "min_fde": r.min_fde, "ade_std": r.ade_std,
                "flags": list(r.flags)}

    out = []
    for g in groups:
        paper = []
        for r in g.rows:
            if r.cell is not None:
                pade, pfde = PAPER_TABLE_III[r.cell]
                paper.append({"beside_rank": r.rank, "entry": f"{cell_name(r.cell)} (paper, "
                              "Table III)", "min_ade": pade, "min_fde": pfde,
                              "folds": list(FOLDS)})
        out.append({"title": g.title, "dataset_hash": g.dataset_hash,
                    "dataset_source": g.dataset_source, "builder_version": g.builder_version,
                    "stale": g.stale, "profile": g.profile,
                    "profile_definition": g.profile_definition, "label": g.label,
                    "folds": list(g.folds), "differs": g.differs,
                    "rows": [row(r) for r in g.rows], "paper_rows": paper,
                    "references": [row(r) for r in g.references],
                    "stored": stored_table(g).to_dict(), "comparison": comparison(g),
                    "comparison_note": no_comparison(g)})
    return {"generated_by": f"t2fpv-bench {__version__}", "groups": out}


def source_name(source: str | Path) -> str:
    """How the pages name the entries directory: one spelling for ``submissions`` and
    ``submissions/`` (or ``./submissions``)."""
    return Path(os.path.normpath(source)).as_posix()


def render_outputs(groups: list[Group], source: str) -> dict[str, str]:
    """The text of every file of :data:`OUTPUTS`."""
    source = source_name(source)
    md = [f"# Leaderboard\n\nGenerated by t2fpv-bench {__version__} from {md_escape(source)}. "
          "Ranked by average minADE (K = 20, metres); entries are ranked only against entries "
          "on the same dataset, profile and folds.\n"]
    tex = [f"% Table III layout from the leaderboard (t2fpv-bench {__version__})"]
    for i, g in enumerate(groups):
        md.append(f"## Group {i + 1}: {md_escape(g.title)}\n")
        if g.stale:
            md.append(md_escape(f"Stale: {g.stale}.") + "\n")
        md.append(md_escape(profile_line(g)) + "\n")
        if g.differs:
            md.append(md_escape("Not ranked with group 1: " + "; ".join(g.differs) + ".") + "\n")
        md.append(replace(ranking_table(g), title="").markdown() + "\n")
        md.append(stored_table(g).markdown() + "\n")
        t3 = table3(g)
        if t3 is not None:
            md.append(t3[0].markdown() + "\n")
            tex += ["", t3[0].latex()]
        comp = comparison(g)
        if comp is not None:
            md.append("### Comparison with the paper\n")
            md += [t.markdown() + "\n" for t in comparison_tables(comp)]
        elif (note := no_comparison(g)) is not None:
            md.append(md_escape(note[0].upper() + note[1:] + ".") + "\n")
    if len(tex) == 1:
        tex.append("% no run entry to lay out")
    html = render("leaderboard.html", groups=[_group_context(g, i) for i, g in
                                             enumerate(groups)],
                  source=source, version=__version__, outputs=OUTPUTS)
    return {"leaderboard.html": html, "leaderboard.md": "\n".join(md),
            "leaderboard.csv": _csv_all(groups) + "\n",
            "leaderboard.json": dumps(leaderboard_data(groups)) + "\n",
            "table3.tex": "\n".join(tex) + "\n"}


def _csv_all(groups: list[Group]) -> str:
    """One CSV for every group: a ``group`` column, then every fold's numeric columns."""
    cols = ["group", "rank", "entry", "kind", "label", "seeds"]
    for f in FOLDS:
        cols += [f"{f} minADE", f"{f} minFDE"]
    cols += ["avg minADE", "avg minFDE", "std ADE", "profile", "dataset", "builder", "folds"]
    table = Table(cols)
    for i, g in enumerate(groups, start=1):
        for r in g.rows:
            cells: list[Any] = []
            for f in FOLDS:
                cells += list(r.folds[f]) if f in r.folds else [None, None]
            table.add(i, r.rank, r.name, r.kind, r.label, ",".join(map(str, r.seeds)), *cells,
                      r.min_ade, r.min_fde, r.ade_std, _row_profile(r, g), g.dataset_hash,
                      g.builder_version, " ".join(g.folds))
            if r.cell is not None:
                pade, pfde = PAPER_TABLE_III[r.cell]
                table.add(i, None, f"{cell_name(r.cell)} (paper, Table III)", "paper",
                          "paper's number", "", *[None] * (2 * len(FOLDS)), pade, pfde, None,
                          "paper", "T2FPV-ETH", None, " ".join(FOLDS))
        for r in g.references:
            cells = []
            for f in FOLDS:
                cells += list(r.folds[f]) if f in r.folds else [None, None]
            e = r.entries[0]
            table.add(i, None, r.name, r.kind, r.label, "", *cells, r.min_ade, r.min_fde, None,
                      e.profile, e.dataset_hash, e.builder_version, " ".join(g.folds))
    return table.csv()


def _group_context(g: Group, i: int) -> dict[str, Any]:
    table = ranking_table(g)
    kinds = table.columns.index("kind")
    paper_rows = {j for j, r in enumerate(table.rows) if r[kinds] in ("paper", "reference")}
    best = {(j, c) for j, r in enumerate(table.rows) if r[0] == 1
            for c in range(len(table.columns))}
    t3 = table3(g)
    comp = comparison(g)
    st = stored_table(g)
    stored = [{"entry": row[0], "cells": [st.cell(v, thousands=False) for v in row[1:-1]],
               "meta": [{"key": k, "value": v, "href": meta_link(v)}
                        for k, v in sorted(e.meta.items())]}
              for row, e in zip(st.rows, [e for r in g.rows for e in r.entries], strict=True)]
    return {"index": i + 1, "title": g.title, "differs": g.differs, "stale": g.stale,
            "profile": profile_line(g),
            "table": HtmlTable(replace(table, title=""), bold=best, id=f"group-{i + 1}"
                               ).context(),
            "paper_rows": sorted(paper_rows),
            "stored": stored, "stored_columns": list(st.columns), "stored_notes": st.notes,
            "table3": HtmlTable(t3[0], id=f"table3-{i + 1}", paper_rows=t3[1]).context()
            if t3 else None,
            "comparison": None if comp is None else [
                HtmlTable(t, id=f"compare-{i + 1}-{j + 1}").context()
                for j, t in enumerate(comparison_tables(comp))],
            "comparison_note": no_comparison(g)}


def write_leaderboard(entries: list[Entry], out: str | Path, source: str = "submissions/",
                      force: bool = False) -> list[Group]:
    """Write every file of :data:`OUTPUTS` into ``out`` (a directory), all or nothing: the
    files go to a temporary sibling first, which then replaces ``out``; other files already
    in ``out`` are carried over.  No ``entries`` while ``out`` holds a leaderboard is refused
    (:class:`~t2fpv_bench.errors.OutputError`) unless ``force``: empty pages never replace a
    populated one by accident."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OutputError(f"leaderboard output {out} is a file; expected a directory")
    if not entries and not force and out.is_dir() and any(
            (out / name).exists() for name in OUTPUTS):
        raise OutputError(f"{source} holds no entry (*.json); refusing to replace the "
                          f"leaderboard in {out} with empty pages (pass --force to write them)")
    groups = build_groups(entries)
    texts = render_outputs(groups, source_name(source))
    parent = out.resolve().parent
    tmp = temp_sibling(parent / out.name, "tmp")
    old = temp_sibling(parent / out.name, "old")
    try:
        parent.mkdir(parents=True, exist_ok=True)
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir()
        for name, text in texts.items():
            with open(tmp / name, "w", encoding="utf-8") as fh:
                fh.write(text)
                fh.flush()
                os.fsync(fh.fileno())
        if out.is_dir():
            for p in out.iterdir():  # keep what the leaderboard does not own
                if p.name not in OUTPUTS:
                    if p.is_dir():
                        shutil.copytree(p, tmp / p.name, symlinks=True)
                    else:
                        shutil.copy2(p, tmp / p.name, follow_symlinks=False)
            os.rename(out, old)
        os.rename(tmp, out)
    except OSError as exc:
        hide_temporary(hide_temporary(exc, tmp, out), old, out)
        raise OutputError(f"cannot write the leaderboard into {out}: "
                          f"{os_error_line(exc)}") from None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        shutil.rmtree(old, ignore_errors=True)
    return groups
