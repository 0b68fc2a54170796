"""Grid sweeps of HDPG: one folder per trial, one summary CSV, resumable.

A grid is a list of trials, each a dict of ``env``, ``seed``, ``dim`` and any
:class:`hdpg.HDPGConfig` field. :func:`run_sweep` runs the trials that have no
``result.json`` yet, on a local process pool (default) or on Ray Tune (the
function API, one CPU per trial; a local Ray instance, or an existing cluster
with ``address``), then rewrites ``summary.csv`` from every finished trial::

    from hdpg.sweep import expand_grid, run_sweep
    trials = expand_grid(envs=["HalfCheetah-v4", "Walker2d-v4"], seeds=range(10),
                         dims=[1000], params={"lr": [1e-4, 3e-4]})
    run_sweep(trials, "sweeps/lr", steps=300_000, backend="ray", workers=2)

Layout of ``out``::

    sweep.json              the budget and the grid (a rerun must match it)
    summary.csv             one row per finished trial, in grid order
    <trial id>/params.json  what the trial trains (written when it starts)
    <trial id>/config.json  the run's config.json, as hdpg train writes it
    <trial id>/progress.csv one row per update (hdpg.runformat.PROGRESS_COLUMNS, as hdpg train)
    <trial id>/model.npz    the trained model
    <trial id>/result.json  written last, atomically: a trial is finished iff it exists
    _ray/                   Ray Tune's own records (backend "ray" only)

An interrupted sweep resumes by running the same call again: finished trials
are kept, an unfinished trial folder is cleared and the trial starts over
(trials are short next to a sweep, and a restart keeps each trial
deterministic in its seed).

On a Ray cluster, every node needs hdpg installed (same version). A trial
writes its folder on the node that ran it and also reports its result, its
config.json and its progress.csv to the driver, which writes them under ``out`` when that node's
folder is not visible from the driver (no shared filesystem); model.npz then
stays on the worker node.

The extras (``ray``) are imported only when asked for; a missing one raises
:class:`MissingExtra` whose message says what to install.
"""
import csv
import io
import itertools
import json
import math
import os
import re
import shutil
import signal
import sys
import tempfile

from hdpg.errors import MissingExtra  # noqa: F401 - raised here, imported from here too
from hdpg.fileio import write_json, write_text
from hdpg.runformat import CONFIG, PROGRESS

# Reward goals of the paper (100-episode mean), by env family.
GOALS = {"HalfCheetah": 1000.0, "Walker2d": 600.0}

SUMMARY_COLUMNS = ["trial", "env", "dim", "seed", "params", "steps", "final_mean_return_100",
                   "episodes", "wall_s", "steps_per_s", "goal", "goal_steps", "goal_episodes",
                   "goal_wall_s", "actor_s_per_batch", "critic_s_per_batch", "actor_s_total",
                   "critic_s_total"]


class SweepError(ValueError):
    """A grid or an output folder that cannot be used."""


def goal_for(env_id):
    """The paper's reward goal for this env (None when it has none)."""
    for family, g in GOALS.items():
        if env_id and env_id.split("/")[-1].startswith(family):
            return g
    return None


# ----------------------------------------------------------------- the grid
def _fmt_value(v):
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


def trial_id(trial):
    """A folder name from the trial's values: ``Env-v4-d1000-s0[-key=value...]``."""
    parts = [trial["env"].replace("/", "_"), f"d{trial.get('dim') or 'auto'}", f"s{trial['seed']}"]
    for k in sorted(trial.get("params", {})):
        parts.append(f"{k}={_fmt_value(trial['params'][k])}")
    return re.sub(r"[^A-Za-z0-9_.=+-]", "_", "-".join(parts))


