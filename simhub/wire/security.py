"""Per-fish credentials, certificates and the router's access control: only fish i's credential may steer fish i.

`make_keys` writes a folder: `credentials.txt` (the router's user:password dictionary),
`router.json5` (listen endpoint, user-password authentication, access control with default
deny), and one client config per role: `fish-{i}.json5` for each fish, `hub.json5`, and
`operator.json5` (recorder, tracker, `shoal formation`, viewers), and `bridge-{i}.json5` for robot
i's radio bridge. Zenoh enforces it in the router: fish i's credential may publish only
`fish/i/action`, hold only the token `fish/i/alive`, ask only whether that token exists, and
subscribe only to `fish/i/obs`; bridge i's may subscribe only to `fish/i/action` and publish
only `fish/i/telemetry`; a session without a valid credential cannot connect at all.

With `tls=True` the folder also holds a certificate authority (`ca.crt`; its key `ca.key`
stays with whoever made the folder), a certificate for the router (its addresses as subject
alternative names, so a client checks it reaches the router it meant) and one per role
(`ROLE.crt`, `ROLE.key`, the role as common name). The router listens on `tls/...` with mutual
TLS: a client without a certificate of this CA cannot open a link, and the access-control
subjects require the certificate's common name and the credential's user name to be the same
role, so fish i needs both its own certificate and its own password (docs/reliability.md).
"""

from __future__ import annotations

import datetime
import ipaddress
import json
import os
import re
import secrets
from pathlib import Path

from simhub.errors import ShoalError
from simhub.wire.keys import Keys

ALL_MESSAGES = [
    "put", "delete", "declare_subscriber", "query", "declare_queryable", "reply", "liveliness_token",
    "declare_liveliness_subscriber", "liveliness_query",
]  # fmt: skip
"""Every message kind Zenoh's access control filters."""
PRIVILEGED = ("hub", "operator")
CERT_DAYS = 365
"""How long the CA and the certificates of `make_keys(tls=True)` are valid, in days."""
ROUTER_NAMES = ("127.0.0.1", "localhost")
"""Names every router certificate carries besides the listen address, so local clients verify it."""


def _rule(rule_id: str, flows: list[str], messages: list[str], key_exprs: list[str]) -> dict:
    return {"id": rule_id, "permission": "allow", "flows": flows, "messages": messages, "key_exprs": key_exprs}


def _subject(role: str, tls: bool) -> dict:
    # Zenoh ANDs the properties of one subject: with TLS both the user name and the common name must match.
    return {"id": role, "usernames": [role], **({"cert_common_names": [role]} if tls else {})}


