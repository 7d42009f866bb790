"""SIGINT/SIGTERM as a request to stop at the next safe point (a training-step boundary)."""
from __future__ import annotations

import signal
import sys


class StopSignals:
    """While entered, the first SIGINT/SIGTERM is recorded in ``pending`` (the trainer checks
    it after every step); a second one raises KeyboardInterrupt at once (warm-up, evaluation, a
    hung env). Outside the main thread it does nothing: signals go to the main thread only."""

    def __init__(self):
        self.pending: int | None = None
        self._old: dict[int, object] = {}

    @property
    def name(self) -> str:
        return signal.Signals(self.pending).name if self.pending is not None else ""

    def _handler(self, signum, frame):
        if self.pending is not None:
            raise KeyboardInterrupt
        self.pending = signum
        # said at once: in the warm-up or an evaluation the next step boundary can be a while off
        sys.stderr.write(f"\n{signal.Signals(signum).name}: stopping at the next training step with a checkpoint "
                         "(again to stop at once, without one)\n")
        sys.stderr.flush()

    def __enter__(self) -> "StopSignals":
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                self._old[sig] = signal.signal(sig, self._handler)
            except ValueError:  # not the main thread
                pass
        return self

    def __exit__(self, *exc) -> bool:
        for sig, h in self._old.items():
            signal.signal(sig, h)
        self._old.clear()
        return False
