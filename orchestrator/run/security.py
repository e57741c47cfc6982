"""Who may join a trial's router and what each may publish (docs/security.md).

Every router requires Zenoh's user/password authentication. The secrets are made per run (the
local cluster) or per deployment (`gazelab router --secrets DIR`) into a folder only its owner
may enter (0700): `users.txt`, the router's dictionary (one `user:password` per line), and one
`<user>.cred` per user (the same line), each 0600. A worker reads only its own login's file. In a
container the files are mounted one by one into /run/secrets, a folder root owns and only root
may change: that folder is accepted too, and the files must still be this user's, 0600 or 0400.

The router's access control denies by default and allows each user exactly the keys of
PROTOCOL.md it publishes or reads. Each worker instance has a login of its own, the role it
serves (sim, perception, memory, arm-left, arm-right, gaze): it publishes only its own keys,
its readiness and errors under its own name (@ready/<login>, @errors/<login>), and is found and
assigned under it (@workers/<login>/<id>), so no login can speak for another. Only the
orchestrator publishes @control and assignments, holds a trial's orchestrator token and reads
logs, summaries and errors. Authenticated processes are clients of the router (they never link
to each other directly), so every message passes the router's checks.
"""
from __future__ import annotations

import os
import secrets
import stat
from pathlib import Path

from protocol import graph, keys
from protocol.errors import GazelabError

SERVICES = graph.LOGINS         # orchestrator, sim, perception, memory, arm-left, arm-right, gaze, bridge
PARTIES = SERVICES + tuple(graph.OBSERVERS)    # and the tap, who reads everything and publishes nothing
# a router's login to the router it links to (`gazelab router --connect`). The login alone allows
# nothing: a router link is let through only with a certificate of the deployment's authority
# (ROUTER_CN, over TLS: `acl(router_links=True)`, docs/security.md, 'Routers linked to each other')
ROUTER = "router"
USERS = PARTIES + (ROUTER,)
DICTIONARY = "users.txt"
T = "gazelab/*"                    # any trial
ASSIGN = "gazelab/@workers/{login}/*/assign"      # a worker is found, and assigned, under its login
TOKEN = "gazelab/@workers/{login}/*"
RESULTS = keys.results_all()


class SecurityError(GazelabError, RuntimeError):
    """Secrets that cannot be made or trusted; the message says which file and why."""
    exit_code = 2


def _private(path: Path, mode: int):
    st = path.stat()
    if mode == 0o700 and st.st_uid == 0 and not stat.S_IMODE(st.st_mode) & 0o022:
        # a folder only root may change, such as the /run/secrets a container engine makes for
        # the secrets it mounts (deploy/compose.yaml): others may list the names in it, never
        # replace a file; each file is still checked to be this user's own, 0600 or stricter
        return
    if st.st_uid != os.getuid():
        raise SecurityError(f"{path} belongs to another user; the secrets must be this user's own")
    if stat.S_IMODE(st.st_mode) & 0o077:
        raise SecurityError(f"{path} may be read by other users (mode {stat.S_IMODE(st.st_mode):o}); "
                            f"chmod {mode:o} {path}, or make new secrets")