def expand_grid(envs, seeds, dims=(None,), params=None, preset="default"):
    """Every combination of envs × dims × params × seeds, as trial dicts.

    ``params`` maps an HDPGConfig field to a list of values. Each combination is
    checked by building its HDPGConfig, so a bad name or value raises ValueError
    (SweepError) before anything runs.
    """
    from .config import HDPGConfig
    params = dict(params or {})
    names = sorted(params)
    if not envs:
        raise SweepError("the grid needs at least one env")
    seeds = list(seeds)
    if not seeds:
        raise SweepError("the grid needs at least one seed")
    trials = []
    for env in envs:
        for dim in dims:
            for values in itertools.product(*(list(params[k]) for k in names)):
                p = dict(zip(names, values))
                try:
                    HDPGConfig.preset(preset, **p, **({"dim": dim} if dim else {}))
                except (TypeError, ValueError) as e:
                    raise SweepError(str(e)) from None
                for seed in seeds:
                    t = dict(env=env, dim=dim, seed=int(seed), params=p, preset=preset)
                    t["id"] = trial_id(t)
                    trials.append(t)
    ids = [t["id"] for t in trials]
    if len(set(ids)) != len(ids):
        raise SweepError("the grid repeats a trial (the same env, D, seed and values twice)")
    return trials


# --------------------------------------------------------------- one trial
def summarise_curve(curve, goal, batch=3000):
    """Final mean, time to goal and update costs from a curve: rows of
    :data:`hdpg.runformat.PROGRESS_COLUMNS` (as dicts of numbers), the rows that
    CSVLogger writes and :func:`hdpg.runformat.read_progress` reads back.

    The costs per batch are medians over the full batches (``batch`` samples):
    the machine may be shared, and a median is not moved by a few slow updates.
    """
    last = curve[-1] if curve else {}
    out = dict(final_mean_return_100=last.get("mean_return_100", float("nan")),
               episodes=last.get("episodes", 0), wall_s=last.get("wall_s", float("nan")),
               goal=goal, goal_steps=None, goal_episodes=None, goal_wall_s=None)
    steps = last.get("env_steps", 0)
    out["steps_per_s"] = steps / last["wall_s"] if curve and last["wall_s"] > 0 else float("nan")
    if goal is not None:
        for row in curve:
            m = row["mean_return_100"]
            if m is not None and not math.isnan(m) and m >= goal:
                out.update(goal_steps=row["env_steps"], goal_episodes=row["episodes"],
                           goal_wall_s=row["wall_s"])
                break
    for part in ("actor", "critic"):
        full = sorted(r[f"{part}_s"] for r in curve if r.get("batch_steps") == batch)
        out[f"{part}_s_per_batch"] = _median(full)
        out[f"{part}_s_total"] = sum(r[f"{part}_s"] for r in curve)
    return out


def _median(xs):
    if not xs:
        return float("nan")
    xs = sorted(xs)
    n = len(xs)
    return xs[n // 2] if n % 2 else 0.5 * (xs[n // 2 - 1] + xs[n // 2])


def train_hdpg(env_id, steps, seed=0, dim=None, threads=1, preset="default", params=None,
               out_dir=None, callback=None):
    """Train one HDPG run and return ``(result, curve)``.

    ``curve`` has one dict per update, the row of progress.csv
    (:data:`hdpg.runformat.PROGRESS_COLUMNS`, as for ``hdpg train``; ``actor_s`` and
    ``critic_s`` are the agent's own timings of that update). With ``out_dir`` the
    folder is a run folder (:mod:`hdpg.runformat`, read by ``hdpg report``):
    config.json first, progress.csv as training goes and model.npz at the end.
    ``callback`` (anything ``HDPG.learn`` takes) runs after every update, after
    the row is logged.
    """
    from . import kernels
    from .agent import HDPG
    from .callbacks import CSVLogger
    from .runfolder import RunFolder
    kernels.set_num_threads(threads)
    run = RunFolder(out_dir) if out_dir is not None else None
    if run is not None:
        run.create(exist_ok=True)
    model = HDPG(env_id, dim=dim, seed=seed, preset=preset, **(params or {}))
    if run is not None:
        run.write_config(model, steps, preset=preset, command=sys.argv,
                         sweep={"params": dict(params or {}), "threads": threads})
    log = CSVLogger(run.progress_path if run is not None else None, keep_rows=True)
    try:
        model.learn(steps, callback=[log] + ([callback] if callback is not None else []))
        if run is not None:
            model.save(run.model_path)
    finally:
        model.close()
    result = summarise_curve(log.rows, goal_for(env_id), batch=model.config.update_every)
    result.update(env=env_id, dim=model.dim, seed=seed, steps=model.num_timesteps,
                  threads=threads, preset=preset, params=dict(params or {}))
    return result, log.rows


def _csv(v):
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.6g}"
    return v


