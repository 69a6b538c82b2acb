"""TLS: a real router on tls/ with mutual TLS; only a certificate of the swarm's CA plus its own credential gets in."""

import json
import os
import subprocess
import threading
import time

import pytest
from cryptography import x509
from cryptography.x509.oid import NameOID
from procs import SHOAL, ShoalProc

from shoal.launch import free_endpoint
from simhub.errors import ShoalError
from simhub.observation import OBS_LAYOUT_VERSION, OBS_SIZE
from simhub.wire.cpg import cpg_parameters
from simhub.wire.messages import FishAction, FishObservation, FishTelemetry
from simhub.wire.security import make_keys
from simhub.wire.session import open_session, zenoh_config

REFUSED_S = 1.0
"""How long a client that should be refused retries its handshake (the session config's connect timeout)."""


def _open(endpoint: str, config, what: str, timeout_s: float = 5.0):
    return open_session(
        zenoh_config("client", connect=[endpoint], config_file=config, connect_timeout_s=timeout_s), what
    )


def _variant(files: dict, role: str, path, **tls) -> str:
    """ROLE's config with its transport/link/tls block changed (a key set to None is removed)."""
    conf = json.loads(files[role].read_text())
    block = conf["transport"]["link"]["tls"]
    block.update(tls)
    conf["transport"]["link"]["tls"] = {k: v for k, v in block.items() if v is not None}
    path.write_text(json.dumps(conf))
    return str(path)


class Inbox:
    """Decoded samples of one key, and a condition to wait on them."""

    def __init__(self, session, key: str, cls) -> None:
        self.items: list = []
        self.cond = threading.Condition()
        self._cls = cls
        self.subscriber = session.declare_subscriber(key, self._on_sample)

    def _on_sample(self, sample) -> None:
        with self.cond:
            self.items.append(self._cls.decode(sample.payload.to_bytes()))
            self.cond.notify_all()

    def wait(self, predicate, timeout: float = 10.0) -> bool:
        with self.cond:
            return self.cond.wait_for(lambda: predicate(self.items), timeout=timeout)


@pytest.fixture
def tls_router(tmp_path):
    """(endpoint, files, other_files): a router process on tls/ with mutual TLS, and a second swarm's keys."""
    endpoint = free_endpoint("tls")
    files = make_keys(tmp_path / "keys", 2, endpoint, tls=True)
    other = make_keys(tmp_path / "other", 2, endpoint, tls=True)  # another CA, other passwords
    router = ShoalProc("router", "--config", str(files["router"]))
    try:
        assert router.ready.wait(15), router.lines
        yield endpoint, files, other
    finally:
        router.stop()


def _until_delivered(publish, inbox: Inbox, predicate, what: str) -> None:
    """Publish until the inbox holds it (a subscriber's declaration takes a moment to reach the router)."""
    for _ in range(50):
        publish()
        if inbox.wait(predicate, timeout=0.2):
            return
    raise AssertionError(f"{what} never arrived")


def test_a_fish_with_its_certificate_and_credential_exchanges_messages_with_the_hub(tls_router):
    endpoint, files, _ = tls_router
    with _open(endpoint, files["hub"], "hub") as hub, _open(endpoint, files["fish-0"], "fish 0") as fish:
        actions = Inbox(hub, "shoal/fish/0/action", FishAction)
        observations = Inbox(fish, "shoal/fish/0/obs", FishObservation)
        action = FishAction(fish=0, step=7, stamp=time.time(), action=14, cpg=cpg_parameters(14), source="policy")
        obs = FishObservation(fish=0, step=8, stamp=time.time(), layout=OBS_LAYOUT_VERSION, values=[0.0] * OBS_SIZE,
                             neighbours=[1, 2])  # fmt: skip
        _until_delivered(lambda: fish.put("shoal/fish/0/action", action.encode()), actions,
                         lambda got: any(a.step == 7 for a in got), "fish 0's action at the hub")  # fmt: skip
        _until_delivered(lambda: hub.put("shoal/fish/0/obs", obs.encode()), observations,
                         lambda got: any(o.step == 8 for o in got), "the hub's observation at fish 0")  # fmt: skip
        assert actions.items[0].cpg == action.cpg and observations.items[0].neighbours == [1, 2]


