"""Compare the Rust forward model's image and Jacobian images with JAX and Dr.Jit, on the same samples.

    python -m sssfit_xc.compare_images --bin ../target/release/sssfit --out out/images
                                       [--radii 1 10] [--models directional dipole]
                                       [--sigma-a 0.01] [--sigma-s 0.3] [--reuse] [--quick]

For every radius and model, ``sssfit export-samples`` writes the default 128 x 128 scene's sample set
(the default quadrature, 256 points per pixel, one half of the mirror-symmetric image) with the Rust
values L and dL/dsigma_a, dL/dsigma_s of every computed pixel (``rust.npy``).  The same image integral
is then evaluated over exactly those samples by:

* JAX, reference model (``models_jax``): ``jacfwd`` on the flat layout (segment_sum) and ``jacrev`` per
  pixel on the padded layout (vmap), and the f64 image alone;
* JAX, structure-of-arrays model (``sd_soa``, the one ``bench`` times): ``jacfwd`` flat and ``jacrev``
  padded;
* Dr.Jit, reference model (``models_drjit``): forward AD, reverse AD (per-pixel parameter copies), and the
  f64 image alone (scatter-add, and a symbolic loop per pixel);
* Dr.Jit, hand-written duals (``sd_soa``): in a symbolic loop per pixel, and flat with scatter-adds.

Every variant is compared with Rust, plus the pairs jacfwd-jacrev, Dr.Jit fwd-rev and JAX-Dr.Jit.

Tolerance, per pixel p and quantity (L, dL/dsigma_a, dL/dsigma_s), a and b the two values:

    |a - b| <= 1e-10 * max(|a|, |b|)  +  1e-11 * F_p  +  1e-300,
    F_p = T21_p * sum_k weight_k * F(sample k),

where F(sample k) is the per-query scale of ``compare_bssrdf.scales`` for S_d or its derivative at the
sample's query (the sum of the magnitudes of the signed monomials whose sum S_d is, plus for a
derivative the chain-rule bound; see compare_bssrdf's docstring).  Why:

* a pixel value is a sum of about 256 terms weight_k * S_d,k, all >= 0 (weights are positive and S_d is
  clamped at 0), but each S_d,k is itself the difference of two profiles of five signed monomials each,
  so its rounding error is a small multiple of u * F(sample k), not of u * S_d,k (measured per point in
  compare_bssrdf: <= 1e-11 F including the boundary constants' own rounding).  Summed with the
  non-negative weights, the pixel's error is at most 1e-11 * F_p.  The derivative images are sums of
  terms of both signs (dL/dsigma_s changes sign across the profile), so their error also scales with the
  sum of the per-sample magnitudes, never with |dL/dsigma| itself, which can be close to 0;
* the order of the summation differs between the variants (sequential per pixel in Rust, segment sums
  and vmapped reductions in JAX, atomic scatter-adds in a scheduling-dependent order in Dr.Jit, 8-way
  partial sums in a symbolic loop): that adds at most (K - 1) u sum |terms| ~ 3e-14 F_p;
* 1e-10 relative is the target where the sums are well conditioned; a modelling or integration
  difference (a forgotten weight factor, a different sample, a wrong derivative term) is 1e-7 or more.
  The run also checks that the criterion rejects a perturbation of 1e-8 of the Rust image and of its
  Jacobian at almost every pixel (``sensitivity``).

Exit status: 0 all within tolerance, 1 a comparison failed, 2 bad input or an export failed.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

import numpy as np

if __package__ in (None, ""):
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    __package__ = "sssfit_xc"

from . import compare_bssrdf as C  # noqa: E402
from . import export_io  # noqa: E402

RTOL, ATOL_REL, TINY = C.RTOL, C.ATOL_REL, C.TINY
QUANTITIES = ("L", "dL_dsigma_a", "dL_dsigma_s")
SCALE_KEYS = ("sd", "dsd_dsigma_a", "dsd_dsigma_s")
CHUNK = 1 << 17


def export(bin_path, folder, radius, model, sigma_a, sigma_s):
    os.makedirs(folder, exist_ok=True)
    cmd = [bin_path, "--quiet", "export-samples", "--radius", repr(float(radius)), "--model", model,
           "--sigma-a", repr(float(sigma_a)), "--sigma-s", repr(float(sigma_s)), "--out", folder]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({r.returncode}): {r.stderr.strip()}")


def pixel_scales(ex, model):
    """F_p for L, dL/dsigma_a, dL/dsigma_s (P, 3), and coverage counts of the samples' regimes."""
    n_s = len(ex["weight"])
    per = np.zeros((n_s, 3))
    counts = dict(samples=n_s, clamped=0, back_lit=0, antipode=0, r_zero=0)
    for start in range(0, n_s, CHUNK):
        sel = slice(start, min(start + CHUNK, n_s))
        q = export_io.sample_queries(ex, sel)
        n = len(q["sigma_a"])
        if n < CHUNK:  # pad to the one compiled size
            q = {k: np.concatenate([v, np.repeat(v[:1], CHUNK - n, axis=0)]) for k, v in q.items()}
        F, t = C.scales(model, q)
        for j, k in enumerate(SCALE_KEYS):
            per[sel, j] = F[k][:n]
        counts["clamped"] += int(np.sum(np.asarray(t["clamped"])[:n]))
        if model == "directional":
            counts["back_lit"] += int(np.sum(~np.asarray(t["front"])[:n]))
            counts["antipode"] += int(np.sum(np.asarray(t["antipode"])[:n]))
            counts["r_zero"] += int(np.sum(np.asarray(t["r_zero"])[:n]))
    sums = np.zeros((len(ex["t21"]), 3))
    np.add.at(sums, ex["pixel"], per * ex["weight"][:, None])
    return sums * ex["t21"][:, None], counts


