"""What reaches the hub: the fish's actions from a Zenoh FIFO channel its loop drains, membership and formations.

Actions are the hub's hot path (one a fish a step), so no Python callback handles them: the hub's loop blocks in
Zenoh's own receive (the GIL released) or drains the channel at a realtime tick, and decodes and files each action
itself (`HubInbox.take`). Liveliness and formation changes are rare and stay callbacks. A lockstep wait must still
end at its deadline, when a waited-for fish goes, and on stop: `HubWaker`, a thread of its own, then sends the loop
an empty sample on a key of the action channel that never leaves the hub's session.
"""

from __future__ import annotations

import queue
import threading
import time

from simhub.errors import ShoalError
from simhub.formation import Formation
from simhub.wire.cpg import check_action_cpg
from simhub.wire.keys import Keys
from simhub.wire.messages import FishAction, FormationMessage
from simhub.wire.schema import MessageError
from simhub.wire.session import RejectLog

ACTION_QUEUE = 8192
"""Actions the hub's Zenoh FIFO channel holds (many steps of 100 fish); when it is full Zenoh waits, none is lost."""
WAKE = b""
"""The waker's nudge (an action is never empty)."""
WAKE_FISH = "hub-wake"
"""The fish chunk of the waker's key: inside the actions' `fish/*/action`, outside every fish id."""
WAKER_POLL_S = 0.1
"""Longest the waker sleeps between looks at the stop event (so a stop wakes the loop within this)."""


class HubInbox:
    """The actions, membership and formation changes the hub's loop works from.

    `take` runs on the loop's thread; the callbacks (`on_alive`, `on_formation`) decode and file under the lock and
    never call zenoh.
    """

    def __init__(self, keys: Keys, rejects: RejectLog) -> None:
        import zenoh

        self.keys, self.rejects = keys, rejects
        self.wake_key = keys.action(WAKE_FISH)
        self.lock = threading.Lock()
        self.alive: set[int] = set()
        self.members: set[int] = set()
        self.expected_step = -1
        """Lockstep: the step whose actions are being collected (-1 between steps and in realtime)."""
        self.actions: dict[int, int] = {}
        self.latest: dict[int, tuple[int, int]] = {}
        """Realtime: fish -> (step answered, action) of its newest action."""
        self.watchdog_actions = 0
        self.put_kind = zenoh.SampleKind.PUT
        self.formations: queue.SimpleQueue[FormationMessage] = queue.SimpleQueue()
        self.changed = threading.Event()
        """Set by every membership or formation change (the idle loop waits on it)."""
        self.alive_changed = threading.Event()
        """Set by every membership change (the waker waits on it)."""

    def on_alive(self, sample) -> None:
        """A controller's liveliness token appeared or went."""
        fish = self.keys.fish_id(str(sample.key_expr))
        if fish is None:
            self.rejects.reject(str(sample.key_expr), "key", "liveliness token outside fish/{id}/alive")
            return
        with self.lock:
            if sample.kind == self.put_kind:
                self.alive.add(fish)
            else:
                self.alive.discard(fish)
        self.changed.set()
        self.alive_changed.set()

    def take(self, sample) -> bool:
        """File one sample of the action channel for its step (lockstep) or as its fish's newest (realtime), or
        refuse and count it; False if it was the waker's nudge."""
        key = str(sample.key_expr)
        payload = sample.payload.to_bytes()
        if payload == WAKE and key == self.wake_key:
            return False
        try:
            msg = FishAction.decode(payload)
            if self.keys.fish_id(key) != msg.fish:
                raise MessageError("other-fish", f"fish {msg.fish} on another fish's key")
            check_action_cpg(msg)
        except MessageError as e:
            self.rejects.reject(key, e.reason, str(e))
            return True
        with self.lock:
            reason = self._file(msg)
        if reason is not None:
            self.rejects.reject(key, reason, f"action for step {msg.step} from fish {msg.fish}")
        return True

    def drain(self, subscriber) -> None:
        """File every sample waiting in the action channel, without blocking."""
        while (sample := subscriber.try_recv()) is not None:
            self.take(sample)

    def waiting(self) -> set[int]:
        """Lockstep: the live members whose action for this step has not come."""
        with self.lock:
            return self.members & self.alive - self.actions.keys()

    def _file(self, msg: FishAction) -> str | None:
        """File an action (lock held); the reason it is refused, or None."""
        if msg.source == "watchdog":  # the fish saw no observation for a while: it has stopped
            self.watchdog_actions += 1
            previous = self.latest.get(msg.fish)
            if previous is None or msg.step >= previous[0]:
                self.latest[msg.fish] = (msg.step, msg.action)
            return None
        if msg.fish not in self.members:
            return "not-member"
        if self.expected_step >= 0:  # lockstep
            if msg.step != self.expected_step:
                return "stale"
            if msg.fish in self.actions:
                return "duplicate"
            self.actions[msg.fish] = msg.action
            return None
        previous = self.latest.get(msg.fish)  # realtime
        if previous is not None and msg.step < previous[0]:
            return "stale"
        self.latest[msg.fish] = (msg.step, msg.action)
        return None

    def on_formation(self, sample) -> None:
        """A new formation from an operator: queued for the next step boundary, or refused and counted."""
        try:
            msg = FormationMessage.decode(sample.payload.to_bytes())
            Formation(msg.radius_cm, tuple(msg.slots_rad or (0.0, 1.0)), tuple(msg.centre_cm))
        except (MessageError, ShoalError) as e:
            self.rejects.reject(str(sample.key_expr), getattr(e, "reason", "formation"), str(e))
            return
        self.formations.put(msg)
        self.changed.set()


class HubWaker:
    """Wakes the hub's loop from its blocking receive when a lockstep deadline passes, a fish's token changes, or
    `stop` is set: a session-local empty sample on the inbox's wake key (a thread of its own; never in a callback)."""

    def __init__(self, session, inbox: HubInbox, stop: threading.Event) -> None:
        self.session, self.inbox, self.stop = session, inbox, stop
        self.deadline = float("inf")
        """The monotonic time at which the loop's current wait ends (inf: no wait armed)."""
        self.wakes = 0
        self.ended = threading.Event()
        self.thread = threading.Thread(target=self._run, name="hub-waker", daemon=True)

    def arm(self, deadline: float) -> None:
        """The loop waits until `deadline` (time.monotonic) at the latest."""
        self.deadline = deadline

    def disarm(self) -> None:
        """The loop is no longer waiting."""
        self.deadline = float("inf")

    def _run(self) -> None:
        alive_changed, fired = self.inbox.alive_changed, None
        while not self.ended.is_set():
            deadline = self.deadline  # read once: the loop may arm the next step's meanwhile
            wait_s = WAKER_POLL_S if deadline == fired else min(WAKER_POLL_S, max(0.0, deadline - time.monotonic()))
            changed = alive_changed.wait(wait_s)
            alive_changed.clear()
            due = deadline != fired and time.monotonic() >= deadline
            if due:
                fired = deadline  # one nudge a deadline; the waker never writes what the loop writes
            if changed or due or self.stop.is_set():
                self.wake()
                if self.stop.is_set():
                    return

    def wake(self) -> None:
        """Send the loop one nudge."""
        import zenoh

        self.wakes += 1
        self.session.put(self.inbox.wake_key, WAKE, allowed_destination=zenoh.Locality.SESSION_LOCAL)
