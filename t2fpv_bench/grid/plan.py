"""What a grid is: its cells (imputer x predictor x corrector setting x seed), and the tasks
that compute them.

Every cell is one benchmark run (:func:`t2fpv_bench.runs.execute`) in its own run directory under
the grid's output directory, named as ``t2fpv-bench run`` names it.  The tasks:

* ``imputer``: train one trainable imputer (NAOMI) on one fold with one seed, into the imputer
  cache, once for every cell of that fold and seed that uses it;
* ``fold``: one fold of one cell (after its imputer task, if any);
* ``finalize``: a cell's record over all the grid's folds, once they are all finished (the
  library skips finished folds, so this only rewrites ``result.json``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from t2fpv_bench.errors import BenchError
from t2fpv_bench.jsonio import read_json
from t2fpv_bench.raw import FOLDS, sha256_file
from t2fpv_bench.runs import RunConfig, default_run_dir
from t2fpv_bench.runs.plugins import PluginSet, trainable
from t2fpv_bench.seeds import check_seed
from t2fpv_bench.training.profiles import get_profile

#: The name that stands for "no corrector" in a grid's list of correctors.
NO_CORRECTOR = "none"
#: ``--cofe`` choices and the correctors each stands for.
COFE_SETTINGS = {"off": (NO_CORRECTOR,), "on": ("cofe",), "both": (NO_CORRECTOR, "cofe")}
#: Task kinds, in the order they run for one cell and fold.
TASK_KINDS = ("imputer", "fold", "finalize")


class GridError(BenchError):
    """A grid cannot be planned (bad list of names, seeds or folds)."""


@dataclass(frozen=True)
class GridSpec:
    """Everything that defines a grid.  The corrector settings are ``correctors`` (names,
    ``"none"`` for none, e.g. ``("none", "cofe", "egofix")``) or, when that is None, ``cofe``:
    ``off``, ``on`` or ``both``.  ``cofe_mode`` is CoFE's ``mode`` option (None: its default);
    ``cofe_options`` are CoFE's other constructor options (``stage``, ``replace``, ...), given
    to every CoFE cell; ``corrector_options`` holds the options of the other correctors, by
    name."""

    imputers: Sequence[str]
    predictors: Sequence[str]
    cofe: str = "both"
    cofe_mode: str | None = None
    cofe_options: Mapping[str, Any] = field(default_factory=dict)
    correctors: Sequence[str] | None = None
    corrector_options: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    profile: str = "paper"
    seeds: Sequence[int] = (1,)
    folds: Sequence[str] = FOLDS
    dataset: Path | None = None
    raw: Path | None = None
    out: Path = Path("runs")
    threads: int = 1
    device: str = "cpu"

    def __post_init__(self) -> None:
        for name in ("imputers", "predictors", "seeds", "folds"):
            values = tuple(dict.fromkeys(getattr(self, name)))  # order kept, repeats dropped
            if not values:
                raise GridError(f"the grid needs at least one of --{name}")
            object.__setattr__(self, name, values)
        if self.cofe not in COFE_SETTINGS:
            raise GridError(f"--cofe {self.cofe!r}: expected one of {', '.join(COFE_SETTINGS)}")
        if self.correctors is None:
            object.__setattr__(self, "correctors", COFE_SETTINGS[self.cofe])
            without_cofe = "--cofe off"
        else:
            if self.cofe != "both":
                raise GridError("--cofe and --correctors both given: expected one of them")
            names = tuple(dict.fromkeys(str(c) for c in self.correctors))
            if not names or "" in names:
                raise GridError("--correctors: expected comma-separated corrector names "
                                f"({NO_CORRECTOR!r} for none), e.g. none,cofe,egofix")
            object.__setattr__(self, "correctors", names)
            without_cofe = "--correctors without cofe"
        mode = self.cofe_options.get("mode", self.cofe_mode)
        if self.cofe_mode is not None and mode != self.cofe_mode:
            raise GridError(f"--cofe-mode {self.cofe_mode} contradicts the CoFE option mode="
                            f"{mode}")
        if (self.cofe_options or self.cofe_mode is not None) and "cofe" not in self.correctors:
            raise GridError(f"CoFE options given with {without_cofe}")
        unused = sorted(set(self.corrector_options) - set(self.correctors))
        if unused:
            raise GridError(f"options given for {', '.join(unused)}, which is not among the "
                            f"grid's correctors ({', '.join(self.correctors)})")
        object.__setattr__(self, "cofe_options", dict(self.cofe_options))
        object.__setattr__(self, "corrector_options",
                           {k: dict(v) for k, v in self.corrector_options.items()})
        bad = [f for f in self.folds if f not in FOLDS]
        if bad:
            raise GridError(f"unknown fold {', '.join(bad)}: expected some of {', '.join(FOLDS)}")
        for seed in self.seeds:  # named as the grid's option, before any planning
            try:
                check_seed(seed, "--seeds")
            except BenchError as exc:
                raise GridError(str(exc)) from None
        get_profile(self.profile)  # an unknown name fails here, before any planning


@dataclass(frozen=True)
class Cell:
    """One run of the grid; ``corrector`` is its corrector's name (None: none); ``config`` is
    its :class:`RunConfig` (``out`` = its run directory, ``folds`` = the grid's folds)."""

    imputer: str
    predictor: str
    corrector: str | None
    seed: int
    config: RunConfig

    @property
    def cofe(self) -> bool:
        """Whether the cell's corrector is CoFE."""
        return self.corrector == "cofe"

    @property
    def name(self) -> str:
        """The run directory's name."""
        return Path(self.config.out).name

    @property
    def run_dir(self) -> Path:
        """The run directory."""
        return Path(self.config.out)


@dataclass(frozen=True)
class Task:
    """One unit of work.  ``config``: for ``fold`` and ``finalize`` the cell's run config; for
    ``imputer`` the config of a cell that uses the imputer (only its imputer, profile, seed,
    dataset, threads and device matter).  ``cache`` is the cache root the task must use."""

    kind: str
    config: RunConfig
    fold: str | None
    cell: str | None
    cache: str

    @property
    def key(self) -> tuple[str, str, str | None]:
        """Unique within a grid: (kind, cell or imputer stage, fold)."""
        owner = self.cell if self.kind != "imputer" else imputer_stage_name(self.config)
        return (self.kind, owner or "", self.fold)

    def label(self) -> str:
        """``<cell> fold <fold>``, ``imputer <name> fold <fold> seed <n>`` or ``<cell>
        (record)``, for progress and error lines."""
        if self.kind == "imputer":
            return f"{imputer_stage_name(self.config)} fold {self.fold}"
        if self.kind == "finalize":
            return f"{self.cell} (record)"
        return f"{self.cell} fold {self.fold}"


def imputer_stage_name(config: RunConfig) -> str:
    """``imputer <name> seed <n>``: the imputer stage a config trains."""
    return f"imputer {config.imputer} seed {config.seed}"


@dataclass
class Plan:
    """The cells and the tasks still to do (finished cell folds are left out: ``skipped``)."""

    spec: GridSpec
    cells: list[Cell]
    imputer_tasks: list[Task] = field(default_factory=list)
    fold_tasks: list[Task] = field(default_factory=list)
    skipped: list[tuple[str, str]] = field(default_factory=list)
    #: fold task key -> the key of the imputer task it waits for
    needs: dict[tuple, tuple] = field(default_factory=dict)

    @property
    def num_tasks(self) -> int:
        """Every task the grid runs: imputer stages, fold tasks and one record per cell."""
        return len(self.imputer_tasks) + len(self.fold_tasks) + len(self.cells)

    def finalize_task(self, cell: Cell, cache: str) -> Task:
        """The task that writes ``cell``'s record over all the grid's folds."""
        return Task("finalize", cell.config, None, cell.name, cache)


def check_names(spec: GridSpec) -> dict[str, bool]:
    """Load every plugin the grid names (before any work); return imputer name -> whether
    it trains.  An unknown name raises the registry's error (with the closest names)."""
    trains: dict[str, bool] = {}
    for imputer in spec.imputers:
        plugins = PluginSet.from_names({"imputer": imputer}, {})
        trains[imputer] = trainable(plugins.make("imputer"))
    for predictor in spec.predictors:
        PluginSet.from_names({"predictor": predictor}, {})
    for corrector in cell_correctors(spec):
        if corrector is not None:  # its option values are checked before any work too
            PluginSet.from_names({"corrector": corrector},
                                 {"corrector": corrector_options(spec, corrector)}
                                 ).make("corrector")
    return trains


def cell_correctors(spec: GridSpec) -> list[str | None]:
    """The grid's corrector settings as cells hold them (None: no corrector)."""
    return [None if c == NO_CORRECTOR else c for c in spec.correctors or ()]


def corrector_options(spec: GridSpec, corrector: str) -> dict[str, Any]:
    """The constructor options of every ``corrector`` cell of ``spec``."""
    if corrector != "cofe":
        return dict(spec.corrector_options.get(corrector, {}))
    mode = {} if spec.cofe_mode is None else {"mode": spec.cofe_mode}
    return {**spec.cofe_options, **mode}


def cell_config(spec: GridSpec, imputer: str, predictor: str, corrector: str | None, seed: int,
                dataset: Path) -> RunConfig:
    """The run config of one cell, its run directory under ``spec.out`` named by the library
    (``<imputer>-<corrector|none>-<predictor>-<profile>-seed<N>``)."""
    config = RunConfig(
        imputer=imputer, predictor=predictor, corrector=corrector,
        corrector_options={} if corrector is None else corrector_options(spec, corrector),
        profile=spec.profile,
        folds=spec.folds, seed=int(seed), dataset=dataset, out=None, threads=spec.threads,
        device=spec.device, progress=False)
    return replace(config, out=Path(spec.out) / default_run_dir(config).name)


def fold_finished(run_dir: Path, fold: str) -> bool:
    """True when ``run_dir`` holds a finished ``fold`` of the run its ``run.json`` describes
    (fold file with that fingerprint, predictions file intact).  Whether ``run.json`` matches
    the grid's settings is checked by the library when the cell's record is written."""
    ident, rec_path = run_dir / "run.json", run_dir / "folds" / f"{fold}.json"
    if not ident.is_file() or not rec_path.is_file():
        return False
    try:
        fingerprint = read_json(ident).get("fingerprint")
        rec = read_json(rec_path)
    except (OSError, ValueError):
        return False
    pred = run_dir / str(rec.get("predictions", ""))
    return (rec.get("fingerprint") == fingerprint and pred.is_file()
            and sha256_file(pred) == rec.get("predictions_sha256"))


def plan_grid(spec: GridSpec, dataset: Path, trains: dict[str, bool], cache: str) -> Plan:
    """The cells of ``spec`` on the built dataset ``dataset`` and their unfinished tasks.
    Fold tasks are ordered fold by fold, so that many cells can start at once; one imputer
    task per (trainable imputer, fold, seed) that an unfinished fold task needs."""
    cells = [Cell(imp, pred, cor, seed, cell_config(spec, imp, pred, cor, seed, dataset))
             for seed in spec.seeds for imp in spec.imputers for pred in spec.predictors
             for cor in cell_correctors(spec)]
    names = [c.name for c in cells]
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise GridError(f"two cells of the grid share the run directory {dup}: list each "
                        "plugin once")
    plan = Plan(spec, cells)
    stages: dict[tuple, Task] = {}
    for fold in spec.folds:
        for cell in cells:
            if fold_finished(cell.run_dir, fold):
                plan.skipped.append((cell.name, fold))
                continue
            task = Task("fold", cell.config, fold, cell.name, cache)
            plan.fold_tasks.append(task)
            if trains[cell.imputer]:
                stage = Task("imputer", cell.config, fold, None, cache)
                stages.setdefault(stage.key, stage)
                plan.needs[task.key] = stage.key
    plan.imputer_tasks = list(stages.values())
    return plan
