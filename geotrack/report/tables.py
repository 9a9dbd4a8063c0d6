"""The markdown summaries of the output folders (``summary.md``) as the page's blocks.

``geotrack simulate --runs`` and ``geotrack montecarlo`` print their
``summary.md``; the report shows the same text, its tables as tables.
"""

from __future__ import annotations


def markdown_blocks(text: str) -> list[dict]:
    """Headings, paragraphs and pipe tables of a markdown text, in order.

    Parameters
    ----------
    text : str
        Markdown with ``#`` headings, paragraphs and pipe tables (a header
        row, a ``|---|`` row, body rows).

    Returns
    -------
    list of dict
        ``{"heading": str}``, ``{"text": str}`` or ``{"columns": [...], "rows": [[...], ...]}``.

    Examples
    --------
    >>> markdown_blocks("# T\\n\\n| a | b |\\n|---|---|\\n| 1 | 2 |\\nend")
    [{'heading': 'T'}, {'columns': ['a', 'b'], 'rows': [['1', '2']]}, {'text': 'end'}]
    """
    blocks: list[dict] = []
    table: list[list[str]] = []

    def close_table() -> None:
        if table:
            body = [r for r in table[1:] if not all(set(c) <= set("-: ") for c in r)]
            blocks.append({"columns": table[0], "rows": body})
            table.clear()

    for raw in text.splitlines():
        line = raw.strip()
        if line.startswith("|"):
            table.append([c.strip() for c in line.strip("|").split("|")])
            continue
        close_table()
        if not line:
            continue
        if line.startswith("#"):
            blocks.append({"heading": line.lstrip("#").strip()})
        elif blocks and "text" in blocks[-1]:
            blocks[-1]["text"] += " " + line
        else:
            blocks.append({"text": line})
    close_table()
    return blocks
