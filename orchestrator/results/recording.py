"""Results folder of one run.

Layout of ``runs/<scenario-stem>-<YYYYmmdd-HHMMSS>[-N]/`` (or ``--out DIR``):

* ``timeseries.csv`` -- header ``time,inst.var,...``; one row per output sample, floats in full
  precision (``repr``). Written incrementally as ``timeseries.partial.csv`` (handed to the OS
  after every row in a worker process, about once a second in-process) and renamed when the run
  ends (ok, failed or interrupted). If the worker process dies, the supervisor cuts the partial
  file after its last complete row and renames it (:func:`recover_partial`). Only when every
  process of the run is killed at once (``kill -9`` of the process group) is the partial file
  left: its complete rows are valid and :func:`read_timeseries` ignores an unterminated last
  line. A file under a final name is always complete.
* ``timeseries.parquet`` -- if ``outputs.format = "parquet"`` (needs pyarrow), written at the end.
* ``metadata.json`` -- resolved scenario, FMU sha256 checksums, package versions, seed, wall time,
  python/platform.
* ``status.json`` -- ``running`` while the run goes on, then ``ok`` | ``failed`` | ``interrupted``
  with message, instance, variable, time and steps done.
* ``fmu_messages.log`` -- messages the FMUs logged (only if they logged any);
  ``fmu_output.log`` -- what they wrote to stdout/stderr in a worker process (only if any).
* ``.pppauv-run`` -- the marker of a folder this tool made (one line with a format tag;
  ``--overwrite`` empties nothing else, :mod:`pppauv_cosim.results.runlock`);
  ``.pppauv-run.lock`` -- the run's exclusive lock (:mod:`pppauv_cosim.results.runlock`);
  ``.status.reserve`` -- room for the final status while the run goes on
  (:mod:`pppauv_cosim.results.runfolder`).

JSON files are written atomically (temporary ``.NAME.PID.tmp`` + fsync + ``os.replace``): a
reader sees the old or the new content, never a part. :data:`FSYNC` false (a campaign's run
process: the campaign's own record of the run is fsynced) keeps the atomic rename and leaves
the flush to disk to the kernel.
"""
from __future__ import annotations

import csv
import io
import json
import math
import os
import time
from datetime import datetime
from pathlib import Path

import numpy as np

from ..errors import ScenarioError
from . import runlock

PARTIAL_NAME = "timeseries.partial.csv"
CSV_NAME = "timeseries.csv"
PARQUET_NAME = "timeseries.parquet"


# ----------------------------------------------------------------------------------------------
# folder


#: fsync the JSON files and the time series before their rename (see the module docstring)
FSYNC = True


def make_run_dir(directory, stem: str, out=None, overwrite: bool = False) -> Path:
    """Create the run folder and take its lock (:func:`pppauv_cosim.results.runlock.claim`;
    released by :func:`~pppauv_cosim.results.runlock.release`). ``out``: exact folder (refused
    if it exists and is not empty, unless ``overwrite`` and this tool made it; refused
    if another run holds it). Else a fresh ``directory/<stem>-<YYYYmmdd-HHMMSS>[-N]`` -- an
    existing folder is never reused."""
    if out is not None:
        try:
            return _make_out_dir(Path(out), overwrite)
        except ScenarioError:
            raise
        except (OSError, ValueError) as exc:
            raise ScenarioError(f"cannot use '{out}': {getattr(exc, 'strerror', None) or exc}",
                                file="--out", hint="pick a writable folder") from None
    base = Path(directory)
    try:
        base.mkdir(parents=True, exist_ok=True)
    except (OSError, ValueError) as exc:
        raise ScenarioError(f"cannot create '{base}': {getattr(exc, 'strerror', None) or exc}",
                            key="outputs.directory", hint="pick a writable folder") from None
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    name = f"{stem}-{stamp}"
    n = 1
    while True:
        p = base / (name if n == 1 else f"{name}-{n}")
        try:
            p.mkdir(exist_ok=False)
            runlock.claim(p, label="outputs.directory")
            try:
                runlock.write_marker(p)
            except BaseException:
                runlock.release(p)
                raise
            return p
        except FileExistsError:
            n += 1
        except OSError as exc:
            raise ScenarioError(f"cannot create '{p}': {exc.strerror or exc}",
                                key="outputs.directory", hint="pick a writable folder") from None


def _found(entries) -> str:
    """``a, b/, c and 4 more`` (a folder with a trailing slash)."""
    names = sorted(e.name + ("/" if e.is_dir() and not e.is_symlink() else "") for e in entries)
    text = ", ".join(names[:6])
    return text + (f" and {len(names) - 6} more" if len(names) > 6 else "")


def _contents(p: Path) -> list:
    return [e for e in p.iterdir() if e.name not in (runlock.LOCK_NAME, runlock.MARKER_NAME)]


