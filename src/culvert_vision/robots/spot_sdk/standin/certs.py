"""Certificates for the stand-in robot, generated when it starts (``cryptography``).

The SDK checks the server's certificate against the *authority* of each service (names such as
``api.spot.robot``, ``auth.spot.robot``, ``id.spot.robot``), not against the address it dials,
so the server certificate carries ``*.spot.robot`` and those names; a CA of its own signs it,
and the client trusts that CA through ``cert_resource_glob`` (``--ca``), as for a robot whose
certificate is not Boston Dynamics' shipped one.
"""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass
from pathlib import Path

#: The authorities bosdyn-client dials (its bootstrap authorities and our directory's).
AUTHORITIES = ("*.spot.robot", "api.spot.robot", "auth.spot.robot", "id.spot.robot")


@dataclass(frozen=True)
class StandinCertificates:
    ca_path: Path
    cert_pem: bytes
    key_pem: bytes


def generate_certificates(out_dir: Path, *, valid_days: int = 7) -> StandinCertificates:
    """A CA and a server certificate for :data:`AUTHORITIES`; writes ``ca.pem`` (only the CA's
    certificate: the keys stay in memory) into ``out_dir`` and returns its path."""
    try:
        from cryptography import x509
        from cryptography.hazmat.primitives import hashes, serialization
        from cryptography.hazmat.primitives.asymmetric import ec
        from cryptography.x509.oid import NameOID
    except ImportError as exc:
        from culvert_vision.errors import MissingExtraError

        raise MissingExtraError("spot", "the Spot stand-in", exc.name) from exc

    now = dt.datetime.now(dt.UTC)
    start, end = now - dt.timedelta(minutes=5), now + dt.timedelta(days=valid_days)
    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_name = x509.Name(
        [x509.NameAttribute(NameOID.COMMON_NAME, "culvert-vision Spot stand-in CA")]
    )
    ca_cert = (
        x509.CertificateBuilder()
        .subject_name(ca_name)
        .issuer_name(ca_name)
        .public_key(ca_key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(start)
        .not_valid_after(end)
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(
            x509.KeyUsage(
                digital_signature=True,
                key_cert_sign=True,
                crl_sign=True,
                content_commitment=False,
                key_encipherment=False,
                data_encipherment=False,
                key_agreement=False,
                encipher_only=False,
                decipher_only=False,
            ),
            critical=True,
        )
        .sign(ca_key, hashes.SHA256())
    )
    key = ec.generate_private_key(ec.SECP256R1())
    cert = (
        x509.CertificateBuilder()
        .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "api.spot.robot")]))
        .issuer_name(ca_name)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(start)
        .not_valid_after(end)
        .add_extension(
            x509.SubjectAlternativeName([x509.DNSName(a) for a in AUTHORITIES]), critical=False
        )
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(
            x509.ExtendedKeyUsage([x509.oid.ExtendedKeyUsageOID.SERVER_AUTH]), critical=False
        )
        .sign(ca_key, hashes.SHA256())
    )
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    ca_path = out_dir / "ca.pem"
    ca_path.write_bytes(ca_cert.public_bytes(serialization.Encoding.PEM))
    return StandinCertificates(
        ca_path=ca_path,
        cert_pem=cert.public_bytes(serialization.Encoding.PEM),
        key_pem=key.private_bytes(
            serialization.Encoding.PEM,
            serialization.PrivateFormat.PKCS8,
            serialization.NoEncryption(),
        ),
    )
