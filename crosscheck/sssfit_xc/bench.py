"""Side-by-side speed: Rust (release), JAX (jit) and Dr.Jit (LLVM) on exactly the same work.

    python -m sssfit_xc.bench --bin ../target/release/sssfit --speed ../target/release/examples/xc_speed
                              [--radius 10] [--model directional] [--runs 7] [--rounds 3] [--out out/bench]

(a) The prediction of the default 128 x 128 scene with its 2-parameter Jacobian (and the f64 image alone)
    over the sample set of ``sssfit export-samples`` (default quadrature, 256 points per pixel, the
    mirror half: about 1.36 M BSSRDF evaluations at R = 10 mm), every implementation reading the same
    samples; (b) the bare BSSRDF S = T12 S_d T21 over the first 10^6 of those samples as queries, f64 and
    with the two derivatives.

Timings are warm (one untimed call first; JAX jit compiled, Dr.Jit kernels cached), the median of
``--runs`` calls; with ``--rounds`` > 1 the whole set is repeated in turn (Rust, JAX, Dr.Jit, ...) and
both the median over the rounds and the best round are reported (the machine is shared: the best round is
the least disturbed one of each system; the ratios are given for both).  The load
average is printed before and after.  Every timed result is checked against the Rust values (1e-9 of
the column's largest magnitude: a check that the work is the same; the strict comparison is
``compare_images``).  JAX: XLA's CPU backend runs a jitted element-wise program on one thread, so the
JAX figures include a variant split over two host devices (``XLA_FLAGS=--xla_force_host_platform_
device_count=2``, set here before JAX is imported).  Dr.Jit uses its thread pool (2 threads).

Writes ``OUT/bench.json`` and prints a markdown table with the ratios (time of the other / time of
Rust; > 1 means Rust is faster).
"""

from __future__ import annotations

import os

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=2")

import argparse  # noqa: E402
import json  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

if __package__ in (None, ""):
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    __package__ = "sssfit_xc"

import drjit as dr  # noqa: E402
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
from drjit.llvm.ad import Array3f64, Float64  # noqa: E402

from . import export_io, image_drjit, image_jax  # noqa: E402
from . import models_drjit as M  # noqa: E402
from . import models_jax as J  # noqa: E402
from . import sd_soa  # noqa: E402
from .compare_images import export  # noqa: E402


def load():
    return os.getloadavg()


def timed(f, runs):
    """Median wall time of ``runs`` calls of f (which must block until its result is ready), after one
    warm-up call; and the last result."""
    r = f()
    ts = []
    for _ in range(runs):
        t = time.perf_counter()
        r = f()
        ts.append(time.perf_counter() - t)
    return float(np.median(ts)), r


def jx(f):
    return lambda: jax.block_until_ready(f())


def drj(f):
    def g():
        r = f()
        dr.sync_thread()
        return r
    return g


def check(name, got, want, failures):
    """got, want: sequences of arrays (columns); relative to each column's largest magnitude."""
    for j, (a, b) in enumerate(zip(got, want)):
        a = np.asarray(a, dtype=np.float64).reshape(-1)
        err = float(np.max(np.abs(a - b)) / max(float(np.max(np.abs(b))), 1e-300))
        if not err <= 1e-9:
            failures.append(f"{name}: column {j} differs from Rust by {err:.3g} (relative to max)")


# ----------------------------------------------------------------------------------------------
# (b) the bare BSSRDF

class JaxBssrdf:
    """S = T12 S_d T21 at N queries (the sd_soa model or the reference one), value and jacfwd."""

    def __init__(self, q, model, impl):
        self.model, self.impl = model, impl
        g, eta = float(q["g"][0]), float(q["eta"][0])
        wi = tuple(float(c) for c in q["wi"][0])
        if impl == "soa":
            soa = lambda a: tuple(jnp.asarray(np.ascontiguousarray(a[:, k])) for k in range(3))  # noqa: E731
            self.data = dict(xi=soa(q["xi"]), ni=soa(q["ni"]), xo=soa(q["xo"]), no=soa(q["no"]),
                             wo=soa(q["wo"]))

            def s(sig, d):
                o = sd_soa.ops("jax")
                c = sd_soa.coefficients(o, model, sig[0], sig[1], g, eta)
                sd = sd_soa.SD[model](o, c, d["xi"], d["ni"], wi, d["xo"], d["no"])
                dot = sd_soa._dot
                return J.fresnel_T(dot(d["ni"], wi), eta) * sd * J.fresnel_T(dot(d["no"], d["wo"]), eta)
        else:
            self.data = {k: jnp.asarray(q[k]) for k in ("xi", "ni", "xo", "no", "wo")}
            wi_a, eta_a = jnp.asarray(wi), jnp.asarray(eta)

            def s(sig, d):
                return J.TERMS[model](sig[0], sig[1], g, eta_a, d["xi"], d["ni"], wi_a, d["xo"], d["no"],
                                      d["wo"])["s"]
        self._value = jax.jit(s)
        self._jac = jax.jit(jax.jacfwd(lambda sig, d: (s(sig, d), s(sig, d)), has_aux=True))

    def value(self, sa, ss):
        return self._value(jnp.asarray([sa, ss]), self.data)

    def jacobian(self, sa, ss):
        return self._jac(jnp.asarray([sa, ss]), self.data)


