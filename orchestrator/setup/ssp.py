"""Read an SSP 1.0 package back into a scenario: ``scenario_dict_from_ssp(path) -> dict``.

The dict has the structure of a scenario TOML file (what ``pppauv_cosim.run_scenario`` and
``pppauv_cosim.setup.scenario.load_scenario`` accept), so every check of the setup phase applies:

* ``[fmus]``: one entry per FMU file the components use (absolute paths into the extracted
  package: ``$PPPAUV_SSP_CACHE``, default the user's cache folder, private to the user, one
  folder per package content, extracted once and verified against the package when reused);
  component sources and parameter files outside the package are refused;
* ``[instances.NAME]``: one per ``ssd:Component``; the values of its ``ssd:ParameterBinding``
  (inline ``ssd:ParameterValues`` or an ``.ssv`` file) go to ``parameters`` or, for inputs, to
  ``start`` (causality from the FMU's modelDescription);
* ``[[connections]]``: one per ``ssd:Connection``, ``ssc:LinearTransformation`` as gain/offset;
* ``[simulation]``: start/stop from ``ssd:DefaultExperiment``, the step from the OSP
  ``osp:FixedStepAlgorithm baseStepSize`` annotation;
* what pppauv-cosim's own export stored in its ``org.pppauv-cosim.scenario`` annotation
  (algorithm, recording, signals, metrics/plots settings, rates) is restored; packages from
  other tools get the scenario defaults (``osp:StepSizeHint`` gives an instance's rate).

Supported: a flat system of FMU components (``application/x-fmu-sharedlibrary``). Not supported
(a :class:`~pppauv_cosim.errors.ScenarioError` naming the element): nested systems, connections
to the system's own connectors, parameter mappings (``.ssm``), signal dictionaries, boolean/
integer/enumeration mapping transformations.

``path`` may be an ``.ssp`` zip, a folder holding ``SystemStructure.ssd``, or an ``.ssd`` file.
"""
from __future__ import annotations

import json
import os
import shutil
import tempfile
import zipfile
from pathlib import Path
from urllib.parse import unquote, urlparse

from ..errors import ScenarioError

SSD = "SystemStructure.ssd"
NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
}
SCENARIO_ANNOTATION = "org.pppauv-cosim.scenario"
OSP_ANNOTATION = "com.opensimulationplatform"
FMU_TYPES = ("application/x-fmu-sharedlibrary", None, "")
CACHE_ENV = "PPPAUV_SSP_CACHE"


def _local(el) -> str:
    tag = el.tag
    return tag.rsplit("}", 1)[-1] if isinstance(tag, str) else ""


def _children(el, name):
    return [c for c in el if _local(c) == name]


def _child(el, name):
    for c in el:
        if _local(c) == name:
            return c
    return None


def cache_root() -> Path:
    """``$PPPAUV_SSP_CACHE``, default the user's cache folder (``platformdirs``:
    ``~/.cache/pppauv-cosim/ssp`` on Linux) -- private to the user, never a shared temp folder."""
    env = os.environ.get(CACHE_ENV)
    if env:
        return Path(env)
    import platformdirs

    return Path(platformdirs.user_cache_dir("pppauv-cosim")) / "ssp"


_PRIVATE_FALLBACK: list = []      # a per-process folder when the cache cannot be trusted


def _fallback_root() -> Path:
    if not _PRIVATE_FALLBACK:
        from ..scratch import private_dir

        _PRIVATE_FALLBACK.append(private_dir("pppauv-cosim-ssp-"))
    return Path(_PRIVATE_FALLBACK[0])


