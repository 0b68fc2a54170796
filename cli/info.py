"""``hdpg info``: what a model file is (a model.npz, or an exported blob)."""
import json
import os
import zlib

import click

from ._options import json_option, load_model_or_fail, model_argument


@click.command("info")
@model_argument
@json_option
def info(model, as_json):
    """Describe MODEL: env, sizes, D, the precision it was trained in, steps trained, σ,
    format version; or, for a
    blob of `hdpg export --format bin`, its format version, sizes, number formats,
    whether it has the critic, its size and checksum.

    \b
    Examples:
      hdpg info runs/Walker2d-v4-d1500-s0/model.npz
      hdpg info model.npz --json
      hdpg info policy.bin
    """
    from hdpg.export import read_blob
    blob = read_blob(model)   # None: a model.npz, or a path load_model_or_fail explains
    if blob is not None:
        _describe_blob(model, blob, as_json)
        return
    m = load_model_or_fail(model)
    meta = m.meta
    d = {
        "model": model, "env": m.env_id, "obs_size": m.n, "action_size": m.m, "dim": m.dim,
        "steps_trained": m.num_timesteps, "updates": m.num_updates, "episodes": m.episodes,
        "mean_return_100": m.mean_return_100, "sigma": [float(s) for s in m.actor.sigma],
        "precision": m.config.precision, "seed": m.seed, "format_version": meta["format_version"],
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
        (f"precision:      {d['precision']} (trained in; eval and predict play it unless "
         f"--precision says otherwise)"),
        f"trained:        {d['steps_trained']} steps, {d['updates']} updates, "
        f"{d['episodes']} episodes",
        f"mean return:    {d['mean_return_100']:.2f} (last {len(m.recent_returns)} episodes)",
        f"sigma:          {sig}",
        f"seed:           {d['seed']}",
        f"format version: {d['format_version']} (written by hdpg {d['hdpg_version']})",
    ]
    click.echo("\n".join(lines))


def _describe_blob(path, blob, as_json):
    from hdpg.export import ExportError, parse_blob
    try:
        h, _ = parse_blob(blob)
    except ExportError as e:
        raise click.ClickException(f"{path}: an hdpg model blob, but not a valid one: {e}") \
            from None
    d = {"model": os.fspath(path), "kind": "exported blob", "format_version": h["version"],
         "precision": h["precision"], "obs_size": h["n"], "action_size": h["m"], "dim": h["D"],
         "critic": h["critic"], "action_bounds": h["bounds"], "size_bytes": len(blob),
         "crc32": f"{zlib.crc32(blob):08x}", "obs_clip": h["obs_clip"],
         "projection": "generated" if h["generated"] else "stored"}
    if h["generated"]:
        d.update(projection_seed=h["gen_seed"], projection_mult=h["gen_mult"])
    if h["precision"] == "int16":
        d.update(s_frac=h["s_frac"], h_frac=h["h_frac"], m_frac=h["m_frac"],
                 out_frac=h["out_frac"], table_bits=h["lut_bits"])
    if as_json:
        click.echo(json.dumps(d))
        return
    formats = (f"s Q{d['s_frac']}, H Q{d['h_frac']} (turns), M Q{d['m_frac']}, actions "
               f"Q{d['out_frac']}, cosine table {2 ** d['table_bits']} entries"
               if h["precision"] == "int16" else "IEEE binary32")
    projection = (f"generated on the board (seed {d['projection_seed']}, multiplier "
                  f"{d['projection_mult']})" if h["generated"] else "stored (H and B)")
    click.echo("\n".join([
        f"model:          {path} (an exported blob, hdpg export)",
        f"format version: {d['format_version']}    precision: {d['precision']}",
        f"observation:    {d['obs_size']}    action: {d['action_size']}    D: {d['dim']}",
        f"number formats: {formats}",
        f"critic:         {'yes' if d['critic'] else 'no'}    action bounds: "
        f"{'yes' if d['action_bounds'] else 'no'}    obs clip: {d['obs_clip']:g}",
        f"projection:     {projection}",
        f"size:           {d['size_bytes']} bytes, CRC-32 {d['crc32']} (checksums verified)",
    ]))
