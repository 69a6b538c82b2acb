"""Per-fish credentials and the router's access control: only fish i's credential may steer fish i.

`make_keys` writes a folder: `credentials.txt` (the router's user:password dictionary),
`router.json5` (listen endpoint, user-password authentication, access control with default
deny), and one client config per role: `fish-{i}.json5` for each fish, `hub.json5`, and
`operator.json5` (recorder, tracker, `shoal formation`, viewers). Zenoh enforces it in the
router: fish i's credential may publish only `fish/i/action`, hold only the token
`fish/i/alive`, ask only whether that token exists, and subscribe only to `fish/i/obs`; a
session without a valid credential cannot connect at all. TLS can be added to the same files
(docs/reliability.md).
"""

from __future__ import annotations

import json
import os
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


def _rule(rule_id: str, flows: list[str], messages: list[str], key_exprs: list[str]) -> dict:
    return {"id": rule_id, "permission": "allow", "flows": flows, "messages": messages, "key_exprs": key_exprs}


def access_control(n_fish: int, namespace: str = "shoal") -> dict:
    """The router's access_control block for fish 0..n_fish-1, the hub and operators."""
    keys = Keys(namespace)
    rules = [_rule("privileged", ["ingress", "egress"], ALL_MESSAGES, [keys.everything])]
    subjects = [{"id": role, "usernames": [role]} for role in PRIVILEGED]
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
        subjects.append({"id": f"fish-{i}", "usernames": [f"fish-{i}"]})
        policies.append({"rules": [r["id"] for r in fish_rules], "subjects": [f"fish-{i}"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}


def make_keys(out: str | Path, n_fish: int, listen: str, namespace: str = "shoal") -> dict[str, Path]:
    """Write credentials and configs for a secure swarm into `out`; returns role -> config file."""
    if isinstance(n_fish, bool) or int(n_fish) != n_fish or n_fish < 1:
        raise ShoalError(f"--fish must be an integer >= 1, got {n_fish!r}")
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    roles = [*PRIVILEGED, *(f"fish-{i}" for i in range(n_fish))]
    passwords = {role: secrets.token_urlsafe(18) for role in ["router", *roles]}
    dictionary = folder / "credentials.txt"
    dictionary.write_text("".join(f"{role}:{passwords[role]}\n" for role in roles))
    os.chmod(dictionary, 0o600)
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
            }
        },
        "access_control": access_control(n_fish, namespace),
    }
    files["router"] = folder / "router.json5"
    files["router"].write_text(json.dumps(router, indent=2) + "\n")
    for role in roles:
        client = {"transport": {"auth": {"usrpwd": {"user": role, "password": passwords[role]}}}}
        files[role] = folder / f"{role}.json5"
        files[role].write_text(json.dumps(client, indent=2) + "\n")
    for path in files.values():
        os.chmod(path, 0o600)
    return files