def _extract(path: Path, label: str) -> Path:
    """The folder of an extracted .ssp: one per content hash in the private cache
    (:func:`cache_root`; 0700, owned by this user), extracted once by
    :func:`~pppauv_cosim.setup.archives.safe_extract` and verified against the archive (every
    member's size and CRC-32, no extra file) each time it is reused. A cache folder that is not
    private, or a cached copy that differs, is not used (a fresh private copy is made)."""
    from . import archives

    digest = archives.sha256_file(path)
    try:
        with zipfile.ZipFile(path) as zf:
            archives.check_zip(zf)
    except zipfile.BadZipFile as exc:
        raise ScenarioError(f"not an SSP package (not a zip archive: {exc})", file=label,
                            hint="give a .ssp file exported by an SSP tool") from None
    except archives.UnsafeArchive as exc:
        raise ScenarioError(str(exc), file=label,
                            hint="refusing to extract it; re-export the package") from None
    try:
        root = archives.private_dir(cache_root())
    except OSError:
        root = _fallback_root()
    dest = root / digest[:32]
    if (dest / ".complete").exists() and archives.owned_private(dest):
        try:
            marker = (dest / ".complete").read_text(encoding="utf-8").strip()
        except OSError:
            marker = ""
        if marker == digest and archives.verify_extracted(path, dest, ignore={".complete"}) is None:
            return dest
    # (re)extract into a fresh private folder, then move it into place
    tmp = Path(tempfile.mkdtemp(prefix=dest.name + ".", dir=str(root)))
    os.rmdir(tmp)
    try:
        archives.safe_extract(path, tmp)
        (tmp / ".complete").write_text(digest + "\n", encoding="utf-8")
    except zipfile.BadZipFile as exc:
        raise ScenarioError(f"not an SSP package (a corrupt zip archive: {exc})", file=label,
                            hint="give a .ssp file exported by an SSP tool") from None
    except archives.UnsafeArchive as exc:
        raise ScenarioError(str(exc), file=label,
                            hint="refusing to extract it; re-export the package") from None
    if dest.exists() or dest.is_symlink():        # a stale, foreign or different copy
        aside = Path(tempfile.mkdtemp(prefix=dest.name + ".old.", dir=str(root)))
        try:
            os.replace(dest, aside / "x")
        except OSError:
            pass
        shutil.rmtree(aside, ignore_errors=True)
    try:
        os.replace(tmp, dest)
    except OSError:           # another process of this user finished first: use our own copy
        return tmp
    return dest


def _check_fmu_bounds(src: Path) -> None:
    """An FMU inside a package: safe members and a modelDescription within
    ``MAX_MODEL_DESCRIPTION_BYTES`` before fmpy reads it (ScenarioError without a file)."""
    from .. import limits
    from . import archives

    if not zipfile.is_zipfile(src):
        return                      # fmpy's own error names it
    with zipfile.ZipFile(src) as zf:
        try:
            archives.check_zip(zf)
        except archives.UnsafeArchive as exc:
            raise ScenarioError(str(exc)) from None
        try:
            size = zf.getinfo("modelDescription.xml").file_size
        except KeyError:
            return
    if limits.exceeded("MAX_MODEL_DESCRIPTION_BYTES", size):
        raise ScenarioError(f"modelDescription.xml is {size} bytes "
                            f"({limits.describe('MAX_MODEL_DESCRIPTION_BYTES')})")


def _locate(path) -> tuple[Path, Path, str]:
    """(folder of the package, the .ssd file, label)."""
    p = Path(path)
    label = str(path)
    if not p.exists():
        raise ScenarioError("SSP file not found", file=label, hint="check the path")
    if p.is_dir():
        ssd = p / SSD
        if not ssd.exists():
            raise ScenarioError(f"the folder has no {SSD}", file=label,
                                hint="give an .ssp file or the folder of an extracted package")
        return p.resolve(), ssd, label
    if p.suffix.lower() == ".ssd":
        return p.resolve().parent, p.resolve(), label
    root = _extract(p, label)
    ssd = root / SSD
    if not ssd.exists():
        raise ScenarioError(f"the package has no {SSD} at its top level", file=label,
                            hint="an SSP package is a zip with SystemStructure.ssd at the top")
    return root, ssd, label


def _parse(file: Path, label: str):
    from lxml import etree

    try:
        return etree.parse(str(file)).getroot()
    except (etree.XMLSyntaxError, OSError) as exc:
        raise ScenarioError(f"cannot parse {file.name}: {exc}", file=label,
                            hint="the XML is broken; re-export the package") from None


def _resolve_source(root: Path, source: str, label: str, key: str) -> Path:
    u = urlparse(source)
    if u.scheme == "file":
        p = Path(unquote(u.path))
    elif u.scheme and len(u.scheme) > 1:
        raise ScenarioError(f"{key}: source '{source}' is not a file in the package", file=label,
                            hint="only FMUs inside the package (or file: URIs) are supported")
    else:
        p = root / unquote(source)
    p = p.resolve()
    try:
        p.relative_to(root.resolve())
    except ValueError:
        raise ScenarioError(f"{key}: source '{source}' is outside the package", file=label,
                            hint="an SSP package may only use the FMUs and parameter files it "
                                 "holds; re-export it") from None
    if not p.exists():
        raise ScenarioError(f"{key}: source '{source}' not found in the package", file=label,
                            hint="the package is incomplete; re-export it")
    return p


def _value(tnode, label, key):
    t = _local(tnode)
    raw = tnode.get("value")
    if raw is None:
        raise ScenarioError(f"{key}: ssv:{t} without a value", file=label)
    try:
        if t == "Real":
            return float(raw)
        if t in ("Integer", "Enumeration"):
            return int(raw)
        if t == "Boolean":
            if raw.strip().lower() in ("true", "1"):
                return True
            if raw.strip().lower() in ("false", "0"):
                return False
            raise ValueError(raw)
        if t == "String":
            return raw
    except ValueError:
        raise ScenarioError(f"{key}: '{raw}' is not a valid {t}", file=label) from None
    raise ScenarioError(f"{key}: parameter type ssv:{t} is not supported", file=label,
                        hint="use Real, Integer, Boolean or String")


