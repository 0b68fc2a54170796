"""The progress bar of ``learn(progress_bar=True)`` and ``hdpg train``: one line on a
terminal, redrawn per update; on a pipe or a file, a line per few seconds."""
import contextlib
import math
import sys
import time

from .basecallback import BaseCallback


def _hms(seconds):
    if not math.isfinite(seconds):
        return "--:--:--"
    s = int(round(seconds))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


class ProgressBarCallback(BaseCallback):
    """Progress on ``stream`` (stderr by default), with absolute step counts (a run
    resumed at 321000 of 1000000 shows 321000/1000000), elapsed time and ETA of
    this learn() call, steps/s, the mean return, σ and, once an
    :class:`EvalCallback` before it has run, the last evaluation's mean return and
    its falls.

    On a terminal it is click's progress bar, redrawn after every update, its status
    shortened to fit the terminal's width (:meth:`short_text`; a line that wraps
    prints a new row at every redraw). Elsewhere (a CI log, a file) it writes a plain
    line when another 10% of this call's steps are done or a minute has passed since
    the last line, whichever comes first, and a last line at the end. A call that
    starts part-way (a resumed run) first says where.
    """

    BAR_WIDTH = 10
    # click's line around the status: "  [bar]  pos/total  pct%  "
    BAR_FIXED = 2 + 1 + BAR_WIDTH + 1 + 2 + 2 + 4 + 2

    EVERY_FRACTION = 0.1
    EVERY_SECONDS = 60.0

    def __init__(self, stream=None):
        super().__init__()
        self.stream = stream
        self._bar = None
        self._eval = None  # (mean return, falls) of the last evaluation seen

    def _on_training_start(self):
        self._out = self.stream if self.stream is not None else sys.stderr
        self._t0 = self._last_t = time.perf_counter()
        self._last_steps = self.start_timesteps
        self._written = True  # nothing new to write yet
        if self.start_timesteps:
            self._out.write(f"resuming at {self.start_timesteps} of {self.total_timesteps} "
                            f"steps\n")
        if getattr(self._out, "isatty", lambda: False)():
            import click
            # The ETA is ours (of this call's rate): click's divides this call's time
            # by the absolute position, which is wrong for a resumed run.
            self._stack = contextlib.ExitStack()
            bar = click.progressbar(
                length=self.total_timesteps, file=self._out, width=self.BAR_WIDTH,
                show_pos=True, show_percent=True, show_eta=False,
                item_show_func=lambda text: text)
            bar.pos = self.start_timesteps  # drawn from there, not from 0
            self._bar = self._stack.enter_context(bar)

    def _timing(self):
        """(elapsed s, steps/s, ETA s) of this learn() call so far."""
        elapsed = time.perf_counter() - self._t0
        done = self.num_timesteps - self.start_timesteps
        rate = done / elapsed if elapsed > 0 else 0.0
        eta = (self.total_timesteps - self.num_timesteps) / rate if rate > 0 else math.inf
        return elapsed, rate, eta

    def text(self):
        """The status after the last update (without the bar and the position)."""
        elapsed, rate, eta = self._timing()
        s = self.stats
        episodes = int(s.get("episodes") or 0)
        if episodes:
            ret = (f"mean return (last {min(episodes, 100)} episodes) "
                   f"{s.get('mean_return_100', math.nan):.1f}")
        else:
            ret = "no episode finished yet"
        text = (f"elapsed {_hms(elapsed)}, ETA {_hms(eta)}  {rate:.0f} steps/s  {ret}  "
                f"sigma {s.get('sigma', math.nan):.3f}")
        if self._eval is not None:
            text += f"  eval {self._eval[0]:.1f}" + (f", {self._eval[1]} fell" if self._eval[1]
                                                     else "")
        return text

    def short_text(self, columns):
        """The status in at most ``columns`` characters: the mean return, the last
        evaluation, σ, the ETA and the speed, the last ones left out first."""
        _, rate, eta = self._timing()
        s = self.stats
        parts = [f"ret {s.get('mean_return_100', math.nan):.1f}"
                 if s.get("episodes") else "no episode yet"]
        if self._eval is not None:
            parts.append(f"eval {self._eval[0]:.1f}" + (f" {self._eval[1]} fell"
                                                        if self._eval[1] else ""))
        parts += [f"σ {s.get('sigma', math.nan):.3f}", f"ETA {_hms(eta)}",
                  f"{rate:.0f} steps/s"]
        while len(parts) > 1 and len("  ".join(parts)) > columns:
            parts.pop()
        return "  ".join(parts)[:max(columns, 0)]

    def line(self):
        """The plain line written where there is no terminal."""
        pct = 100 * self.num_timesteps // max(1, self.total_timesteps)  # floor, as click
        return f"{self.num_timesteps}/{self.total_timesteps} ({pct}%)  {self.text()}"

    def _on_update(self):
        if self.stats.get("eval_return") is not None:
            self._eval = (self.stats["eval_return"], self.stats.get("eval_falls"))
        if self._bar is not None:
            import shutil
            digits = 2 * len(str(self.total_timesteps)) + 1  # "pos/total"
            columns = shutil.get_terminal_size((80, 24)).columns - self.BAR_FIXED - digits - 1
            self._bar.update(self.num_timesteps - self._last_steps, self.short_text(columns))
            self._last_steps = self.num_timesteps
            return True
        now = time.perf_counter()
        step = self.EVERY_FRACTION * (self.total_timesteps - self.start_timesteps)
        if (self.num_timesteps >= self.total_timesteps or now - self._last_t >= self.EVERY_SECONDS
                or self.num_timesteps - self._last_steps >= step):
            self._write()
        else:
            self._written = False
        return True

    def _write(self):
        self._out.write(self.line() + "\n")
        self._out.flush()
        self._last_t, self._last_steps = time.perf_counter(), self.num_timesteps
        self._written = True

    def _on_training_end(self):
        if self._bar is not None:
            self._stack.close()  # click ends the bar's line
            self._bar = None
        elif self.n_calls and not self._written:
            self._write()  # where a stopped or interrupted run ended

