"""The robot section's loop is held from its first tick until the mapping is chosen.

``batak run --section robot --teleop sim`` on a pty: until the operator confirms the
(blinded) mapping switch, the console shows the robot held and no safety intervention,
and the study log has no safety event but the hold's own; the switch releases the hold
the way an operator's e-stop is released.
"""

import json
import re

from batak.store import open_store
from tests.cli.terminal import calibrate, session, study


def interventions(screen: str) -> int:
    return int(re.search(r"safety interventions (\d+) \(", screen).group(1))


def test_nothing_moves_and_nothing_is_counted_before_the_mapping_is_chosen(tmp_path):
    db = study(tmp_path)
    with session(db, section="robot", teleop="sim") as term:
        calibrate(term)
        term.wait_for("then confirm")
        held = term.frame("teleop ")  # seconds of the pilot moving behind the hold
        assert "E-STOP held" in held
        assert interventions(held) == 0 and "safety interventions 0 (none)" in held
        term.type("c")
        term.frame("Seq  trial 1 of")
        released = term.frame("teleop ")
        assert "E-STOP held" not in released
        term.type("ay")
        term.finish()
    events = open_store(db).events()
    (line,) = [json.loads(d)["report"] if isinstance(d, str) else d["report"]
               for d in events[events["kind"] == "teleop_realtime"]["detail"]]
    assert line.startswith("real-time: ")  # the loop's measures, logged with the session
    safety = [d if isinstance(d, dict) else json.loads(d)
              for d in events[events["kind"] == "safety"]["detail"]]
    kinds = [d["kind"] for d in safety]
    assert "estop_reset" in kinds  # the switch released the hold as an e-stop is released
    assert kinds[:kinds.index("estop_reset")] == ["estop"]  # the hold, and nothing else
