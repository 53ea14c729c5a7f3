"""A campaign spec: YAML in, a validated plan of runs out (``load_spec``), refused before any run starts.

The spec names a case of the case book, the controllers, the dimensions to sweep (key paths into the flight
controller's configuration ``fc.``, the plant's ``sim.`` or the case's scenario ``scenario.``) with a
distribution each, the number of random samples and a root seed::

    name: gust_mass
    case: z_gust
    controllers: [pd, pd_eso]
    samples: 500                 # random samples, crossed with every grid dimension and every controller
    seed: 1
    fixed:                       # laid over every run (same key paths): e.g. a shorter case
      scenario.duration_s: 8.0
    dimensions:
      scenario.disturbance[0].amplitude: {uniform: [0.0, 6.0]}
      sim.vehicle.mass_kg: {normal: [1.06, 0.1], low: 0.8, high: 1.4}
      fc.observer.beta: {choice: [[100, 950, 6800], [45, 675, 3375]]}
      fc.position.kp: {grid: [[5, 5, 5], [8, 8, 8]]}

Every problem is reported at once, one line each, naming the key and what is allowed; ranges come from the
configuration schemas themselves (each grid/choice value and each random distribution's support bounds are laid
over the configuration and validated), and then every run's full set of values is validated the same way.

Runs: index = ((controller * n_grid) + grid point) * samples + sample. A run is a pure function of
(spec, index): its random values come from ``SeedSequence(seed, spawn_key=(0, sample, crc32(key)))``, so every
controller and grid point sees the same draws (paired comparisons) and adding a dimension leaves the others'
draws alone; its own seed (for stochastic world models) from ``SeedSequence(seed, spawn_key=(1, index))``.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import re
import zlib
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from pydantic import TypeAdapter, ValidationError

from fc.config import FcConfig
from fc.config import load_config as load_fc_config
from gcs_scripts.experiments.cases import Case, CaseBook, is_controller_file, load_cases, with_controllers
from simlink.config import SimConfig
from simlink.config import load_config as load_sim_config
from simlink.world.config import WorldConfig, load_world, world_params
from sitl_common.config import ConfigError, merge, read_yaml

NAMESPACES = ("fc", "sim", "scenario")
DISTRIBUTIONS = ("grid", "choice", "uniform", "loguniform", "normal")
RANDOM = ("choice", "uniform", "loguniform", "normal")
TOP_KEYS = {"name", "case", "cases", "controllers", "samples", "seed", "fixed", "dimensions", "divergence", "chunk",
            "world",
            "description"}
NORMAL_SPAN_SD = 6.0  # an untruncated normal's support is checked over mean +- this many standard deviations

_FC = TypeAdapter(FcConfig)
_SIM = TypeAdapter(SimConfig)
_CASE = TypeAdapter(Case)
_WORLD = TypeAdapter(WorldConfig)
_TOKEN = re.compile(r"\.?([A-Za-z_][A-Za-z0-9_]*)|\[(\d+)\]")


class SpecError(ConfigError):
    """A campaign spec that cannot run; the message has one line per problem."""


def parse_key(key: str) -> tuple[str, tuple[str | int, ...]]:
    """``"scenario.disturbance[0].amplitude"`` -> ``("scenario", ("disturbance", 0, "amplitude"))``."""
    parts: list[str | int] = []
    pos = 0
    while pos < len(key):
        m = _TOKEN.match(key, pos)
        if m is None or (pos == 0 and m.group(0).startswith(".")):
            raise ValueError(f"malformed key path (expected name.name[index]...) at {key[pos:]!r}")
        parts.append(m.group(1) if m.group(1) is not None else int(m.group(2)))
        pos = m.end()
    if not parts or parts[0] not in NAMESPACES:
        raise ValueError(f"key path must start with one of {', '.join(n + '.' for n in NAMESPACES)}")
    if len(parts) < 2:
        raise ValueError("key path names a namespace, not a key")
    return str(parts[0]), tuple(parts[1:])


def _jsonable(value: Any) -> Any:
    if isinstance(value, tuple | list):
        return [_jsonable(v) for v in value]
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    return value


def lookup(base: Any, path: tuple[str | int, ...]) -> str | None:
    """Why ``path`` does not exist in ``base`` (None if it does)."""
    node = base
    for depth, part in enumerate(path):
        where = "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in path[:depth]).lstrip(".") or "(top)"
        if isinstance(part, int):
            if not isinstance(node, list):
                return f"{where} is not a list"
            if part >= len(node):
                return f"{where} has {len(node)} entries (index {part} out of range)"
            node = node[part]
        else:
            if not isinstance(node, dict):
                return f"{where} has no keys"
            if part not in node:
                return f"unknown key {part!r} in {where} (known: {', '.join(sorted(node))})"
            node = node[part]
    return None


def assign(base: Any, path: tuple[str | int, ...], value: Any) -> None:
    """Set ``path`` in the nested mapping/list ``base`` in place (a mapping value merges into a mapping)."""
    node = base
    for part in path[:-1]:
        node = node[part]
    last = path[-1]
    if isinstance(value, dict) and isinstance(node[last], dict):
        node[last] = merge(node[last], value)
    else:
        node[last] = copy.deepcopy(value)


def overrides_for(full: dict[str, Any], paths: list[tuple[str | int, ...]]) -> dict[str, Any]:
    """The smallest override mapping that, merged over the unmodified base, gives ``full`` at every path: nested
    mappings down to each key, and a list whole (from ``full``) where the path runs through one."""
    out: dict[str, Any] = {}
    for path in paths:
        src: Any = full
        dst = out
        for depth, part in enumerate(path):
            nxt = src[part]
            last = depth == len(path) - 1
            if isinstance(part, str) and isinstance(nxt, list) and not last:
                dst[part] = copy.deepcopy(nxt)  # a list is replaced whole by a merge
                break
            if last or not isinstance(nxt, dict):
                dst[part] = copy.deepcopy(nxt)
                break
            dst = dst.setdefault(part, {})
            src = nxt
    return out


@dataclass(frozen=True)
class Dimension:
    """One swept key: a distribution over values laid at ``namespace`` + ``path``."""

    key: str
    namespace: str
    path: tuple[str | int, ...]
    kind: str
    values: tuple[Any, ...] = ()  # grid / choice
    p: tuple[float, ...] | None = None  # choice weights
    a: float = 0.0  # uniform/loguniform low, normal mean
    b: float = 0.0  # uniform/loguniform high, normal sd
    low: float | None = None  # normal truncation
    high: float | None = None

    @property
    def is_grid(self) -> bool:
        return self.kind == "grid"

    @property
    def numeric(self) -> bool:
        """Whether every value is a real number (the column is then float64; else JSON text)."""
        if self.kind in ("grid", "choice"):
            return all(isinstance(v, int | float) and not isinstance(v, bool) for v in self.values)
        return True

    def support(self) -> tuple[Any, ...]:
        """The values that bound what this dimension can produce (laid over the configuration to validate)."""
        if self.kind in ("grid", "choice"):
            return self.values
        if self.kind in ("uniform", "loguniform"):
            return (self.a, self.b)
        lo = self.low if self.low is not None else self.a - NORMAL_SPAN_SD * self.b
        hi = self.high if self.high is not None else self.a + NORMAL_SPAN_SD * self.b
        return (lo, hi)

    def draw(self, rng: np.random.Generator) -> Any:
        if self.kind == "choice":
            return self.values[int(rng.choice(len(self.values), p=self.p))]
        if self.kind == "uniform":
            return float(rng.uniform(self.a, self.b))
        if self.kind == "loguniform":
            return float(math.exp(rng.uniform(math.log(self.a), math.log(self.b))))
        lo = -math.inf if self.low is None else self.low
        hi = math.inf if self.high is None else self.high
        for _ in range(10_000):  # truncation by rejection: deterministic for a given generator
            v = float(rng.normal(self.a, self.b))
            if lo <= v <= hi:
                return v
        raise SpecError(f"dimensions.{self.key}: normal truncated to [{lo}, {hi}] rejects nearly every draw")


def _number(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


def parse_dimension(key: str, raw: Any, problems: list[str]) -> Dimension | None:
    where = f"dimensions.{key}"
    try:
        namespace, path = parse_key(key)
    except ValueError as exc:
        problems.append(f"{where}: {exc}")
        return None
    if not isinstance(raw, dict):
        problems.append(f"{where}: expected a distribution mapping like {{uniform: [lo, hi]}}, got {raw!r}")
        return None
    kinds = [k for k in raw if k in DISTRIBUTIONS]
    extra = sorted(set(raw) - set(DISTRIBUTIONS) - {"p", "low", "high"})
    if len(kinds) != 1:
        problems.append(f"{where}: exactly one distribution of {', '.join(DISTRIBUTIONS)} expected, got "
                        f"{sorted(raw) or 'none'}")
        return None
    kind = kinds[0]
    arg = raw[kind]
    allowed_extra = {"choice": {"p"}, "normal": {"low", "high"}}.get(kind, set())
    bad = sorted((set(raw) - {kind}) - allowed_extra) or extra
    if bad:
        problems.append(f"{where}: {kind} takes no {', '.join(map(str, bad))}"
                        + (f" (allowed: {', '.join(sorted(allowed_extra))})" if allowed_extra else ""))
        return None
    if kind == "grid" and isinstance(arg, dict):  # {linspace: [start, stop, n]} or {geomspace: [start, stop, n]}
        form = next(iter(arg)) if len(arg) == 1 else None
        spread = arg.get(form) if form in ("linspace", "geomspace") else None
        if (not isinstance(spread, list) or len(spread) != 3 or not all(_number(x) for x in spread[:2])
                or not isinstance(spread[2], int) or isinstance(spread[2], bool) or spread[2] < 1
                or (form == "geomspace" and not (spread[0] > 0 and spread[1] > 0))):
            problems.append(f"{where}: grid takes a list of values, {{linspace: [start, stop, n]}} or {{geomspace: "
                            f"[start, stop, n]}} (n >= 1; geomspace: start, stop > 0), got {arg!r}")
            return None
        values = getattr(np, form)(float(spread[0]), float(spread[1]), spread[2])
        return Dimension(key, namespace, path, kind, values=tuple(float(v) for v in values))
    if kind in ("grid", "choice"):
        if not isinstance(arg, list) or not arg:
            problems.append(f"{where}: {kind} needs a non-empty list of values, got {arg!r}")
            return None
        p = None
        if kind == "choice" and "p" in raw:
            p = raw["p"]
            if (not isinstance(p, list) or len(p) != len(arg) or not all(_number(x) and x >= 0 for x in p)
                    or not math.isclose(sum(p), 1.0, abs_tol=1e-9)):
                problems.append(f"{where}: p must be {len(arg)} non-negative weights summing to 1, got {p!r}")
                return None
            p = tuple(float(x) for x in p)
        return Dimension(key, namespace, path, kind, values=tuple(arg), p=p)
    if not isinstance(arg, list) or len(arg) != 2 or not all(_number(x) for x in arg):
        what = "[mean, sd]" if kind == "normal" else "[low, high]"
        problems.append(f"{where}: {kind} needs {what} (two finite numbers), got {arg!r}")
        return None
    a, b = float(arg[0]), float(arg[1])
    if kind == "uniform" and not a < b:
        problems.append(f"{where}: uniform [low, high] needs low < high, got [{a:g}, {b:g}]")
        return None
    if kind == "loguniform" and not 0 < a < b:
        problems.append(f"{where}: loguniform [low, high] needs 0 < low < high, got [{a:g}, {b:g}]")
        return None
    if kind == "normal":
        if not b > 0:
            problems.append(f"{where}: normal [mean, sd] needs sd > 0, got sd = {b:g}")
            return None
        low, high = raw.get("low"), raw.get("high")
        for name, v in (("low", low), ("high", high)):
            if v is not None and not _number(v):
                problems.append(f"{where}: normal {name} must be a finite number, got {v!r}")
                return None
        if low is not None and high is not None and not low < high:
            problems.append(f"{where}: normal truncation needs low < high, got [{low:g}, {high:g}]")
            return None
        return Dimension(key, namespace, path, kind, a=a, b=b, low=None if low is None else float(low),
                         high=None if high is None else float(high))
    return Dimension(key, namespace, path, kind, a=a, b=b)


@dataclass(frozen=True)
class Run:
    """One flight of the campaign: what ``run_case`` (or the batch engine) needs, plus its identity."""

    index: int
    run_id: str
    controller: str
    grid: int
    sample: int
    seed: int
    values: dict[str, Any]  # dimension key -> value laid for this run
    fc_overrides: dict[str, Any]
    sim_overrides: dict[str, Any]
    scenario_overrides: dict[str, Any]


@dataclass(frozen=True)
class Spec:
    """A validated campaign: ``run(i)`` builds run ``i``; ``digest`` identifies what the runs are."""

    data: dict[str, Any]  # the spec as read (JSON-able), with the case-book overrides inline
    cases_data: dict[str, Any] | None = None
    source: str = "spec"
    dimensions: tuple[Dimension, ...] = field(default=())

    @property
    def name(self) -> str:
        return str(self.data.get("name", "campaign"))

    @property
    def case(self) -> str:
        return str(self.data["case"])

    @property
    def controllers(self) -> tuple[str, ...]:
        return tuple(self.data["controllers"])

    @property
    def seed(self) -> int:
        return int(self.data.get("seed", 0))

    @property
    def fixed(self) -> dict[str, Any]:
        return dict(self.data.get("fixed") or {})

    @property
    def divergence_m(self) -> float:
        return float((self.data.get("divergence") or {}).get("max_error_m", 100.0))

    @property
    def chunk(self) -> int | None:
        return self.data.get("chunk")

    @property
    def grid_dims(self) -> tuple[Dimension, ...]:
        return tuple(d for d in self.dimensions if d.is_grid)

    @property
    def random_dims(self) -> tuple[Dimension, ...]:
        return tuple(d for d in self.dimensions if not d.is_grid)

    @property
    def samples(self) -> int:
        return int(self.data.get("samples", 1 if not self.random_dims else 0))

    @property
    def n_grid(self) -> int:
        return math.prod(len(d.values) for d in self.grid_dims)

    @property
    def total(self) -> int:
        return len(self.controllers) * self.n_grid * self.samples

    @cached_property
    def digest(self) -> str:
        blob = json.dumps({"spec": self.data, "cases": self.cases_data}, sort_keys=True, default=str)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]

    @cached_property
    def book(self) -> CaseBook:
        return load_cases(overrides=self.cases_data) if self.cases_data else load_cases()

    @cached_property
    def _grid_points(self) -> list[tuple[Any, ...]]:
        return list(itertools.product(*(d.values for d in self.grid_dims)))

    @cached_property
    def _bases(self) -> dict[str, Any]:
        """The unmodified configurations, as plain mappings: fc per controller, sim, the case."""
        book = self.book
        fc = {c: _jsonable(_FC.dump_python(load_fc_config(overrides=book.controller_overrides(self.case,
                                                                                               controller=c))))
              for c in self.controllers}
        return {"fc": fc, "sim": _jsonable(_SIM.dump_python(load_sim_config())),
                "scenario": {**_jsonable(_CASE.dump_python(book.cases[self.case])),
                             "world": _jsonable(world_params(self.world))}}

    @cached_property
    def world(self) -> WorldConfig:
        """The world every run starts from (``world:``: a name of simlink/worlds/ or a mapping; default ideal);
        ``scenario.world.*`` keys lay over it, and each run's seed becomes its seed."""
        world = self.data.get("world", "ideal")
        if isinstance(world, dict):
            return load_world("ideal", overrides=world)
        return load_world(world)

    def base(self, namespace: str, controller: str) -> Any:
        return self._bases["fc"][controller] if namespace == "fc" else self._bases[namespace]

    def run_id(self, index: int) -> str:
        c, rest = divmod(index, self.n_grid * self.samples)
        g, s = divmod(rest, self.samples)
        gw, sw = len(str(max(self.n_grid - 1, 0))), len(str(max(self.samples - 1, 0)))
        return f"{self.controllers[c]}-g{g:0{gw}d}-s{s:0{sw}d}"

    def index_of(self, run_id: str) -> int:
        for i in range(self.total):
            if self.run_id(i) == run_id:
                return i
        raise KeyError(f"no run {run_id!r} in campaign {self.name!r} ({self.total} runs, e.g. {self.run_id(0)})")

    def values(self, index: int) -> tuple[str, int, int, dict[str, Any]]:
        """controller, grid point, sample and the dimension values of run ``index``."""
        if not 0 <= index < self.total:
            raise IndexError(f"run index {index} outside 0..{self.total - 1}")
        c, rest = divmod(index, self.n_grid * self.samples)
        g, s = divmod(rest, self.samples)
        values: dict[str, Any] = {}
        point = dict(zip((d.key for d in self.grid_dims), self._grid_points[g]))
        for d in self.dimensions:
            if d.is_grid:
                values[d.key] = point[d.key]
            else:
                ss = np.random.SeedSequence(self.seed, spawn_key=(0, s, zlib.crc32(d.key.encode())))
                values[d.key] = d.draw(np.random.default_rng(ss))
        return self.controllers[c], g, s, values

    def run_seed(self, index: int) -> int:
        ss = np.random.SeedSequence(self.seed, spawn_key=(1, index))
        return int(ss.generate_state(1, dtype=np.uint64)[0] >> np.uint64(1))

    def layered(self, controller: str, values: dict[str, Any]) -> dict[str, tuple[Any, list[tuple]]]:
        """Per namespace: the full configuration with ``fixed`` and ``values`` laid over it, and the paths set."""
        out: dict[str, tuple[Any, list[tuple]]] = {}
        for key, value in [*self.fixed.items(), *values.items()]:
            namespace, path = parse_key(key)
            if namespace not in out:
                out[namespace] = (copy.deepcopy(self.base(namespace, controller)), [])
            assign(out[namespace][0], path, value)
            out[namespace][1].append(path)
        return out

    def run(self, index: int) -> Run:
        controller, g, s, values = self.values(index)
        layered = self.layered(controller, values)
        ovr = {ns: overrides_for(*layered[ns]) if ns in layered else {} for ns in NAMESPACES}
        return Run(index=index, run_id=self.run_id(index), controller=controller, grid=g, sample=s,
                   seed=self.run_seed(index), values=values, fc_overrides=ovr["fc"], sim_overrides=ovr["sim"],
                   scenario_overrides=ovr["scenario"])

    def runs(self) -> list[Run]:
        return [self.run(i) for i in range(self.total)]

    def check_layered(self, layered: dict[str, tuple[Any, list[tuple]]]) -> list[str]:
        """Validation messages (``key = value: what is allowed``) of the configurations laid with values."""
        problems = []
        for namespace, (full, _) in layered.items():
            parts = [(namespace, {"fc": _FC, "sim": _SIM, "scenario": _CASE}[namespace], full)]
            if namespace == "scenario":
                full = {k: v for k, v in full.items() if k != "world"}
                parts = [("scenario", _CASE, full), ("scenario.world", _WORLD, layered[namespace][0]["world"])]
            for prefix, adapter, data in parts:
                try:
                    adapter.validate_python(data)
                except ValidationError as exc:
                    for item in exc.errors():
                        key = ".".join(str(p) for p in item["loc"])
                        problems.append(f"{prefix}.{key} = {item.get('input')!r}: {item['msg']}")
            if namespace == "scenario" and full.get("gains") not in self.book.gain_sets:
                problems.append(f"scenario.gains = {full.get('gains')!r}: not one of the gain sets "
                                f"{', '.join(sorted(self.book.gain_sets))}")
        return problems


