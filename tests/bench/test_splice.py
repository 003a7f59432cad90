"""benchmarks/splice.py: one section replaced or inserted, every other line kept."""

from __future__ import annotations

from pathlib import Path

from benchmarks.splice import splice_section

REPORT = """# Report

## 3. Convergence
old convergence

## 3b. Settling
old settle
| table |

## 4. Scaling
scaling text
"""


def test_existing_section_is_replaced_and_the_rest_kept(tmp_path: Path) -> None:
    """The 3b section's lines give way to the new ones; 3 and 4 are byte for byte as they were."""
    doc = tmp_path / "report.md"
    doc.write_text(REPORT, encoding="utf-8")
    splice_section(doc, "## 3b. ", "## 3b. Settling\nnew settle\n")
    text = doc.read_text(encoding="utf-8")
    assert "old settle" not in text and "| table |" not in text
    assert "## 3b. Settling\nnew settle\n\n## 4. Scaling\nscaling text\n" in text
    assert text.startswith("# Report\n\n## 3. Convergence\nold convergence\n\n## 3b. Settling")


def test_missing_section_goes_before_the_named_one_or_last(tmp_path: Path) -> None:
    """No "## 6." section: inserted before "## 4.", or appended when that is missing too."""
    doc = tmp_path / "report.md"
    doc.write_text(REPORT, encoding="utf-8")
    splice_section(doc, "## 6. ", "## 6. Physics\nrows", before="## 4. ")
    text = doc.read_text(encoding="utf-8")
    assert "old settle\n| table |\n\n## 6. Physics\nrows\n\n## 4. Scaling" in text
    splice_section(doc, "## 9. ", "## 9. Last\nend", before="## 99. ")
    assert doc.read_text(encoding="utf-8").endswith("scaling text\n\n## 9. Last\nend\n")
