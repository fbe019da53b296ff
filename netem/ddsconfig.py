"""Cyclone DDS configuration, generated in code: never Cyclone's default configuration.

Cyclone's default picks a non-loopback interface and multicasts (docs/toolchain.md), so
every participant of this project gets an explicit configuration passed as XML
to ``Domain(id, xml)``:

- :meth:`DdsNetwork.loopback` (local runs, tests, benchmarks): interface ``lo``,
  multicast off, the only peer 127.0.0.1; unicast discovery probes the ports of
  participant indices 0..``max_participants``-1 on that peer.
- :meth:`DdsNetwork.peers` (real robots, e.g. Raspberry Pis on Wi-Fi): a named
  interface and the explicit list of the other hosts, multicast off.

Both set the participant lease and the writers' flow-control watermark
(:data:`PARTICIPANT_LEASE_S`, :data:`WHC_HIGH`): a killed reader must never make a
live writer's reliable write time out (``netem.dds_types.WRITE_BLOCKING``); and how
long deleting a writer lingers (:data:`WRITER_LINGER`). This module is the one
place that writes Cyclone's configuration.

With ``security`` (a :class:`netem.dds_security.DdsSecurity`) the document also
holds the participant's ``<Security>`` element: its identity is named by the node
(:meth:`DdsNetwork.xml` takes the node name).

Each run uses its own domain id (:class:`DomainLease` hands out a free one on
this host) and its own partition, so runs never see each other's samples.
"""

from __future__ import annotations

import fcntl
import ipaddress
import os
import random
import re
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Optional

from dmpc.errors import ConfigError

if TYPE_CHECKING:
    from netem.dds_security import DdsSecurity

#: Cyclone's default port mapping allows domain ids 0..232
MAX_DOMAIN_ID = 232
_IFACE = re.compile(r"^[A-Za-z0-9_.:-]{1,15}$")
_HOST = re.compile(r"^[A-Za-z0-9]([A-Za-z0-9.-]{0,251}[A-Za-z0-9])?$")


#: a participant that sent nothing for this long is dropped with its readers and writers (Cyclone's
#: default is 10 s): a process frozen for 10 s (SIGSTOP, a starved host; tests/test_faults.py) must stay
#: matched, so what it missed is repaired when it resumes -- dropped at 10 s, its last report never came.
#: The price: a killed reader looks matched for this long, acknowledging nothing
PARTICIPANT_LEASE_S = 30.0
#: flow-control watermark of every writer's history (Cyclone's defaults: 30 kB at first, adapting up
#: to 500 kB): a writer whose unacknowledged bytes reach it blocks until the readers catch up. At 30 kB a
#: killed reader blocked its writers within a second and for the rest of its lease: a live agent failed
#: "writing a candidate sample: DDS_RETCODE_TIMEOUT" after its peer was killed and restarted, another
#: "writing a input sample" after the recorder was killed (both seen, tests/test_faults.py). 32 MB holds
#: a lease of samples to a dead reader (lockstep N = 2 beside a dead recorder: ~1500 samples/s of
#: ~200 B, 9 MB in 30 s), so the formation does not even stall; and should it fill, the block ends when
#: the lease drops the dead reader, before the write bound (netem.dds_types.WRITE_BLOCKING_S)
WHC_HIGH = "32 MB"
#: how long deleting a writer waits for unacknowledged samples. ``netem.dds.Node.flush`` has already waited
#: for every reader that is alive; Cyclone's default of 1 s per writer only waits for dead ones (measured:
#: 2 s to delete an agent whose simulator died)
WRITER_LINGER = "50 ms"


class DdsConfigError(ConfigError):
    """A DDS network setting is invalid (names the setting and the value)."""


