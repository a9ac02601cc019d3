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
from t2fpv_bench.reports.submissions import Entry, EntryError
from t2fpv_bench.tables import Table

#: Files :func:`write_leaderboard` writes.
OUTPUTS = ("leaderboard.html", "leaderboard.md", "leaderboard.csv", "leaderboard.json",
           "table3.tex")
#: Profiles in the order their groups are listed (others follow, by name).
PROFILE_ORDER = ("full", "quick", "smoke")
#: Table III's column order: (imputer, cofe).
TABLE3_COLUMNS = tuple((imp, cofe) for imp in ("linear", "smooth", "naomi")
                       for cofe in (False, True))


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
            table.add(None, f"{_cell_name(r.cell)} (paper, Table III)", "paper", "-",
                      *[None] * len(fold_cols), pade, pfde, None, "paper", "T2FPV-ETH")
    if group.folds != FOLDS:
        table.notes.append(f"averages over {', '.join(group.folds)} only; the paper's are "
                           "over all 5 folds")
    return table


def _cell_name(cell: tuple[str, str, bool]) -> str:
    pred, imp, cofe = cell
    return f"{DISPLAY[imp]}{' + CoFE' if cofe else ''} + {DISPLAY[pred]}"


def table3(group: Group) -> Table | None:
    """The paper's Table III layout for the group's reproduced cells: one row per predictor,
    columns imputer x CoFE, cells ``ours (paper)`` as ``minADE/minFDE``; None when no row of
    the group reproduces a cell."""
    cells = {r.cell: r for r in group.rows if r.cell is not None}
    if not cells:
        return None
    cols = ["predictor"] + [f"{DISPLAY[i]}{'+CoFE' if c else ''}" for i, c in TABLE3_COLUMNS]
    table = Table(cols, title=f"Table III layout: ours (paper), minADE/minFDE; {group.title}")
    for pred in ("vrnn", "avrnn", "sgnet"):
        if not any(k[0] == pred for k in cells):
            continue
        row: list[Any] = [DISPLAY[pred]]
        for imp, cofe in TABLE3_COLUMNS:
            pade, pfde = PAPER_TABLE_III[(pred, imp, cofe)]
            r = cells.get((pred, imp, cofe))
            ours = f"{r.min_ade:.2f}/{r.min_fde:.2f}" if r else "-"
            row.append(f"{ours} ({pade:.2f}/{pfde:.2f})")
        table.add(*row)
    if group.folds != FOLDS:
        table.notes.append(f"ours: average over {', '.join(group.folds)} only")
    return table


def leaderboard_data(groups: list[Group]) -> dict[str, Any]:
    """A JSON-ready description of the leaderboard (groups, their wide tables, entries)."""
    return {
        "generated_by": f"t2fpv-bench {__version__}",
        "groups": [{"title": g.title, "dataset_hash": g.dataset_hash,
                    "dataset_source": g.dataset_source, "profile": g.profile,
                    "folds": list(g.folds), "differs": g.differs,
                    "table": ranking_table(g, wide=True).to_dict(),
                    "entries": [[e.path.name for e in r.entries] for r in g.rows]}
                   for g in groups],
    }


def render_outputs(groups: list[Group], source: str) -> dict[str, str]:
    """The text of every file of :data:`OUTPUTS`."""
    md = [f"# Leaderboard\n\nGenerated by t2fpv-bench {__version__} from `{source}`. "
          "Ranked by average minADE (K = 20, metres); entries are ranked only against entries "
          "on the same dataset, profile and folds.\n"]
    tex = [f"% Table III layout from the leaderboard (t2fpv-bench {__version__})"]
    for i, g in enumerate(groups):
        md.append(f"## Group {i + 1}: {g.title}\n")
        if g.differs:
            md.append("Not ranked with group 1: " + "; ".join(g.differs) + ".\n")
        md.append(replace(ranking_table(g), title="").markdown() + "\n")
        t3 = table3(g)
        if t3 is not None:
            tex += ["", t3.latex()]
    if len(tex) == 1:
        tex.append("% no entry reproduces a Table III cell")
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
            "table3": HtmlTable(t3, id=f"table3-{i + 1}").context() if t3 else None}


def write_leaderboard(entries: list[Entry], out: str | Path, source: str = "submissions/"
                      ) -> list[Group]:
    """Write every file of :data:`OUTPUTS` into ``out`` (a directory), all or nothing: the
    files go to a temporary sibling first, which then replaces ``out``; other files already
    in ``out`` are carried over."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OutputError(f"leaderboard output {out} is a file; expected a directory")
    groups = build_groups(entries)
    texts = render_outputs(groups, source)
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
