"""Errors of the offline study (no ROS). Each is a ``ValueError`` whose message names the bad
input."""
from __future__ import annotations

from road_profile.errors import RoadError
from seat_common.errors import BagError
from seat_control.errors import ComfortInputError, DesignError, EstimatorError
from seat_sim.errors import ParameterError

__all__ = ["StudyError", "USER_ERRORS"]


class StudyError(ValueError):
    """A bad option or input of the offline study, the engine or the job backend."""


#: A job that raises one of these failed on its input (a corrupt bag, a bad parameter): the
#: job backend reports it per item and never retries it.
USER_ERRORS = (StudyError, BagError, RoadError, ParameterError, DesignError, EstimatorError,
               ComfortInputError, FileNotFoundError, IsADirectoryError, NotADirectoryError,
               PermissionError)