def run_trial(trial, trial_dir, steps, threads=1):
    """Run one trial into ``trial_dir`` (cleared first) and write result.json last."""
    if os.path.isdir(trial_dir):
        shutil.rmtree(trial_dir)
    os.makedirs(trial_dir)
    write_json(os.path.join(trial_dir, "params.json"), dict(trial, steps=steps, threads=threads))
    result, _ = train_hdpg(trial["env"], steps, seed=trial["seed"], dim=trial.get("dim"),
                           threads=threads, preset=trial.get("preset", "default"),
                           params=trial.get("params"), out_dir=trial_dir)
    result["trial"] = trial["id"]
    result["host"] = os.uname().nodename
    write_json(os.path.join(trial_dir, "result.json"), result)
    return result


def _run_trial_local(trial, trial_dir, steps, threads):
    # In a pool worker: a failure comes back as a value, so one bad trial
    # does not stop the others.
    try:
        return trial["id"], run_trial(trial, trial_dir, steps, threads), None
    except Exception as e:  # noqa: BLE001 - reported to the driver, written to error.txt
        msg = f"{type(e).__name__}: {e}"
        try:
            write_text(os.path.join(trial_dir, "error.txt"), msg + "\n")
        except OSError:
            pass
        return trial["id"], None, msg


# ------------------------------------------------------------------ sweep
def is_done(out, trial):
    return os.path.isfile(os.path.join(out, trial["id"], "result.json"))


def _check_out(out, steps, trials):
    """Create ``out`` with sweep.json, or check that an existing one has the same budget."""
    os.makedirs(out, exist_ok=True)
    path = os.path.join(out, "sweep.json")
    if os.path.isfile(path):
        with open(path) as f:
            old = json.load(f)
        if old.get("steps") != steps:
            raise SweepError(f"{out} holds a sweep at {old.get('steps')} steps, not {steps}; "
                             f"use another output folder")
        known = {t["id"]: t for t in old.get("trials", [])}
        known.update({t["id"]: t for t in trials})
        trials_all = list(known.values())
    else:
        trials_all = trials
    write_json(path, dict(steps=steps, trials=trials_all, command=sys.argv))


def run_sweep(trials, out, steps, backend="local", workers=None, address=None, threads=1,
              log=None):
    """Run the unfinished trials of ``trials`` into ``out``; return the summary rows.

    ``backend``: "local" (a process pool of ``workers`` processes, default the
    number of CPUs) or "ray" (Ray Tune, one CPU per trial; ``address`` joins an
    existing cluster, e.g. "auto" or "ray://head:10001", otherwise a local Ray
    instance with ``workers`` CPUs is started). Failed trials are named in a
    SweepError after the others have finished and the summary is written.
    """
    log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
    if backend not in ("local", "ray"):
        raise SweepError(f"unknown backend {backend!r} (local or ray)")
    if backend == "ray":
        import_ray()  # fail before touching the output folder
    _check_out(out, steps, trials)
    pending = [t for t in trials if not is_done(out, t)]
    done = len(trials) - len(pending)
    if done:
        log(f"{done} of {len(trials)} trials already finished in {out}; running {len(pending)}")
    failures = {}
    if pending:
        if backend == "local":
            failures = _run_local(pending, out, steps, workers, threads, log)
        else:
            failures = _run_ray(pending, out, steps, workers, address, threads, log)
    rows = write_summary(out, trials)
    if failures:
        names = "; ".join(f"{k}: {v}" for k, v in sorted(failures.items()))
        raise SweepError(f"{len(failures)} of {len(trials)} trials failed ({names}); rerun the "
                         f"same command to retry them")
    return rows


def _log_result(log, tid, res, k, n):
    log(f"[{k}/{n}] {tid}: 100-episode mean {res['final_mean_return_100']:.1f} after "
        f"{res['steps']} steps, {res['wall_s']:.1f} s")


