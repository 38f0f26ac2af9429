"""`aerial-avatar-certs`: a private CA, one TLS certificate per role of each vehicle, and the secure
layout's Zenoh configs (the router's access-control policy for the fleet).

The certificate's common name is the host's identity in the router's policy (deploy/secure.py):
`vehicle`, `operator`, `avatar`, `monitor`, followed by `@NAMESPACE` for a vehicle with a namespace
(its files then go in DIR/NAMESPACE/); the router's certificate also carries the names and
addresses clients dial, which TLS checks on every connection.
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

from deploy import secure

CA_NAME = "ca"
ROUTER_NAME = secure.ROUTER
HOST_NAMES = secure.ROLES
HOST_CERTIFICATE_DAYS = 825
CA_DAYS = 3650
# Every router certificate is valid for loopback too: sim-host reaches the router on its own machine.
LOOPBACK_NAMES = ("localhost", "127.0.0.1", "::1")
_NAME_PATTERN = re.compile(r"^[a-z0-9][a-z0-9-]{0,62}$")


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


def new_certificate(
    subject: x509.Name,
    issuer: x509.Name,
    key: ec.EllipticCurvePrivateKey,
    days: int,
    start: datetime.datetime | None = None,
) -> x509.CertificateBuilder:
    """A certificate for `key` valid `days` from `start` (default: 5 minutes ago, for clock skew), a
    new serial number, no extensions yet."""
    start = start or _now() - datetime.timedelta(minutes=5)
    return (
        x509.CertificateBuilder()
        .subject_name(subject)
        .issuer_name(issuer)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(start)
        .not_valid_after(start + datetime.timedelta(days=days))
    )


def write_pair(files: IssuedFiles, key: ec.EllipticCurvePrivateKey, certificate: x509.Certificate) -> None:
    """The private key (owner-only, 0600, before any byte is written) and the certificate, as PEM."""
    files.private_key.parent.mkdir(parents=True, exist_ok=True)
    files.private_key.touch(mode=0o600, exist_ok=True)
    files.private_key.chmod(0o600)
    files.private_key.write_bytes(
        key.private_bytes(
            serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
        )
    )
    files.certificate.write_bytes(certificate.public_bytes(serialization.Encoding.PEM))


def subject_alternative_names(names: Sequence[str]) -> x509.SubjectAlternativeName:
    """The names and addresses a certificate is valid for (an IP address where one parses), in order."""
    out: list[x509.GeneralName] = []
    for name in dict.fromkeys(names):  # keep order, drop repeats
        try:
            out.append(x509.IPAddress(ipaddress.ip_address(name)))
        except ValueError:
            out.append(x509.DNSName(name))
    return x509.SubjectAlternativeName(out)


def create_ca(directory: Path, days: int = CA_DAYS, organisation: str = "aerial-avatar") -> IssuedFiles:
    """A new self-signed CA in directory/ca.pem and directory/ca-key.pem (keep the key offline)."""
    key = ec.generate_private_key(ec.SECP256R1())
    name = x509.Name(
        [
            x509.NameAttribute(NameOID.ORGANIZATION_NAME, organisation),
            x509.NameAttribute(NameOID.COMMON_NAME, f"{organisation} CA"),
        ]
    )
    certificate = (
        new_certificate(name, name, key, days)
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(
            x509.KeyUsage(False, False, False, False, False, True, True, False, False), critical=True
        )
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
        .sign(key, hashes.SHA256())
    )
    files = IssuedFiles(certificate_path(directory, CA_NAME), key_path(directory, CA_NAME))
    write_pair(files, key, certificate)
    return files


def _load_ca(directory: Path) -> tuple[x509.Certificate, ec.EllipticCurvePrivateKey]:
    """The CA's certificate and key in `directory`, as `create_ca` wrote them."""
    ca_certificate = x509.load_pem_x509_certificate(certificate_path(directory, CA_NAME).read_bytes())
    ca_key = serialization.load_pem_private_key(key_path(directory, CA_NAME).read_bytes(), password=None)
    if not isinstance(ca_key, ec.EllipticCurvePrivateKey):
        raise ValueError(f"{key_path(directory, CA_NAME)} is not an EC key made by this tool")
    return ca_certificate, ca_key


def _host_extensions(
    builder: x509.CertificateBuilder, ca_key: ec.EllipticCurvePrivateKey, usages: list[x509.ObjectIdentifier]
) -> x509.CertificateBuilder:
    """A host certificate's extensions: not a CA, for signatures, these usages, signed by the CA."""
    return (
        builder.add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(
            x509.KeyUsage(True, False, False, False, False, False, False, False, False), critical=True
        )
        .add_extension(x509.ExtendedKeyUsage(usages), critical=False)
        .add_extension(
            x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), critical=False
        )
    )