def _problems_of_data(data: dict[str, Any], book: CaseBook | None, source: str) -> tuple[list[str], list[Dimension]]:
    problems: list[str] = []
    for key in sorted(set(data) - TOP_KEYS):
        problems.append(f"{key}: unknown spec key (known: {', '.join(sorted(TOP_KEYS))})")
    case = data.get("case")
    if not isinstance(case, str):
        problems.append(f"case = {case!r}: required, the name of a case of the case book")
    elif book is not None and case not in book.cases:
        problems.append(f"case = {case!r}: not one of {', '.join(sorted(book.cases))}")
    ctrls = data.get("controllers")
    if not isinstance(ctrls, list) or not ctrls or not all(isinstance(c, str) for c in ctrls):
        problems.append(f"controllers = {ctrls!r}: a non-empty list of controller names")
    elif book is not None:
        for c in ctrls:
            if c not in book.controllers:
                problems.append(f"controllers: {c!r} is not one of {', '.join(sorted(book.controllers))}")
        if len(set(ctrls)) != len(ctrls):
            problems.append(f"controllers = {ctrls!r}: each controller once")
    for key, lo in (("samples", 0), ("seed", 0), ("chunk", 1)):
        v = data.get(key)
        if v is not None and (not isinstance(v, int) or isinstance(v, bool) or v < lo):
            problems.append(f"{key} = {v!r}: an integer >= {lo}")
    world = data.get("world")
    if world is not None:
        try:
            if isinstance(world, dict):
                load_world("ideal", overrides=world)
            elif isinstance(world, str):
                load_world(world)
            else:
                raise ConfigError(f"world = {world!r}: a world name or a mapping of world keys")
        except ConfigError as exc:
            problems += [f"world: {line}" for line in str(exc).splitlines()]
    div = data.get("divergence")
    if div is not None:
        m = div.get("max_error_m") if isinstance(div, dict) else None
        if not isinstance(div, dict) or set(div) - {"max_error_m"} or not (_number(m) and m > 0):
            problems.append(f"divergence = {div!r}: {{max_error_m: a distance > 0 in m}}")
    dims_raw = data.get("dimensions") or {}
    if not isinstance(dims_raw, dict):
        problems.append(f"dimensions = {dims_raw!r}: a mapping of key path -> distribution")
        dims_raw = {}
    dims = [d for k, v in dims_raw.items() if (d := parse_dimension(str(k), v, problems)) is not None]
    fixed = data.get("fixed") or {}
    if not isinstance(fixed, dict):
        problems.append(f"fixed = {fixed!r}: a mapping of key path -> value")
    else:
        for key in fixed:
            try:
                parse_key(str(key))
            except ValueError as exc:
                problems.append(f"fixed.{key}: {exc}")
            if key in dims_raw:
                problems.append(f"fixed.{key}: also a dimension (set it in one place)")
    if data.get("samples") == 0 and any(not d.is_grid for d in dims):
        problems.append("samples = 0: random dimensions need samples >= 1")
    if "samples" not in data and any(not d.is_grid for d in dims):
        problems.append("samples: required with random dimensions (how many draws)")
    return problems, dims


