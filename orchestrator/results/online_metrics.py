"""Metrics computed online at every macro step by an observer of the master (issue 12 item 4).

The sample-based metrics of :mod:`pppauv_cosim.results.metrics` depend on the recording interval
(``simulation.output_interval``): with 0.1 s PP-IFTSMC's max|U_x| in the §6.2 loop was 3.72, at
0.01 s 5.19 (SPEC §9 [D]: 5.19); settling times and IAE moved too. :class:`OnlineMetrics` reads
the signals after **every** macro step instead, so its numbers do not depend on
``output_interval`` at all (the recording only decides what is written to timeseries.csv).

What it reads per vehicle (the same signals as :func:`metrics.vehicle_signals`):

* tracking error e = (signal feeding the controller's input c) − (signal feeding c_d), with the
  connections' gain and offset, ψ wrapped to (−π, π]; time base: the row time t_k;
* the controller's outputs ``U_c``, ``Ud_hat_c``, ``rho_c``, ``e_c`` (time base t_k − h·rate: a
  controller with direct feedthrough samples at t_k, its outputs are read after doStep);
* τ (the signal feeding the plant's ``tau_*``) and the true disturbance (the signal feeding
  ``dist_*``); the residual Ud − Ûd pairs Ûd_k with U_d(t_k) by delaying the disturbance
  record by the difference of the two lags in macro steps (exact, no interpolation);
* the envelope counters ``violations``, ``margin_exits``, ``rearms`` (totals and per channel,
  SPEC §12.3) at the end and at the edges of every window.

Outputs already read by the master (connected outputs) are taken from its buffers; the others
(the controller's diagnostics) with one ``fmi2GetReal`` per controller and macro step. Values
are gathered into a block of ``chunk`` rows and reduced with numpy per block; the reductions are
exact (max, min, trapezoidal sums carried across blocks), so the result does not depend on
``chunk`` either.

Windows: ``metrics.windows = [[t0, t1], ...]`` [s] adds a row set per window (every metric of
the row restricted to t0 ≤ t ≤ t1; counts are the increments over the window), used e.g. to
measure the response to a scenario event.

Hook: :func:`attach` (called by execution.run.execute) adds the observer to a run; the metrics
hook (``metrics.compute_and_write``) finds it as ``system.online_metrics``.
The compiled master loop (execution.cloop) does not call :meth:`OnlineMetrics.step`: it fills the
same block in C from :meth:`OnlineMetrics.step_tap` and calls :meth:`OnlineMetrics.tap_rows` when
the block is full or at a window edge (:meth:`OnlineMetrics.tap_threshold`); same numbers.

May import: numpy, the standard library, defaults, results.metrics (pure functions). The observer
interface of execution.observers is followed by duck typing (results never imports execution).
"""
from __future__ import annotations

import math

import numpy as np

from ..defaults import check_windows  # noqa: F401,E402 (setup checks it; re-exported)
from .metrics import ud_valid_until  # pure function (no cycle: metrics never imports us)

CHANNELS = ("x", "y", "z", "theta", "psi")
ANGLES = ("theta", "psi")
TAU = dict(zip(CHANNELS, ("tau_X", "tau_Y", "tau_Z", "tau_M", "tau_N")))
COUNTERS = ("violations", "margin_exits", "rearms")
#: the plant's state outputs η, ν (FMU-CONTRACT §1), for the τ-hold term
STATE = ("x", "y", "z", "theta", "psi", "u", "v", "w", "q", "r")

#: values per numpy block of the observer (its rows adapt to the number of signals)
BLOCK_VALUES = 1_000_000

#: metric columns this observer computes (it replaces the sample-based values of these)
ONLINE_COLUMNS = (
    "settling_time", "iae", "max_abs_e", "max_abs_e_after_settling", "max_abs_e_after",
    "max_abs_w", "rho_final", "max_abs_tau", "max_abs_U", "int_U2", "residual_lo", "residual_hi",
    "residual_rms", "sup_Ud_dot", "sup_Ud", "residual_band_after", "sup_Ud_dot_after",
    "sup_Ud_after", "inf_Ud", "inf_Ud_after", "violations", "rearms", "margin_exits", "channel_violations",
    "channel_margin_exits", "channel_rearms",
)


