"""Campaigns: Monte Carlo and parameter studies on Dask (``pppauv-cosim sweep``).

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
    fork = true             # each run process a fork of the warm Dask worker (false: a fresh
                            # interpreter per run, about 0.3 s more a run)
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
                               (re-run it by hand: python -m pppauv_cosim.campaigns --run-one FILE),
                               sweep.log (the run process's stdout/stderr)
    results.csv, results.parquet   one row per run: index, run_id, status, error, the drawn
                               values, the drawn initial states (init.f1.x0 ...), the metrics
    summary.json, summary.txt  success rate, metric quantiles, worst case, failures
    plots/settling_time_hist.png, plots/metric_vs_parameters.png, plots/trajectories_xy.png

Execution: one Dask task per run on a ``LocalCluster`` sized to the machine (one single-threaded
worker process per core) or on ``--scheduler tcp://host:port`` (workers must see the campaign
folder: a shared file system, and this package installed). Inside the task the co-simulation runs
in its own subprocess (``python -m pppauv_cosim.campaigns --run-one``, own session, killed with its
process group after the per-run timeout, and killed when its worker dies), so a crashing or hanging
FMU never takes down a worker or the campaign.

Metrics per run (columns of results.*): the orchestrator's metrics rows
(``pppauv_cosim.results.metrics.compute_and_write``, tolerances and windows from the base scenario's
``[metrics]`` section) flattened to ``metrics.<vehicle>.<channel>.<column>``, and the headline over
the followers: ``settling_time`` (worst follower and channel; inf if one never settles),
``settled``, ``settling_time.<follower>``, ``max_abs_e_{pos,ang}_after_settling``,
``max_abs_e_{pos,ang}_after`` (the metrics' "after" window), ``max_abs_e_{pos,ang}`` (whole run; pos
in m over x y z, ang in rad over theta psi), ``violations`` and ``rearms`` (summed).

Modules, by job: :mod:`.spec` (the [sweep] schema, distributions, the plan), :mod:`.folders`
(campaign folder, lock, manifest, frozen FMUs), :mod:`.engine` (Dask execution,
:func:`run_campaign`), :mod:`.worker` (one run: the task and its run process), :mod:`.tables`
(results and summary), :mod:`.plots`, :mod:`.cli`. ``python -m pppauv_cosim.campaigns`` is the
command line (and the run process's entry point, ``--run-one FILE``).

May import: errors, defaults, setup, execution, results; never the CLI or interop.
"""


def __getattr__(name):   # lazy: importing the package does not import Dask
    if name in ("run_campaign", "CampaignResult"):
        from . import engine

        return getattr(engine, name)
    if name == "load_campaign":
        from . import folders

        return folders.load_campaign
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
