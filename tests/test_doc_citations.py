"""Every citation of a document resolves, so the repository stands alone.

Code and docs cite the project's own documents in three forms: `docs/design.md section 3.2`
(a numbered heading), `docs/decisions.md#d07` (an anchor: an explicit `<a id>` or a heading's
GitHub slug) and `docs/results.md, "Beyond the paper"` (a heading, or a paragraph's bold
lead such as `- **Logistics s_error.**`, by its title). Each must
name a file the repository has and a place in it that exists; nothing may cite a document the
repository does not hold (the design notes it was written from are not part of a clone).
"""

from __future__ import annotations

import re
import subprocess
from functools import cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOC = r"((?:docs/[\w./-]+|CONTRIBUTING|README)\.md)"
SECTION = re.compile(DOC + r",? sections? (\d+(?:\.\d+)*)")
ANCHOR = re.compile(DOC + r"#([\w-]+)")
TITLE = re.compile(DOC + r", \"([^\"]+)\"")
FOREIGN = re.compile(r"\b(DESIGN|STYLE)\.md\b|\.\./shared\b")
HEADING = re.compile(r"^(#{1,6})\s+(.*?)\s*#*\s*$")
TEXT = (".py", ".md", ".toml", ".sh", ".cfg", ".xml", ".service", ".env", ".txt")


def _tracked() -> list[Path]:
    out = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=ROOT, capture_output=True, text=True,
                         check=True).stdout.split()
    return [ROOT / f for f in out if f.endswith(TEXT) and not f.startswith("docs/results/") and (ROOT / f).is_file()]


def _slug(title: str) -> str:
    """GitHub's anchor for a heading: lower case, punctuation dropped, spaces to hyphens."""
    title = re.sub(r"<[^>]+>", "", title).strip().lower()
    return re.sub(r"[^\w\- ]", "", title).replace(" ", "-")


@cache
def _headings(doc: str) -> tuple[list[str], set[str]]:
    """(heading titles, anchors) of a document."""
    titles: list[str] = []
    anchors: set[str] = set()
    fence = False
    for line in (ROOT / doc).read_text().splitlines():
        if line.lstrip().startswith("```"):
            fence = not fence
        if fence:
            continue
        anchors.update(re.findall(r"<a\s+(?:id|name)=\"([^\"]+)\"", line))
        if m := HEADING.match(line):
            titles.append(m.group(2))
            anchors.add(_slug(m.group(2)))
        elif m := re.match(r"^\s*(?:[-*]\s+)?\*\*([^*]+)\*\*", line):
            titles.append(m.group(1))
    return titles, anchors


def _citations() -> list[tuple[str, str, str, str]]:
    """(where, kind, document, place) for every citation in the tree."""
    out = []
    for path in _tracked():
        text = path.read_text(errors="replace")
        where = str(path.relative_to(ROOT))
        text = re.sub(r"\s*\n\s*(?:#\s*)?", " ", text)  # a citation may wrap across lines (and comment marks)
        out += [(where, "section", d, n) for d, n in SECTION.findall(text)]
        out += [(where, "anchor", d, a) for d, a in ANCHOR.findall(text)]
        out += [(where, "title", d, t) for d, t in TITLE.findall(text)]
    return out


def _resolves(kind: str, doc: str, place: str) -> bool:
    if not (ROOT / doc).is_file():
        return False
    titles, anchors = _headings(doc)
    if kind == "section":
        return any(re.match(rf"{re.escape(place)}(?:\.|\s|$)", t) for t in titles)
    if kind == "anchor":
        return place in anchors
    low = place.lower()
    return any(t.lower().startswith(low) or low in t.lower() for t in titles)


def test_every_citation_resolves():
    bad = [f"{w}: {d} {k} {p!r}" for w, k, d, p in _citations() if not _resolves(k, d, p)]
    assert not bad, "citations that point nowhere:\n" + "\n".join(sorted(set(bad)))


def test_there_are_citations_to_check():
    kinds = {k for _, k, _, _ in _citations()}
    assert {"section", "anchor"} <= kinds


def test_nothing_cites_a_document_the_repository_does_not_have():
    bad = []
    for path in _tracked():
        if path.name == Path(__file__).name:
            continue
        for i, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
            if FOREIGN.search(line):
                bad.append(f"{path.relative_to(ROOT)}:{i}: {line.strip()[:100]}")
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize(("kind", "doc", "place", "ok"), [
    ("section", "docs/design.md", "3", True),
    ("section", "docs/design.md", "99", False),
    ("anchor", "docs/decisions.md", "no-such-anchor", False),
    ("title", "docs/nowhere.md", "x", False),
])
def test_the_check_can_fail(kind, doc, place, ok):
    assert _resolves(kind, doc, place) is ok