class _Acc:
    """Reductions of one time range [a, b] (row time t for e, τ; controller time for U, w, ρ,
    residual) over C channels, fed block by block."""

    def __init__(self, a, b, ncol, tol, res_from=-math.inf, h=0.0):
        self.a, self.b = a, b
        self.h = h                           # macro step: U is held over it (∫U² = Σ U_k² h)
        self.tol = tol                       # (C,)
        self.res_from = res_from             # residual counted for controller time >= this
        n = ncol
        self.settle = [None] * n             # None: no sample yet; inf: last sample outside
        self.runmax = np.full(n, np.nan)     # max|e| since the settle time
        self.maxe = np.full(n, -np.inf)
        self.iae = np.zeros(n)
        self.last_t = None
        self.last_abs = None
        self.maxU = np.full(n, -np.inf)
        self.u2 = np.zeros(n)
        self.maxtau = np.full(n, -np.inf)
        self.maxw = np.full(n, -np.inf)
        self.rho_last = np.full(n, np.nan)
        self.rlo = np.full(n, np.inf)
        self.rhi = np.full(n, -np.inf)
        self.rss = np.zeros(n)
        self.rn = np.zeros(n)
        self.supd = np.full(n, -np.inf)
        self.supud = np.full(n, -np.inf)
        self.infud = np.full(n, np.inf)

    def feed(self, t, tc, E, U, TAUV, W, RHO, R, RDOT, UDS):
        m = (t >= self.a) & (t <= self.b)
        if np.any(m):
            tt, ae = t[m], np.abs(E[m])
            if self.last_t is not None:
                tt2 = np.concatenate(([self.last_t], tt))
                ae2 = np.vstack((self.last_abs, ae))
            else:
                tt2, ae2 = tt, ae
            if tt2.size >= 2:
                dt = np.diff(tt2)[:, None]
                self.iae += np.sum(0.5 * (ae2[1:] + ae2[:-1]) * dt, axis=0)
            self.last_t, self.last_abs = float(tt[-1]), ae[-1].copy()
            with np.errstate(invalid="ignore"):
                self.maxe = np.fmax(self.maxe, np.max(ae, axis=0))
                inside = ae < self.tol          # NaN: outside
            for j in range(ae.shape[1]):
                bad = np.flatnonzero(~inside[:, j])
                if bad.size:
                    k = bad[-1]
                    if k == tt.size - 1:
                        self.settle[j], self.runmax[j] = math.inf, np.nan
                    else:
                        self.settle[j] = float(tt[k + 1])
                        self.runmax[j] = float(np.max(ae[k + 1:, j]))
                elif self.settle[j] is None or self.settle[j] == math.inf:
                    self.settle[j] = float(tt[0])
                    self.runmax[j] = float(np.max(ae[:, j]))
                else:
                    self.runmax[j] = max(self.runmax[j], float(np.max(ae[:, j])))
            if TAUV is not None:
                self.maxtau = np.fmax(self.maxtau, np.max(np.abs(TAUV[m]), axis=0))
        mc = (tc >= self.a) & (tc <= self.b)
        if np.any(mc):
            self.maxU = np.fmax(self.maxU, np.max(np.abs(U[mc]), axis=0))
            self.u2 += self.h * np.sum(np.where(np.isfinite(U[mc]), U[mc] * U[mc], 0.0), axis=0)
            self.rho_last = RHO[mc][-1].copy()
            self.maxw = np.fmax(self.maxw, np.fmax.reduce(np.abs(W[mc]), axis=0))
            mr = mc & (tc >= self.res_from)
            if R is not None and np.any(mr):
                r = R[mr]
                ok = np.isfinite(r)
                self.rlo = np.fmin(self.rlo, np.min(np.where(ok, r, np.inf), axis=0))
                self.rhi = np.fmax(self.rhi, np.max(np.where(ok, r, -np.inf), axis=0))
                self.rss += np.sum(np.where(ok, r * r, 0.0), axis=0)
                self.rn += np.sum(ok, axis=0)
                self.supud = np.fmax(self.supud, np.max(np.where(ok, np.abs(UDS[mr]), -np.inf),
                                                        axis=0))
                self.infud = np.fmin(self.infud, np.min(np.where(ok, np.abs(UDS[mr]), np.inf),
                                                        axis=0))
                d = RDOT[mr]
                self.supd = np.fmax(self.supd, np.max(np.where(np.isfinite(d), np.abs(d), -np.inf),
                                                      axis=0))

    @staticmethod
    def _f(x):
        x = float(x)
        return None if x in (math.inf, -math.inf) else x

    def column(self, j):
        st = self.settle[j]
        settled = st is not None and math.isfinite(st)
        rn = self.rn[j]
        return {
            "settling_time": math.nan if st is None else st,
            "iae": float(self.iae[j]),
            "max_abs_e": self._f(self.maxe[j]),
            "max_abs_e_after_settling": float(self.runmax[j]) if settled else None,
            "max_abs_U": self._f(self.maxU[j]),
            "int_U2": float(self.u2[j]) if np.isfinite(self.maxU[j]) else None,
            "max_abs_tau": self._f(self.maxtau[j]),
            "max_abs_w": self._f(self.maxw[j]),
            "rho_final": None if math.isnan(self.rho_last[j]) else float(self.rho_last[j]),
            "residual_lo": self._f(self.rlo[j]) if rn else None,
            "residual_hi": self._f(self.rhi[j]) if rn else None,
            "residual_rms": float(math.sqrt(self.rss[j] / rn)) if rn else None,
            "sup_Ud_dot": self._f(self.supd[j]) if rn else None,
            "sup_Ud": self._f(self.supud[j]) if rn else None,
            "inf_Ud": self._f(self.infud[j]) if rn else None,
        }


