"""Published reference values for validating two-phase flow (issue 24), with their sources.

Rising bubble: S. Hysing, S. Turek, D. Kuzmin, N. Parolini, E. Burman, S. Ganesan, L. Tobiska,
"Quantitative benchmark computations of two-dimensional bubble dynamics", Int. J. Numer. Meth.
Fluids 60 (2009) 1259-1288, DOI 10.1002/fld.1934. Domain [0, 1] x [0, 2], no-slip top and bottom,
free-slip sides; bubble (fluid 2) of radius 0.25 centred at (0.5, 0.5) in fluid 1; gravity
g = 0.98 downward; t in [0, 3]. Benchmark quantities over the bubble region Omega_2: centroid
``y_c = int y / int 1``, rise velocity ``V_c = int u_y / int 1``, circularity ``P_a / P_b`` (the
perimeter of the area-equivalent circle over the bubble's perimeter).

What is here and how it was checked (the paper itself could not be opened from this machine):
- the physical parameters of both cases: Hysing et al. Table I, as set in Basilisk's test
  ``src/test/rising.c`` (rho1 1000, mu1 10; case 1 rho2 100, mu2 1, sigma 24.5; case 2 rho2 1,
  mu2 0.1, sigma 1.96) and in a public ADR quoting Table I for case 1;
- case 1 benchmark values of group 1 (TP2D, finest grid 1/h = 320), Hysing et al. Table V, as
  quoted with the table number by a public project's ADR (``ADR 0096``, rcfd); the three values
  (0.2417, 0.9013, 1.0813) are also quoted by a second, independent project's README; the paper's
  text gives y_c(3) = 1.081 +- 0.001 and V_c,max = 0.2419 +- 0.0002 over all groups;
- case 2 values are LEFT OUT: no searchable source quoting its table was found.

Dam break (Martin & Moyce 1952): already in the repository, ``tests/test_models_wcsph.py``
(``MM_A1125``, ``MM_A225``: surge front Z/a against T = t sqrt(2 g / a), Phil. Trans. R. Soc.
Lond. A 244:312-324, Fig. 3, n^2 = 2, as digitised in PySPH's ``db_exp_data.py``).
"""

HYSING_2009 = {
    "citation": "Hysing et al., Int. J. Numer. Meth. Fluids 60 (2009) 1259-1288, DOI 10.1002/fld.1934",
    "setup": {"domain": [[0.0, 0.0], [1.0, 2.0]], "bubble_center": [0.5, 0.5], "bubble_radius": 0.25,
              "gravity": 0.98, "t_end": 3.0, "walls": "no-slip top and bottom, free-slip sides"},
    "case1": {
        "params": {"rho1": 1000.0, "rho2": 100.0, "mu1": 10.0, "mu2": 1.0, "sigma": 24.5},  # Table I
        # Table V, group 1 (TP2D), 1/h = 320
        "max_rise_velocity": 0.2417,
        "t_max_rise_velocity": 0.9213,
        "centroid_y_at_t3": 1.0813,
        "min_circularity": 0.9013,
        "t_min_circularity": 1.9041,
        "source": "Table V (TP2D, 1/h = 320)",
    },
    "case2": {
        "params": {"rho1": 1000.0, "rho2": 1.0, "mu1": 10.0, "mu2": 0.1, "sigma": 1.96},  # Table I
        # benchmark values not verified from a searchable source: left out on purpose
    },
}
