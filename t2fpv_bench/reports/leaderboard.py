"""The leaderboard: entries of ``submissions/`` ranked by average minADE, written to ``results/``.

Entries are ranked only against comparable ones: the same dataset (content hash), the same
training profile and the same folds averaged.  Each such set is a :class:`Group`; the page says
what sets each group apart.  Within a group the entries of one method (everything but the
seed) pool into one :class:`Row`: per-fold means over the seeds, the average over folds, and
the standard deviation of that average over seeds.  A run that reproduces a cell of the
paper's Table III (the built-in plugins with their faithful defaults) is marked
``reproduced`` and followed by the paper's number, marked ``paper``.

:func:`write_leaderboard` writes ``leaderboard.html``, ``leaderboard.md``, ``leaderboard.csv``,
``leaderboard.json`` and ``table3.tex`` into a temporary sibling directory and then swaps it in,
so ``results/`` is never half-written.
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from t2fpv_bench import __version__
from t2fpv_bench.errors import OutputError, os_error_line
from t2fpv_bench.jsonio import dumps
from t2fpv_bench.raw import FOLDS
from t2fpv_bench.reports.html import HtmlTable, render
from t2fpv_bench.reports.paper import DISPLAY, PAPER_TABLE_III, paper_cell
from t2fpv_bench.reports.submissions import Entry, EntryError, plugin_label
from t2fpv_bench.reports.table3 import Cell, table3_layout
from t2fpv_bench.tables import Table, md_escape

#: Files :func:`write_leaderboard` writes.
OUTPUTS = ("leaderboard.html", "leaderboard.md", "leaderboard.csv", "leaderboard.json",
           "table3.tex")
#: Profiles in the order their groups are listed (others follow, by name).
PROFILE_ORDER = ("full", "quick", "smoke")


@dataclass
class Row:
    """One method of a group: its entries (one per seed) pooled."""

    name: str
    kind: str
    entries: list[Entry]
    folds: dict[str, tuple[float, float]]
    min_ade: float
    min_fde: float
    ade_std: float | None
    cell: tuple[str, str, bool] | None = None
    rank: int = 0

    @property
    def seeds(self) -> list[int]:
        """The seeds pooled (empty for external entries)."""
        return sorted(e.seed for e in self.entries if e.seed is not None)


@dataclass
class Group:
    """Entries comparable with each other: same dataset, profile and folds."""

    dataset_hash: str
    dataset_source: str
    profile: str
    folds: tuple[str, ...]
    rows: list[Row] = field(default_factory=list)
    differs: list[str] = field(default_factory=list)

    @property
    def title(self) -> str:
        """One line naming the group."""
        return (f"dataset {self.dataset_hash[:12]} ({self.dataset_source}), profile "
                f"{self.profile}, folds {', '.join(self.folds)}")


def build_groups(entries: list[Entry]) -> list[Group]:
    """Group, pool and rank ``entries``; the first group is the reference the others'
    ``differs`` lines are relative to."""
    groups: dict[tuple[str, str, tuple[str, ...]], Group] = {}
    for e in entries:
        key = (e.dataset_hash, e.profile, e.fold_set)
        groups.setdefault(key, Group(e.dataset_hash, e.dataset_source, e.profile, e.fold_set))
    for key, group in groups.items():
        members = [e for e in entries if (e.dataset_hash, e.profile, e.fold_set) == key]
        by_method: dict[str, list[Entry]] = {}
        for e in members:
            by_method.setdefault(e.method, []).append(e)
        group.rows = [_pool(v) for v in by_method.values()]
        group.rows.sort(key=lambda r: (r.min_ade, r.min_fde, r.name))
        for i, r in enumerate(group.rows, start=1):
            r.rank = i

    def order(g: Group) -> tuple[Any, ...]:
        prof = PROFILE_ORDER.index(g.profile) if g.profile in PROFILE_ORDER else len(
            PROFILE_ORDER)
        return (-len(g.folds), prof, g.profile, -len(g.rows), g.dataset_hash)

    out = sorted(groups.values(), key=order)
    if out:
        ref = out[0]
        for g in out[1:]:
            if g.dataset_hash != ref.dataset_hash:
                g.differs.append(f"another dataset ({g.dataset_hash[:12]}, not "
                                 f"{ref.dataset_hash[:12]}): other test agents")
            if g.profile != ref.profile:
                g.differs.append(f"another training profile ({g.profile}, not {ref.profile})")
            if g.folds != ref.folds:
                g.differs.append(f"averaged over other folds ({', '.join(g.folds)}, not "
                                 f"{', '.join(ref.folds)})")
    return out


def _pool(entries: list[Entry]) -> Row:
    seen: dict[Any, Entry] = {}
    for e in entries:
        if e.seed in seen and e.seed is not None:
            raise EntryError(f"{seen[e.seed].path} and {e.path} are the same run "
                             f"({e.name}, seed {e.seed}); keep one")
        if e.seed is None and None in seen:
            raise EntryError(f"{seen[None].path} and {e.path} are entries of the same name "
                             f"{e.name!r}; rename one")
        seen[e.seed] = e
    first = entries[0]
    folds = {f: (float(np.mean([e.folds[f]["min_ade"] for e in entries])),
                 float(np.mean([e.folds[f]["min_fde"] for e in entries])))
             for f in first.fold_set}
    per_seed = [float(np.mean([e.folds[f]["min_ade"] for f in first.fold_set]))
                for e in entries]
    cell = None
    if first.kind == "run" and first.plugins is not None and not any(
            first.plugin_options.get(k) for k in ("imputer", "corrector", "predictor")):
        cell = paper_cell(first.plugins)
    return Row(
        name=first.name, kind="reproduced" if cell else first.kind, entries=sorted(
            entries, key=lambda e: (e.seed is None, e.seed)), folds=folds,
        min_ade=float(np.mean([v[0] for v in folds.values()])),
        min_fde=float(np.mean([v[1] for v in folds.values()])),
        ade_std=float(np.std(per_seed, ddof=1)) if len(per_seed) > 1 else None, cell=cell)


def ranking_table(group: Group, wide: bool = False) -> Table:
    """The group's ranking.  Compact (``wide=False``): one ``minADE/minFDE`` text cell per
    fold; wide: numeric ``<fold> minADE`` and ``<fold> minFDE`` columns (CSV, JSON).  A
    reproduced Table III cell is followed by a ``paper`` row (5-fold average, not ranked)."""
    fold_cols: list[str] = []
    for f in group.folds:
        fold_cols += [f"{f} minADE", f"{f} minFDE"] if wide else [f]
    cols = ["rank", "entry", "kind", "seeds", *fold_cols, "avg minADE", "avg minFDE",
            "std ADE", "profile", "dataset"]
    table = Table(cols, title=group.title, digits=3)
    table.align = ["r", "l", "l", "l", *["r"] * (len(fold_cols) + 3), "l", "l"]
    for r in group.rows:
        cells: list[Any] = []
        for f in group.folds:
            ade, fde = r.folds[f]
            cells += [ade, fde] if wide else [f"{ade:.3f}/{fde:.3f}"]
        seeds = ",".join(map(str, r.seeds)) or "-"
        table.add(r.rank, r.name, r.kind, seeds, *cells, r.min_ade, r.min_fde, r.ade_std,
                  group.profile, group.dataset_hash[:12])
        if r.cell is not None:
            pade, pfde = PAPER_TABLE_III[r.cell]
            shown = (pade, pfde) if wide else (f"{pade:.2f}", f"{pfde:.2f}")  # as printed
            table.add(None, f"{_cell_name(r.cell)} (paper, Table III)", "paper", "-",
                      *[None] * len(fold_cols), *shown, None, "paper", "T2FPV-ETH")
    if group.folds != FOLDS:
        table.notes.append(f"averages over {', '.join(group.folds)} only; the paper's are "
                           "over all 5 folds")
    return table


def _cell_name(cell: tuple[str, str, bool]) -> str:
    pred, imp, cofe = cell
    return f"{DISPLAY[imp]}{' + CoFE' if cofe else ''} + {DISPLAY[pred]}"


def table3(group: Group) -> tuple[Table, list[int]] | None:
    """The paper's Table III layout (:func:`~t2fpv_bench.reports.table3.table3_layout`) of the
    group's runs, with the indices of its paper rows; None when the group holds no run (an
    external entry names no plugins, so it has no place in the layout)."""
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


def leaderboard_data(groups: list[Group]) -> dict[str, Any]:
    """A JSON-ready description of the leaderboard: per group its ranked ``rows`` (each with
    its ``seeds`` and ``entries`` as lists, per-fold and average numbers) and, apart, the
    ``paper_rows`` (the paper's Table III number beside a reproduced row, by that row's
    rank)."""
    out = []
    for g in groups:
        rows, paper = [], []
        for r in g.rows:
            rows.append({"rank": r.rank, "entry": r.name, "kind": r.kind, "seeds": r.seeds,
                         "entries": [e.path.name for e in r.entries],
                         "folds": {f: {"min_ade": a, "min_fde": d}
                                   for f, (a, d) in r.folds.items()},
                         "min_ade": r.min_ade, "min_fde": r.min_fde, "ade_std": r.ade_std})
            if r.cell is not None:
                pade, pfde = PAPER_TABLE_III[r.cell]
                paper.append({"beside_rank": r.rank, "entry": f"{_cell_name(r.cell)} (paper, "
                              "Table III)", "min_ade": pade, "min_fde": pfde,
                              "folds": list(FOLDS)})
        out.append({"title": g.title, "dataset_hash": g.dataset_hash,
                    "dataset_source": g.dataset_source, "profile": g.profile,
                    "folds": list(g.folds), "differs": g.differs, "rows": rows,
                    "paper_rows": paper})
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
        if g.differs:
            md.append(md_escape("Not ranked with group 1: " + "; ".join(g.differs) + ".") + "\n")
        md.append(replace(ranking_table(g), title="").markdown() + "\n")
        t3 = table3(g)
        if t3 is not None:
            md.append(t3[0].markdown() + "\n")
            tex += ["", t3[0].latex()]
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
    cols = ["group", "rank", "entry", "kind", "seeds"]
    for f in FOLDS:
        cols += [f"{f} minADE", f"{f} minFDE"]
    cols += ["avg minADE", "avg minFDE", "std ADE", "profile", "dataset", "folds"]
    table = Table(cols)
    for i, g in enumerate(groups, start=1):
        for r in g.rows:
            cells: list[Any] = []
            for f in FOLDS:
                cells += list(r.folds[f]) if f in r.folds else [None, None]
            table.add(i, r.rank, r.name, r.kind, ",".join(map(str, r.seeds)), *cells,
                      r.min_ade, r.min_fde, r.ade_std, g.profile, g.dataset_hash,
                      " ".join(g.folds))
            if r.cell is not None:
                pade, pfde = PAPER_TABLE_III[r.cell]
                table.add(i, None, f"{_cell_name(r.cell)} (paper, Table III)", "paper", "",
                          *[None] * (2 * len(FOLDS)), pade, pfde, None, "paper", "T2FPV-ETH",
                          " ".join(FOLDS))
    return table.csv()


def _group_context(g: Group, i: int) -> dict[str, Any]:
    table = ranking_table(g)
    kinds = table.columns.index("kind")
    paper_rows = {j for j, r in enumerate(table.rows) if r[kinds] == "paper"}
    best = {(0, c) for c in range(len(table.columns))} if g.rows else set()
    t3 = table3(g)
    return {"index": i + 1, "title": g.title, "differs": g.differs,
            "table": HtmlTable(replace(table, title=""), bold=best, id=f"group-{i + 1}"
                               ).context(),
            "paper_rows": sorted(paper_rows),
            "table3": HtmlTable(t3[0], id=f"table3-{i + 1}", paper_rows=t3[1]).context()
            if t3 else None}


def write_leaderboard(entries: list[Entry], out: str | Path, source: str = "submissions/"
                      ) -> list[Group]:
    """Write every file of :data:`OUTPUTS` into ``out`` (a directory), all or nothing: the
    files go to a temporary sibling first, which then replaces ``out``; other files already
    in ``out`` are carried over."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OutputError(f"leaderboard output {out} is a file; expected a directory")
    groups = build_groups(entries)
    texts = render_outputs(groups, source_name(source))
    parent = out.resolve().parent
    tmp = parent / f".{out.name}.tmp-{os.getpid()}"
    old = parent / f".{out.name}.old-{os.getpid()}"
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
        raise OutputError(f"cannot write the leaderboard into {out}: "
                          f"{os_error_line(exc)}") from None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        shutil.rmtree(old, ignore_errors=True)
    return groups
