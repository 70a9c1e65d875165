"""A secured run: who may connect to its router, and what each may publish.

With [security] on, `camnet up` makes, per run, a user name and password for
each process identity (the world, the monitor, the operator: the launcher
and `camnet inject`, and each robot the run can have: the roster, the
[[events]] adds and `security.spare_ids`), the router's Zenoh user-password
dictionary, and an access-control list built from them with
`default_permission = deny`:

- everyone authenticated may subscribe to the run's keys and receive them;
- only the world may publish clock, roster, world, vehicle and sense/*;
- robot r may publish only air/r, cmd/r, telemetry/r and exit/r (its exit)
  and hold only its own liveliness token, so no robot can speak on the
  run's event key (the world's and the operator's);
- only the operator (and the world, which passes checked link changes on)
  may publish ctl.

A process without credentials cannot connect at all. Zenoh's ACL cannot
change while the router runs, so a robot that joins later must have been
given its credentials in advance. The files live in runs/<id>/secrets/
(mode 0700, each file 0600) while the run goes, and are removed at its end.

User-password authentication does not encrypt. With TLS on (`security.tls`;
by default wherever the router listens beyond loopback) the run's links are
TLS as well: a certificate authority made for the run (ca.pem; its key is
not kept), and the router's certificate signed by it for the endpoint's
host, 127.0.0.1 and localhost. Every process trusts that authority only, so
a router that is not the run's cannot pose as it, and nothing on the wire
reads or changes a message; the passwords then travel encrypted.
"""

from __future__ import annotations

import datetime
import ipaddress
import json
import os
import secrets
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

SECRETS_DIR = "secrets"
RUN_FILE = "run_id"
WORLD, MONITOR, OPERATOR = "world", "monitor", "operator"


def agent_identity(robot: str) -> str:
    return f"agent-{robot}"


def identities(robots: list[str]) -> list[str]:
    return [WORLD, MONITOR, OPERATOR, *(agent_identity(r) for r in robots)]


@dataclass(frozen=True)
class Credentials:
    """What a process of a secured run opens its session with: its user and
    password, and (TLS on) the run's certificate authority to trust."""

    user: str
    password: str
    ca_file: str | None = None


def provision(run_dir: Path, robots: list[str], tls_host: str | None = None,
              certificates: Path | None = None) -> Path:
    """Credentials for every identity of a run with `robots`, the router's
    dictionary and ACL, in run_dir/secrets/; that folder. With `tls_host`
    (the host the router listens on), also the run's certificate authority
    and the router's certificate and key: copies of those in `certificates`
    where given, else made for the run (`tls_certificates`)."""
    folder = run_dir / SECRETS_DIR
    folder.mkdir(mode=0o700)
    users = {who: secrets.token_urlsafe(18) for who in [*identities(robots), "router"]}
    for who, password in users.items():
        _write_private(folder / f"{who}.json", json.dumps({"user": who, "password": password}))
    _write_private(folder / "users.txt", "".join(f"{u}:{p}\n" for u, p in users.items() if u != "router"))
    if tls_host is not None and certificates is not None:
        for name in ("ca.pem", "router.pem", "router.key"):
            _write_private(folder / name, (certificates / name).read_text())
    elif tls_host is not None:
        tls_certificates(folder, tls_host)
    # last, so that its presence says the folder is whole; a copy on another host says which run it opens
    _write_private(folder / RUN_FILE, run_dir.name + "\n")
    return folder


TLS_DAYS = 7  # a run's certificates expire a week after it starts (longer runs: give your own)


def tls_certificates(folder: Path, host: str) -> None:
    """ca.pem (a certificate authority for this run only, its key dropped
    once it has signed), router.pem and router.key (the router's, for
    `host`, 127.0.0.1 and localhost), in `folder`."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import NameOID

    now = datetime.datetime.now(datetime.UTC)
    valid = (now - datetime.timedelta(minutes=5), now + datetime.timedelta(days=TLS_DAYS))

    def name(cn: str) -> x509.Name:
        return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, cn)])

    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca = (x509.CertificateBuilder().subject_name(name(f"camnet run CA {folder.parent.name}"))
          .issuer_name(name(f"camnet run CA {folder.parent.name}")).public_key(ca_key.public_key())
          .serial_number(x509.random_serial_number()).not_valid_before(valid[0]).not_valid_after(valid[1])
          .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
          .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                                       content_commitment=False, key_encipherment=False, data_encipherment=False,
                                       key_agreement=False, encipher_only=False, decipher_only=False), critical=True)
          .sign(ca_key, hashes.SHA256()))
    names: list[x509.GeneralName] = [x509.DNSName("localhost"), x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]
    bare = host.strip("[]")
    try:
        address = ipaddress.ip_address(bare)
        if str(address) != "127.0.0.1":
            names.append(x509.IPAddress(address))
    except ValueError:
        if bare != "localhost":
            names.append(x509.DNSName(bare))
    key = ec.generate_private_key(ec.SECP256R1())
    cert = (x509.CertificateBuilder().subject_name(name(f"camnet router {folder.parent.name}"))
            .issuer_name(ca.subject).public_key(key.public_key()).serial_number(x509.random_serial_number())
            .not_valid_before(valid[0]).not_valid_after(valid[1])
            .add_extension(x509.SubjectAlternativeName(names), critical=False)
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(x509.ExtendedKeyUsage([x509.oid.ExtendedKeyUsageOID.SERVER_AUTH]), critical=False)
            .sign(ca_key, hashes.SHA256()))
    pem = serialization.Encoding.PEM
    _write_private(folder / "ca.pem", ca.public_bytes(pem).decode())
    _write_private(folder / "router.pem", cert.public_bytes(pem).decode())
    _write_private(folder / "router.key", key.private_bytes(pem, serialization.PrivateFormat.PKCS8,
                                                            serialization.NoEncryption()).decode())


def _write_private(path: Path, text: str) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as fh:
        fh.write(text)


def credentials(run_dir: Path, identity: str) -> Credentials | None:
    """A process's credentials in a secured run; None when the run is not secured."""
    folder = run_dir / SECRETS_DIR
    return folder_credentials(folder, identity) if folder.exists() else None