def build_spec(data: dict[str, Any], *, cases_data: dict[str, Any] | None = None, source: str = "spec",
               check_runs: bool = True) -> Spec:
    """Validate a spec mapping (all problems at once, one line each) and return the ``Spec``. ``check_runs``:
    also validate every run's values together (a worker rebuilding an already checked spec skips it)."""
    try:
        book = load_cases(overrides=cases_data) if cases_data else load_cases()
    except ConfigError as exc:
        raise SpecError(f"{source}: cases: {exc}") from None
    problems, dims = _problems_of_data(data, book, source)
    ctrls = [c for c in data.get("controllers") or [] if isinstance(c, str) and c in book.controllers]
    if (not isinstance(data.get("case"), str) or data["case"] not in book.cases or not ctrls
            or any(p.startswith("world:") for p in problems)):
        raise SpecError("\n".join(f"{source}: {p}" for p in problems))
    # Keys and ranges are checked even when the structure had problems (with the controllers that exist).
    spec = Spec(data=_jsonable({**data, "controllers": list(dict.fromkeys(ctrls))}), cases_data=cases_data,
                source=source, dimensions=tuple(dims))
    # Keys and ranges: every fixed value, every grid/choice value and every support bound, laid alone.
    for c in spec.controllers:
        for key in spec.fixed:
            namespace, path = parse_key(key)
            why = lookup(spec.base(namespace, c), path)
            if why:
                problems.append(f"fixed.{key}: {why}")
            else:
                problems += [f"fixed.{key}: {p}" for p in spec.check_layered(spec.layered(c, {}))]
        for d in dims:
            why = lookup(spec.base(d.namespace, c), d.path)
            if why:
                problems.append(f"dimensions.{d.key}: {why}")
                continue
            for v in d.support():
                for p in spec.check_layered(spec.layered(c, {d.key: v})):
                    label = "value" if d.kind in ("grid", "choice") else "support bound"
                    hint = ""
                    if d.kind == "normal" and (d.low is None or d.high is None):
                        hint = f" (an untruncated normal is checked over mean +- {NORMAL_SPAN_SD:g} sd: give low/high)"
                    problems.append(f"dimensions.{d.key}: {d.kind} {label} {v!r} refused: {p}{hint}")
    problems = list(dict.fromkeys(problems))
    if problems:
        raise SpecError("\n".join(f"{source}: {p}" for p in problems))
    # Every run's values together (e.g. a gust's start against its end), reported once per distinct problem.
    seen: dict[str, list[str]] = {}
    for i in range(spec.total if check_runs else 0):
        controller, _, _, values = spec.values(i)
        for p in spec.check_layered(spec.layered(controller, values)):
            seen.setdefault(re.sub(r"= [^:]*:", "= ...:", p, count=1), []).append(spec.run_id(i))
    if seen:
        lines = [f"{source}: runs {', '.join(ids[:3])}{' ...' if len(ids) > 3 else ''} ({len(ids)} of {spec.total}):"
                 f" {p}" for p, ids in seen.items()]
        raise SpecError("\n".join(lines))
    if spec.total == 0:
        raise SpecError(f"{source}: the campaign has no runs")
    return spec


