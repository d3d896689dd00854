"""Fair reaction trials: an invalid response never changes which target is tested, and the
home check never passes on a position read before the response (issue 14, parts 1 and 2)."""

from batak.board import messages as m
from batak.engine import events as ev
from batak.engine.machine import Phase, ResumePoint, SessionEngine, SessionPlan
from batak.engine.protocol import load_protocol

P = load_protocol("short")
SKIP_TO_RXNM = {(1, "Seq"): ResumePoint(4, (300.0,) * 3), (1, "RxnS"): ResumePoint(3, (300.0,) * 2)}


def rxnm_engine(seed: int, track_home: bool = False) -> tuple[SessionEngine, list]:
    plan = SessionPlan(P, P.section("human"), (None,), 0.6, seed=seed, subject="S01")
    e = SessionEngine(plan, track_home=track_home, calibrated=True, instructed=True,
                      resume=SKIP_TO_RXNM)
    out = e.start()
    if track_home:
        out = e.handle(ev.Effector(tuple(plan.home_m), 0.0))
    assert e.test.name == "RxnM" and e.phase is Phase.SCHEDULED
    return e, out


def scheduled(actions) -> str:
    [s] = [a.msg for a in actions if isinstance(a, ev.Board) and isinstance(a.msg, m.ScheduleOnset)]
    return m.TARGETS[s.target]


def other(name: str) -> str:
    return "BL" if name != "BL" else "TR"


def test_every_invalid_response_re_presents_the_planned_target():
    """Anticipation, anticipation under 100 ms, wrong target and miss, in turn, before every
    valid hit: the stimulus stays until its valid hit, then the next planned one comes."""
    for seed in range(8):
        e, out = rxnm_engine(seed)
        plan = e.trial.plan
        assert len(plan) == P.section("human").tests[2].hits
        presented, valid = [], []
        board_us, host_t = 1_000_000, 10.0
        for _ in plan:
            for response in ("early", "fast", "wrong", "miss", "valid"):
                target = scheduled(out)
                presented.append(target)
                board_us += 2_000_000
                host_t += 5.0
                if response == "early":  # before the onset
                    out = e.handle(ev.Hit(other(target), "button", board_us))
                    assert [a.flag for a in out if isinstance(a, ev.RecordHit)] == ["anticipation"]
                    continue
                e.handle(ev.Tick(host_t))
                e.handle(ev.Onset(target, board_us))
                if response == "miss":
                    out = e.handle(ev.Tick(host_t + P.timing.miss_timeout_s + 0.01))
                    assert [a.flag for a in out if isinstance(a, ev.RecordHit)] == ["miss"]
                    continue
                rt = 50_000 if response == "fast" else 300_000
                hit = other(target) if response == "wrong" else target
                out = e.handle(ev.Hit(hit, "proximity", board_us + rt))
                flags = [a.flag for a in out if isinstance(a, ev.RecordHit)]
                assert flags == [{"fast": "anticipation", "wrong": "wrong_target",
                                  "valid": None}[response]]
                if response == "valid":
                    valid.append(hit)
        assert valid == list(plan)
        assert presented == [t for t in plan for _ in range(5)]


def test_the_plan_is_drawn_up_front_from_the_trial_seed():
    """The planned targets depend on the seed and the trial, not on the responses."""
    plans = {seed: rxnm_engine(seed)[0].trial.plan for seed in range(6)}
    assert len(set(plans.values())) >= 5
    assert rxnm_engine(3)[0].trial.plan == plans[3]
    assert all(set(p) <= set(m.TARGETS) for p in plans.values())


def test_the_home_check_waits_for_a_position_read_after_the_response():
    e, out = rxnm_engine(1, track_home=True)
    home = tuple(e.plan.home_m)
    target = scheduled(out)
    e.handle(ev.Tick(1.0))
    e.handle(ev.Onset(target, 2_000_000))
    out = e.handle(ev.Hit(target, "proximity", 2_300_000))
    # the position the engine last had (at home, before the stroke) does not count
    assert e.phase is Phase.HOME and not any(isinstance(a, ev.Board) and isinstance(
        a.msg, m.ScheduleOnset) for a in out)
    away = tuple(float(v) for v in e.plan.targets_m[target])
    assert e.handle(ev.Effector(away, 1.4)) == [] and e.phase is Phase.HOME
    out = e.handle(ev.Effector(home, 1.9))
    assert e.phase is Phase.SCHEDULED and scheduled(out) == e.trial.plan[1]


def test_targets_come_in_permuted_blocks_across_trials():
    """Every run of six planned targets (across trial boundaries) holds each target once."""
    e, _ = rxnm_engine(5)
    seq = [t for n in range(1, 13) for t in e.plan.target_plan(1, e.test, n)]
    assert seq[:4] == list(e.trial.plan)
    assert len(seq) == 48
    for i in range(0, 48, 6):
        assert sorted(seq[i:i + 6]) == sorted(m.TARGETS)
    assert seq != sorted(seq) and len({tuple(seq[i:i + 6]) for i in range(0, 48, 6)}) > 4
