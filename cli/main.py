"""The ``hdpg`` click group.

Each command lives in its own module of this package and is imported only
when it is run, so ``hdpg --help`` stays instant (no NumPy, no gymnasium).
To add a command: write ``cli/<name>.py`` with a click command, then add it
to ``COMMANDS`` below.
"""
import importlib

import click

# command name -> (module in hdpg.cli, attribute, one-line help)
COMMANDS = {
    "train": ("train", "train", "Train HDPG on a gymnasium env (checkpoints, resume)."),
    "eval": ("eval", "eval_cmd", "Mean and std of a model's return over episodes."),
    "predict": ("predict", "predict", "Observations on stdin -> deterministic actions on stdout."),
    "info": ("info", "info", "What a model file is: env, sizes, D, steps trained."),
    "report": ("report", "report", "Several run folders (seeds) in one table: IQM, CI, falls."),
    "export": ("export", "export", "A model -> the embeddable C runtime's binary or C array."),
    "bench": ("bench", "bench", "Speed, int16-vs-float32 accuracy and cost of the kernels."),
    "sweep": ("sweep", "sweep", "Train over a grid of envs, D, seeds, hyperparameters; Ray."),
    "tune": ("tune", "tune", "Search hyperparameters with Optuna: resumable, parallel, Ray."),
}


class LazyGroup(click.Group):
    """A group whose subcommands are imported on first use."""

    def list_commands(self, ctx):
        return sorted(COMMANDS)

    def get_command(self, ctx, name):
        if name not in COMMANDS:
            return None
        module, attr, _ = COMMANDS[name]
        return getattr(importlib.import_module(f"hdpg.cli.{module}"), attr)

    def format_commands(self, ctx, formatter):
        # Short help from the table, without importing every command.
        rows = [(name, COMMANDS[name][2]) for name in self.list_commands(ctx)]
        if rows:
            with formatter.section("Commands"):
                formatter.write_dl(rows)


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="hdpg")
def main():
    """HDPG: hyperdimensional policy-based RL for continuous control.

    A linear actor over a fixed random cosine encoding and a complex-exponential
    HDC regression critic, trained with PPO-style clipping and analytic
    gradients, on C kernels in float32 and int16 fixed point.
    """


if __name__ == "__main__":  # pragma: no cover
    main()
