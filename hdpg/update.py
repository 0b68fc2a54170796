"""One update from a collected batch, in C: csrc/learn.c through hdpg._learn.Learner.

The algorithm is docs/algorithm.md's and csrc/hdpg_learn.h lists its steps:
the rewards (raw, or scaled by the running std of the discounted return), GAE(λ)
advantages and the critic's targets, the actor's clipped-gradient epochs with
Adam and the rate's annealing, the critic's passes of paper eq. 6 (float32, or
int16 with its int32 master copy), the observation statistics' merge, and σ's
schedule for the next batch. The C code updates the model's own arrays in place
(:func:`learn_state` names them); this module only binds them. With
``parallel_update`` the critic's phase runs in a second thread while the actor's
runs (the kernels release the GIL); the result is the same bits either way.

The NumPy reference the C is tested against is hdpg/reference_update.py.
"""
from ._learn import Learner

__all__ = ["Learner", "make_learner", "learn_state", "begin_batch", "update"]


def make_learner(model, T_max):
    """The learner of ``model``'s sizes and config, for batches of up to T_max steps of
    its envs (its scratch: a few arrays of T_max·K samples)."""
    return Learner(model.config, model.n, model.m, model.dim, model.num_envs, T_max)


def learn_state(model):
    """The arrays an update reads and writes, by the learner's names (views, no copies)."""
    a, norm, rs = model.actor, model.normalizer, model.reward_scaler
    state = dict(Ct=a.C.T, adam_m=a.adam_m.T, adam_v=a.adam_v.T, log_sigma=a.log_sigma,
                 sigma=a.sigma32, sigma_m=a.sigma_m, sigma_v=a.sigma_v, steps=a.adam_steps,
                 obs_mean=norm.mean, obs_var=norm.var, obs_count=norm.count_array,
                 obs_mean32=norm.mean32, obs_inv_std32=norm.inv_std32,
                 ret_running=rs.returns_for(model.num_envs), ret_stats=rs.stats_array,
                 rng=model.learn_rng)
    first, second = model.critic.master
    if model.config.precision == "int16":
        state.update(W_re=first, W_im=second)
    else:
        state.update(M_re=first, M_im=second)
    return state


def begin_batch(learner, model):
    """σ for the batch about to be collected (the schedule by env steps), in place."""
    learner.begin_batch(learn_state(model), float(model.num_timesteps))


def update(learner, model, buf, progress=0.0):
    """Update ``model`` from the complete batch ``buf``; ``progress`` is the fraction of
    the run's steps done before it (``lr_anneal``). Returns the update's diagnostics."""
    return learner.update(learn_state(model), buf, float(progress),
                          parallel=model.config.parallel_update)