class DrjitBssrdf:
    def __init__(self, q, model):
        self.model = model
        self.g, self.eta = float(q["g"][0]), float(q["eta"][0])
        self.wi = tuple(float(c) for c in q["wi"][0])
        v3 = lambda a: Array3f64(np.ascontiguousarray(a.T))  # noqa: E731
        self.xi, self.ni, self.xo, self.no, self.wo = (v3(q[k]) for k in ("xi", "ni", "xo", "no", "wo"))
        self.n = len(q["xi"])
        dr.eval(self.xi, self.ni, self.xo, self.no, self.wo)

    def _s(self, sa, ss):
        return M.TERMS[self.model](sa, ss, self.g, self.eta, self.xi, self.ni, Array3f64(*self.wi), self.xo,
                                   self.no, self.wo)["s"]

    def value(self, sa, ss):
        s = self._s(Float64(sa), Float64(ss))
        dr.eval(s)
        return s

    def ad_fwd(self, sa, ss):
        out = []
        for p in range(2):
            sig = [Float64(sa), Float64(ss)]
            dr.enable_grad(sig[p])
            s = self._s(*sig)
            dr.forward(sig[p])
            g, v = dr.grad(s), dr.detach(s)
            dr.eval(v, g)
            out.append((v, g))
        return out[0][0], out[0][1], out[1][1]

    def ad_rev(self, sa, ss):
        a, b = dr.full(Float64, sa, self.n), dr.full(Float64, ss, self.n)
        dr.enable_grad(a, b)
        s = self._s(a, b)
        v = dr.detach(s)
        dr.backward(s)
        ga, gb = dr.grad(a), dr.grad(b)
        dr.eval(v, ga, gb)
        return v, ga, gb

    def dual(self, sa, ss):
        o = sd_soa.ops("dual")
        c = sd_soa.coefficients(o, self.model, *sd_soa.seeded(sa, ss), self.g, self.eta)
        t = (lambda a: (a.x, a.y, a.z))
        sd = sd_soa.SD[self.model](o, c, t(self.xi), t(self.ni), self.wi, t(self.xo), t(self.no))
        wi = Array3f64(*self.wi)
        T = M.fresnel_T(dr.dot(self.ni, wi), self.eta) * M.fresnel_T(dr.dot(self.no, self.wo), self.eta)
        out = (sd.v * T, sd.a * T, sd.s * T)
        dr.eval(*out)
        return out


# ----------------------------------------------------------------------------------------------

