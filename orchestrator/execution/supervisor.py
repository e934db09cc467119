"""Worker-process execution: the FMUs run in a forked worker, this process supervises it.

Why: an FMU runs native code (and pythonfmu FMUs run Python inside the host's interpreter). A
segfault, an ``os._exit`` or a SIGKILL inside an FMU ends the process it runs in, an endless loop
inside ``fmi2DoStep`` cannot be interrupted from the same process, and a Python exception inside
a pythonfmu model can corrupt the interpreter for later FMU loads. So the CLI (and
``run_scenario(..., isolate=True)``) forks a worker after the setup phase and stays out of the
FMUs itself.

Design:

* **fork after setup**: the supervisor has loaded and checked the scenario, created the run
  folder, written ``metadata.json`` and a ``running`` ``status.json`` and extracted the FMUs (the
  extracted folder is cleaned up by the supervisor, also after a crash). ``os.fork`` costs a few
  milliseconds; the worker needs no re-import and no second setup.
* **heartbeat**: a 16-double array in an anonymous shared ``mmap`` (see ``HB_*`` in
  :mod:`pppauv_cosim.execution.master`): phase (instantiate, initialization, run, ...), the macro step
  being executed, its time, the index of the instance being called, the rows recorded, and a
  stop-request word written by the supervisor (interrupt / run timeout). Writing it costs the
  worker a few ctypes stores per instance and step.
* **pipe**: the worker sends JSON lines -- messages to print (``emit``) and its final summary;
  EOF on the pipe wakes the supervisor at once when the worker ends.
* **watching** (every ``poll`` seconds): ``simulation.memory_limit`` -- the worker's resident
  memory is over it (:mod:`pppauv_cosim.execution.memory`): the worker is killed;
  ``simulation.step_timeout`` -- the macro step counter
  (or, before the loop, the phase/instance pair) has not moved for that long: the worker is
  killed (SIGKILL); ``simulation.timeout`` -- a stop request first (the worker stops cleanly at
  the next macro step and writes its results itself), SIGKILL after ``grace`` seconds if it is
  stuck; Ctrl-C / SIGTERM to the supervisor -- the same (a second Ctrl-C kills at once). The
  worker is in its own session (terminal signals reach only the supervisor) and gets
  SIGTERM if the supervisor dies (Linux ``PR_SET_PDEATHSIG``; elsewhere a watchdog thread).
* **descendants** (:mod:`pppauv_cosim.execution.reaper`): processes an FMU starts end with the
  run -- the worker ends its process tree before it exits, the supervisor kills the tree with
  the worker and then whatever is left in the worker's session; the supervisor never waits on
  the pipe (a descendant may hold it), only on the worker's exit.
* **after a death or a kill**: ``timeseries.partial.csv`` (the worker hands every row to the OS
  at once) is cut after its last complete row and renamed to ``timeseries.csv``; ``status.json``
  is written atomically naming the block (instance and model), the phase, the macro step and
  time, and how it ended (``kind`` = ``worker_died`` with the signal or exit code, ``step_timeout``,
  ``timeout`` or ``interrupted``), with the FMU's last log lines.
* **FMU output**: what the FMUs write to stdout/stderr in the worker goes to ``fmu_output.log``
  in the run folder (lines tagged with the instance being called, bounded by
  ``MAX_FMU_OUTPUT_BYTES``), never to the command's own output.
* if the worker finished the run (final ``status.json``) and died later -- e.g. in
  ``fmi2FreeInstance`` or a plot -- the results stand; ``status.json`` gets ``worker_exit``.
"""
from __future__ import annotations

import json
import mmap
import os
import select
import signal
import sys
import threading
import time
from collections.abc import Mapping
from pathlib import Path

from ..errors import RunFailure
from .heartbeat import SignalScope

CRASH_LOG = "worker_crash.log"   # Python stack of a worker killed by SIGSEGV/SIGABRT/... (faulthandler)
_CRASH_TMP = ".worker_crash.log"  # written by the worker; renamed by the supervisor if not empty
EXIT_INTERNAL = 70     # the worker caught an internal error (reported in its summary)
EXIT_ORPHAN = 71       # the worker ended itself after its supervisor died
GRACE = 2.0            # seconds between a stop request and SIGKILL
_PUMP = None           # the worker's thread copying FMU stdout/stderr into the run folder


