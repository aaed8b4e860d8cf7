"""A test CA, certificates and the hardened Zenoh configs: `python tools/zenoh/make_test_pki.py DIR`.

Writes into DIR:

    ca.pem, ca.key                 the test CA (10 years; keep ca.key off the plant network)
    router.pem, router.key         CN=router, SAN localhost and 127.0.0.1 (and --host)
    daemon.pem, daemon.key         CN=daemon            (the grc-hil daemon's client cert)
    dashboard.pem, dashboard.key   CN=dashboard         (grc-hil top and other viewers)
    operator.pem, operator.key     CN=operator          (the one who may move an axis)
    credentials.txt                user:password lines the router checks (one per role)
    router.json5, daemon.json5, dashboard.json5, operator.json5
                                   tools/zenoh/secure/*.json5 with @PKI@ → DIR, @PORT@ → --port,
                                   @NODE@ → --node and the role's password filled in

Passwords are random (secrets.token_urlsafe) unless --password ROLE=PW is given. For a real
plant, use your own CA and keep the keys in /etc/grc-hil/pki (mode 0640, group grc-hil).
"""

from __future__ import annotations

import argparse
import datetime
import ipaddress
import os
import secrets
import sys
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

HERE = Path(__file__).resolve().parent
ROLES = ("daemon", "dashboard", "operator")


def _key():
    return ec.generate_private_key(ec.SECP256R1())


def _write_key(path: Path, key) -> None:
    path.write_bytes(
        key.private_bytes(
            serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
        )
    )
    os.chmod(path, 0o600)


def _name(cn: str) -> x509.Name:
    return x509.Name(
        [
            x509.NameAttribute(NameOID.ORGANIZATION_NAME, "grc-hil test"),
            x509.NameAttribute(NameOID.COMMON_NAME, cn),
        ]
    )


def make_ca(out: Path, days: int = 3650):
    key = _key()
    now = datetime.datetime.now(datetime.timezone.utc)
    cert = (
        x509.CertificateBuilder()
        .subject_name(_name("grc-hil test CA"))
        .issuer_name(_name("grc-hil test CA"))
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))
        .not_valid_after(now + datetime.timedelta(days=days))
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(
            x509.KeyUsage(False, False, False, False, False, True, True, False, False), critical=True
        )
        .sign(key, hashes.SHA256())
    )
    (out / "ca.pem").write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    _write_key(out / "ca.key", key)
    return cert, key


def make_cert(out: Path, ca, ca_key, cn: str, hosts=(), server=False, days: int = 825) -> None:
    key = _key()
    now = datetime.datetime.now(datetime.timezone.utc)
    b = (
        x509.CertificateBuilder()
        .subject_name(_name(cn))
        .issuer_name(ca.subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))
        .not_valid_after(now + datetime.timedelta(days=days))
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(
            x509.ExtendedKeyUsage(
                [ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]
                if server
                else [ExtendedKeyUsageOID.CLIENT_AUTH]
            ),
            critical=False,
        )
    )
    sans: list[x509.GeneralName] = [x509.DNSName(cn)]
    for h in hosts:
        try:
            sans.append(x509.IPAddress(ipaddress.ip_address(h)))
        except ValueError:
            sans.append(x509.DNSName(h))
    b = b.add_extension(x509.SubjectAlternativeName(sans), critical=False)
    cert = b.sign(ca_key, hashes.SHA256())
    (out / f"{cn}.pem").write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    _write_key(out / f"{cn}.key", key)


def write_configs(out: Path, port: int, node: str, passwords: dict[str, str]) -> None:
    (out / "credentials.txt").write_text("".join(f"{r}:{passwords[r]}\n" for r in ROLES))
    os.chmod(out / "credentials.txt", 0o600)
    for name in ("router", *ROLES):
        text = (HERE / "secure" / f"{name}.json5").read_text(encoding="utf-8")
        text = text.replace("@PKI@", str(out)).replace("@PORT@", str(port)).replace("@NODE@", node)
        if name in passwords:
            text = text.replace("@PASSWORD@", passwords[name])
        (out / f"{name}.json5").write_text(text, encoding="utf-8")
        os.chmod(out / f"{name}.json5", 0o600)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dir", help="output directory (created)")
    ap.add_argument("--port", type=int, default=7448, help="the router's TLS port (default 7448)")
    ap.add_argument("--node", default="rig1", help="the daemon's node name in the ACL (default rig1)")
    ap.add_argument("--host", action="append", default=[], help="another name or address of the router")
    ap.add_argument("--password", action="append", default=[], metavar="ROLE=PW")
    a = ap.parse_args(argv)
    out = Path(a.dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    passwords = {r: secrets.token_urlsafe(18) for r in ROLES}
    for item in a.password:
        role, _, pw = item.partition("=")
        if role not in ROLES or not pw:
            print(
                f"make_test_pki: --password {item!r}: expected ROLE=PW with ROLE in {ROLES}", file=sys.stderr
            )
            return 2
        passwords[role] = pw
    ca, ca_key = make_ca(out)
    make_cert(out, ca, ca_key, "router", hosts=["localhost", "127.0.0.1", *a.host], server=True)
    for role in ROLES:
        make_cert(out, ca, ca_key, role)
    write_configs(out, a.port, a.node, passwords)
    print(f"wrote the test CA, 4 certificates and 4 Zenoh configs to {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
