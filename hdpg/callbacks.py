"""Placeholder until the callbacks module lands (see branch cli-config): the
contract learn() calls, with today's behaviour (a function f(model, stats),
and the one-line progress bar)."""
import sys
import time


class _Legacy:
    def __init__(self, fn, progress_bar):
        self.fn, self.progress_bar, self.bar = fn, progress_bar, None

    def init_callback(self, model):
        self.model = model

    def on_training_start(self, total_timesteps):
        self.start = self.model.num_timesteps
        if self.progress_bar:
            self.bar = _ProgressBar(total_timesteps - self.start)

    def on_update(self, stats):
        if self.bar is not None:
            self.bar.update(self.model.num_timesteps - self.start, stats)
        return self.fn is None or self.fn(self.model, stats) is not False

    def on_training_end(self):
        if self.bar is not None:
            self.bar.close()


def make_callback(callback, progress_bar=False):
    return _Legacy(callback, progress_bar)


class _ProgressBar:
    def __init__(self, total, stream=None, width=28):
        self.total, self.width = max(1, total), width
        self.stream = stream or sys.stderr
        self.tty = getattr(self.stream, "isatty", lambda: False)()
        self._last = 0.0

    def update(self, done, stats):
        now = time.perf_counter()
        final = done >= self.total
        if not self.tty and not final and now - self._last < 10:
            return
        self._last = now
        frac = min(1.0, done / self.total)
        fill = int(self.width * frac)
        ret = stats.get("mean_return_100", float("nan"))
        line = (f"[{'#' * fill}{'.' * (self.width - fill)}] {done}/{self.total} "
                f"{stats.get('steps_per_s', 0):.0f} steps/s  mean return {ret:.1f}  "
                f"sigma {stats.get('sigma', float('nan')):.3f}")
        self.stream.write(("\r" + line) if self.tty else line + "\n")
        self.stream.flush()

    def close(self):
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()