def available() -> bool:
    """Whether worker-process execution is possible here (POSIX fork)."""
    return hasattr(os, "fork") and sys.platform != "win32"


def signal_name(num: int) -> str:
    try:
        return signal.Signals(num).name
    except ValueError:
        return f"signal {num}"


def _describe_signal(num: int) -> str:
    name = signal_name(num)
    try:
        text = signal.strsignal(num)
    except (ValueError, AttributeError):
        text = None
    return f"{name} ({text.lower()})" if text and text.lower() != name.lower() else name


class LazySeries(Mapping):
    """``{'time': ndarray, 'inst.var': ndarray}`` read from the run's timeseries.csv on first use
    (a supervised run's results live in the worker's files, not in this process's memory)."""

    def __init__(self, run_dir):
        self._dir = Path(run_dir)
        self._data = None

    def _load(self):
        if self._data is None:
            from ..results.recording import CSV_NAME, PARTIAL_NAME, read_timeseries

            d = self._dir
            if (d / CSV_NAME).exists() or (d / PARTIAL_NAME).exists():
                self._data = read_timeseries(d)
            else:
                self._data = {}
        return self._data

    def __getitem__(self, key):
        return self._load()[key]

    def __iter__(self):
        return iter(self._load())

    def __len__(self):
        return len(self._load())


# ----------------------------------------------------------------------------------------------
# worker side


def _send(fd, obj) -> None:
    data = (json.dumps(obj, default=str) + "\n").encode("utf-8", "replace")
    try:
        while data:
            n = os.write(fd, data)
            data = data[n:]
    except OSError:
        pass   # the supervisor is gone


def _arm_parent_death(ppid, beat, on_orphan=None, grace: float = GRACE) -> None:
    """SIGTERM (a clean stop) when the supervisor dies; a watchdog thread sees the supervisor
    gone too (also where the signal cannot be asked for) and, if the simulation does not move
    on for ``grace`` seconds after that (e.g. stuck in an FMU call, where no signal handler
    runs), calls ``on_orphan`` -- which writes the run's final files -- and ends the worker."""
    from .heartbeat import (HB_INST, HB_PHASE, HB_STEP, HB_STOP, HB_STOP_SIG, PHASES,
                            STOP_SIGNAL, parent_death_signal)

    parent_death_signal(signal.SIGTERM)
    run_code = PHASES.index("run")

    def key():
        return (int(beat[HB_PHASE]), int(beat[HB_STEP]), int(beat[HB_INST]))

    def watch():
        gone = False
        last, still = None, 0
        tick = 0.1
        while True:
            time.sleep(tick if gone else 0.25)
            if not gone:
                if os.getppid() == ppid:
                    continue
                gone = True
                if not beat[HB_STOP]:
                    beat[HB_STOP_SIG] = int(signal.SIGTERM)
                    beat[HB_STOP] = STOP_SIGNAL
            if int(beat[HB_PHASE]) > run_code:
                return           # the worker is writing the results itself
            k = key()
            last, still = (k, 0) if k != last else (last, still + 1)
            # counted in polls, not clock time: a stopped (SIGSTOP) worker gets its chance again
            if still * tick > grace:
                try:
                    if on_orphan is not None:
                        on_orphan()
                finally:
                    os._exit(EXIT_ORPHAN)

    threading.Thread(target=watch, daemon=True, name="pppauv-parent-watch").start()
    if os.getppid() != ppid:    # died before prctl took effect
        beat[HB_STOP_SIG] = int(signal.SIGTERM)
        beat[HB_STOP] = STOP_SIGNAL


def _orphan_finish(system, run_dir, meta, beat, wall0):
    """The worker's own last word when its supervisor died and the run is stuck: the partial
    time series cut and renamed, ``status.json`` ``interrupted`` naming the block and time."""
    from . import heartbeat as HB

    snapshot = {k: beat[i] for k, i in (("phase", HB.HB_PHASE), ("step", HB.HB_STEP),
                                        ("time", HB.HB_TIME), ("inst", HB.HB_INST),
                                        ("rows", HB.HB_ROWS))}
    text = (f"interrupted: the supervising process ended and the worker did not stop within "
            f"{GRACE} s")
    killed = ("interrupted", {"signal": "SIGTERM", "supervisor_died": True}, text)
    _finish(system, run_dir, meta, EXIT_ORPHAN << 8, killed, snapshot, [],
            time.perf_counter() - wall0, os.getpid())


