"""The key expressions of one swarm under its namespace: who publishes what, where."""

from __future__ import annotations

from dataclasses import dataclass

from simhub.errors import ShoalError

DEFAULT_NAMESPACE = "shoal"


@dataclass(frozen=True)
class Keys:
    """The key expressions of one swarm, under a namespace (default 'shoal')."""

    namespace: str = DEFAULT_NAMESPACE

    def __post_init__(self) -> None:
        ns = self.namespace
        if not ns or any(c in ns for c in "*$?#") or ns.startswith("/") or ns.endswith("/") or "//" in ns:
            raise ShoalError(f"namespace must be a plain key expression like 'shoal' or 'lab/pool1', got {ns!r}")

    def obs(self, fish: int | str) -> str:
        """Hub or tracker to fish: the fish's observation of one step."""
        return f"{self.namespace}/fish/{fish}/obs"

    def action(self, fish: int | str) -> str:
        """Fish to hub: the CPG action answering one observation."""
        return f"{self.namespace}/fish/{fish}/action"

    def telemetry(self, fish: int | str) -> str:
        """Radio bridge to all: fish `fish`'s robot's replies (acknowledged command, battery, joint angles)."""
        return f"{self.namespace}/fish/{fish}/telemetry"

    def alive(self, fish: int | str) -> str:
        """The liveliness token a fish's controller holds while it runs."""
        return f"{self.namespace}/fish/{fish}/alive"

    @property
    def state(self) -> str:
        """Hub to all: every fish's true pose and applied action of one step."""
        return f"{self.namespace}/swarm/state"

    @property
    def formation(self) -> str:
        """The formation in force; publishing one changes it."""
        return f"{self.namespace}/swarm/formation"

    @property
    def hub_status(self) -> str:
        """Hub to all, once a second and on change: mode, seed, members, rejection counts."""
        return f"{self.namespace}/hub/status"

    @property
    def detections(self) -> str:
        """Overhead camera (or its simulation) to tracker: the unlabelled detections of one frame."""
        return f"{self.namespace}/camera/detections"

    @property
    def start_poses(self) -> str:
        """Known poses of fish entering the pool (the tracker's start-up)."""
        return f"{self.namespace}/hub/start"

    @property
    def tracked_poses(self) -> str:
        """Tracker to all: every tracked fish's filtered pose of one frame."""
        return f"{self.namespace}/tracker/poses"

    @property
    def everything(self) -> str:
        """Every key of the swarm."""
        return f"{self.namespace}/**"

    def fish_id(self, key: str) -> int | None:
        """The fish id in a `fish/{id}/...` key of this namespace, or None."""
        prefix = f"{self.namespace}/fish/"
        if not key.startswith(prefix):
            return None
        head = key[len(prefix) :].split("/", 1)[0]
        return int(head) if head.isdigit() else None
