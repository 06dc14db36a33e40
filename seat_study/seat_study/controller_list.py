"""Parse a comma-separated list of controller names given to a study option."""
from __future__ import annotations

from collections.abc import Collection, Sequence

from .errors import StudyError

__all__ = ["parse_controller_list"]


def parse_controller_list(text: str, option: str, allowed: Collection[str],
                          example: Sequence[str], *, unique: bool = False) -> tuple[str, ...]:
    """``"passive,lqr"`` -> ``("passive", "lqr")``.

    Raises
    ------
    StudyError
        One line naming ``option``: an empty list, a name not in ``allowed``, or (with
        ``unique``) a name given twice.
    """
    names = tuple(c.strip() for c in text.split(",") if c.strip())
    if not names:
        raise StudyError(f"{option}: name at least one controller, e.g. "
                             + ",".join(example))
    for c in names:
        if c not in allowed:
            raise StudyError(f"{option}: unknown controller {c!r}; choose from "
                                 f"{', '.join(allowed)}")
    if unique and len(set(names)) != len(names):
        raise StudyError(f"{option}: a controller is named twice in {text!r}")
    return names
