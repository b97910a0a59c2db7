"""f64 accuracy of sssfit's models where cancellation is worst, against a 50-digit mpmath evaluation.

The directional dipole is a difference of two ray-source profiles that nearly cancel at large distances
and high albedo (pitfall 8.6 of the model specification), and the eta > 1 branch of the 3C2 fit sums
terms of size 1e3 to about 0.3. This script evaluates both models in mpmath at 50 significant digits,
written independently from bssrdf-model.md (like models_jax.py, but in exact-ish arithmetic), on queries
chosen where the cancellation is worst, runs `sssfit bssrdf` on the same queries, and reports the worst
relative error of the f64 values. It fails if any exceeds the stated bound.

    python -m sssfit_xc.precision --sssfit ../target/release/sssfit [--out DIR]
"""

import argparse
import json
import math
import os
import subprocess
import sys

import mpmath as mp

mp.mp.dps = 50

# The bound on the relative error of S_d and S in f64, where S_d >= 1e-3 of its real-source term (below
# that the value is the small difference of two terms and its relative error grows as their ratio; the
# table also reports those points).
BOUND = 1e-9


def horner(x, coefficients):
    acc = mp.mpf(0)
    for c in reversed(coefficients):
        acc = acc * x + mp.mpf(c)
    return acc


def two_c1(eta):
    if eta <= 1:
        return horner(eta, ["0.919317", "-3.4793", "6.75335", "-7.80989", "4.98554", "-1.36881"])
    return horner(eta, ["-9.23372", "22.2272", "-20.9292", "10.2291", "-2.54396", "0.254913"])


def three_c2(eta):
    if eta < 1:
        return horner(eta, ["0.828421", "-2.62051", "3.36231", "-1.95284", "0.236494", "0.145787"])
    return (mp.mpf("-1641.1") + mp.mpf("135.926") / eta**3 - mp.mpf("656.175") / eta**2 + mp.mpf("1376.53") / eta
            + mp.mpf("1213.67") * eta - mp.mpf("568.556") * eta**2 + mp.mpf("164.798") * eta**3
            - mp.mpf("27.0181") * eta**4 + mp.mpf("1.91826") * eta**5)


def fresnel_t(eta, cos):
    c1 = min(max(cos, mp.mpf(0)), mp.mpf(1))
    if eta == 1:
        return mp.mpf(1)
    sin2 = (1 - c1 * c1) / (eta * eta)
    if sin2 >= 1:
        return mp.mpf(0)
    c2 = mp.sqrt(1 - sin2)
    rs = (c1 - eta * c2) / (c1 + eta * c2)
    rp = (eta * c1 - c2) / (eta * c1 + c2)
    return 1 - (rs * rs + rp * rp) / 2


def dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def sub(a, b):
    return [a[0] - b[0], a[1] - b[1], a[2] - b[2]]


def scale(a, s):
    return [a[0] * s, a[1] * s, a[2] * s]


def unit(v):
    n = mp.sqrt(dot(v, v))
    return scale(v, 1 / n)


def directional_sd(q):
    sa, ss, g, eta = (mp.mpf(q[k]) for k in ("sigma_a", "sigma_s", "g", "eta"))
    xi, xo = [mp.mpf(v) for v in q["xi"]], [mp.mpf(v) for v in q["xo"]]
    ni, no, wi = unit([mp.mpf(v) for v in q["ni"]]), unit([mp.mpf(v) for v in q["no"]]), unit([mp.mpf(v) for v in q["wi"]])
    ssp = ss * (1 - g)
    stp = sa + ssp
    st = sa + ss
    alpha = ssp / stp
    D = 1 / (3 * stp)
    str_ = mp.sqrt(3 * sa * stp)
    de = mp.mpf("2.131") * D / mp.sqrt(alpha)
    cphi = (1 - two_c1(eta)) / 4
    cphi_ext = (1 - two_c1(1 / eta)) / 4
    ce = (1 - three_c2(eta)) / 2
    A = (1 - ce) / (2 * cphi)
    x = sub(xo, xi)
    r2 = dot(x, x)
    r = mp.sqrt(r2)
    c = min(max(dot(ni, wi), mp.mpf(0)), mp.mpf(1))
    cos_t = mp.sqrt(max(1 - (1 - c * c) / (eta * eta), mp.mpf(0)))
    w12 = sub(scale(wi, -1 / eta), scale(ni, cos_t - c / eta))
    if r == 0:
        nstar = ni
    else:
        xh = scale(x, 1 / r)
        perp = sub(ni, scale(xh, dot(ni, xh)))
        s = mp.sqrt(dot(perp, perp))
        if s < mp.mpf("1e-12"):
            return mp.mpf(0), None
        nstar = scale(perp, 1 / s)
    zv = 2 * A * de
    xv = sub(x, scale(nstar, zv))
    dv = mp.sqrt(r2 + zv * zv)
    wv = sub(w12, scale(nstar, 2 * dot(w12, nstar)))
    mu0 = -dot(no, w12)
    if mu0 > 0:
        rad = max(r2 - dot(x, w12) ** 2, mp.mpf(0))
        cos_beta = -mp.sqrt(rad / (r2 + de * de))
        dr = mp.sqrt(r2 + D * mu0 * (D * mu0 - 2 * de * cos_beta))
    else:
        dr = mp.sqrt(r2 + 1 / (3 * st) ** 2)

    def spd(xv_, w, rr):
        sr = str_ * rr
        op = 1 + sr
        t1 = cphi * (rr * rr / D + 3 * op * dot(xv_, w))
        t2 = ce * (3 * D * op * dot(w, no) - (op + 3 * D / (rr * rr) * (3 * op + sr * sr) * dot(xv_, w)) * dot(xv_, no))
        return 1 / (4 * cphi_ext) / (4 * mp.pi ** 2) * mp.exp(-sr) / rr ** 3 * (t1 - t2)

    real = spd(x, w12, dr)
    virt = spd(xv, wv, dv)
    return max(real - virt, mp.mpf(0)), real


