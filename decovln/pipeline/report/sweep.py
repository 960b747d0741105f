"""A sweep directory: its declared grid of jobs, the jobs found in it, and which are missing.

The grid is what the sweeper expands: the experiment's ``hydra.sweeper.params`` with the command
line's overrides on top (``multirun.yaml`` at the top of the sweep directory; without one, the
``.hydra/hydra.yaml`` of a job). A job is any folder below the sweep directory with a
``.hydra/overrides.yaml`` (so jobs run one by one, or elsewhere and copied in, count), and it is
finished when it holds ``job.json`` (``decovln.pipeline.jobs``). It is matched to the grid point whose
every ``key=value`` it has: from its own overrides, else its config choices and values.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
from hydra.core.override_parser.overrides_parser import OverridesParser
from omegaconf import DictConfig, OmegaConf

from decovln.core.entries import config_hash
from decovln.pipeline.jobs import JobResult, read_job, repeat_id
from decovln.pipeline.report.spec import ReportConfig

SEED_KEYS = ("seed", "train_seed")  # what repeats a grid point (never a row): the world's seed, training's
MULTIRUN_FILE = "multirun.yaml"


def parse_override(text: str) -> tuple[str, Any]:
    """``"+experiment=x"`` -> ``("experiment", "x")``; values parsed as YAML scalars (``1.0 == 1``)."""
    key, _, value = text.partition("=")
    try:
        parsed = yaml.safe_load(value) if value else ""
    except yaml.YAMLError:
        parsed = value
    return key.lstrip("+~"), parsed


def shown_path(path: str | Path) -> str:
    """``path`` as the table's files name it: relative to the working directory when it lies inside
    it (a sweep under ``runs/sweeps/`` of a checkout), else as given, so that a checked-in
    ``results.md`` holds no machine's absolute path."""
    try:
        return str(Path(path).resolve().relative_to(Path.cwd().resolve()))
    except (ValueError, OSError):
        return str(path)


NOT_RESULTS = ("paths.", "logger.", "hydra.")  # override keys that move no metric: never matched on


@dataclass(frozen=True)
class GridPoint:
    overrides: tuple[str, ...]

    @property
    def coords(self) -> dict[str, Any]:
        return dict(parse_override(o) for o in self.overrides)

    def describe(self, keys: Sequence[str]) -> str:
        """The ``key=value`` of ``keys`` (the swept ones), for messages."""
        coords = self.coords
        return ", ".join(f"{k}={coords[k]}" for k in keys if k in coords) or " ".join(self.overrides)


def expand_grid(params: Mapping[str, Any] | None, overrides: Sequence[str]) -> list[GridPoint]:
    """The jobs a basic sweep of ``params`` (``hydra.sweeper.params``) with ``overrides`` launches."""
    arguments = [f"{k}={v}" for k, v in (params or {}).items()] + list(overrides)
    parsed = OverridesParser.create().parse_overrides(arguments)
    return [GridPoint(tuple(job)) for batch in BasicSweeper.split_arguments(parsed, None) for job in batch]


def swept_keys(grid: Sequence[GridPoint]) -> list[str]:
    """Keys with more than one value in the grid, in the sweeper's order."""
    values: dict[str, set[str]] = {}
    for point in grid:
        for key, value in point.coords.items():
            values.setdefault(key, set()).add(repr(value))
    return [k for k, v in values.items() if len(v) > 1]


@dataclass
class Job:
    folder: Path
    coords: dict[str, Any]  # its own overrides, parsed
    choices: dict[str, Any]  # hydra.runtime.choices: group -> option
    config: DictConfig  # .hydra/config.yaml (unresolved)
    result: JobResult | None  # None: not finished (no job.json)

    def recipe(self, swept: Sequence[str]) -> str:
        """What this job ran, less what its grid point and repeat choose: ``<code> · config <digest>``,
        the digest over its saved config without the world's and training's seeds, the swept keys
        (a swept group's whole node) and what moves no metric (paths, logger, hydra). Jobs of one
        table at one recipe share it."""
        config = OmegaConf.to_container(self.config, resolve=False)
        for key in (*SEED_KEYS, *swept, *(k.rstrip(".") for k in NOT_RESULTS)):
            _drop(config, key)
        digest = config_hash(config)[:8]
        code = self.result.code if self.result is not None and self.result.code else "code unrecorded"
        return f"{code} · config {digest}"

    def value(self, key: str) -> Any:
        """This job's value of ``key``: its override, else its group choice, else its config value."""
        if key in self.coords:
            return self.coords[key]
        if key in self.choices:
            return self.choices[key]
        value = OmegaConf.select(self.config, key, default=None, throw_on_resolution_failure=False)
        return None if isinstance(value, DictConfig) else value


