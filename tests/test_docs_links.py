"""The README, the pages of docs/ and the FMUs' readmes: every relative link resolves, and the
README is a front door.

A link is ``[text](target)`` or ``![alt](target)`` outside code (fenced blocks, indented
blocks and inline code spans are not read). A relative target must name a file or folder
of the repository, read from the linking page's folder; a ``#fragment`` of a Markdown
target must be the anchor of one of its headings, as GitHub makes them (lower case,
punctuation but ``-`` and ``_`` dropped, spaces as ``-``, ``-1``, ``-2`` ... for repeated
headings). Links to web pages (``http://``, ``https://``, ``mailto:``) are not followed.
"""

import re
from functools import lru_cache

import pytest

from helpers import REPO

DOCS = REPO / "docs"
#: Folders of the repository that hold no page of its own: written by the main job, the
#: builds or the tools.
NOT_PAGES = {"build", "out"}
#: Every Markdown file of the repository: the README, docs/, the FMUs' and packages' readmes.
PAGES = sorted(p for p in REPO.rglob("*.md")
               if p.relative_to(REPO).parts[0] not in NOT_PAGES
               and not any(part.startswith(".") for part in p.relative_to(REPO).parts[:-1]))
LINK = re.compile(r"!?\[(?:[^\[\]]|\[[^\]]*\])*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
FENCE = re.compile(r"^\s*(```|~~~)")
WEB = ("http://", "https://", "mailto:")
#: How long the README may grow: a front door, the rest is in docs/.
README_LINES = 150


def prose(text, spans=False):
    """The lines of Markdown ``text`` outside code blocks, inline code spans blanked
    (kept with ``spans``)."""
    lines, fenced, previous_blank = [], False, True
    for line in text.splitlines():
        if FENCE.match(line):
            fenced = not fenced
            continue
        indented = line.startswith(("    ", "\t")) and previous_blank
        previous_blank = not line.strip() or (indented and previous_blank)
        if fenced or indented:
            continue
        lines.append(line if spans else re.sub(r"`[^`]*`", "``", line))
    return lines


def slug(heading):
    """GitHub's anchor of a heading's text."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading.strip().lower())
    text = re.sub(r"[^\w\- ]", "", text.replace("`", ""))
    return text.replace(" ", "-")


@lru_cache(maxsize=None)
def anchors(path):
    """Every heading anchor of the Markdown file ``path``."""
    found, seen = set(), {}
    for line in prose(path.read_text(encoding="utf-8"), spans=True):
        match = re.match(r"#{1,6}\s+(.*?)\s*#*\s*$", line)
        if match:
            base = slug(match.group(1))
            count = seen.get(base, 0)
            seen[base] = count + 1
            found.add(base if count == 0 else f"{base}-{count}")
    return frozenset(found)


def links(page):
    """The relative link targets of ``page``, in order."""
    return [target for line in prose(page.read_text(encoding="utf-8"))
            for target in LINK.findall(line) if not target.startswith(WEB)]


def broken(page, target):
    """Why ``target`` (a link of ``page``) does not resolve, or None."""
    name, _, fragment = target.partition("#")
    path = (page.parent / name).resolve() if name else page
    if not path.exists():
        return f"{target}: no file {path.relative_to(REPO) if path.is_relative_to(REPO) else path}"
    if fragment and path.suffix == ".md" and fragment not in anchors(path):
        return f"{target}: no heading with the anchor #{fragment} in {path.name}"
    return None


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(REPO)))
def test_every_relative_link_resolves(page):
    problems = [why for why in (broken(page, target) for target in links(page)) if why]
    assert not problems, "\n".join(problems)


def test_the_checker_finds_what_is_broken(tmp_path):
    # The rules above, on a page made to break each of them once (and pass the rest).
    (tmp_path / "other.md").write_text("# Other page\n\n## A `code` heading, twice?\n\n"
                                       "## A `code` heading, twice?\n", encoding="utf-8")
    page = tmp_path / "page.md"
    page.write_text("# Page\n\n[ok](other.md) [ok](other.md#a-code-heading-twice-1) "
                    "[ok](#page) ![ok](other.md)\n[missing](nothing.md) "
                    "[bad anchor](other.md#nowhere) [bad own anchor](#nowhere)\n"
                    "`[in code](nothing.md)`\n\n    [indented](nothing.md)\n\n"
                    "```\n[fenced](nothing.md)\n```\n[web](https://example.org/x)\n",
                    encoding="utf-8")
    found = links(page)
    assert found == ["other.md", "other.md#a-code-heading-twice-1", "#page", "other.md",
                     "nothing.md", "other.md#nowhere", "#nowhere"]
    assert [t for t in found if broken(page, t)] == ["nothing.md", "other.md#nowhere",
                                                     "#nowhere"]


def test_the_readme_is_a_front_door():
    # Short, and a link to every page of docs/ (its "Where to go next").
    text = (REPO / "README.md").read_text(encoding="utf-8")
    assert len(text.splitlines()) <= README_LINES
    targets = {target.partition("#")[0] for target in links(REPO / "README.md")}
    pages = {f"docs/{page.name}" for page in DOCS.glob("*.md")}
    assert pages - targets == set(), "docs/ pages the README does not point at"
    assert "docs/figures/" in targets