def folder_credentials(folder: Path, identity: str) -> Credentials:
    """`identity`'s credentials from a secrets folder, with its CA where the run has TLS."""
    path = folder / f"{identity}.json"
    if not path.exists():
        raise PermissionError(f"this run is secured and has no credentials for {identity!r} ({path})")
    data = json.loads(path.read_text())
    ca = folder / "ca.pem"
    return Credentials(str(data["user"]), str(data["password"]), str(ca) if ca.exists() else None)


def adopt_copy(copy: Path, run_dir: Path, needed: list[str], tls: bool) -> str:
    """A secrets folder copied from the world's host, for a host that joins
    the run: checked to hold `needed` identities' credentials (and, `tls`,
    the run's certificate authority), copied into
    run_dir/secrets (where this host's processes look), its run's id returned.
    Raises ValueError naming what is missing."""
    run_file = copy / RUN_FILE
    if not run_file.is_file():
        raise ValueError(f"--secrets {copy}: not a camnet run's secrets folder (no {RUN_FILE} in it); copy "
                         "runs/<run id>/secrets/ from the world's host while its run goes")
    missing = [f"{who}.json" for who in needed if not (copy / f"{who}.json").is_file()]
    if tls and not (copy / "ca.pem").is_file():
        missing.append("ca.pem (the run's certificate authority: its links are TLS)")
    if missing:
        raise ValueError(f"--secrets {copy} has no {', '.join(missing)}")
    target = run_dir / SECRETS_DIR
    target.mkdir(mode=0o700)
    for path in copy.iterdir():
        if path.is_file() and path.name not in ("users.txt", "acl.json", "router.key"):  # the router's own
            _write_private(target / path.name, path.read_text())
    return run_file.read_text().strip()


def forget(run_dir: Path) -> None:
    """The run's credentials removed (its router is gone: they open nothing now)."""
    shutil.rmtree(run_dir / SECRETS_DIR, ignore_errors=True)


def access_control(run_id: str, robots: list[str]) -> dict[str, Any]:
    """The router's `access_control` block for a run with `robots`."""
    root = f"camnet/{run_id}"
    rules: list[dict[str, Any]] = [
        # subscriptions both ways: a publisher learns from the router's declarations that someone listens
        {"id": "read", "permission": "allow", "flows": ["ingress", "egress"],
         "messages": ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"],
         "key_exprs": [f"{root}/**"]},
        {"id": "receive", "permission": "allow", "flows": ["egress"],
         "messages": ["put", "delete", "liveliness_token"], "key_exprs": [f"{root}/**"]},
        {"id": "world", "permission": "allow", "flows": ["ingress"], "messages": ["put"],
         "key_exprs": [f"{root}/{k}" for k in ("clock", "roster", "world", "vehicle", "event", "ctl", "sense/*")]},
        {"id": "world-token", "permission": "allow", "flows": ["ingress"], "messages": ["liveliness_token"],
         "key_exprs": [f"{root}/alive/world"]},
        {"id": "monitor-token", "permission": "allow", "flows": ["ingress"], "messages": ["liveliness_token"],
         "key_exprs": [f"{root}/alive/monitor"]},
        {"id": "operator", "permission": "allow", "flows": ["ingress"], "messages": ["put"],
         "key_exprs": [f"{root}/ctl", f"{root}/event"]},
    ]
    subjects = [{"id": who, "usernames": [who]} for who in identities(robots)]
    policies = [{"rules": ["read", "receive"], "subjects": [s["id"] for s in subjects]},
                {"rules": ["world", "world-token"], "subjects": [WORLD]},
                {"rules": ["monitor-token"], "subjects": [MONITOR]},
                {"rules": ["operator"], "subjects": [OPERATOR]}]
    for robot in robots:
        rules.append({"id": f"robot-{robot}", "permission": "allow", "flows": ["ingress"], "messages": ["put"],
                      "key_exprs": [f"{root}/{k}/{robot}" for k in ("air", "cmd", "telemetry", "exit")]})
        rules.append({"id": f"robot-{robot}-token", "permission": "allow", "flows": ["ingress"],
                      "messages": ["liveliness_token"], "key_exprs": [f"{root}/alive/agent/{robot}/*"]})
        policies.append({"rules": [f"robot-{robot}", f"robot-{robot}-token"], "subjects": [agent_identity(robot)]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}
