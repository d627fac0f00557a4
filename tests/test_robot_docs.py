"""docs/robot.md's worked example (a hand-eye result to T_base_cam and robot.json) runs and prints
what the page says it prints."""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

DOC = Path(__file__).resolve().parents[1] / "docs" / "robot.md"


def test_worked_example_prints_what_the_page_says():
    text = DOC.read_text(encoding="utf-8")
    code = re.search(r"A worked example.*?```python\n(.*?)```", text, re.S).group(1)
    expected = [line[2:] for line in code.splitlines() if line.startswith("# ") and line[2:3] in "[{"]
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(code, str(DOC), "exec"), {})
    assert out.getvalue().splitlines() == expected
    assert len(expected) == 2
