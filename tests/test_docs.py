"""The documentation's links: every relative link and image of README.md and docs/*.md names a
file of the checkout, and every in-page anchor a heading of its page, so that text moved
between the README and docs/ cannot leave a reader at a missing file or section."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]

# [text](target) and ![alt](target), and <img src="target">; code spans are removed first.
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")
IMG_SRC = re.compile(r'<img\s[^>]*src="([^"]+)"')
CODE_BLOCK = re.compile(r"^(```|~~~).*?^\1", re.MULTILINE | re.DOTALL)
CODE_SPAN = re.compile(r"`[^`\n]*`")
INDENTED = re.compile(r"^(?: {4}|\t).*$", re.MULTILINE)


def github_anchor(heading: str) -> str:
    """The anchor GitHub gives a heading: lower case, punctuation other than hyphens and
    underscores dropped, spaces made hyphens."""
    text = heading.strip().lower().replace("`", "")
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def prose(text: str) -> str:
    """The page without code blocks, indented blocks and code spans, where link-like text is
    not a link."""
    return CODE_SPAN.sub("", INDENTED.sub("", CODE_BLOCK.sub("", text)))


def anchors(text: str) -> set[str]:
    return {github_anchor(line.lstrip("#")) for line in CODE_BLOCK.sub("", text).splitlines()
            if re.match(r"#{1,6} ", line)}


def targets(text: str) -> list[str]:
    body = prose(text)
    return LINK.findall(body) + IMG_SRC.findall(body)


def test_github_anchor_matches_known_headings():
    # Anchors as GitHub writes them for headings of this README.
    assert github_anchor("Beyond one machine") == "beyond-one-machine"
    assert github_anchor("Evaluation, baselines, figures, report") == (
        "evaluation-baselines-figures-report")
    assert github_anchor("`make train`: its run and its times") == (
        "make-train-its-run-and-its-times")


def test_the_link_finder_sees_links_and_skips_code():
    text = ("See [a](docs/a.md) and ![b](docs/b.png), <img src=\"docs/c.png\" width=\"5%\">.\n"
            "`[not](a link)`\n```\n[nor](this)\n```\n    [nor](indented)\n")
    assert targets(text) == ["docs/a.md", "docs/b.png", "docs/c.png"]


def broken_links(page: Path) -> list[str]:
    """The relative links and images of ``page`` that name no file, or no heading of it."""
    broken = []
    for target in targets(page.read_text()):
        if re.match(r"[a-z][a-z0-9+.-]*:", target):  # https:, mailto:
            continue
        path, _, anchor = target.partition("#")
        linked = (page.parent / path).resolve() if path else page
        if not linked.exists():
            broken.append(f"{target}: no such file")
        elif anchor and linked.suffix == ".md" and anchor not in anchors(linked.read_text()):
            broken.append(f"{target}: no heading with anchor #{anchor} in {linked.name}")
    return broken


def test_broken_links_are_found(tmp_path):
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "here.md").write_text("# A heading\n")
    page = tmp_path / "page.md"
    page.write_text("## Own section\n[ok](docs/here.md#a-heading) [ok](#own-section)\n"
                    "[gone](docs/gone.md) ![gone](docs/gone.png) [bad](docs/here.md#nowhere)\n"
                    "[bad](#nowhere) [web](https://example.org/x.md)\n")
    assert broken_links(page) == [
        "docs/gone.md: no such file", "docs/gone.png: no such file",
        "docs/here.md#nowhere: no heading with anchor #nowhere in here.md",
        "#nowhere: no heading with anchor #nowhere in page.md",
    ]


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_and_images_resolve(page):
    broken = broken_links(page)
    assert not broken, f"{page.name}: " + "; ".join(broken)


def test_the_docs_pages_are_reached_from_the_readme():
    readme_targets = {t.partition("#")[0] for t in targets((ROOT / "README.md").read_text())}
    for page in PAGES[1:]:
        if page.name == "report.md":  # written by make docs, shown in the README as its table
            continue
        assert f"docs/{page.name}" in readme_targets, f"README.md does not link docs/{page.name}"
