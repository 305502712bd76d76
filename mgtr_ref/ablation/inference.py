"""Seed-level inference for Table III: is a step larger than the noise of training *and* of the
test scenes, and how large a step could this protocol see?

A step of the ablation (a row minus the previous row) is measured once per seed, s = 1..n, on
the same m test scenes, with both rows trained from that seed (same data, same batch order):
the rows are *paired by seed*. Its per-seed difference is modelled as

.. math::

    d_s = \\delta + u_s + \\bar a + \\bar b_s

with δ the step's true effect, u_s the training noise of seed s (initial weights, batch order:
variance σ_u²), ā the luck of the test scenes, shared by every seed because the same scenes
score all of them (variance σ_a²/m), and b̄_s the seed-by-scene interaction (σ_b²/m). The
mean over seeds then has

.. math::

    \\mathrm{Var}(\\bar d) = \\frac{\\sigma_u^2}{n} + \\frac{\\sigma_a^2}{m}
        + \\frac{\\sigma_b^2}{n m} = \\frac{E[s^2]}{n} + C

where s² is the variance of the d_s over seeds (``ddof = 1``; it holds σ_u² + σ_b²/m but not
ā, which every seed shares) and C = σ_a²/m is the *shared* scene variance: the covariance
between two seeds' differences over scenario-bootstrap draws of the test scenes (the same draws
for every run, ``mgtr_ref.metrics.bootstrap``), averaged over the pairs of seeds. Each seed's
own bootstrap variance V_s estimates C + σ_b²/m; their mean is ``scene_within``.

**The interval** is a t interval, d̄ ± t(ν) · SE with SE² = max(s², V̄ − C)/n + C and ν
the Welch-Satterthwaite degrees of freedom of the two parts (n − 1 for s², m − 1 for C). Since
E[s²] = σ_u² + σ_b²/m is at least the interaction part V̄ − C, which the bootstrap over m
scenes measures far better than n seeds measure s², s² is not allowed below it (σ_u² ≥ 0, as
random-effects meta-analysis truncates its between-study variance); so the seed-level
interval is never narrower than the scene-only one. We chose a t interval over a two-level
bootstrap (seeds, then scenes) because with 3-20 seeds a bootstrap over seeds has too few
distinct draws to hold its stated coverage (with 3 seeds, 10), while the t interval is exact
for normal seed noise. Measured on synthetic steps with known truth (2,000 draws each,
``tests/test_inference.py``), it covers the true step 93-96 % of the time from 3 to 8 seeds,
and up to 97 % when the seeds have no training noise of their own (the truncation's price).

**p-values.** ``p`` is the two-sided p of the same t statistic (p < 0.05 exactly when the 95 %
interval excludes 0). ``p_sign_flip`` is the exact sign-flip (permutation) test over the 2ⁿ
sign patterns of the d_s: free of any normality assumption but *conditional on the test
scenes* (it treats ā as fixed), and it cannot go below 2/2ⁿ, 0.25 with 3 seeds. ``holm``
adjusts a family of p-values for multiplicity (Holm's step-down; valid under any dependence).

**Power.** The minimum detectable effect (MDE) of a step is the true effect that a two-sided
5 % test finds with 80 % probability: MDE = λ · SE with λ the noncentrality at which a
noncentral t with ν degrees of freedom exceeds the critical value with that probability.
The MDE is a property of the design, so it is computed from the *expected* standard error, by
``plan_parts``: the measured parts carried to n seeds and m test scenes, with the training
variance σ_u² = s² − (scene_within − C) truncated at 0 (E[s²] is at least the interaction
part, which 500 scenes measure far better than 3 seeds measure s²). σ_u² does not shrink with
more test scenes; C and the interaction scale as 1/m. The interval and p use s² as it is,
which keeps their coverage and level nominal.

The scene-only interval of ``mgtr_ref.ablation.results`` (the bootstrap of the mean over seeds,
seeds held fixed) covers the test scenes' noise only; it is kept, labelled as what it is.

Taught in notebook 11 (``notebooks/11_ablation.ipynb``). Deviations from the paper: none (the
paper reports one run per row and no intervals).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import numpy as np
from scipy import optimize, stats

ALPHA = 0.05          # two-sided level of every test and of the 95 % intervals
POWER = 0.80          # the power at which a minimum detectable effect is stated
Z95 = stats.norm.ppf(0.975)
EXACT_SIGN_FLIPS = 20     # up to 2^20 sign patterns enumerated; sampled beyond
NORMAL_DF = 1000.0        # above this many degrees of freedom, the normal limit


@dataclass(frozen=True)
class VarianceParts:
    """The measured noise of one step's per-seed differences (module docstring)."""

    seeds: int            # n
    scenes: int           # m, test scenes scored
    seed: float | None    # s²: variance over seeds of the d_s (ddof 1); None with one seed
    scene_shared: float   # C = σ_a²/m: the scene noise every seed shares
    scene_within: float   # mean V_s = C + σ_b²/m: each seed's own scene-bootstrap variance
    source: str           # "bootstrap draws", or "stored 95 % intervals" (normal approximation)

    def as_dict(self) -> dict:
        return asdict(self)