def _run_local(pending, out, steps, workers, threads, log):
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed
    workers = max(1, int(workers or os.cpu_count() or 1))
    failures = {}
    n = len(pending)
    if workers == 1:  # in this process: no pool to start, and tracebacks stay readable
        for k, t in enumerate(pending, 1):
            tid, res, err = _run_trial_local(t, os.path.join(out, t["id"]), steps, threads)
            if err:
                failures[tid] = err
                log(f"[{k}/{n}] {tid} failed: {err}")
            else:
                _log_result(log, tid, res, k, n)
        return failures
    # spawn, not fork: the driver may hold threads (OpenMP, a progress reporter).
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=min(workers, n), mp_context=ctx) as pool:
        futs = [pool.submit(_run_trial_local, t, os.path.join(out, t["id"]), steps, threads)
                for t in pending]
        for k, fut in enumerate(as_completed(futs), 1):
            tid, res, err = fut.result()
            if err:
                failures[tid] = err
                log(f"[{k}/{n}] {tid} failed: {err}")
            else:
                _log_result(log, tid, res, k, n)
    return failures


# -------------------------------------------------------------------- Ray
def import_ray():
    # Tune's default loggers (TensorBoard, CSV, JSON per trial) duplicate our own files.
    os.environ.setdefault("TUNE_DISABLE_AUTO_CALLBACK_LOGGERS", "1")
    os.environ.setdefault("RAY_AIR_NEW_OUTPUT", "0")
    try:
        import ray
        from ray import tune
    except ImportError:
        raise MissingExtra('the ray backend needs Ray Tune: pip install "hdpg[ray]"') from None
    return ray, tune


def _reachable(address, timeout=3.0):
    """None when a TCP connection to ``address`` ("host:port", "ray://host:port") opens
    within ``timeout`` seconds, else why not: Ray itself retries an unreachable
    address for minutes before it gives up."""
    import socket
    hostport = address.split("://", 1)[-1]
    host, sep, port = hostport.rpartition(":")
    if not sep or not port.isdigit():
        return None  # "auto" and the like: Ray finds the address itself
    try:
        socket.create_connection((host or "127.0.0.1", int(port)), timeout=timeout).close()
    except OSError as e:
        return f"{type(e).__name__}: {e.strerror or e}" if not isinstance(
            e, socket.timeout) else f"no answer within {timeout:g} s"
    return None


def init_ray(ray, address, workers):
    """Join the cluster at ``address``, or start a local instance of ``workers`` CPUs.

    A local instance listens on the loopback address only, and Ray's usage statistics
    are off unless the user turned them on (RAY_USAGE_STATS_ENABLED=1); an address that
    does not answer within seconds is refused before Ray's own minutes of retries.

    Ray puts the driver's current folder first on every worker's import path unless
    the job has a working_dir. Run from a checkout of hdpg, the workers would import
    its hdpg/ (no compiled kernels in a checkout installed without -e) instead of the
    hdpg this driver imported, and every trial would fail. An empty working_dir
    leaves each worker the import path of its own Python.
    """
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    kw = dict(include_dashboard=False, log_to_driver=False, configure_logging=True,
              logging_level="ERROR")
    with tempfile.TemporaryDirectory(prefix="hdpg-ray-") as empty:  # uploaded by ray.init
        kw["runtime_env"] = {"working_dir": empty}
        if address:
            why = _reachable(address)
            if why is not None:
                raise SweepError(f"cannot reach the Ray cluster at {address} ({why}); is "
                                 f"`ray start --head` running there, and the port open?")
            try:
                ray.init(address=address, **kw)
            except ConnectionError as e:  # Ray's AuthenticationError (no token) is one too
                raise SweepError(f"cannot join the Ray cluster at {address}: {e}") from None
        else:
            # address="local": a new instance even when `ray start` left one running
            # on this machine (a bare ray.init() would join it and refuse num_cpus).
            ray.init(address="local", num_cpus=max(1, int(workers or os.cpu_count() or 1)),
                     _node_ip_address="127.0.0.1", **kw)


