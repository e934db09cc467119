"""Monte Carlo campaigns and parameter studies on Dask: ``pppauv-cosim sweep SCENARIO.toml``.

A scenario file with a ``[sweep]`` section describes a campaign: the rest of the file is the base
scenario, the ``[sweep]`` section says what changes from run to run. Schema (every key optional)::

    [sweep]
    runs = 200              # random samples (per grid point); needs [sweep.random] or initial_states
    seed = 1                # seed of the random draws (the campaign's, not simulation.seed)
    initial_states = false  # true: every sample draws the followers' initial states anew from
                            # [formation].initial_ranges (a per-run simulation.seed is drawn)
    timeout = 1800.0        # per-run wall-clock limit [s] (0 = none); a run past it is killed
    directory = "campaigns" # parent of the campaign folder (relative to the cwd)
    name = "<file stem>"    # campaign folder name: <directory>/<name>
    metric = "settling_time"  # the metric of the plots and of the worst case (a results column)
    run_plots = false       # also make each run's own plots (slow)
    max_trajectories = 500  # runs drawn in the x-y overlay

    [sweep.random]          # KEY = { DIST = [a, b] }; KEY is any dotted scenario key
    "formation.controller.t_f" = { uniform = [5.0, 20.0] }
    "formation.current_speed"  = { normal = [0.5, 0.1], clip = [0.0, 1.0] }
    "formation.controller.gamma_o" = { loguniform = [1.0, 10.0] }
    "instances.f1.parameters.x0" = { uniform = [55.0, 65.0] }
    "simulation.seed" = { integers = [0, 1000] }          # inclusive bounds
    "formation.controller.law" = { choice = ["pp_iftsmc", "ftsmc"] }

    [sweep.grid]            # KEY = [v1, v2, ...]: the cartesian product of all listed values
    "formation.controller.sigma" = [0.05, 0.1, 0.2]

    [[sweep.cases]]         # one extra run per table, KEY = value
    "formation.controller.t_f" = 30.0

Runs: (product of the grid) x (``runs`` random samples) + the cases, in that order (the last grid
key varies fastest). Every random sample ``i`` draws each key from its own stream
``numpy.random.default_rng([seed, i, crc32(key)])``, so sample ``i`` is the same at every grid point
(common random numbers), and adding a key, reordering keys or raising ``runs`` leaves the other
draws unchanged. Keys may be quoted (``"a.b.c" = ...``) or written as TOML dotted keys.

A run's values become ``--set KEY=VALUE`` overrides of the base scenario. Its id is the first 12 hex
digits of the sha256 of its values (sorted JSON): stable across reruns, so rerunning the same
command resumes the campaign and skips every run that already finished (``ok``, ``failed`` or
``timeout``; ``--retry-failed`` reruns the last two).

Campaign folder ``<directory>/<name>/`` (or ``--out DIR``)::

    campaign.json              base scenario, its sha256, the [sweep] section, the plan
    plan.csv                   the runs table: index, run id, values (written before any run)
    runs/<run id>/             one run folder (timeseries.csv, metadata.json, status.json,
                               metrics.*) plus sweep_run.json (the sweep's record of the run:
                               values, status, error, metrics; written atomically the moment the
                               run ends -- its presence marks the run finished), sweep_request.json
                               (re-run it by hand: python -m orchestrator.sweep --run-one FILE),
                               sweep.log (the run process's stdout/stderr)
    results.csv, results.parquet   one row per run: index, run_id, status, error, the drawn
                               values, the drawn initial states (init.f1.x0 ...), the metrics
    summary.json, summary.txt  success rate, metric quantiles, worst case, failures
    plots/settling_time_hist.png, plots/metric_vs_parameters.png, plots/trajectories_xy.png

Execution: one Dask task per run on a ``LocalCluster`` sized to the machine (one single-threaded
worker process per core) or on ``--scheduler tcp://host:port`` (workers must see the campaign
folder: a shared file system, and this package installed). Inside the task the co-simulation runs
in its own subprocess (``python -m orchestrator.sweep --run-one``, own session, killed with its
process group after the per-run timeout, and killed when its worker dies), so a crashing or hanging
FMU never takes down a worker or the campaign.

Metrics per run (columns of results.*): the orchestrator's metrics rows
(``orchestrator.metrics.compute_and_write``, tolerances and windows from the base scenario's
``[metrics]`` section) flattened to ``metrics.<vehicle>.<channel>.<column>``, and the headline over
the followers: ``settling_time`` (worst follower and channel; inf if one never settles),
``settled``, ``settling_time.<follower>``, ``max_abs_e_{pos,ang}_after_settling``,
``max_abs_e_{pos,ang}_after`` (the metrics' "after" window), ``max_abs_e_{pos,ang}`` (whole run; pos
in m over x y z, ang in rad over theta psi), ``violations`` and ``rearms`` (summed).
"""
from __future__ import annotations

import argparse
import copy
import hashlib
import itertools
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
import zlib
from dataclasses import dataclass, field
from pathlib import Path

from .errors import EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK, EXIT_SETUP, ScenarioError, did_you_mean

PROG = "pppauv-cosim sweep"
ROOT = Path(__file__).resolve().parent.parent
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
    "max_trajectories": "runs drawn in the x-y trajectory overlay",
    "random": "table KEY = { uniform | normal | loguniform | integers | choice = ... }",
    "grid": "table KEY = [values]",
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
    """Error labels: ``file`` or ``file (--set text)`` when the key came from --set."""

    def __init__(self, file, override_keys=None):
        self.file = file
        self.override_keys = override_keys or {}

    def err(self, key, message, hint=None) -> ScenarioError:
        label = self.file
        for ok, text in self.override_keys.items():
            if key and (key == ok or key.startswith(ok + ".") or ok.startswith(key + ".")):
                label = f"{self.file} (--set {text})"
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
    from .scenario import TOP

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


def _check_value(ctx, where, v):
    if isinstance(v, float) and not math.isfinite(v):
        raise ctx.err(where, f"must be finite, got {v}", "give a finite number")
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
            _check_value(ctx, f"{where}[{i}]", x)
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
# the campaign (client side)


@dataclass
class Campaign:
    file: str                 # label of the scenario file
    path: Path
    base: dict                # base scenario data (no [sweep]), FMU paths absolute
    base_sha256: str
    spec: SweepSpec
    plan: list
    folder: Path
    overrides: list
    warnings: list = field(default_factory=list)
    raw_sweep: dict = field(default_factory=dict)
    fmu_sources: dict = field(default_factory=dict)   # (key, spec) -> (path, sha256)
    run_base: dict | None = None                      # base with the frozen FMU copies
    fmu_map: dict = field(default_factory=dict)       # (key, spec) -> frozen path


def _absolutize_fmus(data: dict, base_dir: Path):
    from .scenario import BUILTIN_PREFIX

    fm = data.get("fmus")
    if isinstance(fm, dict):
        for k, v in fm.items():
            if isinstance(v, str) and v.strip() and not v.strip().startswith(BUILTIN_PREFIX):
                p = Path(os.path.expanduser(v.strip()))
                if not p.is_absolute():
                    fm[k] = str((base_dir / p).resolve())


def _base_sha(base: dict) -> str:
    b = copy.deepcopy(base)
    b.pop("name", None)
    if isinstance(b.get("outputs"), dict):
        b["outputs"].pop("directory", None)
    return hashlib.sha256(_canon(b).encode()).hexdigest()