def variance_parts(per_seed, draws, scenes: int) -> VarianceParts:
    """The parts from the per-seed differences ``per_seed`` (n,) on ``scenes`` test scenes and
    their scenario-bootstrap draws ``draws`` (D, n) (draws with a non-finite value, a type that
    vanished from the draw, left out)."""
    d = np.asarray(per_seed, np.float64)                                 # (n,)
    draws = np.asarray(draws, np.float64).reshape(-1, len(d))            # (D, n)
    draws = draws[np.isfinite(draws).all(1)]                             # (D', n) finite
    if len(draws) < 2:
        raise ValueError("variance_parts: fewer than 2 finite bootstrap draws")
    cov = np.atleast_2d(np.cov(draws, rowvar=False, ddof=1))            # (n, n)
    within = float(np.mean(np.diag(cov)))
    n = len(d)
    shared = float((cov.sum() - np.trace(cov)) / (n * (n - 1))) if n > 1 else within
    return VarianceParts(n, scenes, float(d.var(ddof=1)) if n > 1 else None,
                         min(max(shared, 0.0), within), within, "bootstrap draws")


def parts_from_intervals(per_seed, per_seed_ci95, mean_ci95, scenes: int) -> VarianceParts:
    """The parts recovered from stored 95 % percentile intervals (results written before
    seed-level inference kept the variances): each interval's half-width / 1.96 as a standard
    deviation; the interval of the mean over seeds gives C through
    Var(mean) = (Σ V_s + Σ_{s≠t} C) / n²."""
    d = np.asarray(per_seed, np.float64)
    n = len(d)
    v = np.array([((hi - lo) / (2 * Z95)) ** 2 for lo, hi in per_seed_ci95])
    within = float(v.mean())
    if n > 1:
        v_mean = ((mean_ci95[1] - mean_ci95[0]) / (2 * Z95)) ** 2
        shared = float((n * n * v_mean - v.sum()) / (n * (n - 1)))
    else:
        shared = within
    return VarianceParts(n, scenes, float(d.var(ddof=1)) if n > 1 else None,
                         min(max(shared, 0.0), within), within,
                         "stored 95 % intervals (normal approximation)")


def satterthwaite(seed_part: float, shared: float, seeds: int, scenes: int) -> float:
    """Welch-Satterthwaite degrees of freedom of SE² = seed_part + shared, the first part
    estimated with n − 1 degrees of freedom, the second with m − 1."""
    total = seed_part + shared
    if total <= 0:
        return math.inf
    denominator = seed_part ** 2 / max(seeds - 1, 1) + shared ** 2 / max(scenes - 1, 1)
    return math.inf if denominator == 0 else total ** 2 / denominator


def _critical(df: float, alpha: float = ALPHA) -> float:
    return float(stats.norm.ppf(1 - alpha / 2) if df > NORMAL_DF
                 else stats.t.ppf(1 - alpha / 2, df))


def power_at(noncentrality: float, df: float, alpha: float = ALPHA) -> float:
    """Probability that the two-sided level-``alpha`` t test rejects when the true effect is
    ``noncentrality`` standard errors."""
    c = _critical(df, alpha)
    if df > NORMAL_DF:
        return float(stats.norm.sf(c - noncentrality) + stats.norm.cdf(-c - noncentrality))
    exact = float(stats.nct.sf(c, df, noncentrality) + stats.nct.cdf(-c, df, noncentrality))
    if math.isfinite(exact):
        return exact
    # scipy's noncentral t fails far in its tails: the shifted central t, within 1e-3 there
    return float(stats.t.sf(c - noncentrality, df) + stats.t.cdf(-c - noncentrality, df))


def minimum_detectable_effect(se: float, df: float, power: float = POWER,
                              alpha: float = ALPHA) -> float:
    """The true effect found with probability ``power`` by a two-sided level-``alpha`` test
    whose standard error is ``se`` on ``df`` degrees of freedom (module docstring)."""
    if se == 0:
        return 0.0
    high = _critical(df, alpha) + 2.0
    while power_at(high, df, alpha) < power:         # bracket the noncentrality
        high *= 2
    lam = optimize.brentq(lambda x: power_at(x, df, alpha) - power, 0.0, high, xtol=1e-10)
    return float(lam * se)


def sign_flip_p(per_seed) -> float:
    """Exact two-sided sign-flip p-value of the mean of ``per_seed``: the share of the 2ⁿ sign
    patterns whose mean is at least as far from 0 as the observed one (beyond 2^20 patterns,
    2^20 random ones and the observed, with a fixed seed)."""
    d = np.asarray(per_seed, np.float64)
    n = len(d)
    observed = abs(d.sum())
    if n <= EXACT_SIGN_FLIPS:
        bits = (np.arange(2 ** n)[:, None] >> np.arange(n)) & 1          # (2^n, n)
        sums = np.abs((1 - 2 * bits) @ d)
        return float(np.mean(sums >= observed - 1e-12 * max(observed, 1e-300)))
    signs = np.random.default_rng(0).choice([-1.0, 1.0], size=(2 ** EXACT_SIGN_FLIPS, n))  # (S, n)
    sums = np.abs(signs @ d)
    return float((1 + np.sum(sums >= observed - 1e-12 * observed)) / (1 + len(sums)))


