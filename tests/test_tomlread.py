"""The one TOML reader: one wording for a fault in any file, places named, every shipped file
loads. The kinds are tested on small schemas; the three loaders on their shipped files."""

from __future__ import annotations

import math
import pickle
from dataclasses import FrozenInstanceError, dataclass
from pathlib import Path

import pytest

from batak.builtin import PROTOCOLS_DIR, SUBJECTS_DIR
from batak.engine.protocol import load_protocol
from batak.errors import ConfigError, InvalidValue
from batak.sim.population import load_population
from batak.sim.subject_file import load_subject
from batak.teleop.rig import load_rig
from batak.tomlread import (
    DEG,
    AnyKeys,
    List,
    Number,
    OneOf,
    Table,
    Tagged,
    Text,
    check,
    load,
)

# One number key of each file: (loader, file, its table's header, the table's place, key, its
# line, what it must be, the table's keys); "rig bus": a table another module declares
FILES = {
    "rig": (load_rig, PROTOCOLS_DIR / "rig_default.toml", "[loop]", "loop", "rate_hz",
            "rate_hz = 1000", "a number in [100, 10000] Hz",
            "blend_rate_rad_s, blend_time_s, publish_hz, rate_hz, velocity_cutoff_hz"),
    "rig bus": (load_rig, PROTOCOLS_DIR / "rig_wang2021_arm.toml",
                '[[robot.bus]]\nkind = "cheetah"', "robot.bus[2]", "command_timeout_ms",
                "command_timeout_ms = 50", "a number in [1, 1000] ms",
                "actuator, bitrate, channel, command_timeout_ms, host_id, interface, kind, "
                "reply_timeout_ms, udp_port"),
    "protocol": (load_protocol, PROTOCOLS_DIR / "wang2021.toml", "[logging]", "logging",
                 "rate_hz", "rate_hz = 200", "a number in [1, 1000] Hz", "rate_hz"),
    "subject": (load_subject, SUBJECTS_DIR / "S01.toml", "[fatigue]", "fatigue", "tau_h",
                "tau_h = 1.5", "a number in [0.1, 50] h", "max_slowdown, tau_h"),
}


def _error(loader, path) -> str:
    with pytest.raises(ConfigError) as exc:
        loader(path)
    return str(exc.value)


@pytest.mark.parametrize("name", sorted(FILES))
def test_the_same_fault_reads_the_same_in_every_file(tmp_path, name):
    loader, shipped, header, table, key, line, kind, allowed = FILES[name]
    text = shipped.read_text()
    assert text.count(line) == 1 and text.count(f"{header}\n") == 1
    bad = tmp_path / "bad.toml"
    faults = {
        "unknown key": (text.replace(f"{header}\n", f"{header}\nbogus = 1\n"),
                        f"{bad}: key '{table}.bogus': not a known key; allowed: {allowed}"),
        "wrong type": (text.replace(line, f'{key} = "fast"'),
                       f"{bad}: key '{table}.{key}': expected {kind}, got 'fast'"),
        "out of range": (text.replace(line, f"{key} = -5"),
                         f"{bad}: key '{table}.{key}': expected {kind}, got -5"),
        "not finite": (text.replace(line, f"{key} = nan"),
                       f"{bad}: key '{table}.{key}': expected {kind}, got nan"),
        "missing key": (text.replace(line, ""),
                        f"{bad}: key '{table}.{key}': missing; expected {kind}"),
        "not TOML": (text.replace(line, f"{key} = "), None),
    }
    for fault, (broken, want) in faults.items():
        bad.write_text(broken)
        got = _error(loader, bad)
        if want is None:
            assert got.startswith(f"{bad}: not valid TOML: "), (fault, got)
        else:
            assert got == want, fault
        assert "\n" not in got


@pytest.mark.parametrize("name", sorted(FILES))
def test_a_file_that_is_not_there_is_named(tmp_path, name):
    loader = FILES[name][0]
    assert _error(loader, tmp_path / "gone.toml") .startswith(
        f"{tmp_path / 'gone.toml'}: {name.split()[0]} file not found")


