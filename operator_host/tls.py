"""A self-signed certificate for the WebXR page on a LAN (a headset needs https off localhost)."""

from __future__ import annotations

import contextlib
import datetime
import ipaddress
import logging
import socket
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import NameOID

log = logging.getLogger(__name__)


def local_names(bind_host: str) -> list[str]:
    """Names and addresses a headset may use to reach this machine (no network traffic)."""
    names = ["localhost", "127.0.0.1", "::1", socket.gethostname()]
    with contextlib.suppress(OSError):
        names += socket.gethostbyname_ex(socket.gethostname())[2]
    if bind_host not in ("", "0.0.0.0", "::"):
        names.append(bind_host)
    return list(dict.fromkeys(names))


def _alt_name(name: str) -> x509.GeneralName:
    try:
        return x509.IPAddress(ipaddress.ip_address(name))
    except ValueError:
        return x509.DNSName(name)


def ensure_self_signed(directory: Path, names: list[str], days: int = 825) -> tuple[Path, Path]:
    """directory/webxr.pem and webxr-key.pem, made anew when missing or not covering `names`."""
    certificate_path, key_path = directory / "webxr.pem", directory / "webxr-key.pem"
    if certificate_path.exists() and key_path.exists():
        existing = x509.load_pem_x509_certificate(certificate_path.read_bytes())
        covered = {
            str(n.value)
            for n in existing.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
        }
        if set(names) <= covered and existing.not_valid_after_utc > datetime.datetime.now(datetime.UTC):
            return certificate_path, key_path
    key = ec.generate_private_key(ec.SECP256R1())
    subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "aerial-avatar operator (self-signed)")])
    now = datetime.datetime.now(datetime.UTC)
    certificate = (
        x509.CertificateBuilder()
        .subject_name(subject)
        .issuer_name(subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))
        .not_valid_after(now + datetime.timedelta(days=days))
        .add_extension(x509.SubjectAlternativeName([_alt_name(n) for n in names]), critical=False)
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .sign(key, hashes.SHA256())
    )
    directory.mkdir(parents=True, exist_ok=True)
    key_path.touch(mode=0o600, exist_ok=True)
    key_path.write_bytes(
        key.private_bytes(
            serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
        )
    )
    certificate_path.write_bytes(certificate.public_bytes(serialization.Encoding.PEM))
    log.info("made a self-signed certificate for %s in %s", ", ".join(names), directory)
    return certificate_path, key_path
