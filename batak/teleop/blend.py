"""The bumpless mapping switch: for a moment after a switch the command goes from the old
mapping's output to the new one's, theta = old + alpha (new - old), alpha rising by
``step`` a tick (``blend_time_s`` in all) but never moving the command by more than
``max_step`` a tick (``blend_rate_rad_s``) when the two outputs are far apart.

One implementation, ``blend_tick``: the 1 kHz loop calls it each tick of a blend, and
``Blend.commands`` runs it over a whole chunk of ticks for the simulation.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class BlendTerms(NamedTuple):
    step: float
    """alpha's rise a tick: one period over the blend time."""
    max_step: float
    """rad a tick: the most the blend may move the command by (its rate limit)."""


def blend_terms(loop) -> BlendTerms:
    """From a rig's ``LoopConfig``."""
    return BlendTerms(1.0 / max(1, round(loop.blend_time_s / loop.period_s)),
                      loop.blend_rate_rad_s * loop.period_s)


def blend_tick(q: BlendTerms, alpha: float, old, new):
    """One tick: (alpha after it, the command). alpha reaching 1 ends the blend; the
    command is then ``new`` itself."""
    gap = 0.0
    for i in range(4):
        gap = max(gap, abs(new[i] - old[i]))
    step = q.step if gap * q.step <= q.max_step else q.max_step / gap
    alpha = min(1.0, alpha + step)
    if alpha >= 1.0:
        return alpha, new
    return alpha, tuple(old[i] + alpha * (new[i] - old[i]) for i in range(4))


class Blend:
    """A blend from mapping ``old`` to ``new`` under way (alpha so far), over arrays."""

    def __init__(self, old, new, terms: BlendTerms, alpha: float = 0.0) -> None:
        self.old, self.new, self.terms = old, new, terms
        self.alpha = alpha

    def commands(self, theta_h: np.ndarray):
        """Commands for theta_H (N, 4), alpha before each tick (N,), and the tick where the
        blend ends (N if it goes on)."""
        a_cmd = self.old.command_batch(theta_h)
        b_cmd = self.new.command_batch(theta_h)
        out = b_cmd.copy()
        alpha_before = np.ones(len(b_cmd))
        alpha = self.alpha
        end = len(b_cmd)
        for k, (a, b) in enumerate(zip(a_cmd.tolist(), b_cmd.tolist(), strict=True)):
            alpha_before[k] = alpha
            alpha, cmd = blend_tick(self.terms, alpha, a, b)
            if alpha >= 1.0:
                end = k
                break
            out[k] = cmd
        alpha_before[end:] = 1.0  # the tick that ends the blend runs the new mapping alone
        self.alpha = alpha
        return out, alpha_before, end


__all__ = ["Blend", "BlendTerms", "blend_terms", "blend_tick"]
