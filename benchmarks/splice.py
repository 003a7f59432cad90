"""Put one regenerated section into an existing report, leaving every other section as it is."""

from __future__ import annotations

from pathlib import Path


def splice_section(document: Path, heading: str, section: str, before: str | None = None) -> None:
    """Replace the document's section whose heading starts with `heading` by `section`.

    heading: e.g. "## 3b. " (the section runs to the next "## " heading). Where the document
    has no such section, `section` goes before the heading starting with `before`, else last.
    """
    lines = document.read_text(encoding="utf-8").splitlines()
    new = section.rstrip("\n").splitlines()
    start = next((i for i, t in enumerate(lines) if t.startswith(heading)), None)
    if start is None:
        at = len(lines)
        if before is not None:
            at = next((i for i, t in enumerate(lines) if t.startswith(before)), len(lines))
        gap = [""] if at == len(lines) and lines and lines[-1].strip() else []
        lines[at:at] = [*gap, *new, ""]
    else:
        end = next(
            (i for i in range(start + 1, len(lines)) if lines[i].startswith("## ")), len(lines)
        )
        lines[start:end] = [*new, ""]
    document.write_text("\n".join(lines).rstrip("\n") + "\n", encoding="utf-8")
