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


def per_target_blocks(metrics: dict) -> list[dict]:
    """The per-target table of a paired evaluation after several targets (its ``summary.md``
    has the fleet's figures only): each strategy's mean over the complete runs of each
    target's fraction seen and longest loss, targets by number (run ``i``'s ``k``-th track).

    Parameters
    ----------
    metrics : dict
        Its ``metrics.json`` (:func:`geotrack.experiments.evaluation.targets.summarise_targets`).

    Returns
    -------
    list of dict
        A heading, the table and a note, as :func:`markdown_blocks`' blocks.

    Examples
    --------
    >>> m = {"evaluation": {"n_targets": 2}, "strategies": {"split": {
    ...      "per_target_fraction_seen": [0.5, 0.25], "per_target_longest_loss_s": [3.0, 7.5]}}}
    >>> per_target_blocks(m)[1]["rows"]
    [['split', '0.500', '3.0 s', '0.250', '7.5 s']]
    """
    k = int(metrics["evaluation"]["n_targets"])
    columns = ["strategy"]
    for t in range(k):
        columns += [f"target {t}: seen", f"target {t}: longest loss"]
    rows = []
    for name, e in metrics["strategies"].items():
        seen, loss = e.get("per_target_fraction_seen"), e.get("per_target_longest_loss_s")
        cells = [name]
        for t in range(k):
            cells += ["-", "-"] if seen is None or loss is None else [
                f"{seen[t]:.3f}", f"{loss[t]:.1f} s"]  # fmt: skip
        rows.append(cells)
    return [
        {"heading": "Per target (means over the complete runs)"},
        {"columns": columns, "rows": rows},
        {
            "text": "Fraction of each run's mission the target is seen by at least one UAV, and "
            "its longest loss; target k is the k-th track of every run."
        },
    ]
