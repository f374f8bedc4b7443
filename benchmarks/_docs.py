"""The one way a benchmark writes its numbers into a docs page: a marked section.

A page holds ``begin`` ... ``end`` markers (HTML comments, invisible in the rendered page);
:func:`write_section` replaces what lies between them, or appends a new marked section
when the page has none yet, so that a rerun updates the numbers in place.
"""

from __future__ import annotations

import re
from pathlib import Path

__all__ = ["write_section"]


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