def _relabel(exc: ScenarioError, label: str, swept=False) -> ScenarioError:
    """Errors of load_scenario(dict) say '<dict>': name the scenario file instead; with
    ``swept`` the --set overrides are the run's sweep values: say so."""
    f = exc.file or ""
    if f.startswith("<dict>"):
        f = label + f[len("<dict>"):]
    if swept and " (--set " in f:
        head, _, rest = f.partition(" (--set ")
        k, _, v = rest.rstrip(")").partition("=")
        f = f"{head} (sweep: {k} = {v})"
    return ScenarioError(exc.message, file=f or label, key=exc.key, hint=exc.hint)


def _load_base(data: dict, overrides, label: str):
    from .scenario import load_scenario

    try:
        return load_scenario(data, overrides)
    except ScenarioError as e:
        raise _relabel(e, label) from None


def load_campaign(scenario, overrides=(), out=None, runs=None) -> Campaign:
    """Read the scenario file, apply ``--set`` overrides, validate [sweep], expand the plan and
    check the base scenario (setup checks, FMUs built). Raises ScenarioError."""
    from .scenario import apply_overrides, read_toml

    path = Path(scenario)
    label = str(scenario)
    data = read_toml(path, label)
    override_keys = apply_overrides(data, list(overrides or ()), label)
    ctx = _Ctx(label, override_keys)
    if "sweep" not in data:
        raise ctx.err("sweep", "the scenario has no [sweep] section",
                      "add [sweep] with [sweep.random] / [sweep.grid] / [[sweep.cases]] "
                      f"(see `{PROG} --help`), or run it with `pppauv-cosim run`")
    raw_sweep = data.pop("sweep")
    if runs is not None and isinstance(raw_sweep, dict):
        raw_sweep["runs"] = runs
    spec = parse_sweep(raw_sweep, ctx, path.stem)
    _absolutize_fmus(data, path.resolve().parent)
    data["name"] = path.stem
    warnings: list = []
    plan = expand(spec, warnings)
    if spec.initial_states and "formation" not in data:
        raise ctx.err("sweep.initial_states", "the base scenario has no [formation] section",
                      "initial states are drawn from [formation].initial_ranges; draw instance "
                      "parameters in [sweep.random] instead")
    # schema pre-flight: every swept key with one of its values (wrong keys/types stop here)
    checked = set()
    for r in plan:
        for k, v in r.values.items():
            sig = (k, _canon(v) if not isinstance(v, float) else "float")
            if sig in checked:
                continue
            checked.add(sig)
            ov = f"{k}={toml_literal(v)}"
            try:
                from .scenario import load_scenario

                load_scenario(data, [ov])
            except ScenarioError as e:
                raise ScenarioError(e.message, file=f"{label} (sweep: {k} = {toml_literal(v)})",
                                    key=e.key, hint=e.hint) from None
    # the base itself must pass the setup checks (this also builds the built-in FMUs once)
    from .master import setup

    sc = _load_base(data, [], label)
    try:
        system = setup(sc, log=lambda msg="": None)
    except ScenarioError as e:
        raise _relabel(e, label) from None
    warnings += list(system.warnings)
    sources = {(k, f.spec): (str(f.path), f.sha256) for k, f in system.fmus.items()}
    # FMUs swept by value ("fmus.plant" = ["builtin:AuvPlant", "other.fmu"]) are resolved here too
    for key in spec.swept_keys():
        if not key.startswith("fmus.") or key.count(".") != 1:
            continue
        fk = key.split(".", 1)[1]
        for v in {r.values[key] for r in plan if isinstance(r.values.get(key), str)}:
            if (fk, v) in sources:
                continue
            try:
                sys_v = setup(_load_base(data, [f"{key}={toml_literal(v)}"], label),
                              log=lambda msg="": None)
            except ScenarioError:
                continue          # that run fails at its own setup, with its own message
            f = sys_v.fmus.get(fk)
            if f is not None:
                sources[(fk, v)] = (str(f.path), f.sha256)
    folder = Path(out) if out is not None else Path(spec.directory) / spec.name
    return Campaign(file=label, path=path, base=data, base_sha256=_base_sha(data), spec=spec,
                    plan=plan, folder=folder, overrides=list(overrides or ()), warnings=warnings,
                    raw_sweep=raw_sweep, fmu_sources=sources)


def _freeze_fmus(c: Campaign, emit) -> None:
    """Copy every FMU of the campaign into <campaign>/fmus/<key>-<sha12>.fmu (once) and point the
    runs at the copies: run processes never build or resolve ``builtin:`` FMUs themselves (no
    race with a rebuild of build/), and every run of a campaign -- resumed ones too -- uses the
    same FMU binaries. A resumed campaign keeps its copies and says so when the FMU changed."""
    d = c.folder / "fmus"
    d.mkdir(exist_ok=True)
    old = {}
    try:
        man = json.loads((c.folder / "campaign.json").read_text(encoding="utf-8"))
        for e in man.get("fmus", []):
            old[(e["key"], e["spec"])] = e
    except (OSError, ValueError, KeyError, TypeError):
        pass
    fmap = {}
    for (key, spec), (path, sha) in c.fmu_sources.items():
        prev = old.get((key, spec))
        if prev and (d / prev["file"]).exists():
            fmap[(key, spec)] = str((d / prev["file"]).resolve())
            if prev.get("sha256") != sha:
                emit(f"warning: fmus.{key} ({spec}) changed since this campaign started; the "
                     f"campaign keeps its copy {d / prev['file']} so that all its runs use the "
                     "same FMU (give --out NEW_FOLDER to run with the new one)")
            continue
        name = f"{key}-{sha[:12]}.fmu"
        dst = d / name
        if not dst.exists():
            tmp = d / f".{name}.tmp"
            shutil.copyfile(path, tmp)
            os.replace(tmp, dst)
        fmap[(key, spec)] = str(dst.resolve())
    c.fmu_map = fmap
    base = copy.deepcopy(c.base)
    fm = base.setdefault("fmus", {})
    for (key, spec), frozen in fmap.items():
        if fm.get(key, spec) == spec or (key not in fm):
            fm[key] = frozen
    c.run_base = base


def _first_diff(a, b, prefix="") -> str:
    if isinstance(a, dict) and isinstance(b, dict):
        for k in list(a) + [k for k in b if k not in a]:
            if k in ("name",) and not prefix:
                continue
            if prefix == "outputs" and k == "directory":
                continue
            if k not in a or k not in b:
                return f"{prefix}.{k}" if prefix else k
            d = _first_diff(a[k], b[k], f"{prefix}.{k}" if prefix else k)
            if d:
                return d
        return ""
    return "" if _canon(a) == _canon(b) else (prefix or "(top)")


def _prepare_folder(c: Campaign):
    """Create the campaign folder or check that it belongs to this base scenario."""
    f = c.folder
    manifest = f / "campaign.json"
    if f.exists():
        if not f.is_dir():
            raise ScenarioError(f"'{f}' exists and is not a folder", file="--out",
                                hint="pick another campaign folder")
        if manifest.exists():
            try:
                old = json.loads(manifest.read_text(encoding="utf-8"))
            except (OSError, ValueError) as exc:
                raise ScenarioError(f"cannot read '{manifest}': {exc}", file=str(f),
                                    hint="remove the damaged campaign.json or pick another --out") from None
            if old.get("base_sha256") != c.base_sha256:
                where = _first_diff(old.get("base", {}), c.base) or "?"
                raise ScenarioError(
                    "this campaign folder was made from a different base scenario "
                    f"(it differs at '{where}'); resuming would mix two campaigns", file=str(f),
                    hint="rerun with the same scenario and --set values, or give --out NEW_FOLDER")
        elif any(p for p in f.iterdir() if p.name != ".lock"):
            raise ScenarioError(f"'{f}' is not empty and is not a campaign folder (no campaign.json)",
                                file=str(f), hint="pick another folder with --out")
    (f / "runs").mkdir(parents=True, exist_ok=True)