def _worker(system, run_dir, meta, beat, wfd, postprocess, ppid, execute) -> int:
    from . import heartbeat as HB
    from .heartbeat import HB_PID

    try:
        os.setsid()          # terminal signals go to the supervisor only; the session is the run's
    except OSError:
        try:
            os.setpgid(0, 0)
        except OSError:
            pass
    from .reaper import become_subreaper

    become_subreaper()       # an FMU's orphaned children stay in this process's tree
    signal.signal(signal.SIGINT, signal.SIG_IGN)   # interrupts come through the heartbeat
    from .heartbeat import HB_STOP, HB_STOP_SIG, STOP_SIGNAL

    def on_term(signum, frame):   # until execute() installs its own: a clean stop
        beat[HB_STOP_SIG] = signum
        beat[HB_STOP] = STOP_SIGNAL

    for sig in HB.STOP_SIGNALS:
        if sig != signal.SIGINT:
            signal.signal(sig, on_term)
    crash = _crash_log(run_dir)
    beat[HB_PID] = os.getpid()
    global _PUMP
    try:
        _PUMP = _capture_output(run_dir, beat, list(system.order))
    except OSError:
        _PUMP = None
    wall0 = time.perf_counter()
    _arm_parent_death(ppid, beat, lambda: _orphan_finish(system, run_dir, meta, beat, wall0))
    try:    # for operators and tests: which process runs the FMUs (only the worker writes now)
        from ..results.recording import read_json, write_json_atomic

        st0 = read_json(Path(run_dir) / "status.json")
        st0["worker_pid"] = os.getpid()
        write_json_atomic(Path(run_dir) / "status.json", st0)
    except Exception:
        pass
    res = execute(system, run_dir, meta, emit=lambda msg="": _send(wfd, {"emit": str(msg)}),
                  postprocess=postprocess, beat=beat, flush_seconds=0.0,
                  signals=tuple(x for x in HB.STOP_SIGNALS if x != signal.SIGINT))
    _send(wfd, {"result": {"status": res.status, "message": res.message,
                           "steps_done": res.steps_done, "wall_time": res.wall_time,
                           "warnings": list(res.warnings)}})
    if crash is not None:
        try:
            import faulthandler

            faulthandler.disable()
            crash.close()
            os.unlink(Path(run_dir) / _CRASH_TMP)
        except Exception:
            pass
    return res.exit_code


OUTPUT_LOG = "fmu_output.log"  # what the FMUs write to stdout/stderr in the worker


def _capture_output(run_dir, beat, order):
    """The worker's stdout and stderr (only FMUs write there) into ``fmu_output.log``: each line
    prefixed with the instance being called when it was read (``-`` between calls), up to
    ``MAX_FMU_OUTPUT_BYTES`` (then one note; the rest is read and dropped, so a writer never
    blocks). Returns the pump thread."""
    from .. import limits
    from .heartbeat import HB_INST

    r, w = os.pipe()
    os.dup2(w, 1)
    os.dup2(w, 2)
    os.close(w)
    cap = limits.get("MAX_FMU_OUTPUT_BYTES")
    path = Path(run_dir) / OUTPUT_LOG
    state = {"fh": None, "bytes": 0, "dropped": 0}

    def put(data: bytes) -> None:
        if state["dropped"] or (cap and state["bytes"] + len(data) > cap):
            if not state["dropped"]:
                put_raw(f"[pppauv-cosim] {OUTPUT_LOG} truncated here after {state['bytes']} "
                        f"bytes ({limits.describe('MAX_FMU_OUTPUT_BYTES')})\n".encode())
            state["dropped"] += len(data)
            return
        put_raw(data)
        state["bytes"] += len(data)

    def put_raw(data: bytes) -> None:
        try:
            if state["fh"] is None:
                state["fh"] = open(path, "ab", buffering=0)
            state["fh"].write(data)
        except OSError:
            state["dropped"] += len(data)

    def pump():
        pending = b""
        while True:
            try:
                chunk = os.read(r, 1 << 16)
            except InterruptedError:
                continue
            except OSError:
                break
            if not chunk:
                break
            idx = int(beat[HB_INST])
            tag = (order[idx] if 0 <= idx < len(order) else "-").encode("utf-8", "replace")
            lines = (pending + chunk).split(b"\n")
            pending = lines.pop()
            if len(pending) > 65536:       # a very long line: written in pieces
                lines.append(pending)
                pending = b""
            if lines:
                put(b"".join(tag + b": " + ln + b"\n" for ln in lines))
        if pending:
            put(b"-: " + pending + b"\n")
        if state["fh"] is not None:
            try:
                state["fh"].close()
            except OSError:
                pass
        os.close(r)

    t = threading.Thread(target=pump, daemon=True, name="pppauv-fmu-output")
    t.start()
    return t


