"""Command line: ``pppauv-cosim``.

::

    pppauv-cosim SCENARIO.toml [--set k=v ...] [--out DIR] [--overwrite] [--quiet] [--stop T]
                 [--in-process] [--real-time [FACTOR]] [--animate] [--no-plots]
    pppauv-cosim run SCENARIO.toml ...          (the same)
    pppauv-cosim check SCENARIO.toml [--set k=v ...]   setup checks only
    pppauv-cosim build [--force] [--out DIR] [--platforms linux64,win64] [NAME ...]
                                                 build the built-in FMUs into ./build
    pppauv-cosim scenarios                       list the shipped scenarios
    pppauv-cosim init DIR                        copy the shipped scenarios (and a README) to DIR
    pppauv-cosim schema                          the JSON Schema of a scenario file
    pppauv-cosim --version
    pppauv-cosim plot RUN_DIR [FIGURE ...]       re-draw a finished run's figures
    pppauv-cosim compare RUN_A RUN_B ...         overlay runs, metrics side by side
    pppauv-cosim sweep | export-ssp | crosscheck ...   (modules loaded lazily)

Exit status: 0 ok, 1 run failed, 2 setup error (one line: file, key, fix), 130 interrupted.

A run executes the FMUs in a worker process supervised by the CLI process
(:mod:`pppauv_cosim.execution.supervisor`): a crashing or hanging FMU fails the run with a status.json
naming the block, never the CLI. ``--in-process`` runs them in the CLI process itself.
"""
from __future__ import annotations

import argparse
from pathlib import Path
import os
import signal
import sys
import threading

from .errors import EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK, EXIT_SETUP, ScenarioError

SUBCOMMANDS = ("run", "check", "build", "scenarios", "init", "schema", "sweep", "export-ssp",
               "crosscheck", "plot", "compare")
LAZY = {"sweep": "pppauv_cosim.campaigns.cli", "export-ssp": "pppauv_cosim.interop.export_ssp",
        "crosscheck": "pppauv_cosim.interop.crosscheck",
        "plot": "pppauv_cosim.rundirs:plot_main", "compare": "pppauv_cosim.rundirs:compare_main"}
PROG = "pppauv-cosim"
#: the one-line help of the subcommands whose parsers live in their own modules
LAZY_HELP = {"sweep": "Monte Carlo runs and parameter studies (a scenario's [sweep])",
             "export-ssp": "write a scenario as an SSP 1.0 package",
             "crosscheck": "write an FMI cross-check submission of the built-in FMUs",
             "plot": "re-draw the figures of a finished run folder",
             "compare": "overlay finished runs, their metrics side by side"}
EXAMPLES = f"""examples:
  {PROG} scenarios/formation.toml                  the paper's formation, 1500 s
  {PROG} scenarios/formation.toml --stop 200 --set formation.controller.gamma_o=4.0

exit status: 0 ok, 1 the run failed (its folder says why), 2 setup error (one line: file, key,
fix), 130 interrupted (Ctrl-C, SIGTERM, SIGHUP)
"""
SPEC_LINE = "'SPEC §N' in messages: the specification shipped with the package, {}"


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        """A usage error: one line naming the fix, exit 2."""
        print(f"{self.prog}: error: {message} (`{self.prog} --help` lists the options)",
              file=sys.stderr)
        raise SystemExit(EXIT_SETUP)

    def format_help(self):
        # argparse prints an empty metavar line under the subcommand title
        return "\n".join(ln for ln in super().format_help().split("\n")
                         if ln.strip() or not ln)


def _scenario_args(p):
    p.add_argument("scenario", help="scenario TOML file")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override any dotted key, value parsed as TOML (repeatable), "
                        "e.g. --set simulation.stop=200")
    p.add_argument("--stop", type=float, default=None, metavar="T",
                   help="shorthand for --set simulation.stop=T")


