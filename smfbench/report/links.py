"""Links from a finding to the table behind it: GitHub's heading anchors of a markdown file."""

from __future__ import annotations

import re
from dataclasses import dataclass


def github_slug(heading: str) -> str:
    """The anchor GitHub gives a markdown heading: lower case, punctuation dropped, spaces to -."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def heading_anchors(markdown: str) -> list[tuple[str, str]]:
    """(heading text, anchor) of every heading, repeated anchors numbered as GitHub does."""
    seen: dict[str, int] = {}
    out = []
    for line in markdown.splitlines():
        m = re.match(r"^#{1,6} (.+)$", line)
        if not m:
            continue
        slug = github_slug(m.group(1))
        n = seen.get(slug, 0)
        seen[slug] = n + 1
        out.append((m.group(1), slug if n == 0 else f"{slug}-{n}"))
    return out


@dataclass
class Links:
    """Links into the report; `target` is REPORT.md as the linking document names it ("" within)."""

    target: str
    anchors: list[tuple[str, str]]

    def to(self, heading_start: str, text: str = "table") -> str:
        """A markdown link to the first heading starting with `heading_start` (else the file)."""
        anchor = next((a for h, a in self.anchors if h.startswith(heading_start)), None)
        return f"[{text}]({self.target}#{anchor})" if anchor else f"[{text}]({self.target})"