def _drop(config: dict, key: str) -> None:
    """Remove the dotted ``key`` from a plain nested config, if it is there."""
    *parents, last = key.split(".")
    for part in parents:
        config = config.get(part)
        if not isinstance(config, dict):
            return
    config.pop(last, None)


def load_job(folder: Path) -> Job:
    hydra_dir = folder / ".hydra"
    overrides = OmegaConf.to_container(OmegaConf.load(hydra_dir / "overrides.yaml")) or []
    hydra_file = hydra_dir / "hydra.yaml"
    choices = {}
    if hydra_file.is_file():
        choices = (
            OmegaConf.to_container(
                OmegaConf.select(
                    OmegaConf.load(hydra_file), "hydra.runtime.choices", default=OmegaConf.create({})
                )
            )
            or {}
        )
    config_file = hydra_dir / "config.yaml"
    config = OmegaConf.load(config_file) if config_file.is_file() else OmegaConf.create({})
    return Job(folder, dict(parse_override(o) for o in overrides), choices, config, read_job(folder))


@dataclass
class Sweep:
    folder: Path
    experiment: str
    spec: ReportConfig
    grid: list[GridPoint]  # the jobs this sweep launched (or would launch)
    axis: list[str]  # keys that make rows: swept here or by the experiment (not seed, not sections)
    own_grid: list[GridPoint] = field(default_factory=list)  # the experiment's own sweep, command line aside
    jobs: dict[GridPoint, Job] = field(default_factory=dict)  # finished, one per point (the newest)
    unfinished: dict[GridPoint, list[Path]] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    defaults: dict[str, Any] = field(default_factory=dict)  # section values where no job tells them

    @property
    def missing(self) -> list[GridPoint]:
        return [p for p in self.grid if p not in self.jobs]

    @property
    def swept(self) -> list[str]:
        return swept_keys(self.grid)

    def seed(self, point: GridPoint) -> Any:
        """The repeat a grid point is (``jobs.repeat_id``): its world seed, with its training seed when that differs."""
        job = self.jobs.get(point)
        result = job.result if job is not None else None
        world = point.coords.get("seed", result.seed if result else None)
        train = point.coords.get("train_seed", result.train_seed if result else None)
        return world if world is None else repeat_id(world, train)

    def section(self, point: GridPoint) -> str:
        """The section of a grid point: its values of ``report.sections`` (a key it does not sweep
        has one value: a job's, else ``defaults``), joined."""
        job = self.jobs.get(point) or next(iter(self.jobs.values()), None)
        values = []
        for key in self.spec.sections:
            value = point.coords.get(key, job.value(key) if job is not None else self.defaults.get(key))
            values.append(str(value) if value is not None else "?")
        return " · ".join(values) or "all"


def _declaration(folder: Path, jobs: Sequence[Job]) -> tuple[DictConfig, list[str], str]:
    """``(config with its report block, the grid's overrides, where the grid comes from)``."""
    multirun = folder / MULTIRUN_FILE
    if multirun.is_file():
        cfg = OmegaConf.load(multirun)
        return cfg, list(OmegaConf.to_container(cfg.hydra.overrides.task) or []), shown_path(multirun)
    if not jobs:
        raise FileNotFoundError(
            f"sweep={folder}: neither {MULTIRUN_FILE} nor any job folder (.hydra/overrides.yaml) "
            "is in it; pass the directory a multirun wrote (runs/multirun/<experiment>/<date>/<time>)"
        )
    first = jobs[0]
    hydra_cfg = OmegaConf.load(first.folder / ".hydra" / "hydra.yaml")
    cfg = OmegaConf.merge(first.config, {"hydra": {"sweeper": hydra_cfg.hydra.sweeper}})
    # the first job's own overrides, less the swept ones, are every job's (+experiment=<name>, ...)
    swept = set((hydra_cfg.hydra.sweeper.get("params") or {}).keys())
    own = OmegaConf.to_container(OmegaConf.load(first.folder / ".hydra" / "overrides.yaml")) or []
    keys = [parse_override(o)[0] for o in own]
    base = [o for o, k in zip(own, keys) if k not in swept and not k.startswith(NOT_RESULTS)]
    return cfg, base, shown_path(first.folder / ".hydra" / "hydra.yaml")