def _end_capture(thread) -> None:
    """Close this process's stdout/stderr (the pump then reads to the end) and let it finish."""
    if thread is None:
        return
    try:
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, 1)
        os.dup2(null, 2)
        os.close(null)
    except OSError:
        return
    thread.join(2.0)


def _crash_log(run_dir):
    """faulthandler into the run folder (not the terminal): the Python stack of a fatal signal
    in an FMU is kept as worker_crash.log and named in status.json."""
    try:
        import faulthandler

        fh = open(Path(run_dir) / _CRASH_TMP, "w", encoding="utf-8")
        faulthandler.enable(file=fh, all_threads=False)
        return fh
    except Exception:
        return None


def _worker_main(system, run_dir, meta, beat, rfd, wfd, postprocess, ppid, execute):
    code = EXIT_INTERNAL
    try:
        os.close(rfd)
        code = _worker(system, run_dir, meta, beat, wfd, postprocess, ppid, execute)
    except BaseException as exc:   # noqa: BLE001 - reported to the supervisor, never a traceback
        import traceback

        _send(wfd, {"internal": f"{type(exc).__name__}: {' '.join(str(exc).split())}",
                    "traceback": traceback.format_exc()})
        code = EXIT_INTERNAL
    finally:
        for f in (sys.stdout, sys.stderr):
            try:
                f.flush()
            except Exception:
                pass
        try:                 # what the FMUs started ends with the run
            from .reaper import kill_tree, reap

            kill_tree(os.getpid())
            reap()
            _end_capture(_PUMP)
        except BaseException:
            pass
        os._exit(code)   # no interpreter finalization (pythonfmu: use-after-free at exit)


# ----------------------------------------------------------------------------------------------
# supervisor side


class _Output:
    """The supervisor's terminal output (worker messages, the progress bar or lines) written by a
    thread of its own from a bounded queue: a terminal or pipe that nobody reads blocks that
    thread, never the watch loop (a full queue drops what does not fit, counted)."""

    def __init__(self, size: int = 1000):
        import queue

        self.q = queue.Queue(maxsize=size)
        self.dropped = 0
        self.t = threading.Thread(target=self._run, daemon=True, name="pppauv-output")
        self.t.start()

    def _run(self):
        while True:
            item = self.q.get()
            if item is None:
                return
            fn, args = item
            try:
                fn(*args)
            except Exception:
                pass

    def post(self, fn, *args) -> None:
        import queue

        try:
            self.q.put_nowait((fn, args))
        except queue.Full:
            self.dropped += 1

    def close(self, timeout: float = 1.0) -> bool:
        """Let the thread write what is queued (up to ``timeout`` s); whether it finished."""
        import queue

        try:
            self.q.put(None, timeout=timeout)
        except queue.Full:
            return False
        self.t.join(timeout)
        return not self.t.is_alive()


class _Signals(SignalScope):
    """SIGINT/SIGTERM/SIGHUP to the supervisor: counted, handled by the watch loop."""

    def __init__(self):
        super().__init__()
        self.count = 0
        self.last = None

    def _handler(self, signum, frame):
        self.count += 1
        self.last = signum


