"""Options shared by the commands, and the hyperparameter options generated
from :class:`hdpg.config.HDPGConfig` (one option per field, its help and its click
type from the field's metadata), so that hyperparameters and their domains are
listed in one place only.

Only the dataclass module is imported here (it is pure Python), so ``--help``
stays instant.
"""
import dataclasses

import click

from hdpg.config import PRESETS, HDPGConfig, boolean

HDPG_FIELDS = {f.name: f for f in dataclasses.fields(HDPGConfig)}


def _option_for(f):
    """A click option for one dataclass field; its default is None (= not given).

    The option's type is the field's constraint (``metadata["check"]``) as a click
    type, so the CLI refuses what HDPGConfig.validate() would refuse; a bool field
    is a --name/--no-name flag.
    """
    name = "--" + f.name.replace("_", "-")
    default = f.default
    help_text = f.metadata.get("help", "")
    if default is not None:
        help_text += f"  [default: {default:g}]" if isinstance(default, float) and \
            not isinstance(default, bool) else f"  [default: {default}]"
    check = f.metadata["check"]
    if check is boolean:
        return click.option(f"{name}/--no-{f.name.replace('_', '-')}", f.name, default=None,
                            help=help_text)
    return click.option(name, f.name, type=check.click_type(), default=None, help=help_text)


# --help's sections of a command with hyperparameters: option name -> section; the
# other hyperparameters are "Algorithm", the other options "Run".
SECTIONS = ("Run", "Evaluation", "Algorithm", "Precision")
SECTION_OF = {"eval_every": "Evaluation", "eval_episodes": "Evaluation",
              "precision": "Precision", "projection": "Precision", "preset": "Algorithm",
              **{name: "Algorithm" for name in HDPG_FIELDS if name not in ("precision",
                                                                            "projection")}}


class SectionedCommand(click.Command):
    """A command whose --help lists its options in SECTIONS (run, evaluation, the
    algorithm's hyperparameters, precision) instead of one flat list."""

    def format_options(self, ctx, formatter):
        rows = {name: [] for name in SECTIONS}
        for param in self.get_params(ctx):
            record = param.get_help_record(ctx)
            if record is not None:
                rows[SECTION_OF.get(param.name, "Run")].append(record)
        for name in SECTIONS:
            if rows[name]:
                with formatter.section(f"{name} options"):
                    formatter.write_dl(rows[name])


def config_options(func):
    """Decorate a command with one option per HDPGConfig field (plus --preset)."""
    for f in reversed(dataclasses.fields(HDPGConfig)):
        func = _option_for(f)(func)
    func = click.option("--preset", type=click.Choice(sorted(PRESETS)), default="default",
                        show_default=True,
                        help="Hyperparameter preset; 'paper' is the paper's literal recipe. "
                             "Options given explicitly override it.")(func)
    return func


def config_overrides(kwargs):
    """Pop the hyperparameter options from a command's kwargs: {field: value} of those given."""
    out = {}
    for f in dataclasses.fields(HDPGConfig):
        v = kwargs.pop(f.name, None)
        if v is not None:
            out[f.name] = v
    return out


def _is_hyperparams_file(item):
    import os
    return os.path.isfile(item) or item.endswith(".toml") or ":" not in item


hyperparams_option = click.option(
    "--hyperparams", "hyperparams", multiple=True, metavar="FILE|KEY:VALUE",
    help="Hyperparameters from a file (TOML tables by env, the format of the per-env "
         "defaults hdpg ships and of `hdpg tune --out`; the env's table is applied) or as "
         "rl-zoo3's key:value items (e.g. --hyperparams lr:3e-4); repeat for more. Over "
         "the preset and the per-env defaults, under explicit options; config.json "
         "records what was applied.")


def resolve_hyperparams(items, env_id):
    """``(values, record)`` of the --hyperparams given: the env's table of each file, then
    the key:value items (later ones win); ``record`` says where each came from, for
    config.json. A file that cannot be read, has no table for the env, or names an
    unknown hyperparameter is a BadParameter."""
    from hdpg.config import check_values, read_hyperparams
    from hdpg.hyperparams import HyperparamsError, lookup, parse_items
    values, record = {}, []
    try:
        for item in items:
            if _is_hyperparams_file(item):
                table, got = lookup(read_hyperparams(item), env_id)
                if table is None:
                    raise HyperparamsError(f"{item} has no table for {env_id} (a table is "
                                           f"named after an env id or its family)")
                record.append({"file": item, "table": table, "values": got})
            else:
                got = parse_items([item], check_values)
                record.append({"item": item, "values": got})
            values.update(got)
    except ValueError as e:
        raise click.BadParameter(str(e), param_hint="--hyperparams") from None
    return values, record


def build_config(preset, overrides, env_id=None):
    """HDPGConfig from a preset, the env's defaults and explicit options; a bad value is a
    BadParameter."""
    try:
        return HDPGConfig.preset(preset, env_id=env_id, **overrides)
    except ValueError as e:
        name = str(e).split("=", 1)[0]
        raise click.BadParameter(str(e), param_hint="--" + name.replace("_", "-")) from None


