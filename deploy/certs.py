"""`aerial-avatar-certs`: a private CA and one TLS certificate per host for the secure deployment.

The certificate's common name is the host's identity in the router's access-control policy
(`deploy/zenoh/router-secure.json5`): `vehicle`, `operator`, `avatar`; the router's certificate
also carries the names and addresses clients dial, which TLS checks on every connection.
"""

from __future__ import annotations

import argparse
import datetime
import ipaddress
import re
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

CA_NAME = "ca"
ROUTER_NAME = "router"
HOST_NAMES = ("vehicle", "operator", "avatar")
INSTALL_DIR = Path("/etc/aerial-avatar/tls")
# Every router certificate is valid for loopback too: sim-host reaches the router on its own machine.
LOOPBACK_NAMES = ("localhost", "127.0.0.1", "::1")
_NAME_PATTERN = re.compile(r"^[a-z0-9][a-z0-9-]{0,62}$")

# Which machine each file goes to, in the two-machine layout (deploy/README.md).
MACHINE_OF = {ROUTER_NAME: "vehicle", "vehicle": "vehicle", "operator": "ground", "avatar": "ground"}


@dataclass(frozen=True, slots=True)
class IssuedFiles:
    certificate: Path
    private_key: Path


def certificate_path(directory: Path, name: str) -> Path:
    return directory / f"{name}.pem"


def key_path(directory: Path, name: str) -> Path:
    return directory / f"{name}-key.pem"


def check_name(name: str) -> str:
    if not _NAME_PATTERN.match(name) or name == CA_NAME:
        raise ValueError(
            f"certificate name '{name}' is not valid: 1 to 63 lower-case letters, digits or '-', not 'ca'"
        )
    return name


def _now() -> datetime.datetime:
    return datetime.datetime.now(datetime.UTC)


def _write_key(path: Path, key: ec.EllipticCurvePrivateKey) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.touch(mode=0o600, exist_ok=True)
    path.chmod(0o600)
    path.write_bytes(
        key.private_bytes(
            serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
        )
    )


def _write_certificate(path: Path, certificate: x509.Certificate) -> None:
    path.write_bytes(certificate.public_bytes(serialization.Encoding.PEM))


def create_ca(directory: Path, days: int = 3650, organisation: str = "aerial-avatar") -> IssuedFiles:
    """A new self-signed CA in directory/ca.pem and directory/ca-key.pem (keep the key offline)."""
    key = ec.generate_private_key(ec.SECP256R1())
    name = x509.Name(
        [
            x509.NameAttribute(NameOID.ORGANIZATION_NAME, organisation),
            x509.NameAttribute(NameOID.COMMON_NAME, f"{organisation} CA"),
        ]
    )
    now = _now()
    certificate = (
        x509.CertificateBuilder()
        .subject_name(name)
        .issuer_name(name)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))
        .not_valid_after(now + datetime.timedelta(days=days))
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(
            x509.KeyUsage(False, False, False, False, False, True, True, False, False), critical=True
        )
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
        .sign(key, hashes.SHA256())
    )
    files = IssuedFiles(certificate_path(directory, CA_NAME), key_path(directory, CA_NAME))
    _write_key(files.private_key, key)
    _write_certificate(files.certificate, certificate)
    return files


def _subject_alternative_names(names: Sequence[str]) -> list[x509.GeneralName]:
    out: list[x509.GeneralName] = []
    for name in dict.fromkeys(names):  # keep order, drop repeats
        try:
            out.append(x509.IPAddress(ipaddress.ip_address(name)))
        except ValueError:
            out.append(x509.DNSName(name))
    return out


