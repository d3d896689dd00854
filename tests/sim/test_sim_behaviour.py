"""SimulatedSubject: seeded, behaviourally plausible responses for the driver."""

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from batak.sim import SimulatedSubject, load_subject, load_subjects
from batak.sim.power import SEQ_ORDER, default_layout
from batak.sim.reaching import inside_sphere

SUBJECTS = Path(__file__).resolve().parents[2] / "subjects"
LAYOUT = default_layout()
T, HOME, R = LAYOUT.targets, LAYOUT.home, LAYOUT.detect_radius_m
NAMES = list(T)


def subject(code="S02", seed=0, **reaction):
    params = load_subject(SUBJECTS / f"{code}.toml")
    if reaction:
        params = replace(params, reaction=replace(params.reaction, **reaction))
    return SimulatedSubject(params, np.random.default_rng(seed))


def rxn_trial(s, test, section="human", mapping=None, rng=None):
    s.start_trial(test, section, mapping)
    out = []
    for i in range(10):
        target = "TM" if test == "RxnS" else NAMES[i % 6]
        out.append(s.respond(target, T, HOME, 1 if test == "RxnS" else 6, R))
    return out


def seq_trial(s, section="human", mapping=None):
    s.start_trial("Seq", section, mapping)
    prev, pos, out = None, HOME, []
    for name in SEQ_ORDER:
        prev = s.seq_movement(name, T, pos, R, previous=prev)
        pos = prev.movement.end
        out.append(prev)
    return out


def history(seed):
    s = subject("S05", seed)
    rs = [r for _ in range(5) for r in rxn_trial(s, "RxnM")] + seq_trial(s, "robot", "joint")
    return [(r.kind, r.aimed_target, r.reaction_s, r.hit_s, r.movement.end.tolist()) for r in rs]


def test_same_seed_same_behaviour():
    assert history(42) == history(42)
    assert history(42) != history(43)


def test_choice_reaction_slower_than_simple():
    s = subject(anticipation_p=0.0, wrong_target_p=0.0, lapse_p=0.0)
    simple = [r.reaction_s for _ in range(40) for r in rxn_trial(s, "RxnS")]
    choice = [r.reaction_s for _ in range(40) for r in rxn_trial(s, "RxnM")]
    p = s.params.reaction
    assert np.mean(choice) - np.mean(simple) == pytest.approx(
        p.hick_b_s_per_bit * math.log2(6), rel=0.25
    )
    assert np.mean(simple) == pytest.approx(p.mu_s + p.tau_s, rel=0.15)


def test_hits_follow_the_path_into_the_detection_sphere():
    s = subject(anticipation_p=0.0, wrong_target_p=0.0, lapse_p=0.0)
    for r in rxn_trial(s, "RxnM"):
        assert r.kind == "hit" and r.hit_target == r.target
        np.testing.assert_allclose(r.movement.start, HOME)
        assert r.reaction_s >= 0.1
        assert r.reaction_s < r.hit_s < r.movement.end_s
        assert r.hit_s == pytest.approx(r.movement.entry_time(T[r.target], R))
        assert inside_sphere(r.movement.position_at(r.hit_s + 1e-6), T[r.target], R)
        assert not inside_sphere(r.movement.position_at(r.hit_s - 1e-4), T[r.target], R)
        # Resting at the end, moving in between.
        assert np.linalg.norm(r.movement.end - np.asarray(T[r.target])) < 0.05


def test_whole_response_fast_path_matches_a_1khz_stepwise_loop():
    s = subject("S03", 5)
    for r in rxn_trial(s, "RxnM"):
        t_stim = 12.3456  # stimulus onset on the driver's clock
        times, pos = r.movement.sample(1000.0, t_ref=t_stim)
        center = T[r.aimed_target]
        step_hit = next(
            (t for t, p in zip(times, pos, strict=True) if inside_sphere(p, center, R)), None
        )
        assert (
            r.movement.first_sample_inside(T[r.aimed_target], R, 1000.0, t_ref=t_stim) == step_hit
        )
        if r.hit_s is not None and step_hit is not None:
            assert 0 <= step_hit - (t_stim + r.hit_s) < 1e-3 + 1e-9


def test_anticipations_and_wrong_targets_at_their_rates():
    s = subject(anticipation_p=0.05, wrong_target_p=0.08, lapse_p=0.0)
    rs = [r for _ in range(300) for r in rxn_trial(s, "RxnM")]
    kinds = [r.kind for r in rs]
    assert kinds.count("anticipation") / len(rs) == pytest.approx(0.05, abs=0.015)
    assert kinds.count("wrong_target") / len(rs) == pytest.approx(0.08, abs=0.02)
    for r in rs:
        if r.kind == "anticipation":
            assert r.hit_s < 0.1
        if r.kind == "wrong_target":
            assert r.aimed_target != r.target and r.hit_target == r.aimed_target
    # Simple reaction has nothing to confuse.
    simple = [r.kind for _ in range(100) for r in rxn_trial(s, "RxnS")]
    assert "wrong_target" not in simple


def test_lapses_past_the_timeout_are_misses():
    s = subject(lapse_p=1.0, lapse_mean_s=2.0, anticipation_p=0.0)
    s.start_trial("RxnS", "human")
    rs = [s.respond("TM", T, HOME, 1, R, timeout_s=1.0) for _ in range(200)]
    misses = [r for r in rs if r.kind == "miss"]
    assert 0.4 < len(misses) / len(rs) < 0.9
    assert all(r.hit_target is None and r.hit_s > 1.0 for r in misses)


