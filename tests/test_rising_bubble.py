"""The rising bubble of Hysing et al. (2009), case 1 (density ratio 10, viscosity ratio 10), on
moving particles (scene ``rising_bubble``, model lagrangian_ns): maximum rise velocity V_c,
centroid y_c(3) and minimum circularity against the published values (TP2D, 1/h = 320, Table V;
``tests/two_phase_references.py``). The case and its sampling: ``tests/rising_bubble.py``;
run time against error at several resolutions: ``benchmarks/bench_rising_bubble.py``
(``benchmarks/results/rising_bubble_cpu.json``).

Tolerances come from that benchmark's measured errors, not tuned to pass: about 1.25 x the error
measured at the resolution (the runs are deterministic on the CPU; the margin is for another
platform's float ordering and small changes). Measured relative errors (max V_c, y_c(3), min
circularity): h = 1/20 (R/h = 5, 861 particles, 158 steps): +13.6 %, +6.9 %, -3.6 %; 1/30:
+5.6 %, +3.5 %, -2.2 %; 1/40 (3321 particles, 447 steps): +5.0 %, +1.7 %, -3.1 %; 1/60: +4.3 %,
+0.4 %, -4.2 % (the circularity error grows: the bubble deforms more than the reference). The coarse
case is far from the reference but converging: it fails if the balance of buoyancy, drag and
surface tension breaks (with the body force applied explicitly the bubble reached 0.8 m/s by
t = 0.13; with the shift's normal component dropped both ways, 'tangential', the errors at 1/20
were +19.9 %, +8.0 %, -6.8 %)"""

import pytest

from rising_bubble import run_bubble
from two_phase_references import HYSING_2009

REF = HYSING_2009["case1"]
TOL_COARSE = {"max_rise_velocity": 0.17, "centroid_y_at_t3": 0.086, "min_circularity": 0.045}  # h = 1/20
TOL_FINE = {"max_rise_velocity": 0.063, "centroid_y_at_t3": 0.021, "min_circularity": 0.039}  # h = 1/40


def _check(r, tol):
    err = r["rel_error"]
    for key, bound in tol.items():
        assert abs(err[key]) < bound, (key, err[key], bound)


def test_rising_bubble_case1_coarse():
    r = run_bubble(1 / 20)
    _check(r, TOL_COARSE)
    assert r["t_max_rise_velocity"] == pytest.approx(REF["t_max_rise_velocity"], abs=0.15)  # measured 0.90 (ref 0.92)
    assert r["t_min_circularity"] == pytest.approx(REF["t_min_circularity"], abs=0.3)  # measured 1.91 (ref 1.90)


@pytest.mark.slow
def test_rising_bubble_case1_fine():
    _check(run_bubble(1 / 40), TOL_FINE)
