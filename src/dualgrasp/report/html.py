"""Small HTML helpers shared by the plan and bench reports: escaping, data URIs, tables,
the page shell with its inline CSS, and a converter for the markdown ``table.md`` uses.

Everything here returns strings; nothing makes a network request or refers to one, so a
report opens offline from a ``file://`` URL.
"""

from __future__ import annotations

import base64
import html
import re
from collections.abc import Iterable, Sequence
from pathlib import Path

__all__ = ["CSS", "esc", "fmt_vec", "markdown_to_html", "note", "page", "png_data_uri", "table"]

#: The whole style sheet: system fonts only (no web fonts), readable on a laptop screen.
CSS = """
:root { --left: rgb(40,120,255); --right: rgb(255,80,40); --fg: #1d232a; --muted: #5b6670;
        --line: #d9dee3; --bg: #f6f7f9; }
* { box-sizing: border-box; }
body { margin: 0; font: 15px/1.45 system-ui, -apple-system, "Segoe UI", Roboto, sans-serif;
       color: var(--fg); background: var(--bg); }
main { max-width: 1200px; margin: 0 auto; padding: 1.2rem 1.5rem 3rem; }
h1 { font-size: 1.5rem; margin: 0.2rem 0 0.6rem; }
h2 { font-size: 1.2rem; margin: 2rem 0 0.6rem; padding-bottom: 0.25rem; border-bottom: 1px solid var(--line); }
h3 { font-size: 1.02rem; margin: 1rem 0 0.4rem; }
section { margin-bottom: 1rem; }
table { border-collapse: collapse; background: #fff; margin: 0.4rem 0 0.8rem; font-size: 0.92rem; }
th, td { border: 1px solid var(--line); padding: 0.3rem 0.55rem; text-align: left; vertical-align: top; }
th { background: #eef1f4; font-weight: 600; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
code, pre { font: 0.86rem/1.4 ui-monospace, SFMono-Regular, Menlo, Consolas, monospace; }
pre { background: #fff; border: 1px solid var(--line); padding: 0.5rem 0.7rem; overflow-x: auto;
      white-space: pre-wrap; word-break: break-word; margin: 0.3rem 0; }
.meta { display: flex; flex-wrap: wrap; gap: 0.4rem 1.4rem; color: var(--muted); }
.meta b { color: var(--fg); font-weight: 600; }
.left { color: var(--left); font-weight: 600; }
.right { color: var(--right); font-weight: 600; }
.warnings { background: #fff4d6; border: 1px solid #e8c15a; border-left: 5px solid #e0a400;
            padding: 0.5rem 0.9rem; margin: 0.6rem 0; }
.warnings ul { margin: 0.2rem 0; padding-left: 1.2rem; }
.note { color: var(--muted); font-style: italic; background: #fff; border: 1px dashed var(--line);
        padding: 0.4rem 0.7rem; margin: 0.4rem 0; }
.bad { color: #b3261e; font-weight: 600; }
.good { color: #1b7f3b; font-weight: 600; }
.views { display: flex; flex-wrap: wrap; gap: 0.8rem; }
figure { margin: 0; background: #fff; border: 1px solid var(--line); padding: 0.4rem; }
figure img { display: block; max-width: 100%; height: auto; }
figcaption { color: var(--muted); font-size: 0.85rem; padding-top: 0.25rem; }
.views figure { flex: 1 1 420px; max-width: 600px; }
.crop { display: grid; grid-template-columns: minmax(0, 1fr) minmax(0, 1fr) minmax(240px, 1fr); gap: 0.8rem;
        align-items: start; margin-bottom: 1.2rem; }
.crop figure img { max-height: 460px; width: auto; margin: 0 auto; }
@media (max-width: 900px) { .crop { grid-template-columns: 1fr; } }
#view3d { width: 100%; height: 640px; background: #fff; border: 1px solid var(--line); }
details { background: #fff; border: 1px solid var(--line); margin: 0.3rem 0; padding: 0.3rem 0.7rem; }
details summary { cursor: pointer; }
details[open] summary { margin-bottom: 0.3rem; }
.legend span { margin-right: 1rem; }
a { color: #1a5fb4; }
"""


def esc(value: object) -> str:
    """``value`` as text, HTML-escaped (quotes too: safe inside attributes)."""
    return html.escape("" if value is None else str(value), quote=True)


def png_data_uri(path: Path) -> str:
    """A ``data:image/png;base64,...`` URI of the PNG file ``path``."""
    return "data:image/png;base64," + base64.b64encode(Path(path).read_bytes()).decode("ascii")


def fmt_vec(values: Iterable[float] | None, nd: int = 3) -> str:
    """``(0.437, 0.161, 0.073)`` for a vector; an en dash for None."""
    if values is None:
        return "&ndash;"
    return "(" + ", ".join(f"{float(v):.{nd}f}" for v in values) + ")"


def table(header: Sequence[str], rows: Iterable[Sequence[str]], *, cls: str = "", raw: bool = False) -> str:
    """An HTML table. Cells are escaped unless ``raw`` (then they are HTML already)."""
    cell = (lambda x: str(x)) if raw else esc
    out = [f'<table class="{esc(cls)}">' if cls else "<table>", "<thead><tr>"]
    out += [f"<th>{esc(h)}</th>" for h in header]
    out.append("</tr></thead><tbody>")
    for row in rows:
        out.append("<tr>" + "".join(f"<td>{cell(c)}</td>" for c in row) + "</tr>")
    out.append("</tbody></table>")
    return "".join(out)