def _lock(folder: Path):
    """An exclusive lock on the campaign folder (one sweep process at a time)."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        return None
    fh = open(folder / ".lock", "a+")
    try:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        fh.seek(0)
        who = fh.read().strip()
        fh.close()
        raise ScenarioError(f"another sweep is running on this campaign folder ({who or 'pid ?'})",
                            file=str(folder), hint="wait for it to end, or give --out OTHER_FOLDER") from None
    fh.seek(0)
    fh.truncate()
    fh.write(f"pid {os.getpid()}\n")
    fh.flush()
    return fh


def _write_manifest(c: Campaign):
    from .recording import write_json_atomic

    write_json_atomic(c.folder / "campaign.json", {
        "tool": "pppauv-cosim sweep",
        "updated": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "scenario_file": str(c.path.resolve()),
        "overrides": c.overrides,
        "base_sha256": c.base_sha256,
        "base": c.base,
        "sweep": c.raw_sweep,
        "fmus": [{"key": k, "spec": sp, "sha256": c.fmu_sources.get((k, sp), (None, None))[1],
                  "source": c.fmu_sources.get((k, sp), (None, None))[0],
                  "file": Path(f).name} for (k, sp), f in c.fmu_map.items()],
        "n_runs": len(c.plan),
        "plan": [{"index": r.index, "run_id": r.run_id, "origin": r.origin, "values": r.values}
                 for r in c.plan],
    })
    keys = c.spec.swept_keys()
    _write_csv(c.folder / "plan.csv", ["index", "run_id", "origin"] + keys,
               [dict({"index": r.index, "run_id": r.run_id, "origin": r.origin}, **r.values)
                for r in c.plan])


def read_record(run_dir: Path) -> dict | None:
    p = Path(run_dir) / RECORD
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def _task(c: Campaign, r: RunPlan) -> dict:
    ov = []
    for k, v in r.values.items():
        if k.startswith("fmus.") and (k[5:], v) in c.fmu_map:
            v = c.fmu_map[(k[5:], v)]          # the frozen copy of a swept FMU
        ov.append(f"{k}={toml_literal(v)}")
    return {"campaign": str(c.folder.resolve()), "run_id": r.run_id, "index": r.index,
            "values": r.values, "overrides": ov,
            "data": c.run_base if c.run_base is not None else c.base, "label": c.file,
            "timeout": c.spec.timeout, "run_plots": c.spec.run_plots,
            "root": str(ROOT)}


def default_workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # pragma: no cover
        return max(1, os.cpu_count() or 1)


def _make_client(workers=None, scheduler=None):
    """(client, cluster or None)."""
    import logging

    from distributed import Client, LocalCluster

    if scheduler:
        try:
            client = Client(scheduler, timeout="15s")
        except (OSError, TimeoutError) as exc:
            raise ScenarioError(f"cannot reach the Dask scheduler '{scheduler}': {exc}",
                                file="--scheduler",
                                hint="check the address (tcp://host:port) and that "
                                     "`dask scheduler` is running") from None
        return client, None
    n = workers or default_workers()
    # worker processes import orchestrator.sweep: make the source tree importable for them
    pp = os.environ.get("PYTHONPATH", "")
    if str(ROOT) not in pp.split(os.pathsep):
        os.environ["PYTHONPATH"] = str(ROOT) + (os.pathsep + pp if pp else "")
    import warnings

    with warnings.catch_warnings():
        # the scheduler's HTTP endpoint moves to a free port when 8787 is taken: harmless
        warnings.filterwarnings("ignore", message=r"Port \d+ is already in use")
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               dashboard_address=None, silence_logs=logging.ERROR)
    return Client(cluster), cluster


@dataclass
class CampaignResult:
    folder: Path
    rows: list
    summary: dict
    text: str
    ran: int = 0
    skipped: int = 0
    interrupted: bool = False
    wall_time: float = 0.0
    exec_time: float = 0.0
    workers: int = 0


def run_campaign(scenario, overrides=(), out=None, workers=None, scheduler=None, timeout=None,
                 quiet=True, retry_failed=False, plots=True, runs=None, log=None) -> CampaignResult:
    """Run (or resume) a campaign; returns a :class:`CampaignResult`. Raises ScenarioError for
    bad input. Ctrl-C ends it cleanly (``interrupted``), keeping every finished run."""
    emit = log or ((lambda m: None) if quiet else (lambda m: print(m, file=sys.stderr)))
    wall0 = time.perf_counter()
    c = load_campaign(scenario, overrides, out, runs=runs)
    if timeout is not None:
        if timeout < 0:
            raise ScenarioError(f"must be >= 0 (0 = none), got {timeout}", file="--timeout")
        c.spec.timeout = float(timeout)
    for w in c.warnings:
        emit(w if w.startswith("warning:") else f"warning: {w}")
    _prepare_folder(c)
    lock = _lock(c.folder)
    try:
        _freeze_fmus(c, emit)
        _write_manifest(c)
        todo, skipped = [], 0
        for r in c.plan:
            rec = read_record(c.folder / "runs" / r.run_id)
            if rec is not None and rec.get("status") in FINISHED and not (
                    retry_failed and rec.get("status") != "ok"):
                skipped += 1
                continue
            todo.append(r)
        if skipped:
            emit(f"resuming {c.folder}: {skipped} of {len(c.plan)} runs already finished, "
                 f"{len(todo)} to run")
        interrupted, n_workers, exec_time = False, 0, 0.0
        if todo:
            interrupted, n_workers, exec_time = _execute(c, todo, workers, scheduler, quiet, emit,
                                                         force=retry_failed)
        rows = aggregate(c)
        summary, text = summarize(c, rows)
        summary.update({"ran": len(todo), "skipped": skipped, "interrupted": interrupted,
                        "workers": n_workers, "exec_time": exec_time})
        if exec_time > 0 and not interrupted:
            summary["throughput_runs_per_hour"] = len(todo) / exec_time * 3600.0
            text += (f"\nthroughput: {len(todo)} runs in {exec_time:.1f} s on {n_workers} worker(s) "
                     f"= {summary['throughput_runs_per_hour']:.0f} runs/hour\n")
        write_results(c, rows, summary, text)
        if plots:
            try:
                make_plots(c, rows)
            except Exception as exc:  # plots never fail the campaign
                emit(f"warning: plots failed: {type(exc).__name__}: {exc}")
        return CampaignResult(folder=c.folder, rows=rows, summary=summary, text=text,
                              ran=len(todo), skipped=skipped, interrupted=interrupted,
                              wall_time=time.perf_counter() - wall0, exec_time=exec_time,
                              workers=n_workers)
    finally:
        if lock is not None:
            lock.close()


def _execute(c: Campaign, todo: list, workers, scheduler, quiet, emit, force=False):
    """Submit the runs to Dask; returns (interrupted, n_workers, execution wall time)."""
    from distributed import as_completed
    from tqdm import tqdm

    from .recording import write_json_atomic

    client, cluster = _make_client(workers, scheduler)
    n_workers = len(client.scheduler_info().get("workers", {})) if scheduler else (workers or default_workers())
    interrupted = False
    old_term = None
    if hasattr(signal, "SIGTERM"):
        def _term(signum, frame):
            raise KeyboardInterrupt
        try:
            old_term = signal.signal(signal.SIGTERM, _term)
        except ValueError:  # not the main thread
            old_term = None
    bar = tqdm(total=len(todo), unit="run", disable=quiet, file=sys.stderr, dynamic_ncols=True,
               desc=c.spec.name)
    counts = {"ok": 0, "failed": 0, "timeout": 0}
    t0 = time.perf_counter()
    futures = {}
    try:
        import uuid

        tag = uuid.uuid4().hex[:8]
        for r in todo:
            t = _task(c, r)
            t["force"] = force
            fut = client.submit(execute_run, t, key=f"pppauv-run-{r.run_id}-{tag}", pure=False)
            futures[fut] = r
        for fut in as_completed(list(futures)):
            r = futures[fut]
            run_dir = c.folder / "runs" / r.run_id
            try:
                rec = fut.result()
            except Exception as exc:  # the task itself failed (worker lost, ...)
                rec = _base_record(r.run_id, r.index, r.values)
                hint = (f"; the workers must see the campaign folder {c.folder.resolve()} "
                        "(a shared file system) and have this package installed"
                        if isinstance(exc, (OSError, ImportError)) else "")
                rec.update(status="failed", error_kind="worker",
                           error=f"the Dask task failed: {type(exc).__name__}: {exc}{hint}")
            if read_record(run_dir) is None:   # remote worker without the shared folder
                run_dir.mkdir(parents=True, exist_ok=True)
                write_json_atomic(run_dir / RECORD, rec)
            st = rec.get("status", "failed")
            counts[st] = counts.get(st, 0) + 1
            bar.set_postfix(counts, refresh=False)
            bar.update(1)
            if st != "ok" and not quiet:
                tqdm.write(f"run {r.index} ({r.run_id}) {st}: {rec.get('error', '')[:200]}",
                           file=sys.stderr)
            del futures[fut]
    except KeyboardInterrupt:
        interrupted = True
        bar.close()
        emit(f"interrupted: {len(futures)} runs not finished; rerun the same command to resume")
        try:
            client.cancel(list(futures), force=True)
        except Exception:
            pass
    finally:
        bar.close()
        exec_time = time.perf_counter() - t0
        if old_term is not None:
            signal.signal(signal.SIGTERM, old_term)
        try:
            client.close(timeout=10)
        except Exception:
            pass
        if cluster is not None:
            try:
                cluster.close(timeout=20)
            except Exception:
                pass
    return interrupted, n_workers, exec_time


# ----------------------------------------------------------------------------------------------
# one run (worker side: the Dask task, and the run process it starts)


def _base_record(run_id, index, values) -> dict:
    return {"run_id": run_id, "index": index, "values": values, "status": "failed",
            "error_kind": None, "error": "", "wall_time": None, "sim_time": None,
            "returncode": None, "metrics": {}, "init": {}, "host": None, "finished": None}


def _kill_group(proc):
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError, AttributeError):
        try:
            proc.kill()
        except ProcessLookupError:
            pass


def _last_time(run_dir: Path):
    """Simulated time of the last row on disk (partial or final time series)."""
    for name in ("timeseries.partial.csv", "timeseries.csv"):
        p = run_dir / name
        if not p.exists():
            continue
        try:
            with open(p, "rb") as fh:
                fh.seek(0, 2)
                size = fh.tell()
                fh.seek(max(0, size - 65536))
                lines = fh.read().decode("utf-8", "replace").splitlines()
            for line in reversed(lines[1:] if size <= 65536 else lines):
                head = line.split(",", 1)[0]
                try:
                    return float(head)
                except ValueError:
                    continue
        except OSError:
            pass
    return None


def _signame(rc: int) -> str:
    try:
        return signal.Signals(-rc).name
    except (ValueError, AttributeError):
        return f"signal {-rc}"


def execute_run(task: dict) -> dict:
    """The Dask task of one run: start the run process, wait for it with the per-run timeout,
    kill it (with its process group) if it hangs, write ``sweep_run.json``. Never raises for a
    failing run."""
    import socket

    from .recording import write_json_atomic

    camp = Path(task["campaign"])
    rid = task["run_id"]
    run_dir = camp / "runs" / rid
    if not task.get("force"):
        old = read_record(run_dir)
        if old is not None and old.get("status") in FINISHED:   # e.g. a retried task
            return old
    if run_dir.exists():            # an unfinished earlier attempt: start afresh
        shutil.rmtree(run_dir, ignore_errors=True)
    work = camp / "runs" / f".{rid}.work"
    shutil.rmtree(work, ignore_errors=True)
    (work / "tmp").mkdir(parents=True)
    req = dict(task, run_dir=str(run_dir), result=str(work / "result.json"), ppid=os.getpid())
    write_json_atomic(work / REQUEST, req)
    env = dict(os.environ)
    pp = env.get("PYTHONPATH", "")
    root = task.get("root") or str(ROOT)
    if root not in pp.split(os.pathsep):
        env["PYTHONPATH"] = root + (os.pathsep + pp if pp else "")
    env.update(TMPDIR=str(work / "tmp"), MPLBACKEND="Agg", OMP_NUM_THREADS="1",
               OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1", PYTHONUNBUFFERED="1")
    rec = _base_record(rid, task["index"], task["values"])
    rec["host"] = socket.gethostname()
    timeout = float(task.get("timeout") or 0.0)
    t0 = time.perf_counter()
    timed_out = False
    with open(work / LOG, "wb") as logfh:
        proc = subprocess.Popen([sys.executable, "-m", "orchestrator.sweep", "--run-one",
                                 str(work / REQUEST)], stdin=subprocess.DEVNULL, stdout=logfh,
                                stderr=subprocess.STDOUT, env=env, cwd=str(camp),
                                start_new_session=True)
        rec["pid"] = proc.pid
        try:
            rc = proc.wait(timeout=timeout if timeout > 0 else None)
        except subprocess.TimeoutExpired:
            timed_out = True
            _kill_group(proc)
            rc = proc.wait()
        except BaseException:
            _kill_group(proc)
            proc.wait()
            raise
    wall = time.perf_counter() - t0
    rec["wall_time"] = wall
    rec["returncode"] = rc
    child = None
    try:
        child = json.loads((work / "result.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        pass
    if timed_out:
        t = _last_time(run_dir)
        where = f"; the last sample on disk is t = {t!r} s" if t is not None else ""
        rec.update(status="timeout", error_kind="timeout", sim_time=t,
                   error=f"timeout: the run took longer than sweep.timeout = {timeout:g} s of wall "
                         f"time and was killed{where}")
        _mark_killed(run_dir, rec["error"], t)
    elif child is not None:
        rec.update({k: child.get(k, rec.get(k)) for k in
                    ("status", "error_kind", "error", "sim_time", "metrics", "init",
                     "metrics_error")})
    else:
        t = _last_time(run_dir)
        how = f"was killed by {_signame(rc)}" if rc < 0 else f"exited with status {rc}"
        tail = _log_tail(work / LOG)
        rec.update(status="failed", error_kind="crash", sim_time=t,
                   error=f"the run process {how} without a result" +
                         (f" (last sample on disk t = {t!r} s)" if t is not None else "") +
                         (f"; log: {tail}" if tail else ""))
        _mark_killed(run_dir, rec["error"], t)
    rec["finished"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
    run_dir.mkdir(parents=True, exist_ok=True)
    for name in (LOG, REQUEST):
        try:
            os.replace(work / name, run_dir / name)
        except OSError:
            pass
    write_json_atomic(run_dir / RECORD, rec)
    shutil.rmtree(work, ignore_errors=True)
    return rec


def _log_tail(path: Path, n=300) -> str:
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError:
        return ""
    lines = [l.strip() for l in text.splitlines() if l.strip()]
    return " | ".join(lines[-3:])[-n:]


def _mark_killed(run_dir: Path, message: str, t):
    """A killed run's status.json still says 'running': say what happened."""
    from .recording import write_json_atomic

    p = run_dir / "status.json"
    try:
        st = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return
    if st.get("status") == "running":
        st.update(status="failed", message=message, time=t, killed_by="pppauv-cosim sweep")
        try:
            write_json_atomic(p, st)
        except OSError:
            pass