def run_supervised(system, run_dir: Path, meta: dict, *, execute, emit=None, postprocess=True,
                   show_bar=False, grace: float = GRACE, poll: float = 0.05, show_text=False,
                   early=None):
    """Run ``system`` in a forked worker (see the module docstring); returns a RunResult.

    ``execute`` is :func:`pppauv_cosim.execution.run.execute` (passed in, so this module does not
    import the run layer); ``early``: the heartbeat of the signal handler that was in place
    before (a stop signal it caught is handled as one that arrives now)."""
    from . import heartbeat as HB, memory, reaper, slots as S

    emit = emit or (lambda msg="": None)
    sim = system.simulation
    for f in system.fmus.values():     # extract here: the folder outlives a crashed worker
        S.extracted_dir(f)
    mm = mmap.mmap(-1, mmap.PAGESIZE)
    beat = HB.new_heartbeat(mm)
    rfd, wfd = os.pipe()
    for f in (sys.stdout, sys.stderr):
        try:
            f.flush()
        except Exception:
            pass
    # the handlers are in place before the fork: no signal is lost in between (the worker
    # replaces them: SIGINT ignored, SIGTERM a clean stop)
    with _Signals() as sigs:
        if early is not None and early[HB.HB_STOP]:
            sigs.count, sigs.last = 1, int(early[HB.HB_STOP_SIG]) or int(signal.SIGTERM)
        wall0 = time.perf_counter()
        ppid = os.getpid()
        pid = os.fork()
        if pid == 0:   # pragma: no cover - the worker (coverage does not follow os._exit)
            _worker_main(system, run_dir, meta, beat, rfd, wfd, postprocess, ppid, execute)
        os.close(wfd)
        out = _Output()
        bar = None
        if show_bar:
            try:
                from tqdm import tqdm

                bar = tqdm(total=sim.n_steps, unit="step", file=sys.stderr, mininterval=0.5,
                           dynamic_ncols=True, leave=False, desc=system.scenario.stem)
            except Exception:
                bar = None
        lines = None
        if show_text:       # stderr is not a terminal: a progress line every few seconds
            from .observers import ProgressLines

            lines = ProgressLines(system.scenario.stem, sim.start, sim.step, sim.n_steps)
        mem_limit = memory.limit_bytes(getattr(sim, "memory_limit", None))
        run_code = HB.PHASES.index("run")
        shut_code = HB.PHASES.index("shutdown")
        writing_code = HB.PHASES.index("writing results")
        watched = set(range(HB.PHASES.index("instantiate"), run_code + 1)) | {shut_code}
        buf = bytearray()
        messages = []
        killed = None          # why the supervisor killed the worker: (kind, how, text)
        wstatus = None
        last_key, last_change = None, time.monotonic()
        t_start = last_change
        stop_at, stop_kind = None, None
        handled = 0
        bar_pos = 0

        def handle_lines(final=False):
            nonlocal buf
            while b"\n" in buf:
                line, _, rest = bytes(buf).partition(b"\n")
                buf = bytearray(rest)
                try:
                    obj = json.loads(line.decode("utf-8", "replace"))
                except ValueError:
                    continue
                if "emit" in obj:
                    out.post(emit, obj["emit"])
                else:
                    messages.append(obj)

        reading = True         # until EOF: the worker (or a descendant) may close its end
        try:
            while True:
                try:
                    ready, _, _ = select.select([rfd] if reading else [], [], [], poll)
                except InterruptedError:
                    ready = []
                if ready:
                    chunk = os.read(rfd, 1 << 16)
                    if chunk:
                        buf += chunk
                        handle_lines()
                    else:
                        reading = False
                done_pid, st = os.waitpid(pid, os.WNOHANG)
                if done_pid == pid:
                    wstatus = st
                    break
                now = time.monotonic()
                phase = int(beat[HB.HB_PHASE])
                step = int(beat[HB.HB_STEP])
                key = (phase, step) if phase == run_code else (phase, int(beat[HB.HB_INST]))
                if key != last_key or (phase == run_code and
                                       int(beat[HB.HB_INST]) == HB.INST_PACING):
                    last_key, last_change = key, now     # (waiting for the clock is no hang)
                if bar is not None and step > bar_pos and phase <= run_code:
                    out.post(bar.update, step - bar_pos)
                    bar_pos = step
                if bar is not None and phase > run_code:     # the post-processing lines follow
                    bar.close()
                    bar = None
                if lines is not None and phase == run_code:
                    out.post(lines.update, step)
                if killed is not None:
                    continue
                if sigs.count > handled and phase != writing_code:
                    name = signal_name(sigs.last)
                    if handled == 0 and phase <= run_code:
                        beat[HB.HB_STOP_SIG] = sigs.last
                        beat[HB.HB_STOP] = HB.STOP_INTERRUPT
                        stop_at, stop_kind = now, ("interrupted", {"signal": name})
                        out.post(emit, f"interrupted ({name}): the run stops after the macro "
                                       "step being executed; a second signal kills the worker "
                                       "at once")
                    else:      # a second signal, or one after the results were written
                        killed = ("interrupted", {"signal": name, "forced": True},
                                  f"interrupted ({name}{' twice' if handled else ''}): the "
                                  "worker was killed")
                    handled = sigs.count
                if killed is None and mem_limit:
                    rss = memory.rss_bytes(pid)
                    if rss is not None and rss > mem_limit:
                        killed = ("memory_limit", {"limit_bytes": mem_limit, "rss_bytes": rss,
                                                   "limit": memory.describe(sim.memory_limit)},
                                  None)
                if killed is None and sim.step_timeout and phase in watched \
                        and now - last_change > sim.step_timeout:
                    killed = ("step_timeout", {"limit_s": sim.step_timeout,
                                               "stuck_s": round(now - last_change, 3)}, None)
                if killed is None and sim.timeout and phase <= run_code and stop_at is None \
                        and now - t_start > sim.timeout:
                    beat[HB.HB_STOP] = HB.STOP_TIMEOUT
                    stop_at, stop_kind = now, ("timeout", {"limit_s": sim.timeout})
                if killed is None and stop_at is not None and phase <= run_code \
                        and now - stop_at > grace:
                    kind, how = stop_kind
                    killed = (kind, dict(how, forced=True, grace_s=grace), None)
                if killed is not None:      # the worker and everything it started
                    reaper.kill_tree(pid, include_self=True)
        finally:
            if wstatus is None:        # an exception here: never leave the worker behind
                reaper.kill_tree(pid, include_self=True)
                try:
                    _, wstatus = os.waitpid(pid, 0)
                except ChildProcessError:
                    wstatus = 0
            reaper.kill_session(pid)   # descendants left by a worker that was killed
            try:                       # what the worker wrote before it ended (never waits:
                os.set_blocking(rfd, False)    # a descendant may still hold the pipe)
                while True:
                    chunk = os.read(rfd, 1 << 16)
                    if not chunk:
                        break
                    buf += chunk
            except OSError:
                pass
            os.close(rfd)
    handle_lines()
    if bar is not None:
        out.post(bar.close)
    out.close()                # a blocked terminal: the thread is left to it
    wall = time.perf_counter() - wall0
    snapshot = {k: beat[i] for k, i in (("phase", HB.HB_PHASE), ("step", HB.HB_STEP),
                                        ("time", HB.HB_TIME), ("inst", HB.HB_INST),
                                        ("rows", HB.HB_ROWS))}
    del beat
    mm.close()
    return _finish(system, run_dir, meta, wstatus, killed, snapshot, messages, wall, pid)


