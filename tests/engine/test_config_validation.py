"""Config loaders refuse bad files with one ConfigError line naming the file and the key."""

from pathlib import Path

import pytest

from batak.engine.protocol import PROJECT_PROTOCOLS, load_protocol, parse_protocol
from batak.errors import ConfigError
from batak.sim.subject_file import load_subject
from batak.teleop.rig import DEFAULT_RIG, load_rig

WANG = (PROJECT_PROTOCOLS / "wang2021.toml").read_text()
SUBJECT = Path(__file__).resolve().parents[2] / "subjects" / "S01.toml"
RIG = DEFAULT_RIG.read_text()


def _one_line_error(fn, *args) -> str:
    with pytest.raises(ConfigError) as exc:
        fn(*args)
    msg = str(exc.value)
    assert "\n" not in msg
    return msg


# ------------------------------------------------------------------ encoding (bug 1)

@pytest.mark.parametrize("loader,text", [(load_protocol, WANG), (load_subject, SUBJECT.read_text()),
                                         (load_rig, RIG)])
def test_non_utf8_bytes_are_a_config_error_naming_the_file(tmp_path, loader, text):
    bad = tmp_path / "latin1.toml"
    bad.write_bytes(text.encode() + b"\n# caf\xe9\n")
    msg = _one_line_error(loader, bad)
    assert str(bad) in msg and "not UTF-8" in msg and "0xe9" in msg


@pytest.mark.parametrize("loader,text", [(load_protocol, WANG), (load_subject, SUBJECT.read_text()),
                                         (load_rig, RIG)])
def test_a_leading_byte_order_mark_is_accepted(tmp_path, loader, text):
    bom = tmp_path / "bom.toml"
    bom.write_bytes(b"\xef\xbb\xbf" + text.encode())
    assert loader(bom) is not None


def test_protocol_text_with_bom_parses_and_hashes_without_it():
    assert parse_protocol("\ufeff" + WANG).sha256 == parse_protocol(WANG).sha256


# ------------------------------------------------------------------ NaN and inf (bug 2)

@pytest.mark.parametrize("old,new,key", [
    ("anticipation_ms = 100", "anticipation_ms = nan", "timing.anticipation_ms"),
    ("miss_timeout_s = 3.0", "miss_timeout_s = nan", "timing.miss_timeout_s"),
    ("home_radius_ndl = 0.12", "home_radius_ndl = nan", "timing.home_radius_ndl"),
    ("max_trend = 0.08", "max_trend = nan", "sections.robot.stop.Seq.max_trend"),
    ("max_cv = 0.12", "max_cv = nan", "sections.robot.stop.Seq.max_cv"),
    ("TL = [0.75, 0.30, -0.05]", "TL = [nan, 0.30, -0.05]", "layout.TL"),
    ("TL = [0.75, 0.30, -0.05]", "TL = [0.75, inf, -0.05]", "layout.TL"),
    ("home = [0.35, 0.00, -0.45]", "home = [0.35, -inf, -0.45]", "layout.home"),
])
def test_nan_and_inf_are_refused(old, new, key):
    assert old in WANG
    msg = _one_line_error(parse_protocol, WANG.replace(old, new, 1), "bad.toml")
    assert msg.startswith("bad.toml: ") and f"'{key}'" in msg


# ------------------------------------------------------------------ layout and name (bug 3)

@pytest.mark.parametrize("old,new,key,why", [
    ("TL = [0.75, 0.30, -0.05]", "TL = [75, 30, -5]", "layout.TL", "1.0 arm lengths"),
    ("TL = [0.75, 0.30, -0.05]", "TL = [0.75, 0.75, 0.0]", "layout.TL", "1.0 arm lengths"),
    ("home = [0.35, 0.00, -0.45]", "home = [0.0, 0.0, -1.5]", "layout.home", "1.0 arm lengths"),
    ("TM = [0.75, 0.00, -0.05]", "TM = [0.75, 0.30, -0.05]", "layout.TM", "same place as TL"),
    ("home = [0.35, 0.00, -0.45]", "home = [0.75, 0.00, -0.40]", "layout.home",
     "on target BM"),
    ('name = "wang2021"', 'name = ""', "study.name", "non-empty"),
    ('name = "wang2021"', 'name = "   "', "study.name", "non-empty"),
])
def test_layout_and_name_are_checked(old, new, key, why):
    assert old in WANG
    msg = _one_line_error(parse_protocol, WANG.replace(old, new, 1), "bad.toml")
    assert msg.startswith("bad.toml: ") and f"'{key}'" in msg and why in msg


# ------------------------------------------------------------------ sections (bugs 4, 5)

def _without_section(text: str, name: str) -> str:
    start = text.index(f"[sections.{name}]")
    end = text.index("[", text.index(f"[sections.{name}.stop]") + 1)
    end = text.index("\n[", end)  # after the stop table's rows
    return text[:start] + text[end + 1:]


@pytest.mark.parametrize("missing", ["robot", "human"])
def test_both_sections_are_required(missing):
    text = _without_section(WANG, missing)
    assert f"[sections.{missing}]" not in text
    msg = _one_line_error(parse_protocol, text, "bad.toml")
    assert f"'sections.{missing}'" in msg and "both sections" in msg


def test_a_test_listed_twice_in_a_section_says_so():
    old = '[sections.human]\ntests = ["Seq", "RxnS", "RxnM"]'
    assert old in WANG
    msg = _one_line_error(parse_protocol,
                          WANG.replace(old, '[sections.human]\ntests = ["Seq", "Seq"]'), "bad.toml")
    assert "'sections.human.tests'" in msg and "lists 'Seq' twice" in msg


# ------------------------------------------------------------------ rig keys (bug 6)

@pytest.mark.parametrize("old,new,key", [
    ("[loop]\n", "[loop]\nextra = 1\n", "loop.extra"),
    ("[robot.control]", "[robot.control]\nkpp = 3", "robot.control.kpp"),
    ("[targets.human]\n", "[targets.human]\nplane_y_m = 0.1\n", "targets.human.plane_y_m"),
    ("[[linkage.joint]]\n", "[[linkage.joint]]\nzero = 1\n", "linkage.joint[1].zero"),
    ("[loop]\n", "speed = 2\n[loop]\n", "speed"),
])
def test_rig_unknown_keys_are_refused(tmp_path, old, new, key):
    assert old in RIG
    bad = tmp_path / "rig.toml"
    bad.write_text(RIG.replace(old, new, 1))
    msg = _one_line_error(load_rig, bad)
    assert msg.startswith(f"{bad}: key '{key}': not a known key; allowed: ")


# ------------------------------------------------------------------ unknown protocol (bug 7)

def test_unknown_protocol_name_lists_the_known_ones(tmp_path):
    msg = _one_line_error(load_protocol, "wang2012")
    assert "wang2012: protocol file not found" in msg and "known protocols: short, wang2021" in msg
    msg = _one_line_error(load_protocol, tmp_path / "nope.toml")
    assert "known protocols: short, wang2021" in msg and "rig_default" not in msg