def _arm_parent_death(ppid: int | None):
    """The run process dies with its Dask worker: PR_SET_PDEATHSIG on Linux, a watchdog thread
    elsewhere (and as a backstop)."""
    import threading

    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, int(signal.SIGKILL), 0, 0, 0)   # PR_SET_PDEATHSIG
        except Exception:
            pass
    if ppid and os.getppid() != ppid:
        os._exit(EXIT_ORPHAN)

    def watch():
        while True:
            time.sleep(2.0)
            if ppid and os.getppid() != ppid:
                os._exit(EXIT_ORPHAN)

    threading.Thread(target=watch, daemon=True, name="parent-watch").start()


def run_one(request_path) -> int:
    """The run process: load the base + overrides, run with the results in ``run_dir``, compute
    the metrics, write the result file. Exit 0 ok, 1 failed, 2 setup error."""
    from .recording import write_json_atomic

    req = json.loads(Path(request_path).read_text(encoding="utf-8"))
    _arm_parent_death(req.get("ppid"))
    out = {"status": "failed", "error_kind": None, "error": "", "sim_time": None,
           "metrics": {}, "init": {}}
    result_path = Path(req["result"])
    label = req.get("label", "<scenario>")
    run_dir = Path(req["run_dir"])
    code = EXIT_FAILED
    try:
        from .master import run_system, setup
        from .scenario import load_scenario

        try:
            sc = load_scenario(req["data"], req["overrides"])
        except ScenarioError as e:
            raise _relabel(e, label, swept=True) from None
        if sc.formation and sc.formation.get("drawn_initial_states"):
            out["init"] = {f"{v}.{k}": x for v, d in sc.formation["drawn_initial_states"].items()
                           for k, x in d.items()}
        try:
            system = setup(sc, log=lambda msg="": None)
        except ScenarioError as e:
            raise _relabel(e, label, swept=True) from None
        res = run_system(system, out_dir=run_dir, overwrite=True, quiet=True,
                         log=lambda m="": print(m, file=sys.stderr), postprocess=False,
                         argv=["pppauv-cosim", "sweep", "--run-one", str(request_path)])
        out["sim_time"] = res.steps_done * system.simulation.step + system.simulation.start
        if res.ok:
            out["status"], code = "ok", EXIT_OK
            out["metrics"], merr = _run_metrics(res, system, req, run_dir)
            if merr:
                out["metrics_error"] = merr
        else:
            out.update(status="failed", error_kind="run", error=res.message)
            code = EXIT_FAILED
    except ScenarioError as e:
        out.update(status="failed", error_kind="setup", error=str(e))
        code = EXIT_SETUP
    except Exception as e:  # a bug or an FMU loader crash in Python: reported, not raised
        import traceback

        out.update(status="failed", error_kind="internal",
                   error=f"internal error: {type(e).__name__}: {e}")
        traceback.print_exc()
        code = EXIT_FAILED
    write_json_atomic(result_path, out)
    return code


