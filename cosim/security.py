"""A run's DDS Security: the security directory (``dmpc security init``) and the scenario's ``security:``.

:func:`init_security` makes what every participant of a secured run needs
(layout in :mod:`netem.dds_security`; docs/security.md): an identity CA and a
permissions CA (EC P-256, self-signed), one identity certificate per node
(simulator, agents, recorders, the medium relay, the launcher, read-only
observers), and the governance and permissions documents, S/MIME-signed by the
permissions CA the way ``openssl smime -sign -text`` does it (detached, text/plain).
The CA keys stay in ``DIR/ca/`` (mode 0600) so identities can be added later;
they never need to leave the machine that made the directory.

``security: {dir: DIR}`` in a scenario secures every participant of its run
(:func:`run_security`); without the plugins (the PyPI wheel) it is refused.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
from pathlib import Path
from typing import Iterable, Optional

from pydantic import BaseModel, ConfigDict, Field

from dmpc.errors import ConfigError, InputFileError

#: certificate subjects: CN = the node name (netem.topology.node_name), O = this
ORGANIZATION = "dmpc"


class SecuritySettings(BaseModel):
    """``security:`` of a scenario: authenticate, access-control and encrypt every participant."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    dir: str = Field(description="security directory made by `dmpc security init DIR --robots N`")


def node_names(robots: int, recorders: int = 1) -> list[str]:
    """Every node that may take part in a run of ``robots`` robots (netem.topology names)."""
    from netem.topology import AGENT, LAUNCHER, MEDIUM, RECORDER, SIM, node_name

    return ([node_name(SIM, 0)] + [node_name(AGENT, i) for i in range(robots)]
            + [node_name(RECORDER, i) for i in range(recorders)] + [node_name(MEDIUM, 0), node_name(LAUNCHER, 0)])


def run_nodes(s) -> list[str]:
    """The nodes of a launched run of scenario ``s``: simulator, agents, one recorder, the launcher,
    and the medium relay if the network is emulated (cosim.engines.dds)."""
    from netem.topology import MEDIUM

    return [n for n in node_names(s.n, 1) if n != MEDIUM or not s.network.is_ideal]


def subject(node: str) -> str:
    return f"CN={node},O={ORGANIZATION}"


def role_of(node: str) -> str:
    return node.rstrip("0123456789")


# -- keys, certificates, signatures ---------------------------------------------------------
def _name(common_name: str):
    from cryptography.x509 import Name, NameAttribute
    from cryptography.x509.oid import NameOID

    return Name([NameAttribute(NameOID.COMMON_NAME, common_name), NameAttribute(NameOID.ORGANIZATION_NAME,
                                                                                   ORGANIZATION)])


def _certificate(common_name: str, key, issuer_cert, issuer_key, days: int, ca: bool):
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes

    now = dt.datetime.now(dt.timezone.utc) - dt.timedelta(minutes=5)  # clocks of other hosts a little behind
    b = (x509.CertificateBuilder().subject_name(_name(common_name))
         .issuer_name(issuer_cert.subject if issuer_cert is not None else _name(common_name))
         .public_key(key.public_key()).serial_number(x509.random_serial_number())
         .not_valid_before(now).not_valid_after(now + dt.timedelta(days=days))
         .add_extension(x509.BasicConstraints(ca=ca, path_length=None), critical=True))
    if ca:
        b = b.add_extension(x509.KeyUsage(digital_signature=True, content_commitment=False, key_encipherment=False,
                                          data_encipherment=False, key_agreement=False, key_cert_sign=True,
                                          crl_sign=True, encipher_only=False, decipher_only=False), critical=True)
    return b.sign(issuer_key if issuer_key is not None else key, hashes.SHA256())


def _new_key():
    from cryptography.hazmat.primitives.asymmetric import ec

    return ec.generate_private_key(ec.SECP256R1())  # Cyclone's auth plugin: RSA-2048 or EC prime256v1


def _pem(obj) -> bytes:
    from cryptography.hazmat.primitives import serialization

    if hasattr(obj, "private_bytes"):
        return obj.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                 serialization.NoEncryption())
    return obj.public_bytes(serialization.Encoding.PEM)


