"""Protocol versions: the live wire takes only today's, a recording of the previous version still replays."""

import json
import logging
import shutil
from pathlib import Path

import pytest
from mcap_edit import rewrite

from replay.info import info
from replay.verify import verify
from simhub.errors import ShoalError
from simhub.hub import HubInbox
from simhub.wire.cpg import cpg_parameters
from simhub.wire.keys import Keys
from simhub.wire.messages import PROTOCOL_VERSION, READABLE_VERSIONS, FishAction
from simhub.wire.session import RejectLog

GOLDEN = Path(__file__).parent / "golden"
V1 = GOLDEN / "protocol_v1" / "lockstep_3fish_classical.mcap"
"""A real recording of protocol version 1 (the golden run before version 2), kept as it was recorded."""


class _Sample:
    def __init__(self, key: str, data: bytes) -> None:
        self.key_expr = key
        self.payload = type("P", (), {"to_bytes": lambda _self: data})()


def test_the_previous_version_is_readable_from_recordings_only():
    assert PROTOCOL_VERSION == 2 and READABLE_VERSIONS == (1, 2)


def test_the_hub_counts_a_previous_version_action_as_version_and_keeps_its_state():
    keys = Keys()
    inbox = HubInbox(keys, RejectLog(logging.getLogger("test")))
    inbox.members = inbox.alive = {1}
    inbox.expected_step = 4
    data = {**FishAction(1, 4, 1.0, 7, cpg_parameters(7), "policy").to_dict(), "version": 1}
    inbox.take(_Sample(keys.action(1), json.dumps(data).encode()))
    assert inbox.rejects.counts() == {"version": 1} and not inbox.actions


def test_a_version_1_recording_still_verifies_bit_for_bit(tmp_path):
    path = shutil.copy(V1, tmp_path / V1.name)  # verify stores its verdict beside the file
    assert {json.loads(m)["version"] for m in _payloads(path)} == {1}
    verdict = verify(path)
    assert verdict.ok, verdict.first_divergence
    assert verdict.checked == {"actions": 300, "links": 300, "states": 101, "observations": 300}
    assert info(path, reference=False)["steps"] == 100


def test_a_recording_of_an_unknown_version_is_refused_naming_both(tmp_path):
    future = rewrite(GOLDEN / "lockstep_3fish_classical.mcap", tmp_path / "v3.mcap",
                     lambda name, d: {**d, "version": 3} if name and name.startswith("shoal.") else d)  # fmt: skip
    with pytest.raises(ShoalError, match=r"protocol version \[3\], this shoal reads version\(s\) \[1, 2\]"):
        verify(future)


def _payloads(path: Path) -> list[bytes]:
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        return [m.data for s, _c, m in make_reader(f).iter_messages() if s and s.name == "shoal.SwarmState"]
