"""The colour of each group of a several-target plan, the same in every output.

``plan.png``, ``orbits.geojson`` (its ``colour`` property) and ``plan.kml``
draw group ``g`` in :func:`group_colour` ``(g)``: matplotlib's ``tab10``
colours (distinct, and readable by most colour-blind viewers), cycled.

>>> group_colour(0), group_colour(10)
('#1f77b4', '#1f77b4')
>>> kml_colour("#1f77b4")  # KML writes aabbggrr
'ffb4771f'
"""

from __future__ import annotations

#: matplotlib's ``tab10`` palette, in order.
GROUP_COLOURS = (
    "#1f77b4",
    "#ff7f0e",
    "#2ca02c",
    "#d62728",
    "#9467bd",
    "#8c564b",
    "#e377c2",
    "#7f7f7f",
    "#bcbd22",
    "#17becf",
)


def group_colour(group: int) -> str:
    """``#rrggbb`` of group ``group`` (the palette cycled)."""
    return GROUP_COLOURS[group % len(GROUP_COLOURS)]


def kml_colour(rgb: str, alpha: str = "ff") -> str:
    """A ``#rrggbb`` colour as KML's ``aabbggrr``."""
    r, g, b = rgb[1:3], rgb[3:5], rgb[5:7]
    return f"{alpha}{b}{g}{r}"
