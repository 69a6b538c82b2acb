"""The per-fish controller process: its own observations in, its own CPG actions out, a watchdog between.

`FishController` is the controller without the network (observation message in, action
message out), so it can be driven from a recording. `run_agent` puts it on a Zenoh
session: it subscribes only to `fish/{id}/obs`, publishes only `fish/{id}/action`, and holds
the liveliness token `fish/{id}/alive`. Imports numpy and zenoh, never torch.
"""

from __future__ import annotations

import logging
import threading
import time

import numpy as np

from simhub.errors import ShoalError
from simhub.observation import OBS_LAYOUT_VERSION
from simhub.wire.cpg import CPG_OF_ACTION, SAFE_STOP
from simhub.wire.keys import Keys
from simhub.wire.messages import FishAction, FishObservation
from simhub.wire.schema import MessageError
from simhub.wire.session import RejectLog

log = logging.getLogger("shoal.agent")

WATCHDOG_S = 1.0
"""Default time without an observation after which the controller sends the safe stop."""
ID_CHECK_S = 0.3
"""How long the controller asks the network whether its fish id is already taken."""


class FishController:
    """One fish's policy behind the wire contract: checks each observation, answers it with an action."""

    def __init__(self, fish_id: int, policy) -> None:
        if isinstance(fish_id, bool) or int(fish_id) != fish_id or fish_id < 0:
            raise ShoalError(f"fish id must be an integer >= 0, got {fish_id!r}")
        self.fish_id = int(fish_id)
        self.policy = policy
        self._act_one = getattr(policy, "act_one", None)
        """One observation's action from its values (`NumpyPolicy.act_one`), where the policy has it."""
        self.last_step = -1

    def on_observation(self, msg: FishObservation) -> FishAction:
        """The action answering `msg`; MessageError if it is another fish's, stale, or of another layout."""
        if msg.fish != self.fish_id:
            raise MessageError("other-fish", f"observation for fish {msg.fish} reached fish {self.fish_id}")
        if msg.layout != OBS_LAYOUT_VERSION:
            raise MessageError("layout", f"observation layout {msg.layout}, this controller reads {OBS_LAYOUT_VERSION}")
        if msg.step <= self.last_step:
            if msg.step != 0:
                raise MessageError("stale", f"step {msg.step} after step {self.last_step}")
            self.policy.reset()  # step 0 again: a new run started, a stateful policy starts afresh
        self.last_step = msg.step
        if self._act_one is not None:  # a policy file: the values as they came, numpy only in the network
            action = self._act_one(msg.values, self.fish_id)
        else:
            obs = np.asarray(msg.values, dtype=np.float64)[None, :]
            ids = {"fish_ids": [self.fish_id]} if self.policy.takes_fish_ids else {}  # a learned policy's stream
            action = int(self.policy.act(obs, **ids)[0])
        return FishAction(self.fish_id, msg.step, time.time(), action, CPG_OF_ACTION[action], "policy")

    def safe_action(self) -> FishAction:
        """The watchdog's safe stop (CPG amplitude 0), answering the last step seen."""
        return FishAction(self.fish_id, self.last_step, time.time(), SAFE_STOP, CPG_OF_ACTION[SAFE_STOP], "watchdog")


def fish_id_in_use(session, keys: Keys, fish_id: int, timeout_s: float = ID_CHECK_S) -> bool:
    """Whether some live process already holds fish `fish_id`'s liveliness token."""
    replies = session.liveliness().get(keys.alive(fish_id), timeout=timeout_s)
    return any(r.ok is not None for r in replies)


WAKE = b""
"""The watchdog's nudge to its own agent's loop (an observation is never empty)."""
OBS_QUEUE = 64
"""Observations the agent's Zenoh FIFO channel holds; the loop answers only the newest of those waiting."""