def _parameter_sets(comp, root: Path, label: str, key: str) -> list:
    """[(set name, {variable: value})] of a component's parameter bindings."""
    out = []
    pb = _child(comp, "ParameterBindings")
    if pb is None:
        return out
    for i, b in enumerate(_children(pb, "ParameterBinding")):
        bkey = f"{key}.ParameterBindings[{i}]"
        if _child(b, "ParameterMapping") is not None:
            raise ScenarioError(f"{bkey}: parameter mappings (ssm) are not supported", file=label,
                                hint="bind the values directly (inline or an .ssv file)")
        prefix = b.get("prefix") or ""
        pv = _child(b, "ParameterValues")
        if pv is not None:
            ps = _child(pv, "ParameterSet")
        elif b.get("source"):
            f = _resolve_source(root, b.get("source"), label, bkey)
            ps = _parse(f, label)
            if _local(ps) != "ParameterSet":
                ps = _child(ps, "ParameterSet")
        else:
            continue
        if ps is None:
            raise ScenarioError(f"{bkey}: no ssv:ParameterSet", file=label)
        values = {}
        params = _child(ps, "Parameters")
        for p in (_children(params, "Parameter") if params is not None else []):
            name = p.get("name", "")
            if prefix and name.startswith(prefix):
                name = name[len(prefix):]
            tnode = next((c for c in p if _local(c) in ("Real", "Integer", "Boolean", "String",
                                                       "Enumeration", "Binary")), None)
            if tnode is None:
                raise ScenarioError(f"{bkey}: parameter '{name}' has no value", file=label)
            values[name] = _value(tnode, label, f"{bkey}.{name}")
        out.append((ps.get("name") or "", values))
    return out


def _osp_annotation(el, label):
    """(base step size or None, step size hint or None) of an element's OSP annotation."""
    step = hint = None
    anns = _child(el, "Annotations")
    for a in (_children(anns, "Annotation") if anns is not None else []):
        if a.get("type") != OSP_ANNOTATION:
            continue
        for node in a.iter():
            name = _local(node)
            if name == "FixedStepAlgorithm" and node.get("baseStepSize"):
                step = float(node.get("baseStepSize"))
            elif name == "StepSizeHint" and node.get("value"):
                hint = float(node.get("value"))
    return step, hint


def _our_annotation(root_el, label):
    anns = _child(root_el, "Annotations")
    for a in (_children(anns, "Annotation") if anns is not None else []):
        if a.get("type") == SCENARIO_ANNOTATION:
            for node in a:
                if _local(node) == "Scenario" and node.text:
                    try:
                        return json.loads(node.text)
                    except ValueError as exc:
                        raise ScenarioError(f"the {SCENARIO_ANNOTATION} annotation is not JSON "
                                            f"({exc})", file=label) from None
    return None


def _fmu_key(path: Path, used: dict) -> str:
    base = "".join(ch if ch.isalnum() or ch == "_" else "_" for ch in path.stem) or "fmu"
    key, n = base, 2
    while key in used and used[key] != path:
        key, n = f"{base}_{n}", n + 1
    used[key] = path
    return key


