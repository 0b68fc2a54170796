"""Hyperparameter search of HDPG on Optuna, in a real database (``hdpg tune``).

A study is Optuna's: its trials live in an RDB storage (SQLite by default, a
server database such as PostgreSQL for a cluster), so a second call with the same
storage and study name adds trials to it, a killed call loses no finished trial,
and ``optuna-dashboard URL`` shows it. This module supplies what Optuna does not
know: the search space (:data:`hdpg.search_space.DEFAULT_SPACE`, ranges inside each
HDPGConfig field's domain, or a space file), the objective, and where the trials run::

    from hdpg.tune import TuneSpec, run_study
    spec = TuneSpec(env="Hopper-v4", steps=300_000, seeds=3, storage="sqlite:///hopper.db",
                    study="hopper", folder="runs/tune/hopper")
    study = run_study(spec, trials=20, jobs=2)
    study.best_trial.params

A trial samples a point of the space and trains one model per seed (seeds 0..K-1
by default), each into a run folder ``<folder>/trial-NNNN/seed-S`` that ``hdpg
report`` reads. Its value is the IQM over the seeds of the final 100-episode
training mean (``objective="train"``) or of the final deterministic evaluation
(``"eval"``). Each seed evaluates the deterministic policy ``evaluations`` times;
every evaluation is reported to Optuna at the step ``k·steps + env_steps`` (seed
index k), so the median pruner compares a trial with the others on the same seed
at the same env step, and stops it there when it falls below their median.

:func:`hdpg.rerank.rerank` then trains the best few trials and the env's defaults on seeds that no
trial saw and ranks them on those alone (a study's best is flattered by its own seeds).

``jobs`` trials run at once, in that many processes on this machine, or as Ray
tasks on a cluster (``address``) that share the study through the storage. The
local processes are spawned, so a script that calls :func:`run_study` with
``jobs > 1`` needs the ``if __name__ == "__main__":`` guard of multiprocessing.
Optuna is the extra ``hdpg[tune]``; a missing one raises :class:`MissingExtra`
whose message says what to install.
"""
from __future__ import annotations

import dataclasses
import math
import os
import sys
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional

from .config import HDPGConfig
from .errors import MissingExtra, TuneError
from .search_space import DEFAULT_SPACE, check_space, suggest

OBJECTIVES = ("train", "eval")
# How long a trial may go without a heartbeat before another call marks it failed
# (a killed call's trial); the interval is how often a running trial beats.
HEARTBEAT_S, GRACE_S = 10, 60


def _import_optuna():
    try:
        import optuna
    except ImportError:
        raise MissingExtra('hdpg tune needs Optuna: pip install "hdpg[tune]"') from None
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    return optuna


