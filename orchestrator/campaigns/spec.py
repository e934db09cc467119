"""Campaigns: the ``[sweep]`` section -- schema, distributions (uniform, normal, loguniform, integers,
choice), grid and cases, and the plan (:func:`expand`: one :class:`RunPlan` per run, run ids).

May import: errors, setup.scenario."""
from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import zlib
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import ScenarioError, did_you_mean


PROG = "pppauv-cosim sweep"
ROOT = Path(__file__).resolve().parents[2]
RECORD = "sweep_run.json"
REQUEST = "sweep_request.json"
LOG = "sweep.log"
FINISHED = ("ok", "failed", "timeout")
EXIT_ORPHAN = 97

SWEEP_KEYS = {
    "runs": "number of random samples (per grid point)",
    "seed": "seed of the random draws",
    "initial_states": "draw the followers' initial states from [formation].initial_ranges per run",
    "timeout": "per-run wall-clock limit [s], 0 = none",
    "directory": "parent folder of the campaign folder",
    "name": "campaign folder name",
    "metric": "metric of the plots and the worst case",
    "run_plots": "make each run's own plots too",
    "fork": "start each run process as a fork of the warm worker (false: a fresh interpreter)",
    "max_trajectories": "runs drawn in the x-y trajectory overlay",
    "random": "table KEY = { uniform | normal | loguniform | integers | choice = ... }",
    "grid": "table KEY = [values] (a value may be an inline table, set as a whole)",
    "cases": "array of tables KEY = value (one run each)",
}
DISTRIBUTIONS = ("uniform", "normal", "loguniform", "integers", "choice")
DEFAULT_TIMEOUT = 1800.0
MAX_RUNS = 1_000_000
POS, ANG = ("x", "y", "z"), ("theta", "psi")
HEADLINE = ("settling_time", "settled", "max_abs_e_pos_after_settling",
            "max_abs_e_ang_after_settling", "max_abs_e_pos_after", "max_abs_e_ang_after",
            "max_abs_e_pos", "max_abs_e_ang", "violations", "rearms")


# ----------------------------------------------------------------------------------------------
# schema


@dataclass
class Dist:
    kind: str
    args: list
    clip: list | None = None
    key: str = ""

    def draw(self, rng):
        a = self.args
        if self.kind == "uniform":
            v = float(rng.uniform(a[0], a[1]))
        elif self.kind == "normal":
            v = float(rng.normal(a[0], a[1]))
        elif self.kind == "loguniform":
            v = float(math.exp(rng.uniform(math.log(a[0]), math.log(a[1]))))
        elif self.kind == "integers":
            return int(rng.integers(a[0], a[1], endpoint=True))
        else:  # choice
            return copy.deepcopy(a[int(rng.integers(0, len(a)))])
        if self.clip is not None:
            v = min(max(v, self.clip[0]), self.clip[1])
        return v

    def describe(self) -> str:
        s = f"{self.kind}{self.args}"
        return s + (f" clip {self.clip}" if self.clip else "")


@dataclass
class SweepSpec:
    runs: int | None = None
    seed: int = 1
    initial_states: bool = False
    timeout: float = DEFAULT_TIMEOUT
    directory: str = "campaigns"
    name: str | None = None
    metric: str = "settling_time"
    run_plots: bool = False
    fork: bool = True
    max_trajectories: int = 500
    random: dict = field(default_factory=dict)     # key -> Dist
    grid: dict = field(default_factory=dict)       # key -> [values]
    cases: list = field(default_factory=list)      # [{key: value}]

    def swept_keys(self) -> list:
        keys = list(self.grid) + list(self.random)
        if self.initial_states:
            keys.append("simulation.seed")
        for c in self.cases:
            keys += [k for k in c if k not in keys]
        out = []
        for k in keys:
            if k not in out:
                out.append(k)
        return out


