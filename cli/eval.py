"""``hdpg eval``: returns, episode lengths and falls of a model's deterministic policy
(thin over :func:`hdpg.evaluate.evaluate`)."""
import json

import click

from ._options import (env_options, json_option, load_model_or_fail, make_env_or_fail,
                       model_argument, precision_option, seed_option)


@click.command("eval")
@model_argument
@click.option("--env", "env_id", default=None, help="Env id [default: the model's].")
@env_options
@click.option("--other-env", is_flag=True,
              help="Evaluate on an --env other than the one the model was trained on (its "
                   "shapes must still fit): without it, that is refused, since a policy run on "
                   "another task gives a number that means nothing.")
@click.option("--episodes", type=click.IntRange(min=1), default=10, show_default=True,
              help="Episodes to run.")
@seed_option
@precision_option
@json_option
@click.option("--video", type=click.Path(dir_okay=False), default=None,
              help="Also render the first --video-episodes episodes to FILE, an MP4 or a GIF "
                   "by its extension (pip install 'hdpg[video]'; headless, MuJoCo renders "
                   "with MUJOCO_GL=egl unless you set it).")
@click.option("--video-episodes", type=click.IntRange(min=1), default=1, show_default=True,
              help="Episodes in the video.")
@click.option("--video-fps", type=click.IntRange(min=1, max=100), default=30,
              show_default=True, help="Frames per second of simulated time, at most.")
@click.option("--force", is_flag=True, help="Overwrite --video's file if it exists.")
def eval_cmd(model, env_id, env_kwargs, gym_packages, episodes, seed, precision, as_json,
             other_env, video, video_episodes, video_fps, force):
    """Evaluate MODEL's deterministic policy (the mean action, clipped).

    Episode i is reset with seed SEED+i, so a given seed always plays the same
    episodes. An episode "ended early" (a fall) when the env terminated it before
    its time limit. With --json: the returns and lengths of every episode, the
    number of falls and the mean length.

    \b
    Examples:
      hdpg eval runs/Walker2d-v4-d1500-s0            # the folder's best_model.npz (else model.npz)
      hdpg eval model.npz --episodes 100 --json
      hdpg eval model.npz --env Walker2d-v5 --other-env --seed 7
      hdpg eval runs/Walker2d-v5-d1500-s0 --episodes 1 --video walker.mp4
    """
    if video:
        from hdpg import video as vid
        try:
            vid.check_path(video, force)
        except vid.VideoError as e:
            raise click.BadParameter(str(e), param_hint="--video") from None
        vid.headless_gl()  # before MuJoCo is imported
    from hdpg.agent import EnvError, ObservationError
    from hdpg.evaluate import evaluate
    m = load_model_or_fail(model)
    if env_id and m.env_id and env_id != m.env_id and not other_env:
        raise click.BadParameter(f"{model} was trained on {m.env_id}, not {env_id}; pass "
                                 f"--other-env to evaluate it there anyway", param_hint="--env")
    if not env_kwargs and not env_id:
        env_kwargs = m.env_kwargs  # the model's env as it was trained
    env_id = env_id or m.env_id
    if not env_id:
        raise click.BadParameter("the model names no env; pass one", param_hint="--env")
    if video:
        env_kwargs = dict(env_kwargs, render_mode="rgb_array")
    env = make_env_or_fail(env_id, env_kwargs=env_kwargs)
    try:
        try:
            m.set_env(env)
        except EnvError as e:
            raise click.ClickException(f"{model} does not fit --env {env_id}: {e}") from None
        precision = precision or m.config.precision  # the model's own, as in training
        try:
            policy = m.policy(precision)
        except ValueError as e:
            raise click.BadParameter(str(e), param_hint="--precision") from None
        played = vid.FrameRecorder(env, video_episodes, video_fps) if video else env
        try:
            res = evaluate(policy, played, episodes, seed)
            if video:
                vid.write(video, played.frames, played.fps)
        except (ObservationError, ValueError) as e:  # vid.VideoError is a ValueError
            raise click.ClickException(str(e)) from None
    finally:
        env.close()
    if as_json:
        click.echo(json.dumps({
            "env": env_id, "episodes": episodes, "mean_return": res.mean,
            "std_return": res.std, "precision": precision, "seed": seed, "model": model,
            "steps_trained": m.num_timesteps, "returns": list(res.returns),
            "lengths": list(res.lengths), "falls": res.falls, "mean_length": res.mean_length}))
    else:
        click.echo(f"{env_id}: mean return {res.mean:.2f} ± {res.std:.2f} over {episodes} "
                   f"episodes, {res.falls} ended early (mean length {res.mean_length:.0f} "
                   f"steps; {precision}, model trained {m.num_timesteps} steps)")