# ---------------------------------------------------------------- the trial
@dataclass
class TuneSpec:
    """What a study trains: every trial of it the same env, budget and seeds."""
    env: str
    steps: int
    seeds: int
    storage: str
    study: str
    folder: str
    dim: Optional[int] = None
    objective: str = "train"
    evaluations: int = 5
    eval_episodes: int = 5
    space: Dict[str, Dict] = field(default_factory=lambda: check_space(DEFAULT_SPACE))
    sampler: str = "tpe"
    pruner: str = "median"
    startup_trials: int = 5
    prune_after: Optional[int] = None  # env steps of seed 0; None: its first evaluation
    seed: int = 0
    env_kwargs: Dict[str, Any] = field(default_factory=dict)

    def identity(self) -> Dict[str, Any]:
        """What a study's trials must share to be compared; stored with the study."""
        return dict(env=self.env, dim=self.dim, steps=self.steps, seeds=self.seeds,
                    objective=self.objective, evaluations=self.evaluations,
                    eval_episodes=self.eval_episodes, env_kwargs=self.env_kwargs)

    @property
    def eval_every(self) -> int:
        return max(1, self.steps // self.evaluations)


class EvalReporter:
    """A callback of one seed's training: keeps its last evaluation, reports each to the
    trial and stops training when Optuna says to prune it (not at the last seed's end: the
    trial's work is done then, and its value is worth keeping). Without a trial (the
    re-ranking's runs) it only keeps the last evaluation."""

    def __init__(self, trial=None, offset=0, end=None):
        self.trial, self.offset, self.end = trial, offset, end
        self.pruned_at = None
        self.last_eval = math.nan

    def __call__(self, model, stats):
        value = stats.get("eval_return")
        if value is None or value != value:
            return True
        self.last_eval = float(value)
        if self.trial is None:
            return True
        self.trial.report(self.last_eval, self.offset + model.num_timesteps)
        if model.num_timesteps != self.end and self.trial.should_prune():
            self.pruned_at = model.num_timesteps
            return False
        return True


def train_seed(spec: TuneSpec, params: Dict[str, Any], seed: int, run_dir: str, tag: Dict,
               callback) -> float:
    """Train ``params`` on one seed into the run folder ``run_dir``, evaluating as the study
    does (``callback`` sees each evaluation and may stop the run); the final 100-episode
    training mean."""
    from .agent import HDPG
    from .runfolder import RunFolder
    cfg = HDPGConfig.preset("default", env_id=spec.env,
                            **({"dim": spec.dim} if spec.dim else {}), **params)
    run = RunFolder(run_dir)
    run.create(exist_ok=True)
    model = HDPG(spec.env, config=cfg, seed=seed, env_kwargs=spec.env_kwargs)
    try:
        run.write_config(model, spec.steps, command=["hdpg tune", spec.study],
                         eval={"every": spec.eval_every, "episodes": spec.eval_episodes,
                               "seed": 0}, env_kwargs=spec.env_kwargs, tune=tag)
        run.train(model, spec.steps, checkpoint_every=None, eval_every=spec.eval_every,
                  eval_episodes=spec.eval_episodes, callback=callback)
    finally:
        model.close()
    return float(model.mean_return_100)


def seed_dir(spec: TuneSpec, number: int, seed: int) -> str:
    return os.path.join(spec.folder, f"trial-{number:04d}", f"seed-{seed}")


def objective(trial, spec: TuneSpec) -> float:
    """Train the trial's point on every seed and return the IQM of its objective;
    optuna.TrialPruned when the pruner stops it."""
    import optuna

    params = suggest(trial, spec.space)
    tag = {"study": spec.study, "trial": trial.number, "params": params}
    finals, evals = [], []
    for k in range(spec.seeds):
        reporter = EvalReporter(trial, k * spec.steps,
                             end=spec.steps if k == spec.seeds - 1 else None)
        final = train_seed(spec, params, k, seed_dir(spec, trial.number, k), tag, reporter)
        if reporter.pruned_at is not None:
            trial.set_user_attr("pruned_at", [k, reporter.pruned_at])
            raise optuna.TrialPruned(f"seed {k} at {reporter.pruned_at} steps")
        finals.append(final)
        evals.append(reporter.last_eval)
    trial.set_user_attr("final_mean_return_100", finals)
    trial.set_user_attr("eval_return", evals)
    from .report import iqm
    return iqm(finals if spec.objective == "train" else evals)


# ---------------------------------------------------------------- the study
def absolute_storage(url: str) -> str:
    """A SQLite URL with an absolute path (so that workers started elsewhere, Ray's
    among them, open the same file), its folder made; other URLs as given."""
    prefix = "sqlite:///"
    if url.startswith(prefix) and url[len(prefix):] not in ("", ":memory:"):
        path = os.path.abspath(url[len(prefix):])
        try:
            os.makedirs(os.path.dirname(path), exist_ok=True)
        except OSError as e:
            raise TuneError(f"cannot open the storage {url}: {e.strerror or e}") from None
        return prefix + path
    return url


def open_storage(url: str):
    """Optuna's RDBStorage at ``url`` with heartbeats (a killed call's running trial is
    marked failed by the next call); TuneError when it cannot be opened."""
    optuna = _import_optuna()
    import warnings
    kw = {"connect_args": {"timeout": 60}} if url.startswith("sqlite") else {}
    try:
        with warnings.catch_warnings():  # heartbeats are "experimental" in Optuna
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            return optuna.storages.RDBStorage(url, engine_kwargs=kw,
                                              heartbeat_interval=HEARTBEAT_S,
                                              grace_period=GRACE_S)
    except Exception as e:  # sqlalchemy's URL, driver and connection errors
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise TuneError(f"cannot open the storage {url}: {msg}") from None


def _sampler(spec: TuneSpec, worker: int, n_done: int):
    optuna = _import_optuna()
    # distinct for every worker and every call, and the same on a rerun of one history
    seed = spec.seed * 1_000_003 + n_done * 101 + worker
    if spec.sampler == "random":
        return optuna.samplers.RandomSampler(seed=seed)
    return optuna.samplers.TPESampler(n_startup_trials=spec.startup_trials, seed=seed)


def _pruner(spec: TuneSpec):
    optuna = _import_optuna()
    if spec.pruner == "none":
        return optuna.pruners.NopPruner()
    warmup = spec.eval_every if spec.prune_after is None else spec.prune_after
    return optuna.pruners.MedianPruner(n_startup_trials=spec.startup_trials,
                                       n_warmup_steps=warmup)


def create_study(spec: TuneSpec):
    """The study ``spec.study`` in ``spec.storage``, created or loaded; TuneError when an
    existing one trains something else (another env, budget, seeds or objective)."""
    optuna = _import_optuna()
    storage = open_storage(spec.storage)
    study = optuna.create_study(storage=storage, study_name=spec.study, direction="maximize",
                                load_if_exists=True)
    want = _json_round_trip(spec.identity())
    have = study.user_attrs.get("spec")
    if have is None:
        study.set_user_attr("spec", want)
        defaults = default_point(spec)
        if defaults is not None:  # the baseline: the first trial of a new study
            study.enqueue_trial(defaults, user_attrs={"defaults": True})
    elif have != want:
        diff = ", ".join(f"{k} {have.get(k)!r} (not {want.get(k)!r})" for k in want
                         if have.get(k) != want.get(k))
        raise TuneError(f"study {spec.study!r} in {spec.storage} tunes another setting: "
                        f"{diff}; use another --study")
    return study


def default_point(spec: TuneSpec) -> Optional[Dict[str, Any]]:
    """The env's defaults (what ``hdpg train`` would run) as a point of the space, or None
    when they lie outside it."""
    cfg = HDPGConfig.preset("default", env_id=spec.env)
    point = {name: getattr(cfg, name) for name in spec.space}
    for name, e in spec.space.items():
        v = point[name]
        if ("choices" in e and v not in e["choices"]) or \
                ("choices" not in e and not e["low"] <= v <= e["high"]):
            return None
    return point


def _json_round_trip(d):
    import json
    return json.loads(json.dumps(d))


def describe(trial) -> str:
    """One line of a finished trial: number, value or state, parameters."""
    params = ", ".join(f"{k}={_short(v)}" for k, v in trial.params.items())
    state = trial.state.name.lower()
    if state == "complete":
        head = f"trial {trial.number}: {trial.value:.1f}"
        if trial.user_attrs.get("defaults"):
            head += " (the env's defaults)"
    elif state == "pruned":
        k, at = trial.user_attrs.get("pruned_at", ["?", "?"])
        head = f"trial {trial.number}: pruned (seed {k} at {at} steps)"
    else:
        head = f"trial {trial.number}: {state}"
    return f"{head} ({params})"


def _short(v):
    return f"{v:.3g}" if isinstance(v, float) else str(v)


def _progress(log):
    def callback(study, trial):
        line = describe(trial)
        try:
            best = study.best_trial
            line += f"; best {best.value:.1f} (trial {best.number})"
        except ValueError:  # no complete trial yet
            pass
        log(line)
    return callback


def worker(spec: TuneSpec, n_trials: int, index: int = 0, log=None) -> None:
    """Run ``n_trials`` trials of the study in this process (a job, a Ray task)."""
    optuna = _import_optuna()
    log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
    storage = open_storage(spec.storage)
    study_id = storage.get_study_id_from_name(spec.study)
    n_done = len(storage.get_all_trials(study_id, deepcopy=False))
    study = optuna.load_study(study_name=spec.study, storage=storage,
                              sampler=_sampler(spec, index, n_done), pruner=_pruner(spec))
    if index > 0:
        wait_for_queue(storage, study_id)
    study.optimize(lambda t: objective(t, spec), n_trials=n_trials, catch=(ValueError,),
                   callbacks=[_progress(log)])


def wait_for_queue(storage, study_id: int, timeout_s: float = GRACE_S) -> bool:
    """Wait until the study has no enqueued (WAITING) trial, at most ``timeout_s``; True
    when none is left. Jobs other than the first call this before their first trial: on
    SQLite two processes can both pop the same enqueued trial (the env's defaults), and
    the second to finish it fails with "Trial#0 has already finished" (optuna/optuna
    issues 4002 and 4621), so the first job alone takes the queue."""
    import time

    waiting = (_import_optuna().trial.TrialState.WAITING,)
    deadline = time.monotonic() + timeout_s
    while storage.get_all_trials(study_id, deepcopy=False, states=waiting):
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.2)
    return True