def _make_out_dir(p: Path, overwrite: bool) -> Path:
    """``--out DIR`` (also a symlink to a folder): refused if it exists and holds anything,
    unless ``overwrite`` and this tool made it (its marker, :func:`runlock.marker_problem`);
    refused if another run holds it (its lock, :mod:`pppauv_cosim.results.runlock`, taken
    before anything is deleted). Nothing is written into a refused folder."""
    if p.exists() and not p.is_dir():
        raise ScenarioError(f"'{p}' exists and is not a folder", file="--out",
                            hint="pick another folder")
    lock = p / runlock.LOCK_NAME
    if lock.is_symlink():
        raise ScenarioError(f"'{lock}' is a symbolic link", file="--out",
                            hint="refusing to use it; pick another folder")

    def check(entries):
        if not entries:
            return
        if not overwrite:
            raise ScenarioError(f"'{p}' exists and is not empty", file="--out",
                                hint="pick another folder or add --overwrite")
        why = runlock.marker_problem(p)
        if why is not None:
            raise ScenarioError(f"'{p}' is not a pppauv-cosim run folder ({why}); it holds "
                                f"{_found(entries)}", file="--out",
                                hint="refusing to delete it; pick another folder")

    if p.is_dir() and not runlock.is_run_folder(p):
        check(_contents(p))          # before a lock file is written into a folder not ours
    p.mkdir(parents=True, exist_ok=True)
    runlock.claim(p)
    try:
        entries = _contents(p)
        check(entries)               # again under the lock: it may have changed meanwhile
        import shutil

        for e in entries:            # the folder itself (its lock and marker) stays
            if e.is_dir() and not e.is_symlink():
                shutil.rmtree(e)
            else:
                e.unlink()
        runlock.write_marker(p)
    except BaseException:
        runlock.release(p)
        raise
    return p


# ----------------------------------------------------------------------------------------------
# JSON


def _json_default(o):
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.ndarray,)):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    if isinstance(o, (set, tuple)):
        return list(o)
    return repr(o)


def _clean(o):
    """Non-finite floats -> strings (strict JSON)."""
    if isinstance(o, float) and not math.isfinite(o):
        return repr(o)
    if isinstance(o, dict):
        return {str(k): _clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_clean(v) for v in o]
    return o


def write_json_atomic(path: Path, obj) -> None:
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    text = json.dumps(_clean(obj), indent=2, default=_json_default, allow_nan=False)
    try:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text + "\n")
            fh.flush()
            if FSYNC:
                os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def file_sha256(path) -> str:
    import hashlib

    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def read_json(path: Path):
    with open(path, encoding="utf-8") as fh:
        return json.load(fh)


# ----------------------------------------------------------------------------------------------
# time series


