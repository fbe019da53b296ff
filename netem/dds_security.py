"""DDS Security for the participants of a run: the documents and the ``<Security>`` block.

OMG DDS Security 1.1 with Cyclone's builtin plugins (docs/security.md):
authentication (``libdds_security_auth``: X.509 identities issued by the run's
identity CA), access control (``libdds_security_ac``: a governance document
saying what is protected, a permissions document saying who may publish and
subscribe what, both S/MIME-signed by the permissions CA) and cryptography
(``libdds_security_crypto``: AES-GCM on discovery, liveliness and data).

A security directory (made by ``dmpc security init``, :mod:`cosim.security`)::

    identity_ca.pem  permissions_ca.pem  governance.p7s  permissions.p7s
    identities/<node>.pem  identities/<node>.key.pem     (sim, agent0.., recorder0.., medium, launcher)

Every participant of a secured run reads the same CA certificates and signed
documents; only its identity (certificate and key, named by its node name)
differs. :class:`DdsSecurity` turns that into the ``<Security>`` element of the
participant's Cyclone configuration (:mod:`netem.ddsconfig`).

The PyPI ``cyclonedds`` wheel carries no security plugins; :func:`plugin_dir`
finds the plugins of the Cyclone C library the binding actually loaded (they
only load into the libddsc of their own build), and :func:`require_plugins`
refuses to go on without them: a secured run never falls back to an open network.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Optional
from xml.sax.saxutils import escape

from dmpc.errors import ConfigError

#: the builtin plugins: (library stem, init function, finalize function), Cyclone's names
PLUGINS = {
    "Authentication": ("dds_security_auth", "init_authentication", "finalize_authentication"),
    "AccessControl": ("dds_security_ac", "init_access_control", "finalize_access_control"),
    "Cryptographic": ("dds_security_crypto", "init_crypto", "finalize_crypto"),
}
#: where Debian's libddsc0debian puts them, relative to the directory of libddsc (/usr/lib/<triplet>)
_DEBIAN_SUBDIR = "libddsc0debian"
#: the domain ids the documents cover: Cyclone 0.10's access-control parser refuses ids above 230
#: (access_control_parser.c); DomainLease hands out 100..229
DOMAIN_RANGE = (0, 230)
#: the partitions of every run (netem.dds.run_partition: dmpc-<run>, .tx, .rx.<node>)
PARTITIONS = ("dmpc", "dmpc-*")

#: DDS topic names (netem.dds_types.TOPICS), kept here so this module needs no cyclonedds import
TOPIC = {t: f"dmpc_{t}" for t in ("pose", "candidate", "input", "ready", "control", "report")}
_ALL = tuple(TOPIC)


class SecurityUnavailable(ConfigError):
    """DDS Security was asked for, but the cyclonedds build in use has no security plugins."""


class SecurityFilesError(ConfigError):
    """A security directory lacks a file a participant needs (names the file)."""


# -- the plugins ----------------------------------------------------------------------------------
def loaded_library() -> Optional[Path]:
    """The Cyclone C library the cyclonedds binding loads (None if it cannot say)."""
    try:
        from cyclonedds.__library__ import library_path
    except ImportError:  # pragma: no cover - a binding without the module
        return None
    return Path(os.path.realpath(library_path)) if library_path else None


def plugin_dir(library: Optional[Path] = None) -> Optional[Path]:
    """The directory holding all three security plugins of ``library`` (default: the loaded one)."""
    library = library or loaded_library()
    if library is None:
        return None
    for d in (library.parent, library.parent / _DEBIAN_SUBDIR):
        if all((d / f"lib{stem}.so").is_file() for stem, _, _ in PLUGINS.values()):
            return d
    return None


def require_plugins() -> Path:
    """The plugin directory, or :class:`SecurityUnavailable` saying how to get the secure build."""
    found = plugin_dir()
    if found is not None:
        return found
    lib = loaded_library()
    raise SecurityUnavailable(
        f"security: the cyclonedds build in use ({lib or 'unknown libddsc'}) has no DDS Security plugins "
        "(libdds_security_auth.so, _ac.so, _crypto.so); the PyPI wheel ships none. Build the secure "
        "environment with `make deb-env` (Debian's libddsc0debian and the binding built from source, "
        "docs/security.md) and run dmpc from .venv-deb/bin. The run was not started: it never falls back "
        "to an unauthenticated network.")


# -- one participant's configuration ----------------------------------------------------------
@dataclass(frozen=True)
class DdsSecurity:
    """A security directory (absolute) and the plugins: what every participant of a secured run loads."""

    dir: Path
    plugins: Path

    def identity(self, node: str) -> tuple[Path, Path]:
        """(certificate, private key) of node ``node``."""
        return self.dir / "identities" / f"{node}.pem", self.dir / "identities" / f"{node}.key.pem"

    def files(self, node: str) -> dict[str, Path]:
        cert, key = self.identity(node)
        return {"IdentityCA": self.dir / "identity_ca.pem", "IdentityCertificate": cert, "PrivateKey": key,
                "PermissionsCA": self.dir / "permissions_ca.pem", "Governance": self.dir / "governance.p7s",
                "Permissions": self.dir / "permissions.p7s"}

    def check(self, node: str) -> None:
        """Every file ``node`` needs is there (else :class:`SecurityFilesError` naming it)."""
        for what, path in self.files(node).items():
            if not path.is_file():
                raise SecurityFilesError(f"security.dir: {what} of {node} missing: {path} (make the directory "
                                         f"with `dmpc security init {self.dir} --robots N`)")

    def xml(self, node: str) -> str:
        """The ``<Security>`` element of ``node``'s participant (inside ``<Domain>``)."""
        f = {k: "file:" + escape(str(v)) for k, v in self.files(node).items()}

        def lib(kind: str) -> str:
            stem, init, fini = PLUGINS[kind]
            path = escape(str(self.plugins / f"lib{stem}.so"))
            return f'<Library path="{path}" initFunction="{init}" finalizeFunction="{fini}"/>'

        return f"""    <Security>
      <Authentication>
        {lib("Authentication")}
        <IdentityCA>{f["IdentityCA"]}</IdentityCA>
        <IdentityCertificate>{f["IdentityCertificate"]}</IdentityCertificate>
        <PrivateKey>{f["PrivateKey"]}</PrivateKey>
      </Authentication>
      <AccessControl>
        {lib("AccessControl")}
        <PermissionsCA>{f["PermissionsCA"]}</PermissionsCA>
        <Governance>{f["Governance"]}</Governance>
        <Permissions>{f["Permissions"]}</Permissions>
      </AccessControl>
      <Cryptographic>
        {lib("Cryptographic")}
      </Cryptographic>
    </Security>
"""


