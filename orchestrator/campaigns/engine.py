"""Campaigns: execution on Dask -- a ``LocalCluster`` by default or ``--scheduler``; one task per run,
progress, resume, interruption; :func:`run_campaign` (the public API).

May import: campaigns.{spec,folders,worker,tables,plots}, results.report; dask.distributed (lazily)."""
from __future__ import annotations

import os
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from ..errors import ScenarioError

from .folders import Campaign, _freeze_fmus, _lock, _prepare_folder, _task, _write_manifest, load_campaign, read_record
from .plots import make_plots
from .spec import FINISHED, RECORD, ROOT
from .tables import aggregate, summarize, write_results
from .worker import _base_record, execute_run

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
    # worker processes import pppauv_cosim.campaigns: make the source tree importable for them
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
        try:
            from ..results.report import write_campaign_report

            write_campaign_report(c.folder, rows)
        except Exception as exc:  # nor does the report
            emit(f"warning: report.html failed: {type(exc).__name__}: {exc}")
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

    from ..results.recording import write_json_atomic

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
