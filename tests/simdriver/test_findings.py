"""The default simulated subjects reproduce the paper's findings (issue 14, part 3), measured
on a six-subject wang2021 demo run through the CLI; see batak/sim/ASSUMPTIONS.md."""

import subprocess
import sys

import pytest

from tests.simdriver.findings import measure

SEED = 7


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    db = str(tmp_path_factory.mktemp("findings") / "demo.sqlite")
    proc = subprocess.run([sys.executable, "-m", "batak", "demo", "--db", db, "--seed",
                           str(SEED)], capture_output=True, text=True, check=True)
    return proc.stdout, measure(db)


def test_demo_says_its_mapping_effects_are_assumptions(demo):
    out, _ = demo
    [line] = [x for x in out.splitlines() if "assumptions" in x]
    assert "subject files" in line and "not findings" in line


@pytest.mark.parametrize("test", ["Seq", "RxnS", "RxnM"])
def test_after_adaptation_the_mapping_does_not_change_the_stable_means(demo, test):
    _, f = demo
    assert f[f"paired_p_{test}"] > 0.05, f
    assert abs(f[f"joint_over_task_{test}"] - 1.0) < 0.05, f


@pytest.mark.parametrize("mapping", ["joint", "task"])
def test_robot_rxns_stable_means_almost_match_the_human_section(demo, mapping):
    _, f = demo
    assert 0.85 <= f[f"robot_over_human_RxnS_{mapping}"] <= 1.15, f


def test_the_task_mapping_is_learnt_faster(demo):
    _, f = demo
    assert f["first10_gap_task"] < f["first10_gap_joint"], f


def test_joint_first_subjects_adapt_to_the_second_mapping_more_quickly_and_smoothly(demo):
    _, f = demo
    assert f["second_gap_joint_first"] < f["second_gap_task_first"], f
    assert f["second_sd_joint_first"] < f["second_sd_task_first"], f


def test_joint_mapping_paths_are_higher_than_the_robots_and_task_paths_closer(demo):
    _, f = demo
    joint = f["joint_human_peak_height_ndl"] - f["joint_robot_peak_height_ndl"]
    task = f["task_human_peak_height_ndl"] - f["task_robot_peak_height_ndl"]
    assert joint > 0 and abs(task) < abs(joint), f


@pytest.mark.parametrize("test", ["Seq", "RxnS", "RxnM"])
def test_the_joint_mappings_paths_are_less_straight_than_the_task_mappings(demo, test):
    _, f = demo
    assert f[f"joint_{test}_human_straightness"] > f[f"task_{test}_human_straightness"], f


def test_with_the_task_mapping_subject_and_robot_paths_match_more_closely(demo):
    """Over all the last five trials of each mapping: per test, Seq's differences are within
    the robot's spread (at seeds 5 and 9 of 0-11 the task mapping's was the larger)."""
    _, f = demo
    assert abs(f["task_human_straightness"] - f["task_robot_straightness"]) < \
        abs(f["joint_human_straightness"] - f["joint_robot_straightness"]), f


@pytest.mark.xfail(strict=True, reason="the simulated robot's tracking (eq. 9's lagged velocity "
                   "feed-forward overshoots, the joints' bandwidths and the limiter bow) makes its "
                   "paths the less straight ones under both mappings; neither stiffer gains nor a "
                   "compensating subject fixes it for the paper's reason "
                   "(batak/sim/ASSUMPTIONS.md, 'Known differences'; test_tracking.py)")
@pytest.mark.parametrize("test", ["Seq", "RxnS", "RxnM"])
def test_joint_mapping_paths_are_less_straight_than_the_robots(demo, test):
    _, f = demo
    assert f[f"joint_{test}_human_straightness"] > f[f"joint_{test}_robot_straightness"], f
