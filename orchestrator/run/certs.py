"""TLS certificates for the links between hosts' routers (docs/security.md, 'Routers linked to each other').

`make_certs(out, hosts)` makes, with the `openssl` command, a private certificate authority and
one certificate per router host, signed by it:

    OUT/ca.pem, OUT/ca.key              the authority (keep ca.key off the hosts; 0600)
    OUT/<host>/ca.pem                   what a host gets: the authority's certificate,
    OUT/<host>/router.pem, router.key   its router's certificate and key (0600; the folder 0700)

Every router certificate has the common name ROUTER_CN, the subject the routers' access rules
know a linked router by (security.acl), and the host's addresses as subjectAltName, which a
router connecting to it checks (Zenoh's `verify_name_on_connect`). It serves both sides of a
link (extendedKeyUsage serverAuth and clientAuth): the router that listens shows it, and the
one that connects shows it too (mutual TLS), so each side of every link is authenticated by the
authority, not by what the other side says of itself.
"""
from __future__ import annotations

import ipaddress
import os
import re
import shutil
import subprocess
from pathlib import Path

from protocol.errors import GazelabError

ROUTER_CN = "gazelab-router"     # every router's certificate: the subject of a router link (security.acl)
DAYS = 825                       # the longest validity common TLS clients accept for a leaf certificate
HOST = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,62}$")


class CertError(GazelabError, RuntimeError):
    """Certificates that cannot be made or used; the message says which and why."""
    exit_code = 2


def parse_host(text: str) -> tuple[str, list[str]]:
    """'NAME=ADDR[,ADDR...]' -> (NAME, [ADDR, ...]); an ADDR is an IP address or a DNS name."""
    name, sep, addrs = text.partition("=")
    if not sep or not HOST.match(name) or not addrs:
        raise ValueError(f"{text!r} is not NAME=ADDRESS[,ADDRESS...] (e.g. a=10.77.0.1)")
    out = [a.strip() for a in addrs.split(",")]
    for a in out:
        if not (_is_ip(a) or re.fullmatch(r"[A-Za-z0-9]([A-Za-z0-9-]{0,62}\.?)*", a)):
            raise ValueError(f"{a!r} in {text!r} is neither an IP address nor a DNS name")
    return name, out


def _is_ip(a: str) -> bool:
    try:
        ipaddress.ip_address(a)
        return True
    except ValueError:
        return False


def _openssl(*args, cwd: Path):
    try:
        p = subprocess.run(["openssl", *args], cwd=cwd, capture_output=True, text=True, timeout=60)
    except FileNotFoundError:
        raise CertError("the `openssl` command is needed to make certificates (apt-get install openssl)") from None
    if p.returncode != 0:
        raise CertError(f"openssl {args[0]} failed: {p.stderr.strip().splitlines()[-1] if p.stderr.strip() else p.returncode}")


def _private_file(path: Path):
    os.chmod(path, 0o600)


def make_certs(out: str | Path, hosts: list[tuple[str, list[str]]]) -> Path:
    """The authority (made if OUT has none, else reused) and a certificate for each host."""
    out = Path(out)
    if not hosts:
        raise CertError("name at least one router host: --host NAME=ADDRESS")
    if shutil.which("openssl") is None:
        raise CertError("the `openssl` command is needed to make certificates (apt-get install openssl)")
    try:
        out.mkdir(mode=0o700, parents=True, exist_ok=True)
        os.chmod(out, 0o700)
    except OSError as e:
        raise CertError(f"cannot make {out}: {e.strerror or e}") from None
    if not (out / "ca.pem").exists():
        _openssl("req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes",
                 "-keyout", "ca.key", "-out", "ca.pem", "-days", str(DAYS * 4), "-subj", "/CN=gazelab CA",
                 "-addext", "basicConstraints=critical,CA:TRUE", "-addext", "keyUsage=critical,keyCertSign,cRLSign",
                 cwd=out)
        _private_file(out / "ca.key")
    for name, addrs in hosts:
        d = out / name
        d.mkdir(mode=0o700, exist_ok=True)
        os.chmod(d, 0o700)
        san = ",".join(("IP:" if _is_ip(a) else "DNS:") + a for a in addrs)
        (d / "ext.cnf").write_text(f"basicConstraints=CA:FALSE\nkeyUsage=critical,digitalSignature\n"
                                   f"extendedKeyUsage=serverAuth,clientAuth\nsubjectAltName={san}\n")
        _openssl("req", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes", "-keyout",
                 "router.key", "-out", "router.csr", "-subj", f"/CN={ROUTER_CN}/O={name}", cwd=d)
        _private_file(d / "router.key")
        _openssl("x509", "-req", "-in", "router.csr", "-CA", "../ca.pem", "-CAkey", "../ca.key",
                 "-CAcreateserial", "-days", str(DAYS), "-out", "router.pem", "-extfile", "ext.cnf", cwd=d)
        shutil.copyfile(out / "ca.pem", d / "ca.pem")
        for f in ("router.csr", "ext.cnf"):
            (d / f).unlink()
    srl = out / "ca.srl"
    if srl.exists():
        _private_file(srl)
    return out


def tls_config(folder: str | Path) -> dict:
    """Zenoh config entries for a router's TLS links, from a host's folder (ca.pem, router.pem,
    router.key): it listens and connects with its certificate and accepts only peers whose
    certificate the authority signed (mutual TLS)."""
    folder = Path(folder)
    for f in ("ca.pem", "router.pem", "router.key"):
        if not (folder / f).is_file():
            raise CertError(f"no {f} in {folder}: `gazelab certs --out DIR --host NAME=ADDRESS` makes DIR/NAME/")
    key = folder / "router.key"
    if os.stat(key).st_mode & 0o077:
        raise CertError(f"{key} may be read by other users; chmod 600 {key}")
    p = {f: str((folder / f).resolve()) for f in ("ca.pem", "router.pem", "router.key")}
    return {"transport/link/tls": {
        "root_ca_certificate": p["ca.pem"],
        "listen_certificate": p["router.pem"], "listen_private_key": p["router.key"],
        "connect_certificate": p["router.pem"], "connect_private_key": p["router.key"],
        "enable_mtls": True, "verify_name_on_connect": True}}
