"""Statistics of the evaluation report (trainers.evaluation.stats, on scipy.stats): known values,
and the numbers of the hand-written implementation it replaced, frozen below."""

from __future__ import annotations

import math

import pytest
from scipy import stats

from trainers.evaluation.stats import mean_interval, percentile, sign_test, wilson_interval

def _t_quantile_used(df: int, upper: bool = True) -> float:
    """The t quantile mean_interval used: its half width over the standard error ([-1, 1, 0, ...]
    has mean 0 and standard error sqrt(2 / (n (n - 1))))."""
    n = df + 1
    mean, (lo, hi) = mean_interval([-1.0, 1.0] + [0.0] * (n - 2))
    return ((hi if upper else lo) - mean) / math.sqrt(2.0 / (n * (n - 1)))


def test_student_t_quantile_matches_tables():
    assert _t_quantile_used(1) == pytest.approx(12.7062, abs=1e-3)
    assert _t_quantile_used(4) == pytest.approx(2.7764, abs=1e-4)
    assert _t_quantile_used(30) == pytest.approx(2.0423, abs=1e-4)
    assert _t_quantile_used(9, upper=False) == pytest.approx(-2.2622, abs=1e-4)


def test_wilson_interval_known_values():
    lo, hi = wilson_interval(5, 10)
    assert (lo, hi) == pytest.approx((0.2366, 0.7634), abs=1e-4)
    lo, hi = wilson_interval(0, 10)
    assert lo == 0.0 and hi == pytest.approx(0.2775, abs=1e-4)
    assert wilson_interval(0, 0) is None


def test_mean_interval():
    mean, (lo, hi) = mean_interval([1.0, 2.0, 3.0, 4.0, 5.0])
    half = 2.7764 * math.sqrt(2.5 / 5)
    assert mean == 3.0 and lo == pytest.approx(3 - half, abs=1e-3) and hi == pytest.approx(3 + half, abs=1e-3)
    assert mean_interval([7.0]) == (7.0, None)


def test_sign_test_exact():
    result = sign_test([1, 1, 1, 1, 1, 0])
    assert result["wins"] == 5 and result["losses"] == 0 and result["ties"] == 1
    assert result["p_value"] == pytest.approx(2 / 32)
    assert sign_test([1, -1])["p_value"] == 1.0
    assert sign_test([])["p_value"] == 1.0


def test_percentile():
    assert percentile([3.0, 1.0, 2.0, 4.0], 50) == 2.5
    assert percentile([1.0, 2.0], 90) == pytest.approx(1.9)



# ----------------------------------------------------------------------------- frozen old numbers
# Computed with the hand-written special functions this module had before scipy (an incomplete-beta
# continued fraction for the Student-t CDF, inverted by bisection; the normal quantile as a t
# quantile with 1e9 degrees of freedom): (p, df, t quantile), (successes, n, Wilson interval),
# (values, bounds, mean_interval), (wins, losses, ties, sign-test p-value).