def read_spec(cfg: DictConfig, where: str) -> ReportConfig:
    """The ``report:`` block of a saved config, checked against the schema."""
    block = cfg.get("report") or {}
    try:
        merged = OmegaConf.merge(OmegaConf.structured(ReportConfig), block)
    except Exception as exc:
        raise ValueError(f"{where}: the report block does not fit the schema ({exc})") from None
    return OmegaConf.to_object(merged)


def declared_sweep(cfg: DictConfig, overrides: Sequence[str], folder: Path, where: str) -> Sweep:
    """The sweep that ``cfg`` (a config with its ``hydra`` node) declares with ``overrides``, no job yet."""
    spec = read_spec(cfg, where)
    params = cfg.hydra.sweeper.get("params")
    grid, own = expand_grid(params, overrides), expand_grid(params, [])
    swept = set(swept_keys(grid)) | set(swept_keys(own))  # a value the command line fixed still names its row
    axis = [k for k in grid[0].coords if k in swept and k not in SEED_KEYS and k not in spec.sections]
    return Sweep(folder, str(cfg.get("experiment_name", "default")), spec, grid, axis, own)


def _note_mixed(sweep: Sweep, what: str, values: list[str | None], caution: str) -> None:
    """A note when the jobs' recorded ``values`` (None: not recorded) are not all one."""
    counts = Counter(v or "unrecorded" for v in values)
    if len(counts) > 1:
        sweep.notes.append(f"{what}: " + "; ".join(f"{v} ({n} jobs)" for v, n in sorted(counts.items())) + f": {caution}")


def open_sweep(folder: str | Path) -> Sweep:
    """Read the declared grid of ``folder`` and match the jobs found under it."""
    folder = Path(folder).expanduser().resolve()
    if not folder.is_dir():
        raise FileNotFoundError(f"sweep={folder}: no such directory")
    jobs = [load_job(p.parent.parent) for p in sorted(folder.rglob(".hydra/overrides.yaml"))]
    cfg, overrides, where = _declaration(folder, jobs)
    sweep = declared_sweep(cfg, overrides, folder, where)
    grid = sweep.grid
    extras: dict[tuple[str, ...], int] = {}
    finished: dict[GridPoint, list[Job]] = {}
    for job in jobs:
        point = next((p for p in grid if all(job.value(k) == v for k, v in p.coords.items()
                                             if not k.startswith(NOT_RESULTS))), None)
        if point is None:
            sweep.notes.append(f"{shown_path(job.folder)} is not a job of the declared grid ({where}); it is left out")
            continue
        extra = tuple(sorted(f"{k}={v}" for k, v in job.coords.items() if k not in point.coords))
        extras[extra] = extras.get(extra, 0) + 1
        if job.result is None:
            sweep.unfinished.setdefault(point, []).append(job.folder)
        else:
            finished.setdefault(point, []).append(job)
    for point, candidates in finished.items():
        newest = max(candidates, key=lambda j: j.result.finished)
        sweep.jobs[point] = newest
        if len(candidates) > 1:
            others = ", ".join(shown_path(j.folder) for j in candidates if j is not newest)
            sweep.notes.append(
                f"{point.describe(sweep.swept)}: {len(candidates)} finished jobs; the newest, "
                f"{shown_path(newest.folder)}, is used (not {others})"
            )
    results = [job.result for job in sweep.jobs.values()]
    _note_mixed(sweep, "jobs ran different recipes (code · config digest, Job.recipe)",
                [job.recipe(sweep.swept) for job in sweep.jobs.values()],
                "a table at one recipe has one; compare their rows only if the changes between them cannot move the metrics")
    _note_mixed(sweep, "jobs ran on different machines (job.json's machine)", [r.machine for r in results],
                "another CPU's kernels or library release may round training otherwise, so their rows may differ by more than the method")
    if len(extras) > 1:
        sweep.notes.append(
            "jobs differ in overrides outside the grid: "
            + "; ".join(f"{' '.join(e) or '(none)'} ({n} jobs)" for e, n in extras.items())
        )
    return sweep
