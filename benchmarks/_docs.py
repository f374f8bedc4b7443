"""The one way a benchmark writes its numbers into a docs page: a marked section.

A page holds ``begin`` ... ``end`` markers (HTML comments, invisible in the rendered page);
:func:`write_section` replaces what lies between them, or appends a new marked section
when the page has none yet, so that a rerun updates the numbers in place.
"""

from __future__ import annotations

import re
from pathlib import Path

__all__ = ["ROOT", "DOCS", "IMAGES", "write_section", "publish_table"]

#: The repository, its docs folder and the docs' pictures folder.
ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
IMAGES = DOCS / "images"


def write_section(path: Path, begin: str, end: str, body: str, *,
                  new_page: str = "") -> None:
    """Write ``begin``, ``body``, ``end`` into ``path`` in place of its marked section.

    Parameters
    ----------
    path : Path
        The Markdown page.
    begin, end : str
        The markers.
    body : str
        What goes between them.
    new_page : str, optional
        The page's text when ``path`` does not exist yet (a title, say).
    """
    text = path.read_text(encoding="utf-8") if path.exists() else new_page
    section = f"{begin}\n{body}\n{end}"
    if begin in text and end in text:
        text = re.sub(re.escape(begin) + ".*?" + re.escape(end), lambda _: section, text,
                      count=1, flags=re.S)
    else:
        text = text.rstrip("\n") + ("\n\n" if text.strip() else "") + section + "\n"
    path.write_text(text, encoding="utf-8")


def publish_table(lines: list[str], path: Path, begin: str, end: str, *, write: bool,
                  new_page: str = "") -> None:
    """Print a benchmark's Markdown ``lines`` and, if ``write``, put them in ``path``.

    Parameters
    ----------
    lines : list of str
        The table (and any notes), one line each.
    path : Path
        The docs page; its marked section is replaced (see :func:`write_section`).
    begin, end : str
        The section's markers.
    write : bool
        Write the page (a benchmark's ``--no-write`` only prints).
    new_page : str, optional
        The page's text when ``path`` does not exist yet.
    """
    table = "\n".join(lines)
    print(table)
    if write:
        write_section(path, begin, end, table, new_page=new_page)
        print(f"wrote {path.relative_to(ROOT)}")