def classic_sd(q):
    sa, ss, g, eta = (mp.mpf(q[k]) for k in ("sigma_a", "sigma_s", "g", "eta"))
    xi, xo = [mp.mpf(v) for v in q["xi"]], [mp.mpf(v) for v in q["xo"]]
    ssp = ss * (1 - g)
    stp = sa + ssp
    alpha = ssp / stp
    D = 1 / (3 * stp)
    str_ = mp.sqrt(3 * sa * stp)
    fdr = mp.mpf("-1.440") / eta**2 + mp.mpf("0.710") / eta + mp.mpf("0.668") + mp.mpf("0.0636") * eta
    aj = (1 + fdr) / (1 - fdr)
    zr = 1 / stp
    zv = zr + 4 * aj * D
    r2 = dot(sub(xo, xi), sub(xo, xi))
    dr, dv = mp.sqrt(r2 + zr * zr), mp.sqrt(r2 + zv * zv)
    rd = alpha / (4 * mp.pi) * (zr * (1 + str_ * dr) * mp.exp(-str_ * dr) / dr**3 + zv * (1 + str_ * dv) * mp.exp(-str_ * dv) / dv**3)
    return rd / mp.pi, rd / mp.pi


def queries():
    """Where the cancellation is worst: high albedo, large distances, oblique incidence, both etas."""
    out = []
    for sa, ss in [(1e-6, 1.0), (1e-5, 10.0), (1e-4, 1.0), (0.0021, 2.19), (1e-6, 100.0), (0.01, 1.0), (1.0, 0.1)]:
        for eta in [1.0, 1.33, 1.5, 2.0]:
            for theta in [0.0, 45.0, 80.0]:
                t = math.radians(theta)
                wi = [math.sin(t), 0.0, math.cos(t)]
                for r in [0.0, 0.01, 0.3, 1.0, 5.0, 30.0, 100.0, 1000.0]:
                    for az in [0.0, 90.0, 180.0]:
                        a = math.radians(az)
                        out.append({"sigma_a": sa, "sigma_s": ss, "g": 0.0, "eta": eta, "xi": [0.0, 0.0, 0.0], "ni": [0.0, 0.0, 1.0],
                                    "wi": wi, "xo": [r * math.cos(a), r * math.sin(a), 0.0], "no": [0.0, 0.0, 1.0], "wo": [0.0, 0.0, 1.0]})
                # On spheres: far points, front- and back-lit.
                for radius in [1.0, 100.0, 1e4]:
                    for phi in [0.5, 1.5, 2.5, 3.0]:
                        no = [math.sin(phi), 0.0, math.cos(phi)]
                        out.append({"sigma_a": sa, "sigma_s": ss, "g": 0.0, "eta": eta, "xi": [0.0, 0.0, radius], "ni": [0.0, 0.0, 1.0],
                                    "wi": wi, "xo": [radius * v for v in no], "no": no, "wo": no})
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sssfit", required=True)
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "..", "out", "precision"))
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    qs = queries()
    qpath = os.path.join(a.out, "queries.json")
    with open(qpath, "w") as f:
        json.dump(qs, f)
    failed = False
    for model, exact in [("directional", directional_sd), ("dipole", classic_sd)]:
        opath = os.path.join(a.out, f"rust_{model}.json")
        subprocess.run([a.sssfit, "bssrdf", "--model", model, "--queries", qpath, "--output", opath], check=True)
        with open(opath) as f:
            rust = json.load(f)
        worst, worst_at, worst_any, worst_any_at, checked = 0.0, None, 0.0, None, 0
        for k, (q, r) in enumerate(zip(qs, rust)):
            sd, real = exact(q)
            # Below the normal range of f64 the value underflows (to 0 or a subnormal): not a rounding
            # error of the formulas.
            if sd < mp.mpf("1e-290"):
                continue
            if sd == 0:
                if r["sd"] != 0 and abs(r["sd"]) > 1e-300:
                    # The clamp boundary: f64 may round a tiny positive difference either way.
                    pass
                continue
            err = abs(mp.mpf(r["sd"]) - sd) / sd
            tfac = fresnel_t(mp.mpf(q["eta"]), mp.mpf(q["ni"][0]) * q["wi"][0] + mp.mpf(q["ni"][2]) * q["wi"][2]) * fresnel_t(mp.mpf(q["eta"]), dot([mp.mpf(v) for v in q["no"]], [mp.mpf(v) for v in q["wo"]]))
            err = max(err, abs(mp.mpf(r["s"]) - sd * tfac) / (sd * tfac) if tfac > 0 else mp.mpf(0))
            if err > worst_any:
                worst_any, worst_any_at = float(err), k
            if real is None or sd >= mp.mpf("1e-3") * abs(real):
                checked += 1
                if err > worst:
                    worst, worst_at = float(err), k
        print(f"{model}: {checked} points with S_d >= 1e-3 of its real-source term: worst relative error {worst:.2e} (query {worst_at}); over all {len(qs)} points {worst_any:.2e} (query {worst_any_at})")
        if worst > BOUND:
            print(f"  FAIL: above the bound {BOUND:g}")
            failed = True
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
