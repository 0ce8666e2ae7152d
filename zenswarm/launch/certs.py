"""A throw-away certificate authority for TLS runs (`zenswarm certs`), made with `cryptography`.

`make_certs(folder, hosts, names)` writes, in a new folder of mode 0700 (keys 0600 from creation):

    ca.pem                      the CA certificate every side trusts (its key is not kept)
    router.pem, router.key      the router's certificate, valid for `hosts` (DNS names or IPs);
                                also its client certificate on a mesh link (README "Several hosts")
    <name>.pem, <name>.key      a client certificate per principal, CN = the name (mutual TLS)

ECDSA P-256 keys, PKCS#8 PEM, valid for `days`. The CA key is discarded once everything is
signed, so nobody can add a certificate to the set later: make a new folder instead.
"""

from __future__ import annotations

import datetime
import ipaddress
import os
from collections.abc import Sequence
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

ROUTER = "router"


def _key() -> ec.EllipticCurvePrivateKey:
    return ec.generate_private_key(ec.SECP256R1())


def _name(cn: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, cn)])


def _san(hosts: Sequence[str]) -> x509.SubjectAlternativeName:
    entries: list[x509.GeneralName] = []
    for host in hosts:
        try:
            entries.append(x509.IPAddress(ipaddress.ip_address(host)))
        except ValueError:
            entries.append(x509.DNSName(host))
    return x509.SubjectAlternativeName(entries)


def _write(path: Path, data: bytes, mode: int) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0), mode)
    with os.fdopen(fd, "wb") as fh:
        fh.write(data)


def make_certs(folder: Path, hosts: Sequence[str], names: Sequence[str], *, days: int = 30) -> list[Path]:
    """A CA, the router's certificate for `hosts` and one client certificate per name in the new
    folder `folder` (it must not exist); returns the files written. Raises `OSError`/`ValueError`."""
    if ROUTER in names:
        raise ValueError(f"{ROUTER!r} is the router's certificate; not a client name")
    now = datetime.datetime.now(datetime.UTC)
    start, end = now - datetime.timedelta(minutes=5), now + datetime.timedelta(days=days)
    ca_key = _key()
    ca = (
        x509.CertificateBuilder()
        .subject_name(_name("zenswarm throw-away CA"))
        .issuer_name(_name("zenswarm throw-away CA"))
        .public_key(ca_key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(start)
        .not_valid_after(end)
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(
            x509.KeyUsage(
                digital_signature=True,
                content_commitment=False,
                key_encipherment=False,
                data_encipherment=False,
                key_agreement=False,
                key_cert_sign=True,
                crl_sign=True,
                encipher_only=False,
                decipher_only=False,
            ),
            critical=True,
        )
        .sign(ca_key, hashes.SHA256())
    )
    os.mkdir(folder, 0o700)
    written = [folder / "ca.pem"]
    _write(written[0], ca.public_bytes(serialization.Encoding.PEM), 0o644)
    for cn in (ROUTER, *names):
        key = _key()
        # a router serves its clients and, in a mesh, is the client of the hub on its link
        client = ExtendedKeyUsageOID.CLIENT_AUTH
        usage = [ExtendedKeyUsageOID.SERVER_AUTH, client] if cn == ROUTER else [client]
        cert = (
            x509.CertificateBuilder()
            .subject_name(_name(cn))
            .issuer_name(ca.subject)
            .public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(start)
            .not_valid_after(end)
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(_san(hosts if cn == ROUTER else [cn]), critical=False)
            .add_extension(x509.ExtendedKeyUsage(usage), critical=False)
            .sign(ca_key, hashes.SHA256())
        )
        pem, key_path = folder / f"{cn}.pem", folder / f"{cn}.key"
        _write(pem, cert.public_bytes(serialization.Encoding.PEM), 0o644)
        pkcs8 = key.private_bytes(
            serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
        )
        _write(key_path, pkcs8, 0o600)
        written += [pem, key_path]
    return written