def _run_metrics(res, system, req, run_dir):
    """(flat metrics dict, error text): the headline columns and the orchestrator's metrics rows
    flattened. Uses ``orchestrator.metrics.compute_and_write`` (metrics.csv/json in the run folder);
    without it, the headline from the controllers' e_* outputs (:func:`series_metrics`)."""
    import importlib
    import importlib.util

    errors = []
    hooks = [("orchestrator.metrics", "compute_and_write")]
    if req.get("run_plots"):
        hooks.append(("orchestrator.plots", "make_plots"))
    for mod, fn in hooks:
        try:
            if importlib.util.find_spec(mod) is None:
                continue
            f = getattr(importlib.import_module(mod), fn, None)
            if f is not None:
                f(run_dir, res.series, system)
        except Exception as exc:
            errors.append(f"{mod}.{fn}: {type(exc).__name__}: {exc}")
    followers = [v.name for v in _followers(system)]
    m = {}
    mj = run_dir / "metrics.json"
    rows = None
    if mj.exists():
        try:
            rows = json.loads(mj.read_text(encoding="utf-8")).get("rows")
        except Exception as exc:
            errors.append(f"metrics.json: {type(exc).__name__}: {exc}")
    if rows:
        m.update(headline_from_rows(rows, followers))
        m.update(flatten_rows(rows))
    else:
        try:
            m.update(series_metrics(res.series, system, getattr(system.scenario, "metrics", None)))
        except Exception as exc:
            errors.append(f"sweep metrics: {type(exc).__name__}: {exc}")
    return m, "; ".join(errors)


def _followers(system) -> list:
    vs = [v for v in system.vehicles if v.controller]
    fs = [v for v in vs if v.name != "leader"]
    return fs or vs


def _f(v):
    """A metrics value as float (JSON 'inf'/'nan' strings included), None if not a number."""
    if isinstance(v, bool) or v is None:
        return None
    if isinstance(v, (int, float)):
        return float(v)
    if isinstance(v, str):
        try:
            return float(v)
        except ValueError:
            return None
    return None


def _worst(vals):
    """max of the values, inf/nan aware: inf (never settled) wins; None if there are none."""
    vals = [v for v in vals if v is not None]
    if not vals:
        return None
    if any(math.isnan(v) for v in vals):
        return math.nan
    return max(vals)


def headline_from_rows(rows: list, followers: list) -> dict:
    """The headline columns from metrics.py rows (one per vehicle and channel): worst follower
    ``settling_time`` (inf if a follower never settles), ``settled``, ``settling_time.<f>``,
    ``max_abs_e_{pos,ang}[_after_settling|_after]``, ``violations``, ``rearms`` (summed)."""
    fset = set(followers)
    fr = [r for r in rows if r.get("vehicle") in fset]
    out = {}
    if not fr:
        return out
    per = {}
    for r in fr:
        per.setdefault(r["vehicle"], []).append(_f(r.get("settling_time")))
    for v in followers:
        if v in per:
            out[f"settling_time.{v}"] = _worst(per[v])
    st = _worst(out.get(f"settling_time.{v}") for v in followers if v in per)
    out["settling_time"] = st
    out["settled"] = st is not None and math.isfinite(st)
    for suffix, col in (("", "max_abs_e"), ("_after_settling", "max_abs_e_after_settling"),
                        ("_after", "max_abs_e_after")):
        for grp, chans in (("pos", POS), ("ang", ANG)):
            out[f"max_abs_e_{grp}{suffix}"] = _worst(_f(r.get(col)) for r in fr
                                                     if r.get("channel") in chans)
    for col in ("violations", "rearms"):
        seen, tot = {}, 0
        for r in fr:
            x = _f(r.get(col))
            if x is not None:
                seen[r["vehicle"]] = x       # the same count on every channel row of a vehicle
        if seen:
            out[col] = int(sum(seen.values()))
    return {k: v for k, v in out.items() if v is not None}


def flatten_rows(rows: list) -> dict:
    """metrics.py rows -> ``metrics.<vehicle>.<channel>.<column>`` (numeric columns only)."""
    out = {}
    for r in rows:
        v, ch = r.get("vehicle"), r.get("channel")
        if v is None or ch is None:
            continue
        for k, x in r.items():
            if k in ("vehicle", "channel", "tol", "after_t", "residual_after_t", "violations",
                     "rearms"):
                continue
            fx = _f(x)
            if fx is not None:
                out[f"metrics.{v}.{ch}.{k}"] = fx
    return out


