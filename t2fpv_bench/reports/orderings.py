"""How our reproduction compares with the paper: the rank agreement of our Table III cells with
the paper's numbers, and whether the paper's orderings carry over.

One comparison covers one set of comparable rows (one dataset, one profile: a leaderboard
group, or the report's methods of one profile).  Only complete 5-fold rows of the paper's
protocol or of a budget profile count (:data:`COMPARED_LABELS`, from
:func:`~t2fpv_bench.reports.protocol.protocol_label`); partial folds, smoke, other runner
profiles and custom budgets never do.  A row is a Table III cell when it is a faithful run of
the paper's built-in plugins (:func:`~t2fpv_bench.reports.paper.faithful_cell`) and a Table V
row when it is SGNet + linear without CoFE or with only CoFE's ``stage`` / ``replace`` options
(:func:`~t2fpv_bench.reports.paper.table5_variant`).  Two rows of one cell (other training
settings, another plugin version) leave that cell out, said in a note: which of them
reproduces it is not ours to pick.

* **Rank agreement**: Kendall's tau-b (ties handled, ``scipy.stats.kendalltau``) between our
  5-fold averages and the paper's Table III numbers over the cells present in both ("n of 18
  cells"), for minADE and, apart, for minFDE.
* **Orderings**, decided on minADE, each *carried over*, *not carried over* or *not
  measurable*: (a) CoFE lowers the error of each (predictor, imputer) combination; (b) the
  paper's best predictor (SGNet) is ours in each imputer x CoFE column; (c) the paper's best
  imputer (NAOMI) is ours in each predictor x CoFE row; (d) Table V's order of SGNet + linear
  without CoFE and with CoFE's four variants.  Each claim is a set of pairs "a is lower than b"
  read off the paper's numbers.  It is *not carried over* as soon as one pair we measured is
  reversed or tied (equal is not lower), *carried over* when we measured every pair and none
  is, and otherwise *not measurable* (a cell is missing).
* (a)'s difference is, where the report computed it from both runs' predictions, the paired
  mean over the same test agents and seeds with its clustered bootstrap interval
  (:func:`~t2fpv_bench.reports.corrector_effect.cofe_effect`); otherwise the difference of the two
  averages, marked *unpaired*.

Every mean is over seeds, with the sample standard deviation over seeds beside it where there
are several (the leaderboard's pooling: per-fold means over seeds, then the plain mean over
folds; the spread is that of the per-seed 5-fold averages).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from t2fpv_bench.raw import FOLDS
from t2fpv_bench.reports.methods import _pm
from t2fpv_bench.reports.paper import (
    DISPLAY,
    PAPER_TABLE_III,
    PAPER_TABLE_V,
    TABLE_V_METHOD,
    TABLE_V_ROWS,
    cell_name,
    faithful_cell,
    table5_variant,
)
from t2fpv_bench.reports.protocol import protocol_label
from t2fpv_bench.reports.table3 import PAPER_IMPUTERS, PAPER_PREDICTORS
from t2fpv_bench.tables import Table

#: The rows a comparison counts: complete 5-fold rows of these protocol labels.
COMPARED_LABELS = ("paper protocol", "budget profile")
#: The three verdicts of an ordering.
CARRIED = "carried over"
NOT_CARRIED = "not carried over"
NOT_MEASURABLE = "not measurable"
VERDICTS = (CARRIED, NOT_CARRIED, NOT_MEASURABLE)
#: Basis of a CoFE difference: paired over the same test agents, or of the two averages.
PAIRED, UNPAIRED = "paired", "unpaired"

Cell = tuple[str, str, bool]


@dataclass(frozen=True)
class Measured:
    """One row's 5-fold averages (mean over seeds) and the sample standard deviation over
    seeds of the per-seed averages (None with one seed); ``name`` labels the row."""

    name: str
    min_ade: float
    min_fde: float
    ade_std: float | None = None
    fde_std: float | None = None
    seeds: tuple[int, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "min_ade": self.min_ade, "min_fde": self.min_fde,
                "ade_std": self.ade_std, "fde_std": self.fde_std, "seeds": list(self.seeds)}


@dataclass(frozen=True)
class Candidate:
    """A row that may count: ``record`` holds its runs' ``plugins`` and ``plugin_options``
    (the record's fields), ``folds`` the folds its averages are over."""

    record: dict[str, Any]
    measured: Measured
    folds: tuple[str, ...]


def compared(profile: str, folds: Sequence[str] = FOLDS) -> bool:
    """Whether rows of ``profile`` averaged over ``folds`` count in a comparison."""
    return protocol_label(profile, tuple(folds)) in COMPARED_LABELS


def comparison_note(profile: str, folds: Sequence[str] = FOLDS) -> str:
    """Why rows of ``profile`` over ``folds`` get no comparison with the paper."""
    label = protocol_label(profile, tuple(folds))
    if tuple(folds) != FOLDS:
        return (f"no comparison with the paper: averaged over {', '.join(folds)} only, and "
                "only complete 5-fold rows of the paper's protocol or a budget profile count")
    return (f"no comparison with the paper: {label} rows are neither the paper's protocol nor "
            "a budget profile, the only rows that count")


def _collect(candidates: Sequence[Candidate], key: Callable[[dict[str, Any]], Any],
             said: dict[tuple[str, ...], str]) -> dict[Any, Measured]:
    """The candidates by ``key(record)`` (None: not such a row); a key held by several rows is
    left out, with a note naming them added to ``said`` (rows -> note; rows already said, as
    a Table III cell that is also a Table V row, are not said twice)."""
    found: dict[Any, list[Measured]] = {}
    for c in candidates:
        k = key(c.record)
        if k is not None:
            found.setdefault(k, []).append(c.measured)
    for k, ms in found.items():
        names = tuple(m.name for m in ms)
        if len(ms) > 1 and names not in said:
            said[names] = (f"{len(ms)} rows are {_name(k)} ({'; '.join(names)}): left out, as "
                           "none of them is the one to compare")
    return {k: ms[0] for k, ms in found.items() if len(ms) == 1}


def _name(key: Any) -> str:
    if isinstance(key, tuple):
        return cell_name(key)
    return f"Table V row '{TABLE_V_ROWS[key]}'"


def kendall(ours: Sequence[float], paper: Sequence[float]) -> dict[str, Any]:
    """Kendall's tau-b of two paired sequences (ties handled) with scipy's two-sided p-value;
    ``tau`` and ``p`` are None with fewer than two pairs or when one side is constant."""
    import math

    from scipy.stats import kendalltau

    n = len(ours)
    if n < 2:
        return {"tau": None, "p": None, "n": n}
    res = kendalltau(ours, paper, variant="b")
    tau, p = float(res.statistic), float(res.pvalue)
    return {"tau": None if math.isnan(tau) else tau, "p": None if math.isnan(p) else p, "n": n}


def _verdict(pairs: Sequence[tuple[Any, Any]],
             difference: Callable[[Any, Any], float | None]) -> dict[str, Any]:
    """The verdict on ``pairs`` (the paper says: first lower than second) given ``difference``
    (ours, first minus second; None: not measured): the pairs reversed or tied, the measured
    ones and the missing ones."""
    reversed_, held, missing = [], [], []
    for lo, hi in pairs:
        d = difference(lo, hi)
        if d is None:
            missing.append((lo, hi))
        elif d < 0:
            held.append((lo, hi))
        else:
            reversed_.append((lo, hi))
    verdict = NOT_CARRIED if reversed_ else NOT_MEASURABLE if missing else CARRIED
    return {"verdict": verdict, "held": held, "reversed": reversed_, "missing": missing}


def _paper_pair(a: Any, b: Any, paper: Mapping[Any, tuple[float, float]]
                ) -> tuple[Any, Any] | None:
    """``(a, b)`` ordered by the paper's minADE (lower first); None when the paper ties."""
    if paper[a][0] == paper[b][0]:
        return None
    return (a, b) if paper[a][0] < paper[b][0] else (b, a)


def _ade_difference(ours: Mapping[Any, Measured]) -> Callable[[Any, Any], float | None]:
    def diff(a: Any, b: Any) -> float | None:
        if a not in ours or b not in ours:
            return None
        return ours[a].min_ade - ours[b].min_ade
    return diff


def _cofe(cells: Mapping[Cell, Measured], paired: Mapping[tuple[str, str], dict[str, Any]]
          ) -> list[dict[str, Any]]:
    """(a): per (predictor, imputer) of the paper, CoFE's effect, ours and the paper's."""
    out = []
    for pred in PAPER_PREDICTORS:
        for imp in PAPER_IMPUTERS:
            off, on = (pred, imp, False), (pred, imp, True)
            pair = _paper_pair(on, off, PAPER_TABLE_III)
            boot = paired.get((pred, imp))
            avg = (boot or {}).get("average")
            both = off in cells and on in cells
            if both and avg is not None:
                diff, basis = float(avg["mean"]), PAIRED
            elif both:
                diff, basis = cells[on].min_ade - cells[off].min_ade, UNPAIRED
            else:
                diff, basis = None, None
            # the paper's pair (lower first) as ours: with minus without, or its opposite
            oriented = None if diff is None or pair is None else (
                diff if pair[0] == on else -diff)
            v = _verdict([pair] if pair else [], lambda *_, d=oriented: d)
            out.append({
                "predictor": pred, "imputer": imp, "verdict": v["verdict"],
                "without": cells[off].to_dict() if off in cells else None,
                "with": cells[on].to_dict() if on in cells else None,
                "difference": diff, "basis": basis,
                "interval": None if basis != PAIRED else {
                    "lo": float(avg["lo"]), "hi": float(avg["hi"]), "level": boot.get("level"),
                    "unit": boot.get("unit"), "seeds": list(boot.get("seeds", []))},
                "paper": {"without": PAPER_TABLE_III[off][0], "with": PAPER_TABLE_III[on][0],
                          "difference": PAPER_TABLE_III[on][0] - PAPER_TABLE_III[off][0]},
                "missing": [cell_name(c) for c in (off, on) if c not in cells]})
    return out


def _best(ours: Mapping[Any, Measured], keys: Sequence[Any], names: Sequence[str]
          ) -> dict[str, Any]:
    """Whether the paper's best of ``keys`` (lowest minADE, Table III) is ours too."""
    best = min(keys, key=lambda k: PAPER_TABLE_III[k][0])
    pairs = [p for k in keys if k != best and (p := _paper_pair(best, k, PAPER_TABLE_III))]
    v = _verdict(pairs, _ade_difference(ours))
    others = [ours[k].min_ade for k in keys if k != best and k in ours]
    lead = min(others) - ours[best].min_ade if best in ours and others else None
    ours_best = min((k for k in keys if k in ours), key=lambda k: ours[k].min_ade, default=None)
    return {"paper_best": names[keys.index(best)], "verdict": v["verdict"],
            "ours": {n: ours[k].to_dict() if k in ours else None
                     for n, k in zip(names, keys, strict=True)},
            "ours_best": None if ours_best is None else names[keys.index(ours_best)],
            "lead": lead,
            "beaten_or_tied_by": [names[keys.index(hi)] for _, hi in v["reversed"]],
            "missing": [cell_name(k) for k in keys if k not in ours]}


def _table5(variants: Mapping[str, Measured]) -> dict[str, Any]:
    """(d): Table V's order, every pair of its rows, and tau-b over the rows we have."""
    keys = list(PAPER_TABLE_V)
    pairs = [p for i, a in enumerate(keys) for b in keys[i + 1:]
             if (p := _paper_pair(a, b, PAPER_TABLE_V))]
    v = _verdict(pairs, _ade_difference(variants))
    have = [k for k in keys if k in variants]
    return {"verdict": v["verdict"],
            "rows": [{"row": TABLE_V_ROWS[k], "options": k,
                      "paper": {"min_ade": PAPER_TABLE_V[k][0], "min_fde": PAPER_TABLE_V[k][1]},
                      "paper_rank": _ranks([PAPER_TABLE_V[x][0] for x in keys])[i],
                      "ours": variants[k].to_dict() if k in variants else None,
                      "ours_rank": _ranks([variants[x].min_ade for x in have])[have.index(k)]
                      if k in variants else None} for i, k in enumerate(keys)],
            "pairs": {"held": len(v["held"]), "reversed": len(v["reversed"]),
                      "missing": len(v["missing"])},
            "reversed": [[TABLE_V_ROWS[a], TABLE_V_ROWS[b]] for a, b in v["reversed"]],
            "missing": [TABLE_V_ROWS[k] for k in keys if k not in variants],
            "rank_agreement": kendall([variants[k].min_ade for k in have],
                                      [PAPER_TABLE_V[k][0] for k in have])}


def _ranks(values: Sequence[float]) -> list[int]:
    """Rank of every value, lowest first; equal values share the lower rank (1, 1, 3)."""
    return [1 + sum(w < v for w in values) for v in values]


def _overall(items: Sequence[dict[str, Any]]) -> dict[str, Any]:
    verdicts = [i["verdict"] for i in items]
    counts = {v: verdicts.count(v) for v in VERDICTS}
    verdict = NOT_CARRIED if counts[NOT_CARRIED] else NOT_MEASURABLE if counts[
        NOT_MEASURABLE] else CARRIED
    return {"verdict": verdict, "counts": counts}


def compare(profile: str, candidates: Sequence[Candidate],
            paired: Mapping[tuple[str, str], dict[str, Any]] | None = None
            ) -> dict[str, Any] | None:
    """The comparison of ``candidates`` (rows of one dataset and ``profile``) with the paper,
    JSON-ready; None when ``profile``'s 5-fold rows do not count (:func:`compared`).

    ``paired`` maps ``(predictor, imputer)`` to the report's paired CoFE effect of those two
    cells (an item of :func:`~t2fpv_bench.reports.corrector_effect.cofe_effect`'s data: ``average``
    ``{mean, lo, hi}``, ``level``, ``unit``, ``seeds``).  Returns ``label``, ``profile``, the
    ``cells`` compared (ours and the paper's), ``left_out`` (notes), ``rank_agreement``
    (``min_ade`` and ``min_fde``: ``tau``, ``p``, ``n``; ``of``: 18), the orderings ``cofe``,
    ``predictors``, ``imputers`` (per item: ``verdict`` and the numbers behind it) and
    ``table5``, and ``summary`` (per ordering: ``verdict`` and the verdict ``counts``)."""
    if not compared(profile):
        return None
    complete = [c for c in candidates if tuple(c.folds) == FOLDS]
    left_out = [f"{c.measured.name}: averaged over {', '.join(c.folds)} only, not counted"
                for c in candidates if tuple(c.folds) != FOLDS
                and (faithful_cell(c.record) or table5_variant(c.record))]
    said: dict[tuple[str, ...], str] = {}
    cells = _collect(complete, faithful_cell, said)
    variants = _collect(complete, table5_variant, said)
    left_out += list(said.values())
    keys = [k for k in PAPER_TABLE_III if k in cells]
    ade = kendall([cells[k].min_ade for k in keys], [PAPER_TABLE_III[k][0] for k in keys])
    fde = kendall([cells[k].min_fde for k in keys], [PAPER_TABLE_III[k][1] for k in keys])
    cofe = _cofe(cells, paired or {})
    predictors = [{"column": _column(imp, on), "imputer": imp, "cofe": on,
                   **_best(cells, [(p, imp, on) for p in PAPER_PREDICTORS],
                           [DISPLAY[p] for p in PAPER_PREDICTORS])}
                  for imp in PAPER_IMPUTERS for on in (False, True)]
    imputers = [{"row": _row(pred, on), "predictor": pred, "cofe": on,
                 **_best(cells, [(pred, i, on) for i in PAPER_IMPUTERS],
                         [DISPLAY[i] for i in PAPER_IMPUTERS])}
                for pred in PAPER_PREDICTORS for on in (False, True)]
    table5 = _table5(variants)
    ours_rank = _ranks([cells[k].min_ade for k in keys])
    paper_rank = _ranks([PAPER_TABLE_III[k][0] for k in keys])
    return {
        "label": protocol_label(profile, FOLDS), "profile": profile,
        "cells": [{"cell": cell_name(k), "predictor": k[0], "imputer": k[1], "cofe": k[2],
                   "ours": cells[k].to_dict(), "ours_rank": ours_rank[i],
                   "paper": {"min_ade": PAPER_TABLE_III[k][0],
                             "min_fde": PAPER_TABLE_III[k][1]}, "paper_rank": paper_rank[i]}
                  for i, k in enumerate(keys)],
        "left_out": left_out,
        "rank_agreement": {"min_ade": ade, "min_fde": fde, "of": len(PAPER_TABLE_III)},
        "cofe": cofe, "predictors": predictors, "imputers": imputers, "table5": table5,
        "summary": {"cofe": _overall(cofe), "predictors": _overall(predictors),
                    "imputers": _overall(imputers),
                    "table5": {"verdict": table5["verdict"], "counts": None}},
    }


def _column(imputer: str, cofe: bool) -> str:
    return DISPLAY[imputer] + ("+CoFE" if cofe else "")


def _row(predictor: str, cofe: bool) -> str:
    return DISPLAY[predictor] + (" with CoFE" if cofe else " without CoFE")


def _tau_text(r: dict[str, Any], of: int, what: str) -> str:
    if r["tau"] is None:
        return f"not measurable ({r['n']} of {of} {what})"
    p = "" if r["p"] is None else f", p = {r['p']:.2g}"
    return f"tau-b = {r['tau']:+.3f} over {r['n']} of {of} {what}{p}"


def _counts_text(counts: dict[str, int], what: str) -> str:
    return ", ".join(f"{counts[v]} {v}" for v in VERDICTS if counts[v]) + f" ({what})"


def _m(m: dict[str, Any] | None, key: str = "min_ade") -> str | None:
    """A measured value with its spread over seeds, as text (None: not measured)."""
    if m is None:
        return None
    return _pm(m[key], m["ade_std" if key == "min_ade" else "fde_std"])


#: What the summary calls each ordering.
ORDERINGS = {"cofe": "(a) CoFE lowers minADE for each predictor x imputer",
             "predictors": "(b) SGNet is the best predictor in each imputer x CoFE column",
             "imputers": "(c) NAOMI is the best imputer in each predictor x CoFE row",
             "table5": "(d) Table V's order of SGNet + linear and CoFE's variants"}


def comparison_tables(c: dict[str, Any]) -> list[Table]:
    """The comparison (:func:`compare`'s result) as tables: the summary, the cells compared,
    and one table per ordering."""
    head = f"Comparison with the paper ({c['label']}, profile {c['profile']})"
    ra = c["rank_agreement"]
    s = Table(["comparison", "verdict", "result"], title=f"{head}: summary", align=["l"] * 3)
    s.add("rank agreement of minADE with Table III (Kendall)", None,
          _tau_text(ra["min_ade"], ra["of"], "cells"))
    s.add("rank agreement of minFDE with Table III (Kendall)", None,
          _tau_text(ra["min_fde"], ra["of"], "cells"))
    for key, what in (("cofe", "combinations"), ("predictors", "columns"),
                      ("imputers", "rows")):
        s.add(ORDERINGS[key], c["summary"][key]["verdict"],
              _counts_text(c["summary"][key]["counts"], what))
    t5 = c["table5"]
    pairs = t5["pairs"]
    s.add(ORDERINGS["table5"], t5["verdict"],
          f"{pairs['held']} pairs in the paper's order, {pairs['reversed']} reversed or tied, "
          f"{pairs['missing']} not measured; "
          + _tau_text(t5["rank_agreement"], len(PAPER_TABLE_V), "rows"))
    s.notes += ["orderings are decided on minADE (5-fold averages); not carried over: a pair "
                "we measured is reversed or tied; not measurable: a cell is missing", *c[
                    "left_out"]]

    cells = Table(["cell", "seeds", "ours minADE", "std ADE", "ours minFDE", "std FDE",
                   "our rank", "paper minADE", "paper minFDE", "paper rank"],
                  title=f"{head}: the {len(c['cells'])} of {ra['of']} Table III cells compared")
    cells.align = ["l", "l", *["r"] * 8]
    for x in c["cells"]:
        o = x["ours"]
        cells.add(x["cell"], ",".join(map(str, o["seeds"])) or "-", o["min_ade"], o["ade_std"],
                  o["min_fde"], o["fde_std"], x["ours_rank"], f"{x['paper']['min_ade']:.2f}",
                  f"{x['paper']['min_fde']:.2f}", x["paper_rank"])
    cells.notes.append("ours: mean over seeds of the 5-fold average, std: over seeds (none "
                       "with one seed); ranks by minADE among these cells, ties share a rank; "
                       "paper: Table III as printed")

    cofe = Table(["predictor", "imputer", "without", "with", "with - without", "interval",
                  "basis", "paper without", "paper with", "verdict"],
                 title=f"{head}: {ORDERINGS['cofe']} (minADE, m)")
    cofe.align = ["l", "l", "r", "r", "r", "l", "l", "r", "r", "l"]
    for x in c["cofe"]:
        iv = x["interval"]
        cofe.add(DISPLAY[x["predictor"]], DISPLAY[x["imputer"]], _m(x["without"]),
                 _m(x["with"]), None if x["difference"] is None else f"{x['difference']:+.3f}",
                 None if iv is None else f"[{iv['lo']:+.3f}, {iv['hi']:+.3f}]",
                 None if x["basis"] is None else x["basis"] if iv is None else
                 f"{x['basis']}, seeds {','.join(map(str, iv['seeds']))}",
                 f"{x['paper']['without']:.2f}", f"{x['paper']['with']:.2f}", x["verdict"])
    cofe.notes.append("paired: the mean per-agent difference over the same test agents and "
                      "seeds, with the report's clustered bootstrap interval (docs/evaluation.md,"
                      " 'Intervals of the CoFE effect'); unpaired: the difference of the two "
                      "averages (no predictions files at hand); ± is the std over seeds")

    out = [s, cells, cofe]
    for key, where, names in (("predictors", "column", [DISPLAY[p] for p in PAPER_PREDICTORS]),
                              ("imputers", "row", [DISPLAY[i] for i in PAPER_IMPUTERS])):
        t = Table([where, "paper best", *names, "ours best", "lead", "verdict"],
                  title=f"{head}: {ORDERINGS[key]} (minADE, m)")
        t.align = ["l", "l", *["r"] * len(names), "l", "r", "l"]
        for x in c[key]:
            t.add(x[where], x["paper_best"], *[_m(x["ours"][n]) for n in names], x["ours_best"],
                  x["lead"], x["verdict"])
        t.notes.append("lead: the next lowest of ours minus the paper's best (positive: it "
                       "leads); ± is the std over seeds")
        out.append(t)

    t = Table(["Table V row", "CoFE options", "paper minADE", "paper minFDE", "paper rank",
               "ours minADE", "ours minFDE", "our rank"],
              title=f"{head}: {ORDERINGS['table5']}: {t5['verdict']}")
    t.align = ["l", "l", "r", "r", "r", "r", "r", "r"]
    for x in t5["rows"]:
        t.add(x["row"], x["options"].replace("/", ", ") if x["options"] != "none" else "-",
              f"{x['paper']['min_ade']:.2f}", f"{x['paper']['min_fde']:.2f}", x["paper_rank"],
              _m(x["ours"]), _m(x["ours"], "min_fde"), x["ours_rank"])
    pred, imp = TABLE_V_METHOD
    t.notes += [f"{DISPLAY[pred]} + {DISPLAY[imp]}; options stage, replace of CoFE "
                "(docs/running.md, \"CoFE's variants\"); ± is the std over seeds",
                *[f"reversed or tied: ours has '{a}' not lower than '{b}'"
                  for a, b in t5["reversed"]]]
    out.append(t)
    return out