def test_robot_section_slower_and_the_slowdown_shrinks_with_practice():
    """Slow at first; adapted, about as fast as in the human section (ASSUMPTIONS.md)."""
    s = subject("S04", 1)
    human = np.mean([r.hit_s for _ in range(20) for r in seq_trial(s)[1:]])
    robot = [np.mean([r.hit_s for r in seq_trial(s, "robot", "joint")[1:]]) for _ in range(60)]
    assert np.mean(robot[:5]) > 1.5 * human
    assert np.mean(robot[:5]) > np.mean(robot[-10:]) > 0.85 * human
    assert np.mean(robot[-10:]) < 1.15 * human
    assert np.std(robot[-10:]) < np.std(robot[:10])  # adaptation: per-trial means converge


def test_seq_is_dominated_by_movement_not_decision():
    s = subject()
    for _ in range(5):
        rs = seq_trial(s)
        for r in rs[1:]:
            stroke = r.hit_s - r.reaction_s
            assert stroke > r.reaction_s > 0
            assert r.hit_s < 0.6  # no Hick-Hyman term in Seq


def test_mapping_order_changes_adaptation_to_the_second_mapping():
    """Joint-first subjects are faster on their first task trials than task-first on joint."""
    params = load_subject(SUBJECTS / "S02.toml")
    same = replace(params, learning=replace(params.learning, task=params.learning.joint))

    def second_block(order, seed):
        s = SimulatedSubject(same, np.random.default_rng(seed))
        for _ in range(30):
            s.start_trial("Seq", "robot", order[0])
        return np.mean(
            [np.mean([r.hit_s for r in seq_trial(s, "robot", order[1])[1:]]) for _ in range(10)]
        )

    jt = np.mean([second_block(("joint", "task"), k) for k in range(8)])
    tj = np.mean([second_block(("task", "joint"), k) for k in range(8)])
    assert jt < tj


def test_return_home_ends_at_home_after_the_stroke():
    s = subject()
    for r in rxn_trial(s, "RxnS"):
        back = s.return_home(r, HOME)
        assert back.onset_s >= r.movement.end_s
        np.testing.assert_allclose(back.end, HOME)
        np.testing.assert_allclose(back.start, r.movement.end)
        np.testing.assert_allclose(back.position_at(back.end_s + 1.0), HOME)


def test_fatigue_slows_late_trials():
    s = subject("S01", 3, anticipation_p=0.0, wrong_target_p=0.0, lapse_p=0.0)
    early = s.start_trial("RxnS", "human", session_time_s=0.0)
    late = s.start_trial("RxnS", "human", session_time_s=5 * 3600)
    assert late.fatigue_factor > 1.15 > early.fatigue_factor == 1.0


def test_every_subject_runs_both_sections():
    for params in load_subjects(SUBJECTS):
        s = SimulatedSubject(params, np.random.default_rng(9))
        for section, mapping in (("human", None), ("robot", "task"), ("robot", "joint")):
            assert all(r.hit_s is not None for r in seq_trial(s, section, mapping))
            assert len(rxn_trial(s, "RxnM", section, mapping)) == 10
            assert np.linalg.norm(np.asarray(T["TL"])) < params.anthropometrics.reach_m


@pytest.mark.parametrize(
    "args",
    [
        ("Seq", "human", "joint"),
        ("Seq", "robot", None),
        ("Seq", "robot", "both"),
        ("Tap", "human", None),
        ("Seq", "lab", None),
    ],
)
def test_start_trial_rejects_bad_conditions(args):
    with pytest.raises(ValueError):
        subject().start_trial(*args)


def test_calls_out_of_order_raise():
    s = subject()
    with pytest.raises(ValueError, match="start_trial"):
        s.respond("TM", T, HOME, 1, R)
    s.start_trial("Seq", "human")
    with pytest.raises(ValueError, match="start_trial"):
        s.respond("TM", T, HOME, 1, R)
    s.start_trial("RxnS", "human")
    with pytest.raises(ValueError, match="not among targets"):
        s.respond("XX", T, HOME, 1, R)
    with pytest.raises(TypeError):
        SimulatedSubject(s.params, 42)  # type: ignore[arg-type]


def test_off_target_landings_get_a_corrective_submovement():
    params = load_subject(SUBJECTS / "S01.toml")
    sloppy = replace(params, movement=replace(params.movement, endpoint_sd_m=0.03))
    s = SimulatedSubject(sloppy, np.random.default_rng(2))
    rs = [r for _ in range(10) for r in rxn_trial(s, "RxnS")]
    corrected = [r for r in rs if len(r.movement.segments) == 2 and r.kind == "hit"]
    assert corrected
    for r in corrected:
        first, second = r.movement.segments
        assert first.path.entry_time(T["TM"], R) is None
        assert second.onset_s > first.end_s and second.onset_s < r.hit_s
        np.testing.assert_allclose(r.movement.end, T["TM"])
        times, pos = r.movement.sample(1000.0, t_ref=3.0)
        step_hit = next(
            (t for t, p in zip(times, pos, strict=True) if inside_sphere(p, T["TM"], R))
        )
        assert r.movement.first_sample_inside(T["TM"], R, 1000.0, t_ref=3.0) == step_hit
