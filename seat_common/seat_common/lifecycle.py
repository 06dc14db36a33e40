"""Managed nodes: the ROS 2 lifecycle (unconfigured, inactive, active) for the plant and the
controller, as ros2_control drives its hardware.

A :class:`ManagedNode` is an ``rclpy.lifecycle.LifecycleNode``, so the standard
``lifecycle_msgs`` services (``<node>/get_state``, ``<node>/change_state``, ...) drive it;
``seatstack lifecycle`` is a client of those. Subclasses implement the transition hooks
``_on_configure``, ``_on_activate``, ``_on_deactivate``, ``_on_cleanup`` and
``_on_shutdown`` (by default: end the process), each returning
None on success or a one-line reason for refusing. Every transition is logged
(``lifecycle: configure: unconfigured -> inactive``). With the parameter ``autostart`` (true
by default) the node configures and activates itself once spinning starts, so a node started
by hand or by the launcher runs as before; with ``autostart:=false`` it waits, unconfigured,
for a client.

What the states mean in this stack (docs/interfaces.md):

* unconfigured: parameters declared and checked; nothing runs;
* inactive: configured (gains designed, link open, the plant stepping) but the actuator path
  is off: the plant applies u = 0 (recorded as ``inactive`` on /seat/applied), the controller
  publishes no command;
* active: the command path is on.
"""
from __future__ import annotations

from typing import Callable

from rclpy.lifecycle import LifecycleNode, State, TransitionCallbackReturn

__all__ = ["ManagedNode"]

_OK = TransitionCallbackReturn.SUCCESS
_FAIL = TransitionCallbackReturn.FAILURE


class ManagedNode(LifecycleNode):
    """A lifecycle node whose transitions call ``_on_<transition>`` hooks and are logged."""

    #: True while in the active state (read by loop threads: a plain attribute)
    active = False

    def _transition(self, name: str, state: State, hook: Callable[[], str | None],
                    to: str) -> TransitionCallbackReturn:
        try:
            refused = hook()
        except Exception as exc:          # a hook that fails refuses the transition
            refused = f"{type(exc).__name__}: {exc}"
        if refused:
            self.get_logger().error(f"lifecycle: {name} refused in state {state.label}: "
                                    f"{refused}")
            return _FAIL
        self.get_logger().info(f"lifecycle: {name}: {state.label} -> {to}")
        return _OK

    def on_configure(self, state: State) -> TransitionCallbackReturn:
        return self._transition("configure", state, self._on_configure, "inactive")

    def on_activate(self, state: State) -> TransitionCallbackReturn:
        r = self._transition("activate", state, self._on_activate, "active")
        if r == _OK:
            self.active = True
        return r

    def on_deactivate(self, state: State) -> TransitionCallbackReturn:
        self.active = False               # at once: the loop applies u = 0 from its next step
        return self._transition("deactivate", state, self._on_deactivate, "inactive")

    def on_cleanup(self, state: State) -> TransitionCallbackReturn:
        return self._transition("cleanup", state, self._on_cleanup, "unconfigured")

    def on_shutdown(self, state: State) -> TransitionCallbackReturn:
        self.active = False
        return self._transition("shutdown", state, self._on_shutdown, "finalized")

    # hooks: None = done, a string = refused, with that reason
    def _on_configure(self) -> str | None:
        return None

    def _on_activate(self) -> str | None:
        return None

    def _on_deactivate(self) -> str | None:
        return None

    def _on_cleanup(self) -> str | None:
        return None

    def _on_shutdown(self) -> str | None:
        """Release everything and end the process (``finished``: run_node stops spinning
        and runs the node's ``on_exit``)."""
        self.finished = True
        return None

    def autostart(self) -> None:
        """Configure and activate now if the ``autostart`` parameter says so (call it once
        spinning starts: the hooks may start threads)."""
        if not self.get_parameter("autostart").value:
            self.get_logger().info("lifecycle: unconfigured; waiting for configure "
                                   f"(seatstack lifecycle {self.get_name()} configure)")
            return
        if self.trigger_configure() == _OK:
            self.trigger_activate()

    def state_label(self) -> str:
        """The current lifecycle state: unconfigured, inactive, active or finalized."""
        return self._state_machine.current_state[1]