T_QUANTILES = [
    (0.975, 1, 12.706204736174659),
    (0.975, 2, 4.302652729749456),
    (0.975, 3, 3.1824463052837046),
    (0.975, 4, 2.7764451051977908),
    (0.975, 7, 2.364624251592784),
    (0.975, 9, 2.2621571627982027),
    (0.975, 19, 2.093024054408307),
    (0.975, 30, 2.042272456301233),
    (0.975, 49, 2.0095752371292352),
    (0.975, 199, 1.9719565442517428),
    (0.995, 1, 63.65674116287079),
    (0.995, 2, 9.924843200918229),
    (0.995, 3, 5.840909309733332),
    (0.995, 4, 4.604094871349979),
    (0.995, 7, 3.4994832973504852),
    (0.995, 9, 3.249835541592118),
    (0.995, 19, 2.860934606464972),
    (0.995, 30, 2.7499956535672174),
    (0.995, 49, 2.679951973631546),
    (0.995, 199, 2.600760216058503),
    (0.95, 1, 6.313751514675026),
    (0.95, 2, 2.9199855803537202),
    (0.95, 3, 2.353363434801821),
    (0.95, 4, 2.1318467863266495),
    (0.95, 7, 1.8945786050900062),
    (0.95, 9, 1.8331129326562343),
    (0.95, 19, 1.7291328115213664),
    (0.95, 30, 1.6972608865939525),
    (0.95, 49, 1.6765508926168686),
    (0.95, 199, 1.652546746166629),
    (0.9, 1, 3.0776835371752504),
    (0.9, 2, 1.8856180831641258),
    (0.9, 3, 1.6377443536962093),
    (0.9, 4, 1.5332062740589434),
    (0.9, 7, 1.4149239276505075),
    (0.9, 9, 1.383028738396638),
    (0.9, 19, 1.3277282090268048),
    (0.9, 30, 1.3104150253914115),
    (0.9, 49, 1.2990687847477544),
    (0.9, 199, 1.2858202092594446),
    (0.6, 1, 0.32491969623290673),
    (0.6, 2, 0.28867513459481275),
    (0.6, 3, 0.27667066233268955),
    (0.6, 4, 0.2707222947075968),
    (0.6, 7, 0.2631668613520217),
    (0.6, 9, 0.2609553364739101),
    (0.6, 19, 0.2569228197961536),
    (0.6, 30, 0.25560536495191444),
    (0.6, 49, 0.25472702559919347),
    (0.6, 199, 0.25368607538176513),
    (0.025, 1, -12.706204736174659),
    (0.025, 2, -4.302652729749456),
    (0.025, 3, -3.1824463052837046),
    (0.025, 4, -2.7764451051977908),
    (0.025, 7, -2.364624251592784),
    (0.025, 9, -2.2621571627982027),
    (0.025, 19, -2.093024054408307),
    (0.025, 30, -2.042272456301233),
    (0.025, 49, -2.0095752371292352),
    (0.025, 199, -1.9719565442517428),
    (0.5000001, 1, 3.14163694416106e-07),
    (0.5000001, 2, 2.8312206268310547e-07),
    (0.5000001, 3, 2.719206749036113e-07),
    (0.5000001, 4, 2.673917777080291e-07),
    (0.5000001, 7, 2.58954572632652e-07),
    (0.5000001, 9, 2.5809568279517846e-07),
    (0.5000001, 19, 2.5636927089222153e-07),
    (0.5000001, 30, 2.5636927089222153e-07),
    (0.5000001, 49, 2.4575624618635544e-07),
    (0.5000001, 199, 2.0647654623614278e-07),
]
NORMAL_975 = 1.959963659295063
WILSON = [
    (0, 1, (0.0, 0.7934506312306037)),
    (1, 1, (0.2065493687693964, 1.0)),
    (0, 4, (0.0, 0.48989075351632255)),
    (2, 4, (0.1500390187762632, 0.8499609812237368)),
    (4, 4, (0.5101092464836774, 1.0)),
    (5, 10, (0.2365931220922533, 0.7634068779077468)),
    (0, 10, (0.0, 0.2775327333164262)),
    (3, 8, (0.13684430863867825, 0.6942575643975017)),
    (8, 8, (0.67559250785528, 1.0)),
    (7, 8, (0.5291118776027788, 0.9775825032886813)),
    (1, 50, (0.0035392600951044684, 0.10495441396252886)),
    (25, 50, (0.36644516374970915, 0.6335548362502909)),
    (49, 50, (0.895045586037471, 0.9964607399048954)),
    (0, 400, (8.673617379884035e-19, 0.009512291207303888)),
    (123, 400, (0.2642874045452426, 0.3543748275695695)),
]
# LONG: 40 values in [0, 1.43], ((37 i) mod 11) / 7.
LONG = [((i * 37) % 11) / 7.0 for i in range(40)]
MEANS = [
    ([0.0, 2.0], None, (1.0, (-11.706204736174659, 13.706204736174659))),
    ([0.0, 2.0], (0.0, 1.0), (1.0, (0.0, 1.0))),
    ([1.0, 2.0, 3.0, 4.0, 5.0], None, (3.0, (1.0367568385224448, 4.963243161477555))),
    ([1.0, 2.0, 3.0, 4.0, 5.0], (0.0, 1.0), (3.0, (1.0367568385224448, 1.0))),
    ([0.0, 1.0, 1.0, 0.5], None, (0.625, (-0.13674009041440538, 1.3867400904144054))),
    ([0.0, 1.0, 1.0, 0.5], (0.0, 1.0), (0.625, (0.0, 1.0))),
    ([-0.3, 0.1, 0.25, -1.5, 2.0, 0.0, 0.7], None, (0.17857142857142858, (-0.7972237992433664, 1.1543666563862236))),
    ([-0.3, 0.1, 0.25, -1.5, 2.0, 0.0, 0.7], (0.0, 1.0), (0.17857142857142858, (0.0, 1.0))),
    (LONG, None, (0.6928571428571428, (0.5456088368241541, 0.8401054488901316))),
    (LONG, (0.0, 1.0), (0.6928571428571428, (0.5456088368241541, 0.8401054488901316))),
]
SIGN = [
    (5, 0, 1, 0.0625),
    (1, 1, 0, 1.0),
    (0, 0, 0, 1.0),
    (3, 0, 0, 0.25),
    (9, 3, 0, 0.14599609375),
    (20, 7, 4, 0.0191572904586792),
    (1, 12, 0, 0.00341796875),
    (30, 30, 0, 1.0),
]


