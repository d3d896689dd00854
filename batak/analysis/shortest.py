"""The shortest decimal that reads back to a float, as Arrow's CSV writer picks it.

A float becomes the shortest decimal that reads back to it: whichever way the reader
rounds (straight to float32, or through float64 as pandas and numpy do), and a decimal
exactly halfway between two floats when the float's significand is even (ties round to
even). That is the rule of Arrow's shortest formatting, so the digits agree.

Logged float32 values (2**-27 <= |x| < 2**23) get their digits in exact integer
arithmetic, many at a time in a vectorised loop (``f32_digits``); the rest by a scalar
search in float64 that keeps a candidate only when it provably reads back
(``shortest_f32``). ``shortest_f64`` proves at most 15 digits and declines the rest.
"""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np

from batak.jit import jit

P10 = np.array([10.0 ** k for k in range(23)])  # exact in float64
INV_P10 = np.array([float(f"1e-{k}") for k in range(23)])  # correctly rounded
P10_ALL = np.array([float(f"1e{k}") for k in range(-330, 311)])  # correctly rounded
P10_ALL_LO = -330
POW10_I = np.array([10 ** k for k in range(19)], dtype=np.int64)
ULP_F32 = np.array([math.ldexp(1.0, max(e, 1) - 150) for e in range(256)])  # by exponent field
SAFE_DIGITS_F32 = 9  # 9 significant digits always read back to the float32
MAX_EXACT_DIGITS_F64 = 15  # d < 2**53: d * 10**q is one correctly rounded operation
TWO_53 = 9007199254740992.0
MAX_EXACT_F64 = 1e15  # d below it: 15 digits at most


@jit(inline=True)
def _scale(x: float, k: int) -> float:
    """x * 10**k in float64 (correctly rounded when |k| <= 22, else a few roundings)."""
    while k > 22:
        x *= 1e22
        k -= 22
    while k < -22:
        x /= 1e22
        k += 22
    return x * P10[k] if k >= 0 else x / P10[-k]


@jit(inline=True)
def _nearest(s: float) -> float:
    """s rounded to an integer, ties to even."""
    d = math.floor(s + 0.5)
    if d - s == 0.5 and d % 2 == 1:
        d -= 1
    return float(d)


@jit(inline=True)
def _decimal_exponent(ax: float, e2: int) -> int:
    """floor(log10(ax)) for ax = m * 2**e2, 0.5 <= m < 1 (from the binary exponent)."""
    e10 = ((e2 - 1) * 78913) >> 18  # floor(log10(2**(e2-1))), exact for |e2| < 1650
    return e10 + np.int64(ax >= P10_ALL[e10 + 1 - P10_ALL_LO])  # (no branch on the data)


@jit(inline=True)
def _reads_back(d: float, k: int, lo: float, hi: float, even: bool) -> bool:
    """Whether the decimal d * 10**-k reads back to the float32 between the midpoints lo
    and hi: inside them by a few float64 ulps (so however its text is rounded on reading,
    and though y below is off by up to 1.5 ulps), or exactly on one when the float32's
    significand is even (a tie rounds to even)."""
    y = d * INV_P10[k] if 0 <= k <= 22 else _scale(d, -k)
    margin = y * 8.9e-16  # 4 ulps
    if lo + margin < y < hi - margin:
        return True
    if not even:
        return False
    if k >= 0:  # lo, hi have 25 significant bits: times 10**k (k <= 12) is exact
        return k <= 12 and (lo * P10[k] == d or hi * P10[k] == d)
    if -k > 22:
        return False
    v = d * P10[-k]
    return v <= TWO_53 and (v == lo or v == hi)  # noqa: PLR1714 (compiled: no tuple)


@jit(inline=True)
def _candidate(ax: float, k: int) -> tuple[float, float]:
    """ax * 10**k (correctly rounded for 0 <= k <= 22) and the integer nearest it."""
    s = ax * P10[k] if 0 <= k <= 22 else _scale(ax, k)
    return s, _nearest(s)