def make_secrets(folder: str | Path) -> Path:
    """Make a folder of fresh secrets (one password per user), or check the one that is there."""
    folder = Path(folder)
    if (folder / DICTIONARY).exists():
        check_secrets(folder)
        return folder
    try:
        folder.mkdir(mode=0o700, parents=True, exist_ok=True)
        os.chmod(folder, 0o700)
        _private(folder, 0o700)
        lines = {u: f"{u}:{secrets.token_urlsafe(24)}\n" for u in USERS}
        for name, text in [(DICTIONARY, "".join(lines.values()))] + [(f"{u}.cred", ln) for u, ln in lines.items()]:
            fd = os.open(folder / name, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
            with os.fdopen(fd, "w") as f:
                f.write(text)
    except OSError as e:
        raise SecurityError(f"cannot make secrets in {folder}: {e.strerror or e}") from None
    return folder


def check_secrets(folder: str | Path):
    folder = Path(folder)
    if not (folder / DICTIONARY).is_file():
        raise SecurityError(f"no secrets in {folder}: `gazelab router --secrets {folder}` makes them")
    _private(folder, 0o700)
    _private(folder / DICTIONARY, 0o600)


def client_auth(folder: str | Path, user: str) -> dict:
    """Zenoh config entries that log in as `user` with its secret from `folder`."""
    folder = Path(folder)
    path = folder / f"{user}.cred"
    if not path.is_file():
        raise SecurityError(f"no credentials for {user!r} in {folder} (expected {path})")
    _private(folder, 0o700)
    _private(path, 0o600)
    name, _, password = path.read_text().strip().partition(":")
    if name != user or not password:
        raise SecurityError(f"{path} must hold one line {user}:<password>")
    return {"transport/auth/usrpwd/user": user, "transport/auth/usrpwd/password": password}


def router_auth(folder: str | Path, router_links: bool = False, connect: bool = False) -> dict:
    """Zenoh config entries for a router: the users' dictionary and the access-control rules.
    `router_links`: the rules also let through links to other routers that show a certificate of
    the deployment's authority (certs.ROUTER_CN over TLS); `connect`: this router logs in to the
    routers it links to with the `router` login."""
    folder = Path(folder)
    check_secrets(folder)
    conf = {"transport/auth/usrpwd/dictionary_file": str(folder / DICTIONARY),
            "access_control": acl(router_links=router_links)}
    if connect:
        try:
            mine = client_auth(folder, ROUTER)
        except SecurityError as e:
            raise SecurityError(f"{e}; secrets made before routers could link have no router login: "
                                f"make them again (a new folder), or add a router:<password> line to "
                                f"{folder / DICTIONARY} and {folder / (ROUTER + '.cred')}") from None
        conf.update(mine)
    return conf


# -- the rules -------------------------------------------------------------------------------
# per user: what it publishes (put, ingress), what it reads (declares subscribers, gets the puts),
# from the service graph declared once in protocol/graph.py
PUBLISHES = {u: graph.publishes(u) for u in SERVICES}
READS = {u: graph.reads(u) for u in PARTIES}
WORKERS = graph.WORKERS
# every key of the protocol; `**` matches no chunk that starts with '@', so those keys are named
ALL_KEYS = ["gazelab/**", f"{T}/@control", f"{T}/@errors/*", f"{T}/@ready/*", f"{T}/@orchestrator",
            "gazelab/@workers/**", RESULTS]
MESSAGES = ["put", "declare_subscriber", "declare_queryable", "query", "reply", "liveliness_token",
            "declare_liveliness_subscriber", "liveliness_query"]


def acl(router_links: bool = False) -> dict:
    """The router's access rules (docs/security.md, 'Who may publish and read what'). With
    `router_links`, a link to another router of the deployment (a TLS link whose certificate, of
    the deployment's authority, names certs.ROUTER_CN) carries every key of the protocol both ways:
    each router checks its own clients, the routers trust each other's checks."""
    rules, policies = [], []

    def rule(rid, messages, flows, key_exprs):
        rules.append({"id": rid, "messages": messages, "flows": flows, "permission": "allow", "key_exprs": key_exprs})
        return rid

    # declarations travel out to everyone: a publisher learns who listens (none carries data);
    # `**` matches no chunk that starts with '@', so those keys are named
    everyone = [rule("declarations-out", ["declare_subscriber", "declare_queryable", "declare_liveliness_subscriber"],
                     ["egress"], ["gazelab/**", f"{T}/@control", f"{T}/@errors/*", f"{T}/@ready/*",
                                  f"{T}/@orchestrator", "gazelab/@workers/**"])]
    for u in SERVICES:
        mine = [rule(f"{u}-publishes", ["put"], ["ingress"], PUBLISHES[u])] if PUBLISHES[u] else []
        mine += [rule(f"{u}-reads", ["declare_subscriber"], ["ingress"], READS[u]),
                 rule(f"{u}-receives", ["put"], ["egress"], READS[u])]
        if u == "bridge":
            # reads only: no token of its own, no assignments, no @errors (bridges/ros2/bridge.py); it
            # watches the trials' orchestrator tokens, so a trial that ends without a summary leaves ROS 2's graph
            mine += [rule("bridge-watches", ["declare_liveliness_subscriber", "liveliness_query"], ["ingress"],
                          [f"{T}/@orchestrator"]),
                     rule("bridge-sees", ["liveliness_token", "reply"], ["egress"], [f"{T}/@orchestrator"])]
        elif u == "orchestrator":
            mine += [rule("orchestrator-token", ["liveliness_token"], ["ingress"], [f"{T}/@orchestrator"]),
                     rule("orchestrator-watches", ["declare_liveliness_subscriber", "liveliness_query"], ["ingress"],
                          ["gazelab/@workers/**"]),
                     rule("orchestrator-sees", ["liveliness_token", "reply"], ["egress"], ["gazelab/@workers/**"]),
                     rule("orchestrator-asks-memory", ["query"], ["ingress"], [f"{T}/memory/query"]),
                     rule("orchestrator-hears-memory", ["reply"], ["egress"], [f"{T}/memory/query"]),
                     # the results server (`gazelab results serve`) and whoever fetches from it
                     # (`gazelab results fetch`) both log in as the orchestrator: no other login
                     # may declare, ask or hear gazelab/@results/** (docs/security.md)
                     rule("orchestrator-results", ["declare_queryable", "query", "reply"], ["ingress", "egress"],
                          [RESULTS])]
        else:
            mine += [rule(f"{u}-assigned", ["declare_subscriber"], ["ingress"], [ASSIGN.format(login=u)]),
                     rule(f"{u}-assignments", ["put"], ["egress"], [ASSIGN.format(login=u)]),
                     rule(f"{u}-token", ["liveliness_token"], ["ingress"], [TOKEN.format(login=u)]),
                     rule(f"{u}-watches", ["declare_liveliness_subscriber", "liveliness_query"], ["ingress"],
                          [f"{T}/@orchestrator"]),
                     rule(f"{u}-sees", ["liveliness_token", "reply"], ["egress"], [f"{T}/@orchestrator"])]
        if u == "memory":
            mine += [rule("memory-answers", ["declare_queryable", "reply"], ["ingress"], [f"{T}/memory/query"]),
                     rule("memory-asked", ["query"], ["egress"], [f"{T}/memory/query"])]
        policies.append({"id": f"{u}-policy", "rules": mine + everyone, "subjects": [u]})
    # the tap (`gazelab tap`): subscribes to everything and watches every token; no rule lets it
    # put, declare a token or a queryable, or ask (docs/security.md, 'The tap')
    tap = [rule("tap-reads", ["declare_subscriber"], ["ingress"], READS["tap"]),
           rule("tap-receives", ["put"], ["egress"], READS["tap"]),
           rule("tap-watches", ["declare_liveliness_subscriber", "liveliness_query"], ["ingress"],
                ["gazelab/@workers/**", f"{T}/@orchestrator"]),
           rule("tap-sees", ["liveliness_token", "reply"], ["egress"], ["gazelab/@workers/**", f"{T}/@orchestrator"])]
    policies.append({"id": "tap-policy", "rules": tap + everyone, "subjects": ["tap"]})
    subjects = [{"id": u, "usernames": [u]} for u in PARTIES]
    if router_links:
        from orchestrator.run.certs import ROUTER_CN
        # the subject is the certificate, not the `router` login: on the side that connected, the
        # link carries no login at all (the login goes one way), and a login alone is no proof of
        # being a router. A Zenoh id is no subject either: each side states its own.
        subjects.append({"id": "routers", "cert_common_names": [ROUTER_CN], "link_protocols": ["tls"]})
        policies.append({"id": "router-links", "subjects": ["routers"],
                         "rules": [rule("router-link", MESSAGES, ["ingress", "egress"], ALL_KEYS)]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}