def _ray_spec_trainable(config):
    """Tune function trainable: run one trial, report its result, config.json and
    progress.csv."""
    from ray import tune
    spec = config["spec"]
    trial, trial_dir = spec["trial"], spec["trial_dir"]
    res = run_trial(trial, trial_dir, spec["steps"], spec["threads"])
    with open(os.path.join(trial_dir, PROGRESS)) as f:
        progress = f.read()
    with open(os.path.join(trial_dir, CONFIG)) as f:
        config = f.read()
    tune.report({"final_mean_return_100": res["final_mean_return_100"],
                 "result_json": json.dumps(res), "progress_csv": progress,
                 "config_json": config})


def _run_ray(pending, out, steps, workers, address, threads, log):
    ray, tune = import_ray()
    started = False
    if not ray.is_initialized():
        init_ray(ray, address, workers)
        started = True
    out_abs = os.path.abspath(out)
    specs = [dict(trial=t, trial_dir=os.path.join(out_abs, t["id"]), steps=steps,
                  threads=threads) for t in pending]
    failures = {}
    try:
        log(f"ray: {len(pending)} trials on {ray.cluster_resources().get('CPU', 0):g} CPUs"
            + (f" at {address}" if address else " (local instance)"))
        tuner = tune.Tuner(
            tune.with_resources(_ray_spec_trainable, {"cpu": 1}),
            param_space={"spec": tune.grid_search(specs)},
            tune_config=tune.TuneConfig(
                reuse_actors=True,  # one worker process per CPU, not one per trial
                trial_dirname_creator=lambda tr: tr.config["spec"]["trial"]["id"],
                trial_name_creator=lambda tr: tr.config["spec"]["trial"]["id"]),
            run_config=tune.RunConfig(name="tune", storage_path=os.path.join(out_abs, "_ray"),
                                      verbose=0, failure_config=tune.FailureConfig(max_failures=0)),
        )
        handler = signal.getsignal(signal.SIGINT)
        try:
            grid = tuner.fit()
        finally:  # Tune installs a SIGINT handler of its own and leaves it behind
            signal.signal(signal.SIGINT, handler)
        n = len(specs)
        for k, r in enumerate(grid, 1):
            spec = r.config["spec"]
            tid = spec["trial"]["id"]
            if r.error is not None:
                err = getattr(r.error, "cause", None) or r.error  # a RayTaskError's own exception
                failures[tid] = f"{type(err).__name__}: {err}".splitlines()[0]
                log(f"[{k}/{n}] {tid} failed: {failures[tid]}")
                continue
            res = json.loads(r.metrics["result_json"])
            d = os.path.join(out, tid)
            if not os.path.isfile(os.path.join(d, "result.json")):
                # the trial ran on a node whose disk the driver does not see
                os.makedirs(d, exist_ok=True)
                write_text(os.path.join(d, PROGRESS), r.metrics["progress_csv"])
                write_text(os.path.join(d, CONFIG), r.metrics["config_json"])
                write_json(os.path.join(d, "params.json"),
                            dict(spec["trial"], steps=steps, threads=threads))
                write_json(os.path.join(d, "result.json"), res)
            _log_result(log, tid, res, k, n)
    finally:
        if started:
            ray.shutdown()
    return failures


# ---------------------------------------------------------------- summary
def read_result(out, trial):
    path = os.path.join(out, trial["id"], "result.json")
    with open(path) as f:
        return json.load(f)


def write_summary(out, trials):
    """summary.csv from the result.json of every finished trial (grid order)."""
    rows = []
    for t in trials:
        if not is_done(out, t):
            continue
        r = read_result(out, t)
        row = {k: r.get(k) for k in SUMMARY_COLUMNS}
        row.update(trial=t["id"], env=t["env"], dim=r.get("dim"), seed=t["seed"],
                   params=json.dumps(t.get("params", {}), sort_keys=True))
        rows.append(row)
    text = io.StringIO()
    w = csv.DictWriter(text, fieldnames=SUMMARY_COLUMNS)
    w.writeheader()
    for row in rows:
        w.writerow({k: ("" if v is None else _csv(v)) for k, v in row.items()})
    write_text(os.path.join(out, "summary.csv"), text.getvalue())
    return rows