def test_every_shipped_file_loads():
    shipped = sorted(PROTOCOLS_DIR.glob("*.toml")) + sorted(SUBJECTS_DIR.glob("*.toml"))
    assert len(shipped) >= 9  # rig_default, short, wang2021, S01..S06
    for path in shipped:
        if path.name == "population.toml":
            assert load_population(path).source == str(path)
        elif path.parent == SUBJECTS_DIR:
            assert load_subject(path).source == str(path)
        elif path.name.startswith("rig"):
            assert load_rig(path).source == str(path)
        else:
            assert load_protocol(path).source == str(path)


# ------------------------------------------------------------------ the kinds


@dataclass(frozen=True)
class Joint:
    angle: float
    sign: float


JOINT = Table({"angle_deg": Number(-180, 180, "deg", scale=DEG, to="angle"),
               "sign": OneOf((1.0, -1.0))}, into=Joint)


def _fault(data, schema) -> str:
    with pytest.raises(ConfigError) as exc:
        check(data, schema, "f.toml")
    return str(exc.value)


def test_values_become_the_dataclass_with_units_converted_and_names_mapped():
    got = check({"angle_deg": 90, "sign": -1}, JOINT, "f.toml")
    assert got == Joint(math.pi / 2, -1.0) and isinstance(got.sign, float)
    with pytest.raises(FrozenInstanceError):
        got.angle = 0.0  # type: ignore[misc]


def test_places_are_dotted_and_list_items_counted_from_one():
    schema = Table({"arm": Table({"joint": List(JOINT, 2)})})
    data = {"arm": {"joint": [{"angle_deg": 0, "sign": 1}, {"angle_deg": 0, "sign": 2}]}}
    assert _fault(data, schema) == "f.toml: key 'arm.joint[2].sign': expected one of 1, -1, got 2"
    data["arm"]["joint"] = [{"angle_deg": 0, "sign": 1}]
    assert _fault(data, schema) == ("f.toml: key 'arm.joint': expected a list of 2 items, each "
                                    "a table, got [{'angle_deg': 0, 'sign': 1}]")


@pytest.mark.parametrize("value", [True, math.nan, math.inf, -math.inf, "1", [1]])
def test_a_number_is_a_finite_number_and_not_a_boolean(value):
    assert _fault({"x": value}, Table({"x": Number()})) == (
        f"f.toml: key 'x': expected a number, got {value!r}")


def test_an_integer_is_a_toml_integer_and_ranges_are_said_as_given():
    schema = Table({"n": Number(1, 64, integer=True), "lo": Number(0, unit="s", default=2.0),
                    "hi": Number(hi=5.5, default=None)})
    assert check({"n": 3}, schema, "f.toml") == {"n": 3, "lo": 2.0, "hi": None}
    assert _fault({"n": 3.0}, schema) == "f.toml: key 'n': expected an integer in [1, 64], got 3.0"
    assert _fault({"n": 3, "lo": -1}, schema) == (
        "f.toml: key 'lo': expected a number >= 0 s, got -1")
    assert _fault({"n": 3, "hi": 6}, schema) == "f.toml: key 'hi': expected a number <= 5.5, got 6"


def test_a_tagged_table_is_read_as_the_table_its_tag_names():
    schema = Tagged(tag="rule", tables={
        "fixed": Table({"rule": OneOf(("fixed",)), "trials": Number(1, 10, integer=True)}),
        "open": Table({"rule": OneOf(("open",))}),
    })
    assert check({"rule": "fixed", "trials": 3}, schema, "f.toml") == {"rule": "fixed", "trials": 3}
    assert _fault({"rule": "open", "trials": 3}, schema) == (
        "f.toml: key 'trials': not a known key; allowed: rule")
    assert _fault({"trials": 3}, schema) == "f.toml: key 'rule': missing; expected one of " \
                                            "'fixed', 'open'"