def access_control(n_fish: int, namespace: str = "shoal", tls: bool = False) -> dict:
    """The router's access_control block for fish 0..n_fish-1, the hub and operators."""
    keys = Keys(namespace)
    rules = [_rule("privileged", ["ingress", "egress"], ALL_MESSAGES, [keys.everything])]
    subjects = [_subject(role, tls) for role in PRIVILEGED]
    policies = [{"rules": ["privileged"], "subjects": list(PRIVILEGED)}]
    for i in range(n_fish):
        fish_rules = [
            _rule(f"fish-{i}-act", ["ingress"], ["put"], [keys.action(i)]),
            # Subscriber declarations (no data) reach fish i, or its declared publisher, seeing no
            # matching subscriber, would send nothing (measured: every action was lost without this).
            _rule(f"fish-{i}-declarations", ["egress"], ["declare_subscriber"], [keys.everything]),
            _rule(f"fish-{i}-alive", ["ingress"], ["liveliness_token", "liveliness_query"], [keys.alive(i)]),
            _rule(f"fish-{i}-alive-reply", ["egress"], ["reply"], [keys.alive(i)]),
            _rule(f"fish-{i}-obs", ["ingress"], ["declare_subscriber"], [keys.obs(i)]),
            _rule(f"fish-{i}-obs-in", ["egress"], ["put"], [keys.obs(i)]),
        ]
        rules += fish_rules
        subjects.append(_subject(f"fish-{i}", tls))
        policies.append({"rules": [r["id"] for r in fish_rules], "subjects": [f"fish-{i}"]})
        bridge_rules = [  # robot i's radio bridge: hears fish i's actions, speaks only its telemetry
            _rule(f"bridge-{i}-act", ["ingress"], ["declare_subscriber"], [keys.action(i)]),
            _rule(f"bridge-{i}-act-in", ["egress"], ["put"], [keys.action(i)]),
            _rule(f"bridge-{i}-declarations", ["egress"], ["declare_subscriber"], [keys.everything]),
            _rule(f"bridge-{i}-telemetry", ["ingress"], ["put"], [keys.telemetry(i)]),
        ]
        rules += bridge_rules
        subjects.append(_subject(f"bridge-{i}", tls))
        policies.append({"rules": [r["id"] for r in bridge_rules], "subjects": [f"bridge-{i}"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}


def endpoint_host(endpoint: str) -> str:
    """The host of a Zenoh locator `proto/HOST:PORT` (brackets of an IPv6 address removed)."""
    proto, sep, address = endpoint.partition("/")
    host, colon, port = address.split("#", 1)[0].rpartition(":")
    if not sep or not colon or not host or not port.isdigit():
        raise ShoalError(f"endpoint {endpoint!r} is not of the form PROTO/HOST:PORT, e.g. tls/127.0.0.1:7447")
    return host[1:-1] if host.startswith("[") and host.endswith("]") else host


def _name(text: str):
    from cryptography import x509

    try:
        address = ipaddress.ip_address(text)
    except ValueError:
        if not re.fullmatch(r"[A-Za-z0-9]([A-Za-z0-9-]*[A-Za-z0-9])?(\.[A-Za-z0-9]([A-Za-z0-9-]*[A-Za-z0-9])?)*", text):
            raise ShoalError(f"router name {text!r} is neither an IP address nor a DNS name") from None
        return x509.DNSName(text)
    return x509.IPAddress(address)


class CertificateAuthority:
    """A self-signed CA (ECDSA P-256) that signs the router's and every role's certificate."""

    def __init__(self, name: str = "shoal swarm CA", days: int = CERT_DAYS) -> None:
        from cryptography import x509
        from cryptography.hazmat.primitives import hashes
        from cryptography.hazmat.primitives.asymmetric import ec
        from cryptography.x509.oid import NameOID

        self.days = days
        self.key = ec.generate_private_key(ec.SECP256R1())
        subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)])
        self._now = datetime.datetime.now(datetime.UTC)
        self.cert = (
            self._builder(subject, subject, self.key.public_key())
            .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(_key_usage(cert_sign=True), critical=True)
            .add_extension(x509.SubjectKeyIdentifier.from_public_key(self.key.public_key()), critical=False)
            .sign(self.key, hashes.SHA256())
        )

    def _builder(self, subject, issuer, public_key):
        from cryptography import x509

        return (
            x509.CertificateBuilder()
            .subject_name(subject)
            .issuer_name(issuer)
            .public_key(public_key)
            .serial_number(x509.random_serial_number())
            .not_valid_before(self._now - datetime.timedelta(hours=1))  # a clock a little behind still accepts it
            .not_valid_after(self._now + datetime.timedelta(days=self.days))
        )

    def issue(self, common_name: str, server_names: list[str] | None = None):
        """(certificate, private key) for `common_name`; with `server_names` a server's, else a client's."""
        from cryptography import x509
        from cryptography.hazmat.primitives import hashes
        from cryptography.hazmat.primitives.asymmetric import ec
        from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

        key = ec.generate_private_key(ec.SECP256R1())
        subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common_name)])
        usage = ExtendedKeyUsageOID.SERVER_AUTH if server_names else ExtendedKeyUsageOID.CLIENT_AUTH
        names = [_name(n) for n in dict.fromkeys(server_names or [common_name])]
        cert = (
            self._builder(subject, self.cert.subject, key.public_key())
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(_key_usage(cert_sign=False), critical=True)
            .add_extension(x509.ExtendedKeyUsage([usage]), critical=False)
            .add_extension(x509.SubjectAlternativeName(names), critical=False)
            .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(self.key.public_key()), critical=False)
            .sign(self.key, hashes.SHA256())
        )
        return cert, key

    def write(self, folder: Path) -> Path:
        """Write ca.crt and ca.key (0600) into `folder`; returns the certificate's path."""
        return _write_pair(folder, "ca", self.cert, self.key)