def round_python(ex, q, want_img, want_q, runs, objs, failures):
    """One round of every JAX and Dr.Jit timing; returns {name: seconds}."""
    sa, ss = ex["sigma_a"], ex["sigma_s"]
    t = {}
    ji, jd, di, jbs, jbr, db = (objs[k] for k in ("ji", "jd", "di", "jbs", "jbr", "db"))
    img = [want_img[:, j] for j in range(3)]
    q_val, q_jac = [want_q[:, 0]], [want_q[:, 1], want_q[:, 2], want_q[:, 3]]

    def rec(name, f, want, conv):
        t[name], r = timed(f, runs)
        check(name, conv(r), want, failures)

    def jac_cols(r, join=np.asarray):   # (jacobian (N, 2), value (N,)) -> [value, d/dsigma_a, d/dsigma_s]
        jac = join(r[0])
        return [join(r[1]), jac[:, 0], jac[:, 1]]

    def dr_cols(r):
        return [np.array(x) for x in r]

    # (a) the image integral
    rec("jax soa f64 image", jx(lambda: ji.value_raw(sa, ss)), img[:1], lambda r: [np.asarray(r)])
    rec("jax soa jacfwd", jx(lambda: ji.jacobian_raw(sa, ss, "fwd")), img, jac_cols)
    rec("jax soa jacrev", jx(lambda: ji.jacobian_raw(sa, ss, "rev")), img, jac_cols)
    if jd is not None:
        rec("jax soa f64 image, 2 devices", jx(lambda: jd.value_raw(sa, ss)), img[:1], lambda r: [jd._join(r)])
        rec("jax soa jacfwd, 2 devices", jx(lambda: jd.jacobian_raw(sa, ss)), img,
            lambda r: jac_cols(r, jd._join))
    rec("drjit f64 image (scatter)", drj(lambda: di.value(sa, ss, "flat")), img[:1], lambda r: [np.array(r)])
    rec("drjit f64 image (loop)", drj(lambda: di.value(sa, ss, "loop")), img[:1], lambda r: [np.array(r)])
    for v in image_drjit.VARIANTS:
        rec(f"drjit {v}", drj(lambda v=v: getattr(di, v)(sa, ss)), img, dr_cols)
    # (b) the bare BSSRDF
    rec("jax soa bssrdf f64", jx(lambda: jbs.value(sa, ss)), q_val, lambda r: [np.asarray(r)])
    rec("jax soa bssrdf jacfwd", jx(lambda: jbs.jacobian(sa, ss)), q_jac, jac_cols)
    rec("jax ref bssrdf f64", jx(lambda: jbr.value(sa, ss)), q_val, lambda r: [np.asarray(r)])
    rec("jax ref bssrdf jacfwd", jx(lambda: jbr.jacobian(sa, ss)), q_jac, jac_cols)
    rec("drjit bssrdf f64", drj(lambda: db.value(sa, ss)), q_val, lambda r: [np.array(r)])
    for v in ("ad_fwd", "ad_rev", "dual"):
        rec(f"drjit bssrdf {v}", drj(lambda v=v: getattr(db, v)(sa, ss)), q_jac, dr_cols)
    return t


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    ap.add_argument("--bin", default=os.path.join(here, "..", "target", "release", "sssfit"))
    ap.add_argument("--speed", default=os.path.join(here, "..", "target", "release", "examples", "xc_speed"))
    ap.add_argument("--out", default=os.path.join(here, "out", "bench"))
    ap.add_argument("--radius", type=float, default=10.0)
    ap.add_argument("--model", default="directional", choices=("directional", "dipole"))
    ap.add_argument("--sigma-a", type=float, default=0.01)
    ap.add_argument("--sigma-s", type=float, default=0.3)
    ap.add_argument("--runs", type=int, default=7)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--queries", type=int, default=1_000_000)
    a = ap.parse_args(argv)
    load0 = load()
    folder = os.path.join(a.out, f"{a.model}_R{a.radius:g}")
    export(a.bin, folder, a.radius, a.model, a.sigma_a, a.sigma_s)
    ex = export_io.load(folder)
    rust_q = os.path.join(folder, "bssrdf_rust.npy")

    def rust_round():
        cmd = [a.speed, "--export", folder, "--runs", str(a.runs), "--queries", str(a.queries),
               "--write-bssrdf", rust_q]
        r = subprocess.run(cmd, capture_output=True, text=True)
        if r.returncode != 0:
            raise SystemExit(f"bench: {' '.join(cmd)} failed:\n{r.stderr}")
        return json.loads(r.stdout)

    first = rust_round()
    want_img = ex["rust"]
    want_q = np.load(rust_q)
    n_q = len(want_q)
    q = export_io.sample_queries(ex, slice(0, n_q))
    print(f"bench: {a.model}, R = {a.radius:g} mm, {len(want_img)} pixels, {len(ex['weight'])} samples, "
          f"{n_q} BSSRDF queries; runs {a.runs}, rounds {a.rounds}; Rust threads {first['threads']}, "
          f"Dr.Jit threads {dr.thread_count()}, JAX devices {jax.device_count()}; "
          f"load average {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}", flush=True)
    objs = dict(ji=image_jax.JaxImage(ex, impl="soa"), di=image_drjit.DrjitImage(ex),
                jbs=JaxBssrdf(q, a.model, "soa"), jbr=JaxBssrdf(q, a.model, "ref"), db=DrjitBssrdf(q, a.model))
    objs["jd"] = image_jax.JaxImageDevices(ex) if jax.device_count() >= 2 else None
    # the Rust BSSRDF values: the f64 S and the dual's value agree to rounding
    if not np.array_equal(want_q[:, 0], want_q[:, 1]):
        print("bench: note: Rust's f64 and Grad2 values of S differ in the last bits")
    print(f"bench: Rust kernel {first['kernel']}; its bare BSSRDF against the scalar kernel: "
          f"{first['bssrdf_lanes_vs_scalar_max_rel']:.1e} of the largest value; column batch against "
          f"the array batch: {first['bssrdf_columns_vs_array_max_abs']:.1e} (absolute)")
    failures = []
    rounds = []
    for k in range(a.rounds):
        rr = first if k == 0 else rust_round()
        rounds.append(dict(rust=rr, python=round_python(ex, q, want_img, want_q, a.runs, objs, failures)))
        print(f"  round {k + 1}: rust image+jacobian {rr['image_and_jacobian_s']:.4f} s, load "
              f"{load()[0]:.2f}", flush=True)
    load1 = load()
    keys = ("image_s", "image_and_jacobian_s", "bssrdf_f64_s", "bssrdf_grad2_s", "bssrdf_f64_1thread_s",
            "bssrdf_grad2_1thread_s", "image_scalar_s", "image_and_jacobian_scalar_s", "bssrdf_f64_scalar_s",
            "bssrdf_grad2_scalar_s", "bssrdf_columns_f64_s", "bssrdf_columns_grad2_s",
            "bssrdf_columns_f64_1thread_s", "bssrdf_columns_grad2_1thread_s", "bssrdf_columns_grad2_fresh_s",
            "bssrdf_columns_grad2_wi_columns_s")
    keys = tuple(k for k in keys if k in first)
    med = {k: float(np.median([r["rust"][k] for r in rounds])) for k in keys}
    best = {k: float(np.min([r["rust"][k] for r in rounds])) for k in keys}
    for k in rounds[0]["python"]:
        med[k] = float(np.median([r["python"][k] for r in rounds]))
        best[k] = float(np.min([r["python"][k] for r in rounds]))
    n_s = len(ex["weight"])

    lines = ["| work | implementation | median of rounds (s) | best round (s) | M evaluations/s (best) | "
             "time / Rust's (best) | time / Rust's (median) |", "|---|---|---|---|---|---|---|"]

    def row(work, name, key, rust_key, n):
        lines.append(f"| {work} | {name} | {med[key]:.4f} | {best[key]:.4f} | {n / best[key] / 1e6:.1f} | "
                     f"{best[key] / best[rust_key]:.2f} | {med[key] / med[rust_key]:.2f} |")

    kernel = first["kernel"]
    jac, rj = "image + Jacobian", "image_and_jacobian_s"
    row(jac, f"Rust `image_and_jacobian`, lanes ({kernel})", rj, rj, n_s)
    row(jac, "Rust `image_and_jacobian`, scalar kernel (Grad2)", "image_and_jacobian_scalar_s", rj, n_s)
    jac_jax = [k for k in ("jax soa jacfwd", "jax soa jacrev", "jax soa jacfwd, 2 devices") if k in med]
    jac_dr = ["drjit ad_fwd", "drjit ad_rev", "drjit dual_flat", "drjit dual_loop"]
    for k in jac_jax + jac_dr:
        row(jac, k, k, rj, n_s)
    img, ri = "f64 image", "image_s"
    row(img, f"Rust `image`, lanes ({kernel})", ri, ri, n_s)
    row(img, "Rust `image`, scalar kernel (f64)", "image_scalar_s", ri, n_s)
    for k in ("jax soa f64 image", "jax soa f64 image, 2 devices", "drjit f64 image (scatter)",
              "drjit f64 image (loop)"):
        if k in med:
            row(img, k, k, ri, n_s)
    bj, rb = "BSSRDF + 2 derivatives", "bssrdf_columns_grad2_s"
    # The Rust column rows take w_i as one direction (the light's), as the JAX and Dr.Jit kernels do.
    row(bj, f"Rust `s_wrt_sigma_columns_into` (columns, reused, the light's w_i), lanes ({kernel}), 2 threads",
        rb, rb, n_q)
    if "bssrdf_columns_grad2_wi_columns_s" in first:
        row(bj, f"Rust `s_wrt_sigma_columns_into`, w_i as 3 more columns, lanes ({kernel}), 2 threads",
            "bssrdf_columns_grad2_wi_columns_s", rb, n_q)
    row(bj, f"Rust `s_wrt_sigma_columns_into` (columns, reused), lanes ({kernel}), 1 thread",
        "bssrdf_columns_grad2_1thread_s", rb, n_q)
    if "bssrdf_columns_grad2_fresh_s" in first:
        row(bj, f"Rust `s_wrt_sigma_columns` (columns, fresh at every call), lanes ({kernel}), 2 threads",
            "bssrdf_columns_grad2_fresh_s", rb, n_q)
    row(bj, f"Rust `bssrdf_wrt_sigma_many` (array), lanes ({kernel}), 2 threads", "bssrdf_grad2_s", rb, n_q)
    row(bj, f"Rust `bssrdf_wrt_sigma_many`, lanes ({kernel}), 1 thread", "bssrdf_grad2_1thread_s", rb, n_q)
    row(bj, "Rust `s` over Grad2 (scalar kernel), 2 threads", "bssrdf_grad2_scalar_s", rb, n_q)
    for k in ("jax soa bssrdf jacfwd", "jax ref bssrdf jacfwd", "drjit bssrdf ad_fwd", "drjit bssrdf ad_rev",
              "drjit bssrdf dual"):
        row(bj, k, k, rb, n_q)
    bf, rf = "BSSRDF f64", "bssrdf_columns_f64_s"
    row(bf, f"Rust `s_columns_into` (columns, reused), lanes ({kernel}), 2 threads", rf, rf, n_q)
    row(bf, f"Rust `s_columns_into` (columns, reused), lanes ({kernel}), 1 thread",
        "bssrdf_columns_f64_1thread_s", rf, n_q)
    row(bf, f"Rust `sd_and_s_many` (array), lanes ({kernel}), 2 threads", "bssrdf_f64_s", rf, n_q)
    row(bf, f"Rust `sd_and_s_many`, lanes ({kernel}), 1 thread", "bssrdf_f64_1thread_s", rf, n_q)
    row(bf, "Rust `s` (f64, scalar kernel), 2 threads", "bssrdf_f64_scalar_s", rf, n_q)
    for k in ("jax soa bssrdf f64", "jax ref bssrdf f64", "drjit bssrdf f64"):
        row(bf, k, k, rf, n_q)

    targets = []
    met = lambda ok: "met" if ok else "NOT met"  # noqa: E731
    for label, t in (("best round", best), ("median of rounds", med)):
        jax_best = min(t[k] for k in jac_jax)
        dr_best = min(t[k] for k in jac_dr)
        r = t[rj]
        targets.append(f"image + Jacobian ({label}): best JAX / Rust = {jax_best / r:.2f} (target >= 3: "
                       f"{met(jax_best / r >= 3)}); best Dr.Jit / Rust = {dr_best / r:.2f} "
                       f"(target >= 1: {met(dr_best / r >= 1)})")
        dr_img = min(t[k] for k in ("drjit f64 image (scatter)", "drjit f64 image (loop)") if k in t)
        targets.append(f"f64 image ({label}): best Dr.Jit / Rust = {dr_img / t[ri]:.2f} (target >= 1: "
                       f"{met(dr_img / t[ri] >= 1)})")
        dr_b = min(t[k] for k in ("drjit bssrdf ad_fwd", "drjit bssrdf ad_rev", "drjit bssrdf dual"))
        targets.append(f"BSSRDF + 2 derivatives ({label}): best Dr.Jit / Rust = {dr_b / t[rb]:.2f} "
                       f"(target >= 1: {met(dr_b / t[rb] >= 1)})")
    print("\n".join(lines))
    print("\n" + "\n".join(targets))
    print(f"load average before {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}, after "
          f"{load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}")
    os.makedirs(a.out, exist_ok=True)
    with open(os.path.join(a.out, "bench.json"), "w") as f:
        json.dump(dict(median=med, best=best, rounds=rounds, load_before=load0, load_after=load1,
                       samples=n_s, queries=n_q, pixels=len(want_img), table=lines, targets=targets,
                       failures=failures), f, indent=1)
    if failures:
        print("bench: results differ from Rust (not the same work?):\n  " + "\n  ".join(failures[:20]))
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
