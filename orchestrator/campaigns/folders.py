"""Campaigns: the campaign folder -- :func:`load_campaign` (base scenario + plan), frozen FMUs, the
folder lock, ``campaign.json``/``plan.csv``, run records and task descriptions.

May import: errors, setup, execution.run (setup checks), campaigns.spec."""
from __future__ import annotations

import copy
import hashlib
import json
import os
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import ScenarioError

from .spec import PROG, RECORD, ROOT, RunPlan, SweepSpec, _Ctx, _canon, expand, parse_sweep, toml_literal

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
    from ..setup.scenario import BUILTIN_PREFIX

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
    elif f.startswith("--set ") and f.endswith(" (<dict>)"):
        f = f[: -len("(<dict>)")] + f"({label})"
    if swept and f.startswith("--set ") and f.endswith(")"):
        rest, _, head = f[len("--set "):-1].rpartition(" (")
        k, _, v = rest.partition("=")
        f = f"{head} (sweep: {k} = {v})"
        if exc.hint:        # the value is the sweep's, not a --set: its fix in the file's terms
            import re

            return ScenarioError(exc.message, file=f, key=exc.key,
                                 hint=re.sub(r"--set ([\w.\[\]]+)=(\S+)", r"\1 = \2", exc.hint))
    return ScenarioError(exc.message, file=f or label, key=exc.key, hint=exc.hint)


def _load_base(data: dict, overrides, label: str):
    from ..setup.scenario import load_scenario

    try:
        return load_scenario(data, overrides)
    except ScenarioError as e:
        raise _relabel(e, label) from None


def load_campaign(scenario, overrides=(), out=None, runs=None) -> Campaign:
    """Read the scenario file, apply ``--set`` overrides, validate [sweep], expand the plan and
    check the base scenario (setup checks, FMUs built). Raises ScenarioError."""
    from ..setup.scenario import apply_overrides, override_texts, read_toml

    path = Path(scenario)
    label = str(scenario)
    data = read_toml(path, label)
    overrides = override_texts(overrides)
    override_keys = apply_overrides(data, overrides, label)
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
                from ..setup.scenario import load_scenario

                load_scenario(data, [ov])
            except ScenarioError as e:
                raise ScenarioError(e.message, file=f"{label} (sweep: {k} = {toml_literal(v)})",
                                    key=e.key, hint=e.hint) from None
    # the base itself must pass the setup checks (this also builds the built-in FMUs once)
    from ..execution.run import setup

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
    from ..results.recording import write_json_atomic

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
            "timeout": c.spec.timeout, "run_plots": c.spec.run_plots, "fork": c.spec.fork,
            "root": str(ROOT)}


# table files (plan.csv here, results.csv in campaigns.tables)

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
