"""Errors of the common layer; each is a ``ValueError`` whose message names the bad input."""
from __future__ import annotations

__all__ = ["BagError"]


class BagError(ValueError):
    """A bag directory or MCAP file is missing, empty, corrupt or lacks a needed topic."""
