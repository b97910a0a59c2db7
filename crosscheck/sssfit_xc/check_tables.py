"""Check the JAX and Dr.Jit models against the reference values of shared/docs/bssrdf-model.md.

    python -m sssfit_xc.check_tables [--slow] [--only jax|drjit]

Every check runs for both implementations. Printed values are compared at the precision they are printed
with: |computed - printed| <= 0.5 unit of the last printed digit (times 1.02, for the printed value's own
rounding of a number that ends in 5).  The checks:

  section 2   Fresnel table (eta = 1.33)
  section 3   moments and constants (polynomial fits), the "exact" column by numerical integration of
              the internal Fresnel reflectance, and the reciprocity identity of the exact moments
  section 9   derived constants of P1/P2, plane tables P1/P2, curved table, classic R_d table (P1),
              closed-form R_d totals and their numerical integration, directional-dipole plane albedos
  4.5 / 8.6   reciprocity examples and the cancellation example
  properties  scale invariance, S_d >= 0, r = 0 finite, antipode exactly 0, finite-difference gradients,
              eta = 1 branch choice of the moment fits
  --slow      end-to-end sphere radiance rows of section 9 (midpoint quadrature; ~1 min)

Exit status 0 when all checks pass; the last line reads "N passed, N failed".
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

import numpy as np

if __package__ in (None, ""):
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    __package__ = "sssfit_xc"

from . import config  # noqa: E402
from . import models_jax as J  # noqa: E402
from .queries import query_record, records_to_arrays  # noqa: E402

try:
    from . import models_drjit as M  # noqa: E402
    from drjit.llvm.ad import Float64  # noqa: E402
except Exception as e:  # pragma: no cover - reported as a failed check
    M = None
    DRJIT_ERROR = e


class Checker:
    def __init__(self):
        self.passed = 0
        self.failed = 0

    def check(self, name, ok, detail=""):
        ok = bool(ok)
        if ok:
            self.passed += 1
        else:
            self.failed += 1
        print(f"{'PASS' if ok else 'FAIL'}  {name}{': ' + detail if detail else ''}")
        return ok

    def printed(self, name, got, want, digits=None, decimals=None):
        """Compare with a printed value at its printed precision (significant digits or decimals)."""
        got = np.atleast_1d(np.asarray(got, dtype=np.float64))
        want = np.atleast_1d(np.asarray(want, dtype=np.float64))
        if decimals is not None:
            tol = 0.5 * 10.0 ** (-decimals) * np.ones_like(want)
        else:
            expo = np.floor(np.log10(np.abs(want)))
            tol = 0.5 * 10.0 ** (expo - digits + 1)
        tol = tol * 1.02
        err = np.abs(got - want)
        ok = np.all(np.isfinite(got)) and np.all(err <= tol)
        worst = int(np.argmax(err / tol))
        return self.check(name, ok, f"{len(want)} values, worst {got[worst]:.10g} vs {want[worst]:.10g} "
                                    f"(|err|/tol {err[worst] / tol[worst]:.3f})")


# ------------------------------------------------------------------------------------------------
# implementation adapters: numpy in, numpy out

class JaxImpl:
    name = "jax"

    @staticmethod
    def fresnel_T(c, eta):
        return np.asarray(J.fresnel_T(np.asarray(c, float), np.asarray(eta, float)))

    @staticmethod
    def fn(f, *a):
        return np.asarray(getattr(J, f)(*[np.asarray(x, float) for x in a]))

    @staticmethod
    def constants(eta):
        return [np.asarray(v) for v in J.boundary_constants(np.asarray(eta, float))]

    @staticmethod
    def terms(model, q):
        return J.terms(model, q)

    @staticmethod
    def evaluate(model, q, mode="fwd"):
        return J.evaluate(model, q, mode)


class DrjitImpl:
    name = "drjit"

    @staticmethod
    def fresnel_T(c, eta):
        c = np.atleast_1d(np.asarray(c, float))
        eta = np.broadcast_to(np.asarray(eta, float), c.shape).copy()
        return np.array(M.fresnel_T(Float64(c), Float64(eta)))

    @staticmethod
    def fn(f, *a):
        return np.array(getattr(M, f)(*[Float64(np.atleast_1d(np.asarray(x, float))) for x in a]))

    @staticmethod
    def constants(eta):
        return [np.array(v) for v in M.boundary_constants(Float64(np.atleast_1d(np.asarray(eta, float))))]

    @staticmethod
    def terms(model, q):
        return M.terms(model, q)

    @staticmethod
    def evaluate(model, q, mode="fwd"):
        return M.evaluate(model, q, mode)


EZ = [0.0, 0.0, 1.0]
O3 = [0.0, 0.0, 0.0]


def _q(records):
    return records_to_arrays(records)


def _dir(theta_deg):
    t = math.radians(theta_deg)
    return [math.sin(t), 0.0, math.cos(t)]


# ------------------------------------------------------------------------------------------------
# reference values (bssrdf-model.md)

FRESNEL = [(0, 0.020059), (30, 0.021112), (45, 0.027521), (60, 0.059126), (80, 0.346916), (89, 0.896047)]

PLANE_P1 = [  # theta_i, x_o, d_r, d_v, real, virtual, S_d
    (0, 0.0, 0.330033, 3.555083, 2.8245031e-01, 6.6282688e-04, 2.8178748e-01),
    (0, 0.1, 0.429276, 3.556489, 1.3756064e-01, 6.6260487e-04, 1.3689804e-01),
    (0, 0.5, 0.792688, 3.590072, 2.9918446e-02, 6.5743665e-04, 2.9261010e-02),
    (0, 1.0, 1.220616, 3.693050, 1.2053293e-02, 6.4295220e-04, 1.1410341e-02),
    (0, 2.0, 2.132792, 4.079046, 4.3849391e-03, 5.9868269e-04, 3.7862564e-03),
    (0, 5.0, 5.056765, 6.135032, 9.4248087e-04, 3.9457838e-04, 5.4790249e-04),
    (45, 1.0, 1.162509, 3.693050, 8.8383747e-03, 6.6736509e-04, 8.1710096e-03),
    (45, -1.0, 1.162509, 3.693050, 1.5963785e-02, 7.2290390e-04, 1.5240881e-02),
    (80, 1.0, 1.105125, 3.693050, 6.7327582e-03, 7.1607906e-04, 6.0166792e-03),
    (80, -1.0, 1.105125, 3.693050, 1.8303097e-02, 7.9342954e-04, 1.7509668e-02),
]
PLANE_P2 = [
    (0, 0.0, 0.333333, 5.052722, 2.5254578e-01, 5.3896011e-07, 2.5254524e-01),
    (0, 1.0, 1.258407, 5.150729, 4.3209444e-03, 3.6207148e-07, 4.3205823e-03),
    (0, 5.0, 5.076189, 7.108446, 5.2199966e-06, -1.6849432e-08, 5.2368461e-06),
    (45, -1.0, 1.191062, 5.150729, 6.6419622e-03, -8.6050857e-09, 6.6419708e-03),
    (80, 1.0, 1.124109, 5.150729, 1.6504776e-03, 2.9812048e-07, 1.6501795e-03),
    (80, -1.0, 1.124109, 5.150729, 8.3548619e-03, -2.7723687e-07, 8.3551391e-03),
]
CURVED = [  # material, phi, d_r, d_v, real, virtual, S_d
    ("P1", 30, 2.675239, 4.397425, 3.6424831e-03, 6.4262302e-04, 2.9998601e-03),
    ("P1", 80, 6.432928, 7.345489, 8.0150604e-04, 4.4265178e-04, 3.5885425e-04),
    ("P1", 100, 7.667550, 8.445178, 5.5570355e-04, 3.5928506e-04, 1.9641849e-04),
    ("P1", 150, 9.664895, 10.292710, 3.2525153e-04, 2.5347251e-04, 7.1779013e-05),
    ("P2", 30, 2.702652, 5.677036, 3.3887040e-04, -1.5265398e-07, 3.3902305e-04),
    ("P2", 100, 7.667693, 9.176732, 4.5631861e-07, 2.6364313e-08, 4.2995430e-07),
]
MATS = {"P1": (0.01, 1.0), "P2": (0.5, 0.5)}
RD_P1 = [(0, 8.220776e-02), (0.1, 8.099720e-02), (0.5, 5.907206e-02), (1, 2.996745e-02),
         (2, 8.788832e-03), (5, 1.222448e-03)]
RD_TOTALS = [((0.01, 1.0), 0.636119), ((0.1, 1.0), 0.308265), ((0.5, 0.5), 0.074229),
             ((0.0021, 2.19), 0.861283)]
ALBEDO = [  # (sigma_a, sigma_s), theta 0, theta 60
    ((0.01, 1.0), 0.85248, 0.86825), ((0.1, 1.0), 0.47230, 0.51095), ((0.5, 0.5), 0.21468, 0.26090),
    ((0.0021, 2.19), 1.09216, 1.09013)]
SPHERE = [  # sigma_a, sigma_s, R, a(deg), L_dir, L_J
    (0.01, 1.0, 5, 45, 0.170501, 0.101083), (0.01, 1.0, 5, 0, 0.20912, 0.138479),
    (0.01, 1.0, 5, 90, 0.0443846, 0.0230251), (0.01, 1.0, 5, 110, 0.0194362, 0.0110513),
    (0.01, 1.0, 5, -30, 0.155723, 0.0981267), (0.1, 1.0, 5, 45, 0.115954, 0.0603010),
    (0.1, 1.0, 5, 0, 0.14290, 0.0851708), (0.1, 1.0, 5, 90, 0.0183623, 0.00696864),
    (0.1, 1.0, 5, 110, 0.00468300, 0.00162244), (0.01, 1.0, 1, 45, 0.0781598, 0.0341774),
    (0.01, 1.0, 1, 110, 0.0416425, 0.0140443), (0.5, 0.5, 5, 45, 0.0586878, 0.0153198),
    (0.5, 0.5, 5, 110, 0.000521503, 6.57619e-05),
]


# ------------------------------------------------------------------------------------------------

def check_fresnel(c, impl):
    th = np.array([t for t, _ in FRESNEL], float)
    F = 1.0 - impl.fresnel_T(np.cos(np.radians(th)), 1.33)
    c.printed(f"[{impl.name}] sec.2 Fresnel F_r table", F, [v for _, v in FRESNEL], decimals=6)
    c.printed(f"[{impl.name}] sec.2 Fresnel T table", 1.0 - F, [1 - v for _, v in FRESNEL], decimals=6)
    # reciprocity of the transmittance: external angle == internal refracted angle with n1=eta, n2=1
    ci = np.linspace(0.05, 1.0, 20)
    st = np.sqrt(1 - ci**2) / 1.33
    ct = np.sqrt(1 - st**2)
    T_int = impl.fresnel_T(ct, 1.0 / 1.33)
    c.check(f"[{impl.name}] sec.2 T(external) == T(internal refracted angle)",
            np.max(np.abs(T_int - impl.fresnel_T(ci, 1.33))) < 1e-14)


def exact_moment(n_rel, k):
    """integral_0^1 F_r(mu) mu^k dmu for light inside a medium of relative index n_rel (n1 = n_rel, n2 = 1),
    by Gauss-Legendre on [0, mu_c] and [mu_c, 1] (mu_c: critical cosine, a kink of F_r)."""
    x, w = np.polynomial.legendre.leggauss(200)
    mu_c = math.sqrt(1.0 - 1.0 / n_rel**2) if n_rel > 1 else 0.0
    total = 0.0
    for a, b in ((0.0, mu_c), (mu_c, 1.0)):
        if b <= a:
            continue
        mu = 0.5 * (b - a) * x + 0.5 * (a + b)
        Fr = np.asarray(J.fresnel_R(mu, 1.0 / n_rel))   # n1 = n_rel, n2 = 1  <=>  relative index 1/n_rel
        total += 0.5 * (b - a) * np.sum(w * Fr * mu**k)
    return total


def check_constants(c, impl):
    eta = 1.33
    n = impl.name
    two_c1 = impl.fn("two_c1", [eta, 1 / eta])
    three_c2 = impl.fn("three_c2", [eta, 1 / eta])
    c.printed(f"[{n}] sec.3 2C1(eta), 2C1(1/eta) (fit)", two_c1, [0.472925, 0.065908], decimals=6)
    c.printed(f"[{n}] sec.3 3C2(eta), 3C2(1/eta) (fit)", three_c2, [0.325534, 0.039453], decimals=6)
    c_phi, c_phi_inv, c_e, A = impl.constants([eta])
    c.printed(f"[{n}] sec.3 C_phi(eta), C_phi(1/eta), 4C_phi(1/eta), C_E, A",
              [c_phi[0], c_phi_inv[0], 4 * c_phi_inv[0], c_e[0], A[0]],
              [0.131769, 0.233523, 0.934092, 0.337233, 2.514886], decimals=6)
    c.printed(f"[{n}] sec.4.3 1/(4 C_phi(1/eta))", 1 / (4 * c_phi_inv[0]), 1.070558, decimals=6)
    A_J = impl.fn("jensen_a", [eta])[0]
    fdr = (A_J - 1) / (A_J + 1)
    c.printed(f"[{n}] sec.3 F_dr Jensen fit, A_J", [fdr, A_J], [0.472357, 2.790444], decimals=6)
    c.printed(f"[{n}] sec.3 R(normal) = 1 - T(0)", 1 - impl.fresnel_T([1.0], eta)[0], 0.020059, decimals=6)
    if n == "jax":  # the exact column does not depend on the model implementation
        ex = [2 * exact_moment(eta, 1), 2 * exact_moment(1 / eta, 1), 3 * exact_moment(eta, 2),
              3 * exact_moment(1 / eta, 2)]
        c.printed("[num] sec.3 exact 2C1(eta), 2C1(1/eta), 3C2(eta), 3C2(1/eta)", ex,
                  [0.471949, 0.065931, 0.328239, 0.039413], decimals=6)
        lhs, rhs = 1 - ex[0], (1 - ex[1]) / eta**2
        c.check("[num] sec.3 reciprocity 1-2C1(eta) = (1-2C1(1/eta))/eta^2 (exact moments)",
                abs(lhs - rhs) < 1e-6, f"{lhs:.8f} vs {rhs:.8f}")
    # eta == 1: branch choice (sssfit_xc/config.py)
    v = [impl.fn("two_c1", [1.0])[0], impl.fn("three_c2", [1.0])[0]]
    want = [0.004333 if config.c1_high_at_one() else 0.000207, -0.00684 if config.c2_high_at_one() else -0.000338]
    c.check(f"[{n}] eta=1 moment branches, rule '{config.eta1_rule()}'",
            abs(v[0] - want[0]) < 1e-9 and abs(v[1] - want[1]) < 1e-9, f"2C1(1)={v[0]:.6g}, 3C2(1)={v[1]:.6g}")


def plane_query(mat, theta, xo, wo=EZ):
    sa, ss = mat
    return query_record(sa, ss, 0.0, 1.33, O3, EZ, _dir(theta), [xo, 0.0, 0.0], EZ, wo)


def check_point_tables(c, impl):
    n = impl.name
    # derived constants of P1 / P2
    for name, (sa, ss), want in (("P1", MATS["P1"], [0.330033, 0.174069, 0.990099, 0.706808, 3.555083]),
                                 ("P2", MATS["P2"], [0.333333, 1.224745, 0.5, 1.004563, 5.052722])):
        t = J.terms("directional", _q([plane_query((sa, ss), 0, 1.0)]))
        got = [t["D"][0], t["sigma_tr"][0], t["alpha_p"][0], t["de"][0], t["zb"][0]]
        if n == "jax":
            c.printed(f"[jax] sec.9 {name} derived D, sigma_tr, alpha', d_e, 2A d_e", got, want, decimals=6)
    for name, mat, rows in (("P1", MATS["P1"], PLANE_P1), ("P2", MATS["P2"], PLANE_P2)):
        q = _q([plane_query(mat, th, xo) for th, xo, *_ in rows])
        t = impl.terms("directional", q)
        rows = np.array([r[2:] for r in rows])
        c.printed(f"[{n}] sec.9 plane {name} d_r, d_v", np.r_[t["d_r"], t["d_v"]], np.r_[rows[:, 0], rows[:, 1]],
                  decimals=6)
        c.printed(f"[{n}] sec.9 plane {name} S'_d real, virtual, S_d",
                  np.r_[t["real"], t["virt"], t["sd"]], np.r_[rows[:, 2], rows[:, 3], rows[:, 4]], digits=8)
    recs = []
    for mat, phi, *_ in CURVED:
        sa, ss = MATS[mat]
        f = math.radians(phi)
        no = [math.sin(f), 0.0, math.cos(f)]
        recs.append(query_record(sa, ss, 0.0, 1.33, [0, 0, 5.0], EZ, EZ, [5 * no[0], 0.0, 5 * no[2]], no, no))
    q = _q(recs)
    t = impl.terms("directional", q)
    rows = np.array([r[2:] for r in CURVED])
    c.printed(f"[{n}] sec.9 curved d_r, d_v", np.r_[t["d_r"], t["d_v"]], np.r_[rows[:, 0], rows[:, 1]], decimals=6)
    c.printed(f"[{n}] sec.9 curved S'_d real, virtual, S_d", np.r_[t["real"], t["virt"], t["sd"]],
              np.r_[rows[:, 2], rows[:, 3], rows[:, 4]], digits=8)
    c.check(f"[{n}] sec.9 curved: phi=100,150 back-lit, 30,80 front-lit",
            list(np.asarray(t["mu0"]) > 0) == [True, True, False, False, True, False])
    # classic R_d, P1
    q = _q([plane_query(MATS["P1"], 0, r) for r, _ in RD_P1])
    t = impl.terms("dipole", q)
    c.printed(f"[{n}] sec.9 classic R_d(r), P1", t["R_d"], [v for _, v in RD_P1], digits=7)
    c.printed(f"[{n}] sec.9 classic z_r, z_v", [t["z_r"][0], t["z_v"][0]], [0.990099, 4.673854], decimals=6)


def check_examples(c, impl):
    n = impl.name
    p1 = MATS["P1"]
    w60, w30 = _dir(60), [-math.sin(math.radians(30)), 0.0, math.cos(math.radians(30))]
    ratios = []
    for xo in (-1.0, 1.0):
        q = _q([query_record(*p1, 0.0, 1.33, O3, EZ, w60, [xo, 0, 0], EZ, w30),
                query_record(*p1, 0.0, 1.33, [xo, 0, 0], EZ, w30, O3, EZ, w60)])
        s = impl.terms("directional", q)["s"]
        if xo < 0:
            c.printed(f"[{n}] sec.4.5 reciprocity example S(i->o), S(o->i), x_o=(-1,0,0)", s,
                      [1.5169e-2, 1.2794e-2], digits=5)
        ratios.append(s[0] / s[1])
    c.printed(f"[{n}] sec.4.5 reciprocity ratios (x_o = -1, +1)", ratios, [1.19, 0.77], digits=2)
    q = _q([plane_query((0.0021, 2.19), 0, 5.0)])
    t = impl.terms("directional", q)
    c.printed(f"[{n}] sec.8.6 cancellation example real, virtual", [t["real"][0], t["virt"][0]],
              [2.63e-3, 2.20e-3], digits=3)
    c.printed(f"[{n}] sec.8.6 cancellation example S_d", t["sd"][0], 4.3e-4, digits=2)


def rd_closed_form(sa, ss, eta=1.33):
    ap = ss / (sa + ss)
    A_J = float(J.jensen_a(eta))
    k = math.sqrt(3 * (1 - ap))
    return ap / 2 * (1 + math.exp(-4 / 3 * A_J * k)) * math.exp(-k)


def _radial_nodes():
    edges = [0.0, 0.01, 0.03, 0.1, 0.3, 1, 3, 10, 30, 100, 300, 1000]
    x, w = np.polynomial.legendre.leggauss(24)
    rr, ww = [], []
    for a, b in zip(edges[:-1], edges[1:]):
        rr.append(0.5 * (b - a) * x + 0.5 * (a + b))
        ww.append(0.5 * (b - a) * w)
    return np.concatenate(rr), np.concatenate(ww)


def plane_integral(impl, model, mat, theta, nphi=96):
    """integral of S_d over the plane z = 0 (x_i = 0, n = e_z, w_i at theta): polar Gauss x trapezoid."""
    rr, wr = _radial_nodes()
    phi = (np.arange(nphi) + 0.5) * 2 * math.pi / nphi
    R, P = np.meshgrid(rr, phi, indexing="ij")
    W = (wr[:, None] * rr[:, None]) * (2 * math.pi / nphi) * np.ones_like(P)
    N = R.size
    xo = np.stack([(R * np.cos(P)).ravel(), (R * np.sin(P)).ravel(), np.zeros(N)], axis=1)
    q = {"sigma_a": np.full(N, mat[0]), "sigma_s": np.full(N, mat[1]), "g": np.zeros(N), "eta": np.full(N, 1.33),
         "xi": np.zeros((N, 3)), "ni": np.tile(EZ, (N, 1)), "wi": np.tile(_dir(theta), (N, 1)), "xo": xo,
         "no": np.tile(EZ, (N, 1)), "wo": np.tile(EZ, (N, 1))}
    sd = impl.terms(model, q)["sd"]
    return float(np.sum(sd * W.ravel()))


def check_integrals(c, impl):
    n = impl.name
    if n == "jax":
        c.printed("[num] sec.5/9 closed-form R_d totals", [rd_closed_form(*m) for m, _ in RD_TOTALS],
                  [v for _, v in RD_TOTALS], decimals=6)
    tot = [math.pi * plane_integral(impl, "dipole", m, 0) for m, _ in RD_TOTALS]
    c.printed(f"[{n}] sec.9 numerical integral of R_d over the plane == totals", tot,
              [v for _, v in RD_TOTALS], decimals=6)
    c.check(f"[{n}] sec.5 numerical R_d total == closed form to 1e-7",
            max(abs(t - rd_closed_form(*m)) for t, (m, _) in zip(tot, RD_TOTALS)) < 1e-7,
            f"max diff {max(abs(t - rd_closed_form(*m)) for t, (m, _) in zip(tot, RD_TOTALS)):.2e}")
    cphi_inv = float(J.boundary_constants(1.33)[1])
    alb = []
    want = []
    for m, a0, a60 in ALBEDO:
        for th, v in ((0, a0), (60, a60)):
            alb.append(math.pi * 4 * cphi_inv * plane_integral(impl, "directional", m, th))
            want.append(v)
    c.printed(f"[{n}] sec.9 directional-dipole plane albedo (theta 0, 60)", alb, want, decimals=5)


def _random_queries(seed, n):
    from .gen_queries import generate
    recs, labels = generate(seed, scale=0.15)
    idx = [i for i, lab in enumerate(labels) if lab["group"] in ("sphere_random", "scene", "plane_random", "r0")]
    return [recs[i] for i in idx[:n]], [labels[i] for i in idx[:n]]


def check_properties(c, impl):
    n = impl.name
    recs, labels = _random_queries(7, 300)
    q = _q(recs)
    for model in ("directional", "dipole"):
        t = impl.terms(model, q)
        c.check(f"[{n}] {model}: finite and S_d >= 0 on {len(recs)} random points",
                np.all(np.isfinite(t["sd"])) and np.all(t["sd"] >= 0) and np.all(np.isfinite(t["s"])))
        # scale invariance S(k sigma; x/k) = k^2 S(sigma; x)
        k = 2.0
        q2 = dict(q)
        q2["sigma_a"] = q["sigma_a"] * k
        q2["sigma_s"] = q["sigma_s"] * k
        q2["xi"] = q["xi"] / k
        q2["xo"] = q["xo"] / k
        t2 = impl.terms(model, q2)
        ok = t["sd"] > 1e-250
        rel = np.max(np.abs(t2["sd"][ok] / k**2 - t["sd"][ok]) / t["sd"][ok])
        c.check(f"[{n}] {model}: scale invariance S(2 sigma; x/2) = 4 S(sigma; x)", rel < 1e-9,
                f"max rel dev {rel:.2e}")
        # finite differences of log sigma vs AD
        ev = impl.evaluate(model, q, "fwd")
        worst = 0.0
        for p in ("sigma_a", "sigma_s"):
            h = 1e-5
            qp, qm = dict(q), dict(q)
            qp[p] = q[p] * math.exp(h)
            qm[p] = q[p] * math.exp(-h)
            fd = (impl.terms(model, qp)["sd"] - impl.terms(model, qm)["sd"]) / (2 * h)   # d sd / d log sigma
            ad = ev[f"dsd_d{p}"] * q[p]
            sel = (t["sd"] > 1e-250) & ~np.asarray(t.get("clamped", np.zeros(len(t["sd"]), dtype=bool)))
            scale = np.maximum(np.abs(ad), 1e-3 * t["sd"])
            worst = max(worst, float(np.max(np.abs(fd - ad)[sel] / scale[sel])))
        c.check(f"[{n}] {model}: AD derivatives == central differences in log sigma", worst < 1e-6,
                f"max rel dev {worst:.2e}")
    # r = 0 and antipodes
    recs = [query_record(0.01, 1.0, 0.0, 1.33, [0, 0, 5.0], EZ, _dir(th), [0, 0, 5.0], EZ, EZ)
            for th in (0, 30, 60, 85)]
    recs += [query_record(sa, ss, 0.0, 1.33, [0, 0, R], EZ, _dir(th), [0, 0, -R], [0, 0, -1.0], [0, 0, -1.0])
             for sa, ss, R, th in ((0.01, 1.0, 5.0, 0), (0.5, 0.5, 1.0, 40), (1e-4, 10.0, 0.5, 70))]
    q = _q(recs)
    for mode in ("fwd", "rev"):
        e = impl.evaluate("directional", q, mode)
        finite = all(np.all(np.isfinite(e[k])) for k in e)
        r0_ok = np.all(e["sd"][:4] > 0)
        anti_ok = all(np.all(e[k][4:] == 0.0) for k in e)
        c.check(f"[{n}] r = 0 finite and > 0; antipode exactly 0 with zero derivatives ({mode})",
                finite and r0_ok and anti_ok)
    t = impl.terms("directional", q)
    c.check(f"[{n}] r = 0 is front-lit with d_r = D mu0",
            np.all(np.asarray(t["front"])[:4])
            and np.allclose(t["d_r"][:4], (1 / 3.03) * t["mu0"][:4], rtol=1e-12, atol=0))
    # pitfall 8.4: mu0 = 6e-17 > 0 takes the front-lit branch
    q = _q([query_record(0.01, 1.0, 0.0, 1.33, [0, 0, 5.0], EZ, EZ, [5.0, 0, 5.0 * math.cos(math.pi / 2)],
                         [1.0, 0.0, math.cos(math.pi / 2)], [1.0, 0.0, 0.0])])
    t = impl.terms("directional", q)
    c.check(f"[{n}] pitfall 8.4 example (mu0 = 6e-17) is front-lit", bool(np.asarray(t["front"])[0]),
            f"mu0 = {float(t['mu0'][0]):.3g}")


def sphere_radiance(impl, model, sa, ss, R, a_deg, nth=1000, nph=2000):
    """Section 7: L_o at x_o = R (sin a, 0, cos a), w_L = e_z, w_o = (sin45, 0, cos45), E = 1, by the
    midpoint rule in light-aligned spherical coordinates over the lit hemisphere."""
    th = (np.arange(nth) + 0.5) * (math.pi / 2) / nth
    ph = (np.arange(nph) + 0.5) * 2 * math.pi / nph
    T, P = np.meshgrid(th, ph, indexing="ij")
    n_i = np.stack([(np.sin(T) * np.cos(P)).ravel(), (np.sin(T) * np.sin(P)).ravel(), np.cos(T).ravel()], 1)
    dA = (R * R * np.sin(T) * (math.pi / 2 / nth) * (2 * math.pi / nph)).ravel()
    N = n_i.shape[0]
    a = math.radians(a_deg)
    no = np.array([math.sin(a), 0.0, math.cos(a)])
    wo = np.array([math.sin(math.pi / 4), 0.0, math.cos(math.pi / 4)])
    q = {"sigma_a": np.full(N, sa), "sigma_s": np.full(N, ss), "g": np.zeros(N), "eta": np.full(N, 1.33),
         "xi": R * n_i, "ni": n_i, "wi": np.tile(EZ, (N, 1)), "xo": np.tile(R * no, (N, 1)),
         "no": np.tile(no, (N, 1)), "wo": np.tile(wo, (N, 1))}
    t = impl.terms(model, q)
    # s includes T12 and T21; cos = n_i . w_L
    return float(np.sum(t["s"] * n_i[:, 2] * dA))


def check_sphere(c, impl):
    n = impl.name
    for sa, ss, R, a, l_dir, l_j in SPHERE:
        got = [sphere_radiance(impl, "directional", sa, ss, R, a), sphere_radiance(impl, "dipole", sa, ss, R, a)]
        rel = [abs(g / w - 1) for g, w in zip(got, (l_dir, l_j))]
        tol = 1e-4    # the quadrature converges to ~2e-5 here (O(h) at the front/back-lit switch)
        c.check(f"[{n}] sec.9 sphere L_o ({sa}, {ss}, R={R}, a={a}) dir/J", max(rel) < tol,
                f"{got[0]:.6g} vs {l_dir}, {got[1]:.6g} vs {l_j} (rel {rel[0]:.1e}, {rel[1]:.1e})")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--slow", action="store_true", help="also the end-to-end sphere radiance rows")
    ap.add_argument("--only", choices=("jax", "drjit"))
    a = ap.parse_args(argv)
    c = Checker()
    impls = []
    if a.only in (None, "jax"):
        impls.append(JaxImpl)
    if a.only in (None, "drjit"):
        if M is None:
            c.check("Dr.Jit import", False, repr(DRJIT_ERROR))
        else:
            impls.append(DrjitImpl)
    t0 = time.time()
    for impl in impls:
        check_fresnel(c, impl)
        check_constants(c, impl)
        check_point_tables(c, impl)
        check_examples(c, impl)
        check_integrals(c, impl)
        check_properties(c, impl)
        if a.slow:
            check_sphere(c, impl)
    print(f"check_tables: {time.time() - t0:.1f} s")
    print(f"{c.passed} passed, {c.failed} failed")
    return 0 if c.failed == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