def scenario_dict_from_ssp(path, parameter_set: str | None = None) -> dict:
    """The scenario dict of an SSP package (see the module docstring). ``parameter_set``:
    the name of the parameter set to apply when a component binds several (default: the
    first one, as libcosim does)."""
    from fmpy import read_model_description

    pkg, ssd_file, label = _locate(path)
    root_el = _parse(ssd_file, label)
    if _local(root_el) != "SystemStructureDescription":
        raise ScenarioError(f"{ssd_file.name} is not an ssd:SystemStructureDescription",
                            file=label)
    version = root_el.get("version", "")
    if not version.startswith("1."):
        raise ScenarioError(f"SSP version '{version}' is not supported", file=label,
                            hint="export it as SSP 1.0")
    system = _child(root_el, "System")
    if system is None:
        raise ScenarioError("no ssd:System", file=label)
    ours = _our_annotation(root_el, label) or {}

    fmus, used, instances, md_cache = {}, {}, {}, {}
    elements = _child(system, "Elements")
    for el in (list(elements) if elements is not None else []):
        kind = _local(el)
        if not kind:
            continue
        name = el.get("name", "")
        key = f"System.Elements.{kind}[{name}]"
        if kind == "System":
            raise ScenarioError(f"{key}: nested systems are not supported", file=label,
                                hint="flatten the system (one level of FMU components)")
        if kind == "SignalDictionaryReference":
            raise ScenarioError(f"{key}: signal dictionaries are not supported", file=label)
        if kind != "Component":
            continue
        if el.get("type") not in FMU_TYPES:
            raise ScenarioError(f"{key}: component type '{el.get('type')}' is not an FMU",
                                file=label, hint="only application/x-fmu-sharedlibrary")
        if not name or "." in name or any(ch.isspace() for ch in name):
            raise ScenarioError(f"{key}: component name '{name}' cannot be an instance name",
                                file=label, hint="rename it without dots or spaces")
        src = _resolve_source(pkg, el.get("source", ""), label, key)
        fkey = _fmu_key(src, used)
        fmus[fkey] = str(src)
        if src not in md_cache:
            try:
                _check_fmu_bounds(src)
                md_cache[src] = {v.name: v.causality for v in
                                 read_model_description(str(src)).modelVariables}
            except ScenarioError as exc:
                raise ScenarioError(f"{key}: {src.name}: {exc}", file=label,
                                    hint="refusing to read it; re-export the package") from None
            except Exception as exc:
                raise ScenarioError(f"{key}: cannot read the modelDescription of "
                                    f"{src.name}: {exc}", file=label) from None
        caus = md_cache[src]
        sets = _parameter_sets(el, pkg, label, key)
        chosen = {}
        if sets:
            if parameter_set is not None:
                match = [v for n, v in sets if n == parameter_set]
                chosen = match[0] if match else {}
            else:
                chosen = sets[0][1]
        params, starts = {}, {}
        for var, val in chosen.items():
            (starts if caus.get(var) == "input" else params)[var] = val
        inst = {"fmu": fkey}
        rate = (ours.get("rates") or {}).get(name)
        if rate is None:
            _, hint = _osp_annotation(el, label)
            base = (ours.get("simulation") or {}).get("step")
            if hint and base is None:
                de = _child(root_el, "DefaultExperiment")
                base, _ = _osp_annotation(de if de is not None else root_el, label)
            if hint and base:
                k = round(hint / base)
                rate = k if k >= 1 and abs(k * base - hint) <= 1e-9 * hint else None
        if rate and rate != 1:
            inst["rate"] = int(rate)
        if params:
            inst["parameters"] = params
        if starts:
            inst["start"] = starts
        if name in instances:
            raise ScenarioError(f"{key}: two components named '{name}'", file=label)
        instances[name] = inst

    connections = []
    conns = _child(system, "Connections")
    for i, c in enumerate(_children(conns, "Connection") if conns is not None else []):
        ckey = f"System.Connections[{i}]"
        se, sc_, ee, ec = (c.get("startElement"), c.get("startConnector"), c.get("endElement"),
                           c.get("endConnector"))
        if not se or not ee:
            raise ScenarioError(f"{ckey}: connections to the system's own connectors are not "
                                "supported", file=label, hint="connect components directly")
        conn = {"from": f"{se}.{sc_}", "to": f"{ee}.{ec}"}
        for t in c:
            tn = _local(t)
            if tn == "LinearTransformation":
                conn["gain"] = float(t.get("factor", "1.0"))
                conn["offset"] = float(t.get("offset", "0.0"))
            elif tn.endswith("MappingTransformation"):
                raise ScenarioError(f"{ckey}: ssc:{tn} is not supported", file=label,
                                    hint="only ssc:LinearTransformation (gain/offset)")
        connections.append(conn)

    sim = {}
    de = _child(root_el, "DefaultExperiment")
    if de is not None:
        if de.get("startTime") is not None:
            sim["start"] = float(de.get("startTime"))
        if de.get("stopTime") is not None:
            sim["stop"] = float(de.get("stopTime"))
        step, _ = _osp_annotation(de, label)
        if step:
            sim["step"] = step
    for k, v in (ours.get("simulation") or {}).items():
        if v is not None and k in ("start", "stop", "step", "algorithm", "output_interval",
                                   "seed", "order", "timeout"):
            sim[k] = v
    out = {"name": root_el.get("name") or system.get("name") or Path(label).stem,
           "description": ours.get("description", system.get("description") or ""),
           "simulation": sim, "fmus": fmus, "instances": instances,
           "connections": connections}
    outputs = ours.get("outputs")
    if outputs:
        out["outputs"] = {k: v for k, v in outputs.items() if k in ("signals", "format")}
    for sec in ("metrics", "plots"):
        if ours.get(sec):
            out[sec] = dict(ours[sec])
    if ours.get("events"):          # scenario events (our export; targets resolved)
        out["events"] = [dict(e) for e in ours["events"]]
    return out
