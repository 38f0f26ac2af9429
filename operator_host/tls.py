"""A self-signed certificate for the WebXR page on a LAN (a headset needs https off localhost)."""

from __future__ import annotations

import contextlib
import datetime
import logging
import socket
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import NameOID

from deploy import certs

log = logging.getLogger(__name__)


def local_names(bind_host: str) -> list[str]:
    """Names and addresses a headset may use to reach this machine (no network traffic)."""
    names = ["localhost", "127.0.0.1", "::1", socket.gethostname()]
    with contextlib.suppress(OSError):
        names += socket.gethostbyname_ex(socket.gethostname())[2]
    if bind_host not in ("", "0.0.0.0", "::"):
        names.append(bind_host)
    return list(dict.fromkeys(names))


def ensure_self_signed(directory: Path, names: list[str], days: int = 825) -> tuple[Path, Path]:
    """directory/webxr.pem and webxr-key.pem, made anew when missing or not covering `names`."""
    files = certs.IssuedFiles(directory / "webxr.pem", directory / "webxr-key.pem")
    if files.certificate.exists() and files.private_key.exists():
        existing = x509.load_pem_x509_certificate(files.certificate.read_bytes())
        covered = {
            str(n.value)
            for n in existing.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
        }
        if set(names) <= covered and existing.not_valid_after_utc > datetime.datetime.now(datetime.UTC):
            return files.certificate, files.private_key
    key = ec.generate_private_key(ec.SECP256R1())
    subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "aerial-avatar operator (self-signed)")])
    certificate = (
        certs.new_certificate(subject, subject, key, days)
        .add_extension(certs.subject_alternative_names(names), critical=False)
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .sign(key, hashes.SHA256())
    )
    certs.write_pair(files, key, certificate)
    log.info("made a self-signed certificate for %s in %s", ", ".join(names), directory)
    return files.certificate, files.private_key