def _pace(text):
    """--real-time FACTOR: a pacing factor > 0 (an unpaced run leaves --real-time out)."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not v > 0 or v == float("inf"):
        raise argparse.ArgumentTypeError(f"FACTOR must be a number > 0, got {text}; leave "
                                         "--real-time out for an unpaced run")
    return v


def _parser():
    from . import __version__

    top = _Parser(prog=PROG, formatter_class=argparse.RawDescriptionHelpFormatter,
                  usage=f"{PROG} SCENARIO.toml [run options]\n       {PROG} COMMAND ...",
                  description="FMI co-simulation of prescribed-performance AUV formation "
                  "control.\n`pppauv-cosim SCENARIO.toml` runs a scenario (the command `run`).")
    top.add_argument("-V", "--version", action="version", version=f"{PROG} {__version__}")
    sub = top.add_subparsers(dest="command", parser_class=_Parser, title="commands",
                             metavar="", prog=PROG)
    run = sub.add_parser("run", help="run a scenario (the default command)")
    _scenario_args(run)
    run.add_argument("--out", default=None, metavar="DIR",
                     help="run folder (refused if it exists and is not empty)")
    run.add_argument("--overwrite", action="store_true",
                     help="with --out: replace an earlier run folder")
    run.add_argument("-q", "--quiet", action="store_true", help="no progress bar, no summary")
    run.add_argument("--no-postprocess", action="store_true",
                     help="skip metrics, figures and report.html after the run")
    run.add_argument("--no-plots", action="store_true",
                     help="metrics and report.html, no figures (shorthand for --set "
                          "plots.enabled=false; `pppauv-cosim plot RUN_DIR` draws them later)")
    run.add_argument("--animate", action="store_true",
                     help="also write the formation as an animation (formation.gif; "
                          "--set plots.animation_format=\"mp4\" for MP4 with ffmpeg)")
    run.add_argument("--in-process", action="store_true",
                     help="run the FMUs in this process instead of a supervised worker process "
                          "(no protection against a crashing or hanging FMU)")
    run.add_argument("--real-time", nargs="?", const=1.0, type=_pace, default=None,
                     metavar="FACTOR", help="pace the run: simulated time advances at FACTOR x "
                     "wall-clock time (default 1; shorthand for --set simulation.real_time=F)")
    chk = sub.add_parser("check", help="setup checks only (no step is taken)")
    _scenario_args(chk)
    chk.add_argument("-q", "--quiet", action="store_true", help="print only problems")
    b = sub.add_parser("build", help="build the built-in FMUs into ./build")
    b.add_argument("names", nargs="*", help="FMUs to build (default: all)")
    b.add_argument("--force", action="store_true", help="rebuild even if up to date")
    b.add_argument("--out", default=None, metavar="DIR",
                   help="folder to write the FMUs into (default: ./build of the current folder)")
    sub.add_parser("scenarios", help="list the shipped scenario files")
    ini = sub.add_parser("init", help="copy the shipped scenarios and a README into DIR")
    ini.add_argument("dir", metavar="DIR", help="folder to create (refused if it holds scenarios)")
    sub.add_parser("schema", help="print the JSON Schema of scenario files (TOML editors)")
    b.add_argument("--platforms", default=None, metavar="LIST",
                   help="binary platforms of the native FMUs, e.g. linux64,win64 (default: this "
                        "machine's platform only; win64 needs mingw-w64)")
    for name in LAZY:
        sub.add_parser(name, help=LAZY_HELP[name], add_help=False)
    fmt = top._get_formatter()
    fmt.start_section(f"run options ({PROG} run --help)")
    fmt.add_arguments([a for a in run._actions if a.option_strings and a.dest != "help"])
    fmt.end_section()
    from .fmus.sources import spec_path

    top.epilog = (fmt.format_help().strip("\n") + "\n\n" + EXAMPLES + "\n"
                  + SPEC_LINE.format(spec_path()) + "\n")
    return top


def _err(text):
    print(f"error: {text}", file=sys.stderr)


def _warn(text):
    print(text if text.startswith("warning:") else f"warning: {text}", file=sys.stderr)


def _run_log(quiet):
    """Messages of a run: warnings always, ``progress:`` lines (post-processing) unless quiet."""
    def log(text=""):
        text = str(text)
        if text.startswith("progress: "):
            if not quiet:
                print(text, file=sys.stderr, flush=True)
            return
        _warn(text)
    return log


def _warn_all(warnings):
    """Setup warnings, once each (formation blocks repeat them), the first MAX_WARNINGS_SHOWN
    and then a count (all of them are in metadata.json)."""
    from .limits import summarize

    for w in summarize(dict.fromkeys(warnings)):
        _warn(w)


def _finalize_runs(status, message):
    """The last resort of an unexpected end: no run folder of this process stays 'running'."""
    try:
        from .results.runfolder import finalize_all

        finalize_all(status, message)
    except Exception:
        pass


def _info_log(quiet):
    """Messages of the setup phase (FMU builds); silent with --quiet; 'up to date' dropped."""
    def log(text=""):
        text = str(text)
        if quiet or "up to date" in text:
            return
        print(text, file=sys.stderr)
    return log


def _overrides(args):
    ov = list(args.overrides)
    if args.stop is not None:
        ov.append(f"simulation.stop={args.stop!r}")
    if getattr(args, "real_time", None) is not None:
        ov.append(f"simulation.real_time={args.real_time!r}")
    if getattr(args, "animate", False):
        ov.append("plots.animate=true")
    if getattr(args, "no_plots", False):
        ov.append("plots.enabled=false")
    return ov


def _cmd_check(args) -> int:
    from .execution.run import setup

    system = setup(args.scenario, _overrides(args), log=_info_log(args.quiet))
    _warn_all(system.warnings)
    if not args.quiet:
        sim = system.simulation
        print(f"{args.scenario}: ok -- {len(system.instances)} instances, "
              f"{len(system.connections)} connections, {len(system.signals)} recorded signals")
        print(f"  {sim.algorithm}, t = {sim.start!r} .. {sim.start + sim.n_steps * sim.step!r} s, "
              f"h = {sim.step!r} s ({sim.n_steps} steps), output every {sim.record_every} steps")
        print(f"  order: {' -> '.join(system.order)}")
        for v in system.vehicles:
            print(f"  vehicle {v.name}: plant={v.plant} controller={v.controller} "
                  f"reference={v.reference} disturbance={v.disturbance}")
        for e in system.events:
            print(f"  event t = {e.time!r} s (step {e.step}): {e.action} {e.target}"
                  + ("" if e.value is None else f" {e.value!r}")
                  + (f" over {e.duration!r} s" if e.action == "ramp" else "")
                  + (f" (connection {e.via})" if e.via else ""))
        for k, f in system.fmus.items():
            print(f"  fmu {k}: {f.model_name} ({f.path}, sha256 {f.sha256[:12]})")
    return EXIT_OK


def _cmd_run(args) -> int:
    from .startup import setup_phase

    with setup_phase():     # no garbage collection while importing and setting up (startup.py)
        from .execution.run import run_system, setup

        if args.overwrite and args.out is None:
            _warn("--overwrite has no effect without --out (every run gets a new folder under "
                  "outputs.directory)")
        system = setup(args.scenario, _overrides(args), log=_info_log(args.quiet))
    _warn_all(system.warnings)
    res = run_system(system, out_dir=args.out, overwrite=args.overwrite, quiet=args.quiet,
                     log=_run_log(args.quiet), postprocess=not args.no_postprocess,
                     argv=[PROG] + list(getattr(args, "_argv", [])),
                     isolate=not args.in_process)
    sim = system.simulation
    done = res.steps_done * sim.step
    speed = done / res.wall_time if res.wall_time > 0 else float("inf")
    if res.status != "ok":
        print(f"{PROG}: run {res.status}: {res.message}", file=sys.stderr)
    if not args.quiet:
        summary = Path(res.run_dir) / "summary.txt" if res.run_dir else None
        if res.ok and summary is not None and summary.is_file():
            print(summary.read_text().rstrip())
        print(f"run folder: {res.run_dir}")
        print(f"status: {res.status}" + ("" if res.ok else f" ({res.message})"))
        print(f"wall time: {res.wall_time:.3f} s; simulated {done:.6g} s "
              f"({speed:.3g} simulated s per wall s)")
        _print_run_extras(res.run_dir)
    return res.exit_code


def _print_run_extras(run_dir) -> None:
    """Summary lines of scenario events and real-time pacing (from status.json)."""
    if not run_dir:
        return
    try:
        import json

        st = json.loads((Path(run_dir) / "status.json").read_text())
    except (OSError, ValueError):
        return
    if "events_applied" in st:
        print(f"events: {st['events_applied']} applied ({Path(run_dir) / st['events_file']})")
    from .execution.pacing import summary_line

    line = summary_line(st.get("real_time"))
    if line:
        print(line)


def _cmd_build(args) -> int:
    try:
        from .fmus import build as buildmod

        ensure = buildmod.ensure_built
    except (ImportError, AttributeError) as exc:
        _err(f"pppauv_cosim.fmus.build is not available yet ({exc})")
        return EXIT_SETUP
    known = list(buildmod.BUILTIN_FMUS) + list(getattr(buildmod, "NATIVE_FMUS", ()))
    unknown = [n for n in args.names if n not in known]
    if unknown:
        _err(f"unknown built-in FMU {unknown[0]!r}; known: {', '.join(known)}")
        return EXIT_SETUP
    names = args.names or known
    out = Path(args.out) if args.out else Path.cwd() / "build"
    try:
        paths = ensure(names=names, force=args.force, log=print, out=out,
                       **({"platforms": args.platforms} if args.platforms else {}))
    except (KeyError, RuntimeError) as exc:
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else str(exc)
        _err(" ".join(str(msg).split()))
        return EXIT_FAILED
    from .fmus.platforms import fmu_platforms
    for name, p in (paths or {}).items():
        plats = fmu_platforms(p)
        print(f"{name}: {p}" + (f" ({', '.join(plats)})" if plats else ""))
    return EXIT_OK


def _shipped_scenarios() -> list:
    from .fmus.sources import scenarios_dir

    return sorted(scenarios_dir().glob("*.toml"))


def _description(path: Path) -> str:
    """A scenario's ``description`` key, else its first comment line."""
    import tomllib

    try:
        d = tomllib.loads(path.read_text(encoding="utf-8")).get("description")
    except (OSError, ValueError):
        d = None
    return d if isinstance(d, str) and d.strip() else _first_comment(path)