class ModelPath(click.Path):
    """A model file, or a run folder (``hdpg train --out``), which stands for the model
    it delivers: best_model.npz, the model of its best deterministic evaluation during
    training, when it has one (a run with --eval-every), else model.npz, the last. A
    folder's best model is said on stderr in one line; pass FOLDER/model.npz for the last.
    (On ten held-out seeds at 1M steps the best model falls in 20% of the deterministic
    episodes on Walker2d and 23% on Hopper, the last in 38% and 51%: docs/results.md.)"""

    def __init__(self):
        super().__init__(exists=True, dir_okay=True)

    def convert(self, value, param, ctx):
        import os

        from hdpg.runformat import BEST, MODEL
        path = super().convert(value, param, ctx)
        if not os.path.isdir(path):
            return path
        best, last = os.path.join(path, BEST), os.path.join(path, MODEL)
        if os.path.isfile(best):
            click.echo(f"{path}: its best model, {BEST} (the best deterministic evaluation "
                       f"during training); {last} is the last", err=True)
            return best
        if not os.path.isfile(last):
            self.fail(f"{path} is a folder without a {MODEL}; pass a model file "
                      f"(a run folder holds {MODEL} and {BEST})", param, ctx)
        return last


model_argument = click.argument("model", type=ModelPath())
seed_option = click.option("--seed", type=int, default=0, show_default=True,
                           help="Seed of every random draw.")
precision_option = click.option(
    "--precision", type=HDPG_FIELDS["precision"].metadata["check"].click_type(),
    default=None,
    help="Arithmetic of the policy (int16: the FPGA fixed-point model) [default: the "
         "precision the model was trained in, as `hdpg info` shows].")
json_option = click.option("--json", "as_json", is_flag=True,
                           help="Print one JSON object on stdout instead of text.")


def load_model_or_fail(path, env=None, num_envs=None):
    """HDPG.load with every failure turned into a one-line ClickException."""
    from hdpg.agent import HDPG, EnvError
    from hdpg.modelio import ModelFormatError
    try:
        return HDPG.load(path, env=env, num_envs=num_envs)
    except (ModelFormatError, FileNotFoundError) as e:
        raise click.ClickException(str(e)) from None
    except EnvError as e:
        raise click.ClickException(f"{path} does not fit the env: {e}") from None


def make_env_or_fail(env_id, num_envs=1, env_kwargs=None):
    """An env for --env (hdpg.env.make_env), a BadParameter naming the problem otherwise."""
    from hdpg.env import EnvError, check_spaces, make_env
    try:
        env = make_env(env_id, num_envs, env_kwargs=env_kwargs)
    except EnvError as e:
        raise click.BadParameter(str(e), param_hint="--env") from None
    except Exception as e:  # a registered env that fails to build (missing dependency)
        raise click.BadParameter(f"cannot make env {env_id!r}: {type(e).__name__}: {e}",
                                 param_hint="--env") from None
    try:
        check_spaces(env)
        _probe_env(env_id, env_kwargs)
    except EnvError as e:
        env.close()
        raise click.BadParameter(f"{env_id}: {e}", param_hint="--env") from None
    except click.BadParameter:
        env.close()
        raise
    return env


def _probe_env(env_id, env_kwargs):
    """One reset and one step of a separate copy of the env, so that an argument the
    constructor takes but the env cannot use (forward_reward_weight:abc,
    reset_noise_scale:-1) is a one-line error before anything is written, not a
    traceback from inside the first batch."""
    import gymnasium as gym
    import numpy as np

    from hdpg.env import env_spec
    kwargs = dict(env_kwargs or {})
    kwargs.pop("render_mode", None)
    env = None
    try:
        env = gym.make(env_spec(env_id), **kwargs)
        env.reset(seed=0)
        space = env.action_space
        env.step(np.clip(np.zeros(space.shape, space.dtype), space.low, space.high))
    except Exception as e:
        given = " ".join(f"{k}:{v!r}" for k, v in kwargs.items())
        raise click.BadParameter(
            f"{env_id} fails on its first reset and step"
            + (f" with --env-kwargs {given}" if given else "") + f": {type(e).__name__}: {e}",
            param_hint="--env-kwargs" if given else "--env") from None
    finally:
        if env is not None:
            env.close()


def _env_kwargs(ctx, param, items):
    """rl-zoo3's --env-kwargs: "key:value" items, each value a Python literal (a number,
    True, None, a quoted string, a list...) where it parses as one, else the text."""
    import ast
    out = {}
    for item in items:
        key, sep, text = item.partition(":")
        if not sep or not key:
            raise click.BadParameter(f"{item!r}: expected key:value", param=param)
        try:
            out[key] = ast.literal_eval(text)
        except (ValueError, SyntaxError):
            out[key] = text
    return out


def _gym_packages(ctx, param, names):
    """Import each package that registers envs (rl-zoo3's --gym-packages)."""
    from hdpg.env import EnvError, import_env_module
    for name in names:
        try:
            import_env_module(name)
        except EnvError as e:
            raise click.BadParameter(str(e), param=param) from None
    return list(names)


def env_options(func):
    """--env-kwargs and --gym-packages (rl-zoo3's), for the commands that make an env."""
    func = click.option("--gym-packages", multiple=True, callback=_gym_packages,
                        is_eager=True, metavar="MODULE",
                        help="Import this package first (it registers envs); repeat for "
                             "more. --env module:EnvId does the same for one env.")(func)
    return click.option("--env-kwargs", multiple=True, callback=_env_kwargs, metavar="KEY:VALUE",
                        help="Keyword argument of the env's constructor, as rl-zoo3 takes "
                             "them (e.g. --env-kwargs forward_reward_weight:2.0 "
                             "--env-kwargs render_mode:None); saved with the model.")(func)
