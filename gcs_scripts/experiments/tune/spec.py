"""A tune spec: YAML in, a validated ``TuneSpec`` out (``load_tune_spec``), refused before anything flies.

    name: tune_robust
    start: pd_eso_robust          # the case book's controller the tune starts from
    cases: [helix, z_gust]        # each flown over the world distribution by every candidate
    world: realistic              # the campaign spec's world, dimensions, fixed and divergence
    samples: 100                  # worlds per case and candidate
    seed: 2026                    # the worlds' root seed: every candidate flies the same worlds
    dimensions: {scenario.world.wind.mean_mps[0]: {uniform: [1.0, 10.0]}}
    params:                       # what is tuned: one value laid at each of its keys (any fc. key), in bounds
      att_kp: {keys: [fc.attitude.kp[0], fc.attitude.kp[1]], low: 80.0, high: 400.0, log: true}
    objective:                    # the sum of weight x quantile of a case metric over the distribution
      - {case: helix, metric: rms_error_5_10s_m, quantile: 0.9, weight: 1.0}
    constraints: {phase_margin_deg: 30.0, gain_margin_db: 6.0, max_diverged: 0}
    optimizer: {sampler: tpe, trials: 100, seed: 1}
    holdout: {samples: 100, seed: 7, compare: [pd_lag]}

A candidate is one complete fc configuration flown in every case (a vehicle has one set of gains): the start
controller's configuration as it flies the first case, then the spec's ``fixed`` ``fc.`` keys, then the
params' values. Each candidate's flights are campaigns (one per case, ``gcs_scripts.experiments.campaign``)
with the spec's seed, so candidates are compared on the same worlds (common random numbers); the hold-out
flies worlds drawn from ``holdout.seed``, which tuning never uses.
"""

from __future__ import annotations

import copy
import hashlib
import json
from functools import cached_property
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import ConfigDict, Field, Strict, TypeAdapter, model_validator
from pydantic.dataclasses import dataclass

from gcs_scripts.experiments.campaign.spec import Spec, SpecError, assign, build_spec, parse_key
from gcs_scripts.experiments.cases import CaseBook, load_cases
from gcs_scripts.experiments.flown import as_mapping, flown_config
from gcs_scripts.experiments.tune import SAMPLERS
from sitl_common.config import ConfigError, read_yaml, validate

_CFG = ConfigDict(extra="forbid")
_Real = Annotated[float, Strict()]
CANDIDATE = "candidate"  #: the name a candidate flies under in its campaigns' case book


@dataclass(frozen=True, config=_CFG)
class Param:
    """One tuned value, laid at every key of ``keys`` (e.g. roll and pitch alike), in [low, high]."""

    keys: tuple[str, ...] = Field(min_length=1)
    low: _Real = 0.0
    high: _Real = 1.0
    log: bool = False

    @model_validator(mode="after")
    def _bounds(self) -> Param:
        if not self.low < self.high:
            raise ValueError(f"low < high needed, got [{self.low:g}, {self.high:g}]")
        if self.log and not self.low > 0:
            raise ValueError(f"log: low > 0 needed, got {self.low:g}")
        for key in self.keys:
            if parse_key(key)[0] != "fc":
                raise ValueError(f"{key}: a tuned key is an fc. key")
        return self


@dataclass(frozen=True, config=_CFG)
class Term:
    """weight x the ``quantile`` of ``metric`` of ``case`` over the distribution's worlds."""

    case: str
    metric: str
    quantile: Annotated[float, Strict(), Field(ge=0.0, le=1.0)] = 0.9
    weight: Annotated[float, Strict(), Field(gt=0.0, le=1e6)] = 1.0


@dataclass(frozen=True, config=_CFG)
class Constraints:
    """Every loop's margins at the world's nominal point (``sitl analyze``; a candidate short of them is pruned
    before it flies) and the diverged runs a candidate may have (more: infeasible)."""

    phase_margin_deg: Annotated[float, Strict(), Field(ge=0.0, le=90.0)] = 30.0
    gain_margin_db: Annotated[float, Strict(), Field(ge=0.0, le=60.0)] = 6.0
    max_diverged: Annotated[int, Strict(), Field(ge=0)] = 0


