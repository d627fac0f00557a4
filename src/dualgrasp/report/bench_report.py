"""``report.html`` of a benchmark directory (docs/benchmark.md): the settings, the tables of
``table.md``, the chart ``table.png`` and every failed trial with a link to its plan report.

The failed trials' plan reports are written too, each beside its plan directory
(``trials/<task>-<seed>/<method>/plan/report.html``). They load one shared copy of plotly.js
(``DIR/plotly.min.js``) by a relative URL instead of inlining it: a hundred failed trials
would otherwise cost 450 MB of the same script.
"""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path
from urllib.parse import quote

from dualgrasp.errors import DualgraspError, InputError
from dualgrasp.io.atomic import write_text
from dualgrasp.io.trials import TrialKey
from dualgrasp.report.html import (
    esc,
    markdown_to_html,
    note,
    page,
    png_data_uri,
    table,
)
from dualgrasp.report.plan_report import PLOTLY_FILE, REPORT, write_plan_report

__all__ = ["bench_report_html", "write_bench_report"]

log = logging.getLogger(__name__)


def _read_records(bench_dir: Path) -> tuple[list[dict], str | None]:
    path = bench_dir / "results.jsonl"
    if not path.is_file():
        return [], "No results.jsonl: no trial has finished."
    records, bad = [], 0
    for line in path.read_text(encoding="utf-8", errors="replace").splitlines():
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            bad += 1  # a partly written last line of a killed run
            continue
        if isinstance(rec, dict) and {"task", "seed", "method"} <= rec.keys():
            records.append(rec)
        else:
            bad += 1
    return records, (f"{bad} unreadable line(s) of results.jsonl skipped." if bad else None)


def _settings(bench_dir: Path) -> str:
    path = bench_dir / "bench.json"
    if not path.is_file():
        return "<h2>Settings</h2>" + note("No bench.json in this directory.")
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        return "<h2>Settings</h2>" + note(f"bench.json is unreadable ({exc}).")
    settings = doc.get("settings", doc) if isinstance(doc, dict) else {}
    rows = []
    for k, v in settings.items():
        text = ", ".join(str(x) for x in v) if isinstance(v, list) else (
            json.dumps(v) if isinstance(v, dict) else ("–" if v is None else str(v)))
        rows.append([k, text])
    return '<h2>Settings</h2><div id="settings">' + table(["setting", "value"], rows) + "</div>"


def _trial_plan_dir(bench_dir: Path, rec: dict) -> Path:
    return TrialKey(rec["task"], rec["seed"], str(rec["method"])).directory(bench_dir) / "plan"


def _href(target: Path, start: Path) -> str:
    rel = Path(os.path.relpath(target, start)).as_posix()
    return quote(rel, safe="/.-_~")


def _failures(bench_dir: Path, records: list[dict], links: dict[tuple, Path]) -> str:
    failed = [r for r in records if not r.get("success")]
    head = f"<h2>Failed trials ({len(failed)} of {len(records)})</h2>"
    if not failed:
        return head + ('<p class="good">No trial failed.</p>' if records else note("No trials."))
    rows = []
    for r in failed:
        key = (r["task"], r["seed"], r["method"])
        report = links.get(key)
        link = (f'<a href="{esc(_href(report, bench_dir))}">plan report</a>' if report is not None
                else "no plan (the trial ended before a plan)")
        reasons = r.get("reasons") or ([r["error"]] if r.get("error") else [])
        rows.append([esc(r["task"]), esc(r["seed"]), esc(r["method"]), f"<code>{esc(r.get('cause') or '–')}</code>",
                     "<br>".join(esc(x) for x in reasons) or "–", link])
    return head + '<div id="failures">' + table(["task", "seed", "method", "cause", "reasons", "report"], rows,
                                                raw=True) + "</div>"


def bench_report_html(bench_dir: Path, links: dict[tuple, Path] | None = None) -> str:
    """The benchmark page; ``links`` maps (task, seed, method) to the plan report written for it."""
    bench_dir = Path(bench_dir)
    records, records_note = _read_records(bench_dir)
    parts = [f"<header><h1>dualgrasp benchmark</h1><p class=\"meta\">{esc(bench_dir.resolve())}</p></header>"]
    parts.append(_settings(bench_dir))
    md = bench_dir / "table.md"
    parts.append('<section id="table">'
                 + (markdown_to_html(md.read_text(encoding="utf-8", errors="replace")) if md.is_file()
                    else "<h2>Results</h2>" + note("No table.md (the run has not finished)."))
                 + "</section>")
    png = bench_dir / "table.png"
    parts.append("<h2>Chart</h2>" + (
        f'<figure id="chart"><img src="{png_data_uri(png)}" alt="strategy alignment per task and method">'
        "<figcaption>Strategy alignment (%) per task and method (table.png)</figcaption></figure>"
        if png.is_file() else note("No table.png.")))
    if records_note:
        parts.append(note(records_note))
    parts.append(_failures(bench_dir, records, links or {}))
    return page("dualgrasp benchmark", "".join(parts))


def write_bench_report(bench_dir: Path) -> Path:
    """Write ``bench_dir/report.html`` and the plan report of every failed trial that kept its
    plan directory; those share ``bench_dir/plotly.min.js``.

    A trial plan directory the report cannot read is logged and listed without a link: one bad
    trial does not cost the whole report.

    Raises:
        InputError: ``bench_dir`` is not a directory.
    """
    bench_dir = Path(bench_dir)
    if not bench_dir.is_dir():
        raise InputError("not a directory (expected a dualgrasp bench output)", path=bench_dir)
    records, _ = _read_records(bench_dir)
    shared = bench_dir / PLOTLY_FILE
    links: dict[tuple, Path] = {}
    for r in records:
        if r.get("success"):
            continue
        plan_dir = _trial_plan_dir(bench_dir, r)
        if not (plan_dir / "plan.json").is_file():
            continue
        if (plan_dir / REPORT).is_file():  # written by the benchmark's worker
            links[(r["task"], r["seed"], r["method"])] = plan_dir / REPORT
            continue
        try:
            links[(r["task"], r["seed"], r["method"])] = write_plan_report(
                plan_dir, out=plan_dir / REPORT, embed_plotly=False, plotly_js=shared)
        except DualgraspError as exc:
            log.warning("%s: no plan report (%s)", plan_dir, exc)
    out = bench_dir / REPORT
    write_text(out, bench_report_html(bench_dir, links))
    log.info("bench report -> %s (%d trial reports)", out, len(links))
    return out