def load_spec(path: str | Path, *, cases: str | Path | None = None) -> Spec:
    """Read and validate a campaign spec file; ``cases`` (or the spec's ``cases:``, relative to the spec file)
    is a case-book YAML laid over gcs_scripts/experiments/cases.yaml."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as exc:
        raise SpecError(f"{path}: cannot read campaign spec: {exc}") from exc
    if not isinstance(data, dict):
        raise SpecError(f"{path}: top level must be a mapping")
    cases_file = cases or data.get("cases")
    cases_data = None
    if cases_file is not None:
        cases_path = Path(cases_file)
        if not cases_path.is_absolute() and cases is None:
            cases_path = path.parent / cases_path
        cases_data = read_yaml(cases_path)
    data = {k: v for k, v in data.items() if k != "cases"}
    ctrls = data.get("controllers")
    if isinstance(ctrls, list) and any(isinstance(c, str) and is_controller_file(c) for c in ctrls):
        try:  # a controller file (e.g. sitl tune's tuned.yaml, relative to the spec) flies as its stem
            cases_data, names = with_controllers(cases_data, ctrls, base=path.parent)
        except ConfigError as exc:
            raise SpecError(f"{path}: controllers: {exc}") from None
        data["controllers"] = list(names)
    return build_spec(data, cases_data=cases_data, source=str(path))


def spec_record(spec: Spec) -> dict[str, Any]:
    """What identifies a campaign (stored as ``campaign.json``; sent to workers): JSON-able, self-contained."""
    return {"name": spec.name, "digest": spec.digest, "total": spec.total, "source": spec.source,
            "spec": spec.data, "cases": spec.cases_data}


def spec_from_record(record: dict[str, Any], *, check_runs: bool = True) -> Spec:
    """The ``Spec`` of a ``spec_record`` (e.g. a campaign directory's ``campaign.json``)."""
    return build_spec(record["spec"], cases_data=record.get("cases"), source=record.get("source", "campaign.json"),
                      check_runs=check_runs)
