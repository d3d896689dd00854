"""Protocol files: the reference protocol says what the paper says; errors name file and key."""

from pathlib import Path

import pytest

from batak.engine.protocol import PROJECT_PROTOCOLS, load_protocol, parse_protocol
from batak.errors import ConfigError

WANG = (PROJECT_PROTOCOLS / "wang2021.toml").read_text()


def test_wang2021_reproduces_the_paper():
    p = load_protocol("wang2021")
    assert [s.name for s in p.sections] == ["human", "robot"]
    assert p.mappings == ("joint", "task")
    for section in p.sections:
        seq, rxns, rxnm = section.tests
        assert seq.targets == ("TL", "TM", "TR", "BR", "BM", "BL") and seq.hits - 1 == 5
        assert rxns.targets == ("TM",) and rxns.hits == 10
        assert set(rxnm.targets) == {"TL", "TM", "TR", "BL", "BM", "BR"} and rxnm.hits == 10
        assert all((t.stop.trials or t.stop.min_trials) >= 10 for t in section.tests)
    robot_seq = p.section("robot").tests[0]
    assert robot_seq.stop.min_trials >= 30  # first, second and last ten per mapping
    assert p.timing.delay_s == (0.5, 1.0) and p.log_rate_hz == 200
    assert len(p.instructions["all"]) + len(p.instructions["human"]) + \
        len(p.instructions["robot"]) == 4
    assert dict(p.questions)["preference"] == "Which mapping do you prefer?"


def test_every_shipped_protocol_loads():
    for path in sorted(PROJECT_PROTOCOLS.glob("*.toml")):
        if path.name.startswith("rig"):
            continue
        assert load_protocol(path).sha256


@pytest.mark.parametrize("old,new,key,allowed", [
    ('mappings = ["joint", "task"]', 'mappings = ["joint", "cartesian"]', "study.mappings[2]",
     "expected one of 'joint', 'task', 'task3d', got 'cartesian'"),
    ('target = "TM"', 'target = "XX"', "tests.RxnS.target", "'TL', 'TM', 'TR'"),
    ("delay_s = [0.5, 1.0]", "delay_s = [1.0, 0.5]", "timing.delay_s", "low <= high"),
    ('Seq = { rule = "fixed", trials = 20 }', 'Seq = { rule = "often", trials = 20 }',
     "sections.human.stop.Seq.rule", "expected one of 'fixed', 'stable', got 'often'"),
    ("rate_hz = 200", "rate_hz = 5000", "logging.rate_hz",
     "expected a number in [1, 1000] Hz, got 5000"),
    ("rate_hz = 200", 'rate_hz = "fast"', "logging.rate_hz", "expected a number in [1, 1000] Hz"),
    ("[logging]", "[logging]\nspeed = 3", "logging.speed", "not a known key; allowed: rate_hz"),
])
def test_errors_name_file_key_and_allowed_values(old, new, key, allowed):
    assert old in WANG
    with pytest.raises(ConfigError) as exc:
        parse_protocol(WANG.replace(old, new, 1), "bad.toml")
    msg = str(exc.value)
    assert msg.startswith("bad.toml: ") and f"'{key}'" in msg and allowed in msg
    assert "\n" not in msg


def test_missing_file_and_bad_toml(tmp_path: Path):
    with pytest.raises(ConfigError, match=r"nope\.toml: protocol file not found"):
        load_protocol(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[study\n")
    with pytest.raises(ConfigError, match=r"bad\.toml: not valid TOML"):
        load_protocol(bad)