@jit
def _shortest_f32_exact(bits: int) -> tuple[int, int]:
    """(d, q): the fewest digits d * 10**q that read back to the finite float32 > 0 with
    these bits (sign cleared), for every float32 (ties, powers of two, tiny and huge).

    The gap to the lower neighbour sets ``p_safe``, the digits at which decimals are
    closer together than that gap, so the nearest one reads back; one digit fewer
    may or may not, two fewer rarely: about two checks a value."""
    field = bits >> 23
    frac = bits & 0x7FFFFF
    ulp = ULP_F32[field]
    sig = frac | 0x800000 if field else frac
    ax = sig * ulp  # exact
    halved = frac == 0 and field > 1  # a power of two: the gap below is half
    gap_lo = ulp * 0.5 if halved else ulp
    lo = ax - gap_lo * 0.5  # the midpoints to the neighbours (exact in float64)
    hi = ax + ulp * 0.5
    even = sig % 2 == 0
    e10 = _decimal_exponent(ax, field - 126 if field else math.frexp(ax)[1])
    g = max(field, 1) - 150 - (1 if halved else 0)  # gap_lo = 2**g
    t = (g * 78913) >> 18  # floor(log10(gap_lo)); spacing 10**t must be below it
    if g == 0:
        t = -1
    p_safe = min(e10 + 1 - t, SAFE_DIGITS_F32)
    p = p_safe - 1
    best_d, best_q = -1, 0
    while p >= 1:  # fewer digits, while they still read back
        k = p - 1 - e10
        s, d = _candidate(ax, k)
        if not _reads_back(d, k, lo, hi, even):
            # the other neighbour is farther: inside only on the wider side of a power
            # of two (the gap above is twice the gap below)
            if not (halved and s > d and _reads_back(d + 1.0, k, lo, hi, even)):
                break
            d += 1.0
        best_d, best_q = int(d), -k
        p -= 1
    if best_d >= 0:
        return best_d, best_q
    k = p_safe - 1 - e10
    s, d = _candidate(ax, k)
    if p_safe < SAFE_DIGITS_F32 and not _reads_back(d, k, lo, hi, even):
        k = SAFE_DIGITS_F32 - 1 - e10  # (not seen: the nearest at p_safe reads back)
        s, d = _candidate(ax, k)
    return int(d), -k


@jit(inline=True)
def normalised(d: int, q: int) -> tuple[int, int, int]:
    """d * 10**q (d > 0) as (d, q, n): no trailing zero in d's n digits."""
    while d % 10 == 0:
        d //= 10
        q += 1
    return d, q, ndigits(d)


@jit
def shortest_f32(bits: int) -> tuple[int, int, int]:
    """(d, q, n): ``_shortest_f32_exact``'s digits, n of them, no trailing zero."""
    d, q = _shortest_f32_exact(bits)
    return normalised(d, q)


@jit
def shortest_f64(ax: float, places: int = -1) -> tuple[int, int]:
    """(d, q) with d * 10**q reading back to ax > 0 exactly, the fewest digits once
    trailing zeros are dropped; d = -1 when that takes over 15 digits or an inexact
    scaling (then Arrow formats it).

    ``places`` (0..22, or -1 for none) is a guess of the decimal places, as a column of
    times sampled on a grid has them: if ax rounded to that many reads back in at most
    15 digits, it is the answer without a search, since two decimals of 15 digits or
    fewer never read back to the same double."""
    if 0 <= places <= 22:
        d = _nearest(ax * P10[places])
        if 0 < d < MAX_EXACT_F64 and d / P10[places] == ax:
            return int(d), -places
    e10 = _decimal_exponent(ax, math.frexp(ax)[1])
    lo_p, hi_p = 1, MAX_EXACT_DIGITS_F64  # holding is monotone in the digits: bisect
    best_d, best_q = -1, 0
    while lo_p <= hi_p:
        p = (lo_p + hi_p) // 2
        k = p - 1 - e10
        ok = False
        if -22 <= k <= 22:
            s = ax * P10[k] if k >= 0 else ax / P10[-k]
            d = _nearest(s)
            for _ in range(2):  # the nearest, then the other neighbour
                if 0 < d < TWO_53 and (d / P10[k] if k >= 0 else d * P10[-k]) == ax:
                    ok = True
                    break
                d = d + 1.0 if s > d else d - 1.0
        if ok:
            best_d, best_q = int(d), -k
            hi_p = p - 1
        else:
            lo_p = p + 1
    return best_d, best_q


@jit(inline=True)
def ndigits(v: int) -> int:
    n = 1
    while n < 19 and v >= POW10_I[n]:
        n += 1
    return n


