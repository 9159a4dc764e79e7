"""The documentation's relative links lead somewhere: every link in README.md, docs/ and
results/README.md that is not a web address names a file or folder of the repository, and a
`#section` after a Markdown page names one of that page's headings (GitHub's anchors)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PAGES = sorted([REPO / "README.md", REPO / "results" / "README.md", *(REPO / "docs").rglob("*.md")])

FENCE = re.compile(r"^\s*(```|~~~)")
INLINE_CODE = re.compile(r"(`+)(?:(?!\1).)+?\1")
LINK = re.compile(r"!?\[(?:[^\[\]]|\[[^\]]*\])*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
REFERENCE = re.compile(r"^\s*\[[^\]]+\]:\s*<?(\S+?)>?(?:\s+\"[^\"]*\")?\s*$")
HEADING = re.compile(r"^(#{1,6})\s+(.*?)\s*#*\s*$")
SCHEME = re.compile(r"^[a-zA-Z][a-zA-Z0-9+.-]*:")


def _prose_lines(text: str) -> list[str]:
    """The page's lines outside fenced code blocks."""
    lines, in_code = [], False
    for line in text.splitlines():
        if FENCE.match(line):
            in_code = not in_code
            continue
        if not in_code:
            lines.append(line)
    return lines


def links(text: str) -> list[str]:
    """Every link target of a Markdown text, inline code and code blocks left out."""
    found = []
    for line in _prose_lines(text):
        line = INLINE_CODE.sub("", line)
        found += [m.group(1) for m in LINK.finditer(line)]
        ref = REFERENCE.match(line)
        if ref:
            found.append(ref.group(1))
    return found


def anchor(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces made hyphens."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # a link in a heading anchors on its text
    return re.sub(r"[^\w\- ]", "", text.strip().lower()).replace(" ", "-")


def anchors(text: str) -> set[str]:
    """The anchors of a page's headings; a repeated heading gets -1, -2, ... as on GitHub."""
    seen: dict[str, int] = {}
    out = set()
    for line in _prose_lines(text):
        m = HEADING.match(line)
        if not m:
            continue
        base = anchor(m.group(2))
        n = seen.get(base, 0)
        seen[base] = n + 1
        out.add(base if n == 0 else f"{base}-{n}")
    return out


def broken_links(page: Path, root: Path = REPO) -> list[str]:
    """The links of `page` that name no file or folder, or no heading of the page they name."""
    text = page.read_text(encoding="utf-8")
    broken = []
    for target in links(text):
        if SCHEME.match(target) or target.startswith("//"):
            continue  # a web address (or mailto:), not checked here
        path, _, fragment = target.partition("#")
        dest = (page.parent / path).resolve() if path else page
        if not dest.exists():
            broken.append(f"{target}: no file {dest.relative_to(root) if dest.is_relative_to(root) else dest}")
        elif fragment and dest.suffix == ".md" and fragment not in anchors(dest.read_text(encoding="utf-8")):
            broken.append(f"{target}: no heading with anchor #{fragment} in {dest.relative_to(root)}")
    return broken


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(REPO)))
def test_relative_links_lead_somewhere(page):
    broken = broken_links(page)
    assert not broken, f"{page.relative_to(REPO)} has links that lead nowhere:\n" + "\n".join(broken)


def test_the_checker_finds_what_it_should(tmp_path):
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "other.md").write_text("# Other page\n\n## The configs' Task SR (2026-12-25)\n")
    page = tmp_path / "docs" / "page.md"
    page.write_text("# A page\n\n"
                    "[fine](other.md) [fine too](other.md#the-configs-task-sr-2026-12-25) [here](#a-page)\n"
                    "[gone](missing.md) [bad anchor](other.md#nowhere) ![picture](figures/none.png)\n"
                    "[web](https://example.org/x.md) `[in code](nothing.md)`\n"
                    "```\n[in a block](nothing_either.md)\n```\n")
    assert links(page.read_text()) == ["other.md", "other.md#the-configs-task-sr-2026-12-25", "#a-page",
                                       "missing.md", "other.md#nowhere", "figures/none.png",
                                       "https://example.org/x.md"]
    broken = broken_links(page, root=tmp_path)
    assert [b.split(":")[0] for b in broken] == ["missing.md", "other.md#nowhere", "figures/none.png"]