# -- the documents ----------------------------------------------------------------------------
def governance_xml() -> str:
    """Governance (DDS Security 1.1 §9.4.1.2): no unauthenticated participant, join access control,
    discovery, liveliness and every topic's data and metadata encrypted, read and write access controlled."""
    lo, hi = DOMAIN_RANGE
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
     xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_governance.xsd">
  <domain_access_rules>
    <domain_rule>
      <domains><id_range><min>{lo}</min><max>{hi}</max></id_range></domains>
      <allow_unauthenticated_participants>false</allow_unauthenticated_participants>
      <enable_join_access_control>true</enable_join_access_control>
      <discovery_protection_kind>ENCRYPT</discovery_protection_kind>
      <liveliness_protection_kind>ENCRYPT</liveliness_protection_kind>
      <rtps_protection_kind>NONE</rtps_protection_kind>
      <topic_access_rules>
        <topic_rule>
          <topic_expression>*</topic_expression>
          <enable_discovery_protection>true</enable_discovery_protection>
          <enable_liveliness_protection>true</enable_liveliness_protection>
          <enable_read_access_control>true</enable_read_access_control>
          <enable_write_access_control>true</enable_write_access_control>
          <metadata_protection_kind>ENCRYPT</metadata_protection_kind>
          <data_protection_kind>ENCRYPT</data_protection_kind>
        </topic_rule>
      </topic_access_rules>
    </domain_rule>
  </domain_access_rules>
</dds>
"""


@dataclass(frozen=True)
class Grant:
    """What one identity may do: publish and subscribe these topics (keys of :data:`TOPIC`)."""

    subject: str  # the certificate's subject, e.g. "CN=agent0,O=dmpc"
    publish: tuple[str, ...]
    subscribe: tuple[str, ...] = _ALL


#: what each role publishes (every node publishes its READY and its final report)
ROLE_PUBLISHES = {
    "sim": ("pose", "control", "ready", "report"),
    "agent": ("candidate", "input", "ready", "report"),
    "recorder": ("ready", "report"),
    "medium": ("pose", "candidate", "input", "ready", "report"),  # the relay passes data on
    "launcher": ("control", "ready", "report"),
    "observer": (),  # reads everything, writes nothing (e.g. a monitoring tool)
}


def _criteria(topics: Iterable[str]) -> str:
    names = "".join(f"<topic>{TOPIC[t]}</topic>" for t in topics)
    parts = "".join(f"<partition>{p}</partition>" for p in PARTITIONS)
    return f"<topics>{names}</topics><partitions>{parts}</partitions>"


def permissions_xml(grants: Iterable[Grant], not_before: str, not_after: str) -> str:
    """Permissions (DDS Security 1.1 §9.4.1.3): one grant per identity, everything else denied.
    ``not_before``/``not_after``: ISO 8601 UTC (``2026-01-01T00:00:00``)."""
    lo, hi = DOMAIN_RANGE
    blocks = []
    for g in grants:
        allow = []
        if g.publish:
            allow.append(f"<publish>{_criteria(g.publish)}</publish>")
        if g.subscribe:
            allow.append(f"<subscribe>{_criteria(g.subscribe)}</subscribe>")
        rule = (f"<allow_rule><domains><id_range><min>{lo}</min><max>{hi}</max></id_range></domains>"
                + "".join(allow) + "</allow_rule>") if allow else ""
        blocks.append(f"""    <grant name="{escape(g.subject)}">
      <subject_name>{escape(g.subject)}</subject_name>
      <validity><not_before>{not_before}</not_before><not_after>{not_after}</not_after></validity>
      {rule}
      <default>DENY</default>
    </grant>""")
    body = "\n".join(blocks)
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
     xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_permissions.xsd">
  <permissions>
{body}
  </permissions>
</dds>
"""