def _exit_how(wstatus) -> dict:
    if os.WIFSIGNALED(wstatus):
        num = os.WTERMSIG(wstatus)
        return {"signal": signal_name(num), "signal_number": num}
    if os.WIFEXITED(wstatus):
        return {"exit_code": os.WEXITSTATUS(wstatus)}
    return {"wait_status": wstatus}


def _finish(system, run_dir, meta, wstatus, killed, snap, messages, wall, pid):
    from . import heartbeat as HB, result as R
    from ..results import recording, runfolder

    run_dir = Path(run_dir)
    sim = system.simulation
    result = next((m["result"] for m in messages if "result" in m), None)
    internal = next((m for m in messages if "internal" in m), None)
    how_exit = _exit_how(wstatus)
    try:
        status = recording.read_json(run_dir / "status.json")
    except Exception:
        status = {}
    finished = status.get("status") in runfolder.FINAL
    clean_exit = how_exit.get("exit_code") in (0, 1, 130) and result is not None
    crash = run_dir / _CRASH_TMP
    crash_text = ""
    try:
        if crash.exists():
            crash_text = crash.read_text(encoding="utf-8", errors="replace")
            if crash_text.strip():
                os.replace(crash, run_dir / CRASH_LOG)
            else:
                crash.unlink()
    except OSError:
        pass
    if finished:
        # the worker recorded the run itself; it may have died afterwards (free, plots)
        if not clean_exit or killed is not None:
            phase = HB.PHASES[int(snap["phase"])] if 0 <= snap["phase"] < len(HB.PHASES) else "?"
            note = _ended_text(how_exit) + f" after the run was recorded (during {phase})"
            if killed is not None:
                note += f" by the supervisor ({killed[0]})"
            if internal:
                note += f": internal error {internal['internal']}"
            status["worker_exit"] = dict(how_exit, phase=phase, note=note)
            if crash_text.strip():
                status["crash_log"] = CRASH_LOG
                status["crash_stack"] = _crash_frame(crash_text)
            if status.get("status") == "ok" and phase == "postprocess":
                status.setdefault("postprocess_errors", []).append(note)
            runfolder.write_status(run_dir, status)
        failure = None
        if status["status"] != "ok":
            failure = _failure_from_status(status)
        warnings = list((result or {}).get("warnings") or meta.get("warnings") or
                        system.warnings)
        if "worker_exit" in status and status.get("postprocess_errors"):
            warnings = warnings + [status["worker_exit"]["note"]]
        return R.RunResult(status=status["status"], run_dir=run_dir,
                           series=LazySeries(run_dir), system=system,
                           wall_time=float(status.get("wall_time") or wall),
                           message=status.get("message", ""), failure=failure,
                           steps_done=int(status.get("steps_done") or 0), warnings=warnings)
    # the worker died or was killed during the run: the supervisor writes the results
    path, rows, last_t = recover(run_dir)
    failure = _failure_from_heartbeat(system, snap, killed, how_exit, internal, rows, last_t,
                                      run_dir)
    steps = int(snap["step"]) if snap["phase"] >= HB.PHASES.index("run") else 0
    t_now = sim.start + steps * sim.step
    status = {"status": failure.status, "message": failure.message,
              "time": failure.time, **R.failure_fields(failure),
              "steps_done": steps, "steps_total": sim.n_steps, "sim_time": t_now,
              "rows": rows, "last_row_time": last_t, "wall_time": wall,
              "realtime_factor": ((t_now - sim.start) / wall) if wall > 0 else None,
              "timeseries": recording.CSV_NAME if path is not None else None,
              "timeseries_sha256": recording.file_sha256(path) if path is not None else None,
              "execution": "worker", "pid": os.getpid(),
              "worker_exit": dict(how_exit, pid=pid)}
    if internal is not None:
        status["traceback"] = internal.get("traceback")
    if crash_text.strip():
        status["crash_log"] = CRASH_LOG
        status["crash_stack"] = _crash_frame(crash_text)
    runfolder.write_status(run_dir, status)
    meta["wall_time"] = wall
    meta["warnings"] = list(system.warnings)
    try:
        recording.write_json_atomic(run_dir / "metadata.json", meta)
    except OSError:
        pass             # status.json (written first, with the reserve) says what happened
    return R.RunResult(status=failure.status, run_dir=run_dir, series=LazySeries(run_dir),
                       system=system, wall_time=wall, message=failure.message, failure=failure,
                       steps_done=steps, warnings=list(system.warnings))


