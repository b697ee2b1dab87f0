"""The in-process bus: hands messages between guidance and robots directly.

Each robot has one inbox for its latest ``Reference`` and guidance one for the latest ``StateEstimate`` of
every robot; events are appended to a list. A networked bus (Zenoh) will offer the same three methods and
serialise the same dataclasses.
"""

from __future__ import annotations

from swarmgnc.comms.messages import Event, Reference, StateEstimate


class InProcessBus:
    def __init__(self):
        self._states: dict[str, StateEstimate] = {}
        self._references: dict[str, Reference] = {}
        self.events: list[Event] = []
        self._event_listeners = []

    # robots → guidance
    def publish_state(self, msg: StateEstimate) -> None:
        self._states[msg.robot_id] = msg

    def states(self) -> dict[str, StateEstimate]:
        return self._states

    # guidance → robots
    def publish_reference(self, msg: Reference) -> None:
        self._references[msg.robot_id] = msg

    def reference_for(self, robot_id: str) -> Reference | None:
        return self._references.get(robot_id)

    # anyone → log
    def publish_event(self, event: Event) -> None:
        self.events.append(event)
        for listener in self._event_listeners:
            listener(event)

    def on_event(self, listener) -> None:
        self._event_listeners.append(listener)
