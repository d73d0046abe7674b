"""Self-contained HTML reports: one ``index.html`` beside the files it shows.

A report is a title, an optional lead paragraph, a list of :class:`Section` s and a
provenance block (package versions, git commit, command line, machine, date). Everything it
references — figures, videos, tables, data files — is linked by a *relative* path inside the
output folder, so the folder can be zipped, copied or served as it is; the page loads nothing
from the network (inline CSS, no fonts, no CDN; scripts only as files inside the folder, as
the 3D replay of :mod:`pumactl.replay` ships them). :func:`check_self_contained` enforces
that before the page is written.

Building blocks (each returns an HTML fragment):

* :func:`paragraph` — text with the small Markdown subset the project writes
  (``**bold**``, ```code```, ``[text](relative-link)``);
* :func:`markdown_table` — a Markdown pipe table (e.g. :func:`pumactl.matrix.rows_to_markdown`)
  as an HTML table, so tables have one definition for both formats;
* :func:`markdown_document` — a Markdown file (headings, paragraphs, tables, lists, code,
  images);
* :func:`figure`, :func:`figure_grid`, :func:`video`, :func:`file_links`.

A command builds its page next to itself (``reproduce.reproduce_report``,
``matrix.bench_report``, ``study``) from these blocks and calls :func:`write_report`, or turns
its ``index.md`` into a page with :func:`markdown_report`.
"""

from __future__ import annotations

import html
import os
import platform
import re
import shlex
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from pumactl import provenance as prov
from pumactl.io import atomic_write_text

__all__ = [
    "REPORT_FILE",
    "Section",
    "check_self_contained",
    "figure",
    "figure_grid",
    "file_links",
    "markdown_document",
    "markdown_report",
    "markdown_table",
    "paragraph",
    "provenance",
    "video",
    "write_report",
]

REPORT_FILE = "index.html"

_CSS = """
:root { color-scheme: light; --ink: #1d232b; --dim: #5b6673; --rule: #d9dee4;
        --accent: #b4540f; --bg: #ffffff; --band: #f4f6f8; }
* { box-sizing: border-box; }
body { margin: 0; font: 15px/1.5 system-ui, -apple-system, "Segoe UI", Roboto, sans-serif;
       color: var(--ink); background: var(--bg); }
header { background: #141a21; color: #f2f4f6; padding: 1.4rem 2rem 1.1rem; }
header h1 { margin: 0 0 .3rem; font-size: 1.45rem; font-weight: 650; }
header p { margin: 0; color: #c5ccd4; max-width: 70rem; }
header code { background: #2b3542; color: #f2f4f6; }
header a { color: #9cc9ff; }
nav { background: var(--band); border-bottom: 1px solid var(--rule); padding: .45rem 2rem;
      font-size: .9rem; }
nav a { margin-right: 1.1rem; }
main { padding: .5rem 2rem 2rem; max-width: 118rem; }
section { margin-top: 1.6rem; }
h2 { font-size: 1.2rem; border-bottom: 1px solid var(--rule); padding-bottom: .2rem; }
h3 { font-size: 1.02rem; margin-bottom: .3rem; }
a { color: #0b5cad; }
code { background: var(--band); padding: 0 .25rem; border-radius: 3px; font-size: .92em; }
pre { background: var(--band); padding: .6rem .8rem; overflow-x: auto; }
pre code { background: none; padding: 0; }
.verdict { border-left: 4px solid var(--accent); background: #fff7f0; padding: .7rem 1rem;
           max-width: 70rem; }
table { border-collapse: collapse; font-size: .9rem; margin: .4rem 0 .8rem; }
th, td { border: 1px solid var(--rule); padding: .25rem .55rem; text-align: right; }
th { background: var(--band); font-weight: 600; }
td:first-child, td:nth-child(2), th:first-child, th:nth-child(2) { text-align: left; }
tbody tr:nth-child(even) { background: #fafbfc; }
figure { margin: 0; }
figcaption { color: var(--dim); font-size: .88rem; margin-top: .2rem; }
.grid { display: grid; grid-template-columns: repeat(auto-fill, minmax(21rem, 1fr));
        gap: 1.1rem; }
.grid img, figure img { width: 100%; height: auto; border: 1px solid var(--rule); }
figure.wide img { max-width: 60rem; }
video { width: 100%; max-width: 118rem; background: #000; }
dl.prov { display: grid; grid-template-columns: max-content 1fr; gap: .15rem 1rem;
          font-size: .9rem; }
dl.prov dt { color: var(--dim); }
dl.prov dd { margin: 0; font-family: ui-monospace, "DejaVu Sans Mono", monospace;
             word-break: break-all; }
.replay-view { position: relative; max-width: 118rem; }
.replay-view canvas { display: block; width: 100%; border: 1px solid var(--rule);
                      cursor: grab; }
.replay-labels { position: absolute; inset: 0; pointer-events: none; overflow: hidden; }
.replay-label { position: absolute; background: rgba(20, 26, 33, .78); color: #f2f4f6;
                padding: .05rem .45rem; border-left: 4px solid; font-size: .85rem;
                white-space: nowrap; }
.replay-controls { display: flex; flex-wrap: wrap; align-items: center; gap: .4rem .9rem;
                   margin: .45rem 0; font-size: .9rem; }
.replay-controls input[type=range] { flex: 1 1 20rem; }
#replay-time { font-family: ui-monospace, "DejaVu Sans Mono", monospace; min-width: 8rem; }
.replay-swatch { display: inline-block; width: .8rem; height: .8rem; margin-right: .35rem;
                 vertical-align: -.05rem; }
"""


