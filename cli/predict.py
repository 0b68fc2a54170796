"""``hdpg predict``: observations on stdin, deterministic actions on stdout."""
import math
import re
import sys

import click

from ._options import load_model_or_fail, model_argument, precision_option


@click.command("predict")
@model_argument
@precision_option
def predict(model, precision):
    """Read raw observations from stdin, one per line (whitespace-separated
    numbers), and write MODEL's deterministic action for each, one line of
    space-separated %.9g values, flushed per line. Blank lines are skipped.
    The host twin of the embedded runner.

    \b
    Examples:
      echo "0.1 0 0.02 -0.3" | hdpg predict model.npz
      hdpg predict model.npz < observations.txt > actions.txt
    """
    import numpy as np
    m = load_model_or_fail(model)
    precision = precision or m.config.precision  # the model's own, as in training
    try:
        policy = m.policy(precision)
    except ValueError as e:
        raise click.BadParameter(str(e), param_hint="--precision") from None
    out = sys.stdout
    for lineno, line in enumerate(sys.stdin, 1):
        fields = line.split()
        if not fields:
            continue
        bad = next((x for x in fields if not NUMBER.fullmatch(x)), None)
        if bad is not None:
            raise click.ClickException(f"line {lineno}: {bad!r} is not a number")
        values = [float(x) for x in fields]
        if len(values) != m.n:
            raise click.ClickException(f"line {lineno}: {len(values)} values; the model "
                                       f"expects observations of {m.n}")
        if not all(math.isfinite(v) for v in values):
            raise click.ClickException(f"line {lineno}: observation holds NaN or inf")
        action = policy(np.array(values, np.float64).reshape(1, -1))[0]
        out.write(" ".join("%.9g" % a for a in action) + "\n")
        out.flush()


# A number, as hdpg_run reads one (C's strtod without its hexadecimal forms): Python's
# float() also takes "1_000", which strtod does not, and strtod takes "0x10".
NUMBER = re.compile(r"[+-]?(?:(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?|inf(?:inity)?|nan)",
                    re.IGNORECASE)
