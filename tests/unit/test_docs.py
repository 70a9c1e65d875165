"""The README and the pages under docs/ render as they are meant to: every
table whole (no row cut off by a paragraph, no row with more or fewer cells
than its header), every relative link and image pointing to a file (and
heading) that exists, and a README short enough to read in ten minutes.
Rendered with markdown-it-py, CommonMark with GitHub's tables."""

from __future__ import annotations

import re
from pathlib import Path
from urllib.parse import unquote, urlsplit

import pytest
from markdown_it import MarkdownIt

ROOT = Path(__file__).resolve().parents[2]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
README_MAX_LINES = 260

MD = MarkdownIt("commonmark").enable("table")


def cells(row: str) -> int:
    """How many cells a source table row has: its pipes that are not
    escaped (`\\|`, also inside code spans, as GitHub reads them), less
    the leading and trailing ones."""
    row = row.strip()
    row = row.removeprefix("|")
    if row.endswith("|") and not row.endswith("\\|"):
        row = row[:-1]
    return len(re.split(r"(?<!\\)\|", row))


def table_problems(text: str) -> list[str]:
    """What breaks the tables of a markdown text: a row whose cell count is
    not its header's, and table rows that render as a paragraph (a table
    cut by a blank line or a paragraph, or rows with no header)."""
    lines = text.splitlines()
    tokens = MD.parse(text)
    problems = []
    for i, tok in enumerate(tokens):
        if tok.type == "table_open" and tok.map:
            start, end = tok.map
            thead_end = next(k for k in range(i, len(tokens)) if tokens[k].type == "thead_close")
            header = sum(1 for t in tokens[i:thead_end] if t.type == "th_open")
            for n in range(start, end):
                if n == start + 1:  # the delimiter row
                    continue
                if cells(lines[n]) != header:
                    problems.append(f"line {n + 1}: a row of {cells(lines[n])} cells under a header of {header}")
        if tok.type == "paragraph_open" and tok.map:
            start, end = tok.map
            for n in range(start, end):
                if lines[n].lstrip().startswith("|") and lines[n].rstrip().endswith("|"):
                    problems.append(f"line {n + 1}: a table row rendered as text")
    return problems


def slug(heading: str) -> str:
    """The anchor GitHub gives a heading: lower case, punctuation dropped,
    spaces as hyphens."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def anchors(path: Path) -> set[str]:
    tokens = MD.parse(path.read_text())
    return {slug(tokens[i + 1].content) for i, t in enumerate(tokens) if t.type == "heading_open"}


def targets(text: str) -> list[tuple[int, str]]:
    """(line, address) of every link and image of a markdown text."""
    out = []
    for tok in MD.parse(text):
        for child in tok.children or []:
            address = child.attrGet("href") if child.type == "link_open" else (
                child.attrGet("src") if child.type == "image" else None)
            if address is not None:
                out.append(((tok.map or [0])[0] + 1, str(address)))
    return out


def link_problems(path: Path) -> list[str]:
    """Relative links and images of the page at path that point to no file,
    or to a heading the page they point to does not have."""
    problems = []
    for line, address in targets(path.read_text()):
        parts = urlsplit(address)
        if parts.scheme or parts.netloc or address.startswith("mailto:"):
            continue
        target = (path.parent / unquote(parts.path)).resolve() if parts.path else path
        if not target.exists():
            problems.append(f"line {line}: {address} -> {target} does not exist")
        elif parts.fragment and target.suffix == ".md" and unquote(parts.fragment) not in anchors(target):
            problems.append(f"line {line}: {address}: {target.name} has no heading #{parts.fragment}")
    return problems


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_tables_are_whole(page: Path) -> None:
    assert table_problems(page.read_text()) == []


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_and_images_exist(page: Path) -> None:
    assert link_problems(page) == []


def test_readme_is_short() -> None:
    n = len((ROOT / "README.md").read_text().splitlines())
    assert n <= README_MAX_LINES, f"README.md has {n} lines; keep it to {README_MAX_LINES} (details go under docs/)"


def test_the_checks_see_what_breaks_a_table() -> None:
    whole = "| a | b |\n|---|---|\n| `x\\|y` | 2 |\n"
    assert table_problems(whole) == []
    cut = "| a | b |\n|---|---|\n| 1 | 2 |\nA paragraph in the table.\n\n| 3 | 4 |\n"
    assert table_problems(cut) == ["line 4: a row of 1 cells under a header of 2",  # the paragraph, as a row
                                   "line 6: a table row rendered as text"]
    ragged = "| a | b |\n|---|---|\n| 1 | 2 | 3 |\n"
    assert table_problems(ragged) == ["line 3: a row of 3 cells under a header of 2"]


def test_the_checks_see_a_missing_file(tmp_path: Path) -> None:
    (tmp_path / "here.md").write_text("# Here\n\n## A section (b)\n")
    page = tmp_path / "page.md"
    page.write_text("[ok](here.md#a-section-b) ![gone](images/gone.png) [web](https://example.org) [no](here.md#x)\n")
    problems = link_problems(page)
    assert len(problems) == 2
    assert "gone.png" in problems[0] and "#x" in problems[1]