@dataclass(frozen=True)
class DdsNetwork:
    """Where the participants of a run talk to each other."""

    interface: str = "lo"
    peers: tuple[str, ...] = ("127.0.0.1",)
    #: participants per host (sim + agents + recorder + launcher + outside readers)
    max_participants: int = 16
    #: DDS Security of every participant (None: an open network)
    security: Optional["DdsSecurity"] = None

    def __post_init__(self) -> None:
        if not _IFACE.match(self.interface):
            raise DdsConfigError(f"dds interface: {self.interface!r} is not a network interface name")
        if not self.peers:
            raise DdsConfigError("dds peers: at least one peer address is needed (multicast is off)")
        for peer in self.peers:
            try:
                ipaddress.ip_address(peer)
            except ValueError:
                if not _HOST.match(peer):
                    raise DdsConfigError(f"dds peer: {peer!r} is neither an IP address nor a host name") from None
        if not 1 <= self.max_participants <= 100:
            raise DdsConfigError(f"dds max_participants: {self.max_participants} not in 1..100")

    @classmethod
    def loopback(cls, max_participants: int = 16) -> "DdsNetwork":
        return cls("lo", ("127.0.0.1",), max_participants)

    @classmethod
    def on_interface(cls, interface: str, peers: list[str], max_participants: int = 16) -> "DdsNetwork":
        return cls(interface, tuple(peers), max_participants)

    @property
    def is_loopback(self) -> bool:
        return self.interface == "lo"

    def xml(self, node: str = "") -> str:
        """The Cyclone configuration document of node ``node``'s participant."""
        security = ""
        if self.security is not None:
            if not node:
                raise DdsConfigError("dds security: a secured participant needs its node name (its identity)")
            self.security.check(node)
            security = self.security.xml(node)
        peers = "\n".join(f'        <Peer address="{p}"/>' for p in self.peers)
        return f"""<CycloneDDS>
  <Domain Id="any">
    <General>
      <Interfaces>
        <NetworkInterface name="{self.interface}"/>
      </Interfaces>
      <AllowMulticast>false</AllowMulticast>
    </General>
    <Discovery>
      <ParticipantIndex>auto</ParticipantIndex>
      <MaxAutoParticipantIndex>{self.max_participants - 1}</MaxAutoParticipantIndex>
      <LeaseDuration>{PARTICIPANT_LEASE_S:g} s</LeaseDuration>
      <Peers>
{peers}
      </Peers>
    </Discovery>
    <Internal>
      <WriterLingerDuration>{WRITER_LINGER}</WriterLingerDuration>
      <Watermarks>
        <WhcHighInit>{WHC_HIGH}</WhcHighInit>
        <WhcHigh>{WHC_HIGH}</WhcHigh>
      </Watermarks>
    </Internal>
{security}  </Domain>
</CycloneDDS>
"""


def check_domain_id(domain_id: int) -> int:
    if not 0 <= int(domain_id) <= MAX_DOMAIN_ID:
        raise DdsConfigError(f"dds domain id: {domain_id} not in 0..{MAX_DOMAIN_ID}")
    return int(domain_id)


class DomainLease:
    """A domain id no other run on this host is using, held (flock) until released.

    ``DomainLease()`` picks a free id in ``[low, high]`` starting at a random one;
    ``DomainLease(42)`` takes exactly 42 or fails. Works across processes and users
    of one host (lock files in the temp directory), not across hosts.
    """

    def __init__(self, domain_id: Optional[int] = None, low: int = 100, high: int = 229):
        self._dir = Path(tempfile.gettempdir()) / "dmpc-dds-domains"
        self._dir.mkdir(exist_ok=True)
        candidates = [check_domain_id(domain_id)] if domain_id is not None else self._order(low, high)
        self._fd: Optional[int] = None
        for d in candidates:
            fd = os.open(self._dir / f"{d}.lock", os.O_CREAT | os.O_RDWR, 0o666)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                os.close(fd)
                continue
            self._fd, self.domain_id = fd, d
            return
        raise DdsConfigError(
            f"dds domain id: {domain_id} is in use by another run on this host" if domain_id is not None
            else f"dds domain id: every id in {low}..{high} is in use on this host"
        )

    @staticmethod
    def _order(low: int, high: int) -> list[int]:
        ids = list(range(low, high + 1))
        start = random.SystemRandom().randrange(len(ids))
        return ids[start:] + ids[:start]

    def release(self) -> None:
        if self._fd is not None:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> "DomainLease":
        return self

    def __exit__(self, *exc) -> None:
        self.release()