class OnlineMetrics:
    """Master observer computing the metrics of :data:`ONLINE_COLUMNS` at every macro step.

    ``system``: the checked System; ``settings``: full-key metrics settings (see
    :mod:`pppauv_cosim.defaults`); ``chunk``: rows per numpy block. After the run,
    :meth:`rows` gives one dict per vehicle and channel (None where a signal is missing) and
    :meth:`window_rows` one per window, vehicle and channel."""

    def __init__(self, system, settings=None, chunk: int = 4096):
        from ..defaults import get_param
        from .metrics import merged_settings, window_start

        self.system = system
        st = merged_settings(system, settings)
        sim = system.simulation
        self.h = float(sim.step)
        self.t0 = float(sim.start)
        self.t1 = self.t0 + sim.n_steps * self.h
        self.tol_p = float(get_param("metrics", "tol_position", settings=st))
        self.tol_a = float(get_param("metrics", "tol_angle", settings=st))
        self.t_after = window_start(self.t0, self.t1, float(get_param("metrics", "after", settings=st)),
                                    float(get_param("metrics", "after_fraction", settings=st)))
        self.t_res = window_start(self.t0, self.t1,
                                  float(get_param("metrics", "residual_after", settings=st)),
                                  float(get_param("metrics", "residual_fraction", settings=st)))
        self.hold_grid = float(get_param("metrics", "hold_grid", settings=st))
        self.windows = [tuple(map(float, w)) for w in (get_param("metrics", "windows", settings=st)
                                                        or [])]
        self.chunk = int(chunk)
        self.ok = False
        self.error = None
        self.finished = None
        self.columns = ONLINE_COLUMNS

    # -- set-up -----------------------------------------------------------------------------
    def start(self, master):
        """Resolve the signals; a problem disables the observer (the metrics then come from
        the recorded samples), it never fails the run."""
        try:
            self._start(master)
        except Exception as exc:
            self._stop(exc)

    def _start(self, master):
        sysm = self.system
        self.master = master
        self.vehicles = [v for v in getattr(sysm, "vehicles", []) or []]
        cols = []                # per signal column: (getter key, index, gain, offset)
        self._reads = {}         # slot name -> (slot, [var names]) of outputs read by us
        self._missing = {}

        def col_of(inst, var, gain=1.0, offset=0.0):
            """Column of output ``inst.var`` (a connected output from the master's buffer,
            else read by us); None if the instance or variable does not exist."""
            s = master.slots.get(inst)
            if s is None or var not in s.inst.fmu.variables:
                return None
            if s.inst.fmu.variables[var].type != "Real":
                return None
            names = s._out_names["R"]
            if var in names:
                src = ("buf", inst)
                idx = names.index(var)
            else:
                lst = self._reads.setdefault(inst, (s, []))[1]
                if var not in lst:
                    lst.append(var)
                src, idx = ("own", inst), lst.index(var)
            cols.append((src, idx, float(gain), float(offset)))
            return len(cols) - 1

        def fed(inst, var):
            c = sysm.source_of(inst, var) if inst else None
            if c is None:
                return None, None
            return col_of(c.src, c.src_var.name, c.gain, c.offset), c

        self.vinfo = []
        for v in self.vehicles:
            ctrl, plant = v.controller, v.plant
            lag_rows = int(getattr(sysm.instances.get(ctrl), "rate", 1) or 1) if ctrl else 1
            vi = {"name": v.name, "ctrl": ctrl, "lag": lag_rows, "ch": {}}
            for c in CHANNELS:
                meas, _ = fed(ctrl, c)
                des, _ = fed(ctrl, f"{c}_d")
                d = {"meas": meas, "des": des,
                     "U": col_of(ctrl, f"U_{c}") if ctrl else None,
                     "Ud_hat": col_of(ctrl, f"Ud_hat_{c}") if ctrl else None,
                     "rho": col_of(ctrl, f"rho_{c}") if ctrl else None,
                     "e": col_of(ctrl, f"e_{c}") if ctrl else None}
                d["tau"], _ = fed(plant, TAU[c])
                d["Ud"], dc = fed(plant, f"dist_{c}")
                # rows of delay between Ûd (controller lag) and the disturbance output's lag
                dlag = 0
                if dc is not None:
                    nf = getattr(dc, "feedthrough", True)
                    dlag = int(getattr(sysm.instances.get(dc.src), "rate", 1) or 1) if nf else 0
                d["shift"] = max(0, lag_rows - dlag)
                vi["ch"][c] = d
            vi["hold"] = self._hold_plan(sysm, plant, col_of, fed) if plant else None
            vi["until"] = ud_valid_until(sysm, v)[0]   # an event changes what the observer sees
            self.vinfo.append(vi)
        self.cols = cols
        # own getters: one fmi2GetReal per slot
        self._own = {}
        for name, (s, vars_) in self._reads.items():
            vs = [s.inst.fmu.variables[n] for n in vars_]
            calls, order = s.make_getter(vs)
            fn, vr, n, buf, k = calls[0]
            self._own[name] = (s, fn, vr, n, buf, np.frombuffer(buf, dtype=np.float64), order)
        # gather plan: per source, (numpy view, column positions, source indexes)
        plan = {}
        for j, (src, idx, g, o) in enumerate(cols):
            plan.setdefault(src, ([], []))
            plan[src][0].append(j)
            plan[src][1].append(idx)
        self._plan = []
        for (kind, inst), (js, idxs) in plan.items():
            if kind == "buf":
                view = np.frombuffer(master.slots[inst].out_bufs["R"], dtype=np.float64)
            else:
                s, fn, vr, n, buf, view, order = self._own[inst]
                # make_getter reorders by kind only (all Real): identity
            self._plan.append((view, np.asarray(js), np.asarray(idxs)))
        self.gain = np.array([g for _, _, g, _ in cols])
        self.offset = np.array([o for _, _, _, o in cols])
        self._own_calls = [(s, fn, vr, n, buf) for s, fn, vr, n, buf, _, _ in self._own.values()]
        # rows per block: at most BLOCK_VALUES values in the block and the per-block arrays of
        # _flush (about 16 of rows x vehicles x channels), so memory stays flat for large
        # formations (the results do not depend on the block size)
        width = len(cols) + 16 * len(self.vinfo) * len(CHANNELS)
        self.chunk = max(64, min(self.chunk, BLOCK_VALUES // max(1, width)))
        self.block = np.empty((self.chunk, len(cols)))
        self.tblock = np.empty(self.chunk)
        self.nrow = 0
        hmax = max((d["shift"] for vi in self.vinfo for d in vi["ch"].values()), default=0)
        self._hist = np.full((hmax + 2, len(self.vinfo) * len(CHANNELS)), np.nan)
        lmax = max((vi["lag"] for vi in self.vinfo), default=1)
        self._hold_hist = np.full((max(1, lmax), len(cols) + len(self.vinfo) * len(CHANNELS)),
                                  np.nan)
        # accumulators: per range, one per vehicle with a column per channel
        tol = np.array([(self.tol_a if c in ANGLES else self.tol_p) for c in CHANNELS])
        nveh, C = len(self.vinfo), len(CHANNELS)
        h = self.h
        self.acc_all = [_Acc(-math.inf, math.inf, C, tol, res_from=self.t_res, h=h)
                        for _ in range(nveh)]
        self.acc_after = [_Acc(self.t_after, math.inf, C, tol, h=h) for _ in range(nveh)]
        self.acc_win = [[_Acc(a, b, C, tol, res_from=a, h=h) for _ in range(nveh)]
                        for a, b in self.windows]
        self.counts_at = {}        # window edge time -> {ctrl: {counter: value}}
        self._edges = sorted({x for w in self.windows for x in w})
        self._next_edge = 0
        self._env = []             # blocks of per-row min/max (_keep_envelope)
        self._read_row(self.t0)
        self._counts_edge(self.t0, initial=True)
        self.ok = True

    def _hold_plan(self, sysm, plant, col_of, fed):
        """Columns of the plant's state η, ν (its outputs) and current for the τ-hold term of
        the band prediction (floor_model.hold_rates); None without those outputs. The current
        is the signal feeding ``current_speed``/``current_direction``; unconnected, its start
        value, read from the plant at every step only when an event changes it."""
        st = [col_of(plant, n) for n in STATE]
        if None in st:
            return None
        events = getattr(sysm, "events", None) or []
        cur = []
        for n in ("current_speed", "current_direction"):
            cc, _ = fed(plant, n)
            if cc is None and any(getattr(e, "instance", None) == plant
                                  and getattr(getattr(e, "var", None), "name", None) == n
                                  for e in events):
                cc = col_of(plant, n)
            if cc is not None:
                cur.append(("col", cc))
                continue
            inst = sysm.instances.get(plant)
            try:
                v = float(inst.value(n) or 0.0) if inst is not None else 0.0
            except Exception:
                v = 0.0
            cur.append(("const", v))
        return {"state": st, "cur": cur, "chunks": [], "lohi": []}

    def sample(self, t, row):      # the recorder's samples are not needed
        pass

    def progress(self, m):
        pass

    # -- per step ---------------------------------------------------------------------------
    def _read_row(self, t):
        for s, fn, vr, n, buf in self._own_calls:
            st = fn(s.comp, vr, n, buf)
            if st > 1:
                raise RuntimeError(f"online metrics: fmi2GetReal of {s.name} returned {st}")
        i = self.nrow
        row = self.block[i]
        for view, js, idxs in self._plan:
            row[js] = view[idxs]
        self.tblock[i] = t
        self.nrow = i + 1
        if self.nrow == self.chunk:
            self._flush()

    def step(self, t):
        if not self.ok:
            return
        try:
            self._read_row(t)
            self._counts_edge(t)
        except Exception as exc:
            self._stop(exc)

    def _stop(self, exc):
        """A problem in the observer disables it (the metrics then come from the samples)."""
        self.ok = False
        self.error = f"{type(exc).__name__}: {exc}"

    # -- the same per step, the rows filled by a compiled master loop (execution.cloop) -----
    def step_tap(self):
        """What :meth:`step` reads, as data, for a master loop that fills the rows itself
        (execution.cloop, without a Python call per step); None when :meth:`step` does nothing.

        ``gets``: the getter calls made after every macro step, in order, as (slot, fn, vr, n,
        buf); ``cols``: per block column the address of the double it copies (the master's
        output buffers or ``buf`` of ``gets``); ``block`` / ``t``: the row block (``chunk`` x
        columns, C order) and its times, filled from row ``nrow``. After each stretch of
        steps the loop calls :meth:`tap_rows`."""
        if not self.ok:
            return None
        cols = [0] * len(self.cols)
        for view, js, idxs in self._plan:
            base = view.ctypes.data
            for j, i in zip(js.tolist(), idxs.tolist()):
                cols[j] = base + 8 * i
        return {"gets": list(self._own_calls), "cols": cols, "block": self.block,
                "t": self.tblock, "nrow": self.nrow, "chunk": self.chunk}

    def tap_threshold(self):
        """The row time t at or after which :meth:`tap_rows` must be called at that very step
        (the next window edge - h/2, s), or None."""
        if not self.ok or self._next_edge >= len(self._edges):
            return None
        return self._edges[self._next_edge] - 0.5 * self.h

    def tap_rows(self, nrow, t):
        """The loop wrote the block up to ``nrow`` rows, the last one at ``t`` (at a step due
        by :meth:`tap_threshold`, or with the block full): what :meth:`step` does after the row
        -- the reduction of a full block, the counters at a window edge. Idempotent for the same
        step. Returns the rows now in the block (None: the observer stopped)."""
        if not self.ok:
            return None
        self.nrow = nrow
        try:
            if self.nrow >= self.chunk:
                self._flush()
            self._counts_edge(t)
        except Exception as exc:
            self._stop(exc)
            return None
        return self.nrow

    def tap_failed(self, slot_name, status):
        """A getter of ``gets`` returned ``status`` > fmi2Warning: as in :meth:`step`."""
        self.ok = False
        self.error = f"RuntimeError: online metrics: fmi2GetReal of {slot_name} returned {status}"

    def _counts_edge(self, t, initial=False):
        """The counters at every window edge reached by row time t (edge - h/2)."""
        while (self._next_edge < len(self._edges)
               and t >= self._edges[self._next_edge] - 0.5 * self.h):
            self.counts_at[self._edges[self._next_edge]] = self._read_counts()
            self._next_edge += 1
        if initial:
            self.counts_at["start"] = self._read_counts()

    def _read_counts(self):
        out = {}
        for vi in self.vinfo:
            ctrl = vi["ctrl"]
            s = self.master.slots.get(ctrl) if ctrl else None
            if s is None:
                continue
            vals = {}
            names = [k for k in COUNTERS] + [f"{k}_{c}" for k in COUNTERS for c in CHANNELS]
            for n in names:
                var = s.inst.fmu.variables.get(n)
                if var is None:
                    vals[n] = None
                    continue
                try:
                    if var.type == "Integer":
                        vals[n] = int(s.fmu.getInteger([var.vr])[0])
                    else:
                        vals[n] = int(round(s.fmu.getReal([var.vr])[0]))
                except Exception:
                    vals[n] = None
            out[ctrl] = vals
        return out

    def _flush(self):
        n = self.nrow
        if n == 0:
            return
        X = self.block[:n] * self.gain + self.offset
        t = self.tblock[:n].copy()
        self.nrow = 0
        nv, C = len(self.vinfo), len(CHANNELS)
        J = nv * C
        chs = [(vi, c, vi["ch"][c]) for vi in self.vinfo for c in CHANNELS]

        def gather(keys):
            """(n, J): per column j the block column of the first of ``keys`` it has, NaN
            where it has none."""
            out = np.full((n, J), np.nan)
            js, cols = [], []
            for j, (_, _, d) in enumerate(chs):
                col = next((d[k] for k in keys if d[k] is not None), None)
                if col is not None:
                    js.append(j)
                    cols.append(col)
            if js:
                out[:, js] = X[:, cols]
            return out

        # e = measured - desired where both are recorded (ψ wrapped), else the controller's e
        both = [j for j, (_, _, d) in enumerate(chs)
                if d["meas"] is not None and d["des"] is not None]
        E = gather(("e",))
        if both:
            E[:, both] = (X[:, [chs[j][2]["meas"] for j in both]]
                          - X[:, [chs[j][2]["des"] for j in both]])
            wrap = [j for j in both if chs[j][1] == "psi"]
            if wrap:
                E[:, wrap] = np.arctan2(np.sin(E[:, wrap]), np.cos(E[:, wrap]))
        U, TV, RHO = gather(("U",)), gather(("tau",)), gather(("rho",))
        UD, UH = gather(("Ud",)), gather(("Ud_hat",))
        ec = gather(("e",))
        with np.errstate(invalid="ignore", divide="ignore"):
            W = np.where(RHO > 0, ec / np.where(RHO > 0, RHO, 1.0), np.nan)
        lags = np.array([vi["lag"] * self.h for vi, _, _ in chs])
        TC = t[:, None] - lags[None, :]
        shifts = np.array([d["shift"] for _, _, d in chs], dtype=int)
        # residual at the controller's sample time: Ud of row g - shift against Ud_hat of row g
        H = self._hist.shape[0]
        full = np.vstack((self._hist, UD))
        rows = np.arange(n)[:, None] + H - shifts[None, :]
        cols = np.arange(nv * C)[None, :]
        ud_s = full[rows, cols]
        ud_p = full[rows - 1, cols]
        R = ud_s - UH
        RD = (ud_s - ud_p) / self.h
        for v, vi in enumerate(self.vinfo):
            if vi["until"] is not None:
                late = TC[:, v * C] >= vi["until"] - 0.5 * self.h   # the event's own step too
                if np.any(late):
                    sl = slice(v * C, (v + 1) * C)
                    R[late, sl] = RD[late, sl] = ud_s[late, sl] = np.nan
        self._hist = full[-H:].copy()
        self._keep_envelope(t, E, U, TV, R)
        self._keep_hold(X, t, TV, UD, RD, n, C)
        for accs in [self.acc_all, self.acc_after] + self.acc_win:
            for v, acc in enumerate(accs):
                sl = slice(v * C, (v + 1) * C)
                acc.feed(t, TC[:, v * C], E[:, sl], U[:, sl], TV[:, sl], W[:, sl], RHO[:, sl],
                         R[:, sl], RD[:, sl], ud_s[:, sl])

    def _keep_envelope(self, t, E, U, TV, R):
        """Per recorded row (the steps since the previous one), the min and max of e, U, τ and
        Ud − Ûd over every macro step: the figures draw them as bands (a peak between two
        recorded samples is not lost)."""
        k = max(1, int(getattr(self.system.simulation, "record_every", 1) or 1))
        step = np.rint((t - self.t0) / self.h).astype(np.int64)
        ids = -(-step // k)                       # ceil: row j holds steps (j-1)k+1 .. jk
        first = _run_starts(ids)
        with np.errstate(invalid="ignore"):
            parts = [ids[first].astype(float)[:, None]]
            for X in (E, U, TV, R):
                parts.append(np.fmin.reduceat(X, first, axis=0))
                parts.append(np.fmax.reduceat(X, first, axis=0))
        self._env.append(np.hstack(parts))

    def envelope(self) -> dict | None:
        """{"row": recorded row index (n,), "t": its row time, "lo"/"hi": {"e", "U", "tau",
        "residual": (n, vehicles × 5)}, "vehicles": names, "lag": {name: output lag [s]}} from
        every macro step (see :meth:`_keep_envelope`); None when the observer did not run."""
        if not self.ok or not getattr(self, "_env", None):
            return None
        a = np.vstack(self._env)
        first = _run_starts(a[:, 0])              # a row split between two blocks: merge
        ncol = (a.shape[1] - 1) // 8
        out = {"row": a[first, 0].astype(np.int64), "lo": {}, "hi": {}}
        k = max(1, int(getattr(self.system.simulation, "record_every", 1) or 1))
        out["t"] = self.t0 + out["row"] * k * self.h
        with np.errstate(invalid="ignore"):
            for j, name in enumerate(("e", "U", "tau", "residual")):
                lo = a[:, 1 + 2 * j * ncol:1 + (2 * j + 1) * ncol]
                hi = a[:, 1 + (2 * j + 1) * ncol:1 + (2 * j + 2) * ncol]
                out["lo"][name] = np.fmin.reduceat(lo, first, axis=0)
                out["hi"][name] = np.fmax.reduceat(hi, first, axis=0)
        out["vehicles"] = [vi["name"] for vi in self.vinfo]
        out["lag"] = {vi["name"]: vi["lag"] * self.h for vi in self.vinfo}
        return out

    def _keep_hold(self, X, t, TV, UD, RD, n, C):
        """Keep, for the τ-hold term of the band prediction, per vehicle: the rows of the hold
        grid (every ``metrics.hold_grid`` s of row time; controller time tc ≥ the earlier of
        the residual and the "after" window's start, before the residual window's end) with
        (tc, η|ν, τ, U_d, U̇_d, current, interval), and per grid interval [g, g + grid) the min
        and max of U̇_d over **every** step in it (so a U̇_d faster than the grid is not missed)
        and the sum of τ and the number of steps (the interval's mean τ)."""
        k = max(1, int(round(self.hold_grid / self.h)))
        step = np.rint((t - self.t0) / self.h).astype(np.int64)
        iid = step // k
        grid = (step % k) == 0
        hist = self._hold_hist
        nh = hist.shape[0]

        def past_rows(rows):
            """Rows of [the last nh rows before this block; X | UD] (only those asked for)."""
            old = rows < nh
            out = np.empty((rows.size, hist.shape[1]))
            out[old] = hist[rows[old]]
            r = rows[~old] - nh
            out[~old, :ncol] = X[r]
            out[~old, ncol:] = UD[r]
            return out

        ncol = X.shape[1]
        self._hold_hist = past_rows(np.arange(n, n + nh))     # the last nh rows, for the next
        t_from = min(self.t_res, self.t_after)
        for v, vi in enumerate(self.vinfo):
            hp = vi.get("hold")
            if hp is None:
                continue
            lag = vi["lag"]
            tc = t - lag * self.h
            win = tc >= t_from
            if vi["until"] is not None:
                win &= tc < vi["until"] - 0.5 * self.h
            if not np.any(win):
                continue
            sl = slice(v * C, (v + 1) * C)
            # min/max of U̇_d per grid interval (rows are in time order: runs of equal ids)
            ids = iid[win]
            rd = RD[win, sl]
            first = _run_starts(ids)
            tv = TV[win, sl]
            hp["lohi"].append(np.column_stack((ids[first], np.fmin.reduceat(rd, first, axis=0),
                                               np.fmax.reduceat(rd, first, axis=0),
                                               np.add.reduceat(tv, first, axis=0),
                                               np.diff(np.r_[first, ids.size]))))
            m = grid & win
            if not np.any(m):
                continue
            # τ of row g was computed from the state of row g - lag and held from then on:
            # pair them (and the U_d that fed the plant then), at the controller's time tc
            rows = np.flatnonzero(m) + nh - lag
            past = past_rows(rows)
            cur = np.column_stack([past[:, j] if kind == "col" else np.full(rows.size, j)
                                   for kind, j in hp["cur"]])
            hp["chunks"].append(np.column_stack((tc[m], past[:, hp["state"]], TV[m, sl],
                                                 past[:, ncol + v * C:ncol + (v + 1) * C],
                                                 RD[m, sl], cur, iid[m])))

    def hold_samples(self, vehicle: str) -> dict | None:
        """The hold-grid rows of ``vehicle`` (see :meth:`_keep_hold`) as arrays: ``tc`` (n,),
        ``eta``, ``nu``, ``tau``, ``ud``, ``ud_dot`` (n, 5), ``current`` (n, 2) [speed m/s,
        direction rad], ``ud_dot_lo``/``ud_dot_hi`` (n, 5): min/max of U̇_d over every step of
        the grid interval a row starts [unit/s³], ``tau_mean`` (n, 5): the mean τ over those
        steps (what an observer slower than the step sees of a τ that chatters); None when the observer did not collect them."""
        vi = next((x for x in getattr(self, "vinfo", []) if x["name"] == vehicle), None)
        if not self.ok or vi is None or vi.get("hold") is None or not vi["hold"]["chunks"]:
            return None
        a = np.vstack(vi["hold"]["chunks"])
        lh = np.vstack(vi["hold"]["lohi"])        # an interval split by a block: merge its rows
        first = _run_starts(lh[:, 0])
        ids = lh[first, 0]
        lo = np.fmin.reduceat(lh[:, 1:6], first, axis=0)
        hi = np.fmax.reduceat(lh[:, 6:11], first, axis=0)
        tmean = (np.add.reduceat(lh[:, 11:16], first, axis=0)
                 / np.add.reduceat(lh[:, 16:17], first, axis=0))
        pos = np.clip(np.searchsorted(ids, a[:, 28]), 0, len(ids) - 1)
        found = (ids[pos] == a[:, 28])[:, None]
        return {"tc": a[:, 0], "eta": a[:, 1:6], "nu": a[:, 6:11], "tau": a[:, 11:16],
                "ud": a[:, 16:21], "ud_dot": a[:, 21:26], "current": a[:, 26:28],
                "ud_dot_lo": np.where(found, lo[pos], a[:, 21:26]),
                "ud_dot_hi": np.where(found, hi[pos], a[:, 21:26]),
                "tau_mean": np.where(found, tmean[pos], a[:, 11:16])}

    def finish(self, status):
        self.finished = status
        if self.ok:
            try:
                self._flush()
                self.counts_end = self._read_counts() if status == "ok" else None
            except Exception:
                self.ok = False

    # -- results ----------------------------------------------------------------------------
    def _rows_of(self, accs, counts_from=None, counts_to=None):
        out = []
        for v, vi in enumerate(self.vinfo):
            for k, c in enumerate(CHANNELS):
                r = accs[v].column(k)
                d = vi["ch"][c]
                if d["meas"] is None and d["e"] is None:
                    for key in ("settling_time", "iae", "max_abs_e", "max_abs_e_after_settling"):
                        r[key] = None
                for key, sig in (("max_abs_U", "U"), ("int_U2", "U"), ("max_abs_tau", "tau"),
                                 ("rho_final", "rho"),
                                 ("max_abs_w", "rho")):
                    if d[sig] is None:
                        r[key] = None
                if d["Ud"] is None or d["Ud_hat"] is None:
                    for key in ("residual_lo", "residual_hi", "residual_rms", "sup_Ud_dot",
                                "sup_Ud", "residual_band_after", "sup_Ud_dot_after",
                                "sup_Ud_after", "inf_Ud", "inf_Ud_after"):
                        r[key] = None
                cnt_to = (counts_to or {}).get(vi["ctrl"], {})
                cnt_from = (counts_from or {}).get(vi["ctrl"], {}) if counts_from else {}
                for key in COUNTERS:
                    r[key] = _diff(cnt_to.get(key), cnt_from.get(key) if counts_from else 0)
                    r[f"channel_{key}"] = _diff(cnt_to.get(f"{key}_{c}"),
                                                cnt_from.get(f"{key}_{c}") if counts_from else 0)
                r["vehicle"], r["channel"] = vi["name"], c
                out.append(r)
        return out

    def rows(self) -> list:
        """Per vehicle and channel: the metrics of :data:`ONLINE_COLUMNS` over the run, plus
        ``max_abs_e_after`` (t ≥ after_t)."""
        rows = self._rows_of(self.acc_all, None, getattr(self, "counts_end", None))
        after = self._rows_of(self.acc_after)
        for r, a in zip(rows, after):
            r["max_abs_e_after"] = a["max_abs_e"]
            lo, hi = a["residual_lo"], a["residual_hi"]
            r["residual_band_after"] = (max(abs(lo), abs(hi)) if lo is not None and hi is not None
                                        else None)
            r["sup_Ud_dot_after"], r["sup_Ud_after"] = a["sup_Ud_dot"], a["sup_Ud"]
            r["inf_Ud_after"] = a["inf_Ud"]
            r["after_t"] = self.t_after
            r["residual_after_t"] = self.t_res
        return rows

    def window_rows(self) -> list:
        """Per window [t0, t1], vehicle and channel: the metrics over the window (settling time
        = first time after which |e| < tol up to t1; counts = increments over the window)."""
        out = []
        end = getattr(self, "counts_end", None)
        for (a, b), acc in zip(self.windows, self.acc_win):
            cf = self.counts_at.get(a)
            ct = self.counts_at.get(b, end)
            for r in self._rows_of(acc, cf if cf is not None else {}, ct):
                r = {"window_start": a, "window_end": b, **r}
                out.append(r)
        return out


def _run_starts(ids):
    """Indexes where a run of equal values of the sorted ``ids`` starts (for ``reduceat``)."""
    return np.flatnonzero(np.r_[True, ids[1:] != ids[:-1]])


def _diff(a, b):
    if a is None:
        return None
    if b is None:
        return None
    return int(a) - int(b)


def attach(system, observers: list, settings=None) -> "OnlineMetrics | None":
    """Add an :class:`OnlineMetrics` to ``observers`` (unless ``metrics.online = false``) and
    make it known to the metrics hook as ``system.online_metrics``. Returns it (or None)."""
    from ..defaults import get_param
    from .metrics import merged_settings

    st = merged_settings(system, settings)
    if not get_param("metrics", "online", settings=st):
        system.online_metrics = None
        return None
    ob = OnlineMetrics(system, st)
    observers.append(ob)
    system.online_metrics = ob
    return ob