def compare(a, b, F):
    """Per quantity: (max relative error over all pixels, max err/tol, failures, fraction of pixels where
    the relative term of the tolerance dominates the floor)."""
    out = []
    for j in range(a.shape[1]):
        x, y = a[:, j], b[:, j]
        diff = np.abs(x - y)
        mag = np.maximum(np.abs(x), np.abs(y))
        tol = RTOL * mag + ATOL_REL * F[:, j] + TINY
        bad = ~np.isfinite(x) | ~np.isfinite(y)
        ratio = np.where(bad, np.inf, diff / tol)
        sig = RTOL * mag >= ATOL_REL * F[:, j] + TINY
        with np.errstate(invalid="ignore", divide="ignore"):
            rel = np.where(mag > 0, diff / np.where(mag > 0, mag, 1.0), 0.0)
        rel = np.where(bad, np.inf, rel)
        out.append((float(np.max(rel)), float(np.max(ratio)), int(np.sum(ratio > 1.0)), float(np.mean(sig))))
    return out


def evaluate_all(ex, quick=False):
    """{variant: (P, 3) array (value-only variants: (P, 1))} and {variant: seconds}."""
    from . import image_drjit, image_jax
    sa, ss = ex["sigma_a"], ex["sigma_s"]
    res, secs = {}, {}

    def run(name, f):
        t = time.perf_counter()
        r = f()
        secs[name] = time.perf_counter() - t
        res[name] = np.stack([np.asarray(v, dtype=np.float64) for v in r], axis=1)

    jr = image_jax.JaxImage(ex, impl="ref")
    run("jax jacfwd", lambda: jr.value_and_jacobian(sa, ss, "fwd"))
    run("jax jacrev", lambda: jr.value_and_jacobian(sa, ss, "rev"))
    run("jax f64", lambda: (jr.value(sa, ss),))
    del jr
    if not quick:
        js = image_jax.JaxImage(ex, impl="soa")
        run("jax-soa jacfwd", lambda: js.value_and_jacobian(sa, ss, "fwd"))
        run("jax-soa jacrev", lambda: js.value_and_jacobian(sa, ss, "rev"))
        del js
    dj = image_drjit.DrjitImage(ex)
    run("drjit fwd", lambda: dj.run("ad_fwd", sa, ss))
    run("drjit rev", lambda: dj.run("ad_rev", sa, ss))
    run("drjit dual-loop", lambda: dj.run("dual_loop", sa, ss))
    if not quick:
        run("drjit dual-flat", lambda: dj.run("dual_flat", sa, ss))
    run("drjit f64", lambda: (np.array(dj.value(sa, ss, "flat")),))
    run("drjit f64-loop", lambda: (np.array(dj.value(sa, ss, "loop")),))
    return res, secs


