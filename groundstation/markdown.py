"""Markdown for the reports users read: a table cell that stays one cell.

A ``|`` inside a cell ends it in every renderer of GitHub-flavoured tables (a definition such as
"|mean altitude error|" lost its text), and a newline ends the row: the one is escaped, the other
becomes a space.
"""

from __future__ import annotations

from typing import Any


def md_cell(value: Any) -> str:
    """``value`` as the text of one Markdown table cell."""
    return " ".join(str(value).splitlines()).replace("|", "\\|")
