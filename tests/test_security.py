"""DDS Security (issue 11, item 4): a secured run is deaf to intruders; without the plugins it is refused.

The secured run needs the secure build (``make deb-env``: Debian's Cyclone 0.10.2 with the
security plugins, the binding built from source); in a venv on the PyPI wheel it is skipped
with the reason, and the refusal test runs instead. The reference is the same scenario on
``inproc``: a lossless lock-step ``dds`` run equals it bit for bit (tests/test_dds_engine.py),
so an intruder that got through would show as a difference, a conflict or a foreign sample.
"""

from __future__ import annotations

import json
import select
import shutil
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pandas as pd
import pytest

from cosim.config import ConfigError, validate_scenario
from cosim.engines.inproc import run_inproc
from cosim.security import init_security, node_names
from dmpc.errors import InputFileError
from netem.dds_security import plugin_dir
from tests.conftest import SCENARIOS, scenario_doc

SECURE_BUILD = plugin_dir() is not None
NO_PLUGINS = "this cyclonedds build has no DDS Security plugins (the PyPI wheel): run in .venv-deb (make deb-env)"


# -- the directory ----------------------------------------------------------------------------------
def _openssl(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["openssl", *args], capture_output=True, text=True, timeout=30)


@pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl command (an independent verifier)")
def test_init_makes_identities_and_documents_openssl_accepts(tmp_path):
    d = tmp_path / "sec"
    init_security(d, robots=3, observers=["monitor", "agent7"])  # an observer named like an agent is one
    for node in node_names(3) + ["monitor", "agent7"]:
        ok = _openssl("verify", "-CAfile", str(d / "identity_ca.pem"), str(d / "identities" / f"{node}.pem"))
        assert ok.returncode == 0 and ": OK" in ok.stdout, ok.stderr
        assert (d / "identities" / f"{node}.key.pem").stat().st_mode & 0o077 == 0  # private keys: owner only
    # a certificate of one CA does not verify against the other
    assert _openssl("verify", "-CAfile", str(d / "permissions_ca.pem"), str(d / "identities" / "sim.pem")).returncode
    for doc in ("governance", "permissions"):
        out = _openssl("smime", "-verify", "-text", "-in", str(d / f"{doc}.p7s"), "-CAfile", str(d / "permissions_ca.pem"))
        assert out.returncode == 0, out.stderr
        assert out.stdout.replace("\r\n", "\n") == (d / f"{doc}.xml").read_text()
        wrong = _openssl("smime", "-verify", "-in", str(d / f"{doc}.p7s"), "-CAfile", str(d / "identity_ca.pem"))
        assert wrong.returncode != 0
    perms = (d / "permissions.xml").read_text()
    assert perms.count("<grant ") == len(node_names(3)) + 2
    # an agent publishes candidates, the observer nothing
    agent = perms.split('<grant name="CN=agent2,O=dmpc">')[1].split("</grant>")[0]
    observers = [perms.split(f'<grant name="CN={o},O=dmpc">')[1].split("</grant>")[0] for o in ("monitor", "agent7")]
    assert "<publish><topics><topic>dmpc_candidate</topic>" in agent
    assert all("<publish>" not in o and "<subscribe>" in o for o in observers)


def test_init_refuses_a_directory_in_use_and_bad_counts(tmp_path):
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "mine.txt").write_text("keep")
    with pytest.raises(ConfigError, match="not an empty directory"):
        init_security(tmp_path / "x", robots=2)
    assert (tmp_path / "x" / "mine.txt").read_text() == "keep"
    with pytest.raises(ConfigError, match="--robots 0"):
        init_security(tmp_path / "y", robots=0)
    with pytest.raises(ConfigError, match="observer name 'sim'"):
        init_security(tmp_path / "y", robots=2, observers=["sim"])
    (tmp_path / "file").write_text("")
    with pytest.raises(InputFileError, match="cannot write"):
        init_security(tmp_path / "file" / "sec", robots=2)


def test_plugins_are_found_next_to_the_library_or_in_debians_directory(tmp_path):
    lib = tmp_path / "lib" / "libddsc.so.0.10.2"
    lib.parent.mkdir()
    lib.write_bytes(b"")
    assert plugin_dir(lib) is None  # the wheel's layout: no plugins
    deb = lib.parent / "libddsc0debian"
    deb.mkdir()
    for stem in ("auth", "ac"):
        (deb / f"libdds_security_{stem}.so").write_bytes(b"")
    assert plugin_dir(lib) is None  # all three or none
    (deb / "libdds_security_crypto.so").write_bytes(b"")
    assert plugin_dir(lib) == deb


def test_security_needs_the_dds_engine(tmp_path):
    with pytest.raises(ConfigError, match="only engine: dds"):
        validate_scenario(scenario_doc("paper_example_n2", security={"dir": str(tmp_path)}))