def series_metrics(series: dict, system, settings=None) -> dict:
    """Fallback headline (no orchestrator.metrics): from the controllers' ``e_*`` outputs with
    the metrics tolerances (scenario [metrics], else orchestrator.defaults, else 0.01)."""
    import numpy as np

    try:
        from .defaults import get_param

        tol_p = float(get_param("metrics", "tol_position", settings=settings))
        tol_a = float(get_param("metrics", "tol_angle", settings=settings))
    except Exception:
        tol_p = tol_a = 0.01
    t = np.asarray(series.get("time", []), dtype=float)
    rows = []
    if t.size == 0:
        return {}
    for v in _followers(system):
        for ch in POS + ANG:
            e = series.get(f"{v.controller}.e_{ch}")
            if e is None:
                continue
            a = np.abs(np.asarray(e, dtype=float))
            bad = np.flatnonzero(~(a < (tol_p if ch in POS else tol_a)))
            if bad.size == 0:
                ts = float(t[0])
            elif bad[-1] == t.size - 1:
                ts = math.inf
            else:
                ts = float(t[bad[-1] + 1])
            after = a[t >= ts] if math.isfinite(ts) else a[:0]
            row = {"vehicle": v.name, "channel": ch, "settling_time": ts,
                   "max_abs_e": float(a.max()),
                   "max_abs_e_after_settling": float(after.max()) if after.size else None}
            for col in ("violations", "rearms"):
                x = series.get(f"{v.controller}.{col}")
                if x is not None and len(x):
                    row[col] = float(x[-1])
            rows.append(row)
    return headline_from_rows(rows, [v.name for v in _followers(system)])


def _num_leaf(v):
    if isinstance(v, bool):
        return v
    if isinstance(v, (int, float)):
        return v
    if isinstance(v, str) and v.strip().lower() in ("nan", "inf", "-inf", "+inf", "infinity",
                                                    "-infinity"):
        return float(v)
    return None


# ----------------------------------------------------------------------------------------------
# aggregation


def aggregate(c: Campaign) -> list:
    """One row per planned run (``pending`` for runs without a record)."""
    rows = []
    for r in c.plan:
        rec = read_record(c.folder / "runs" / r.run_id)
        row = {"index": r.index, "run_id": r.run_id, "origin": r.origin}
        if rec is None:
            row.update(status="pending", error_kind=None, error=None, wall_time=None, sim_time=None)
            rec = {}
        else:
            row.update(status=rec.get("status"), error_kind=rec.get("error_kind"),
                       error=rec.get("error") or None, wall_time=rec.get("wall_time"),
                       sim_time=rec.get("sim_time"))
        for k, v in r.values.items():
            row[k] = v
        for k, v in (rec.get("init") or {}).items():
            row[f"init.{k}"] = v
        for k, v in (rec.get("metrics") or {}).items():
            row[k] = _num_leaf(v) if isinstance(v, str) else v
        rows.append(row)
    return rows


def _columns(rows: list, keys: list) -> list:
    fixed = ["index", "run_id", "origin", "status", "error_kind", "error", "wall_time", "sim_time"]
    seen = set(fixed)
    cols = list(fixed)
    for k in keys:
        if k not in seen:
            cols.append(k)
            seen.add(k)
    rest = []
    for row in rows:
        for k in row:
            if k not in seen:
                seen.add(k)
                rest.append(k)
    first = {k: i for i, k in enumerate(rest)}

    def order(k):
        if k.startswith("init."):
            return (0, first[k], "")          # as drawn: f1.x0 f1.y0 ...
        if k in HEADLINE:
            return (1, HEADLINE.index(k), "")
        if k.startswith("settling_time."):
            return (2, first[k], "")
        return (3, 0, k)
    return cols + sorted(rest, key=order)


def _cell(v):
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, (list, dict)):
        return json.dumps(v)
    return str(v)


def _write_csv(path: Path, cols: list, rows: list):
    import csv

    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w", encoding="utf-8", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(cols)
        for row in rows:
            w.writerow([_cell(row.get(k)) for k in cols])
    os.replace(tmp, path)


def _parquet(path: Path, cols: list, rows: list) -> str | None:
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return "results.parquet needs pyarrow (pip install pyarrow); only results.csv was written"
    arrays = {}
    for k in cols:
        vals = [row.get(k) for row in rows]
        present = [v for v in vals if v is not None]
        if present and all(isinstance(v, bool) for v in present):
            arrays[k] = pa.array(vals, type=pa.bool_())
        elif present and all(isinstance(v, int) and not isinstance(v, bool) for v in present):
            arrays[k] = pa.array(vals, type=pa.int64())
        elif present and all(_num(v) for v in present):
            arrays[k] = pa.array([None if v is None else float(v) for v in vals], type=pa.float64())
        else:
            arrays[k] = pa.array([None if v is None else (v if isinstance(v, str) else _cell(v))
                                  for v in vals], type=pa.string())
    table = pa.table(arrays)
    tmp = path.with_name(f".{path.name}.tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, path)
    return None


def write_results(c: Campaign, rows: list, summary: dict, text: str):
    from .recording import write_json_atomic

    cols = _columns(rows, c.spec.swept_keys())
    _write_csv(c.folder / "results.csv", cols, rows)
    warn = _parquet(c.folder / "results.parquet", cols, rows)
    if warn:
        summary.setdefault("warnings", []).append(warn)
    write_json_atomic(c.folder / "summary.json", summary)
    tmp = c.folder / ".summary.txt.tmp"
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, c.folder / "summary.txt")


def _finite(v) -> bool:
    return _num(v) and math.isfinite(float(v))


def _quantiles(xs: list) -> dict:
    import numpy as np

    a = np.asarray(xs, dtype=float)
    q = {"n": int(a.size)}
    if a.size:
        for name, p in (("min", 0), ("p05", 5), ("p25", 25), ("p50", 50), ("p75", 75), ("p95", 95),
                        ("max", 100)):
            q[name] = float(np.percentile(a, p))
        q["mean"] = float(a.mean())
        q["std"] = float(a.std())
    return q


def _tolerances(c: Campaign) -> dict:
    m = c.base.get("metrics") if isinstance(c.base.get("metrics"), dict) else {}
    out = {}
    for k, name in (("position", "tol_position"), ("angle", "tol_angle")):
        v = m.get(name)
        if v is None:
            try:
                from .defaults import get_param

                v = get_param("metrics", name)
            except Exception:
                v = 0.01
        out[k] = v
    return out


