#!/usr/bin/env python3
"""Write the zenoh access control of one archipel run, for the router its clients connect to.

    make-acl.py --run NAME --islands N [--auth usrpwd|mtls] [--observer NAME]...
                [--router NAME]... [--router-config FILE] [-o OUT]

Who is who: the user name (``--auth usrpwd``, zenoh ``transport/auth/usrpwd``) or the
certificate common name (``--auth mtls``) -- the names deploy/tls/make-certs.sh gives:
``coordinator``, ``island-<id>`` for island ids 0..N-1, observers (default ``ctl``) and
routers (default ``router``). Everything not allowed below is denied (default_permission
deny), on every key:

* everyone: receive anything under ``archipel/<run>/`` (egress), subscribe there (also to
  liveliness tokens) and query ``config``;
* ``island-<id>``: publish only ``island/<id>/**`` and ``migrants/<id>/**``, declare only the
  token ``alive/island/<id>``, ask ``coordinator/join``; so it cannot forge another
  island's statistics, fronts, checkpoints or migrants, nor send ``control``;
* ``coordinator``: publish ``control``, ``topology``, ``coordinator/**`` and ``events``,
  serve (and reply on) ``config`` and ``coordinator/**``, declare ``alive/coordinator``;
* observers (``archipel ctl``, ``archipel record``): ask ``coordinator/status`` and
  ``coordinator/command``; they publish nothing;
* routers (a mesh): everything, both ways; each router enforces the rules for its own
  clients. With ``--auth usrpwd`` a router is also known by the common name of the TLS
  certificate it serves, because the router that dials it sees no user name on that link.

Without ``--router-config`` the output is a zenoh config holding only ``access_control``
(add it to a router config by hand); with it, the output is that file with the line
``access_control: { enabled: false },`` replaced by the rules (the routers that
make-certs.sh writes have that line). Island ids are per run, hence a file per run: start
every island with ``archipel island --id <id>`` and its own credentials.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

NAME = re.compile(r"[A-Za-z0-9_.-]{1,64}")  # run names and island ids (docs/protocol.md)
# the line of the make-certs.sh router configs that the rules replace
MARKER = re.compile(r"^([ \t]*)access_control:\s*\{\s*enabled:\s*false\s*\},?[ \t]*$", re.M)
EVERY_MESSAGE = [
    "put",
    "delete",
    "query",
    "reply",
    "declare_subscriber",
    "declare_queryable",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
]


def rule(rid: str, flow: str, messages: list[str], keys: list[str]) -> dict:
    return {
        "id": rid,
        "permission": "allow",
        "flows": [flow] if flow != "both" else ["ingress", "egress"],
        "messages": messages,
        "key_exprs": keys,
    }


def access_control(
    run: str, islands: int, auth: str, observers: list[str], routers: list[str]
) -> dict:
    """The ``access_control`` section (zenoh 1.10 schema) for run ``run``."""
    p = f"archipel/{run}"
    field = {"usrpwd": "usernames", "mtls": "cert_common_names"}[auth]
    rules = [
        rule("receive", "egress", EVERY_MESSAGE, [f"{p}/**"]),
        rule(
            "subscribe",
            "ingress",
            ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"],
            [f"{p}/**"],
        ),
        rule("ask-config", "ingress", ["query"], [f"{p}/config"]),
        rule("ask-join", "ingress", ["query"], [f"{p}/coordinator/join"]),
        rule(
            "ask-status",
            "ingress",
            ["query"],
            [f"{p}/coordinator/status", f"{p}/coordinator/command"],
        ),
        rule(
            "coordinator-publish",
            "ingress",
            ["put"],
            [f"{p}/control", f"{p}/topology", f"{p}/coordinator/**", f"{p}/events"],
        ),
        rule(
            "coordinator-serve",
            "ingress",
            ["declare_queryable", "reply"],
            [f"{p}/config", f"{p}/coordinator/**"],
        ),
        rule("coordinator-alive", "ingress", ["liveliness_token"], [f"{p}/alive/coordinator"]),
        rule("route", "both", EVERY_MESSAGE, ["**"]),
    ]
    subjects = [
        {"id": "coordinator", field: ["coordinator"]},
        {"id": "observers", field: observers},
    ]
    policies = [
        {"id": "coordinator", "subjects": ["coordinator"], "rules": [
            "receive", "subscribe", "ask-config", "coordinator-publish", "coordinator-serve",
            "coordinator-alive"]},
        {"id": "observers", "subjects": ["observers"], "rules": [
            "receive", "subscribe", "ask-config", "ask-status"]},
    ]  # fmt: skip
    for i in range(islands):
        name = f"island-{i}"
        rules.append(rule(f"{name}-publish", "ingress", ["put"], [
            f"{p}/island/{i}/**", f"{p}/migrants/{i}/**"]))  # fmt: skip
        rules.append(rule(f"{name}-alive", "ingress", ["liveliness_token"], [
            f"{p}/alive/island/{i}"]))  # fmt: skip
        subjects.append({"id": name, field: [name]})
        policies.append({"id": name, "subjects": [name], "rules": [
            "receive", "subscribe", "ask-config", "ask-join", f"{name}-publish",
            f"{name}-alive"]})  # fmt: skip
    # A router that dials another sees no user name on that link, only the certificate the
    # other serves (TLS): with usrpwd, routers are also known by their certificate's name.
    subjects.append({"id": "routers", field: routers})
    mesh = ["routers"]
    if auth == "usrpwd":
        subjects.append({"id": "routers-tls", "cert_common_names": routers})
        mesh.append("routers-tls")
    policies.append({"id": "routers", "subjects": mesh, "rules": ["route"]})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--run", required=True, help="the run name (archipel --run NAME)")
    ap.add_argument("--islands", type=int, required=True, help="island ids 0..N-1")
    ap.add_argument("--auth", choices=["usrpwd", "mtls"], default="usrpwd",
                    help="identify clients by user name or by certificate common name")  # fmt: skip
    ap.add_argument("--observer", action="append", default=None, metavar="NAME",
                    help="a client that publishes nothing but may ask for the status and "
                    "send commands: ctl, a recorder (default: ctl)")  # fmt: skip
    ap.add_argument("--router", action="append", default=None, metavar="NAME",
                    help="a router of the mesh, allowed everything (default: router)")  # fmt: skip
    ap.add_argument("--router-config", type=Path, metavar="FILE",
                    help="write this router config with the rules in it")  # fmt: skip
    ap.add_argument("-o", "--output", type=Path, metavar="OUT", help="default: stdout")
    a = ap.parse_args(argv)
    observers, routers = a.observer or ["ctl"], a.router or ["router"]
    for what, value in [("--run", a.run), *(("name", n) for n in observers + routers)]:
        if not NAME.fullmatch(value):
            ap.error(f"{what} {value!r}: use letters, digits, _ . - (at most 64)")
    if not 1 <= a.islands <= 4096:
        ap.error(f"--islands must be in 1..4096, got {a.islands}")
    acl = access_control(a.run, a.islands, a.auth, observers, routers)
    head = f"// access control of archipel run {a.run!r} ({a.islands} islands, {a.auth})"
    if a.router_config is None:
        template, indent = "{\n  access_control: { enabled: false },\n}\n", "  "
    else:
        try:
            template = a.router_config.read_text()
        except OSError as e:
            ap.error(f"--router-config: {e}")
        found = MARKER.findall(template)
        if len(found) != 1:
            ap.error(f"{a.router_config}: no single line 'access_control: {{ enabled: false }},'")
        indent = found[0]
    block = json.dumps(acl, indent=2).replace("\n", "\n" + indent)
    text = MARKER.sub(lambda m: f"{indent}{head}\n{indent}access_control: {block},", template)
    if a.output is None:
        sys.stdout.write(text)
    else:
        a.output.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