@pytest.mark.parametrize(
    "case",
    ["no certificate", "a certificate of another CA", "trusts another CA", "no TLS settings", "wrong password"],
)
def test_a_client_without_a_valid_certificate_cannot_connect(tls_router, tmp_path, case):
    endpoint, files, other = tls_router
    own, foreign = json.loads(files["fish-1"].read_text()), json.loads(other["fish-1"].read_text())
    path = tmp_path / "client.json5"
    if case == "no certificate":  # trusts the router, shows nothing
        config = _variant(files, "fish-1", path, connect_certificate=None, connect_private_key=None)
    elif case == "a certificate of another CA":  # trusts the router, shows a certificate it cannot chain
        tls = foreign["transport"]["link"]["tls"]
        config = _variant(files, "fish-1", path, connect_certificate=tls["connect_certificate"],
                          connect_private_key=tls["connect_private_key"])  # fmt: skip
    elif case == "trusts another CA":  # its own certificate, but the router's is not one it accepts
        config = _variant(
            files, "fish-1", path, root_ca_certificate=foreign["transport"]["link"]["tls"]["root_ca_certificate"]
        )
    elif case == "no TLS settings":  # the credential alone
        path.write_text(json.dumps({"transport": {"auth": own["transport"]["auth"]}}))
        config = str(path)
    else:  # a valid certificate does not replace the credential
        config = _variant(files, "fish-1", path)
        conf = json.loads(path.read_text())
        conf["transport"]["auth"]["usrpwd"]["password"] = "not-" + conf["transport"]["auth"]["usrpwd"]["password"]
        path.write_text(json.dumps(conf))
    with pytest.raises(ShoalError, match=r"cannot open a Zenoh session on tls/.*shoal keys --tls"):
        _open(endpoint, config, "stranger", REFUSED_S)
    with _open(endpoint, files["fish-1"], "fish 1") as session:  # the router is there for the right client
        assert str(session.zid())


def test_one_fishs_certificate_with_another_fishs_password_steers_no_fish(tls_router, tmp_path):
    endpoint, files, _ = tls_router
    conf = json.loads(files["fish-1"].read_text())
    conf["transport"]["auth"] = json.loads(files["fish-0"].read_text())["transport"]["auth"]
    mixed = tmp_path / "mixed.json5"
    mixed.write_text(json.dumps(conf))
    with _open(endpoint, files["hub"], "hub") as hub, _open(endpoint, files["fish-0"], "fish 0") as fish0:
        actions = Inbox(hub, "shoal/fish/*/action", FishAction)
        with _open(endpoint, mixed, "fish 1's certificate, fish 0's password") as mixed_session:
            for i in (0, 1):
                forged = FishAction(
                    fish=i, step=999, stamp=time.time(), action=0, cpg=cpg_parameters(0), source="policy"
                )
                for _ in range(20):
                    mixed_session.put(f"shoal/fish/{i}/action", forged.encode())
            genuine = FishAction(fish=0, step=5, stamp=time.time(), action=14, cpg=cpg_parameters(14), source="policy")
            # fish 0's own session is heard after the forgeries were sent: anything forged would be there by then
            _until_delivered(lambda: fish0.put("shoal/fish/0/action", genuine.encode()), actions,
                             lambda got: any(a.step == 5 for a in got), "fish 0's genuine action")  # fmt: skip
        assert all(a.step != 999 for a in actions.items)


def test_a_bridge_certificate_hears_its_fish_and_speaks_only_its_telemetry(tls_router):
    endpoint, files, _ = tls_router
    with (
        _open(endpoint, files["operator"], "operator") as operator,
        _open(endpoint, files["fish-1"], "fish 1") as fish,
        _open(endpoint, files["bridge-1"], "bridge 1") as bridge,
    ):
        telemetry = Inbox(operator, "shoal/fish/*/telemetry", FishTelemetry)
        actions_at_operator = Inbox(operator, "shoal/fish/*/action", FishAction)
        heard = Inbox(bridge, "shoal/fish/1/action", FishAction)
        overheard = Inbox(bridge, "shoal/fish/0/action", FishAction)
        action = FishAction(fish=1, step=3, stamp=time.time(), action=12, cpg=cpg_parameters(12), source="policy")
        _until_delivered(lambda: fish.put("shoal/fish/1/action", action.encode()), heard,
                         lambda got: any(a.step == 3 for a in got), "fish 1's action at its bridge")  # fmt: skip
        # the operator's subscriptions (telemetry declared first) are in place too: a forgery would reach them
        _until_delivered(lambda: fish.put("shoal/fish/1/action", action.encode()), actions_at_operator,
                         lambda got: any(a.step == 3 for a in got), "fish 1's action at the operator")  # fmt: skip
        forged = FishAction(fish=1, step=999, stamp=time.time(), action=0, cpg=cpg_parameters(0), source="policy")
        for _ in range(20):
            bridge.put("shoal/fish/1/action", forged.encode())  # a bridge may not steer its fish
            bridge.put("shoal/fish/0/telemetry", _telemetry(0).encode())  # nor speak for another robot
            fish.put("shoal/fish/1/telemetry", _telemetry(1, battery_v=1.0).encode())  # nor may the agent
        _until_delivered(lambda: bridge.put("shoal/fish/1/telemetry", _telemetry(1).encode()), telemetry,
                         lambda got: any(t.fish == 1 for t in got), "bridge 1's telemetry")  # fmt: skip
        assert all(t.fish == 1 and t.battery_v == 8.4 for t in telemetry.items)
        assert all(a.step != 999 for a in actions_at_operator.items) and overheard.items == []


