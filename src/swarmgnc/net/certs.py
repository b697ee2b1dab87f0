"""The project's certificate authority and one certificate per identity (robot, coordinator, sim, router).

Zenoh's TLS link (rustls) authenticates both ends against one root CA when ``enable_mtls`` is on, and its
access control reads the peer's identity from the first common name of its leaf certificate (PROTOCOLS.md
§10). So each process gets a certificate whose CN is its id, signed by a CA that only the project holds.

Keys are ECDSA P-256 (accepted by rustls, small and fast to sign with), stored as unencrypted PKCS#8 PEM
readable by the owner only (0600): a process must open its key unattended at start. All crypto is the
``cryptography`` package's.

A directory holds ``ca.pem`` / ``ca.key`` and ``<id>.pem`` / ``<id>.key`` for each identity issued.
"""

from __future__ import annotations

import datetime as dt
import ipaddress
import os
import re
from dataclasses import dataclass
from pathlib import Path

from swarmgnc.core.errors import UserError

CA_CERT, CA_KEY = "ca.pem", "ca.key"
CA_DAYS = 3650
CERT_DAYS = 365
# identities that are not robots; a robot may not take one of these ids (the ACL gives them other rights)
COORDINATOR, SIM, ROUTER = "coordinator", "sim", "router"
RESERVED_IDS = (COORDINATOR, SIM, ROUTER)
# every certificate names this machine too, so a peer connecting to localhost verifies the router's name
LOCAL_NAMES = ("localhost", "127.0.0.1")
# an id is one ROS 2 name chunk: it becomes the robot's namespace and a key-expression chunk
_ID = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_HOST = re.compile(r"[A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?(\.[A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?)*")
# backdate notBefore a little so that a peer whose clock is slightly behind still accepts a fresh certificate
_CLOCK_SKEW = dt.timedelta(minutes=5)


@dataclass(frozen=True)
class Identity:
    """The files of one issued identity."""

    id: str
    cert: Path
    key: Path


def check_id(identity: str) -> str:
    """A robot or process id: one ROS name chunk (letters, digits, '_'; not starting with a digit)."""
    if not isinstance(identity, str) or not _ID.fullmatch(identity):
        raise UserError(f"id {identity!r} must be letters, digits and '_' not starting with a digit "
                        "(it becomes the robot's ROS namespace and key prefix)")
    return identity


def _check_days(days) -> int:
    if isinstance(days, bool) or not isinstance(days, int) or days < 1:
        raise UserError(f"--days must be a positive whole number of days, got {days!r}")
    return days


def check_host(host: str):
    """An IP address (``ipaddress`` object) or a DNS name (the string); a one-line error otherwise."""
    try:
        return ipaddress.ip_address(host)
    except ValueError:
        pass
    if not isinstance(host, str) or not _HOST.fullmatch(host):
        raise UserError(f"host {host!r} is neither an IP address nor a DNS name")
    return host


def _general_name(host: str):
    from cryptography import x509

    checked = check_host(host)
    return x509.DNSName(checked) if isinstance(checked, str) else x509.IPAddress(checked)


def _write_private(path: Path, data: bytes, force: bool) -> None:
    """Write a key readable by its owner only; the mode is set on creation, never widened later."""
    tmp = path.with_name(path.name + ".tmp")
    if tmp.exists():
        tmp.unlink()
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    _move(tmp, path, force)


def _write_public(path: Path, data: bytes, force: bool) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(data)
    _move(tmp, path, force)


def _move(tmp: Path, path: Path, force: bool) -> None:
    if force:
        os.replace(tmp, path)
        return
    try:
        os.link(tmp, path)  # fails if path exists: never overwrite without --force, even in a race
    finally:
        tmp.unlink()


def _new_key():
    from cryptography.hazmat.primitives.asymmetric import ec

    return ec.generate_private_key(ec.SECP256R1())


def _key_pem(key) -> bytes:
    from cryptography.hazmat.primitives import serialization

    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())


def _cert_pem(cert) -> bytes:
    from cryptography.hazmat.primitives import serialization

    return cert.public_bytes(serialization.Encoding.PEM)


def _name(common_name: str):
    from cryptography import x509
    from cryptography.x509.oid import NameOID

    return x509.Name([x509.NameAttribute(NameOID.ORGANIZATION_NAME, "swarmgnc"),
                      x509.NameAttribute(NameOID.COMMON_NAME, common_name)])