def _crash_frame(text: str) -> list:
    """The innermost frames of the crashing thread from a faulthandler dump."""
    lines = text.splitlines()
    try:
        i = next(k for k, ln in enumerate(lines)
                 if ln.startswith(("Current thread", "Stack (most recent call first)")))
    except StopIteration:
        i = 0
    frames = []
    for ln in lines[i + 1:]:
        if not ln.strip().startswith("File "):
            break
        frames.append(ln.strip())
    return frames[:4]


def recover(run_dir):
    """(path, rows, time of the last row) after cutting/renaming the partial time series."""
    from ..results.recording import recover_partial

    path, rows = recover_partial(run_dir)
    last_t = None
    if path is not None and rows:
        with open(path, "rb") as fh:
            fh.seek(0, os.SEEK_END)
            size = fh.tell()
            fh.seek(max(0, size - 65536))
            tail = fh.read().rstrip(b"\n").rsplit(b"\n", 1)[-1]
        try:
            last_t = float(tail.split(b",", 1)[0])
        except ValueError:
            last_t = None
    return path, rows, last_t


def _ended_text(how: dict) -> str:
    if "signal" in how:
        return f"the worker process was killed by signal {_describe_signal(how['signal_number'])}"
    if "exit_code" in how:
        return f"the worker process exited with status {how['exit_code']}"
    return "the worker process ended"