@dataclass
class Section:
    """One part of a report page.

    Attributes:
        title: heading (also the navigation link).
        body: HTML fragment (from the building blocks of this module).
        anchor: id for the navigation link; derived from the title when empty.
    """

    title: str
    body: str
    anchor: str = ""

    def __post_init__(self) -> None:
        if not self.anchor:
            self.anchor = re.sub(r"[^a-z0-9]+", "-", self.title.lower()).strip("-") or "s"


# --------------------------------------------------------------------------- building blocks

_LINK = re.compile(r"\[([^\]]+)\]\(([^)\s]+)\)")
_BOLD = re.compile(r"\*\*(.+?)\*\*")
_CODE = re.compile(r"`([^`]+)`")


def _inline(text: str) -> str:
    """Escape ``text`` and render ``**bold**``, ```code``` and ``[text](link)``."""
    out = []
    pos = 0
    for m in _CODE.finditer(text):  # code spans first: nothing inside them is markup
        out.append(_inline_plain(text[pos:m.start()]))
        out.append(f"<code>{html.escape(m.group(1))}</code>")
        pos = m.end()
    out.append(_inline_plain(text[pos:]))
    return "".join(out)


def _inline_plain(text: str) -> str:
    parts = []
    pos = 0
    for m in _LINK.finditer(text):
        parts.append(_BOLD.sub(r"<strong>\1</strong>", html.escape(text[pos:m.start()])))
        href = html.escape(m.group(2), quote=True)
        parts.append(f'<a href="{href}">{html.escape(m.group(1))}</a>')
        pos = m.end()
    parts.append(_BOLD.sub(r"<strong>\1</strong>", html.escape(text[pos:])))
    return "".join(parts)


def paragraph(text: str, css_class: str = "") -> str:
    """A ``<p>`` from text with ``**bold**``, ```code``` and ``[text](link)``."""
    cls = f' class="{html.escape(css_class)}"' if css_class else ""
    return f"<p{cls}>{_inline(text)}</p>\n"


def markdown_table(md: str) -> str:
    """An HTML table from a Markdown pipe table (header, ``|---|`` rule, rows)."""
    lines = [ln.strip() for ln in md.strip().splitlines() if ln.strip().startswith("|")]
    if len(lines) < 2:
        raise ValueError(f"md must be a Markdown table with a header and a rule line, got "
                         f"{md[:60]!r}")

    def cells(line: str) -> list[str]:
        return [c.strip() for c in line.strip().strip("|").split("|")]

    head = cells(lines[0])
    body = [cells(ln) for ln in lines[2:]]
    out = ["<table>", "<thead><tr>" + "".join(f"<th>{_inline(c)}</th>" for c in head)
           + "</tr></thead>", "<tbody>"]
    for row in body:
        out.append("<tr>" + "".join(f"<td>{_inline(c)}</td>" for c in row) + "</tr>")
    out += ["</tbody>", "</table>"]
    return "\n".join(out) + "\n"


_IMAGE = re.compile(r"^!\[([^\]]*)\]\(([^)\s]+)\)$")