class TimeseriesRecorder:
    """Incremental CSV writer plus a bounded, decimated in-memory copy for metrics/plots.

    ``columns``: signal names (without ``time``); ``kinds``: 'R' | 'I' | 'B' per column.
    ``expected_rows``: number of rows the run will write (sizes the in-memory copy).
    ``memory_limit``: bytes for the in-memory copy; beyond it every other row is dropped (the
    in-memory stride doubles; the CSV keeps every row).
    ``flush_seconds``: how often rows are handed to the OS; 0 = after every row (worker
    processes: a crash of the process then loses no recorded row).
    """

    def __init__(self, run_dir: Path, columns: list, kinds: list | None = None,
                 expected_rows: int = 1024, fmt: str = "csv", memory_limit: int = 512 << 20,
                 flush_seconds: float = 1.0):
        self.run_dir = Path(run_dir)
        self.columns = list(columns)
        self.kinds = list(kinds or ["R"] * len(columns))
        self.fmt = fmt
        self.partial = self.run_dir / PARTIAL_NAME
        self.final = self.run_dir / CSV_NAME
        self._fh = open(self.partial, "w", encoding="utf-8", newline="", buffering=1 << 16)
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerow(["time"] + self.columns)
        self._fh.write(buf.getvalue())
        self._fh.flush()
        self.rows = 0
        self.last_time = None
        self._flush_seconds = flush_seconds
        self._last_flush = time.monotonic()
        ncol = len(self.columns) + 1
        cap_by_mem = max(256, memory_limit // (8 * ncol))
        self._cap = int(min(max(expected_rows, 16), cap_by_mem))
        self._mem = np.empty((self._cap, ncol), dtype=np.float64)
        self._mrows = 0
        self._mstride = 1
        self.closed = False
        self.rows_on_disk = None     # set when close() had to cut the file (write error)

    def write(self, t: float, values) -> None:
        """Append one row (``values`` in column order)."""
        self._fh.write(f"{t!r},{','.join(map(repr, values))}\n" if values else f"{t!r}\n")
        self._keep(t, values)
        self._flushed()

    def write_block(self, text: str, block) -> None:
        """Append rows given as their CSV text (what :meth:`write` writes for them, e.g. made by
        the compiled loop, execution/cloop.c) and as a 2-D array (time, values) per row."""
        self._fh.write(text)
        for r in block:
            self._keep(float(r[0]), r[1:])
        self._flushed()

    def _keep(self, t, values) -> None:
        if self.rows % self._mstride == 0:
            if self._mrows == self._cap:
                self._thin()
            if self.rows % self._mstride == 0:
                r = self._mem[self._mrows]
                r[0] = t
                r[1:] = values
                self._mrows += 1
        self.rows += 1
        self.last_time = t

    def _flushed(self) -> None:
        if not self._flush_seconds:
            self._fh.flush()
            return
        now = time.monotonic()
        if now - self._last_flush >= self._flush_seconds:
            self._fh.flush()
            self._last_flush = now

    def _thin(self):
        keep = self._mem[: self._mrows : 2].copy()
        self._mrows = len(keep)
        self._mem[: self._mrows] = keep
        self._mstride *= 2

    def flush(self) -> None:
        if not self.closed:
            self._fh.flush()

    def close(self) -> Path:
        """Flush, fsync and rename to timeseries.csv (complete with respect to what was
        recorded). Returns the final path. If the flush fails (a full disk), the file is cut
        after its last complete row and renamed all the same (``rows_on_disk`` rows), then the
        OSError is raised."""
        if self.closed:
            return self.final
        try:
            self._fh.flush()
        except OSError:      # e.g. the disk is full: keep the complete rows on disk, then raise
            try:
                self._fh.close()
            except OSError:
                pass
            _, self.rows_on_disk = recover_partial(self.run_dir)
            self.closed = True
            raise
        try:
            if FSYNC:
                os.fsync(self._fh.fileno())
        except OSError:
            pass
        self._fh.close()
        os.replace(self.partial, self.final)
        self.closed = True
        return self.final

    @property
    def memory_stride(self) -> int:
        """Every how many recorded rows the in-memory copy keeps one."""
        return self._mstride

    def series(self) -> dict:
        """{'time': ndarray, 'inst.var': ndarray, ...} of the in-memory (decimated) copy."""
        m = self._mem[: self._mrows]
        out = {"time": m[:, 0].copy()}
        for j, name in enumerate(self.columns):
            out[name] = m[:, j + 1].copy()
        return out

    def write_parquet(self) -> Path | None:
        """Convert the final CSV to Parquet (streaming). Returns the path, or raises ImportError
        if pyarrow is missing."""
        import pyarrow as pa
        import pyarrow.csv as pacsv
        import pyarrow.parquet as pq

        types = {"time": pa.float64()}
        for name, k in zip(self.columns, self.kinds):
            types[name] = pa.float64() if k == "R" else pa.int64()
        tmp = self.run_dir / f".{PARQUET_NAME}.tmp"
        reader = pacsv.open_csv(self.final, convert_options=pacsv.ConvertOptions(column_types=types),
                                read_options=pacsv.ReadOptions(block_size=1 << 24))
        writer = None
        try:
            for batch in reader:
                if writer is None:
                    writer = pq.ParquetWriter(tmp, batch.schema)
                writer.write_batch(batch)
            if writer is None:
                schema = pa.schema([(n, t) for n, t in types.items()])
                writer = pq.ParquetWriter(tmp, schema)
        finally:
            if writer is not None:
                writer.close()
        final = self.run_dir / PARQUET_NAME
        os.replace(tmp, final)
        return final


def recover_partial(run_dir) -> tuple:
    """After the process writing ``timeseries.partial.csv`` died: cut the file after its last
    complete row (a row ends with a newline and has every column) and rename it to
    ``timeseries.csv``. Returns ``(path or None, rows)``; ``(timeseries.csv, rows)`` if the run had
    already renamed it, ``(None, 0)`` if neither exists."""
    run_dir = Path(run_dir)
    final, part = run_dir / CSV_NAME, run_dir / PARTIAL_NAME
    if not part.exists():
        if final.exists():
            with open(final, "rb") as fh:
                return final, max(0, sum(1 for _ in fh) - 1)
        return None, 0
    with open(part, "r+b") as fh:
        data = fh.read()
        end = data.rfind(b"\n") + 1            # drop an unterminated fragment
        lines = data[:end].split(b"\n")[:-1]
        ncol = len(next(csv.reader([lines[0].decode("utf-8", "replace")]))) if lines else 0
        while len(lines) > 1 and lines[-1].count(b",") + 1 != ncol:   # defensive
            end -= len(lines.pop()) + 1
        if end != len(data):
            fh.truncate(end)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(part, final)
    return final, max(0, len(lines) - 1)


def read_timeseries(path) -> dict:
    """Read a timeseries.csv back into {'time': ndarray, name: ndarray} (tests, tools)."""
    path = Path(path)
    if path.is_dir():
        path = path / CSV_NAME if (path / CSV_NAME).exists() else path / PARTIAL_NAME
    with open(path, encoding="utf-8", newline="") as fh:
        header = next(csv.reader([fh.readline()]))
        # an unterminated last line (a partial file of a killed run) is not a row
        rows = [line.rstrip("\n").split(",") for line in fh if line.endswith("\n") and line.strip()]
    good = [r for r in rows if len(r) == len(header)]
    arr = np.array([[float(x) for x in r] for r in good], dtype=np.float64).reshape(-1, len(header))
    return {name: arr[:, j] for j, name in enumerate(header)}
