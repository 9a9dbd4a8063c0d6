"""Experiments: the paper's Monte-Carlo, the paired closed-loop evaluation, random maps, the demo.

The names below are imported on first use (PEP 562): they load Dask.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from geotrack import lazy_exports

if TYPE_CHECKING:
    from geotrack.experiments.evaluation.run import evaluate
    from geotrack.experiments.evaluation.spec import EvaluationSpec, GeneratedWorld
    from geotrack.experiments.montecarlo import RunSpec, run_montecarlo

#: Public name -> module defining it.
_LAZY = {
    "EvaluationSpec": "geotrack.experiments.evaluation.spec",
    "GeneratedWorld": "geotrack.experiments.evaluation.spec",
    "RunSpec": "geotrack.experiments.montecarlo",
    "evaluate": "geotrack.experiments.evaluation.run",
    "run_montecarlo": "geotrack.experiments.montecarlo",
}

__all__ = ["EvaluationSpec", "GeneratedWorld", "RunSpec", "evaluate", "run_montecarlo"]


__getattr__ = lazy_exports(__name__, _LAZY)
