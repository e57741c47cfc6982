"""Routers linked across hosts (docs/security.md, 'Routers linked to each other'): the rules know a
linked router by its certificate only, `gazelab certs` makes the certificates, and what is missing
or unsafe is refused in one line. End to end across network namespaces: tests/deploy/test_hosts.py."""
import os
import shutil
import subprocess

import pytest

from orchestrator.run.certs import ROUTER_CN, CertError, tls_config
from orchestrator.run.security import ROUTER, SecurityError, acl, make_secrets, router_auth
from tests.helpers import gazelab

needs_openssl = pytest.mark.skipif(shutil.which("openssl") is None, reason="no openssl command")


def test_a_router_link_is_let_through_by_its_certificate_over_tls_not_by_the_router_login():
    plain, linked = acl(), acl(router_links=True)
    assert "routers" not in [s["id"] for s in plain["subjects"]]
    assert [p for p in plain["policies"] if p["id"] == "router-links"] == []
    subj = {s["id"]: s for s in linked["subjects"]}
    assert subj["routers"] == {"id": "routers", "cert_common_names": [ROUTER_CN], "link_protocols": ["tls"]}
    assert ROUTER not in subj and all(ROUTER not in s.get("usernames", []) for s in linked["subjects"])
    pol, = [p for p in linked["policies"] if p["id"] == "router-links"]
    assert pol["subjects"] == ["routers"]
    rules = {r["id"]: r for r in linked["rules"]}
    link = rules[pol["rules"][0]]
    assert link["permission"] == "allow" and set(link["flows"]) == {"ingress", "egress"}
    assert "gazelab/**" in link["key_exprs"] and "gazelab/*/@control" in link["key_exprs"]
    assert not any(k.startswith("**") or k == "*" for k in link["key_exprs"])      # only the protocol's keys
    # every other policy is the same with or without router links
    assert [p for p in linked["policies"] if p["id"] != "router-links"] == plain["policies"]
    assert linked["default_permission"] == "deny"


def test_a_linking_router_logs_in_as_router_and_old_secrets_say_what_to_do(tmp_path):
    d = make_secrets(tmp_path / "s")
    conf = router_auth(d, router_links=True, connect=True)
    assert conf["transport/auth/usrpwd/user"] == ROUTER and conf["transport/auth/usrpwd/password"]
    assert "transport/auth/usrpwd/user" not in router_auth(d)
    os.unlink(d / f"{ROUTER}.cred")                  # a folder made before routers could link
    with pytest.raises(SecurityError, match="router.cred.*make them again|make them again"):
        router_auth(d, connect=True)


@needs_openssl
def test_gazelab_certs_makes_an_authority_and_a_router_certificate_per_host(tmp_path):
    out = tmp_path / "certs"
    p = gazelab("certs", "--out", out, "--host", "a=10.77.0.1", "--host", "b=10.77.0.2,b.example.org", timeout=120)
    assert p.returncode == 0, p.stderr
    assert oct(os.stat(out).st_mode & 0o777) == "0o700" and oct(os.stat(out / "ca.key").st_mode & 0o777) == "0o600"
    for host in ("a", "b"):
        assert sorted(os.listdir(out / host)) == ["ca.pem", "router.key", "router.pem"]
        assert oct(os.stat(out / host / "router.key").st_mode & 0o777) == "0o600"
        v = subprocess.run(["openssl", "verify", "-CAfile", out / "ca.pem", out / host / "router.pem"],
                           capture_output=True, text=True)
        assert v.returncode == 0, v.stderr
    text = subprocess.run(["openssl", "x509", "-in", out / "b" / "router.pem", "-noout", "-subject", "-ext",
                           "subjectAltName,extendedKeyUsage"], capture_output=True, text=True).stdout
    assert f"CN = {ROUTER_CN}" in text and "IP Address:10.77.0.2" in text and "DNS:b.example.org" in text
    assert "Server Authentication" in text and "Client Authentication" in text
    conf = tls_config(out / "a")["transport/link/tls"]
    assert conf["enable_mtls"] is True and conf["verify_name_on_connect"] is True
    os.chmod(out / "a" / "router.key", 0o644)
    with pytest.raises(CertError, match="other users"):
        tls_config(out / "a")
    with pytest.raises(CertError, match="gazelab certs"):
        tls_config(tmp_path)


def test_bad_certs_arguments_exit_2_in_one_line(tmp_path):
    for args in (["--out", tmp_path / "x", "--host", "nohost"], ["--out", tmp_path / "x", "--host", "a=not an addr"],
                 ["--host", "a=10.0.0.1"]):
        p = gazelab("certs", *args, timeout=60)
        assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert not (tmp_path / "x").exists()
