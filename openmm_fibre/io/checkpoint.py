"""checkpoint.npz on a trigger: the engine's state, written after every other writer has flushed.

A checkpoint names the last frame every file holds (``meta["frame"]``); resume restores the
engine from it and cuts every file back to that frame, so frames are never missing or
duplicated. The write is atomic (:func:`openmm_fibre.io.output.save_checkpoint`).
"""

from __future__ import annotations

from pathlib import Path

from openmm_fibre.io.writers import Periodic, Writer

__all__ = ["CheckpointWriter"]


class CheckpointWriter(Writer):
    """Saves the engine state every ``trigger`` frames and at the run's last frame.

    Parameters
    ----------
    sim : FibreSimulation
        The simulation whose ``checkpoint()`` bytes are saved.
    flush_outputs : callable
        Makes every other writer's data durable first (the runner's flush of all writers).
    trigger : Periodic
        Frames between checkpoints (``[output] checkpoint_interval`` / ``interval``); it also
        fires at the last frame.
    meta : dict, optional
        Written into every checkpoint's metadata besides the frame, engine and platform (the
        run's output formats).
    """

    def __init__(self, sim, flush_outputs, trigger, meta=None):
        self.sim = sim
        self.meta = dict(meta or {})
        self.flush_outputs = flush_outputs
        self.trigger = Periodic(trigger.period, trigger.phase, final=True)

    def start(self, run, resume_frame):
        self.path = Path(run.folder) / "checkpoint.npz"

    def write(self, frame):
        from openmm_fibre.io.output import save_checkpoint

        self.flush_outputs()
        meta = {**self.meta, "frame": frame.index, "engine": self.sim.engine_name, "platform": self.sim.platform}
        if self.sim.integrator_kind is not None:
            meta["integrator"] = self.sim.integrator_kind
        if frame.ended:
            meta["ended"] = frame.ended
        save_checkpoint(self.path, self.sim.checkpoint(), meta)
