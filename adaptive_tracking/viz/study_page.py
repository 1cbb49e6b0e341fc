"""The run browser's study pages: which folders are studies, their line on the index, and the
page of one study (its study.md rendered as HTML, its plots inline, its files).

A *study* is a folder holding `results.parquet` or `study.json` (what `adaptive-tracking study`
writes). The browser reads only the report's text files (study.md, analysis.json, study.json),
never the parquet table, so serving needs no pyarrow. study.md is rendered by a small
Markdown subset of our own (headings, pipe tables, images, paragraphs) that escapes all text:
the report is ours, but the served folder may hold anything, so nothing in it becomes markup.
Standard library only; `adaptive_tracking.viz.server` routes to these pages.
"""

from __future__ import annotations

import html
import json
import os
import urllib.parse
from dataclasses import dataclass, field
from pathlib import Path

STUDY_MARKERS = ("results.parquet", "study.json")
REPORT = "study.md"
ANALYSIS = "analysis.json"
FIGURE_SUFFIXES = (".png", ".svg")


@dataclass
class StudyInfo:
    """A study folder: its path relative to the served root (POSIX), the report's name and
    status counts (from analysis.json, when the report was written), its figures and files."""

    path: str
    name: str = ""
    counts: dict = field(default_factory=dict)
    report: str | None = None  # study.md's text
    figures: list[str] = field(default_factory=list)
    files: list[str] = field(default_factory=list)
    error: str | None = None


def inside(root: Path, candidate: Path) -> bool:
    """Whether `candidate`, with its links resolved, lies under `root` (a resolved path): what
    the run browser checks before it serves or lists a file."""
    try:
        candidate.resolve().relative_to(root)
        return True
    except (ValueError, OSError, RuntimeError):
        return False


def is_study(folder: Path) -> bool:
    return any((Path(folder) / marker).is_file() for marker in STUDY_MARKERS)


def read_study(root: Path, folder: Path) -> StudyInfo:
    """The StudyInfo of `folder` under the served `root`; files that resolve outside `root`
    (symlinks) are neither read nor listed."""
    relative = folder.relative_to(root).as_posix()
    info = StudyInfo(path="" if relative == "." else relative, name=folder.name)
    try:
        names = sorted(os.listdir(folder))
    except OSError as error:
        info.error = f"unreadable folder ({type(error).__name__})"
        return info
    for name in names:
        path = folder / name
        if name.startswith(".") or not path.is_file() or not inside(root, path):
            continue
        if name.endswith(FIGURE_SUFFIXES):
            info.figures.append(name)
        else:
            info.files.append(name)
    if ANALYSIS in info.files:
        try:
            document = json.loads((folder / ANALYSIS).read_text())
            info.name = str(document.get("name") or info.name)
            counts = document.get("counts")
            info.counts = {str(k): v for k, v in counts.items() if isinstance(v, int)} \
                if isinstance(counts, dict) else {}
        except (OSError, ValueError, AttributeError) as error:
            info.error = f"unreadable {ANALYSIS} ({type(error).__name__})"
    if REPORT in info.files:
        try:
            info.report = (folder / REPORT).read_text(errors="replace")
        except OSError as error:
            info.error = f"unreadable {REPORT} ({type(error).__name__})"
    return info


def find_studies(root: Path) -> list[StudyInfo]:
    """Study folders under `root`, sorted by path; symlinked and hidden folders are skipped (as
    for runs), and a study's own sub-folders (its case files) are not searched."""
    root = Path(root).resolve()
    studies = []
    for folder, dirs, files in os.walk(root, followlinks=False):
        dirs[:] = sorted(d for d in dirs if not d.startswith("."))
        if not any(marker in files for marker in STUDY_MARKERS):
            continue
        dirs[:] = []
        studies.append(read_study(root, Path(folder)))
    return sorted(studies, key=lambda s: s.path)


def _href(study: StudyInfo, name: str = "") -> str:
    prefix = f"/{study.path}/" if study.path else "/"
    return urllib.parse.quote(prefix + name)