@dataclass(frozen=True, config=_CFG)
class Optimizer:
    """The sampler (seeded), the trials to finish and, for TPE, whether it models the params jointly
    (``multivariate``: Optuna's multivariate TPE, its default for one objective) or one by one."""

    sampler: Literal[SAMPLERS] = "tpe"  # type: ignore[valid-type]
    multivariate: bool = True
    trials: Annotated[int, Strict(), Field(ge=1, le=100_000)] = 100
    seed: Annotated[int, Strict(), Field(ge=0)] = 0


@dataclass(frozen=True, config=_CFG)
class Holdout:
    """Worlds never used in tuning (``seed`` differs from the spec's), flown by the result, the start and
    ``compare``'s controllers."""

    samples: Annotated[int, Strict(), Field(ge=1, le=1_000_000)] = 100
    seed: Annotated[int, Strict(), Field(ge=0)] = 1
    compare: tuple[str, ...] = ("pd_lag",)


@dataclass(frozen=True, config=_CFG)
class Target:
    """A hold-out target on the result: ``stat`` (median, p90, max) of ``metric`` of ``case`` <= ``max``."""

    case: str
    metric: str
    stat: Literal["median", "p90", "max"]
    max: _Real


@dataclass(frozen=True, config=_CFG)
class TuneData:
    start: str
    cases: tuple[str, ...] = Field(min_length=1)
    params: dict[str, Param] = Field(min_length=1)
    objective: tuple[Term, ...] = Field(min_length=1)
    samples: Annotated[int, Strict(), Field(ge=1, le=1_000_000)] = 100
    seed: Annotated[int, Strict(), Field(ge=0)] = 0
    name: str = "tune"
    description: str = ""
    world: str | dict[str, Any] = "ideal"
    dimensions: dict[str, Any] = Field(default_factory=dict)
    fixed: dict[str, Any] = Field(default_factory=dict)
    divergence: dict[str, Any] | None = None
    chunk: Annotated[int, Strict(), Field(ge=1)] | None = None
    constraints: Constraints = Constraints()
    optimizer: Optimizer = Optimizer()
    holdout: Holdout = Holdout()
    targets: tuple[Target, ...] = ()
    #: hold-out: the result's worst run of each objective metric no worse than this controller's (or none)
    worst_no_worse_than: str | None = None


_DATA = TypeAdapter(TuneData)


class TuneSpec:
    """A validated tune: the data, the case book, each case's campaign spec for a candidate."""

    def __init__(self, data: TuneData, *, raw: dict[str, Any], book: CaseBook, source: str) -> None:
        self.data = data
        self.raw = raw
        self.book = book
        self.source = source

    @cached_property
    def digest(self) -> str:
        return hashlib.sha256(json.dumps(self.raw, sort_keys=True, default=str).encode()).hexdigest()[:16]

    @cached_property
    def start_mapping(self) -> dict[str, Any]:
        """The start controller's complete fc configuration (as it flies the first case) with the fixed fc keys."""
        base = as_mapping(flown_config(self.book, self.data.cases[0], controller=self.data.start))
        for key, value in self.data.fixed.items():
            namespace, path = parse_key(key)
            if namespace == "fc":
                assign(base, path, value)
        return base

    def start_values(self) -> dict[str, float]:
        """Each param's value in the start configuration (its first key's), clipped to its bounds."""
        out = {}
        for name, p in self.data.params.items():
            node: Any = self.start_mapping
            for part in parse_key(p.keys[0])[1]:
                node = node[part]
            out[name] = min(max(float(node), p.low), p.high)
        return out

    def candidate(self, values: dict[str, float]) -> dict[str, Any]:
        """The complete fc configuration of a candidate: the start's with each param's value at its keys."""
        out = copy.deepcopy(self.start_mapping)
        for name, p in self.data.params.items():
            for key in p.keys:
                assign(out, parse_key(key)[1], float(values[name]))
        return out

    def campaign(self, case: str, controllers: dict[str, dict[str, Any]], *, samples: int, seed: int,
                 check_runs: bool = False) -> Spec:
        """The campaign that flies ``case`` over the distribution with ``controllers`` (name -> complete fc
        configuration; book names map to ``{}``: flown as the book has them)."""
        d = self.data
        layer = {"controllers": {n: {"label": n, "fc": fc} for n, fc in controllers.items() if fc}}
        data: dict[str, Any] = {"name": f"{d.name}-{case}", "case": case, "controllers": list(controllers),
                                "samples": samples, "seed": seed, "world": d.world, "dimensions": d.dimensions,
                                "fixed": {k: v for k, v in d.fixed.items() if parse_key(k)[0] != "fc"}}
        if d.divergence is not None:
            data["divergence"] = d.divergence
        if d.chunk is not None:
            data["chunk"] = d.chunk
        if not d.dimensions:
            data.pop("samples")
        return build_spec(data, cases_data=layer if layer["controllers"] else None, source=self.source,
                          check_runs=check_runs)


