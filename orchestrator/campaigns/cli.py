"""Campaigns: ``pppauv-cosim sweep`` -- the command line over :func:`run_campaign`.

May import: errors, campaigns.*."""
from __future__ import annotations

import argparse
import sys

from ..errors import EXIT_INTERRUPTED, EXIT_OK, EXIT_SETUP, ScenarioError

from .engine import default_workers, run_campaign
from .folders import _freeze_fmus, _lock, _prepare_folder, _write_manifest, load_campaign
from .plots import make_plots
from .spec import PROG
from .tables import aggregate, summarize, write_results
from .worker import run_one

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
                epilog=sys.modules[__package__].__doc__.split("Runs:")[0].split(
                    "Schema (every key optional)::")[1])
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
            print("usage: python -m pppauv_cosim.campaigns --run-one REQUEST.json", file=sys.stderr)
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


if __name__ == "__main__":  # python -m pppauv_cosim.campaigns.cli
    sys.exit(main())