def markdown_document(md: str, *, drop_title: bool = True) -> str:
    """A Markdown file as HTML: ``#`` headings, paragraphs, pipe tables, ``- `` lists,
    fenced code, and images alone on a line (``![caption](file.png)``)."""
    out: list[str] = []
    blocks = re.split(r"\n\s*\n", md.strip())
    in_code: list[str] | None = None
    for i, block in enumerate(blocks):
        stripped = block.strip()
        if in_code is not None or stripped.startswith("```"):
            in_code = [] if in_code is None else in_code
            in_code.append(block)
            text = "\n\n".join(in_code)
            if text.strip().count("```") >= 2:
                body = text.strip()[3:]
                body = body[body.index("\n") + 1:] if "\n" in body else ""
                body = body[:body.rindex("```")].rstrip("\n")
                out.append(f"<pre><code>{html.escape(body)}</code></pre>\n")
                in_code = None
            continue
        if stripped.startswith("#"):
            level = len(stripped) - len(stripped.lstrip("#"))
            if i == 0 and drop_title and level == 1:
                continue
            level = min(6, level + 2)  # nested under the section's <h2>
            out.append(f"<h{level}>{_inline(stripped.lstrip('#').strip())}</h{level}>\n")
        elif stripped.startswith("|"):
            out.append(markdown_table(stripped))
        elif all(_IMAGE.match(ln.strip()) for ln in stripped.splitlines()):
            items = [_IMAGE.match(ln.strip()).groups() for ln in stripped.splitlines()]
            out.append(figure(items[0][1], items[0][0]) if len(items) == 1 else
                       figure_grid([(src, alt) for alt, src in items]))
        elif all(ln.lstrip().startswith(("- ", "* ")) or ln.startswith("  ")
                 for ln in stripped.splitlines()):
            items, current = [], ""
            for ln in stripped.splitlines():
                if ln.lstrip().startswith(("- ", "* ")):
                    if current:
                        items.append(current)
                    current = ln.lstrip()[2:]
                else:
                    current += " " + ln.strip()
            items.append(current)
            out.append("<ul>" + "".join(f"<li>{_inline(t)}</li>" for t in items) + "</ul>\n")
        else:
            out.append(paragraph(" ".join(stripped.split())))
    return "".join(out)


def markdown_report(out_dir: str | Path, md: str, *, title: str | None = None,
                    info: dict[str, str] | None = None, filename: str = REPORT_FILE) -> Path:
    """An ``index.html`` from a command's ``index.md``: the ``#`` title becomes the page
    title, the text before the first ``##`` the lead, each ``##`` part a :class:`Section`.
    A command that already writes an ``index.md`` (e.g. a study) gets its page with::

        markdown_report(out, (out / "index.md").read_text())
    """
    text = md.strip()
    lines = text.splitlines()
    if lines and lines[0].startswith("# "):
        title = title or lines[0][2:].strip()
        text = "\n".join(lines[1:]).strip()
    parts = re.split(r"^## +(.+)$", text, flags=re.M)
    lead_md, rest = parts[0].strip(), parts[1:]
    sections = [Section(rest[i].strip(), markdown_document(rest[i + 1], drop_title=False))
                for i in range(0, len(rest), 2)]
    lead = " ".join(lead_md.split()) if lead_md and "\n\n" not in lead_md else ""
    if lead_md and not lead:  # a lead of several blocks: keep it as a first section
        sections.insert(0, Section("Overview", markdown_document(lead_md, drop_title=False)))
    return write_report(out_dir, title or "pumactl report", sections, lead=lead, info=info,
                        filename=filename)


def figure(src: str, caption: str = "", *, wide: bool = False) -> str:
    """An image (relative ``src``) with a caption; the image links to itself."""
    s = html.escape(src, quote=True)
    cls = ' class="wide"' if wide else ""
    cap = f"<figcaption>{_inline(caption)}</figcaption>" if caption else ""
    return (f'<figure{cls}><a href="{s}"><img src="{s}" alt="{html.escape(caption or src)}" '
            f'loading="eager"></a>{cap}</figure>\n')


def figure_grid(items: Sequence[tuple[str, str]]) -> str:
    """Several ``(src, caption)`` figures in a responsive grid."""
    return '<div class="grid">\n' + "".join(figure(s, c) for s, c in items) + "</div>\n"


def video(src: str, caption: str = "") -> str:
    """An H.264 MP4 in a ``<video>`` element (controls, muted, preloaded) with a link."""
    s = html.escape(src, quote=True)
    cap = f"<figcaption>{_inline(caption)} (<a href=\"{s}\">{html.escape(src)}</a>)" \
          f"</figcaption>"
    return (f'<figure><video controls muted playsinline preload="auto" src="{s}">'
            f'<a href="{s}">{html.escape(src)}</a></video>{cap}</figure>\n')


def file_links(names: Sequence[str], lead: str = "Files:") -> str:
    """A line of relative links to data files."""
    links = ", ".join(f'<a href="{html.escape(n, quote=True)}">{html.escape(n)}</a>'
                      for n in names)
    return f"<p>{html.escape(lead)} {links}</p>\n"


# --------------------------------------------------------------------------- provenance


