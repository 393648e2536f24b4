"""The README is a front page: short, every page of ``docs/`` reachable from it, every local link and image there.
The numbers it quotes are checked by ``tests/test_docs_numbers.py``."""

import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
LINK = re.compile(r"!?\[[^\]]*\]\(([^)#\s]+)(#[^)\s]*)?\)")
PAGES = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]


def local_links(page: Path):
    """``(target path, anchor or "")`` of each relative link or image of ``page``."""
    for target, anchor in LINK.findall(page.read_text()):
        if not re.match(r"[a-z]+://", target):
            yield (page.parent / target).resolve(), anchor


def anchors(page: Path) -> set:
    """GitHub's heading anchors: lower case, punctuation other than ``-`` and ``_`` dropped, spaces to ``-``."""
    heads = re.findall(r"^#+ (.+)$", page.read_text(), flags=re.M)
    return {"#" + re.sub(r"[^\w\- ]", "", h.strip().lower()).replace(" ", "-") for h in heads}


def test_the_readme_is_a_front_page():
    text = (REPO / "README.md").read_text()
    assert len(text.splitlines()) < 220
    for section in (
        "Quick start",
        "What you get",
        "Results at a glance",
        "Experiments",
        "Pipeline",
        "Profiles and hardware",
        "Data sources",
        "Layout",
        "Development",
        "Citation",
    ):
        assert f"## {section}" in text, section
    assert "make test" in text and "make run" in text


def test_every_docs_page_is_linked_from_the_readme_or_another_page():
    linked = {target for page in PAGES for target, _ in local_links(page)}
    for page in PAGES[1:]:
        assert page.resolve() in linked, f"{page.name} is linked from nowhere"


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_local_links_and_images_exist(page):
    for target, anchor in local_links(page):
        assert target.exists(), f"{page.name}: {target} does not exist"
        if anchor and target.suffix == ".md":
            assert anchor in anchors(target), f"{page.name}: no heading {anchor} in {target.name}"


def test_the_anchor_rule():
    page = REPO / "docs" / "results.md"
    assert "#table-1-at-paper-shape-counted-not-timed" in anchors(page)


def test_the_tiny_settings_page_has_a_line_per_key_of_the_profile():
    """docs/tiny-settings.md says why each value of conf/profile/tiny.yaml is what it is, in at most 150 lines."""
    import yaml

    def leaves(tree, prefix=""):
        for key, value in tree.items():
            yield from leaves(value, f"{prefix}{key}.") if isinstance(value, dict) else [prefix + key]

    page = (REPO / "docs" / "tiny-settings.md").read_text()
    assert len(page.splitlines()) <= 150
    keys = {t for row in re.findall(r"^\| ([^|]+) \|", page, flags=re.M) for t in re.findall(r"`([\w.]+)`", row)}
    profile = yaml.safe_load((REPO / "conf" / "profile" / "tiny.yaml").read_text())
    missing = [p for p in leaves(profile) if p != "profile" and not any(p == k or p.endswith("." + k) for k in keys)]
    assert missing == []
