"""Errors of the bringup layer, and the tuple of every user-input error the CLI reports.

Every class is a ``ValueError`` subclass whose message names the bad input.
"""
from __future__ import annotations

from road_profile.errors import RoadError
from seat_common.errors import BagError
from seat_control.errors import ComfortInputError, DesignError
from seat_sim.errors import ParameterError
from seat_study.errors import StudyError
from seat_telemetry.errors import TelemetryError

__all__ = ["SeatstackError", "BagError", "LaunchError", "USER_ERRORS"]


class SeatstackError(ValueError):
    """Base of the bringup layer's user-facing errors."""


class LaunchError(SeatstackError):
    """The node graph cannot be started as asked (bad option, params file, bag dir)."""


#: Errors caught by the CLI and printed as one ``ERROR:`` line (exit 2).
USER_ERRORS = (SeatstackError, StudyError, TelemetryError, BagError, RoadError, ParameterError,
               DesignError, ComfortInputError, FileNotFoundError, IsADirectoryError,
               NotADirectoryError, PermissionError)