def summarize(c: Campaign, rows: list):
    """(summary dict, printable text)."""
    n = len(rows)
    counts = {}
    for r in rows:
        counts[r["status"]] = counts.get(r["status"], 0) + 1
    done = n - counts.get("pending", 0)
    ok_rows = [r for r in rows if r["status"] == "ok"]
    metric = c.spec.metric
    vals = [(float(r[metric]), r) for r in ok_rows if _finite(r.get(metric))]
    not_settled = [r for r in ok_rows if metric == "settling_time" and r.get("settled") is False]
    s = {"campaign": str(c.folder), "scenario_file": str(c.path), "runs": n, "finished": done,
         "status_counts": counts,
         "success_rate": (len(ok_rows) / done) if done else None,
         "metric": metric, "metric_stats": _quantiles([v for v, _ in vals]),
         "not_settled": len(not_settled),
         "tolerance": _tolerances(c)}
    def shown(w):
        d = {k: w.get(k) for k in c.spec.swept_keys() if w.get(k) is not None}
        d.update({k: v for k, v in w.items() if k.startswith("init.")})
        return d

    worst = None
    if not_settled:
        w = not_settled[0]
        worst = {"run_id": w["run_id"], "index": w["index"], metric: None, "reason": "did not settle",
                 "values": shown(w)}
    elif vals:
        v, w = max(vals, key=lambda x: x[0])
        worst = {"run_id": w["run_id"], "index": w["index"], metric: v, "values": shown(w)}
    s["worst_case"] = worst
    extra = {}
    for k in ("max_abs_e_pos_after_settling", "max_abs_e_ang_after_settling", "max_abs_e_pos_after",
              "max_abs_e_ang_after"):
        xs = [(float(r[k]), r) for r in ok_rows if _finite(r.get(k))]
        if xs:
            v, w = max(xs, key=lambda x: x[0])
            extra[k] = dict(_quantiles([x for x, _ in xs]), worst_run=w["run_id"])
    s["other_metrics"] = extra
    fails = [r for r in rows if r["status"] in ("failed", "timeout")]
    s["failures"] = [{"run_id": r["run_id"], "index": r["index"], "status": r["status"],
                      "error_kind": r.get("error_kind"), "error": r.get("error")} for r in fails]

    lines = [f"campaign {c.folder} ({c.path.name}): {n} runs, {done} finished"]
    cs = ", ".join(f"{counts.get(k, 0)} {k}" for k in ("ok", "failed", "timeout", "pending")
                   if counts.get(k))
    rate = f"{100.0 * s['success_rate']:.1f} %" if s["success_rate"] is not None else "n/a"
    lines.append(f"status: {cs}; success rate {rate}")
    ms = s["metric_stats"]
    if ms["n"]:
        unit = " s" if metric.startswith("settling_time") else ""
        tl = s["tolerance"]
        tol = (f" (worst follower and channel, |e| < {tl['position']:g} m / {tl['angle']:g} rad)"
               if metric == "settling_time" else "")
        lines.append(f"{metric}{tol}, {ms['n']} runs" +
                     (f", {len(not_settled)} did not settle" if not_settled else "") + ":")
        lines.append("  " + "  ".join(f"{k} {ms[k]:.4g}{unit}" for k in
                                      ("min", "p05", "p25", "p50", "p75", "p95", "max")) +
                     f"  mean {ms['mean']:.4g}{unit}")
    elif not_settled:
        lines.append(f"{metric}: no run settled ({len(not_settled)} ok runs did not settle)")
    for k, q in extra.items():
        unit = "m" if "pos" in k else "rad"
        lines.append(f"{k} [{unit}]: p50 {q['p50']:.3g}  p95 {q['p95']:.3g}  max {q['max']:.3g} "
                         f"(run {q['worst_run']})")
    if worst:
        vals_txt = ", ".join(f"{k} = {_cell(v)}" for k, v in worst["values"].items())
        what = worst.get("reason") or f"{metric} = {worst[metric]:.4g}"
        lines.append(f"worst case: run {worst['index']} ({worst['run_id']}): {what}" +
                     (f"; {vals_txt}" if vals_txt else ""))
    for f in s["failures"][:10]:
        lines.append(f"  {f['status']} run {f['index']} ({f['run_id']}, {f['error_kind']}): "
                     f"{(f['error'] or '')[:240]}")
    if len(s["failures"]) > 10:
        lines.append(f"  ... {len(s['failures']) - 10} more in results.csv")
    return s, "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------------------------
# plots


