"""Writing one section of benchmarks/RESULTS.md without touching the others."""

from __future__ import annotations

from pathlib import Path

MARKERS = ("<!-- one-path -->", "<!-- peers -->", "<!-- compiles -->", "<!-- pipeline -->", "<!-- viewcap -->", "<!-- ceilings -->", "<!-- follow -->", "<!-- follow-2976 -->", "<!-- methods -->", "<!-- engine -->", "<!-- fit -->", "<!-- annotate-tiles -->", "<!-- bfov -->")


def replace_section(path: Path, marker: str, section: str) -> None:
    """Put ``section`` (which starts with ``marker``) in place of the old one; sections keep MARKERS' order."""
    text = path.read_text() if path.exists() else "# Benchmarks\n"
    found = sorted((text.index(m), m) for m in MARKERS if m in text)
    head = text[: found[0][0]] if found else text
    sections = {m: text[pos : (found[i + 1][0] if i + 1 < len(found) else len(text))] for i, (pos, m) in enumerate(found)}
    sections[marker] = section
    body = "\n".join(sections[m].strip() + "\n" for m in MARKERS if m in sections)
    path.write_text(head.rstrip() + "\n\n" + body)
