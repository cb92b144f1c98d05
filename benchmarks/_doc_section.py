"""Replace one '## ' section of docs/benchmarks.md (each benchmark script owns one section)."""

from __future__ import annotations

from pathlib import Path
import re

DOC = Path(__file__).resolve().parent.parent / 'docs' / 'benchmarks.md'
PREAMBLE = '# Benchmarks\n\nFigures printed by the scripts in `benchmarks/`.\n'


def update_section(heading: str, section: str, path: Path = DOC) -> None:
    """
    Replace the section that starts with ``heading`` up to the next '## ' heading, or append it.

    ``section`` is the whole section text, its heading line included; other sections are kept.
    """
    text = path.read_text() if path.exists() else PREAMBLE
    pattern = re.compile(rf'^{re.escape(heading)}\n.*?(?=^## |\Z)', re.S | re.M)
    body = section.rstrip('\n') + '\n\n'
    if pattern.search(text):
        text = pattern.sub(lambda _: body, text, count=1)
    else:
        text = text.rstrip('\n') + '\n\n' + body
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text.rstrip('\n') + '\n')