def _field_tables() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per float32 exponent field f (x = sig * 2**(f - 150), 2**23 <= sig < 2**24), by
    exact rational arithmetic: floor(log10) of the field's smallest value, the smallest
    sig at which that grows by one, and the largest t with 10**t < the ulp."""
    e10_lo = np.zeros(256, dtype=np.int64)
    sig_up = np.zeros(256, dtype=np.int64)
    ulp_log = np.zeros(256, dtype=np.int64)
    for f in range(1, 255):
        smallest = Fraction(2) ** (f - 127)
        e = math.floor((f - 127) * math.log10(2))
        while Fraction(10) ** (e + 1) <= smallest:
            e += 1
        while Fraction(10) ** e > smallest:
            e -= 1
        e10_lo[f] = e
        sig_up[f] = min(math.ceil(Fraction(10) ** (e + 1) * Fraction(2) ** (150 - f)), 2 ** 40)
        ulp = Fraction(2) ** (f - 150)
        t = math.floor((f - 150) * math.log10(2))
        while Fraction(10) ** (t + 1) < ulp:
            t += 1
        while Fraction(10) ** t >= ulp:
            t -= 1
        ulp_log[f] = t
    return e10_lo, sig_up, ulp_log


E10_LO, SIG_UP, ULP_LOG = _field_tables()
VECTOR_FIELDS = (100, 149)  # 2**-27 <= x < 2**23: integer arithmetic stays in int64


@jit(inline=True)
def _exact_candidate(sig: int, s: int, k: int, even: bool) -> tuple[int, bool]:
    """The integer nearest sig * 2**-s * 10**k (ties to even) and whether it reads back:
    within half an ulp of the float, exactly, in int64 (sig * 10**k < 2**63 for k <= 11)."""
    n = sig * POW10_I[k]
    floor = n >> s
    rem = n & ((np.int64(1) << s) - 1)
    half = np.int64(1) << (s - 1)
    up = (rem > half) | ((rem == half) & ((floor & 1) == 1))
    dist2 = 2 * (((np.int64(1) << s) - rem) if up else rem)  # 2 |d * 2**s - n|
    return floor + np.int64(up), (dist2 < POW10_I[k]) | ((dist2 == POW10_I[k]) & even)


@jit
def f32_digits(bits, digits, exponent, width) -> None:
    """For each float32 (by its bits): its shortest digits, ``digits * 10**exponent``
    with ``width`` of them; width -1 where the digits carry trailing zeros to strip (a
    value shorter than p_safe - 1 digits: rounded to p_safe - 2 digits it is its
    shortest decimal, padded, as decimals that far apart leave only one within half an
    ulp); width 0 where the scalar search must do it (a value outside 2**-27..2**23, a
    power of two, a special). Branch-free integer arithmetic, each value independent of
    the last: the compiler vectorises the loop."""
    for i in range(len(bits)):
        b = np.int64(bits[i]) & 0x7FFFFFFF
        field = b >> 23
        frac = b & 0x7FFFFF
        f = min(max(field, VECTOR_FIELDS[0]), VECTOR_FIELDS[1])
        sig = frac | 0x800000
        s = 150 - f
        e10 = E10_LO[f] + np.int64(sig >= SIG_UP[f])
        p_safe = min(e10 + 1 - ULP_LOG[f], SAFE_DIGITS_F32)
        k = p_safe - 1 - e10
        even = (sig & 1) == 0
        d0, ok0 = _exact_candidate(sig, s, min(max(k, 0), 11), even)
        d1, ok1 = _exact_candidate(sig, s, min(max(k - 1, 0), 11), even)
        d2, ok2 = _exact_candidate(sig, s, min(max(k - 2, 0), 11), even)
        fast = (field >= VECTOR_FIELDS[0]) & (field <= VECTOR_FIELDS[1]) & (frac != 0) & \
            (k >= 2) & (k <= 11) & ok0
        d = d1 if ok1 else d0
        p = p_safe - 1 if ok1 else p_safe
        q = 1 - k if ok1 else -k
        over = d == POW10_I[p]  # rounded up to 10**p: one digit
        digits[i] = d2 if ok2 else 1 if over else d
        exponent[i] = 2 - k if ok2 else q + p if over else q
        width[i] = 0 if not fast else -1 if ok2 else 1 if over else p
