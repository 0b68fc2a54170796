"""One ``learn()`` call, top-down: :func:`learn` -> :func:`collect_rollouts` ->
:func:`train`, as Stable-Baselines3's ``OnPolicyAlgorithm``.

Each batch: σ for the batch and its Gaussian noise drawn (hdpg/actor.py), the
batch collected under the model as it stands (hdpg/collect.py, or the worker
processes of hdpg/workers.py), the callbacks told, then one update
(hdpg/update.py), after which the observation statistics take the batch in.

The model (hdpg.agent.HDPG) holds all the state; this module holds none.
"""
import time

from .callbacks import make_callback
from .collect import SingleEnvCollector, VectorEnvCollector, merge_rows, nonfinite_error
from .env import is_vector_env, resets_ended_envs
from .interrupt import SigintGuard
from .update import begin_batch, make_learner, update
from .workers import NO_MERGE_IN_WORKERS, WorkerCollector, WorkerPool


def make_collector(model, env):
    """The collector for ``env`` and ``model``'s sizes: worker processes (which run the
    model's backend), a vector env or a single env."""
    n, m, D = model.n, model.m, model.dim
    if isinstance(env, WorkerPool):
        if model.config.obs_norm_every and model.normalizer.enabled:
            # refused here, when the env is attached, rather than at the first batch
            raise ValueError(NO_MERGE_IN_WORKERS)
        return WorkerCollector(env, n, m, D, model.backend, model.normalizer.clip)
    if is_vector_env(env):
        return VectorEnvCollector(env, env.num_envs, n, m, D, model.act_low, model.act_high,
                                  resets_ended_envs(env))
    return SingleEnvCollector(env, n, m, D, model.act_low, model.act_high)


def learn(model, total, callback=None, progress_bar=False):
    """Train ``model`` for ``total`` more env steps, in batches of ``update_every``
    (the last one shorter if needed), each followed by one update.

    ``callback`` is what hdpg.callbacks.make_callback accepts. SIGINT finishes the
    running update or drops the partial batch (the model stays at the last update),
    then raises KeyboardInterrupt; a batch a callback's ``on_rollout_end`` refuses
    is counted, not trained on, and ends the call.
    """
    T_full = -(-model.config.update_every // model.num_envs)
    full = model.collector.make_buffer(T_full)
    learner = make_learner(model, T_full)
    target = model.num_timesteps + total
    cb = make_callback(callback, progress_bar)
    cb.init_callback(model)
    start_steps, t0 = model.num_timesteps, time.perf_counter()
    cb.on_training_start(target)
    with SigintGuard() as stop:
        try:
            if model.collector.obs is None:
                model.collector.reset(int(model.rng.integers(2 ** 31 - 1)))
                model.reward_scaler.reset_returns(model.num_envs)  # new episodes
            while model.num_timesteps < target and not stop[0]:
                remaining = -(-(target - model.num_timesteps) // model.num_envs)
                buf = full.truncate(min(T_full, remaining))
                cb.on_rollout_start()
                progress = model.num_timesteps / target  # lr_anneal's clock
                if not collect_rollouts(model, learner, buf, stop):
                    break  # interrupted: the batch is dropped
                if not cb.on_rollout_end(buf.T * buf.K):
                    break  # a callback stopped training: this batch is not trained on
                stats = train(model, learner, buf, progress)
                elapsed = max(time.perf_counter() - t0, 1e-9)
                stats["steps_per_s"] = (model.num_timesteps - start_steps) / elapsed
                model.last_stats = stats
                if not cb.on_update(stats):
                    break
        finally:
            cb.on_training_end()
    if stop[0]:
        model.collector.obs = None  # the envs are mid-episode; start afresh next time
        raise KeyboardInterrupt


def collect_rollouts(model, learner, buf, stop):
    """Fill ``buf`` with one batch and count its steps and finished episodes; True, or
    False when interrupted (``stop``), with the RNG and the normaliser then as before
    the batch. An observation holding NaN or inf raises ObservationError."""
    cfg, norm = model.config, model.normalizer
    rng_state = model.rng.bit_generator.state
    norm_state = norm.state() if cfg.obs_norm_every else None
    start_batch(model, learner, buf)
    every = cfg.obs_norm_every if norm.enabled else 0
    try:
        finished = model.collector.collect(buf, model.bound(), stop, merge_rows(norm, buf),
                                           every)
    except ValueError as e:
        err = nonfinite_error(e, model.num_timesteps)
        if err is not None:
            raise err from None
        raise
    if finished is None:
        model.rng.bit_generator.state = rng_state
        if norm_state is not None:
            norm.set_state(*norm_state.values())
        return False
    model._last_batch = (buf, finished)  # SB3Callback replays its steps (rollout_locals)
    model.ep_info_buffer.extend(finished)
    model.recent_returns.extend(ep["r"] for ep in finished)
    model.episodes += len(finished)
    model.num_timesteps += buf.T * buf.K
    return True


def start_batch(model, learner, buf):
    """σ for the batch (the learner's schedule), its noise drawn, ``buf`` emptied."""
    begin_batch(learner, model)
    model.actor.draw_noise(buf, model.rng)
    buf.reset()


def train(model, learner, buf, progress):
    """One update from the complete batch ``buf`` by ``learner`` (hdpg/update.py;
    ``progress``: the fraction of the learn() call's target done before it); the
    update's stats."""
    stats = update(learner, model, buf, progress)
    model.num_updates += 1
    stats.update(env_steps=model.num_timesteps, updates=model.num_updates,
                 episodes=model.episodes, mean_return_100=model.mean_return_100,
                 sigma=float(model.actor.sigma.mean()))
    return stats