def studies_section(studies: list[StudyInfo]) -> str:
    """The index's table of studies (empty string when there is none)."""
    if not studies:
        return ""
    rows = []
    for study in studies:
        counts = study.counts
        if counts:
            total = sum(counts.values())
            summary = (f"{total} case(s): {counts.get('ok', 0)} ok, "
                       f"{counts.get('diverged', 0)} diverged, {counts.get('error', 0)} error")
        else:
            summary = "no report yet"
        error = f'<br><span class="bad">{html.escape(study.error)}</span>' if study.error else ""
        links = " ".join(f'<a href="{_href(study, f)}">{html.escape(f)}</a>'
                         for f in study.figures + study.files)
        rows.append(f'<tr><td><a href="{_href(study)}">{html.escape(study.path or ".")}</a>'
                    f"{error}</td><td>{html.escape(study.name)}</td>"
                    f"<td>{html.escape(summary)}</td><td>{links}</td></tr>")
    return ("<h2>Studies</h2><table><tr><th>study</th><th>name</th><th>cases</th>"
            "<th>files</th></tr>" + "".join(rows) + "</table>")


# --------------------------------------------------------------------------- Markdown subset


def _table(lines: list[str]) -> str:
    def cells(line: str) -> list[str]:
        return [c.strip() for c in line.strip().strip("|").split("|")]

    head, *body = lines
    if body and set(body[0].replace("|", "").replace(":", "").strip()) <= {"-"}:
        body = body[1:]
    header = "".join(f"<th>{html.escape(c)}</th>" for c in cells(head))
    rows = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in cells(line)) + "</tr>"
                   for line in body)
    return f"<table><tr>{header}</tr>{rows}</table>"


def _image(line: str, figures: list[str]) -> str | None:
    """`![alt](name)` of a figure listed in the study's folder, else None (not rendered)."""
    if not (line.startswith("![") and line.endswith(")") and "](" in line):
        return None
    alt, _, target = line[2:-1].partition("](")
    if target not in figures:
        return None
    return (f'<a href="{urllib.parse.quote(target)}"><img src="{urllib.parse.quote(target)}" '
            f'alt="{html.escape(alt)}"></a>')


def markdown_html(text: str, figures: list[str]) -> str:
    """study.md as HTML: '#'/'##'/'###' headings, pipe tables, images of the folder's own
    figures (relative links), paragraphs; every text escaped."""
    parts: list[str] = []
    paragraph: list[str] = []
    table: list[str] = []

    def flush() -> None:
        if paragraph:
            parts.append(f"<p>{html.escape(' '.join(paragraph))}</p>")
            paragraph.clear()
        if table:
            parts.append(_table(table))
            table.clear()

    for raw in text.splitlines():
        line = raw.strip()
        if line.startswith("|"):
            if paragraph:
                flush()
            table.append(line)
            continue
        if table:
            flush()
        if not line:
            flush()
            continue
        level = len(line) - len(line.lstrip("#"))
        if 1 <= level <= 3 and line[level:level + 1] == " ":
            flush()
            parts.append(f"<h{level}>{html.escape(line[level + 1:])}</h{level}>")
            continue
        image = _image(line, figures)
        if image is not None:
            flush()
            parts.append(image)
            continue
        paragraph.append(line)
    flush()
    return "\n".join(parts)


def study_page(study: StudyInfo, style: str) -> str:
    """The page of one study: the report (or how to write it), figures not shown in it, and
    links to every file."""
    title = html.escape(study.name or study.path or ".")
    if study.report is not None:
        body = markdown_html(study.report, study.figures)
    else:
        body = ("<p>No report yet: <code>adaptive-tracking study-report "
                f"{html.escape(study.path or '.')}</code> writes study.md from the results.</p>")
    shown = {f for f in study.figures if f'src="{urllib.parse.quote(f)}"' in body}
    others = "".join(f'<a href="{urllib.parse.quote(f)}"><img src="{urllib.parse.quote(f)}" '
                     f'alt="{html.escape(f)}"></a>' for f in study.figures if f not in shown)
    files = "".join(f'<li><a href="{urllib.parse.quote(f)}">{html.escape(f)}</a></li>'
                    for f in study.files)
    error = f'<p class="bad">{html.escape(study.error)}</p>' if study.error else ""
    return (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{title}</title>"
            f"<style>{style}</style></head><body><p><a href='/'>&larr; all runs and studies</a>"
            f"</p><p class='dim'>study {html.escape(study.path or '.')}</p>{error}{body}"
            + (f"<h2>Other figures</h2>{others}" if others else "")
            + f"<h2>Files</h2><ul>{files or '<li>none</li>'}</ul></body></html>")