def test_texts_lists_and_free_keys():
    schema = Table({"names": List(OneOf(("a", "b")), min_len=1, unique=True),
                    "notes": List(Text(), default=()), "q": AnyKeys(Text(), default={})})
    assert check({"names": ["b", "a"], "q": {"why": "?"}}, schema, "f.toml") == {
        "names": ("b", "a"), "notes": (), "q": {"why": "?"}}
    assert _fault({"names": ["a", "a"]}, schema) == (
        "f.toml: key 'names': lists 'a' twice: ['a', 'a']")
    assert _fault({"names": ["a"], "notes": ["  "]}, schema) == (
        "f.toml: key 'notes[1]': expected a non-empty string, got '  '")
    assert _fault({"names": ["a"], "q": {"why": 1}}, schema) == (
        "f.toml: key 'q.why': expected a non-empty string, got 1")
    long = _fault({"point": list(range(40))}, Table({"point": List(Number(), 3)}))
    assert long.endswith("expected a list of 3 items, each a number, got a list of 40 items")


def test_a_rule_between_fields_is_named_at_its_key():
    def ordered(v):
        if v["lo"] > v["hi"]:
            raise InvalidValue(f"must not exceed hi ({v['hi']:g}), got {v['lo']:g}", "lo")

    schema = Table({"band": Table({"lo": Number(), "hi": Number()}, checks=(ordered,))})
    assert _fault({"band": {"lo": 2, "hi": 1}}, schema) == (
        "f.toml: key 'band.lo': must not exceed hi (1), got 2")
    err = InvalidValue("why", ("a", 1))  # it crosses processes (a demo worker's error) intact
    back = pickle.loads(pickle.dumps(err))
    assert str(back) == "why" and back.key == ("a", 1) and isinstance(back, ConfigError)


def test_a_section_another_module_declares_plugs_into_its_parent(tmp_path):
    """How a new table joins a file: its module declares a Table and the file's schema holds
    it (a list of tables here, as [[arm.joint]]); the wording comes with it."""
    parent = Table({"name": Text(), "arm": Table({"joint": List(JOINT, default=())})})
    path = tmp_path / "new.toml"
    path.write_text('name = "x"\n[arm]\n[[arm.joint]]\nangle_deg = 180\nsign = 1\n')
    assert load(path, parent, "rig")["arm"]["joint"] == (Joint(math.pi, 1.0),)
    path.write_text('name = "x"\n[arm]\n[[arm.joint]]\nangle_deg = 181\nsign = 1\n')
    with pytest.raises(ConfigError) as exc:
        load(path, parent, "rig")
    assert str(exc.value) == (f"{path}: key 'arm.joint[1].angle_deg': expected a number in "
                              f"[-180, 180] deg, got 181")


# ------------------------------------------------------------------ the README's examples

README_FAULTS = {  # each example line of the README -> the file and the change that makes it
    "mine.toml: key 'timing.miss_timeout_s'": ("wang2021.toml", "miss_timeout_s = 3.0",
                                               "miss_timeout_s = 0"),
    "mine.toml: key 'logging.rate_hz'": ("wang2021.toml", "rate_hz = 200", ""),
    "mine.toml: key 'logging.speed'": ("wang2021.toml", "[logging]", "[logging]\nspeed = 1"),
    "rig.toml: key 'linkage.joint[2].sign'": ("rig_default.toml", "sign = -1", "sign = 2"),
    "rig.toml: key 'loop.publish_hz'": ("rig_default.toml", "publish_hz = 200",
                                        "publish_hz = 2000"),
}


def test_the_readme_shows_what_batak_says(tmp_path):
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    block = readme[readme.index("```text\nerror: "):]
    lines = [x.removeprefix("error: ") for x in block[8:block.index("\n```")].splitlines()]
    assert len(lines) == len(README_FAULTS)
    for line in lines:
        start = line[:line.index("': ") + 1]
        shipped, old, new = README_FAULTS[start]
        name = line.split(":")[0]
        path = tmp_path / name
        text = (PROTOCOLS_DIR / shipped).read_text()
        assert old in text
        path.write_text(text.replace(old, new, 1))
        loader = load_rig if shipped.startswith("rig") else load_protocol
        assert _error(loader, path) == f"{path}{line.removeprefix(name)}"