def note(text: str) -> str:
    """A visible note, e.g. for a file the report could not find."""
    return f'<p class="note">{esc(text)}</p>'


def page(title: str, body: str, *, head: str = "") -> str:
    """A complete HTML document with the inline style sheet; ``head`` is extra raw HTML
    for ``<head>`` (e.g. the plotly.js script)."""
    return ("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
            "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n"
            f"<title>{esc(title)}</title>\n<style>{CSS}</style>\n{head}</head>\n"
            f"<body>\n<main>\n{body}\n</main>\n</body>\n</html>\n")


# -- markdown ------------------------------------------------------------------------------

_INLINE_CODE = re.compile(r"`([^`]+)`")
_BOLD = re.compile(r"\*\*([^*]+)\*\*")
_LINK = re.compile(r"\[([^\]]+)\]\(([^)\s]+)\)")


def _inline(text: str) -> str:
    """Escape, then the inline markup table.md uses: `code`, **bold**, [text](relative link).

    Links to absolute URLs are kept as text: the report makes no external references.
    """
    s = esc(text)
    s = _INLINE_CODE.sub(lambda m: f"<code>{m.group(1)}</code>", s)
    s = _BOLD.sub(lambda m: f"<b>{m.group(1)}</b>", s)

    def link(m: re.Match) -> str:
        href = html.unescape(m.group(2))
        if re.match(r"^[a-z][a-z0-9+.-]*:", href, re.IGNORECASE) or href.startswith("//"):
            return f"{m.group(1)} ({m.group(2)})"
        return f'<a href="{esc(href)}">{m.group(1)}</a>'

    return _LINK.sub(link, s)


def _cells(line: str) -> list[str]:
    s = line.strip()
    s = s.removeprefix("|")
    s = s.removesuffix("|")
    return [c.strip() for c in s.split("|")]


def _is_separator(line: str) -> bool:
    return bool(re.fullmatch(r"\s*\|?\s*:?-{3,}:?\s*(\|\s*:?-{3,}:?\s*)*\|?\s*", line))


def _numeric(text: str) -> bool:
    t = text.strip().strip("*").strip()  # "**0**": a bold number is still a number
    return bool(re.fullmatch(r"[-+]?(\d+(\.\d*)?|\.\d+|nan|n/a|–|-)%?", t, re.IGNORECASE))


def markdown_to_html(text: str) -> str:
    """Convert the markdown subset of ``table.md`` to HTML: ATX headings, pipe tables
    (a header row, a ``|---|`` separator, body rows), ``-``/``*`` bullet lists and paragraphs.

    Anything else comes out as escaped paragraph text, so unknown markup is shown, never run.
    Headings are shifted down one level (the page has its own ``<h1>``).
    """
    lines = text.splitlines()
    out: list[str] = []
    para: list[str] = []
    i = 0

    def flush() -> None:
        if para:
            out.append("<p>" + _inline(" ".join(para)) + "</p>")
            para.clear()

    while i < len(lines):
        line = lines[i]
        stripped = line.strip()
        if not stripped:
            flush()
            i += 1
            continue
        m = re.match(r"^(#{1,6})\s+(.*)$", stripped)
        if m:
            flush()
            level = min(6, len(m.group(1)) + 1)
            out.append(f"<h{level}>{_inline(m.group(2).strip())}</h{level}>")
            i += 1
            continue
        if stripped.startswith("|") and i + 1 < len(lines) and _is_separator(lines[i + 1]):
            flush()
            header = _cells(stripped)
            i += 2
            body = []
            while i < len(lines) and lines[i].strip().startswith("|"):
                body.append(_cells(lines[i]))
                i += 1
            rows = ["<table><thead><tr>" + "".join(f"<th>{_inline(h)}</th>" for h in header) + "</tr></thead><tbody>"]
            for r in body:
                r = (r + [""] * len(header))[:max(len(header), len(r))]
                rows.append("<tr>" + "".join(
                    f'<td class="num">{_inline(c)}</td>' if _numeric(c) else f"<td>{_inline(c)}</td>" for c in r)
                    + "</tr>")
            rows.append("</tbody></table>")
            out.append("".join(rows))
            continue
        if re.match(r"^[-*]\s+", stripped):
            flush()
            items = []
            while i < len(lines) and re.match(r"^\s*[-*]\s+", lines[i]):
                item = re.sub(r"^\s*[-*]\s+", "", lines[i])
                i += 1
                # Continuation lines (indented, not a new item) belong to the item.
                while i < len(lines) and lines[i].startswith("  ") and lines[i].strip() and \
                        not re.match(r"^\s*[-*]\s+", lines[i]):
                    item += " " + lines[i].strip()
                    i += 1
                items.append(f"<li>{_inline(item)}</li>")
            out.append("<ul>" + "".join(items) + "</ul>")
            continue
        para.append(stripped)
        i += 1
    flush()
    return "\n".join(out)
