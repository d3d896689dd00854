"""A population fitted to a study (``batak sim fit``): distributions, effects, uncertainty.

``fit_subject`` estimates each subject's parameters; here they become the population's
between-subject distributions, in the population file's own kinds (a ``normal`` key's mean and
sd over subjects, a ``lognormal`` key's median and sd of the log), the mapping effects, the
transfer by order and the error rates. Each fitted value gets a 95 % interval from a bootstrap
over subjects (seeded; subjects resampled within their mapping order, so every resample has
both orders). What the study does not identify keeps the base population's distribution, and
the result says so per key (``ParamFit.status``: fitted, centre (its spread kept) or kept).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import pandas as pd

from batak.sim.fit_data import FitInput
from batak.sim.fit_subject import MAPPINGS, lapses, subject_estimates
from batak.sim.population import Dist, Population

BOOTSTRAP = 200
"""Bootstrap resamples of the subjects (the intervals' Monte-Carlo error is a few per cent)."""
MIN_VALUES = 3
"""Per-subject values a distribution is fitted from (a centre and a spread)."""
MIN_LAPSES = 15
"""Lapses the fit must expect among the onsets to write the lapse keys: with fewer a rate is
not known within a factor 1.5 (its relative se is about 1/sqrt(lapses)), and a four-subject
pilot at the shipped rate (0.6 % of about 240 onsets a subject) has about 6."""
LAPSE_COUNT = "#lapses"
SHOWN = 2.0
"""A second mapping's Seq gain under this many standard errors (curve_fit's) shows no practice
left: its transfer is then only known to be at least what would leave that much."""
CENSORED = "#censored"
EFFECTS = ("joint_over_task_asymptote", "task_over_joint_rate")
DIRECT = ("anthropometrics.l1_m", "anthropometrics.upper_arm_m", "anthropometrics.forearm_m",
          "reaction.mu_s", "reaction.sigma_s", "reaction.tau_s", "reaction.hick_b_s_per_bit",
          "movement.fitts_a_s", "movement.fitts_b_s_per_bit", "movement.duration_cv",
          "noise.trial_sd", "noise.trial_rho")
"""Keys whose per-subject estimates are their distribution's sample directly."""
HOW = {
    "anthropometrics": "the subjects' recorded arm lengths",
    "reaction": "ex-Gaussian ML of the human RxnS onsets (motion onset in the samples)",
    "reaction.hick_b_s_per_bit": "human RxnM over RxnS median onset, per bit",
    "reaction.anticipation_p": "anticipations per RxnS/RxnM presentation, both sections",
    "reaction.wrong_target_p": "wrong targets per RxnM presentation, both sections",
    "reaction.lapse_p": "mixture ML on the human RxnS and RxnM onsets (RxnM's moved by "
                        "Hick's increment), pooled over subjects; no spread fitted",
    "reaction.lapse_mean_s": "the same mixture's exponential lapse mean",
    "movement": "Fitts' law on the human RxnS/RxnM strokes' durations and distances",
    "noise": "the trials' shared log-duration offsets of the human RxnS/RxnM strokes",
    "learning.joint.gain": "robot Seq curve of the subjects who ran joint first",
    "learning.task.gain": "robot Seq curve of the subjects who ran task first",
    "learning.joint.rate": "robot Seq curves (exponential, learning.practice_factor)",
    "learning.task.asymptote": "robot Seq practised level over the surrogate's at slowdown 1",
    "transfer": "the second mapping's Seq gain against the first-run subjects' gain",
}
KEPT = {
    "learning.human": "the human section's familiarisation is not fitted",
    "learning.cross_test": "not separable from the curves by a study of this design",
    "learning.reaction_share": "not separable from the curves by a study of this design",
    "fatigue": "not separable from practice by a study of this design",
    "movement.endpoint_sd_m": "not fitted", "movement.seq_dwell_s": "not fitted",
    "movement.return_pause_s": "not fitted", "movement.robot_path_share": "not fitted",
}


@dataclass(frozen=True)
class ParamFit:
    """One key's outcome: ``status`` fitted / centre (spread kept) / kept, how, the values
    written, their bootstrap intervals (NaN where kept) and the subjects behind them."""

    key: str
    status: str
    how: str
    centre: float
    spread: float
    centre_ci: tuple[float, float] = (math.nan, math.nan)
    spread_ci: tuple[float, float] = (math.nan, math.nan)
    n: int = 0


def _how(key: str, table: dict[str, str]) -> str | None:
    while key:
        if key in table:
            return table[key]
        key = key.rpartition(".")[0]
    return None


def _dist(kind: str, x: np.ndarray) -> tuple[float, float]:
    """(centre, spread) of per-subject values as a ``kind`` distribution's parameters."""
    x = x[np.isfinite(x)]
    if kind == "lognormal":
        lx = np.log(x[x > 0])
        return float(np.exp(np.mean(lx))), float(np.std(lx, ddof=1)) if len(lx) > 1 else math.nan
    return float(np.mean(x)), float(np.std(x, ddof=1)) if len(x) > 1 else math.nan


def _rate(k: np.ndarray, n: np.ndarray) -> tuple[float, float]:
    """A per-presentation rate's lognormal (median, sd_log) by moments: the between-subject
    variance is the observed one less the binomial part (NaN spread when nothing is left)."""
    p = k.sum() / n.sum()
    if p <= 0:
        return math.nan, math.nan
    var_between = float(np.var(k / n, ddof=1)) - float(np.mean(p * (1 - p) / n))
    if var_between <= 0:
        return p, math.nan
    sd_log = math.sqrt(math.log1p(var_between / p**2))
    return p / math.exp(sd_log**2 / 2), sd_log


def summarise(est: pd.DataFrame, base: Population) -> dict[str, tuple[float, float, int]]:
    """key -> (centre, spread, subjects) of everything these subjects identify; an effect's
    spread is NaN (effects are single numbers)."""
    out: dict[str, tuple[float, float, int]] = {}

    def put(key, x):
        x = np.asarray(x, float)
        n = int(np.isfinite(x).sum())
        if n >= MIN_VALUES:
            out[key] = (*_dist(base.params[key].kind, x), n)

    for key in DIRECT:
        if key in est:
            put(key, est[key])
    for key, k, n in (("reaction.anticipation_p", "_anticipations", "_presentations"),
                      ("reaction.wrong_target_p", "_wrong_targets", "_choices")):
        centre, spread = _rate(est[k].to_numpy(float), est[n].to_numpy(float))
        if math.isfinite(centre):
            out[key] = (centre, spread, len(est))
    _lapses(est, base, out)
    if not all(f"_{mp}_C" in est for mp in MAPPINGS):
        return out
    first = {mp: est[est["first"] == mp] for mp in MAPPINGS}
    for mp in MAPPINGS:  # a mapping's curve where it ran first: no transfer in it
        put(f"learning.{mp}.gain", first[mp][f"_{mp}_gain"])
    put("learning.joint.rate", first["joint"]["_joint_rate"])
    put("learning.task.asymptote", est["_task_asymptote"])
    rate = {mp: _geomean(first[mp][f"_{mp}_rate"]) for mp in MAPPINGS}
    gain = {mp: _geomean(first[mp][f"_{mp}_gain"]) for mp in MAPPINGS}
    if all(math.isfinite(rate[mp]) for mp in MAPPINGS):
        out["task_over_joint_rate"] = (rate["task"] / rate["joint"], math.nan, len(est))
    ratio = est["_joint_asymptote"] / est["_task_asymptote"]
    out["joint_over_task_asymptote"] = (_geomean(ratio), math.nan, int(ratio.notna().sum()))
    for source, target in (("joint", "task"), ("task", "joint")):
        second = first[source]  # these ran `target` second, after `source`
        left = second[f"_{target}_gain"].to_numpy(float)
        bound = SHOWN * second[f"_{target}_gain_se"].to_numpy(float)
        share = (-np.log(np.maximum(left, bound) / gain[target])
                 / (rate[target] * second[f"_{target}_other"].to_numpy(float)))
        key = f"transfer.{source}_to_{target}"
        put(key, np.clip(share, 0.0, 1.0))
        out[key + CENSORED] = (float(np.sum(left < bound)), math.nan, len(second))
    return out


def _geomean(x) -> float:
    """Geometric mean of the positive finite values (NaN if none)."""
    x = np.asarray(x, float)
    x = x[np.isfinite(x) & (x > 0)]
    return float(np.exp(np.mean(np.log(x)))) if len(x) else math.nan


def _lapses(est: pd.DataFrame, base: Population, out: dict) -> None:
    """Pooled lapse rate and mean (``fit_subject.lapses``), written when the fit expects at
    least ``MIN_LAPSES`` lapses among these subjects' onsets (with fewer the keys are kept,
    and the file says how many it expected). No spread: a lapse or two a subject cannot tell
    subjects apart, so the base's is kept, and the pooled values (means over subjects) become
    a lognormal's median by it."""
    if "_onsets" not in est:
        return
    e = est.dropna(subset=["reaction.tau_s"])
    if len(e) < MIN_VALUES:
        return
    p, mean_s, expected = lapses(list(e["_onsets"]), e["reaction.mu_s"],
                                 e["reaction.sigma_s"], e["reaction.tau_s"])
    out[LAPSE_COUNT] = (expected, math.nan, len(e))
    if expected >= MIN_LAPSES:
        for key, value in (("reaction.lapse_p", p), ("reaction.lapse_mean_s", mean_s)):
            d = base.params[key]
            median = value / math.exp(d.spread**2 / 2) if d.kind == "lognormal" else value
            out[key] = (median, math.nan, len(e))


def bootstrap(est: pd.DataFrame, base: Population, n_boot: int, seed: int
              ) -> dict[str, np.ndarray]:
    """key -> (n_boot, 2) centres and spreads of the resamples (NaN where not identified)."""
    rng = np.random.default_rng(seed)
    groups = [np.flatnonzero((est["first"] == mp).to_numpy()) for mp in MAPPINGS]
    draws: dict[str, np.ndarray] = {}
    for b in range(n_boot):
        idx = np.concatenate([rng.choice(g, len(g)) for g in groups if len(g)])
        with np.errstate(all="ignore"):
            got = summarise(est.iloc[idx], base)
        for key, (c, s, _) in got.items():
            draws.setdefault(key, np.full((n_boot, 2), np.nan))[b] = (c, s)
    return draws


def _ci(x: np.ndarray) -> tuple[float, float]:
    x = x[np.isfinite(x)]
    return (math.nan, math.nan) if not len(x) else tuple(map(float, np.percentile(x, [2.5, 97.5])))


def fit_population(data: FitInput, base: Population, seed: int = 0,
                   n_boot: int = BOOTSTRAP) -> tuple[Population, list[ParamFit]]:
    """The population fitted to ``data`` (``base`` for what it does not identify) and one
    ``ParamFit`` per key and effect."""
    est = subject_estimates(data, base)
    with np.errstate(all="ignore"):
        point = summarise(est, base)
    draws = bootstrap(est, base, n_boot, seed)
    params = dict(base.params)
    effects = base.effects
    fits = []
    for key in [*base.params, *EFFECTS]:
        old = base.params.get(key)
        if key not in point or (old is not None and old.kind == "fixed"):
            why = "fixed in the base population" if key in point else \
                _how(key, KEPT) or _unidentified(key, point)
            value = getattr(base.effects, key) if old is None else old.centre
            fits.append(ParamFit(key, "kept", why, value, math.nan if old is None else old.spread))
            continue
        centre, spread, n = point[key]
        censored = int(point.get(key + CENSORED, (0,))[0])
        if censored:
            note = (f"{censored} of the {n} subjects who ran it second had no practice left "
                    f"on the second mapping, so theirs is only a lower bound")
            if 2 * censored > n:
                fits.append(ParamFit(key, "kept", note, old.centre, old.spread, n=n))
                continue
        d = draws.get(key, np.full((1, 2), np.nan))
        if old is None:
            effects = replace(effects, **{key: float(np.clip(centre, 0.2, 5.0))})
            fits.append(ParamFit(key, "fitted", "per-subject ratio, geometric mean",
                                 getattr(effects, key), math.nan, _ci(d[:, 0]), n=n))
            continue
        new = _clipped(old, centre, spread)
        params[key] = new
        status = "fitted" if math.isfinite(spread) else "centre"
        how = _how(key, HOW) or ""
        fits.append(ParamFit(key, status, how + (f"; {note}" if censored else ""),
                             new.centre, new.spread,
                             _ci(d[:, 0]), _ci(d[:, 1]) if status == "fitted"
                             else (math.nan, math.nan), n))
    pop = replace(base, params=params, effects=effects, source="")
    return pop, fits


def _unidentified(key: str, point: dict) -> str:
    if key.startswith("reaction.lapse_") and LAPSE_COUNT in point:
        expected, _, n = point[LAPSE_COUNT]
        return (f"{expected:.1f} lapses expected in the {n} subjects' onsets, under the "
                f"{MIN_LAPSES} a rate and mean need (ASSUMPTIONS.md)")
    return "the study did not identify it"


def _clipped(old: Dist, centre: float, spread: float) -> Dist:
    """The fitted distribution in the base's kind, inside the population file's ranges (a
    spread not identified keeps the base's)."""
    if old.kind == "fixed":
        return old
    lo = max(old.lo, 1e-9) if old.kind == "lognormal" else old.lo
    top = 2.0 if old.kind == "lognormal" else max(old.hi - old.lo, 0.0)
    spread = old.spread if not math.isfinite(spread) else min(max(spread, 0.0), top)
    return replace(old, centre=float(min(max(centre, lo), old.hi)), spread=float(spread))


def fit_record(fits: list[ParamFit], data: FitInput, base: Population, seed: int,
               n_boot: int) -> dict:
    """The ``[fit]`` table of the fitted population file (see ``population.FIT``)."""
    params = {}
    for f in fits:
        row: dict = {"status": f.status, "how": f.how, "subjects": f.n}
        for name, ci in (("centre_95", f.centre_ci), ("spread_95", f.spread_ci)):
            if all(math.isfinite(x) for x in ci):
                row[name] = [float(f"{x:.5g}") for x in ci]
        params[f.key] = row
    return {"study": data.study_name or "", "database": data.source,
            "base": base.source or "population", "subjects": len(data.subjects),
            "seed": seed, "bootstrap": n_boot, "param": params}