@pytest.mark.skipif(SECURE_BUILD, reason="this build has the security plugins: the refusal cannot happen here")
def test_security_is_refused_on_the_wheel_with_how_to_get_the_secure_build(tmp_path):
    init_security(tmp_path / "sec", robots=2)
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "cosim.cli", "run", str(SCENARIOS / "paper_example_n2.yaml"), "--quiet",
           "--set", "engine=dds", "--set", "plant.model=exact_unicycle", "--set", f"security.dir={tmp_path / 'sec'}",
           "--out", str(out)]
    t0 = time.monotonic()
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert done.returncode == 2, done.stdout + done.stderr
    assert "no DDS Security plugins" in done.stderr and "make deb-env" in done.stderr
    assert "Traceback" not in done.stderr
    assert not out.exists() and not list(tmp_path.glob(".dmpc-dds-*"))  # nothing ran, nothing left
    assert time.monotonic() - t0 < 60


# -- intruders on a secured run ---------------------------------------------------------------------
INTRUDER = textwrap.dedent("""
    import json, signal, sys, time
    stop = []
    signal.signal(signal.SIGTERM, lambda *a: stop.append(1))  # first: SIGTERM may come while importing
    from pathlib import Path
    import numpy as np
    from cyclonedds.core import DDSException, Policy, Qos
    from cyclonedds.domain import Domain, DomainParticipant
    from cyclonedds.pub import DataWriter, Publisher
    from cyclonedds.sub import DataReader, Subscriber
    from cyclonedds.topic import Topic
    from agents.codecs import IdentityCodec
    from netem import dds_compat  # the 0.10.2 binding's matched status
    from netem.dds_security import DdsSecurity, plugin_dir
    from netem.dds_types import DATA_QOS, DATA_READER_QOS, TOPICS, Candidate
    from netem.ddsconfig import DdsNetwork
    import dataclasses
    domain, run_id, sec_dir, node, steps = int(sys.argv[1]), sys.argv[2], sys.argv[3], sys.argv[4], int(sys.argv[5])
    net = DdsNetwork.loopback(16)
    if sec_dir != "-":
        net = dataclasses.replace(net, security=DdsSecurity(Path(sec_dir), plugin_dir()))
    out = {"node": node, "created": False, "writer": False, "written": 0, "max_matched": 0, "received": 0}
    try:
        dom = Domain(domain, net.xml(node))  # kept: a dropped Domain leaves Cyclone's default configuration
        dp = DomainParticipant(domain)
        out["created"] = True
    except DDSException as err:
        out["error"] = str(err)
    if out["created"]:
        part = Qos(Policy.Partition([f"dmpc-{run_id}"]))
        topic = Topic(dp, TOPICS["candidate"][0], TOPICS["candidate"][1])
        rd = DataReader(Subscriber(dp, part), topic, DATA_READER_QOS)
        try:
            w = DataWriter(Publisher(dp, part), topic, DATA_QOS)
            out["writer"] = True
        except DDSException as err:
            out["writer_error"] = str(err)
        ident = IdentityCodec(20)
        code = ident.pack(np.zeros((20, 2)))  # well-formed, inside the bounds: robot 1 standing still
        i = 0
        while not stop:
            if out["writer"]:
                for p in range(3):  # robot 1's candidates of step k, every iteration
                    w.write(Candidate(sender=1, k=i % steps, p=p, codec=ident.wire_id, model=ident.fingerprint,
                                      code=code))
                    out["written"] += 1
                out["max_matched"] = max(out["max_matched"], w.get_publication_matched_status().current_count)
            heard = sum(1 for s in rd.take(256) if s.sample_info.valid_data)
            if heard and not out["received"]:
                print("heard", flush=True)  # the first sample from someone else
            out["received"] += heard
            out["reader_matched"] = max(out.get("reader_matched", 0), rd.get_subscription_matched_status().current_count)
            i += 1
            time.sleep(0.005)
    print(json.dumps(out), flush=True)
""")


def _intruder(domain: int, run_id: str, sec_dir, node: str, steps: int) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", INTRUDER, str(domain), run_id, str(sec_dir), node, str(steps)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _heard(p: subprocess.Popen, timeout_s: float) -> bool:
    """Whether intruder ``p`` printed "heard" (its first sample from another participant) in time."""
    ready, _, _ = select.select([p.stdout], [], [], timeout_s)
    return bool(ready) and p.stdout.readline().strip() == "heard"


