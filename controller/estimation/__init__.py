"""Estimation: the board's samples to η, η̇ and their validity.

``estimator`` (the filters' bookkeeping, :class:`StateEstimator`), ``filters`` (numba
kernels), ``health`` (each stream's state and counters), ``board_input`` (board frames,
their clock and the estimator's inputs).
"""

from controller.estimation.estimator import (
    EstimatorOutput,
    NominalModel,
    StateEstimator,
    SurfaceCaptureError,
)
from controller.estimation.health import Counter, Source, SourceStatus

__all__ = [
    "Counter",
    "EstimatorOutput",
    "NominalModel",
    "Source",
    "SourceStatus",
    "StateEstimator",
    "SurfaceCaptureError",
]
