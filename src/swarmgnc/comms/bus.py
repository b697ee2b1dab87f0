"""The in-process bus: hands messages between guidance and robots directly.

Guidance has one inbox for the latest ``StateEstimate`` of every robot and each robot one for its latest
``Reference``; events are appended to a list. A team's messages can also travel as one batch
(``StateEstimates`` / ``References``, arrays over robots): the in-process bus passes the batch object itself,
which is what keeps a thousand-robot tick free of per-robot Python. A networked bus (Zenoh) will offer the
same methods and send the per-robot messages (``batch.split()``).
"""

from __future__ import annotations

from swarmgnc.comms.messages import Event, Reference, References, StateEstimate, StateEstimates


class InProcessBus:
    def __init__(self):
        self._states: dict[str, StateEstimate] = {}
        self._state_batch: StateEstimates | None = None
        self._references: dict[str, Reference] = {}
        self._reference_batch: References | None = None
        self._reference_index: dict[str, int] = {}
        self.events: list[Event] = []
        self._event_listeners = []

    # robots → guidance
    def publish_state(self, msg: StateEstimate) -> None:
        self._states[msg.robot_id] = msg

    def publish_states(self, batch: StateEstimates) -> None:
        self._state_batch = batch
        if self._states:
            for rid in batch.robot_ids:  # a batch supersedes older single messages of its robots
                self._states.pop(rid, None)

    def state_batch(self) -> StateEstimates | None:
        """The latest batch of estimates (None if robots only published single messages)."""
        return self._state_batch

    def states(self) -> dict[str, StateEstimate]:
        """The latest estimate of every robot, whichever way it came."""
        out = dict(self._state_batch.mapping()) if self._state_batch is not None else {}
        out.update(self._states)
        return out

    # guidance → robots
    def publish_reference(self, msg: Reference) -> None:
        self._references[msg.robot_id] = msg

    def publish_references(self, batch: References) -> None:
        if self._reference_batch is None or batch.robot_ids is not self._reference_batch.robot_ids:
            self._reference_index = {rid: i for i, rid in enumerate(batch.robot_ids)}
        self._reference_batch = batch
        if self._references:
            for rid in batch.robot_ids:
                self._references.pop(rid, None)

    def references(self) -> References | None:
        """The latest batch of references (robots of the same process read their rows of it)."""
        return self._reference_batch

    def reference_for(self, robot_id: str) -> Reference | None:
        msg = self._references.get(robot_id)
        if msg is None and robot_id in self._reference_index:
            msg = self._reference_batch.message(self._reference_index[robot_id])
        return msg

    # anyone → log
    def publish_event(self, event: Event) -> None:
        self.events.append(event)
        for listener in self._event_listeners:
            listener(event)

    def on_event(self, listener) -> None:
        self._event_listeners.append(listener)
