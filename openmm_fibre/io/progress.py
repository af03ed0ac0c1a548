"""A progress line for long runs: strain reached, rate and ETA (to stderr)."""

from __future__ import annotations

import sys
import time

from openmm_fibre.io.writers import Periodic, Writer


class Progress:
    """Draws ``[#####-----] strain 12.3/300 (4%)  2.1e3 steps/s  ETA 3m12s`` on one line (a TTY), or
    prints a line every 10% (a log file)."""

    def __init__(self, total, start=0.0, stream=None, enabled=True, label="strain"):
        self.total, self.start, self.label = float(total), float(start), label
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.t0 = time.monotonic()
        self.last = 0.0
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.next_decile = 0.1

    @staticmethod
    def _fmt(sec):
        sec = int(max(sec, 0))
        h, rem = divmod(sec, 3600)
        m, s = divmod(rem, 60)
        return f"{h}h{m:02d}m" if h else (f"{m}m{s:02d}s" if m else f"{s}s")

    def update(self, value, steps_per_s=None, force=False):
        if not self.enabled:
            return
        now = time.monotonic()
        frac = min(1.0, value / self.total) if self.total > 0 else 1.0
        done = (value - self.start) / max(self.total - self.start, 1e-300)
        elapsed = now - self.t0
        eta = elapsed * (1 - done) / done if done > 0 else float("nan")
        rate = f"  {steps_per_s:.3g} steps/s" if steps_per_s else ""
        eta_s = self._fmt(eta) if eta == eta else "?"
        bar = "#" * int(30 * frac) + "-" * (30 - int(30 * frac))
        line = f"[{bar}] {self.label} {value:.6g}/{self.total:.6g} ({100 * frac:.0f}%){rate}  ETA {eta_s}"
        if self.tty:
            if force or now - self.last > 0.25 or frac >= 1:
                self.stream.write("\r" + line + " " * 4)
                self.stream.flush()
                self.last = now
        elif frac >= self.next_decile or force:
            self.stream.write(line + "\n")
            self.stream.flush()
            while self.next_decile <= frac:
                self.next_decile += 0.1

    def close(self):
        if self.enabled and self.tty:
            self.stream.write("\n")
            self.stream.flush()


class ProgressWriter(Writer):
    """The progress line as a run writer: updated at every frame it is triggered for.

    Parameters
    ----------
    total, start : float
        Strain to reach, and where this invocation starts (a resume: the checkpoint's strain).
    enabled : bool
        False draws nothing (``--quiet``).
    speed : callable, optional
        Returns this invocation's steps per second so far (or None).
    """

    def __init__(self, total, start=0.0, enabled=True, stream=None, speed=None):
        self.trigger = Periodic()
        self.bar = Progress(total, start=start, enabled=enabled, stream=stream)
        self.speed = speed or (lambda: None)

    def write(self, frame):
        if frame.index > 0:
            self.bar.update(frame.strain, self.speed())

    def close(self):
        self.bar.close()
