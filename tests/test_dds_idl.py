"""An outside DDS client sees our data: types compiled from ``netem/messages.idl`` alone.

The wheel ships no ``idlc``, so this test compiles the IDL itself: a small parser
for the subset the file uses (modules, ``@final`` structs, ``@key`` members,
int32/uint32/double/string/sequence<uint8>) turns it into cyclonedds ``IdlStruct``
types with ``make_idl_struct``. Nothing of ``netem.messages`` is imported here:
the client has its own types, its own (loopback-only) configuration, and reads
live samples published by a separate process through the project's transport.
If the IDL and the Python types disagree (a field, a type, a key, the module
name), the reader does not match the writers, or decodes garbage, and this fails.
"""

from __future__ import annotations

import re
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from tests.conftest import ROOT

IDL = ROOT / "netem" / "messages.idl"


def compile_idl(text: str) -> dict[str, type]:
    """IDL source -> {struct name: IdlStruct type}, for the subset of IDL 4 that messages.idl uses."""
    from cyclonedds.idl import make_idl_struct
    from cyclonedds.idl import types as T

    prim = {"int32": T.int32, "long": T.int32, "uint32": T.uint32, "unsigned long": T.uint32,
            "double": T.float64, "float64": T.float64, "uint8": T.uint8, "octet": T.byte,
            "int64": T.int64, "float": T.float32, "string": str}

    def typ(spec: str):
        spec = " ".join(spec.split())
        m = re.fullmatch(r"sequence\s*<\s*(.+?)\s*>", spec)
        if m:
            return T.sequence[typ(m.group(1))]
        if spec not in prim:
            raise ValueError(f"IDL type {spec!r} not supported by this test's compiler")
        return prim[spec]

    text = re.sub(r"//[^\n]*|/\*.*?\*/", "", text, flags=re.S)
    out: dict[str, type] = {}
    for mod, body in re.findall(r"module\s+(\w+)\s*\{(.*)\}\s*;", text, flags=re.S):
        for annots, name, members in re.findall(r"((?:@\w+\s*)*)struct\s+(\w+)\s*\{(.*?)\}\s*;", body, flags=re.S):
            if "@appendable" in annots or "@mutable" in annots:
                raise ValueError(f"{name}: only @final structs are supported here")
            fields, notes = {}, {}
            for decl in filter(None, (d.strip() for d in members.split(";"))):
                key = decl.startswith("@key")
                decl = decl.removeprefix("@key").strip()
                m = re.fullmatch(r"(.+?)\s+(\w+)", decl, flags=re.S)
                fields[m.group(2)] = typ(m.group(1))
                if key:
                    notes[m.group(2)] = {"key": True}
            out[name] = make_idl_struct(name, f"{mod}::{name}", fields, field_annotations=notes)
    return out


def test_the_idl_compiles_to_the_expected_fields():
    types = compile_idl(IDL.read_text())
    assert set(types) == {"Pose", "Candidate", "Input", "Ready", "Command", "Report"}
    assert list(types["Candidate"].__annotations__) == ["sender", "k", "p", "codec", "model", "code", "seq"]
    assert types["Candidate"].__idl_typename__ == "dmpc::Candidate"


PUBLISHER = textwrap.dedent("""
    import sys, time
    import numpy as np
    from netem.dds import AgentTransport, SimTransport
    from netem.topology import Roster
    from netem.messages import Candidate, Input, Pose
    domain, run_id = int(sys.argv[1]), sys.argv[2]
    roster = Roster(2, 0)
    ag = AgentTransport(1, roster, domain_id=domain, run_id=run_id)
    sim = SimTransport(roster, domain_id=domain, run_id=run_id)
    end = time.monotonic() + 10
    while ag._writers["candidate"].get_publication_matched_status().current_count < 1 and time.monotonic() < end:
        time.sleep(0.01)
    u = np.arange(40, dtype=float) / 100.0
    for i in range(30):  # live: one every 20 ms until the client has had enough
        ag.send("candidate", Candidate(sender=1, k=i, p=i % 3, codec=1, model=0x5EED, code=(u + i).tobytes()))
        ag.send("input", Input(robot=1, k=i, v=0.1 * i, omega=-0.01 * i, cost=1.5))
        sim.send("pose", Pose(robot=0, k=i, x=1.0 + i, y=-2.0, theta=0.5))
        time.sleep(0.02)
    ag.flush(3.0); sim.flush(3.0)
    ag.close(); sim.close()
""")

CLIENT_XML = """<CycloneDDS><Domain Id="any"><General><Interfaces><NetworkInterface name="lo"/></Interfaces>
<AllowMulticast>false</AllowMulticast></General><Discovery><ParticipantIndex>auto</ParticipantIndex>
<MaxAutoParticipantIndex>15</MaxAutoParticipantIndex><Peers><Peer address="127.0.0.1"/></Peers>
</Discovery></Domain></CycloneDDS>"""


@pytest.mark.dds
def test_an_outside_client_decodes_live_candidates():
    from cyclonedds.core import Policy, Qos
    from cyclonedds.domain import Domain, DomainParticipant
    from cyclonedds.sub import DataReader, Subscriber
    from cyclonedds.topic import Topic
    from cyclonedds.util import duration

    from netem.ddsconfig import DomainLease  # only to keep the domain id to ourselves

    types = compile_idl(IDL.read_text())
    with DomainLease() as lease:
        d = lease.domain_id
        run_id = "idl36"
        dom = Domain(d, CLIENT_XML)
        dp = DomainParticipant(d)
        sub = Subscriber(dp, Qos(Policy.Partition([f"dmpc-{run_id}"])))
        qos = Qos(Policy.Reliability.Reliable(duration(milliseconds=200)), Policy.History.KeepLast(8))
        readers = {name: DataReader(sub, Topic(dp, f"dmpc_{topic}", types[name]), qos)
                   for name, topic in (("Candidate", "candidate"), ("Input", "input"), ("Pose", "pose"))}
        pub = subprocess.Popen([sys.executable, "-c", PUBLISHER, str(d), run_id])
        got: dict[str, list] = {name: [] for name in readers}
        try:
            end = time.monotonic() + 20
            while time.monotonic() < end and min(len(v) for v in got.values()) < 5:
                for name, r in readers.items():
                    got[name] += [s for s in r.take(32) if s.sample_info.valid_data]
                time.sleep(0.01)
        finally:
            pub.wait(30)
            del readers, sub, dp, dom
        assert pub.returncode == 0
    assert min(len(v) for v in got.values()) >= 5, {k: len(v) for k, v in got.items()}
    for c in got["Candidate"]:
        assert (c.sender, c.p, c.codec, c.model) == (1, c.k % 3, 1, 0x5EED)
        u = np.frombuffer(bytes(c.code), dtype=np.float64)
        assert np.array_equal(u, np.arange(40) / 100.0 + c.k)
    for m in got["Input"]:
        assert m.robot == 1 and m.v == pytest.approx(0.1 * m.k) and m.cost == 1.5
    for m in got["Pose"]:
        assert (m.robot, m.x, m.y, m.theta) == (0, 1.0 + m.k, -2.0, 0.5)
    seqs = [c.seq for c in got["Candidate"]]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