def _first_comment(path: Path) -> str:
    """The first comment line of a scenario file that is not a command line."""
    for line in path.read_text(encoding="utf-8").splitlines():
        s = line.strip()
        if not s.startswith("#"):
            break
        if s.startswith("#:"):          # an editor directive (#:schema)
            continue
        s = s.lstrip("#").strip()
        if s and not s.startswith("pppauv-cosim") and not s.endswith(":"):
            return s
    return ""


def _cmd_scenarios(args) -> int:
    files = _shipped_scenarios()
    from .fmus.sources import scenarios_dir

    print(f"shipped scenarios ({scenarios_dir()}):")
    import textwrap

    width = max([len(f.name) for f in files] + [10]) + 3
    for f in files:
        lines = textwrap.wrap(_description(f), max(40, 100 - width)) or [""]
        print(f"  {f.name:<{width - 2}}{lines[0]}")
        for ln in lines[1:]:
            print(" " * width + ln)
    print(f"copy them with `{PROG} init DIR`, run one with `{PROG} DIR/formation.toml`")
    return EXIT_OK


def _cmd_init(args) -> int:
    import shutil

    from .fmus.sources import scenarios_dir

    dest = Path(args.dir)
    files = _shipped_scenarios()
    clash = [f.name for f in files if (dest / f.name).exists()]
    if clash:
        _err(f"{dest}: {clash[0]} exists already; choose an empty or new folder")
        return EXIT_SETUP
    try:
        dest.mkdir(parents=True, exist_ok=True)
        for f in files:
            shutil.copyfile(f, dest / f.name)
        readme = scenarios_dir() / "README.md"
        if readme.is_file() and not (dest / "README.md").exists():
            shutil.copyfile(readme, dest / "README.md")
        from .setup.schema import SCHEMA_FILE, schema_json

        (dest / SCHEMA_FILE).write_text(schema_json(), encoding="utf-8")   # the #:schema lines
    except OSError as exc:
        _err(f"{dest}: cannot write ({exc.strerror or exc}); choose a writable folder")
        return EXIT_SETUP
    print(f"{len(files)} scenarios copied to {dest}; run `{PROG} {dest / 'formation.toml'}`")
    return EXIT_OK


