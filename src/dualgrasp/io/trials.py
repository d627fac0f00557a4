"""The benchmark directory's layout: where each trial keeps its scene, truth and plans.

Shared by the benchmark that writes it (:mod:`dualgrasp.evaluation.bench`), the replay reasoner
and the report that read it, so that neither of those imports the other.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

__all__ = ["TRIALS", "TrialKey", "scene_directory"]

#: The folder of the benchmark directory that holds the scenes' trials.
TRIALS = "trials"


@dataclass(frozen=True)
class TrialKey:
    task: str
    seed: int
    method: str

    def directory(self, out: str | Path) -> Path:
        """The trial's directory in the benchmark directory ``out``: ``trials/<task>-<seed>/<method>``."""
        return scene_directory(out, self.task, self.seed) / self.method


def scene_directory(out: str | Path, task: str, seed: int) -> Path:
    """Where the trials of (task, seed) keep their truth and scene: ``out/trials/<task>-<seed>``."""
    return Path(out) / TRIALS / f"{task}-{seed}"