def provenance(command: Sequence[str] | None = None) -> dict[str, str]:
    """What produced a report, as lines for the page: :func:`pumactl.provenance.provenance`
    (versions, git commit, command line, machine, date) plus the CPU and working directory.

    Args:
        command: the command line; default ``sys.argv`` (``pumactl …`` for the CLI).
    """
    info = prov.provenance()
    argv = list(sys.argv if command is None else command)
    prefix: list[str] = []
    if argv:
        first = Path(argv[0])
        if first.name == "pumactl" or (first.name == "__main__.py"
                                       and first.parent.name == "pumactl"):
            argv[0] = "pumactl"
        elif first.name == "__main__.py":  # python -m package ...
            prefix, argv = ["python", "-m", first.parent.name], argv[1:]
    versions = ", ".join(f"{k} {v}" for k, v in info["versions"].items() if v)
    machine = info["machine"]
    return {
        "command": shlex.join(prefix + argv) if prefix or argv else "(library call)",
        "date (UTC)": str(info["time_utc"]),
        "packages": versions,
        "python": f"{platform.python_implementation()} {info['python']}",
        "machine": f"{prov.cpu_name()} | {prov.usable_cores()} usable of "
                   f"{machine.get('cpus')} cores | {machine.get('platform')}",
        "working directory": os.getcwd(),
        "git commit": info["git_commit"] or "none (not a git checkout)",
    }


def _provenance_html(info: dict[str, str]) -> str:
    rows = "".join(f"<dt>{html.escape(k)}</dt><dd>{html.escape(v)}</dd>\n"
                   for k, v in info.items())
    return f'<dl class="prov">\n{rows}</dl>\n'


# --------------------------------------------------------------------------- the page

_ATTR = re.compile(r"""\b(?:src|href|poster|data)\s*=\s*["']([^"']*)["']""", re.I)


def check_self_contained(page: str, folder: Path | None = None) -> None:
    """Refuse a page that would reach outside its folder or the network.

    Every ``src``/``href`` must be a relative path (or ``#anchor``) without ``..``; with
    ``folder``, the file it names must exist there.

    Raises:
        ValueError: naming the first offending reference.
    """
    for m in _ATTR.finditer(page):
        ref = html.unescape(m.group(1))
        if ref.startswith("#"):
            continue
        if re.match(r"^[a-z][a-z0-9+.-]*:", ref, re.I) or ref.startswith(("/", "\\")) \
                or ref.startswith("//"):
            raise ValueError(f"report reference {ref!r} is not a relative path inside the "
                             "report folder")
        parts = Path(ref.split("#", 1)[0]).parts
        if ".." in parts:
            raise ValueError(f"report reference {ref!r} leaves the report folder")
        if folder is not None and not (folder / ref.split("#", 1)[0]).is_file():
            raise ValueError(f"report reference {ref!r} names no file in {str(folder)!r}")
    for tag in re.findall(r"<script\b[^>]*>", page, re.I):
        if not re.search(r"\bsrc\s*=", tag, re.I):
            raise ValueError("report pages carry scripts only as files in the report folder "
                             f"(<script src=...>), not inline: {tag!r}")
    if re.search(r"@import|url\(", page, re.I):
        raise ValueError("report pages load no external styles")


def write_report(out_dir: str | Path, title: str, sections: Sequence[Section], *,
                 lead: str = "", info: dict[str, str] | None = None,
                 filename: str = REPORT_FILE) -> Path:
    """Write the page ``out_dir/filename`` (atomically) and return its path.

    Args:
        out_dir: the report folder; every file the sections reference must be in it.
        title: page title.
        sections: the body, in order.
        lead: a paragraph under the title (Markdown subset, see :func:`paragraph`).
        info: provenance (default :func:`provenance`), shown as the last section.
        filename: the page's file name.

    Raises:
        ValueError: a reference that is not a relative path to an existing file.
    """
    folder = Path(out_dir)
    info = provenance() if info is None else info
    all_sections = [*sections, Section("Provenance", _provenance_html(info))]
    nav = "".join(f'<a href="#{html.escape(s.anchor)}">{html.escape(s.title)}</a>'
                  for s in all_sections)
    body = "".join(f'<section id="{html.escape(s.anchor)}">\n<h2>{html.escape(s.title)}</h2>\n'
                   f"{s.body}</section>\n" for s in all_sections)
    lead_html = f"<p>{_inline(lead)}</p>" if lead else ""
    page = (
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
        "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n"
        f"<title>{html.escape(title)}</title>\n<style>{_CSS}</style>\n</head>\n<body>\n"
        f"<header><h1>{html.escape(title)}</h1>{lead_html}</header>\n<nav>{nav}</nav>\n"
        f"<main>\n{body}</main>\n</body>\n</html>\n"
    )
    check_self_contained(page, folder)
    return atomic_write_text(folder / filename, page)