# The old normal quantile (t at df = 1e9) was off by 3.3e-7: the incomplete beta loses precision
# at x = df / (df + t^2) = 1 - 4e-9. Wilson bounds therefore moved by up to 6e-8, not 1e-9.
WILSON_TOLERANCE = 1e-7


# Next to the median the old CDF could not resolve p - 0.5 = 1e-7 finely (the incomplete beta's
# relative error, ~1e-15, is 1e-8 of that difference): its quantiles there were off by up to 4.5e-8.
NEAR_MEDIAN = 0.5000001


@pytest.mark.parametrize(("p", "df", "old"), [q for q in T_QUANTILES if q[0] != NEAR_MEDIAN])
def test_t_quantile_unchanged(p, df, old):
    assert float(stats.t.ppf(p, df)) == pytest.approx(old, abs=1e-9)


@pytest.mark.parametrize(("p", "df", "old"), [q for q in T_QUANTILES if q[0] == NEAR_MEDIAN])
def test_t_quantile_near_the_median_within_the_old_resolution(p, df, old):
    assert float(stats.t.ppf(p, df)) == pytest.approx(old, abs=5e-8)


def test_old_normal_quantile_was_off_by_3e7():
    assert float(stats.norm.ppf(0.975)) == pytest.approx(1.959963984540054, abs=1e-15)
    assert abs(float(stats.norm.ppf(0.975)) - NORMAL_975) == pytest.approx(3.25e-7, abs=1e-8)


@pytest.mark.parametrize(("k", "n", "old"), WILSON)
def test_wilson_interval_unchanged(k, n, old):
    assert wilson_interval(k, n) == pytest.approx(old, abs=WILSON_TOLERANCE)


@pytest.mark.parametrize(("values", "bounds", "old"), MEANS)
def test_mean_interval_unchanged(values, bounds, old):
    mean, interval = mean_interval(values, bounds=bounds)
    assert mean == old[0]  # the same sums, in the same order
    assert interval == pytest.approx(old[1], abs=1e-9)


@pytest.mark.parametrize(("wins", "losses", "ties", "old"), SIGN)
def test_sign_test_unchanged(wins, losses, ties, old):
    result = sign_test([1.0] * wins + [-1.0] * losses + [0.0] * ties)
    assert (result["wins"], result["losses"], result["ties"]) == (wins, losses, ties)
    assert result["p_value"] == pytest.approx(old, abs=1e-9)
