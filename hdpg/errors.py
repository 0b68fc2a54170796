"""The errors hdpg raises for what a user gave it; every module may import this one
(it imports nothing of hdpg). Each is a ValueError (or KeyboardInterrupt, or for a
missing optional dependency a RuntimeError), so that code written against the
builtin types keeps working."""


class EnvError(ValueError):
    """The environment cannot be used: unknown id, not Box spaces, shapes that do not fit."""


class ObservationError(ValueError):
    """An observation holds NaN or inf (or has the wrong shape)."""


class ModelFormatError(ValueError):
    """A model file is missing pieces, corrupt, truncated or of another format version."""


class ForcedStop(KeyboardInterrupt):
    """A second SIGINT during learn(): raised wherever the code was, so the model may be
    part-way through an update; do not checkpoint it."""


class MissingExtra(RuntimeError):
    """An optional dependency is missing; the message says what to install."""


class TuneError(ValueError):
    """A search that cannot run as asked; the message says why in one line."""
