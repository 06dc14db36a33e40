"""The commands' controller options, listed from the one table of the controllers,
:data:`seat_control.controllers.CONTROLLER_INFO` (name -> one-line description).

The table's module imports the compiled control kernels (numba, about 0.5 s), which a
command that does not drive anything must not pay: :class:`ControllerOption` builds its help
text from the table only when the help is shown.
"""
from __future__ import annotations

import argparse
from collections.abc import Sequence

__all__ = ["ControllerOption", "controller_names", "controller_help"]


def controller_names(exclude: Sequence[str] = ()) -> tuple[str, ...]:
    """The table's names in its order, without ``exclude``."""
    from seat_control.controllers import CONTROLLER_INFO
    return tuple(n for n in CONTROLLER_INFO if n not in exclude)


def controller_help(text: str, exclude: Sequence[str] = (), describe: bool = False) -> str:
    """``text`` with ``{names}`` replaced by "one of a, b, c" (the table's names without
    ``exclude``); with ``describe``, each name's description appended ("a: ...; b: ...")."""
    from seat_control.controllers import CONTROLLER_INFO
    names = controller_names(exclude)
    out = text.replace("{names}", "one of " + ", ".join(names))
    if describe:
        out += ". " + "; ".join(f"{n}: {CONTROLLER_INFO[n]}" for n in names)
    return out.replace("%", "%%")     # argparse expands %(default)s and the like


class ControllerOption(argparse.Action):
    """A store option (one string value) whose help, ``help_text`` through
    :func:`controller_help` (``exclude``, ``describe``), is built when it is shown.

    Use ``p.add_argument("--controller", action=ControllerOption, help_text="the law, {names}
    [lqr]", default="lqr")``. Validation stays with the command (one ``ERROR:`` line).
    """

    def __init__(self, option_strings, dest, help_text: str = "{names}",
                 exclude: Sequence[str] = (), describe: bool = False, **kwargs) -> None:
        self._help_text, self._exclude, self._describe = help_text, tuple(exclude), describe
        kwargs.pop("help", None)
        super().__init__(option_strings, dest, **kwargs)

    @property
    def help(self) -> str:
        return controller_help(self._help_text, self._exclude, self._describe)

    @help.setter
    def help(self, _value) -> None:   # argparse.Action.__init__ sets it; the table decides
        pass

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        setattr(namespace, self.dest, values)
