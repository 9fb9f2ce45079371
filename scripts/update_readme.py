"""Write results/REPORT.md and the README's answer bullets from the stored results/."""

from __future__ import annotations

from pathlib import Path

from smfbench.report.readme import update_readme

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    """Write results/REPORT.md and the README's answer between its markers."""
    update_readme(ROOT / "README.md", ROOT / "results")


if __name__ == "__main__":
    main()