def _telemetry(fish: int, battery_v: float = 8.4) -> FishTelemetry:
    counts = {"corrupt": 0, "invalid": 0, "stale": 0}
    return FishTelemetry(
        fish=fish, stamp=time.time(), robot_time_s=1.0, acked_seq=1, acked_step=3, commanded_by="agent", action=12,
        joint_rad=[0.0, 0.0, 0.0], battery_v=battery_v, robot_watchdog=False, round_trip_s=None,
        robot_rejected=counts, bridge_rejected=counts,
    )  # fmt: skip


def test_shoal_keys_tls_writes_a_ca_whose_certificates_name_each_role_and_the_router(tmp_path):
    out = tmp_path / "keys"
    args = [
        "keys",
        "--fish",
        "2",
        "-o",
        str(out),
        "--tls",
        "--listen",
        "tls/198.18.0.1:7447",
        "--router-name",
        "pool.lab",
    ]
    run = subprocess.run([*SHOAL, *args], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    assert "--connect tls/198.18.0.1:7447" in run.stdout
    ca = x509.load_pem_x509_certificate((out / "ca.crt").read_bytes())
    for role in ("router", "hub", "operator", "fish-0", "fish-1"):
        cert = x509.load_pem_x509_certificate((out / f"{role}.crt").read_bytes())
        cert.verify_directly_issued_by(ca)
        assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == role
        assert os.stat(out / f"{role}.key").st_mode & 0o077 == 0
    router = x509.load_pem_x509_certificate((out / "router.crt").read_bytes())
    sans = router.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert {str(a) for a in sans.get_values_for_type(x509.IPAddress)} == {"198.18.0.1", "127.0.0.1"}
    assert set(sans.get_values_for_type(x509.DNSName)) == {"pool.lab", "localhost"}
    conf = json.loads((out / "fish-1.json5").read_text())
    assert conf["transport"]["link"]["tls"]["connect_certificate"] == str((out / "fish-1.crt").resolve())
    assert conf["transport"]["auth"]["usrpwd"]["user"] == "fish-1"


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--tls", "--listen", "tcp/127.0.0.1:7447"], "expected a tls/HOST:PORT endpoint with --tls"),
        (["--listen", "tls/127.0.0.1:7447"], "expected --tls for a tls/ endpoint"),
        (["--tls", "--listen", "tls/127.0.0.1"], "is not of the form PROTO/HOST:PORT"),
        (["--tls", "--router-name", "pool lab"], "'pool lab' is neither an IP address nor a DNS name"),
        (["--router-name", "pool.lab"], "needs --tls"),
    ],
)
def test_shoal_keys_refuses_a_tls_setting_that_cannot_work_and_writes_nothing(tmp_path, args, message):
    out = tmp_path / "keys"
    run = subprocess.run(
        [*SHOAL, "keys", "--fish", "2", "-o", str(out), *args], capture_output=True, text=True, timeout=60
    )
    assert run.returncode == 2 and message in run.stderr and len(run.stderr.strip().splitlines()) == 1, run.stderr
    assert not out.exists()


def test_launch_secure_runs_every_process_over_tls():
    args = ["launch", "--fish", "2", "--policy", "classical", "--steps", "20", "--secure", "--json"]
    out = subprocess.run([*SHOAL, *args], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    summary = json.loads(out.stdout)
    assert summary["endpoint"].startswith("tls/127.0.0.1:") and summary["missing_actions"] == 0
    assert summary["steps"] == 20