def issue(directory: Path, name: str, server_names: Sequence[str] = (), days: int = 825) -> IssuedFiles:
    """Sign a certificate for `name` with the CA in `directory`; a router's also names where it listens.

    Host certificates are for TLS clients only; the router's serves TLS (and may connect to
    another router). Re-issuing overwrites the old pair: that is how a certificate is rotated.
    """
    check_name(name)
    ca_certificate = x509.load_pem_x509_certificate(certificate_path(directory, CA_NAME).read_bytes())
    ca_key = serialization.load_pem_private_key(key_path(directory, CA_NAME).read_bytes(), password=None)
    if not isinstance(ca_key, ec.EllipticCurvePrivateKey):
        raise ValueError(f"{key_path(directory, CA_NAME)} is not an EC key made by this tool")
    key = ec.generate_private_key(ec.SECP256R1())
    now = _now()
    usages = [ExtendedKeyUsageOID.CLIENT_AUTH]
    if name == ROUTER_NAME:
        usages.append(ExtendedKeyUsageOID.SERVER_AUTH)
    builder = (
        x509.CertificateBuilder()
        .subject_name(
            x509.Name(
                [
                    x509.NameAttribute(NameOID.ORGANIZATION_NAME, "aerial-avatar"),
                    x509.NameAttribute(NameOID.COMMON_NAME, name),
                ]
            )
        )
        .issuer_name(ca_certificate.subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))
        .not_valid_after(now + datetime.timedelta(days=days))
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(
            x509.KeyUsage(True, False, False, False, False, False, False, False, False), critical=True
        )
        .add_extension(x509.ExtendedKeyUsage(usages), critical=False)
        .add_extension(
            x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), critical=False
        )
    )
    alternative_names = [*server_names, *LOOPBACK_NAMES] if name == ROUTER_NAME else [name]
    builder = builder.add_extension(
        x509.SubjectAlternativeName(_subject_alternative_names(alternative_names)), critical=False
    )
    certificate = builder.sign(ca_key, hashes.SHA256())
    files = IssuedFiles(certificate_path(directory, name), key_path(directory, name))
    _write_key(files.private_key, key)
    _write_certificate(files.certificate, certificate)
    return files


def create_all(directory: Path, router_names: Sequence[str]) -> list[IssuedFiles]:
    """The CA, the router's certificate and one per host: everything the secure layout needs."""
    if certificate_path(directory, CA_NAME).exists():
        raise FileExistsError(
            f"{certificate_path(directory, CA_NAME)} exists: use 'issue NAME' to add or rotate a "
            "certificate, or choose another --dir for a new CA"
        )
    files = [create_ca(directory)]
    files.append(issue(directory, ROUTER_NAME, router_names))
    files.extend(issue(directory, name) for name in HOST_NAMES)
    return files


def where_to_copy(directory: Path, names: Sequence[str]) -> str:
    """Say which machine each file goes to (INSTALL_DIR there) and what never leaves this one."""
    lines = [f"copy to {INSTALL_DIR}/ on each machine (keys readable only by the service user):"]
    for machine in ("vehicle", "ground"):
        files = [certificate_path(directory, CA_NAME).name]
        for name in names:
            if MACHINE_OF.get(name, "ground") == machine:
                files += [certificate_path(directory, name).name, key_path(directory, name).name]
        lines.append(f"  {machine} machine: {' '.join(files)}")
    lines.append(f"keep {key_path(directory, CA_NAME)} offline: it signs new certificates, no host needs it")
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="aerial-avatar-certs", description=__doc__)
    parser.add_argument(
        "--dir", type=Path, default=Path("certs"), help="where the files are (default: certs)"
    )
    commands = parser.add_subparsers(dest="command", required=True)
    init = commands.add_parser(
        "init", help="create the CA and the router, vehicle, operator, avatar certificates"
    )
    issue_one = commands.add_parser(
        "issue", help="issue (or re-issue, to rotate) one certificate with the CA"
    )
    issue_one.add_argument("name", help="common name: router, vehicle, operator, avatar (or another)")
    for sub in (init, issue_one):
        sub.add_argument(
            "--router-address",
            action="append",
            default=[],
            metavar="NAME_OR_IP",
            help="a DNS name or IP address clients use to reach the router (repeatable)",
        )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.command == "init":
            if not args.router_address:
                print("give --router-address for the address clients dial (e.g. the vehicle's IP)")
                return 2
            names = [ROUTER_NAME, *HOST_NAMES]
            create_all(args.dir, args.router_address)
        else:
            names = [args.name]
            if args.name == ROUTER_NAME and not args.router_address:
                print("give --router-address for the router's certificate")
                return 2
            issue(args.dir, args.name, args.router_address)
    except (OSError, ValueError) as error:
        print(f"aerial-avatar-certs: {error}", file=sys.stderr)
        return 1
    print(
        f"wrote {', '.join(certificate_path(args.dir, n).name for n in names)} and their keys in {args.dir}"
    )
    print(where_to_copy(args.dir, names))
    return 0


def cli() -> None:
    sys.exit(main())


if __name__ == "__main__":
    cli()
