"""Goldens for ecnp_core::stats::satterthwaite_ci95, computed without scipy (not in the venv).

Student's t CDF from the regularised incomplete beta function,
  F(t; v) = 1 - I_{v/(v+t^2)}(v/2, 1/2) / 2  for t >= 0,
with I_x(a, b) by the continued fraction of Numerical Recipes (2nd ed., §6.4, Lentz's method);
the 0.975 quantile by bisection to 1e-13. Welch–Satterthwaite degrees of freedom for a sum of
variance components v_i with df_i: (sum v_i)^2 / sum(v_i^2 / df_i).

Usage: python welch_components.py   (prints the golden lines kept in crates/core/src/stats.rs)
"""
import math


def betacf(a, b, x):
    tiny, qab, qap, qam = 1e-300, a + b, a + 1.0, a - 1.0
    c, d = 1.0, 1.0 - qab * x / qap
    d = 1.0 / (d if abs(d) > tiny else tiny)
    h = d
    for m in range(1, 10000):
        m2 = 2 * m
        aa = m * (b - m) * x / ((qam + m2) * (a + m2))
        d = 1.0 + aa * d; d = 1.0 / (d if abs(d) > tiny else tiny)
        c = 1.0 + aa / c; c = c if abs(c) > tiny else tiny
        h *= d * c
        aa = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2))
        d = 1.0 + aa * d; d = 1.0 / (d if abs(d) > tiny else tiny)
        c = 1.0 + aa / c; c = c if abs(c) > tiny else tiny
        de = d * c
        h *= de
        if abs(de - 1.0) < 1e-16:
            return h
    raise RuntimeError("no convergence")


def betai(a, b, x):
    if x <= 0.0 or x >= 1.0:
        return 0.0 if x <= 0.0 else 1.0
    bt = math.exp(math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b) + a * math.log(x) + b * math.log(1.0 - x))
    return bt * betacf(a, b, x) / a if x < (a + 1.0) / (a + b + 2.0) else 1.0 - bt * betacf(b, a, 1.0 - x) / b


def t_cdf(t, v):
    tail = 0.5 * betai(v / 2.0, 0.5, v / (v + t * t))
    return 1.0 - tail if t >= 0 else tail


def t975(v):
    lo, hi = 0.0, 1000.0
    while hi - lo > 1e-13:
        mid = (lo + hi) / 2.0
        lo, hi = (mid, hi) if t_cdf(mid, v) < 0.975 else (lo, mid)
    return (lo + hi) / 2.0


def interval(diff, components):
    v = sum(c[0] for c in components)
    df = v * v / sum(c[0] * c[0] / c[1] for c in components)
    half = t975(df) * math.sqrt(v)
    return diff - half, diff + half, df


cases = {
    # Exp 1 conservation level at sigma 0.2: ours 5 seeds sd 0.28 against the paper's 77.4 +- 1.0 (n = 5).
    "level_two_sided": (-0.94, [(0.28 ** 2 / 5, 4), (1.0 ** 2 / 5, 4)]),
    # A one-seed side with a proxy sd of 0.47 (8 df), against a paper single seed with its Table 2 sd 1.1 (4 df).
    "one_seed_each": (2.5, [(0.47 ** 2, 8), (1.1 ** 2, 4)]),
    # Three components, one of them known exactly (df = infinity contributes nothing to the df sum).
    "three_components": (1.0, [(0.5, 3), (0.25, 10), (0.1, float("inf"))]),
}
for name, (diff, comps) in cases.items():
    lo, hi, df = interval(diff, comps)
    print(f"{name}: lo = {lo!r}, hi = {hi!r}, df = {df!r}")
print(f"t975(4) = {t975(4)!r}, t975(5.882352941176471) = {t975(5.882352941176471)!r}")