def init_ca(directory, days: int = CA_DAYS, force: bool = False, name: str = "swarmgnc project CA") -> Identity:
    """Create the project CA in ``directory``: a new key and a self-signed certificate allowed to sign
    end-entity certificates only (path length 0)."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes

    days = _check_days(days)
    d = Path(directory)
    cert_path, key_path = d / CA_CERT, d / CA_KEY
    if not force and (cert_path.exists() or key_path.exists()):
        raise UserError(f"a CA already exists in {d} (use --force to replace it; certificates it issued "
                        "will then no longer verify)")
    d.mkdir(parents=True, exist_ok=True, mode=0o700)
    key = _new_key()
    now = dt.datetime.now(dt.timezone.utc)
    subject = _name(name)
    ski = x509.SubjectKeyIdentifier.from_public_key(key.public_key())
    cert = (x509.CertificateBuilder()
            .subject_name(subject).issuer_name(subject)
            .public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - _CLOCK_SKEW).not_valid_after(now + dt.timedelta(days=days))
            .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=False, content_commitment=False, key_encipherment=False,
                                         data_encipherment=False, key_agreement=False, key_cert_sign=True,
                                         crl_sign=True, encipher_only=False, decipher_only=False), critical=True)
            .add_extension(ski, critical=False)
            .sign(key, hashes.SHA256()))
    _write_private(key_path, _key_pem(key), force)
    _write_public(cert_path, _cert_pem(cert), force)
    return Identity("ca", cert_path, key_path)


def load_ca(directory):
    """(certificate, key) of the CA in ``directory``; a one-line error when there is none."""
    from cryptography import x509
    from cryptography.hazmat.primitives import serialization

    d = Path(directory)
    cert_path, key_path = d / CA_CERT, d / CA_KEY
    if not cert_path.is_file() or not key_path.is_file():
        raise UserError(f"no CA in {d} (run `swarmgnc certs init --dir {d}` first)")
    try:
        cert = x509.load_pem_x509_certificate(cert_path.read_bytes())
        key = serialization.load_pem_private_key(key_path.read_bytes(), password=None)
    except (ValueError, TypeError) as exc:
        raise UserError(f"the CA in {d} is unreadable: {exc}") from None
    if cert.public_key().public_numbers() != key.public_key().public_numbers():
        raise UserError(f"{cert_path} and {key_path} do not belong together")
    return cert, key


def issue(directory, identity: str, days: int = CERT_DAYS, hosts=(), force: bool = False) -> Identity:
    """Issue ``<identity>.pem`` / ``<identity>.key`` signed by the CA in ``directory``.

    CN = the id (what Zenoh's access control matches); the subject alternative names are this machine
    (``localhost``, ``127.0.0.1``) plus ``hosts``, the names a peer uses to reach this process when it
    listens (the router). Extended key usage allows both TLS server and client, so any identity can listen
    or connect."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes
    from cryptography.x509.oid import ExtendedKeyUsageOID

    check_id(identity)
    days = _check_days(days)
    d = Path(directory)
    cert_path, key_path = d / f"{identity}.pem", d / f"{identity}.key"
    if not force and (cert_path.exists() or key_path.exists()):
        raise UserError(f"a certificate for {identity!r} already exists in {d} (use --force to replace it)")
    ca_cert, ca_key = load_ca(d)
    names = list(dict.fromkeys([*LOCAL_NAMES, *hosts]))
    key = _new_key()
    now = dt.datetime.now(dt.timezone.utc)
    not_after = min(now + dt.timedelta(days=days), ca_cert.not_valid_after_utc)
    cert = (x509.CertificateBuilder()
            .subject_name(_name(identity)).issuer_name(ca_cert.subject)
            .public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - _CLOCK_SKEW).not_valid_after(not_after)
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=True, content_commitment=False, key_encipherment=False,
                                         data_encipherment=False, key_agreement=False, key_cert_sign=False,
                                         crl_sign=False, encipher_only=False, decipher_only=False), critical=True)
            .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]),
                           critical=False)
            .add_extension(x509.SubjectAlternativeName([_general_name(h) for h in names]), critical=False)
            .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
            .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), critical=False)
            .sign(ca_key, hashes.SHA256()))
    _write_private(key_path, _key_pem(key), force)
    _write_public(cert_path, _cert_pem(cert), force)
    return Identity(identity, cert_path, key_path)


def find_identity(directory, name: str) -> Identity:
    """The files of an issued identity; a one-line error naming the command that issues it when missing."""
    check_id(name)
    d = Path(directory)
    ident = Identity(name, d / f"{name}.pem", d / f"{name}.key")
    if not ident.cert.is_file() or not ident.key.is_file():
        raise UserError(f"no certificate for {name!r} in {d} (run `swarmgnc certs issue {name} --dir {d}`)")
    return ident


def verify(cert_pem: bytes, ca_pem: bytes, at: dt.datetime | None = None) -> None:
    """Raise UserError unless the leaf certificate ``cert_pem`` chains to the CA ``ca_pem`` and is valid at
    ``at`` (now by default); uses cryptography's X.509 path validation (the web PKI rules rustls applies)."""
    from cryptography import x509
    from cryptography.x509.verification import PolicyBuilder, Store, VerificationError

    try:
        leaf = x509.load_pem_x509_certificate(cert_pem)
        ca = x509.load_pem_x509_certificate(ca_pem)
    except ValueError as exc:
        raise UserError(f"not a PEM certificate: {exc}") from None
    builder = PolicyBuilder().store(Store([ca]))
    if at is not None:
        builder = builder.time(at)
    try:
        builder.build_client_verifier().verify(leaf, [])
    except VerificationError as exc:
        raise UserError(f"certificate {common_name(leaf)!r} does not verify against the CA: {exc}") from None


def common_name(cert) -> str:
    from cryptography.x509.oid import NameOID

    cns = cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)
    return cns[0].value if cns else ""
