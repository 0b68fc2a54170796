"""``hdpg eval``: mean and std of the return of a model's deterministic policy."""
import json
import math

import click

from ._options import (json_option, load_model_or_fail, make_env_or_fail, model_argument,
                       precision_option, seed_option)


def evaluate(policy, env, episodes, seed):
    """Returns of ``episodes`` episodes of ``policy`` (rows -> actions) on ``env``."""
    import numpy as np
    from hdpg.agent import ObservationError
    returns = []
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        total, done = 0.0, False
        while not done:
            obs = np.asarray(obs, np.float64)
            if not np.all(np.isfinite(obs)):
                raise ObservationError(f"episode {i}: the env returned an observation "
                                       f"holding NaN or inf")
            action = policy(obs.reshape(1, -1))[0]
            obs, r, term, trunc, _ = env.step(action)
            total += float(r)
            done = term or trunc
        returns.append(total)
    return returns


@click.command("eval")
@model_argument
@click.option("--env", "env_id", default=None, help="Env id [default: the model's].")
@click.option("--episodes", type=click.IntRange(min=1), default=10, show_default=True,
              help="Episodes to run.")
@seed_option
@precision_option
@json_option
def eval_cmd(model, env_id, episodes, seed, precision, as_json):
    """Evaluate MODEL's deterministic policy (the mean action, clipped).

    Episode i is reset with seed SEED+i, so a given seed always plays the same
    episodes.

    \b
    Examples:
      hdpg eval runs/Walker2d-v4-d1500-s0/model.npz
      hdpg eval model.npz --episodes 100 --json
      hdpg eval model.npz --env Walker2d-v5 --seed 7
    """
    import numpy as np
    from hdpg.agent import EnvError, ObservationError
    m = load_model_or_fail(model)
    env_id = env_id or m.env_id
    if not env_id:
        raise click.BadParameter("the model names no env; pass one", param_hint="--env")
    env = make_env_or_fail(env_id)
    try:
        try:
            m.set_env(env)
        except EnvError as e:
            raise click.ClickException(f"{model} does not fit --env {env_id}: {e}") from None
        try:
            policy = m.policy(precision)
        except ValueError as e:
            raise click.BadParameter(str(e), param_hint="--precision") from None
        try:
            returns = evaluate(policy, env, episodes, seed)
        except ObservationError as e:
            raise click.ClickException(str(e)) from None
    finally:
        env.close()
    mean = float(np.mean(returns))
    std = float(np.std(returns))
    if as_json:
        click.echo(json.dumps({
            "env": env_id, "episodes": episodes, "mean_return": mean, "std_return": std,
            "precision": precision, "seed": seed, "model": model,
            "steps_trained": m.num_timesteps, "returns": returns}))
    else:
        click.echo(f"{env_id}: mean return {mean:.2f} ± {std:.2f} over {episodes} episodes "
                   f"({precision}, model trained {m.num_timesteps} steps)")