def smime_sign(document: str, cert, key) -> bytes:
    """``document`` S/MIME-signed (detached, text/plain) as ``openssl smime -sign -text`` makes it."""
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.serialization import pkcs7

    return (pkcs7.PKCS7SignatureBuilder().set_data(document.encode()).add_signer(cert, key, hashes.SHA256())
            .sign(serialization.Encoding.SMIME, [pkcs7.PKCS7Options.DetachedSignature, pkcs7.PKCS7Options.Text]))


def _write(path: Path, data: bytes, private: bool = False) -> Path:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)
        if private:
            path.chmod(0o600)
    except OSError as err:
        raise InputFileError(f"security init: cannot write {path}: {err.strerror}") from None
    return path


# -- the directory ------------------------------------------------------------------------------
def init_security(directory: Path, robots: int, recorders: int = 1, observers: Iterable[str] = (),
                  days: int = 365, force: bool = False) -> list[Path]:
    """Make a security directory for runs of ``robots`` robots; returns the files written.

    ``observers``: extra identities that may read every topic and write none (e.g. a monitor)."""
    from netem.dds_security import ROLE_PUBLISHES, Grant, governance_xml, permissions_xml

    directory = Path(directory)
    if not 1 <= robots <= 100 or recorders < 0 or days < 1:
        raise ConfigError(f"security init: --robots {robots} (1..100), --recorders {recorders} (≥ 0), "
                          f"--days {days} (≥ 1)")
    observers = list(observers)
    bad = [o for o in observers if not o.isidentifier() or o in node_names(robots, recorders)]
    if bad:
        raise ConfigError(f"security init: observer name {bad[0]!r} must be a plain name, not a node of the run")
    if directory.exists() and (not directory.is_dir() or (any(directory.iterdir()) and not force)):
        raise ConfigError(f"security init: {directory} exists and is not an empty directory (--force replaces "
                          "the identities and documents in it)")
    written = []
    cas = {}
    for which in ("identity", "permissions"):
        key = _new_key()
        cas[which] = cert = _certificate(f"dmpc {which} CA", key, None, None, days, ca=True)
        written.append(_write(directory / f"{which}_ca.pem", _pem(cert)))
        written.append(_write(directory / "ca" / f"{which}_ca.key.pem", _pem(key), private=True))
        cas[which + "_key"] = key
    grants = []
    roles = [(n, role_of(n)) for n in node_names(robots, recorders)] + [(o, "observer") for o in observers]
    for node, role in roles:
        key = _new_key()
        cert = _certificate(node, key, cas["identity"], cas["identity_key"], days, ca=False)
        written.append(_write(directory / "identities" / f"{node}.pem", _pem(cert)))
        written.append(_write(directory / "identities" / f"{node}.key.pem", _pem(key), private=True))
        grants.append(Grant(subject(node), ROLE_PUBLISHES[role]))
    start = dt.datetime.now(dt.timezone.utc) - dt.timedelta(minutes=5)
    stamp = "%Y-%m-%dT%H:%M:%S"
    docs = {"governance": governance_xml(),
            "permissions": permissions_xml(grants, start.strftime(stamp),
                                           (start + dt.timedelta(days=days)).strftime(stamp))}
    for name, text in docs.items():
        written.append(_write(directory / f"{name}.xml", text.encode()))
        written.append(_write(directory / f"{name}.p7s", smime_sign(text, cas["permissions"],
                                                                      cas["permissions_key"])))
    return written


# -- a scenario's security --------------------------------------------------------------------
def run_security(settings: Optional[SecuritySettings], nodes: Iterable[str] = ()):
    """The :class:`netem.dds_security.DdsSecurity` of ``security:`` (None without it), with every file
    of ``nodes`` checked; refused (:class:`netem.dds_security.SecurityUnavailable`) without the plugins."""
    from netem.dds_security import DdsSecurity, require_plugins

    if settings is None:
        return None
    sec = DdsSecurity(Path(settings.dir), require_plugins())
    for node in nodes:
        sec.check(node)
    return sec


def secured(network, settings: Optional[SecuritySettings], nodes: Iterable[str] = ()):
    """``network`` (a :class:`netem.ddsconfig.DdsNetwork`) with the run's security, if it has any."""
    sec = run_security(settings, nodes)
    return network if sec is None else dataclasses.replace(network, security=sec)