def _check(spec: TuneSpec) -> list[str]:
    """Problems beyond the schema: names of the book, each case's campaign (keys and ranges, as ``sitl campaign``
    checks them) with every param at its bounds, the metrics."""
    d = spec.data
    book = spec.book
    problems = []
    for case in d.cases:
        if case not in book.cases:
            problems.append(f"cases: {case!r} is not one of {', '.join(sorted(book.cases))}")
    for c in (d.start, *d.holdout.compare, *([d.worst_no_worse_than] if d.worst_no_worse_than else [])):
        if c not in book.controllers:
            problems.append(f"controller {c!r}: not one of {', '.join(sorted(book.controllers))}")
    for i, t in enumerate((*d.objective, *d.targets)):
        if t.case not in d.cases:
            problems.append(f"{'objective' if i < len(d.objective) else 'targets'}: case {t.case!r} is not one of "
                            f"the spec's cases {list(d.cases)}")
    if d.holdout.seed == d.seed:
        problems.append(f"holdout.seed = {d.holdout.seed}: must differ from seed (worlds never used in tuning)")
    if problems:
        return problems
    for name, p in d.params.items():
        for bound in (p.low, p.high):
            try:
                values = {n: (bound if n == name else v) for n, v in spec.start_values().items()}
                for case in d.cases:
                    spec.campaign(case, {CANDIDATE: spec.candidate(values)}, samples=1, seed=d.seed)
            except (ConfigError, KeyError, IndexError, TypeError) as exc:
                lines = str(exc).splitlines() or [repr(exc)]
                problems += [f"params.{name}: bound {bound:g}: {line.replace(spec.source + ': ', '')}"
                             for line in lines]
    if not problems:
        from gcs_scripts.experiments.campaign.runner import metric_names

        for case in d.cases:
            try:
                campaign = spec.campaign(case, {CANDIDATE: spec.start_mapping}, samples=d.samples, seed=d.seed,
                                         check_runs=True)
            except ConfigError as exc:
                problems += [line.replace(spec.source + ": ", "") for line in str(exc).splitlines()]
                continue
            names = metric_names(campaign)
            for t in (*d.objective, *d.targets):
                if t.case == case and t.metric not in names:
                    problems.append(f"metric {t.metric!r} of case {case}: not one of {', '.join(names)}")
    return list(dict.fromkeys(problems))


def build_tune_spec(raw: dict[str, Any], *, source: str = "tune spec") -> TuneSpec:
    """Validate a tune spec mapping: every problem at once, one line each, naming the key and what is allowed."""
    data = validate(_DATA, raw, source=source)
    try:
        book = load_cases()
    except ConfigError as exc:
        raise SpecError(f"{source}: cases: {exc}") from None
    spec = TuneSpec(data, raw=raw, book=book, source=source)
    problems = _check(spec)
    if problems:
        raise SpecError("\n".join(f"{source}: {p}" for p in problems))
    return spec


def load_tune_spec(path: str | Path) -> TuneSpec:
    """Read and validate a tune spec file."""
    return build_tune_spec(read_yaml(path), source=str(path))