def _shares(trials: int, jobs: int) -> List[int]:
    """``trials`` split over at most ``jobs`` workers (no worker with none)."""
    jobs = min(jobs, trials)
    return [trials // jobs + (1 if i < trials % jobs else 0) for i in range(jobs)]


def run_study(spec: TuneSpec, trials: int, jobs: int = 1, address: Optional[str] = None,
              log=None):
    """Add ``trials`` trials to the study, ``jobs`` at a time: in this process (1), in
    that many local processes, or as Ray tasks at ``address``. Returns the study
    (``trials`` = 0 only opens it, creating it if new)."""
    if trials < 0 or jobs < 1:
        raise TuneError("trials must be at least 0 and jobs at least 1")
    spec = absolute_spec(spec)
    study = create_study(spec)
    if trials == 0:
        return study
    shares = _shares(trials, jobs)
    if address:
        _run_ray(spec, shares, address, log)
    elif len(shares) == 1:
        worker(spec, shares[0], 0, log)
    else:
        import multiprocessing
        ctx = multiprocessing.get_context("spawn")  # the driver may hold threads
        procs = [ctx.Process(target=worker, args=(spec, n, i)) for i, n in enumerate(shares)]
        for p in procs:
            p.start()
        for p in procs:
            p.join()
        failed = [p.exitcode for p in procs if p.exitcode]
        if failed:
            raise TuneError(f"{len(failed)} of {len(procs)} jobs failed (exit codes {failed}); "
                            f"the finished trials are in {spec.storage}")
    return study


def absolute_spec(spec: TuneSpec) -> TuneSpec:
    """The spec with an absolute storage and folder (what workers elsewhere can open)."""
    return dataclasses.replace(spec, storage=absolute_storage(spec.storage),
                               folder=os.path.abspath(spec.folder))


def _ray_worker(spec, n_trials, index):
    worker(spec, n_trials, index)
    return n_trials


def _run_ray(spec: TuneSpec, shares: List[int], address: str, log) -> None:
    """One Ray task per job, each running its share of trials against the storage."""
    for _ in run_tasks(_ray_worker, [(spec, n, i) for i, n in enumerate(shares)],
                        len(shares), address):
        pass


def run_tasks(fn, tasks: List[tuple], jobs: int, address: Optional[str]):
    """``fn(*task)`` for each task, ``jobs`` at a time, yielding results as they finish: in
    this process (one job), in spawned processes, or as Ray tasks at ``address``."""
    if not tasks:
        return
    if address:
        from .sweep import import_ray, init_ray
        ray, _ = import_ray()
        started = not ray.is_initialized()
        if started:
            init_ray(ray, None if address == "local" else address, jobs)
        try:
            remote = ray.remote(num_cpus=1)(fn)
            pending = [remote.remote(*task) for task in tasks]
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                yield ray.get(done[0])
        finally:
            if started:
                ray.shutdown()
    elif jobs == 1 or len(tasks) == 1:
        for task in tasks:
            yield fn(*task)
    else:
        import multiprocessing
        with multiprocessing.get_context("spawn").Pool(min(jobs, len(tasks))) as pool:
            yield from pool.imap_unordered(_star, [(fn, task) for task in tasks])


def _star(fn_task):
    fn, task = fn_task
    return fn(*task)


# -------------------------------------------------------------- the results
def summary(study, spec: TuneSpec) -> Dict[str, Any]:
    """The study as one JSON-able object: its setting, the best trial, every trial."""
    rows = []
    for t in study.get_trials(deepcopy=False):
        complete = t.state.name == "COMPLETE"  # a pruned trial's value is its last report
        attrs = {k: t.user_attrs[k] for k in ("defaults", "final_mean_return_100",
                                              "eval_return", "pruned_at") if k in t.user_attrs}
        rows.append(dict(number=t.number, state=t.state.name.lower(),
                         value=t.value if complete else None, params=dict(t.params), **attrs))
    complete = [r for r in rows if r["state"] == "complete"]
    best = max(complete, key=lambda r: r["value"]) if complete else None
    return dict(study=spec.study, storage=spec.storage, setting=spec.identity(), best=best,
                trials=rows)


def format_table(s: Dict[str, Any]) -> str:
    """The study's trials as a text table, best first, the unfinished last; the env's
    defaults (the first trial of a study) marked with a *."""
    rows = sorted(s["trials"], key=lambda r: (r["value"] is None, -(r["value"] or 0)))
    names = sorted({k for r in rows for k in r["params"]})
    head = ["trial", "state", "value"] + names
    body = [[str(r["number"]) + ("*" if r.get("defaults") else ""), r["state"],
             "" if r["value"] is None else f"{r['value']:.1f}"]
            + [_short(r["params"][k]) if k in r["params"] else "" for k in names] for r in rows]
    return text_table(head, body)


def text_table(head: List[str], body: List[List[str]]) -> str:
    """Rows of strings as right-aligned columns under a header line."""
    widths = [max(len(x) for x in col) for col in zip(head, *body)]
    return "\n".join("  ".join(x.rjust(w) for x, w in zip(line, widths))
                     for line in [head] + body)


def best_hyperparams(s: Dict[str, Any], spec: TuneSpec,
                     chosen: Optional[Dict[str, Any]] = None) -> Dict[str, Dict[str, Any]]:
    """The best trial's point (or ``chosen``'s, a re-ranking's row) as hyperparameter file
    tables (hdpg.hyperparams): one table named after the env id, holding D and the
    parameters searched."""
    chosen = chosen or s["best"]
    if chosen is None:
        raise TuneError(f"study {spec.study!r} has no finished trial yet")
    values = {**({"dim": spec.dim} if spec.dim else {}), **chosen["params"]}
    return {spec.env.rpartition(":")[2]: values}
