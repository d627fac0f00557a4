"""Self-contained offline HTML reports (docs/report.md).

- :func:`write_plan_report`: ``report.html`` of a plan directory;
- :func:`write_bench_report`: ``report.html`` of a benchmark directory, with the plan report
  of every failed trial;
- :func:`write_report_data`: the report's extra inputs (``overview/``, ``scene3d.npz``),
  written beside a plan from the in-memory plan.

plotly (the 3-D view) is imported only when a report is written.
"""

from __future__ import annotations

from dualgrasp.report.bench_report import write_bench_report
from dualgrasp.report.data import write_report_data
from dualgrasp.report.plan_report import write_plan_report

__all__ = ["write_bench_report", "write_plan_report", "write_report_data"]