def holm(p_values: dict) -> dict:
    """Holm's step-down adjustment of a family ``{key: p or None}``; None stays None."""
    known = sorted((p, k) for k, p in p_values.items() if p is not None)
    out = dict.fromkeys(p_values)
    running = 0.0
    for i, (p, k) in enumerate(known):
        running = max(running, min(1.0, (len(known) - i) * p))
        out[k] = running
    return out


def seed_level(per_seed, parts: VarianceParts, level: float = 0.95, mde: bool = True) -> dict:
    """Seed-level inference for one step (module docstring): the mean of the per-seed
    differences, SE, ν, the ``level`` interval, the t test's p, the exact sign-flip p with its
    floor 2/2ⁿ, the leave-one-seed-out means and (``mde``) the MDE; ``None`` where one seed
    cannot say."""
    d = np.asarray(per_seed, np.float64)
    n = len(d)
    out = {"seeds": n, "mean": float(d.mean()), "se": None, "df": None, "ci95": None,
           "p": None, "p_sign_flip": sign_flip_p(d), "sign_flip_floor": 2.0 / 2 ** n,
           "leave_one_out": [float(np.delete(d, i).mean()) for i in range(n)] if n > 1
           else [], "mde": None}
    if n < 2:
        return out
    s2 = float(d.var(ddof=1))
    interaction = max(parts.scene_within - parts.scene_shared, 0.0)
    seed_part = max(s2, interaction) / n                   # E[s²] >= the interaction part
    se2 = seed_part + parts.scene_shared
    scenes = max(parts.scenes, 2)
    df = satterthwaite(seed_part, parts.scene_shared, n if s2 > interaction else scenes, scenes)
    se = math.sqrt(se2)
    half = _critical(df, 1 - level) * se
    if se == 0:
        p = 1.0 if d.mean() == 0 else 0.0
    else:
        t = abs(d.mean()) / se
        p = float(2 * (stats.norm.sf(t) if df > NORMAL_DF else stats.t.sf(t, df)))
    planned = replace(parts, seeds=n, seed=float(d.var(ddof=1)))
    out.update(se=se, df=None if math.isinf(df) else df, ci95=[d.mean() - half, d.mean() + half],
               p=p, mde=minimum_detectable_effect(*plan_parts(planned, n, planned.scenes))
               if mde else None)
    return out


def plan_parts(parts: VarianceParts, seeds: int, scenes: int,
               pessimistic: bool = False) -> tuple[float, float]:
    """(SE, ν) of a step with the measured ``parts`` run with ``seeds`` seeds on ``scenes``
    test scenes. ``pessimistic``: s² at the upper end of its one-sided 90 % chi-square bound
    ((n − 1) s² / χ²_{0.10, n−1}), for plans made from few seeds."""
    if parts.seed is None or parts.seeds < 2:
        raise ValueError("plan: the variance over seeds needs a result with at least 2 seeds")
    interaction = max(parts.scene_within - parts.scene_shared, 0.0)     # σ_b²/m at m measured
    s2 = parts.seed
    if pessimistic:
        s2 *= (parts.seeds - 1) / stats.chi2.ppf(0.10, parts.seeds - 1)
    training = max(s2 - interaction, 0.0)                                # σ_u²
    ratio = parts.scenes / scenes
    seed_part = (training + interaction * ratio) / seeds
    shared = parts.scene_shared * ratio
    return math.sqrt(seed_part + shared), satterthwaite(seed_part, shared, seeds, scenes)


def seeds_needed(parts: VarianceParts, effect: float, scenes: int, power: float = POWER,
                 pessimistic: bool = False, most: int = 2000) -> int | None:
    """The fewest seeds (≥ 2) whose MDE on ``scenes`` test scenes is at most ``effect``;
    None if even ``most`` seeds cannot (the shared scene noise alone is too large)."""
    def mde(n: int) -> float:
        return minimum_detectable_effect(*plan_parts(parts, n, scenes, pessimistic), power)

    if mde(most) > abs(effect):
        return None
    low, high = 2, most                     # the MDE falls with the seeds: bisect
    while low < high:
        mid = (low + high) // 2
        if mde(mid) <= abs(effect):
            high = mid
        else:
            low = mid + 1
    return low


def verdict(analysis: dict, higher_is_better: bool, p_adjusted: float | None,
            digits: int = 4, alpha: float = ALPHA) -> str:
    """One line that follows from the numbers: "improves" or "worsens" where the adjusted p is
    below ``alpha``, else "not resolved (MDE x)": a step smaller than the MDE is more likely
    missed than found by this protocol, so "not resolved" is no evidence of no effect."""
    if p_adjusted is None or analysis.get("mde") is None:
        return "not resolved: one seed gives no seed-level test"
    if p_adjusted < alpha:
        return "improves" if (analysis["mean"] > 0) == higher_is_better else "worsens"
    return f"not resolved (MDE {analysis['mde']:.{digits}f})"