class _Ctx:
    """Error labels: ``file`` or ``--set text (file)`` when the key came from --set."""

    def __init__(self, file, override_keys=None):
        self.file = file
        self.override_keys = override_keys or {}

    def err(self, key, message, hint=None) -> ScenarioError:
        label = self.file
        for ok, text in self.override_keys.items():
            if key and (key == ok or key.startswith(ok + ".") or ok.startswith(key + ".")):
                from ..setup.scenario import set_label

                label = set_label(self.file, text)
                break
        return ScenarioError(message, file=label, key=key, hint=hint)


def _num(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _show(v) -> str:
    s = repr(v)
    return s if len(s) <= 60 else s[:57] + "..."


def _flatten(prefix: str, table: dict, is_leaf) -> list:
    """[(dotted key, leaf)] of a (possibly TOML-dotted) nested table."""
    out = []
    for k, v in table.items():
        key = f"{prefix}.{k}" if prefix else str(k)
        if isinstance(v, dict) and not is_leaf(v):
            out += _flatten(key, v, is_leaf)
        else:
            out.append((key, v))
    return out


def _check_target(ctx, where: str, key: str):
    """A swept key must be a dotted key into a scenario section (not into [sweep])."""
    from ..setup.scenario import TOP

    parts = key.split(".")
    if any(not p.strip() for p in parts) or len(parts) < 2:
        raise ctx.err(where, f"'{key}' is not a dotted scenario key",
                      'write e.g. "formation.controller.t_f" = ...')
    head = parts[0]
    if head == "sweep":
        raise ctx.err(where, "a sweep cannot change the [sweep] section itself",
                      "sweep keys of the base scenario, e.g. \"simulation.stop\"")
    sections = [t for t in TOP if t not in ("description",)]
    if head not in sections:
        raise ctx.err(where, f"'{head}' is not a scenario section",
                      did_you_mean(head, sections) or ("known sections: " + ", ".join(sections)))


def _pair(ctx, key, v, what, hint):
    if not (isinstance(v, list) and len(v) == 2 and all(_num(x) for x in v)):
        raise ctx.err(key, f"{what} needs [a, b] (two numbers), got {_show(v)}", hint)
    a, b = float(v[0]), float(v[1])
    if not (math.isfinite(a) and math.isfinite(b)):
        raise ctx.err(key, f"bounds must be finite, got {_show(v)}", hint)
    return [a, b]


def _parse_dist(ctx, where, v) -> Dist:
    if not isinstance(v, dict):
        raise ctx.err(where, f"expected a table {{ uniform = [lo, hi] }} (or normal, loguniform, "
                      f"integers, choice), got {_show(v)}",
                      "write e.g. \"formation.controller.t_f\" = { uniform = [5.0, 20.0] }; "
                      "fixed lists of values go in [sweep.grid]")
    kinds = [k for k in v if k in DISTRIBUTIONS]
    extra = [k for k in v if k not in DISTRIBUTIONS and k != "clip"]
    if extra:
        raise ctx.err(f"{where}.{extra[0]}", "unknown distribution",
                      did_you_mean(extra[0], DISTRIBUTIONS + ("clip",)) or
                      "use one of " + ", ".join(DISTRIBUTIONS))
    if len(kinds) != 1:
        raise ctx.err(where, "give exactly one distribution" + (f", got {', '.join(kinds)}" if kinds else ""),
                      "write e.g. { uniform = [lo, hi] }")
    kind = kinds[0]
    a = v[kind]
    k = f"{where}.{kind}"
    clip = None
    if kind == "uniform":
        lo, hi = _pair(ctx, k, a, "uniform", "write uniform = [lo, hi]")
        if lo > hi:
            raise ctx.err(k, f"lower bound {lo} > upper bound {hi}", "swap them")
        args = [lo, hi]
    elif kind == "loguniform":
        lo, hi = _pair(ctx, k, a, "loguniform", "write loguniform = [lo, hi] with 0 < lo <= hi")
        if not 0 < lo <= hi:
            raise ctx.err(k, f"needs 0 < lo <= hi, got [{lo}, {hi}]",
                          "give positive bounds, the lower first")
        args = [lo, hi]
    elif kind == "normal":
        mu, sd = _pair(ctx, k, a, "normal", "write normal = [mean, std]")
        if sd < 0:
            raise ctx.err(k, f"standard deviation must be >= 0, got {sd}", "write normal = [mean, std]")
        args = [mu, sd]
    elif kind == "integers":
        if not (isinstance(a, list) and len(a) == 2 and all(isinstance(x, int) and not isinstance(x, bool)
                                                          for x in a)):
            raise ctx.err(k, f"integers needs [lo, hi] (two integers, inclusive), got {_show(a)}",
                          "write integers = [0, 1000]")
        if a[0] > a[1]:
            raise ctx.err(k, f"lower bound {a[0]} > upper bound {a[1]}", "swap them")
        args = [int(a[0]), int(a[1])]
    else:
        if not isinstance(a, list) or not a:
            raise ctx.err(k, f"choice needs a non-empty array of values, got {_show(a)}",
                          'write choice = ["a", "b"]')
        args = list(a)
    if "clip" in v:
        if kind not in ("normal", "uniform", "loguniform"):
            raise ctx.err(f"{where}.clip", f"clip applies to continuous draws, not {kind}",
                          "remove clip")
        lo, hi = _pair(ctx, f"{where}.clip", v["clip"], "clip", "write clip = [lo, hi]")
        if lo > hi:
            raise ctx.err(f"{where}.clip", f"lower bound {lo} > upper bound {hi}", "swap them")
        clip = [lo, hi]
    return Dist(kind, args, clip, where)


def _check_value(ctx, where, v, tables=False):
    if isinstance(v, float) and not math.isfinite(v):
        raise ctx.err(where, f"must be finite, got {v}", "give a finite number")
    if isinstance(v, dict) and tables:      # a grid value may be an inline table, set as a whole
        for k, x in v.items():
            _check_value(ctx, f"{where}.{k}", x)
        return
    if isinstance(v, dict):
        raise ctx.err(where, f"expected a value, got a table {_show(v)}",
                      "give one dotted key per value")
    if isinstance(v, list):
        for i, x in enumerate(v):
            _check_value(ctx, f"{where}[{i}]", x)


def parse_sweep(table, ctx: _Ctx, stem: str) -> SweepSpec:
    """Validate the raw ``[sweep]`` table. Raises ScenarioError naming file, key and fix."""
    if not isinstance(table, dict):
        raise ctx.err("sweep", "expected a table", "write it as [sweep]")
    for k in table:
        if k not in SWEEP_KEYS:
            raise ctx.err(f"sweep.{k}", "unknown key",
                          did_you_mean(k, SWEEP_KEYS) or ("known keys: " + ", ".join(SWEEP_KEYS)))
    s = SweepSpec(name=stem)

    def typed(k, kind, default):
        if k not in table:
            return default
        v = table[k]
        key = f"sweep.{k}"
        if kind == "int":
            if isinstance(v, float) and v.is_integer():
                v = int(v)
            if not isinstance(v, int) or isinstance(v, bool):
                raise ctx.err(key, f"expected an integer, got {_show(v)}", f"write e.g. {k} = 100")
        elif kind == "number":
            if not _num(v) or not math.isfinite(float(v)):
                raise ctx.err(key, f"expected a finite number, got {_show(v)}", f"write e.g. {k} = 60.0")
            v = float(v)
        elif kind == "bool":
            if not isinstance(v, bool):
                raise ctx.err(key, f"expected true or false, got {_show(v)}", f"write {k} = true")
        elif kind == "str":
            if not isinstance(v, str) or not v.strip():
                raise ctx.err(key, f"expected a non-empty string, got {_show(v)}",
                              f'write e.g. {k} = "campaigns"')
        return v

    s.runs = typed("runs", "int", None)
    s.seed = typed("seed", "int", 1)
    s.initial_states = typed("initial_states", "bool", False)
    s.timeout = typed("timeout", "number", DEFAULT_TIMEOUT)
    s.directory = typed("directory", "str", "campaigns")
    s.name = typed("name", "str", stem)
    s.metric = typed("metric", "str", "settling_time")
    s.run_plots = typed("run_plots", "bool", False)
    s.fork = typed("fork", "bool", True)
    s.max_trajectories = typed("max_trajectories", "int", 500)
    if s.runs is not None and not 1 <= s.runs <= MAX_RUNS:
        raise ctx.err("sweep.runs", f"must be between 1 and {MAX_RUNS}, got {s.runs}")
    if s.seed < 0:
        raise ctx.err("sweep.seed", f"must be >= 0, got {s.seed}")
    if s.timeout < 0:
        raise ctx.err("sweep.timeout", f"must be >= 0 (0 = none), got {s.timeout}")
    if s.max_trajectories < 0:
        raise ctx.err("sweep.max_trajectories", f"must be >= 0, got {s.max_trajectories}")
    if any(ch in s.name for ch in "/\\") or s.name in (".", ".."):
        raise ctx.err("sweep.name", f"'{s.name}' is not a folder name", "use a plain name, or --out DIR")
    if not (s.metric in HEADLINE or s.metric.startswith(("metrics.", "settling_time."))):
        raise ctx.err("sweep.metric", f"'{s.metric}' is not a metric of the results table",
                      did_you_mean(s.metric, HEADLINE) or
                      "use one of " + ", ".join(HEADLINE) + " or a metrics.* column")

    rnd = table.get("random", {})
    if not isinstance(rnd, dict):
        raise ctx.err("sweep.random", f"expected a table of KEY = {{ uniform = [lo, hi] }}, got {_show(rnd)}",
                      "write it as [sweep.random]")
    # a leaf is a table with a non-table value ({ uniform = [..] }); TOML dotted keys nest tables
    is_dist = lambda d: not d or any(not isinstance(x, dict) for x in d.values())  # noqa: E731
    for key, v in _flatten("", rnd, is_dist):
        where = f"sweep.random.{key}"
        _check_target(ctx, where, key)
        s.random[key] = _parse_dist(ctx, where, v)

    grid = table.get("grid", {})
    if not isinstance(grid, dict):
        raise ctx.err("sweep.grid", f"expected a table of KEY = [values], got {_show(grid)}",
                      "write it as [sweep.grid]")
    for key, v in _flatten("", grid, lambda d: False):
        where = f"sweep.grid.{key}"
        _check_target(ctx, where, key)
        if not isinstance(v, list) or not v:
            raise ctx.err(where, f"expected a non-empty array of values, got {_show(v)}",
                          f"write e.g. \"{key}\" = [1.0, 2.0]")
        for i, x in enumerate(v):
            _check_value(ctx, f"{where}[{i}]", x, tables=True)
        if key in s.random:
            raise ctx.err(where, "the key is also in [sweep.random]", "sweep each key in one table only")
        s.grid[key] = list(v)

    cases = table.get("cases", [])
    if not isinstance(cases, list) or not all(isinstance(c, dict) for c in cases):
        raise ctx.err("sweep.cases", f"expected an array of tables, got {_show(cases)}",
                      "write each case as a [[sweep.cases]] table")
    for i, c in enumerate(cases):
        vals = {}
        for key, v in _flatten("", c, lambda d: False):
            where = f"sweep.cases[{i}].{key}"
            _check_target(ctx, where, key)
            _check_value(ctx, where, v)
            vals[key] = v
        if not vals:
            raise ctx.err(f"sweep.cases[{i}]", "the case sets no key", "add KEY = value lines or remove it")
        s.cases.append(vals)

    if s.initial_states and ("simulation.seed" in s.random or "simulation.seed" in s.grid):
        k = "sweep.random" if "simulation.seed" in s.random else "sweep.grid"
        raise ctx.err(f"{k}.simulation.seed", "initial_states = true already draws simulation.seed",
                      "remove one of the two")
    stochastic = bool(s.random) or s.initial_states
    if s.runs is not None and s.runs > 1 and not stochastic:
        raise ctx.err("sweep.runs", f"runs = {s.runs} needs [sweep.random] or initial_states = true "
                      "(a grid alone gives the same runs again)",
                      "add random draws, or remove runs")
    if stochastic and s.runs is None:
        raise ctx.err("sweep", "random draws need the number of runs",
                      "add runs = N to [sweep]")
    if not (stochastic or s.grid or s.cases):
        raise ctx.err("sweep", "the [sweep] section defines no runs",
                      "add [sweep.random] with runs = N, initial_states = true, [sweep.grid] or "
                      "[[sweep.cases]]")
    n = _grid_size(s) * (s.runs if stochastic else 1) + len(s.cases)
    if n > MAX_RUNS:
        raise ctx.err("sweep", f"the sweep has {n} runs (limit {MAX_RUNS})",
                      "use fewer grid values or runs")
    return s


def _grid_size(s: SweepSpec) -> int:
    n = 1
    for v in s.grid.values():
        n *= len(v)
    return n


# ----------------------------------------------------------------------------------------------
# the plan


@dataclass
class RunPlan:
    index: int
    run_id: str
    values: dict
    origin: str          # grid+random | case[i]

    def overrides(self) -> list:
        return [f"{k}={toml_literal(v)}" for k, v in self.values.items()]


def toml_literal(v) -> str:
    """A value as TOML for ``--set`` (floats in full precision)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        r = repr(v)
        return r if any(c in r for c in ".en") else r + ".0"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml_literal(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(str(k))} = {toml_literal(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"cannot write {v!r} as TOML")


def _canon(obj) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=True)


def run_id_of(values: dict) -> str:
    return hashlib.sha256(_canon(values).encode()).hexdigest()[:12]


def expand(spec: SweepSpec, warnings: list | None = None) -> list:
    """The list of :class:`RunPlan` (duplicates of earlier runs dropped with a warning)."""
    import numpy as np

    warnings = [] if warnings is None else warnings
    gkeys = list(spec.grid)
    points = [dict(zip(gkeys, combo)) for combo in itertools.product(*(spec.grid[k] for k in gkeys))]
    stochastic = bool(spec.random) or spec.initial_states
    samples = []
    if stochastic:
        for i in range(spec.runs):
            d = {}
            for key, dist in spec.random.items():
                rng = np.random.default_rng([spec.seed, i, zlib.crc32(key.encode())])
                d[key] = dist.draw(rng)
            if spec.initial_states:
                rng = np.random.default_rng([spec.seed, i, zlib.crc32(b"simulation.seed")])
                d["simulation.seed"] = int(rng.integers(0, 2**31 - 1))
            samples.append(d)
    else:
        samples = [{}]
    plan, seen = [], {}
    for p in points:
        for d in samples:
            plan.append((dict(p, **d), "grid+random" if stochastic else "grid"))
    for i, c in enumerate(spec.cases):
        plan.append((dict(c), f"case[{i}]"))
    out = []
    for values, origin in plan:
        rid = run_id_of(values)
        if rid in seen:
            warnings.append(f"sweep: run {len(out) + len(warnings)} ({origin}) has the same values as "
                            f"run {seen[rid]}; it is run once")
            continue
        seen[rid] = len(out)
        out.append(RunPlan(index=len(out), run_id=rid, values=values, origin=origin))
    return out


# ----------------------------------------------------------------------------------------------