def issue(
    directory: Path,
    name: str,
    server_names: Sequence[str] = (),
    days: int = HOST_CERTIFICATE_DAYS,
    namespace: str = "",
    valid_from: datetime.datetime | None = None,
) -> IssuedFiles:
    """Sign a certificate for `name` with the CA in `directory`; a router's also names where it listens.

    With a namespace, the certificate is `name` of that vehicle only (common name NAME@NAMESPACE, files
    in directory/NAMESPACE/). Host certificates are for TLS clients only; the router's serves TLS (and
    may connect to another router). Re-issuing overwrites the old pair: that is how a certificate is
    rotated. valid_from: when it starts to be valid (default: 5 minutes ago, for clock skew).
    """
    check_name(name)
    secure.Fleet.of([namespace])  # a valid namespace
    if name == ROUTER_NAME and namespace:
        raise ValueError("the router serves the whole fleet: issue it without --vehicle")
    ca_certificate, ca_key = _load_ca(directory)
    key = ec.generate_private_key(ec.SECP256R1())
    usages = [ExtendedKeyUsageOID.CLIENT_AUTH]
    if name == ROUTER_NAME:
        usages.append(ExtendedKeyUsageOID.SERVER_AUTH)
    subject = x509.Name(
        [
            x509.NameAttribute(NameOID.ORGANIZATION_NAME, "aerial-avatar"),
            x509.NameAttribute(NameOID.COMMON_NAME, secure.common_name(name, namespace)),
        ]
    )
    builder = new_certificate(subject, ca_certificate.subject, key, days, valid_from)
    builder = _host_extensions(builder, ca_key, usages)
    if name == ROUTER_NAME:  # a client's names are checked by no one: its common name is its identity
        alternative_names = subject_alternative_names([*server_names, *LOOPBACK_NAMES])
        builder = builder.add_extension(alternative_names, critical=False)
    certificate = builder.sign(ca_key, hashes.SHA256())
    out = secure.vehicle_dir(directory, namespace)
    files = IssuedFiles(certificate_path(out, name), key_path(out, name))
    write_pair(files, key, certificate)
    return files


SINGLE_VEHICLE = secure.Fleet()


def create_all(
    directory: Path, router_names: Sequence[str], fleet: secure.Fleet = SINGLE_VEHICLE
) -> list[IssuedFiles]:
    """The CA, the router's certificate and one per role of every vehicle: all the secure layout needs."""
    if certificate_path(directory, CA_NAME).exists():
        raise FileExistsError(
            f"{certificate_path(directory, CA_NAME)} exists: use 'issue NAME' to add or rotate a "
            "certificate, or choose another --dir for a new CA"
        )
    files = [create_ca(directory)]
    files.append(issue(directory, ROUTER_NAME, router_names))
    for namespace in fleet.namespaces:
        files.extend(issue(directory, name, namespace=namespace) for name in HOST_NAMES)
    return files


def _machine(namespace: str, name: str, fleet_wide_router: bool) -> str:
    """Which machine a file goes to (deploy/README.md): the router's and the sim's to the vehicle."""
    if name == ROUTER_NAME:
        return "router machine" if fleet_wide_router else "vehicle machine"
    where = "vehicle machine" if name == "vehicle" else "ground machine"
    return f"{where} of {namespace}" if namespace else where


def where_to_copy(directory: Path, issued: Sequence[IssuedFiles]) -> str:
    """Say which machine each file goes to (secure.INSTALLED_TLS_DIR there) and what never leaves this one."""
    relative = [(f.certificate.relative_to(directory), f.private_key.relative_to(directory)) for f in issued]
    namespaces = {str(certificate.parent) for certificate, _ in relative} - {"."}
    machines: dict[str, list[str]] = {}
    for certificate, key in relative:
        if certificate.stem == CA_NAME:
            continue
        namespace = "" if str(certificate.parent) == "." else str(certificate.parent)
        machine = _machine(namespace, certificate.stem, bool(namespaces))
        files = machines.setdefault(machine, [f"{CA_NAME}.pem"])
        files += [str(certificate), str(key)]
    where = f"{secure.INSTALLED_TLS_DIR}/ on each machine, subdirectories kept"
    lines = [f"copy to {where} (keys readable by the service user only):"]
    lines += [f"  {machine}: {' '.join(files)}" for machine, files in machines.items()]
    lines.append(f"keep {key_path(directory, CA_NAME)} offline: it signs new certificates, no host needs it")
    return "\n".join(lines)