class Watchdog:
    """Sends the safe stop when no observation came for `watchdog_s` (a thread of its own, so that the agent's loop
    can block in Zenoh's receive), and nudges that loop awake once `stop` is set."""

    def __init__(self, session, obs_key: str, publisher, controller: FishController, watchdog_s: float, stop, counts):
        self.session, self.obs_key, self.publisher, self.controller = session, obs_key, publisher, controller
        self.watchdog_s, self.stop, self.counts = watchdog_s, stop, counts
        self.last_obs = time.monotonic()
        """When the loop last answered an observation (or the watchdog last sent the safe stop)."""
        self.starving = False
        self.ended = threading.Event()
        """Set by the loop when it ends for its own reasons (max_actions); `stop` may be shared and is not touched."""
        self.thread = threading.Thread(target=self._run, name=f"watchdog-{controller.fish_id}", daemon=True)

    def fed(self) -> None:
        """The loop answered an observation now."""
        self.last_obs = time.monotonic()
        if self.starving:
            log.info("fish %d: observations are back at step %d", self.controller.fish_id, self.controller.last_step)
            self.starving = False

    def _run(self) -> None:
        import zenoh

        fish = self.controller.fish_id
        while not self.stop.wait(max(0.0, min(self.last_obs + self.watchdog_s - time.monotonic(), 0.2))):
            if self.ended.is_set():
                return
            if time.monotonic() - self.last_obs < self.watchdog_s:
                continue
            if not self.starving:
                log.warning("fish %d: no observation for %.2f s; sending the safe stop", fish, self.watchdog_s)
                self.starving = True
            self.publisher.put(self.controller.safe_action().encode())
            self.counts["safe_actions"] += 1
            self.last_obs = time.monotonic()  # the next safe stop one watchdog period later
        # wake the loop from its receive: an empty sample on its own key that never leaves this session
        self.session.put(self.obs_key, WAKE, allowed_destination=zenoh.Locality.SESSION_LOCAL)


def run_agent(
    session,
    fish_id: int,
    policy,
    namespace: str = "shoal",
    watchdog_s: float = WATCHDOG_S,
    stop: threading.Event | None = None,
    max_actions: int | None = None,
) -> dict:
    """Control fish `fish_id` over `session` until `stop` is set; returns counts of what happened.

    The loop blocks in Zenoh's own receive (a FIFO channel, the GIL released): an observation wakes it directly,
    with no Python callback thread to hand it over; the watchdog runs beside it (`Watchdog`)."""
    import zenoh

    if not watchdog_s > 0:
        raise ShoalError(f"watchdog must be > 0 s, got {watchdog_s!r}")
    stop = stop or threading.Event()
    keys = Keys(namespace)
    if hasattr(policy, "share_weights"):
        try:
            policy.share_weights()  # one copy of the weights in the caches for every fish process of this host
        except OSError as exc:
            log.warning("fish %d: acting on its own copy of the weights (could not share them: %s)", fish_id, exc)
    controller = FishController(fish_id, policy)
    rejects = RejectLog(log)
    if fish_id_in_use(session, keys, controller.fish_id):
        raise ShoalError(f"fish id {fish_id} is already in use in namespace {namespace!r}: choose another --id")
    obs_key = keys.obs(fish_id)
    publisher = session.declare_publisher(
        keys.action(fish_id), express=True, congestion_control=zenoh.CongestionControl.BLOCK
    )
    subscriber = session.declare_subscriber(obs_key, zenoh.handlers.FifoChannel(OBS_QUEUE))
    token = session.liveliness().declare_token(keys.alive(fish_id))
    counts = {"actions": 0, "safe_actions": 0}
    watchdog = Watchdog(session, obs_key, publisher, controller, watchdog_s, stop, counts)
    log.info("fish %d ready: %s -> %s, watchdog %.2f s", fish_id, obs_key, keys.action(fish_id), watchdog_s)
    print(f"agent {fish_id} ready", flush=True)
    watchdog.thread.start()
    try:
        while not stop.is_set():
            payload = subscriber.recv().payload.to_bytes()
            while (newer := subscriber.try_recv()) is not None:  # answer only the newest observation waiting
                if payload != WAKE:
                    counts["superseded"] = counts.get("superseded", 0) + 1
                payload = newer.payload.to_bytes()
            if payload == WAKE:
                continue
            try:
                action = controller.on_observation(FishObservation.decode(payload))
            except MessageError as e:
                rejects.reject(obs_key, e.reason, str(e))
                continue
            publisher.put(action.encode())
            counts["actions"] += 1
            watchdog.fed()
            if counts["actions"] == 1:  # start-up ends here: imports, policy, session, waiting for the first step
                counts["cpu_s_startup"] = round(time.process_time(), 4)
                print(f"agent {fish_id} first action: cpu_s {counts['cpu_s_startup']:.4f}\n", end="", flush=True)
            if max_actions is not None and counts["actions"] >= max_actions:
                break
    finally:
        watchdog.ended.set()
        watchdog.thread.join(timeout=1.0)
        token.undeclare()
        subscriber.undeclare()
        publisher.undeclare()
    counts["rejected"] = rejects.counts()
    cpu_s = time.process_time()
    counts["cpu_s"] = round(cpu_s, 3)
    if "cpu_s_startup" in counts:  # the CPU of the steps: from the first action to the stop
        counts["cpu_s_steps"] = round(cpu_s - counts["cpu_s_startup"], 4)
    return counts
