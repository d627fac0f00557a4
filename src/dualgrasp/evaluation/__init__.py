"""Evaluation: strategy alignment of plans against the simulator's ground truth.

- :mod:`~dualgrasp.evaluation.score`: the metric on one plan (``dualgrasp score``);
- :mod:`~dualgrasp.evaluation.bench`: the benchmark over tasks x seeds x methods (``dualgrasp bench``);
- :mod:`~dualgrasp.evaluation.table`: its tables and chart.
"""

from dualgrasp.evaluation.bench import BenchConfig, BenchRun, run_bench
from dualgrasp.evaluation.score import Score, ScoreConfig, score_plan

__all__ = ["BenchConfig", "BenchRun", "Score", "ScoreConfig", "run_bench", "score_plan"]
