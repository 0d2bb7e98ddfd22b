"""Statistics of the stored results (the report's sections, the adaptive stop, the dry-run plan):
quantile intervals, realisations needed, binomial bounds, a main-effects ANOVA of a factorial
grid and Sobol indices. Pure functions, arrays in, arrays out.

* Quantile q of n realisations: ``numpy.quantile`` (linear interpolation). Its confidence
  interval is the distribution-free order-statistic interval of ``scipy.stats.quantile_test``
  (binomial distribution of the number of realisations below the quantile) [1, ch. 5].
  The interval depends on the ranks only, so the ranks are taken once per (n, q) from
  ``quantile_test`` on the sample 0 .. n-1 and applied to every sorted sample.
* A quantile is *estimated* only when the realisations reach it: at least one realisation is
  expected beyond it, n >= 1 / min(q, 1 - q) (P95: 20, P99.85: 667). Its two-sided interval has
  an upper (lower) bound only when max(q, 1 - q)^n <= (1 - confidence) / 2 (P95: 72).
* Realisations needed for a target half-width (e.g. +-2 % of the estimate): the half-width of
  a quantile estimate shrinks like 1 / sqrt(n) [1, eq. 5.3], so
  n_target = n (half-width / target)^2, and at least the n that gives a two-sided interval.
* Proportions (contact loss): ``scipy.stats.binomtest(...).proportion_ci`` (Clopper-Pearson);
  with no event the one-sided upper bound 1 - alpha^(1/n) (the "rule of three").
* Grid: main effects of each axis as a factor of a linear model (treatment coding, numpy
  least squares), Type II sums of squares, F tests (``scipy.stats.f``); what the main effects
  leave is "interactions and scatter" [2, ch. 5].
* Sobol: S1 / ST with bootstrap confidence half-widths from ``SALib.analyze.sobol`` [3].
* The PSD check's band-mean Welch ratio: :mod:`railsweep.pipeline.report.psd`.

scipy.stats is imported by the functions that call it, not with the module: the run command
reads its quantile labels and would pay about 0.5 s (scipy.stats' import) for them.

References:
[1] Hahn, Meeker, Escobar, Statistical Intervals, 2nd ed., Wiley 2017.
[2] Montgomery, Design and Analysis of Experiments, 9th ed., Wiley 2017.
[3] Saltelli et al., Variance based sensitivity analysis of model output, CPC 181 (2010) 259.
"""

from __future__ import annotations

import functools
import math

import numpy as np

CONFIDENCE = 0.95
SEED = 20240501              # bootstrap seed of SALib's Sobol analysis (any non-zero value)


def quantile_label(q: float) -> str:
    """'median' for 0.5, else 'P95', 'P99.85', 'P5' ... (percent, shortest form)."""
    if abs(q - 0.5) < 1e-12:
        return "median"
    return f"P{100 * q:.4g}"


def realisations_to_estimate(q: float) -> int:
    """Smallest n with at least one realisation expected beyond the q-quantile:
    n >= 1 / min(q, 1 - q)."""
    tail = min(q, 1.0 - q)
    return int(math.ceil(1.0 / tail - 1e-9))


def realisations_to_bound(q: float, confidence: float = CONFIDENCE) -> int:
    """Smallest n for which the distribution-free two-sided interval of the q-quantile has both
    bounds: max(q, 1 - q)^n <= (1 - confidence) / 2."""
    half = (1.0 - confidence) / 2.0
    return int(math.ceil(math.log(half) / math.log(max(q, 1.0 - q)) - 1e-9))