def check_case(folder, label, quick=False):
    ex = export_io.load(folder)
    model = ex["model"]
    rust = ex["rust"]
    if rust is None:
        raise export_io.ExportError(f"{folder}: no rust.npy")
    t0 = time.perf_counter()
    F, counts = pixel_scales(ex, model)
    t_scales = time.perf_counter() - t0
    res, secs = evaluate_all(ex, quick)
    pairs = [(f"rust-{k}", rust[:, :v.shape[1]], v) for k, v in res.items()]
    pairs += [("jax jacfwd-jacrev", res["jax jacfwd"], res["jax jacrev"]),
              ("drjit fwd-rev", res["drjit fwd"], res["drjit rev"]),
              ("jax-drjit", res["jax jacfwd"], res["drjit fwd"])]
    lines = [f"--- {label}: {len(rust)} pixels, {counts['samples']} samples "
             f"(clamped {counts['clamped']}, back-lit {counts['back_lit']}, antipodes {counts['antipode']}, "
             f"r = 0 {counts['r_zero']}); scales {t_scales:.1f} s; "
             + ", ".join(f"{k} {v:.2f} s" for k, v in secs.items())]
    dominated = [x[3] for x in compare(rust, rust, F)]
    lines.append("relative term of the tolerance dominates the floor at "
                 + ", ".join(f"{q} {x:.0%}" for q, x in zip(QUANTITIES, dominated)) + " of the pixels")
    hdr = (f"{'pair':<24}" + "".join(f" {q + ' max rel':>20}" for q in QUANTITIES)
           + f" {'max err/tol':>12} {'fail':>5}")
    lines += [hdr, "-" * len(hdr)]
    ok = True
    for name, a, b in pairs:
        c = compare(a, b, F[:, :a.shape[1]])
        nfail = sum(x[2] for x in c)
        ok &= nfail == 0
        rels = "".join(f" {x[0]:20.3e}" for x in c) + "".join(f" {'-':>20}" for _ in range(3 - len(c)))
        lines.append(f"{name:<24}{rels} {max(x[1] for x in c):12.3e} {nfail:5d}")
    # sensitivity: a 1e-8 relative change of the Rust image must be caught at (almost) every pixel
    caught = []
    for j in range(3):
        pert = rust.copy()
        pert[:, j] *= 1.0 + 1e-8
        c = compare(rust[:, j:j + 1], pert[:, j:j + 1], F[:, j:j + 1])[0]
        caught.append(c[2] / len(rust))
    sens_ok = all(x >= 0.9 for x in caught)
    ok &= sens_ok
    lines.append(f"sensitivity: a 1e-8 relative change is rejected at "
                 + ", ".join(f"{q} {x:.1%}" for q, x in zip(QUANTITIES, caught))
                 + " of the pixels" + ("" if sens_ok else "  <- FAIL (needs >= 90%)"))
    lines.append(f"{label}: {'PASS' if ok else 'FAIL'}")
    print("\n".join(lines), flush=True)
    return ok


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bin", help="the sssfit binary (needed unless --reuse finds every export)")
    ap.add_argument("--out", default=os.path.join(os.path.dirname(os.path.dirname(__file__)), "out", "images"))
    ap.add_argument("--radii", type=float, nargs="+", default=[1.0, 10.0])
    ap.add_argument("--models", nargs="+", default=["directional", "dipole"], choices=("directional", "dipole"))
    ap.add_argument("--sigma-a", type=float, default=0.01)
    ap.add_argument("--sigma-s", type=float, default=0.3)
    ap.add_argument("--reuse", action="store_true", help="use existing exports in --out")
    ap.add_argument("--quick", action="store_true", help="leave out the sd_soa JAX variants and dual-flat")
    a = ap.parse_args(argv)
    t0 = time.perf_counter()
    ok = True
    print(f"compare_images: rtol {RTOL:g}, atol {ATOL_REL:g} * F_p + {TINY:g}; material sigma_a {a.sigma_a:g}, "
          f"sigma_s {a.sigma_s:g}; default scene 128 x 128")
    for model in a.models:
        for radius in a.radii:
            label = f"{model} R={radius:g} mm"
            folder = os.path.join(a.out, f"{model}_R{radius:g}")
            try:
                if not (a.reuse and os.path.exists(os.path.join(folder, "rust.npy"))):
                    if not a.bin:
                        raise RuntimeError("--bin is needed to export")
                    export(a.bin, folder, radius, model, a.sigma_a, a.sigma_s)
                ok &= check_case(folder, label, a.quick)
            except (RuntimeError, OSError, export_io.ExportError) as e:
                print(f"compare_images: {label}: {e}", file=sys.stderr)
                return 2
    print(f"compare_images: {'PASS' if ok else 'FAIL'} ({time.perf_counter() - t0:.0f} s)")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