def _key_usage(cert_sign: bool):
    from cryptography import x509

    return x509.KeyUsage(
        digital_signature=True, content_commitment=False, key_encipherment=False, data_encipherment=False,
        key_agreement=False, key_cert_sign=cert_sign, crl_sign=cert_sign, encipher_only=False, decipher_only=False,
    )  # fmt: skip


def _write_pair(folder: Path, stem: str, cert, key) -> Path:
    from cryptography.hazmat.primitives import serialization

    key_path = folder / f"{stem}.key"
    key_path.write_bytes(
        key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption())
    )
    os.chmod(key_path, 0o600)
    cert_path = folder / f"{stem}.crt"
    cert_path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    return cert_path


def tls_link(ca: Path, cert: Path, listen: bool) -> dict:
    """Zenoh's transport/link/tls block: the CA, this side's certificate and key, and mutual TLS.

    `enable_mtls` is needed on both sides: a listener asks for the client's certificate only
    with it, and a connecting side sends its certificate only with it (zenoh-link-tls 1.x).
    """
    key = cert.with_suffix(".key")
    side = "listen" if listen else "connect"
    return {
        "root_ca_certificate": str(ca.resolve()),
        f"{side}_private_key": str(key.resolve()),
        f"{side}_certificate": str(cert.resolve()),
        "enable_mtls": True,
    }


def make_keys(
    out: str | Path,
    n_fish: int,
    listen: str,
    namespace: str = "shoal",
    tls: bool = False,
    router_names: list[str] | tuple[str, ...] = (),
) -> dict[str, Path]:
    """Write credentials (and with `tls` certificates) and configs for a secure swarm into `out`; role -> config.

    `router_names` are further addresses or DNS names clients reach the router by (its
    certificate carries them, the listen host and ROUTER_NAMES).
    """
    if isinstance(n_fish, bool) or int(n_fish) != n_fish or n_fish < 1:
        raise ShoalError(f"--fish must be an integer >= 1, got {n_fish!r}")
    if tls != listen.startswith("tls/"):
        need = "a tls/HOST:PORT endpoint with --tls" if tls else "--tls for a tls/ endpoint"
        raise ShoalError(f"--listen {listen!r}: expected {need}")
    if tls:
        host = endpoint_host(listen)
        wildcard = host in ("0.0.0.0", "::")  # not a name a client can verify: router_names must say where
        names = [*([] if wildcard else [host]), *router_names, *ROUTER_NAMES]
        for name in names:  # every name checked before anything is written
            _name(name)
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    roles = [*PRIVILEGED, *(f"fish-{i}" for i in range(n_fish)), *(f"bridge-{i}" for i in range(n_fish))]
    passwords = {role: secrets.token_urlsafe(18) for role in ["router", *roles]}
    dictionary = folder / "credentials.txt"
    dictionary.write_text("".join(f"{role}:{passwords[role]}\n" for role in roles))
    os.chmod(dictionary, 0o600)
    links: dict[str, dict] = {}
    if tls:
        ca = CertificateAuthority()
        ca_path = ca.write(folder)
        router_cert = _write_pair(folder, "router", *ca.issue("router", names))
        links["router"] = tls_link(ca_path, router_cert, listen=True)
        for role in roles:
            links[role] = tls_link(ca_path, _write_pair(folder, role, *ca.issue(role)), listen=False)
    files: dict[str, Path] = {}
    router = {
        "mode": "router",
        "listen": {"endpoints": [listen]},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {
            "auth": {
                "usrpwd": {
                    "user": "router",
                    "password": passwords["router"],
                    "dictionary_file": str(dictionary.resolve()),
                }
            },
            **({"link": {"tls": links["router"]}} if tls else {}),
        },
        "access_control": access_control(n_fish, namespace, tls),
    }
    files["router"] = folder / "router.json5"
    files["router"].write_text(json.dumps(router, indent=2) + "\n")
    for role in roles:
        transport = {"auth": {"usrpwd": {"user": role, "password": passwords[role]}}}
        if tls:
            transport["link"] = {"tls": links[role]}
        files[role] = folder / f"{role}.json5"
        files[role].write_text(json.dumps({"transport": transport}, indent=2) + "\n")
    for path in files.values():
        os.chmod(path, 0o600)
    return files
