"""The README: short, every link resolves, the answer's links land on headings of REPORT.md."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from smfbench.report.answer import MAX_BULLETS
from smfbench.report.links import github_slug, heading_anchors
from smfbench.report.readme import ANSWER

ROOT = Path(__file__).resolve().parents[1]
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def _links(path: Path) -> list[str]:
    return [m.group(1) for m in LINK.finditer(path.read_text(encoding="utf-8"))]


def test_readme_is_at_most_300_lines():
    assert len((ROOT / "README.md").read_text(encoding="utf-8").splitlines()) <= 300


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: p.name)
def test_every_link_resolves_to_a_file_and_heading_of_the_repository(doc):
    links = [u for u in _links(doc) if not re.match(r"^[a-z]+:", u)]
    assert links, f"{doc.name} links nowhere"
    for url in links:
        target, _, anchor = url.partition("#")
        path = (doc.parent / target).resolve() if target else doc
        assert path.exists(), f"{doc.name}: {url} -> {path} does not exist"
        assert ROOT in path.parents or path == ROOT, f"{doc.name}: {url} leaves the repository"
        if anchor:
            anchors = {a for _, a in heading_anchors(path.read_text(encoding="utf-8"))}
            assert anchor in anchors, f"{doc.name}: {url}: no heading with that anchor"


def test_the_answer_has_at_most_max_bullets_each_linking_into_the_report():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    body = text.split(ANSWER[0], 1)[1].split(ANSWER[1], 1)[0].strip().splitlines()
    bullets = [line for line in body if line.startswith("- ")]
    assert 1 <= len(bullets) <= MAX_BULLETS
    for line in bullets:
        assert line.startswith("- **") and "](results/REPORT.md#" in line, line
    # the arrivals at a collision budget lead (the certified frontier first, where one is
    # stored), each bullet's table right after it
    assert bullets[0].startswith(("- **Certified at a ", "- **At a ")) and body[0] == bullets[0]
    table = [line for line in body if line.startswith("|")]
    assert table and body[1] == "" and body[2].startswith("|")
    blocks, current = [], []
    for line in body:
        if line.startswith("|"):
            current.append(line)
        elif current:
            blocks.append(current)
            current = []
    blocks += [current] if current else []
    for block in blocks:  # a table of rows of one width, after a bullet and a blank line
        assert all(line.count("|") == block[0].count("|") for line in block)
        start = body.index(block[0])
        assert body[start - 1] == "" and body[start - 2].startswith("- **")
    assert set(body) - set(bullets) - set(table) <= {""}


@pytest.mark.parametrize(
    "heading, anchor",
    [  # examples from GitHub's documentation of section links, and punctuation seen there
        ("Sample Section", "sample-section"),
        (
            "This'll be a _Helpful_ Section About the Greek Letter Θ!",
            "thisll-be-a-_helpful_-section-about-the-greek-letter-θ",
        ),
        ("Estimation RMSE (mean ± 95% t-interval)", "estimation-rmse-mean--95-t-interval"),
        ("Map m: rate smf_mpc - ukf_mpc", "map-m-rate-smf_mpc---ukf_mpc"),
    ],
)
def test_github_slug_matches_githubs_rule(heading, anchor):
    assert github_slug(heading) == anchor


def test_repeated_headings_are_numbered_as_github_numbers_them():
    assert [a for _, a in heading_anchors("# A\n## A\ntext\n### A b\n## A\n")] == [
        "a",
        "a-1",
        "a-b",
        "a-2",
    ]
