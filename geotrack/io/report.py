"""What a load read, kept, skipped and repaired: :class:`LoadReport`."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field


def _count(counts: Counter, reason: str, n: int) -> None:
    """Add ``n`` to ``counts[reason]``; nothing for 0 (a reason is listed only when it happened)."""
    if n:
        counts[reason] += int(n)


@dataclass
class LoadReport:
    """Counts of what happened while building a World, by reason.

    Attributes
    ----------
    sources : list of str
        Files read, in order.
    read : int
        Features read from the building files (before any filtering).
    kept : int
        Building polygons in the World (after MultiPolygons were split).
    skipped : Counter
        Features dropped, by reason (``"non-polygon geometry (Point)"``, ...).
    repaired : Counter
        Features changed but kept, by reason (``"invalid polygon repaired"``,
        ``"z coordinate dropped"``, ``"multipolygon split"``, ...).
    height_sources : Counter
        Kept buildings by the rule that gave their height
        (``"height"``, ``"levels"``, ``"default"``).
    height_fallbacks : Counter
        Height values that were present but unusable, by reason
        (``"height unparsable"``, ``"height <= 0"``, ``"height > 1000 m"``, ...).
    vegetation : Counter
        Vegetation objects by ``"<source>: <kind>"`` (trees, tree rows, areas).
    vegetation_heights : Counter
        How vegetation heights and crowns were chosen, by rule
        (``"tree height: default"``, ``"tree crown: circumference"``, ...).
    warnings : Counter
        Things that look wrong but were kept, by reason (``"building base and DEM
        disagree by more than 3 m"``, ...): the CLI prints them as warnings.
    notes : list of str
        Free-form facts (``"DEM: 12 nodata cells filled"``, the CRS chosen, ...).
    """

    sources: list[str] = field(default_factory=list)
    read: int = 0
    kept: int = 0
    skipped: Counter = field(default_factory=Counter)
    repaired: Counter = field(default_factory=Counter)
    height_sources: Counter = field(default_factory=Counter)
    height_fallbacks: Counter = field(default_factory=Counter)
    vegetation: Counter = field(default_factory=Counter)
    vegetation_heights: Counter = field(default_factory=Counter)
    warnings: Counter = field(default_factory=Counter)
    notes: list[str] = field(default_factory=list)

    def skip(self, reason: str, n: int = 1) -> None:
        """Count ``n`` features dropped for ``reason``."""
        _count(self.skipped, reason, n)

    def repair(self, reason: str, n: int = 1) -> None:
        """Count ``n`` features repaired for ``reason``."""
        _count(self.repaired, reason, n)

    def fallback(self, reason: str, n: int = 1) -> None:
        """Count ``n`` unusable height values for ``reason``."""
        _count(self.height_fallbacks, reason, n)

    def warn(self, reason: str, n: int = 1) -> None:
        """Count ``n`` features kept despite ``reason``."""
        _count(self.warnings, reason, n)

    def note(self, text: str) -> None:
        """Record a free-form fact."""
        self.notes.append(text)

    def to_dict(self) -> dict:
        """JSON-ready form (plain dicts, sorted by count)."""
        return {
            "sources": list(self.sources),
            "read": self.read,
            "kept": self.kept,
            "skipped": dict(self.skipped.most_common()),
            "repaired": dict(self.repaired.most_common()),
            "height_sources": dict(self.height_sources.most_common()),
            "height_fallbacks": dict(self.height_fallbacks.most_common()),
            "vegetation": dict(self.vegetation.most_common()),
            "vegetation_heights": dict(self.vegetation_heights.most_common()),
            "warnings": dict(self.warnings.most_common()),
            "notes": list(self.notes),
        }

    def __str__(self) -> str:
        lines = [f"read {self.read} features, kept {self.kept} building polygons"]
        for title, counts in (
            ("skipped", self.skipped),
            ("repaired", self.repaired),
            ("height from", self.height_sources),
            ("height fallbacks", self.height_fallbacks),
            ("vegetation", self.vegetation),
            ("vegetation heights", self.vegetation_heights),
            ("warnings", self.warnings),
        ):
            if counts:
                parts = ", ".join(f"{n} {reason}" for reason, n in counts.most_common())
                lines.append(f"{title}: {parts}")
        lines.extend(self.notes)
        return "\n".join(lines)