def _add_vehicle_argument(parser: argparse.ArgumentParser, repeatable: bool) -> None:
    parser.add_argument(
        "--vehicle",
        action="append" if repeatable else "store",
        default=[] if repeatable else "",
        metavar="NAMESPACE",
        help="a vehicle of the fleet, by the --namespace its hosts use"
        + (" (repeatable; default: one vehicle without a namespace)" if repeatable else ""),
    )


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="aerial-avatar-certs", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--dir", type=Path, default=Path("certs"), help="where the certificates are (default: certs)"
    )
    commands = parser.add_subparsers(dest="command", required=True)
    init = commands.add_parser(
        "init",
        help="create the CA, the router's certificate and every vehicle's vehicle, operator, "
        "avatar and monitor certificates",
    )
    _add_vehicle_argument(init, repeatable=True)
    issue_one = commands.add_parser("issue", help="issue (or re-issue, to rotate) a certificate with the CA")
    issue_one.add_argument("name", help=f"router, or a role: {', '.join(HOST_NAMES)} (or another name)")
    _add_vehicle_argument(issue_one, repeatable=False)
    for sub in (init, issue_one):
        sub.add_argument(
            "--router-address",
            action="append",
            default=[],
            metavar="NAME_OR_IP",
            help="a DNS name or IP address clients use to reach the router (repeatable)",
        )
    _add_configs_parser(commands)
    return parser


def _add_configs_parser(commands: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    configs = commands.add_parser(
        "configs",
        help="write the secure layout's Zenoh configs for the fleet: the router's (with the access-control "
        "policy) in OUT, each vehicle's host configs in OUT/NAMESPACE/",
    )
    configs.add_argument("--out", type=Path, required=True, help="where to write the configs")
    _add_vehicle_argument(configs, repeatable=True)
    configs.add_argument(
        "--tls-dir",
        type=Path,
        default=None,
        help="where the hosts will read the certificates (default: --dir, whose certificates must exist; "
        f"the shipped configs use {secure.INSTALLED_TLS_DIR})",
    )
    configs.add_argument(
        "--port", type=int, default=secure.PORT, help="the router's TLS port (default: %(default)s)"
    )
    configs.add_argument(
        "--listen-address",
        default=secure.LISTEN_ADDRESS,
        help="the address the router listens on (default: %(default)s; 127.0.0.1 on one machine)",
    )
    configs.add_argument(
        "--router-address",
        default=secure.GROUND_DIALS,
        metavar="NAME_OR_IP",
        help="what the ground hosts dial: one of the router certificate's --router-address "
        "(default: %(default)s)",
    )


def _missing_certificates(directory: Path, fleet: secure.Fleet) -> list[str]:
    names = [(namespace, role) for namespace in fleet.namespaces for role in HOST_NAMES]
    paths = [certificate_path(directory, CA_NAME), certificate_path(directory, ROUTER_NAME)]
    paths += [certificate_path(secure.vehicle_dir(directory, ns), role) for ns, role in names]
    return [str(path) for path in paths if not path.is_file()]


def write_configs(args: argparse.Namespace) -> int:
    fleet = secure.Fleet.of(args.vehicle)
    network = secure.Network(args.port, args.listen_address, args.router_address)
    tls_dir = args.tls_dir
    if tls_dir is None:
        missing = _missing_certificates(args.dir, fleet)
        if missing:
            print(
                f"aerial-avatar-certs: no certificate {', '.join(missing)}: make them first "
                "(init, with the same --vehicle list), or give --tls-dir",
                file=sys.stderr,
            )
            return 1
        tls_dir = args.dir.resolve()
    written = secure.write_configs(args.out, fleet, tls_dir, network)
    print(f"wrote {written.router}, reading certificates from {tls_dir}")
    for namespace, files in written.hosts.items():
        flag = f" (with --namespace {namespace})" if namespace else ""
        print(f"  {' '.join(str(path) for path in files.values())}{flag}")
    return 0


def run(args: argparse.Namespace) -> int:
    if args.command == "configs":
        return write_configs(args)
    if args.command == "init":
        if not args.router_address:
            print("give --router-address for the address clients dial (e.g. the vehicle's IP)")
            return 2
        issued = create_all(args.dir, args.router_address, secure.Fleet.of(args.vehicle))
    else:
        if args.name == ROUTER_NAME and not args.router_address:
            print("give --router-address for the router's certificate")
            return 2
        issued = [issue(args.dir, args.name, args.router_address, namespace=args.vehicle)]
    names = ", ".join(str(f.certificate.relative_to(args.dir)) for f in issued)
    print(f"wrote {names} and their keys in {args.dir}")
    print(where_to_copy(args.dir, issued))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return run(args)
    except (OSError, ValueError) as error:
        print(f"aerial-avatar-certs: {error}", file=sys.stderr)
        return 1


def cli() -> None:
    sys.exit(main())


if __name__ == "__main__":
    cli()
