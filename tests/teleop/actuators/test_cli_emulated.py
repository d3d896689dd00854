"""``batak run --section robot --teleop source=sim,robot=emulated:RIG`` on a pty, end to end:
the session starts the rig's emulated DYNAMIXEL buses, the loop drives them through
dynamixel-sdk, torque comes on only when the mapping switch releases the hold, and the safe
abort leaves torque off and says so. ``batak teleop emulate`` prints the ptys and the rig."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from batak.store import open_store
from tests.cli.terminal import calibrate, session, study
from tests.teleop.actuators.rigs import write_rig
from tests.teleop.actuators.test_dynamixel_link import two_buses


def test_a_robot_section_runs_through_emulated_dynamixel_buses(tmp_path):
    rig = write_rig(tmp_path / "rig.toml", *two_buses())
    db = study(tmp_path)
    with session(db, section="robot", teleop=f"source=sim,robot=emulated:{rig}") as term:
        term.wait_for("Read to the subject", timeout=120)  # the emulators, then the loop
        calibrate(term)
        term.wait_for("then confirm", timeout=60)
        assert "E-STOP held" in term.frame("teleop ")
        term.type("c")
        term.frame("Seq  trial 1 of")
        term.type("ay")
        code, out = term.finish(timeout=60)
    assert code == 1, out[-800:]  # aborted by the operator, nothing else
    assert "link closed: torque disabled on all actuators" in term.seen + out
    events = open_store(db).events()
    safety = [d if isinstance(d, dict) else json.loads(d)
              for d in events[events["kind"] == "safety"]["detail"]]
    said = [d["reason"] for d in safety if d["kind"] == "actuators"]
    assert said[0].startswith("torque enabled on all actuators")  # only after the release
    kinds = [d["kind"] for d in safety]
    assert kinds.index("estop_reset") < kinds.index("actuators")
    assert said[-1] == "link closed: torque disabled on all actuators"


def test_emulate_prints_the_ports_and_the_rig_file(tmp_path):
    rig = write_rig(tmp_path / "rig.toml", *two_buses())
    out = tmp_path / "emulated.toml"
    proc = subprocess.Popen([sys.executable, "-m", "batak", "teleop", "emulate", "--rig",
                             str(rig), "--out", str(out)], stdout=subprocess.PIPE, text=True)
    try:
        lines = [proc.stdout.readline().strip() for _ in range(4)]
    finally:
        proc.terminate()
        proc.wait(20)
    assert lines[0].startswith("robot.bus[1]: emulated on /dev/pts/")
    assert lines[1].startswith("robot.bus[2]: emulated on /dev/pts/")
    assert lines[2] == f"rig file: {out}"
    text = out.read_text()
    assert lines[0].split()[-1] in text and lines[1].split()[-1] in text


def test_an_actuator_overload_stops_the_section_open_and_names_the_joint(tmp_path):
    from batak.teleop.actuators.emulate import EmulatedRig
    from tests.teleop.actuators.test_dynamixel_link import servo

    rig = write_rig(tmp_path / "rig.toml", *two_buses())
    db = study(tmp_path)
    with EmulatedRig(rig, tmp_path / "emulated.toml") as emu:
        with session(db, section="robot", teleop=f"source=sim,robot={emu.path}") as term:
            term.wait_for("Read to the subject", timeout=120)  # the loop configures 4 servos
            calibrate(term)
            term.wait_for("then confirm", timeout=60)
            term.type("c")
            term.frame("Seq  trial 1 of")
            emu.buses[2].control("fail 3 overload")
            code, out = term.finish(timeout=60)
        assert all(servo(emu, i)["torque"] == 0 for i in (1, 2, 3, 4))
    text = " ".join((term.seen + out).split())
    assert code == 4
    assert "teleop loop stopped" in text and "actuator 3 (shoulder pitch)" in text
    assert "overload error" in text and "batak resume" in text
    store = open_store(db)
    (session_row,) = store.sessions("S01")
    assert session_row.status is None  # left open: resumable once the cause is fixed
    events = store.events()
    said = [json.loads(d)["reason"] if isinstance(d, str) else d["reason"]
            for d in events[events["kind"] == "safety"]["detail"]]
    assert any("overload error" in r and "torque disabled on all actuators" in r for r in said)


def test_the_paper_arm_runs_through_both_emulated_kinds(tmp_path):
    # the Cheetah side is can19's (cheetah.py, cheetah_emulator.py), merged separately
    pytest.importorskip("batak.teleop.actuators.cheetah_emulator")
    pytest.importorskip("msgpack", reason="python-can's udp_multicast needs msgpack")
    from batak.builtin import PROTOCOLS_DIR

    rig = PROTOCOLS_DIR / "rig_wang2021_arm.toml"
    db = study(tmp_path)
    with session(db, section="robot", teleop=f"source=sim,robot=emulated:{rig}") as term:
        term.wait_for("Read to the subject", timeout=120)  # two emulators, then the loop
        calibrate(term)
        term.wait_for("then confirm", timeout=60)
        term.type("c")
        term.frame("Seq  trial 1 of")
        term.frame("teleop ")
        term.type("ay")
        code, out = term.finish(timeout=60)
    events = open_store(db).events()
    said = [json.loads(d)["reason"] if isinstance(d, str) else d["reason"]
            for d in events[events["kind"] == "safety"]["detail"]]
    assert any(r.startswith("torque enabled on all actuators") for r in said)
    assert said[-1] == "link closed: torque disabled on all actuators"
