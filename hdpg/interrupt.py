"""Ctrl-C during learn(): the first SIGINT asks training to stop at the next
safe point (between steps, or after the running update), the second stops at
once with :class:`ForcedStop`."""
import signal
import threading

from .errors import ForcedStop

__all__ = ["ForcedStop", "SigintGuard"]


class SigintGuard:
    """``with SigintGuard() as stop:`` sets ``stop[0] = True`` on the first SIGINT
    (``stop`` is a one-element list, cheap to test in the step loop). Outside the
    main thread no handler can be installed and ``stop`` stays False."""

    def __init__(self):
        self.stop = [False]
        self._old = None

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            stop = self.stop

            def handler(signum, frame):
                if stop[0]:
                    raise ForcedStop
                stop[0] = True
            self._old = signal.signal(signal.SIGINT, handler)
        return self.stop

    def __exit__(self, *exc):
        if self._old is not None:
            signal.signal(signal.SIGINT, self._old)
            self._old = None
        return False
