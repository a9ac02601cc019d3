"""Leaderboard groups: entries grouped by what makes them comparable, pooled per method and
ranked.

Entries are ranked only against comparable ones: the same dataset (content hash), the same
training profile and the same folds averaged.  Each such set is a :class:`Group`
(:func:`build_groups`); within it the entries of one method (everything but the seed: plugins,
configuration, options, training settings) pool into one :class:`Row`: per-fold means over the
seeds, the average over folds, and the standard deviation (``ddof=1``) of that average over
seeds; rows of one name that differ in their settings say how.  Equal averages share a rank.
The harness baselines join every group of their dataset, over the group's folds, and a group of
their own over all their folds where no group of their dataset has them all; the ``bev``
baseline of the same family stands beside the ``sim`` groups, unranked.
:mod:`t2fpv_bench.reports.leaderboard` renders the groups.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from t2fpv_bench.dataset.format import BUILDER_VERSION
from t2fpv_bench.raw import FOLDS
from t2fpv_bench.reports.identity import differing_settings
from t2fpv_bench.reports.paper import faithful_cell
from t2fpv_bench.reports.protocol import UNTRAINED_PROFILE, profile_rank, protocol_label
from t2fpv_bench.reports.submissions import Entry, EntryError
from t2fpv_bench.training.profiles import views_agree


@dataclass
class Row:
    """One method of a group: its entries (one per seed) pooled.  ``label`` says what the
    numbers are (the group's protocol label); ``flags`` what a reader must know about the row
    (e.g. the same predictions file as another row)."""

    name: str
    kind: str
    entries: list[Entry]
    folds: dict[str, tuple[float, float]]
    min_ade: float
    min_fde: float
    ade_std: float | None
    cell: tuple[str, str, bool] | None = None
    fde_std: float | None = None
    rank: int = 0
    label: str = ""
    flags: list[str] = field(default_factory=list)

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
    builder_version: int | None = None
    profile_definition: dict[str, Any] | None = None
    references: list[Row] = field(default_factory=list)

    @property
    def label(self) -> str:
        """What the group's numbers are (:func:`protocol_label`)."""
        return protocol_label(self.profile, self.folds)

    @property
    def stale(self) -> str | None:
        """Why the group's dataset is not the current builder's, or None when it is."""
        if self.builder_version is None:
            return "dataset builder not recorded"
        if self.builder_version != BUILDER_VERSION:
            return (f"dataset of builder {self.builder_version}, no longer built by this "
                    f"version (builder {BUILDER_VERSION})")
        return None

    @property
    def title(self) -> str:
        """One line naming the group."""
        builder = "?" if self.builder_version is None else self.builder_version
        return (f"dataset {self.dataset_hash[:12]} ({self.dataset_source}, builder {builder}), "
                f"profile {self.profile}, folds {', '.join(self.folds)}: {self.label}")


def _group_key(e: Entry) -> tuple[str, str, tuple[str, ...]]:
    return (e.dataset_hash, e.profile_key, e.fold_set)


def build_groups(entries: list[Entry]) -> list[Group]:
    """Group, pool and rank ``entries``; the first group is the reference the others'
    ``differs`` lines are relative to (current datasets first, then more folds, then the
    paper's protocol before the other profiles)."""
    trained = [e for e in entries if e.profile != UNTRAINED_PROFILE]
    baselines = [e for e in entries if e.profile == UNTRAINED_PROFILE]
    groups: dict[tuple[str, str, tuple[str, ...]], Group] = {}
    members: dict[tuple[str, str, tuple[str, ...]], list[Entry]] = {}
    for e in trained:
        key = _group_key(e)
        group = groups.setdefault(key, Group(e.dataset_hash, e.dataset_source, e.profile,
                                             e.fold_set, builder_version=e.builder_version,
                                             profile_definition=e.profile_definition))
        members.setdefault(key, []).append(e)
        _add_models(group, e.profile_definition)
    for b in baselines:  # every group of the baseline's dataset, over the group's folds
        hits = [k for k in groups if k[0] == b.dataset_hash and set(k[2]) <= set(b.fold_set)]
        for k in hits:
            members[k].append(replace(b, folds={f: b.folds[f] for f in k[2]}))
        # shown over all its folds somewhere: a group of its own when no group of its dataset
        # has them all (its 5-fold average is the number every method is read against)
        if not any(k[0] == b.dataset_hash and set(k[2]) == set(b.fold_set) for k in groups):
            key = _group_key(b)
            groups.setdefault(key, Group(b.dataset_hash, b.dataset_source, b.profile,
                                         b.fold_set, builder_version=b.builder_version,
                                         profile_definition=b.profile_definition))
            members.setdefault(key, []).append(b)
    for key, group in groups.items():
        by_method: dict[str, list[Entry]] = {}
        for e in members[key]:
            by_method.setdefault(e.method, []).append(e)
        group.rows = [_pool(v, complete=group.folds == FOLDS) for v in by_method.values()]
        _name_variants(group.rows)
        rank_rows(group.rows)
        for r in group.rows:  # by the row's own profile: a baseline is untrained in every group
            r.label = protocol_label(r.entries[0].profile, group.folds)
    _add_bev_references(groups, baselines)
    _flag_shared_predictions([r for g in groups.values() for r in g.rows])

    def order(g: Group) -> tuple[Any, ...]:
        return (g.stale is not None, -len(g.folds), profile_rank(g.profile), g.profile,
                -len(g.rows), g.dataset_source != "sim", g.dataset_hash)

    out = sorted(groups.values(), key=order)
    if out:
        ref = out[0]
        for g in out[1:]:
            if g.dataset_hash != ref.dataset_hash:
                g.differs.append(f"another dataset ({g.dataset_hash[:12]}, not "
                                 f"{ref.dataset_hash[:12]}): other test agents")
            if g.profile != ref.profile:
                g.differs.append(f"another training profile ({g.profile}, not {ref.profile})")
            elif not definitions_agree(g.profile_definition, ref.profile_definition):
                g.differs.append("another training budget (custom profiles differ)")
            if g.folds != ref.folds:
                g.differs.append(f"averaged over other folds ({', '.join(g.folds)}, not "
                                 f"{', '.join(ref.folds)})")
    return out


#: The label of a ``bev`` baseline shown beside the groups of a ``sim`` dataset.
BEV_REFERENCE = "bev source: top-down, perfect histories (another dataset, not ranked)"


def _add_bev_references(groups: dict[Any, Group], baselines: list[Entry]) -> None:
    """Beside every group of a ``sim`` dataset with a baseline, the baseline of the ``bev``
    dataset of the same family (raw data, seed, builder), over the group's folds, unranked."""
    sim_family = {b.dataset_hash: b.family for b in baselines
                  if b.dataset_source == "sim" and b.family}
    bev = [b for b in baselines if b.dataset_source == "bev" and b.family]
    for group in groups.values():
        family = sim_family.get(group.dataset_hash)
        for b in bev:
            if family and b.family == family and set(group.folds) <= set(b.fold_set):
                row = _pool([replace(b, folds={f: b.folds[f] for f in group.folds})])
                row.kind, row.label = "reference", BEV_REFERENCE
                group.references.append(row)


def rank_rows(rows: list[Row]) -> None:
    """Sort ``rows`` by average minADE (then minFDE, name) and number them; rows of equal
    average minADE share a rank (1, 1, 3)."""
    rows.sort(key=lambda r: (r.min_ade, r.min_fde, r.name))
    for i, r in enumerate(rows):
        r.rank = rows[i - 1].rank if i and r.min_ade == rows[i - 1].min_ade else i + 1


def _name_variants(rows: list[Row]) -> None:
    """Rows of one name that differ in their settings get what differs appended:
    ``linear + vrnn (training.lr=0.01)``."""
    by_name: dict[str, list[Row]] = {}
    for r in rows:
        by_name.setdefault(r.name, []).append(r)
    for same in by_name.values():
        if len(same) < 2:
            continue
        keys = differing_settings([r.entries[0].settings for r in same])
        for r in same:
            what = ", ".join(f"{k}={r.entries[0].settings.get(k, '-')}" for k in keys)
            r.name = f"{r.name} ({what})" if what else r.name


def _flag_shared_predictions(rows: list[Row]) -> None:
    """Flag rows whose entries were scored on the same predictions file (sha256) as another
    row's: one file under two names."""
    owners: dict[str, list[Row]] = {}
    for r in rows:
        for digest in sorted({d for e in r.entries for d in e.predictions_sha256.values()}):
            if r not in owners.setdefault(digest, []):
                owners[digest].append(r)
    for digest, same in owners.items():
        files = sorted({e.path.name for r in same for e in r.entries
                        if digest in e.predictions_sha256.values()})
        if len(files) < 2:
            continue
        for r in same:
            others = [f for f in files if f not in {e.path.name for e in r.entries}]
            note = (f"same predictions file (sha256 {digest[:12]}...) as "
                    f"{', '.join(others)}")
            if others and note not in r.flags:
                r.flags.append(note)


def _pool(entries: list[Entry], complete: bool = True) -> Row:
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
    per_seed = {k: [float(np.mean([e.folds[f][k] for f in first.fold_set])) for e in entries]
                for k in ("min_ade", "min_fde")}
    std = {k: float(np.std(v, ddof=1)) if len(v) > 1 else None for k, v in per_seed.items()}
    cell = None
    if complete and first.kind == "run" and first.plugins is not None:
        cell = faithful_cell(run_fields(first))
    return Row(
        name=first.name, kind=first.kind, entries=sorted(
            entries, key=lambda e: (e.seed is None, e.seed)), folds=folds,
        min_ade=float(np.mean([v[0] for v in folds.values()])),
        min_fde=float(np.mean([v[1] for v in folds.values()])),
        ade_std=std["min_ade"], fde_std=std["min_fde"], cell=cell)


def _add_models(group: Group, definition: dict[str, Any] | None) -> None:
    """Widen the group's definition by the per-model settings of another entry's view that it
    lacks (each entry's view names only its own models)."""
    have, more = group.profile_definition, (definition or {}).get("models")
    if have is None or not isinstance(more, dict) or not isinstance(have.get("models"), dict):
        return
    if any(k not in have["models"] for k in more) and definitions_agree(have, definition):
        group.profile_definition = {**have, "models": dict(sorted(
            {**more, **have["models"]}.items()))}


def definitions_agree(a: dict[str, Any] | None, b: dict[str, Any] | None) -> bool:
    """Two entries' profile definitions describe the same training where both are known
    (the settings of the models both name: :func:`~t2fpv_bench.training.profiles.views_agree`)."""
    return a is None or b is None or views_agree(a, b)

def run_fields(e: Entry) -> dict[str, Any]:
    """The record fields of a run entry that say which paper method it is (``plugins``,
    ``plugin_options``), for :func:`~t2fpv_bench.reports.paper.faithful_cell` and
    :func:`~t2fpv_bench.reports.paper.table5_variant`."""
    return {"plugins": e.plugins or {}, "plugin_options": e.plugin_options or {}}
