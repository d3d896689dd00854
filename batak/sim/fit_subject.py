"""Per-subject estimates of the subject model's parameters from a study (``batak sim fit``).

Each estimator inverts one part of the subject model with the model's own functions
(``learning.practice_factor``, ``LearningState``, ``fatigue_factor``, ``reaching``'s Fitts
duration, ``reaction``'s ex-Gaussian as scipy's ``exponnorm``); what a study cannot tell
apart from it (the human practice curve, fatigue, cross-test and reaction shares) is taken
at the base population's centre. The population-level summaries (distributions, transfer,
effects, error rates) are ``fit``'s. ASSUMPTIONS.md ("Fitting a population") says what each
estimate assumes and how far it is biased.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
from scipy import optimize, stats

from batak.sim import surrogate as sg
from batak.sim.fit_data import FitInput
from batak.sim.learning import LearningState, fatigue_factor, practice_factor
from batak.sim.population import DERIVED, Population
from batak.sim.reaching import fitts_duration
from batak.sim.subject_file import CurveParams, FatigueParams, LearningParams, TransferParams

LAPSE_QUANTILE = 0.999
"""The ex-Gaussian is fitted to the onsets below this quantile of itself (a truncated
likelihood, refitted twice), so that lapses do not inflate its tail."""
MAPPINGS = ("joint", "task")
_fitts = np.vectorize(fitts_duration)  # the subject model's Fitts' law, over arrays


def typical(pop: Population) -> dict[str, float]:
    """The population's centre per dotted key, the effects' keys included."""
    out = {k: d.centre for k, d in pop.params.items()}
    for key, (base, effect) in DERIVED.items():
        out[key] = out[base] * getattr(pop.effects, effect)
    return out


def _curve(v: dict[str, float], name: str, model: str) -> CurveParams:
    keys = ("gain", "asymptote", "alpha", "offset", "rate")
    got = {k: v[f"learning.{name}.{k}"] for k in keys if f"learning.{name}.{k}" in v}
    return CurveParams(model, **got)


def _state(base: Population, v: dict[str, float]) -> LearningState:
    """A learning state with the base's curves and shares and no transfer: it counts each
    skill's own practice (a mapping's transfer is what the fit estimates)."""
    learning = LearningParams(*(_curve(v, c, base.curve_models[c]) for c in
                                ("human", "joint", "task")),
                              v["learning.cross_test"], v["learning.reaction_share"])
    return LearningState(learning, TransferParams(0.0, 0.0))


def trial_factors(data: FitInput, base: Population) -> pd.DataFrame:
    """Per trial, in the order run: the practice each skill had before it (``own``; for the
    robot section also ``other``, the other mapping's), the reaction and movement practice
    factors of the human section, and the fatigue factor: the base's curves and fatigue."""
    v = typical(base)
    fatigue = FatigueParams(v["fatigue.max_slowdown"], v["fatigue.tau_h"])
    rows = []
    for _, g in data.trials.groupby("subject", sort=False):
        state = _state(base, v)
        for section, mapping, test, t_s in zip(g["section"], g["mapping"], g["test"],
                                               g["time_on_task_s"], strict=True):
            skill = "human" if section == "human" else mapping
            other = next((m for m in MAPPINGS if m != skill), skill)
            rf, mf = state.split(skill, test)
            rows.append((state.effective_practice(skill, test),
                         state.effective_practice(other, test) if skill != "human" else 0.0,
                         rf, mf, fatigue_factor(fatigue, t_s)))
            state.record_trial(skill, test)
    cols = ["own", "other", "reaction_factor", "movement_factor", "fatigue"]
    return pd.concat([data.trials.reset_index(drop=True),
                      pd.DataFrame(rows, columns=cols)], axis=1)


def movement(strokes: pd.DataFrame) -> dict[str, float]:
    """Fitts' a and b, duration_cv and the trial noise (sd, lag-1 correlation) from one
    subject's strokes: log T = log(a + b ID) + z_trial + e, z centred; ``strokes`` carries
    the trial factors, so durations are put back to the rested, practised person first."""
    y = np.log(strokes["duration_s"].to_numpy(float)
               / (strokes["movement_factor"] * strokes["fatigue"]).to_numpy(float))
    d, w = strokes["distance_m"].to_numpy(float), strokes["width_m"].to_numpy(float)
    trial = pd.factorize(strokes["order"])[0]
    n_trials = trial.max() + 1
    z = np.zeros(n_trials)
    ab = np.array([0.05, 0.1])
    for _ in range(8):  # alternate: (a, b) given the trials' z, then z given (a, b)
        target = np.exp(y - z[trial])
        ab, _ = optimize.curve_fit(lambda dist, a, b: _fitts(dist, w, a, b), d, target,
                                   p0=ab, bounds=([0.0, 0.01], [0.5, 0.5]))
        resid = y - np.log(_fitts(d, w, *ab))
        z = np.bincount(trial, resid, n_trials) / np.bincount(trial, None, n_trials)
        z -= z.mean()
    e = y - np.log(_fitts(d, w, *ab)) - z[trial]
    cv = math.sqrt(float(e @ e) / max(len(e) - n_trials - 2, 1))
    per_trial = np.bincount(trial, None, n_trials)
    var_z = float(np.var(z, ddof=1)) - float(np.mean(cv * cv / per_trial))
    out = {"movement.fitts_a_s": ab[0] * math.exp(cv * cv / 2),  # e has mean -cv^2/2
           "movement.fitts_b_s_per_bit": ab[1] * math.exp(cv * cv / 2),
           "movement.duration_cv": cv,
           "noise.trial_sd": math.sqrt(var_z) if var_z > 0 else math.nan,
           "noise.trial_rho": math.nan}
    if var_z > 0 and n_trials > 3:
        r1 = float(z[1:] @ z[:-1]) / float(z @ z) * float(np.var(z, ddof=1)) / var_z
        out["noise.trial_rho"] = min(max(r1, 0.0), 0.99)
    out["_z"] = z
    out["_trial"] = trial
    return out


def ex_gaussian(onsets: np.ndarray) -> tuple[float, float, float, float]:
    """(mu, sigma, tau, cut): the ex-Gaussian by maximum likelihood on the onsets below
    ``cut``, its own ``LAPSE_QUANTILE`` quantile (truncated likelihood; two passes)."""
    x = np.sort(np.asarray(onsets, float))
    sd = float(np.std(x))
    start = np.array([float(np.mean(x)) - 0.6 * sd, math.log(0.6 * sd), math.log(0.6 * sd)])
    cut = math.inf
    for _ in range(3):
        kept = x[x <= cut]

        def nll(p, kept=kept, cut=cut):
            mu, sigma, tau = p[0], math.exp(p[1]), math.exp(p[2])
            k = tau / sigma
            trunc = stats.exponnorm.logcdf(cut, k, mu, sigma) if math.isfinite(cut) else 0.0
            return -(float(np.sum(stats.exponnorm.logpdf(kept, k, mu, sigma)))
                     - len(kept) * trunc)

        res = optimize.minimize(nll, start, method="Nelder-Mead",
                                options={"xatol": 1e-6, "fatol": 1e-6, "maxiter": 4000})
        start = res.x
        mu, sigma, tau = res.x[0], math.exp(res.x[1]), math.exp(res.x[2])
        cut = float(stats.exponnorm.ppf(LAPSE_QUANTILE, tau / sigma, mu, sigma))
    return mu, sigma, tau, cut


def reaction(strokes: pd.DataFrame, z: np.ndarray, trial: np.ndarray,
             n_choices: int) -> dict[str, float]:
    """The ex-Gaussian of simple RT (RxnS onsets), Hick's b (RxnM's median onset over
    RxnS's, per bit) and the onsets the lapse fit reads (``lapses``), from onsets put back to
    the rested, practised person (each divided by its trial's reaction practice, fatigue and
    noise factors)."""
    scale = (strokes["reaction_factor"] * strokes["fatigue"]).to_numpy(float) * np.exp(z[trial])
    onset = strokes["onset_s"].to_numpy(float) / scale
    simple = onset[(strokes["test"] == "RxnS").to_numpy()]
    choice = onset[(strokes["test"] == "RxnM").to_numpy()]
    mu, sigma, tau, _ = ex_gaussian(simple)
    out = {"reaction.mu_s": mu, "reaction.sigma_s": sigma, "reaction.tau_s": tau,
           "reaction.hick_b_s_per_bit": math.nan, "_onsets": simple}
    if len(choice) >= 10 and n_choices > 1:
        shift = float(np.median(choice)) - float(np.median(simple))
        out["reaction.hick_b_s_per_bit"] = shift / math.log2(n_choices)
        # RxnM's onsets are RxnS's ex-Gaussian moved by the Hick increment (``choice_rt``):
        # on that scale they are more draws of the same lapses
        out["_onsets"] = np.concatenate([simple, choice - shift])
    return out


def lapses(onsets: list[np.ndarray], mu, sigma, tau) -> tuple[float, float, float]:
    """(lapse_p, lapse_mean_s, expected lapses): maximum likelihood of the subject model's
    mixture, (1 - p) x each subject's ex-Gaussian + p x that draw plus an exponential of mean
    m, pooled over the subjects (one p and one m: a lapse or two a subject cannot give each
    their own), the subjects' ex-Gaussians as fitted. Every onset weighs in, not only those
    past a cut. A lapsed onset is normal + two exponentials, of density
    (m g_m - tau g_tau) / (m - tau), g_t the ex-Gaussian's with exponential mean t; m is kept
    above twice the largest tau (a shorter lapse is the ex-Gaussian's own tail)."""
    n = np.array([len(x) for x in onsets])
    x = np.concatenate(onsets)
    mu, sigma, tau = (np.repeat(np.asarray(v, float), n) for v in (mu, sigma, tau))
    core = stats.exponnorm.logpdf(x, tau / sigma, mu, sigma)
    tail = np.log(tau) + core
    floor = 2.0 * float(tau.max())

    def nll(q):  # q: log p, log(m - floor)
        m = floor + math.exp(q[1])
        big = math.log(m) + stats.exponnorm.logpdf(x, m / sigma, mu, sigma)
        with np.errstate(divide="ignore"):
            lapsed = big + np.log(-np.expm1(np.minimum(tail - big, -1e-12))) - np.log(m - tau)
        return -float(np.sum(np.logaddexp(math.log1p(-math.exp(q[0])) + core, q[0] + lapsed)))

    best = min((optimize.minimize(nll, [math.log(0.01), math.log(m0)], method="Nelder-Mead",
                                  bounds=[(math.log(1e-5), math.log(0.2)), (-6.0, 1.6)],
                                  options={"xatol": 1e-4, "fatol": 1e-4})
                for m0 in (0.2, 1.0)), key=lambda r: r.fun)
    p = math.exp(best.x[0])
    return p, floor + math.exp(best.x[1]), p * len(x)


def curve(trials: pd.DataFrame) -> dict[str, float]:
    """One mapping's Seq curve: trial means (fatigue divided out) = C * practice_factor of an
    exponential curve (gain G, rate r) at the mapping's own practice; with the other mapping
    run first its practice enters as transfer, so G here is G * exp(-r * transfer * other)."""
    y = (trials["mean_ms"] / trials["fatigue"]).to_numpy(float)
    n = trials["own"].to_numpy(float)

    def model(n, c, gain, rate):
        return c * practice_factor(CurveParams("exponential", gain, 1.0, rate=rate), n)

    c0 = float(np.mean(y[-10:]))
    p0 = [c0, min(max(y[0] / c0 - 1.0, 0.05), 4.0), 0.1]
    try:
        (c, gain, rate), cov = optimize.curve_fit(model, n, y, p0=p0, max_nfev=20_000,
                                                  bounds=([1e-3, 0.0, 0.001], [1e6, 5.0, 2.0]))
    except (RuntimeError, ValueError):  # no optimum: this curve tells nothing
        return dict.fromkeys(("C", "gain", "rate", "gain_se", "other"), math.nan)
    se = math.sqrt(cov[1, 1]) if np.isfinite(cov[1, 1]) else math.inf
    return {"C": c, "gain": gain, "rate": rate, "gain_se": se,
            "other": float(trials["other"].iloc[0])}


def practised_seq_ms(data: FitInput, base: Population, est: pd.DataFrame) -> pd.DataFrame:
    """Per subject and mapping, the surrogate's Seq stable mean (ms) of the subject with no
    practice excess, lasting slowdown 1, no fatigue or trial noise: what the rig (``RIG_FACTOR``)
    and the person's reaction and movement make of a Seq trial, so that a fitted C over it is
    the mapping's lasting slowdown as ``batak power`` will apply it."""
    v0 = typical(base)
    reps = 8
    m = len(est) * reps
    v = {k: np.full(m, x, float) for k, x in v0.items()}
    for key in est.columns:
        if key in v and est[key].notna().all():
            v[key] = np.repeat(est[key].to_numpy(float), reps)
    for mp in MAPPINGS:
        v[f"learning.{mp}.gain"][:] = 0.0
        v[f"learning.{mp}.asymptote"][:] = 1.0
    v["fatigue.max_slowdown"][:] = 0.0
    v["noise.trial_sd"][:] = 0.0
    trials = sg.simulate(sg.design(data.protocol), v, np.arange(m) % 2 == 0,
                         np.random.default_rng(0))
    out = {mp: 1000.0 * trials.stable_means("Seq", mp).reshape(-1, reps).mean(axis=1)
           for mp in MAPPINGS}
    return pd.DataFrame(out, index=est.index)


def subject_estimates(data: FitInput, base: Population) -> pd.DataFrame:
    """One row per subject: every per-subject estimate (dotted keys), the learning curves'
    C, G and r per mapping, the error tallies and the onsets the lapse fit reads (columns
    starting with '_')."""
    tr = trial_factors(data, base)
    tr["order"] = np.arange(len(tr))
    human = tr[tr["section"] == "human"]
    strokes = data.strokes.merge(human[["subject", "test", "trial", "order", "reaction_factor",
                                        "movement_factor", "fatigue"]],
                                 on=["subject", "test", "trial"]).sort_values("order")
    choice = [t for t in data.protocol.section("human").tests if t.name == "RxnM"]
    n_choices = len(choice[0].targets) if choice else 1
    rows = []
    ok = tr[tr["complete"].astype(bool) & ~tr["excluded"].astype(bool) & tr["mean_ms"].notna()]
    for s in data.subjects.itertuples():
        row: dict[str, float] = {"subject": s.subject, "first": s.first,
                                 "anthropometrics.l1_m": s.l1_m,
                                 "anthropometrics.upper_arm_m": s.upper_arm_m,
                                 "anthropometrics.forearm_m": s.forearm_m}
        mine = strokes[strokes["subject"] == s.subject]
        if len(mine) >= 20 and (mine["test"] == "RxnS").sum() >= 20:
            mv = movement(mine)
            row.update(reaction(mine, mv.pop("_z"), mv.pop("_trial"), n_choices))
            row.update(mv)
        for mp in MAPPINGS:
            seq = ok[(ok["subject"] == s.subject) & (ok["section"] == "robot")
                     & (ok["mapping"] == mp) & (ok["test"] == "Seq")]
            if len(seq) >= 10:
                row.update({f"_{mp}_{k}": x for k, x in curve(seq).items()})
        rows.append(row)
    est = pd.DataFrame(rows).set_index("subject")
    err = data.errors.set_index("subject")
    for col in ("presentations", "anticipations", "choices", "wrong_targets"):
        est[f"_{col}"] = err[col].reindex(est.index)
    if all(f"_{mp}_C" in est for mp in MAPPINGS):
        practised = practised_seq_ms(data, base, est)
        for mp in MAPPINGS:
            est[f"_{mp}_asymptote"] = est[f"_{mp}_C"] / practised[mp]
    return est