@pytest.mark.dds
@pytest.mark.slow
@pytest.mark.skipif(not SECURE_BUILD, reason=NO_PLUGINS)
def test_a_secured_run_is_deaf_to_intruders_and_equals_the_undisturbed_run(tmp_path):
    """Three kinds of intruder publish well-formed candidates for robot 1 on our topic and partition,
    each kind twice, so that each pair shows its samples were on the wire:

    - no certificate (an open participant);
    - a valid certificate and documents of another CA (identities named like ours);
    - our CA's read-only ``guest``: allowed on the domain, not permitted to write candidates.
    """
    # realtime-wait: at least δt per step (the run lasts ≥ 60 s of wall time however fast or loaded the host,
    # time for the intruders to start and write), and never a step before every input (the trajectory stays
    # the lock-step one, so it must equal inproc)
    duration = 60.0
    s = validate_scenario(scenario_doc("paper_example_n2", plant={"model": "exact_unicycle"}, duration_s=duration))
    ref, steps = run_inproc(s), s.steps
    ours, foreign = tmp_path / "ours", tmp_path / "foreign"
    init_security(ours, robots=2, observers=["guest"])
    init_security(foreign, robots=2)
    out = tmp_path / "run"
    from tests.test_dds_engine import launched_run, start_dds_run

    proc = start_dds_run(out, f"duration_s={duration:g}", "pacing=realtime-wait", f"security.dir={ours}")
    intruders = []
    try:
        domain, run_id = launched_run(proc.pid, 60.0)
        # the guest first: it takes a participant index our nodes probe (9 on this host: five are the
        # run's); when it hears real candidates the run is under way, and the others join
        intruders.append(_intruder(domain, run_id, ours, "guest", steps))
        assert _heard(intruders[0], 90.0), "the guest heard no candidate of the run"
        for sec, node in (("-", "stranger"), ("-", "stranger"), (foreign, "agent1"), (foreign, "agent0")):
            intruders.append(_intruder(domain, run_id, sec, node, steps))
        text, _ = proc.communicate(timeout=240)
    finally:
        if proc.poll() is None:
            proc.kill()
        for p in intruders:
            p.send_signal(signal.SIGTERM)
    got = []
    print("intruders:")
    for p in intruders:
        stdout, stderr = p.communicate(timeout=30)
        assert p.returncode == 0 and stdout, stderr
        got.append(json.loads(stdout.splitlines()[-1]))
        print(got[-1])
    assert proc.returncode == 0, text
    sm = json.loads((out / "summary.json").read_text())
    traj = pd.read_parquet(out / "trajectory.parquet")
    assert np.array_equal(traj[["x", "y", "theta"]].to_numpy(), ref.trajectory_frame()[["x", "y", "theta"]].to_numpy())
    assert sm["complete"] and sm["final_cost"] == ref.summary()["final_cost"]
    assert sm["integrity"] == {"rejected": {}, "conflicts": 0}  # nothing foreign reached an agent
    assert sm["recorder"]["foreign_samples"] == 0 and sm["recorder"]["complete_capture"]
    guest, strangers, others = got[0], got[1:3], got[3:5]
    for g in strangers + others:  # they wrote, and only their twin heard them: none of our 3 candidate readers
        assert g["created"] and g["writer"] and g["written"] > 100, g
        assert g["max_matched"] == g["reader_matched"] == 1 and g["received"] > 0, g
    # the guest is one of us: authenticated, it may read the real candidates, but not write one
    assert guest["created"] and not guest["writer"] and guest["written"] == 0, guest
    assert "NOT_ALLOWED_BY_SECURITY" in guest["writer_error"]
    assert guest["received"] > 0 and guest["reader_matched"] == 2, guest  # both agents' writers


@pytest.mark.dds
@pytest.mark.slow
@pytest.mark.skipif(not SECURE_BUILD, reason=NO_PLUGINS)
def test_the_medium_relay_is_secured_too(tmp_path):
    """An emulated network puts the medium relay between every writer and reader: it authenticates with
    its own identity and is permitted to pass candidates, poses and inputs on. Lossless and lock-step,
    the relayed secured run equals the undisturbed inproc run."""
    from cosim.runner import run_scenario

    network = {"name": "delayed", "delay_ms": 2.0}
    doc = scenario_doc("paper_example_n2", plant={"model": "exact_unicycle"}, duration_s=20.0, network=network)
    ref = run_inproc(validate_scenario(doc))
    init_security(tmp_path / "sec", robots=2)
    s = validate_scenario(dict(doc, engine="dds", security={"dir": str(tmp_path / "sec")}))
    rec, out = run_scenario(s, tmp_path / "run", progress=False)
    assert rec.complete, rec.error
    sm = json.loads((out / "summary.json").read_text())
    assert sm["dds"]["relayed"] and sm["received_fraction"] == 1.0
    traj = pd.read_parquet(out / "trajectory.parquet")
    assert np.array_equal(traj[["x", "y", "theta"]].to_numpy(), ref.trajectory_frame()[["x", "y", "theta"]].to_numpy())