def _fmu_log_tail(run_dir: Path, instance: str | None, n: int = 5) -> list:
    p = run_dir / "fmu_messages.log"
    if instance is None or not p.exists():
        return []
    try:
        with open(p, encoding="utf-8", errors="replace") as fh:
            lines = [ln.rstrip("\n") for ln in fh if ln.startswith(f"{instance}: ")]
    except OSError:
        return []
    return [ln[len(instance) + 2:] for ln in lines[-n:]]


def _failure_from_heartbeat(system, snap, killed, how_exit, internal, rows, last_t, run_dir):
    from . import heartbeat as HB

    sim = system.simulation
    code = int(snap["phase"])
    phase = HB.PHASES[code] if 0 <= code < len(HB.PHASES) else "?"
    idx = int(snap["inst"])
    inst = system.order[idx] if 0 <= idx < len(system.order) else None
    model = system.instances[inst].model_name if inst else None
    in_run = code == HB.PHASES.index("run")
    t = float(snap["time"]) if in_run else sim.start
    step = int(snap["step"]) if in_run else None
    if inst:
        doing = (f"while stepping '{inst}' ({model})" if in_run else
                 f"during {phase} of '{inst}' ({model})")
    else:
        doing = f"during {phase}"
    where = f" in macro step {step} at t = {t!r}" if in_run else f" (t = {t!r})"
    kept = (f"{rows} rows kept (up to t = {last_t!r})" if rows else "no rows recorded")
    log = _fmu_log_tail(run_dir, inst)
    status = "failed"
    if killed is None:
        kind = "worker_died"
        how = dict(how_exit)
        if internal is not None:
            text = f"internal error in the worker: {internal['internal']} {doing}{where}"
            kind, how = "exception", dict(how_exit, exception=internal["internal"])
        else:
            text = f"{_ended_text(how_exit)} {doing}{where}"
    else:
        kind, how, text = killed
        if not how.get("supervisor_died"):
            how = dict(how, killed_by_supervisor="SIGKILL")
        if kind == "step_timeout":
            text = (f"step_timeout: no progress for more than simulation.step_timeout = "
                    f"{how['limit_s']} s of wall time {doing}{where}; the worker was killed")
        elif kind == "memory_limit":
            text = (f"memory_limit: the worker process used {how['rss_bytes'] / (1 << 20):.0f} "
                    f"MiB, more than {how['limit']} {doing}{where}; the worker was killed")
        elif kind == "timeout":
            text = (f"timeout: the run took longer than simulation.timeout = {how['limit_s']} s "
                    f"of wall time and did not stop within {how['grace_s']} s ({doing}{where}); "
                    "the worker was killed")
        elif kind == "interrupted":
            status = "interrupted"
            if text is None:
                text = (f"interrupted ({how.get('signal')}): the worker did not stop within "
                        f"{how.get('grace_s')} s ({doing}{where}) and was killed")
            else:
                text = f"{text} {doing}{where}"
    last = f"; FMU says: {' | '.join(log[-2:])[:400]}" if log and kind == "worker_died" else ""
    return RunFailure(f"{text}; {kept}{last}", status=status, instance=inst, model=model,
                      time=t, kind=kind, phase=HB.PHASE_GROUP.get(phase, phase), how=how,
                      step=step, log=log)


def _failure_from_status(status: dict) -> RunFailure:
    val = status.get("value")
    try:
        val = float(val) if val is not None else None
    except (TypeError, ValueError):
        val = None
    return RunFailure(status.get("message", ""), status=status.get("status", "failed"),
                      instance=status.get("instance"), variable=status.get("variable"),
                      time=status.get("time"), value=val, fmi_status=status.get("fmi_status"),
                      log=status.get("log") or [], kind=status.get("kind"),
                      phase=status.get("phase"), model=status.get("model"),
                      how=status.get("how") or {}, step=status.get("step"))