def _cmd_lazy(name, rest) -> int:
    import importlib

    mod, _, fn = LAZY[name].partition(":")
    try:
        m = importlib.import_module(mod)
    except ModuleNotFoundError as exc:
        if exc.name == mod:
            _err(f"`{PROG} {name}` is not available yet ({mod} is missing)")
            return EXIT_SETUP
        raise
    rc = getattr(m, fn or "main")(list(rest))
    return int(rc or 0)


class _Terminated(KeyboardInterrupt):
    """SIGTERM or SIGHUP outside a run (a run turns them into a clean stop itself)."""


def _terminate(signum, frame):
    raise _Terminated(signal.Signals(signum).name)


def main(argv=None) -> int:
    """Entry point; returns the exit status (never raises for user errors). SIGTERM and SIGHUP
    end it like Ctrl-C (run folders finalized, temporary folders removed, exit 130)."""
    old = {}
    if threading.current_thread() is threading.main_thread():
        for name in ("SIGTERM", "SIGHUP"):
            sig = getattr(signal, name, None)
            if sig is not None and signal.getsignal(sig) in (signal.SIG_DFL, None):
                old[sig] = signal.signal(sig, _terminate)
    try:
        return _main(argv)
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)


def _main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    from .limits import check_environment

    bad = check_environment()
    if bad:
        var, why = bad[0]
        _err(f"environment variable {var}: {why}; unset it or fix the value")
        return EXIT_SETUP
    from .startup import single_threaded_blas

    single_threaded_blas()      # before numpy is imported (startup.py; a user's setting wins)
    if not argv:
        _parser().print_help(sys.stderr)
        return EXIT_SETUP
    if argv[0] not in SUBCOMMANDS and argv[0] not in ("-h", "--help", "-V", "--version"):
        argv = ["run"] + argv
    if argv[0] in LAZY:
        try:
            return _cmd_lazy(argv[0], argv[1:])
        except ScenarioError as exc:
            _err(str(exc))
            return EXIT_SETUP
        except KeyboardInterrupt:
            return EXIT_INTERRUPTED
    try:
        args = _parser().parse_args(argv)
    except SystemExit as exc:
        return int(exc.code) if isinstance(exc.code, int) else EXIT_SETUP
    args._argv = argv
    try:
        if args.command == "check":
            return _cmd_check(args)
        if args.command == "scenarios":
            return _cmd_scenarios(args)
        if args.command == "init":
            return _cmd_init(args)
        if args.command == "build":
            return _cmd_build(args)
        if args.command == "schema":
            from .setup.schema import schema_json

            sys.stdout.write(schema_json())
            return EXIT_OK
        return _cmd_run(args)
    except ScenarioError as exc:
        _err(str(exc))
        return EXIT_SETUP
    except KeyboardInterrupt as exc:
        how = f"interrupted ({exc.args[0]})" if isinstance(exc, _Terminated) and exc.args \
            else "interrupted (Ctrl-C)"
        _finalize_runs("interrupted", how)
        print(f"{PROG}: {how}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:     # the reader of stdout went away (`pppauv-cosim scenarios | head`)
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())   # no second error when Python flushes stdout
        except (OSError, ValueError):
            pass
        return EXIT_OK
    except RecursionError:     # hostile nesting that slipped past the limits
        _finalize_runs("error", "RecursionError: input nested too deeply")
        _err(f"{getattr(args, 'scenario', '')}: input nested too deeply (see the README, "
             "section Limits: MAX_TOML_DEPTH)")
        return EXIT_SETUP
    except Exception as exc:  # a bug: one line, the traceback on request
        text = " ".join(f"{type(exc).__name__}: {exc}".split())
        _finalize_runs("error", f"internal error: {text}")
        if os.environ.get("PPPAUV_DEBUG"):
            raise
        _err(f"internal error: {text} (set PPPAUV_DEBUG=1 for the "
             "traceback; please report it)")
        return EXIT_FAILED


if __name__ == "__main__":  # python -m pppauv_cosim.cli
    sys.exit(main())
