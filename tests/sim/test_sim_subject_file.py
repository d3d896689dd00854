"""Shipped subject files load; bad ones raise ConfigError naming file and key."""

from pathlib import Path

import pytest

from batak.errors import ConfigError
from batak.sim.subject_file import load_subject, load_subjects

SUBJECTS = Path(__file__).resolve().parents[2] / "subjects"
S01_TEXT = (SUBJECTS / "S01.toml").read_text()


def test_six_subjects_load_with_forearm_longer_than_upper_arm():
    subjects = load_subjects(SUBJECTS)
    assert [s.code for s in subjects] == [f"S0{i}" for i in range(1, 7)]
    for s in subjects:
        a = s.anthropometrics
        assert a.forearm_m > a.upper_arm_m > a.l1_m > 0
        assert 0.19 <= s.reaction.mu_s + s.reaction.tau_s <= 0.22  # DOMAIN.md simple RT
        assert 0.12 <= s.reaction.hick_b_s_per_bit <= 0.18
        assert s.learning.human.asymptote == 1.0
        assert s.transfer.joint_to_task > s.transfer.task_to_joint
    # Varied: no two subjects share a simple-RT mean or arm length.
    assert len({round(s.reaction.mu_s + s.reaction.tau_s, 4) for s in subjects}) == 6
    assert len({s.anthropometrics.arm_length_m for s in subjects}) == 6


def test_subject_files_document_their_numbers():
    for path in sorted(SUBJECTS.glob("*.toml")):
        text = path.read_text()
        assert text.count("#") >= 20, path
        assert "DOMAIN.md" in text and "Winter" in text


def write(tmp_path, text, name="S09.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    "old,new,key,allowed",
    [
        ("mu_s = 0.172", 'mu_s = "fast"', "reaction.mu_s", "[0.1, 0.4] s, got 'fast'"),
        ("mu_s = 0.172", "mu_s = 0.9", "reaction.mu_s", "[0.1, 0.4] s, got 0.9"),
        ("forearm_m = 0.335", "forearm_m = -1", "anthropometrics.forearm_m", "[0.22, 0.45] m"),
        (
            'model = "exponential"',
            'model = "sigmoid"',
            "learning.joint.model",
            "'power', 'exponential'",
        ),
        ("joint_to_task = 0.55", "joint_to_task = true", "transfer.joint_to_task",
         "[0, 1], got True"),
        ("tau_h = 1.5", "tau_h = 0", "fatigue.tau_h", "expected a number in [0.1, 50] h, got 0"),
    ],
)
def test_bad_values_name_file_key_and_allowed_values(tmp_path, old, new, key, allowed):
    assert old in S01_TEXT
    path = write(tmp_path, S01_TEXT.replace(old, new, 1))
    with pytest.raises(ConfigError) as info:
        load_subject(path)
    msg = str(info.value)
    assert str(path) in msg and f"'{key}'" in msg and allowed in msg
    assert "\n" not in msg


def test_missing_key(tmp_path):
    path = write(tmp_path, S01_TEXT.replace("hick_b_s_per_bit = 0.150", ""))
    with pytest.raises(ConfigError, match=r"S09\.toml: key 'reaction\.hick_b_s_per_bit': missing; "
                                          r"expected a number in \[0, 0\.3\] s/bit$"):
        load_subject(path)


def test_unknown_key_lists_allowed_keys(tmp_path):
    path = write(tmp_path, S01_TEXT.replace("[noise]", "[noise]\ntrial_mean = 1.0"))
    with pytest.raises(ConfigError) as info:
        load_subject(path)
    assert "'noise.trial_mean'" in str(info.value) and "trial_rho" in str(info.value)


def test_missing_table(tmp_path):
    text = S01_TEXT.split("[fatigue]")[0]
    with pytest.raises(ConfigError, match="key 'fatigue': missing; expected a table"):
        load_subject(write(tmp_path, text))


def test_invalid_toml_is_wrapped(tmp_path):
    path = write(tmp_path, "code = \n")
    with pytest.raises(ConfigError) as info:
        load_subject(path)
    assert str(path) in str(info.value)
    assert info.value.__cause__ is not None


def test_missing_file_and_empty_directory(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        load_subject(tmp_path / "nope.toml")
    with pytest.raises(ConfigError, match="no subject files"):
        load_subjects(tmp_path)


def test_duplicate_codes_rejected(tmp_path):
    write(tmp_path, S01_TEXT, "A.toml")
    write(tmp_path, S01_TEXT, "B.toml")
    with pytest.raises(ConfigError, match=r"B\.toml: key 'code': must be unique, 'S01' is also in"):
        load_subjects(tmp_path)


def test_params_are_frozen():
    s = load_subject(SUBJECTS / "S02.toml")
    with pytest.raises(AttributeError):
        s.reaction.mu_s = 0.1  # type: ignore[misc]
