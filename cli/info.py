"""``hdpg info``: what a model file is."""
import json

import click

from ._options import json_option, load_model_or_fail, model_argument


@click.command("info")
@model_argument
@json_option
def info(model, as_json):
    """Describe MODEL: env, sizes, D, steps trained, σ, format version.

    \b
    Examples:
      hdpg info runs/Walker2d-v4-d1500-s0/model.npz
      hdpg info model.npz --json
    """
    m = load_model_or_fail(model)
    meta = m.meta
    d = {
        "model": model, "env": m.env_id, "obs_size": m.n, "action_size": m.m, "dim": m.dim,
        "steps_trained": m.num_timesteps, "updates": m.num_updates, "episodes": m.episodes,
        "mean_return_100": m.mean_return_100, "sigma": [float(s) for s in m.actor.sigma],
        "seed": m.seed, "format_version": meta["format_version"],
        "hdpg_version": meta["hdpg_version"], "hyperparameters": m.config.to_dict(),
    }
    if as_json:
        click.echo(json.dumps(d))
        return
    sig = ", ".join(f"{s:.4g}" for s in d["sigma"])
    lines = [
        f"model:          {model}",
        f"env:            {d['env']}",
        f"observation:    {d['obs_size']}    action: {d['action_size']}    D: {d['dim']}",
        f"trained:        {d['steps_trained']} steps, {d['updates']} updates, "
        f"{d['episodes']} episodes",
        f"mean return:    {d['mean_return_100']:.2f} (last {len(m.recent_returns)} episodes)",
        f"sigma:          {sig}",
        f"seed:           {d['seed']}",
        f"format version: {d['format_version']} (written by hdpg {d['hdpg_version']})",
    ]
    click.echo("\n".join(lines))