@functools.lru_cache(maxsize=4096)
def interval_ranks(n: int, q: float, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """0-based ranks (lower, upper) of the order statistics bounding the q-quantile of n values
    (``scipy.stats.quantile_test`` on 0 .. n-1); NaN where n cannot give the bound."""
    from scipy import stats
    if n < 1:
        return math.nan, math.nan
    ci = stats.quantile_test(np.arange(n, dtype=float), q=0.0, p=q).confidence_interval(
        confidence)
    return float(ci.low), float(ci.high)


def quantile_interval(values, q: float, confidence: float = CONFIDENCE):
    """(estimate, lower, upper, n) of the q-quantile along the last axis, NaN values ignored.

    estimate: ``numpy.quantile`` (linear), NaN when n < :func:`realisations_to_estimate`;
    lower / upper: the order statistics of :func:`interval_ranks`, NaN where n cannot bound it.
    """
    values = np.asarray(values, float)
    flat = values.reshape(-1, values.shape[-1])
    out = np.full((flat.shape[0], 3), np.nan)
    count = np.isfinite(flat).sum(axis=1)
    ordered = np.sort(np.where(np.isfinite(flat), flat, np.inf), axis=1)
    need = realisations_to_estimate(q)
    for n in np.unique(count):
        if n < 1:
            continue
        rows = np.nonzero(count == n)[0]
        sample = ordered[rows, :n]
        if n >= need:
            out[rows, 0] = np.quantile(sample, q, axis=1)
        low, high = interval_ranks(int(n), float(q), confidence)
        if np.isfinite(low):
            out[rows, 1] = sample[:, int(low)]
        if np.isfinite(high):
            out[rows, 2] = sample[:, int(high)]
    shape = values.shape[:-1]
    return (out[:, 0].reshape(shape), out[:, 1].reshape(shape), out[:, 2].reshape(shape),
            count.reshape(shape))


def convergence_sizes(n_total: int, points: int = 8) -> np.ndarray:
    """Sample sizes at which a running estimate is evaluated: about ``points`` sizes from 2 to
    n_total, geometrically spaced, n_total included."""
    if n_total < 2:
        return np.array([n_total], int)
    sizes = np.unique(np.round(np.geomspace(2, n_total, points)).astype(int))
    return sizes


def realisations_for_half_width(n, estimate, lower, upper, q: float, target: float = 0.02,
                                confidence: float = CONFIDENCE):
    """Realisations needed for the confidence interval of a quantile to lie within +-target x
    |estimate|: n (half-width / (target |estimate|))^2 from the 1/sqrt(n) law, at least
    :func:`realisations_to_bound`. NaN where the interval is not bounded yet or the estimate is
    0 (a relative width has no meaning there)."""
    n, estimate, lower, upper = (np.asarray(a, float) for a in (n, estimate, lower, upper))
    half = (upper - lower) / 2.0
    scale = target * np.abs(estimate)
    with np.errstate(invalid="ignore", divide="ignore"):
        needed = np.ceil(n * (half / scale) ** 2)
    needed = np.where(np.isfinite(needed) & (scale > 0), needed, np.nan)
    return np.where(np.isfinite(needed), np.maximum(needed, realisations_to_bound(q,
                                                                                 confidence)),
                    np.nan)


def proportion_interval(k: int, n: int, confidence: float = CONFIDENCE) -> tuple:
    """(fraction, lower, upper) of k events in n trials: Clopper-Pearson interval of
    ``scipy.stats.binomtest``; NaN for n = 0."""
    from scipy import stats
    if n <= 0:
        return math.nan, math.nan, math.nan
    ci = stats.binomtest(int(k), int(n)).proportion_ci(confidence, method="exact")
    return k / n, float(ci.low), float(ci.high)


def proportion_upper_bound(k: int, n: int, confidence: float = CONFIDENCE) -> float:
    """One-sided upper confidence bound of a proportion (k events in n trials)."""
    from scipy import stats
    if n <= 0:
        return math.nan
    ci = stats.binomtest(int(k), int(n), alternative="less").proportion_ci(confidence)
    return float(ci.high)


def _design(codes: np.ndarray, levels: list, skip: int | None = None) -> np.ndarray:
    """Treatment-coded design matrix (intercept + one column per non-reference level)."""
    columns = [np.ones(codes.shape[0])]
    for j, n_levels in enumerate(levels):
        if j == skip:
            continue
        for level in range(1, n_levels):
            columns.append((codes[:, j] == level).astype(float))
    return np.column_stack(columns)


def _residual_ss(x: np.ndarray, y: np.ndarray) -> tuple[float, int]:
    coef, *_ = np.linalg.lstsq(x, y, rcond=None)
    residual = y - x @ coef
    return float(residual @ residual), int(np.linalg.matrix_rank(x))


def main_effects_anova(codes, y, factor_names: list):
    """Main-effects ANOVA of ``y`` on categorical factors (Type II sums of squares).

    codes: int array (n_obs, n_factors) of level indices; y: (n_obs,), NaN rows dropped.
    Returns a list of dicts: one per factor (sum_sq, df, F, p, share = sum_sq / total) and one
    "interactions and scatter" row (the residual of the main-effects model).
    """
    from scipy import stats
    codes = np.asarray(codes, int)
    y = np.asarray(y, float)
    keep = np.isfinite(y)
    codes, y = codes[keep], y[keep]
    rows = []
    if y.size < 2:
        return rows
    levels = [int(codes[:, j].max()) + 1 for j in range(codes.shape[1])]
    total = float(((y - y.mean()) ** 2).sum())
    full = _design(codes, levels)
    rss_full, rank_full = _residual_ss(full, y)
    df_res = y.size - rank_full
    mean_res = rss_full / df_res if df_res > 0 else math.nan
    for j, name in enumerate(factor_names):
        rss_without, rank_without = _residual_ss(_design(codes, levels, skip=j), y)
        sum_sq = max(rss_without - rss_full, 0.0)
        df = rank_full - rank_without
        f_value = p_value = math.nan
        if df > 0 and df_res > 0 and mean_res > 0:
            f_value = (sum_sq / df) / mean_res
            p_value = float(stats.f.sf(f_value, df, df_res))
        rows.append({"source": name, "df": df, "sum_sq": sum_sq, "F": f_value,
                     "p_value": p_value, "share": sum_sq / total if total > 0 else math.nan})
    rows.append({"source": "interactions and scatter", "df": df_res, "sum_sq": rss_full,
                 "F": math.nan, "p_value": math.nan,
                 "share": rss_full / total if total > 0 else math.nan})
    return rows


def sobol_indices(problem: dict, output, second_order: bool, seed: int = SEED) -> dict:
    """S1, S1_conf, ST, ST_conf (arrays per parameter) of the Saltelli-ordered ``output``
    (SALib.analyze.sobol, bootstrap 95 % confidence half-widths)."""
    import warnings

    from SALib.analyze import sobol
    problem = {k: problem[k] for k in ("num_vars", "names", "bounds") if k in problem}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        result = sobol.analyze(problem, np.asarray(output, float),
                               calc_second_order=second_order, seed=seed,
                               print_to_console=False)
    return {key: np.asarray(result[key], float) for key in ("S1", "S1_conf", "ST", "ST_conf")}


def morris_measures(problem: dict, x, y, levels: int, seed: int = SEED) -> dict:
    """mu, mu_star, mu_star_conf, sigma (arrays per parameter) of Morris' elementary effects
    of ``y`` at the trajectory points ``x`` of a ``levels``-level Morris design
    (SALib.analyze.morris; effects per the parameters' unit range, i.e. in y's units
    for a move across the range; 95 % bootstrap half-width of mu_star)."""
    import warnings

    from SALib.analyze import morris
    problem = {k: problem[k] for k in ("num_vars", "names", "bounds", "dists") if k in problem}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        result = morris.analyze(problem, np.asarray(x, float), np.asarray(y, float),
                                num_levels=levels, seed=seed, print_to_console=False)
    return {key: np.asarray(result[key], float)
            for key in ("mu", "mu_star", "mu_star_conf", "sigma")}


def kernel_density(sample: np.ndarray, x: float) -> float:
    """Gaussian kernel density estimate of a 1-D sample at x, as ``scipy.stats.gaussian_kde``
    with its default (Scott's) bandwidth: h = s n^(-1/5), s the sample's standard deviation
    (ddof 1), f(x) = mean(phi((x - x_i) / h)) / h. Written out: gaussian_kde's general
    d-dimensional evaluation (a Cholesky solve per call) took a fifth of a 300-run report's
    time in its 2100 calls."""
    sample = np.asarray(sample, float)
    h = float(np.std(sample, ddof=1)) * sample.size ** (-0.2)
    u = (x - sample) / h
    return float(np.mean(np.exp(-0.5 * u * u)) / (h * math.sqrt(2.0 * math.pi)))


def asymptotic_half_width(sample, q: float, confidence: float = CONFIDENCE) -> float:
    """Large-sample half-width of the interval of the q-quantile: z sqrt(q (1 - q) / n) /
    f(x_q), with the density f from a Gaussian kernel estimate (:func:`kernel_density`, as
    ``scipy.stats.gaussian_kde``) [1, sec. 5.2]; 0 for a constant sample, NaN for fewer than 3
    values."""
    sample = np.asarray(sample, float)
    sample = sample[np.isfinite(sample)]
    n = sample.size
    if n < 3:
        return math.nan
    if np.ptp(sample) == 0:
        return 0.0
    density = kernel_density(sample, float(np.quantile(sample, q)))
    if not density > 0:
        return math.nan
    from scipy import stats
    z = stats.norm.ppf(0.5 + confidence / 2.0)
    return float(z * math.sqrt(q * (1.0 - q) / n) / density)