def _read_xy(run_dir: Path, names: list, max_points=600):
    """{name: ndarray} of a few columns of a run's time series (decimated)."""
    import csv

    import numpy as np

    p = run_dir / "timeseries.csv"
    if not p.exists():
        p = run_dir / "timeseries.partial.csv"
        if not p.exists():
            return None
    with open(p, encoding="utf-8", newline="") as fh:
        rd = csv.reader(fh)
        try:
            header = next(rd)
        except StopIteration:
            return None
        idx = {n: header.index(n) for n in names if n in header}
        if not idx:
            return None
        cols = {n: [] for n in idx}
        width = len(header)
        for row in rd:
            if len(row) != width:
                continue
            for n, j in idx.items():
                cols[n].append(float(row[j]))
    out = {}
    for n, v in cols.items():
        a = np.asarray(v, dtype=float)
        step = max(1, a.size // max_points)
        out[n] = a[::step]
    return out


def make_plots(c: Campaign, rows: list) -> list:
    """plots/settling_time_hist.png, plots/metric_vs_parameters.png, plots/trajectories_xy.png"""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    pdir = c.folder / "plots"
    pdir.mkdir(exist_ok=True)
    made = []
    metric = c.spec.metric
    ok = [r for r in rows if r["status"] == "ok"]
    bad = [r for r in rows if r["status"] in ("failed", "timeout")]

    # 1. histogram
    xs = [float(r[metric]) for r in ok if _finite(r.get(metric))]
    fig, ax = plt.subplots(figsize=(7, 4.2))
    if xs:
        ax.hist(xs, bins=min(40, max(5, int(math.sqrt(len(xs))) * 2)), color="tab:blue",
                edgecolor="white")
        for q, ls in ((50, "-"), (95, "--")):
            v = float(np.percentile(xs, q))
            ax.axvline(v, color="k", ls=ls, lw=1, label=f"p{q} = {v:.3g}")
        ax.legend()
    ns = sum(1 for r in ok if r.get("settled") is False)
    ax.set_xlabel(metric + (" [s]" if metric.startswith("settling_time") else ""))
    ax.set_ylabel("runs")
    ax.set_title(f"{c.spec.name}: {len(xs)} ok runs" + (f", {ns} not settled" if ns else "") +
                 (f", {len(bad)} failed" if bad else ""), fontsize=10)
    fig.tight_layout()
    name = "settling_time_hist.png" if metric == "settling_time" else f"{metric}_hist.png"
    fig.savefig(pdir / name, dpi=110)
    plt.close(fig)
    made.append(pdir / name)

    # 2. metric against each swept parameter (and drawn initial state) that varies
    params = []
    init_cols = []
    for r in rows:
        init_cols += [k for k in r if k.startswith("init.") and k not in init_cols]
    keys = [k for k in c.spec.swept_keys()
            if not (c.spec.initial_states and k == "simulation.seed")]   # a seed: no axis
    for k in keys + init_cols:
        vals = {_cell(r.get(k)) for r in rows if r.get(k) is not None}
        if len(vals) > 1 and k not in params:
            params.append(k)
    if params:
        ncol = min(4, len(params))
        nrow = math.ceil(len(params) / ncol)
        fig, axes = plt.subplots(nrow, ncol, figsize=(3.4 * ncol, 2.8 * nrow), squeeze=False)
        for ax, k in zip(axes.flat, params):
            allv = [r.get(k) for r in rows if r.get(k) is not None]
            numeric = all(_num(v) for v in allv)
            cats = sorted({_cell(v) for v in allv}) if not numeric else None

            def pos(v):
                return float(v) if numeric else cats.index(_cell(v))
            pts = [(pos(r[k]), float(r[metric])) for r in ok
                   if r.get(k) is not None and _finite(r.get(metric))]
            if pts:
                ax.scatter(*zip(*pts), s=10, alpha=0.7, color="tab:blue")
            fx = [pos(r[k]) for r in rows if r.get(k) is not None and (
                r["status"] in ("failed", "timeout") or (r["status"] == "ok" and not _finite(r.get(metric))))]
            if fx:
                ax.scatter(fx, [0.0] * len(fx), marker="x", color="tab:red", s=18,
                           transform=ax.get_xaxis_transform(), clip_on=False,
                           label="failed / not settled")
            if cats:
                ax.set_xticks(range(len(cats)))
                ax.set_xticklabels(cats, rotation=30, fontsize=7)
            ax.set_xlabel(k, fontsize=8)
            ax.set_ylabel(metric, fontsize=8)
            ax.tick_params(labelsize=7)
        for ax in list(axes.flat)[len(params):]:
            ax.set_visible(False)
        fig.suptitle(f"{c.spec.name}: {metric} against the swept values", fontsize=10)
        fig.tight_layout()
        fig.savefig(pdir / "metric_vs_parameters.png", dpi=110)
        plt.close(fig)
        made.append(pdir / "metric_vs_parameters.png")

    # 3. all trajectories overlaid in x-y
    vehicles = _vehicle_plants(c)
    if vehicles and c.spec.max_trajectories > 0:
        fig, ax = plt.subplots(figsize=(7, 6.5))
        colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
        drawn = 0
        cand = [r for r in rows if r["status"] in FINISHED]
        for r in cand[: c.spec.max_trajectories]:
            cols = [f"{p}.{a}" for p in vehicles for a in ("x", "y")]
            d = _read_xy(c.folder / "runs" / r["run_id"], cols)
            if not d:
                continue
            drawn += 1
            failed = r["status"] != "ok"
            for i, p in enumerate(vehicles):
                if f"{p}.x" not in d or f"{p}.y" not in d:
                    continue
                if p == "leader":
                    col, lw, al = "k", 0.8, 0.5
                else:
                    col, lw, al = colors[i % len(colors)], 0.6, 0.35
                ax.plot(d[f"{p}.y"], d[f"{p}.x"], color="tab:red" if failed else col, lw=lw,
                        alpha=0.8 if failed else al, ls="--" if failed else "-")
                ax.plot(d[f"{p}.y"][:1], d[f"{p}.x"][:1], "o", ms=2, color=col, alpha=0.6)
        ax.set_xlabel("y (east) [m]")
        ax.set_ylabel("x (north) [m]")
        ax.set_aspect("equal", adjustable="datalim")
        more = f" (first {drawn} of {len(cand)})" if len(cand) > drawn else ""
        ax.set_title(f"{c.spec.name}: {drawn} runs overlaid{more}; "
                     + ", ".join(vehicles) + "; failed dashed red", fontsize=9)
        fig.tight_layout()
        fig.savefig(pdir / "trajectories_xy.png", dpi=110)
        plt.close(fig)
        made.append(pdir / "trajectories_xy.png")
    return made


def _vehicle_plants(c: Campaign) -> list:
    """Plant instances of the vehicles (from the first finished run's metadata)."""
    for r in c.plan:
        p = c.folder / "runs" / r.run_id / "metadata.json"
        if p.exists():
            try:
                meta = json.loads(p.read_text(encoding="utf-8"))
            except (OSError, ValueError):
                continue
            vs = [v.get("plant") for v in meta.get("vehicles", []) if v.get("plant")]
            if vs:
                return vs
    return []


# ----------------------------------------------------------------------------------------------
# command line


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        self.print_usage(sys.stderr)
        print(f"{self.prog}: error: {message}", file=sys.stderr)
        raise SystemExit(EXIT_SETUP)


def _parser():
    p = _Parser(prog=PROG, description="Monte Carlo campaigns and parameter studies: every run a "
                "full co-simulation in its own process, on Dask. Rerunning the same command "
                "resumes the campaign.", formatter_class=argparse.RawDescriptionHelpFormatter,
                epilog=__doc__.split("Runs:")[0].split("Schema (every key optional)::")[1])
    p.add_argument("scenario", help="scenario TOML file with a [sweep] section")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override any dotted key of the file, [sweep] included "
                        "(e.g. --set sweep.runs=8 --set simulation.stop=60)")
    p.add_argument("--stop", type=float, default=None, metavar="T",
                   help="shorthand for --set simulation.stop=T")
    p.add_argument("--runs", type=int, default=None, metavar="N", help="shorthand for --set sweep.runs=N")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="campaign folder (default: sweep.directory/sweep.name)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help=f"worker processes of the local cluster (default: the cores, here "
                        f"{default_workers()})")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="use an existing Dask cluster (workers must see the campaign folder)")
    p.add_argument("--timeout", type=float, default=None, metavar="S",
                   help="per-run wall-clock limit in seconds (overrides sweep.timeout; 0 = none)")
    p.add_argument("--retry-failed", action="store_true",
                   help="rerun the runs that failed or timed out (finished ok runs are kept)")
    p.add_argument("--plan", action="store_true",
                   help="check the scenario and write the runs table (plan.csv), run nothing")
    p.add_argument("--aggregate-only", action="store_true",
                   help="rebuild results, summary and plots from the run folders, run nothing")
    p.add_argument("--no-plots", action="store_true", help="skip the campaign plots")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar, no summary")
    return p


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["--run-one"]:
        if len(argv) != 2:
            print(f"usage: python -m orchestrator.sweep --run-one REQUEST.json", file=sys.stderr)
            return EXIT_SETUP
        return run_one(argv[1])
    try:
        args = _parser().parse_args(argv)
    except SystemExit as exc:
        return int(exc.code) if isinstance(exc.code, int) else EXIT_SETUP
    try:
        return _main(args)
    except ScenarioError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_SETUP
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted; rerun the same command to resume", file=sys.stderr)
        return EXIT_INTERRUPTED


def _main(args) -> int:
    ov = list(args.overrides)
    if args.stop is not None:
        ov.append(f"simulation.stop={args.stop!r}")
    if args.workers is not None and args.workers < 1:
        raise ScenarioError(f"must be >= 1, got {args.workers}", file="--workers")
    if args.runs is not None and args.runs < 1:
        raise ScenarioError(f"must be >= 1, got {args.runs}", file="--runs")
    if args.scheduler and args.workers:
        print("warning: --workers is ignored with --scheduler (the cluster has its own workers)",
              file=sys.stderr)
    if args.plan or args.aggregate_only:
        c = load_campaign(args.scenario, ov, args.out, runs=args.runs)
        for w in c.warnings:
            print(w if w.startswith("warning:") else f"warning: {w}", file=sys.stderr)
        if args.plan:
            _prepare_folder(c)
            lock = _lock(c.folder)
            try:
                _freeze_fmus(c, lambda m: print(m, file=sys.stderr))
                _write_manifest(c)
            finally:
                if lock is not None:
                    lock.close()
            if not args.quiet:
                print(f"{len(c.plan)} runs planned; runs table: {c.folder / 'plan.csv'}")
            return EXIT_OK
        if not (c.folder / "campaign.json").exists():
            raise ScenarioError("no campaign here yet (no campaign.json)", file=str(c.folder),
                                hint="run the sweep first, or give its folder with --out")
        _prepare_folder(c)
        rows = aggregate(c)
        summary, text = summarize(c, rows)
        write_results(c, rows, summary, text)
        if not args.no_plots:
            make_plots(c, rows)
        if not args.quiet:
            print(text, end="")
        return EXIT_OK
    res = run_campaign(args.scenario, ov, out=args.out, workers=args.workers,
                       scheduler=args.scheduler, timeout=args.timeout, quiet=args.quiet,
                       retry_failed=args.retry_failed, plots=not args.no_plots, runs=args.runs)
    if not args.quiet:
        print(res.text, end="")
        print(f"results: {res.folder / 'results.csv'} (and .parquet), summary.txt, plots/")
    if res.interrupted:
        print(f"{PROG}: interrupted; rerun the same command to resume", file=sys.stderr)
        return EXIT_INTERRUPTED
    return EXIT_OK


if __name__ == "__main__":  # python -m orchestrator.sweep
    sys.exit(main())
