"""Errors of the replay analysis (no ROS). A bad bag is a :class:`seat_common.errors.BagError`;
a bad option an :class:`AnalysisError` (a :class:`seat_study.errors.StudyError`, so that the
job backend reports it per run)."""
from __future__ import annotations

from seat_study.errors import StudyError

__all__ = ["AnalysisError"]


class AnalysisError(StudyError):
    """A bad option of the analysis (a grouping key, a time zone)."""
