"""Managed (lifecycle) nodes: the plant and the controller move only once they are told to.

:class:`ManagedNode` is an ``rclpy.lifecycle.LifecycleNode`` with the standard services
(``get_state``, ``change_state``, ...), so ``seatstack lifecycle`` and any ROS 2 lifecycle
client drive it. The node keeps its publishers and subscriptions for its whole life (they are
created at construction, as the parameters are declared); the transitions gate what it does:

- ``configure`` (unconfigured -> inactive): :meth:`ManagedNode.configure_node` checks the
  parameters, designs the gains, opens the link. A :class:`ValueError` (or
  :class:`~seat_common.node.StartupError`) refuses the transition with its message logged;
  the node stays unconfigured, so ``activate`` is refused too.
- ``activate`` (inactive -> active): :meth:`activate_node` enables the command path and the
  actuator.
- ``deactivate`` (active -> inactive): :meth:`deactivate_node` returns to passive (u = 0).
- ``cleanup`` and ``shutdown``: :meth:`cleanup_node` releases what configure took.

With the parameter ``autostart`` (true by default: a node started by hand runs as it did
before it was managed) the node configures and activates itself when it starts spinning.
``seatstack run`` and the launch file start it with ``autostart: false`` and drive the
transitions themselves, logging each one.

Each transition is logged (INFO, or ERROR with the reason when it is refused). A request for
a transition that does not exist from the current state (``activate`` while unconfigured) is
answered ``success = false``; rclpy itself would raise from its service callback and end the
node's executor.
"""
from __future__ import annotations

from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn

from .paramspec import LIFECYCLE_PARAMS

__all__ = ["ManagedNode", "LIFECYCLE_PARAMS", "PRIMARY_STATES"]

#: lifecycle_msgs/msg/State primary state id -> label
PRIMARY_STATES = {1: "unconfigured", 2: "inactive", 3: "active", 4: "finalized"}

SUCCESS = TransitionCallbackReturn.SUCCESS
FAILURE = TransitionCallbackReturn.FAILURE


class ManagedNode(LifecycleNode):
    """Base of the managed nodes. Subclasses override the ``*_node`` hooks (no argument,
    return nothing, raise ``ValueError`` to refuse) and call :meth:`autostart` from
    ``on_spin_start``."""

    def __init__(self, node_name: str, **kwargs) -> None:
        super().__init__(node_name, **kwargs)
        srv = self._service_change_state
        unsafe = srv.callback

        def change_state(request, response):
            try:
                return unsafe(request, response)
            except Exception as exc:  # noqa: BLE001  (rclpy's RCLError: no such transition)
                self.get_logger().error(
                    f"lifecycle: transition {request.transition.id} "
                    f"{request.transition.label!r} refused in state {self.lifecycle_state}: "
                    f"{str(exc).split(',')[0]}")
                response.success = False
                return response
        srv.callback = change_state

    # -- state --------------------------------------------------------------------------
    @property
    def lifecycle_state(self) -> str:
        """The current primary (or transition) state's label, e.g. ``"active"``."""
        return self._state_machine.current_state[1]

    @property
    def is_active(self) -> bool:
        return self._state_machine.current_state[0] == 3

    # -- hooks for subclasses -----------------------------------------------------------
    def configure_node(self) -> None:
        """Check the configuration, design, open the link (raise ValueError to refuse)."""

    def activate_node(self) -> None:
        """Enable the command path and the actuator."""

    def deactivate_node(self) -> None:
        """Return to passive (u = 0)."""

    def cleanup_node(self) -> None:
        """Release what :meth:`configure_node` took."""

    # -- start-up -----------------------------------------------------------------------
    def autostart(self) -> bool:
        """Configure and activate if the ``autostart`` parameter says so; True if active."""
        if not self.get_parameter("autostart").value:
            self.get_logger().info("lifecycle: unconfigured; waiting for configure")
            return False
        if self.trigger_configure() != SUCCESS:
            return False
        return self.trigger_activate() == SUCCESS

    # -- rclpy's transition callbacks ---------------------------------------------------
    def _transition(self, name: str, hook, state: LifecycleState, to: str):
        try:
            hook()
        except ValueError as exc:   # StartupError is one
            self.get_logger().error(f"lifecycle: {name} refused in state {state.label}: {exc}")
            return FAILURE
        except Exception as exc:  # noqa: BLE001  (rclpy would swallow it without a word)
            import traceback
            where = traceback.extract_tb(exc.__traceback__)[-1]
            self.get_logger().error(
                f"lifecycle: {name} failed in state {state.label}: {type(exc).__name__}: "
                f"{exc} ({where.filename}:{where.lineno})")
            return FAILURE
        self.get_logger().info(f"lifecycle: {name}: {state.label} -> {to}")
        return SUCCESS

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._transition("configure", self.configure_node, state, "inactive")

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._transition("activate", self.activate_node, state, "active")

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._transition("deactivate", self.deactivate_node, state, "inactive")

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._transition("cleanup", self.cleanup_node, state, "unconfigured")

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        def release():
            if state.label == "active":
                self.deactivate_node()
            if state.label in ("active", "inactive"):
                self.cleanup_node()
        return self._transition("shutdown", release, state, "finalized")
