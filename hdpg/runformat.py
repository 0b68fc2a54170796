"""The run folder's files and the format of each, read and written here.

A run folder (``hdpg train --out``, :class:`hdpg.runfolder.RunFolder`, a trial of
``hdpg sweep``) holds::

    model.npz      the model (hdpg.modelio)
    best_model.npz the model of the best deterministic evaluation so far
    progress.csv   one row per update, the columns PROGRESS_COLUMNS (below)
    config.json    what was run: env, steps, seed, dim, hyperparameters, command, version
    curve.png      the learning curve (hdpg.runfolder.write_curve)

progress.csv is written by :class:`ProgressWriter` (through
:class:`hdpg.callbacks.CSVLogger`), read by :func:`read_progress`, and trimmed
to a resumed model by :func:`trim_progress`; :mod:`hdpg.report` and
:mod:`hdpg.sweep` read runs through this module.
"""
import csv
import io
import json
import math
import os

from .fileio import write_text

MODEL, PROGRESS, CONFIG, CURVE = "model.npz", "progress.csv", "config.json", "curve.png"
BEST = "best_model.npz"


# One row per update, in hdpg train's and hdpg sweep's progress.csv; env_steps comes
# first (a resumed run trims by it).
PROGRESS_COLUMNS = [
    "env_steps",           # env steps so far (over all envs), absolute
    "wall_s",              # training wall clock so far, continued across resumes
    "mean_return_100",     # mean return of the last (up to) 100 episodes
    "episodes",            # episodes finished so far
    "sigma",               # mean policy σ after the update
    "updates",             # updates so far
    "steps_per_s",         # env steps per second of this learn() call so far
    "explained_variance",  # of the critic on the batch's returns
    "approx_kl",           # actor's approximate KL of the last epoch
    "clip_frac",           # fraction of clipped ratios
    "epochs",              # actor epochs run (fewer when target_kl stops them)
    "batch_steps",         # env steps in this update's batch (the last one may be short)
    "actor_s",             # seconds of the actor's update
    "critic_s",            # seconds of the critic's update (in its own thread)
    "update_s",            # seconds of the whole update
    # EvalCallback's, empty in the rows of updates without an evaluation:
    "eval_return",         # mean return of the deterministic evaluation episodes
    "eval_std",            # their standard deviation (ddof 0)
    "eval_falls",          # how many of them ended early (terminated, not the time limit)
    "eval_length",         # their mean length in env steps
    "eval_s",              # seconds the evaluation took (included in wall_s and steps_per_s)
]
_INT_COLUMNS = {"env_steps", "episodes", "updates", "epochs", "batch_steps", "eval_falls"}
EVAL_COLUMNS = [c for c in PROGRESS_COLUMNS if c.startswith("eval_")]
INT_COLUMNS = _INT_COLUMNS


def format_cell(v):
    """A progress.csv cell: "" for None, 6 significant digits for a float."""
    if v is None:
        return ""
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.6g}"
    return v


def parse_cell(name, text):
    """A progress.csv cell back as a number (int in the integer columns; None if empty)."""
    if text == "" or text is None:
        return None
    if name in _INT_COLUMNS:
        try:
            return int(text)
        except ValueError:
            return float(text)
    return float(text)


def read_progress(path):
    """The rows of a progress CSV as dicts of numbers (None where a cell is empty)."""
    with open(path, newline="") as f:
        return [{k: parse_cell(k, v) for k, v in row.items() if k is not None}
                for row in csv.DictReader(f)]


def last_wall_s(path):
    """wall_s of the last row of a progress CSV (0 when there is none)."""
    try:
        rows = read_progress(path)
        return float(rows[-1]["wall_s"]) if rows else 0.0
    except (OSError, KeyError, ValueError, TypeError):
        return 0.0


def read_header(path):
    """The column names of a CSV file (None when it is missing or empty)."""
    try:
        with open(path, newline="") as f:
            return next(csv.reader(f), None)
    except FileNotFoundError:
        return None



def read_config(path):
    """config.json's contents, {} when it is missing, unreadable or not an object."""
    try:
        with open(path) as f:
            config = json.load(f)
    except (OSError, ValueError):
        return {}
    return config if isinstance(config, dict) else {}


class ProgressWriter:
    """Appends :data:`PROGRESS_COLUMNS` rows to a progress CSV, one flushed line each.

    ``continuing`` opens an existing file (whose header must be PROGRESS_COLUMNS:
    ValueError otherwise) for appending; otherwise the file is replaced with a
    header. progress.csv is an append-only log, the one file of a run folder not
    written atomically: a kill can leave a torn last row, which trim_progress drops.
    """

    def __init__(self, path, continuing):
        self.path = os.fspath(path)
        header = read_header(self.path)
        continuing = bool(header) and continuing
        if continuing and header != PROGRESS_COLUMNS:
            raise ValueError(f"{self.path} has the columns {','.join(header)}, not "
                             f"{','.join(PROGRESS_COLUMNS)}")
        self._file = open(self.path, "a" if continuing else "w", newline="")
        self._writer = csv.DictWriter(self._file, fieldnames=PROGRESS_COLUMNS)
        if not continuing:
            self._writer.writeheader()
            self._file.flush()

    def write(self, row):
        self._writer.writerow({k: format_cell(row.get(k)) for k in PROGRESS_COLUMNS})
        self._file.flush()

    def close(self):
        self._file.close()


def trim_progress(path, max_steps):
    """Keep the rows of a progress CSV up to ``max_steps`` env steps, whole rows only
    (a row cut short by a kill is dropped), under the PROGRESS_COLUMNS header (the
    rows of an older header are carried over by column name); atomically, and only
    when something changes. A missing or empty file is left alone."""
    if not os.path.isfile(path):
        return
    with open(path, newline="") as f:
        lines = f.read().splitlines(keepends=True)
    if not lines:
        return
    header = next(csv.reader(lines[:1]))
    keep = []
    for line in lines[1:]:
        values = next(csv.reader([line]), [])
        if not line.endswith("\n") or len(values) != len(header):
            continue  # cut short by a kill
        row = dict(zip(header, values))
        try:
            steps = float(row.get("env_steps", ""))
        except ValueError:
            continue
        if steps <= max_steps:
            keep.append(row)
    if header == PROGRESS_COLUMNS and len(keep) == len(lines) - 1:
        return
    out = io.StringIO()
    writer = csv.DictWriter(out, fieldnames=PROGRESS_COLUMNS, extrasaction="ignore")
    writer.writeheader()
    writer.writerows(keep)
    write_text(path, out.getvalue())
