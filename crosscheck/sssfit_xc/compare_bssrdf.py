"""Compare ``sssfit bssrdf`` output with the JAX and Dr.Jit reimplementations.

    python -m sssfit_xc.compare_bssrdf --model directional --queries Q.json [--rust OUT.json]
                                       [--labels Q.labels.json] [--skip-group NAME ...]

Evaluates both Python models on the queries (values; derivatives by jax.jacfwd and jax.jacrev, and by
Dr.Jit forward and reverse mode), then compares, per quantity (sd, s and their derivatives with respect
to sigma_a and sigma_s), the pairs rust-jax, rust-drjit, jax-drjit, jacfwd-jacrev and drjit fwd-rev.
Without --rust only the Python pairs are compared.  Exit status: 0 all within tolerance, 1 some
comparison failed, 2 bad input.

Tolerance (per query point, per quantity; a and b the two values compared):

    |a - b| <= RTOL * max(|a|, |b|) + ATOL_REL * F + TINY,   RTOL = 1e-10, ATOL_REL = 1e-11, TINY = 1e-300

* RTOL = 1e-10: all implementations evaluate the same closed-form expression in float64 (unit roundoff
  1.1e-16).  Where the function is smooth and well conditioned the differences are rounding only (a few
  1e-16 to 1e-14 relative, observed JAX vs Dr.Jit); 1e-10 leaves room for different but equivalent
  algebra, while a modelling difference (a constant, a branch, a convention; all >= 1e-7 relative) fails.
* The floor ATOL_REL * F, with F computed per point with the JAX model.  The directional dipole's S_d is a
  sum of signed monomials -- five per source, S'_d = pref * (C_phi r^2/D + C_phi 3(1+s r)(x.w)
  - C_E 3D(1+s r)(w.n_o) + C_E (1+s r)(x.n_o) + C_E (3D/r^2)(3(1+s r)+(s r)^2)(x.w)(x.n_o)), and real minus
  virtual -- that can cancel almost completely (large r, high albedo, pitfall 8.6; negative virtual
  terms), so its rounding error is proportional to the sum of the magnitudes of those monomials, not to
  |S_d|.  Hence
      F(sd) = sum_m |m|                      (classic dipole: its two positive R_d terms / pi, = sd)
      F(s)  = T12 T21 F(sd)
      F(d sd/d sigma_k) = sum_m |d m/d sigma_k| + F(sd) (1/sigma_s' + 1/sigma_t' + |d sigma_tr/d sigma_k| (d_r + d_v))
  where the last term bounds the chain-rule contributions inside each monomial's derivative (they cancel
  where a derivative changes sign); F(d s/d sigma_k) = T12 T21 F(d sd/d sigma_k).
  ATOL_REL = 1e-11: besides a few dozen roundings (~1e-15 F), the boundary constants carry their own
  rounding -- the eta > 1 fit of 3C2 sums terms of size ~1e3 down to ~0.3 (section 3), so C_E and A have
  a relative rounding error of up to ~1e-12 that depends on how the polynomial is evaluated (measured:
  |3C2 error| <= 5e-13 for eta in [1, 1.6]).  1e-11 F leaves a factor 10 over that and is still ~1e4
  times smaller than any modelling difference.  A file-wide floor such as 1e-12 * max|value| would not
  test the far-field points at all (values there go down to 1e-200); the per-point floor does.
* TINY = 1e-300 only absorbs subnormal/underflow noise.
* Exact zeros: where the JAX model says the directional dipole is clamped (real - virtual <= 0) or the
  points are antipodal, every implementation must return sd = s = 0 and all four derivatives = 0
  exactly (the clamp has zero gradient).  The two Python models must agree exactly on that region.
The generator (gen_queries.py) removes ill-conditioned points (branch switch mu0 ~ 0, near-antipodes,
the clamp boundary), where a comparison at this level would test rounding, not the model.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np

if __package__ in (None, ""):
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    __package__ = "sssfit_xc"

from . import config  # noqa: E402
from . import models_drjit as M  # noqa: E402
from . import models_jax as J  # noqa: E402
from .queries import OUTPUT_FIELDS, read_output, read_queries, subset, write_output  # noqa: E402

RTOL = 1e-10
ATOL_REL = 1e-11
TINY = 1e-300
DERIVS = ("dsd_dsigma_a", "dsd_dsigma_s", "ds_dsigma_a", "ds_dsigma_s")


def scales(model, q):
    """Per-point magnitude F of the contributions that are summed, for each output quantity."""
    t = J.terms(model, q)
    keys = J.MONOMIALS[model]
    d = J.evaluate(model, q, "fwd", keys=keys)
    F = {"sd": sum(np.abs(t[k]) for k in keys)}
    T = t["T12"] * t["T21"]
    F["s"] = T * F["sd"]
    sa, ss, g = q["sigma_a"], q["sigma_s"], q["g"]
    sp = ss * (1.0 - g)
    stp = sa + sp
    str_ = np.sqrt(3.0 * sa * stp)
    dstr = {"a": 3.0 * (stp + sa) / (2.0 * str_), "s": 3.0 * sa * (1.0 - g) / (2.0 * str_)}
    for c in ("a", "s"):
        chain = 1.0 / sp + 1.0 / stp + np.abs(dstr[c]) * (t["d_r"] + t["d_v"])
        Fd = sum(np.abs(d[f"d{k}_dsigma_{c}"]) for k in keys) + F["sd"] * chain
        F[f"dsd_dsigma_{c}"] = Fd
        F[f"ds_dsigma_{c}"] = T * Fd
    return F, t


def python_results(model, q):
    res = {
        "jax": J.evaluate(model, q, "fwd"),
        "jax_rev": J.evaluate(model, q, "rev"),
        "drjit": M.evaluate(model, q, "fwd"),
        "drjit_rev": M.evaluate(model, q, "rev"),
    }
    return res


def compare_pair(a, b, F, fields):
    """Returns {field: dict(ratio=array, rel=array, fail=bool array)}."""
    out = {}
    for k in fields:
        x, y = a[k], b[k]
        diff = np.abs(x - y)
        mag = np.maximum(np.abs(x), np.abs(y))
        tol = RTOL * mag + ATOL_REL * F[k] + TINY
        bad = ~np.isfinite(x) | ~np.isfinite(y)
        ratio = np.where(bad, np.inf, diff / tol)
        with np.errstate(invalid="ignore", divide="ignore"):
            rel = np.where(mag > 0, diff / np.where(mag > 0, mag, 1.0), 0.0)
        rel = np.where(bad, np.inf, rel)
        # "significant" lanes: those where the relative criterion dominates the floor
        sig = (RTOL * mag >= ATOL_REL * F[k] + TINY) | bad
        out[k] = dict(ratio=ratio, rel=rel, sig=sig, fail=ratio > 1.0)
    return out


def exact_zero_check(name, r, zero_mask):
    """Lanes in zero_mask must have sd = s = all derivatives = 0 exactly."""
    fails = np.zeros(len(zero_mask), dtype=bool)
    for k in OUTPUT_FIELDS:
        fails |= zero_mask & (r[k] != 0.0)
    return fails


def _label(labels, i):
    if labels is None:
        return ""
    lab = labels[i]
    return lab.get("group", "")


def _eta1_diagnosis(q, rust, F, labels):
    """If Rust disagrees at eta == 1 points, say which moment-fit branch rule it matches there."""
    e1 = np.nonzero(q["eta"] == 1.0)[0]
    if len(e1) == 0:
        return []
    qs = subset(q, e1)
    rs = subset(rust, e1)
    Fs = {k: v[e1] for k, v in F.items()}

    def worst():
        ref = J.evaluate("directional", qs, "fwd")
        cmp = compare_pair(rs, ref, Fs, OUTPUT_FIELDS)
        return max(float(np.max(c["ratio"])) for c in cmp.values())

    now = worst()
    if now <= 1.0:
        return []
    out = ["", f"eta == 1 points ({len(e1)}): rust disagrees under the rule '{config.eta1_rule()}' "
               f"(max err/tol {now:.3g})"]
    prev = config.eta1_rule()
    try:
        for name in config.ETA1_RULES:
            if name == prev:
                continue
            config.set_eta1_rule(name)
            w = worst()
            out.append(f"  with --eta1-branch {name}: max err/tol {w:.3g}" + ("  <- rust matches this rule" if w <= 1 else ""))
    finally:
        config.set_eta1_rule(prev)
    return out


def run(model, q, rust=None, labels=None, verbose=3, write_ref=None, quiet=False):
    n = len(q["sigma_a"])
    F, t = scales(model, q)
    res = python_results(model, q)
    if write_ref:
        write_output(write_ref, res["jax"])
    zero = np.asarray(t["clamped"], dtype=bool)
    if model == "directional":
        zero = zero | np.asarray(t["antipode"], dtype=bool)

    pairs = []
    if rust is not None:
        pairs += [("rust-jax", rust, res["jax"], OUTPUT_FIELDS),
                  ("rust-drjit", rust, res["drjit"], OUTPUT_FIELDS)]
    pairs += [("jax-drjit", res["jax"], res["drjit"], OUTPUT_FIELDS),
              ("jacfwd-jacrev", res["jax"], res["jax_rev"], OUTPUT_FIELDS),
              ("drjit fwd-rev", res["drjit"], res["drjit_rev"], OUTPUT_FIELDS)]

    ok = True
    lines = []
    hdr = f"{'pair':<14} {'quantity':<13} {'max rel err':>11} {'max err/tol':>11} {'fail':>5}  worst point"
    lines.append(f"model={model}  points={n}  rtol={RTOL:g}  atol={ATOL_REL:g}*F(point)+{TINY:g}  "
                 f"eta=1 moment branches: {config.eta1_rule()}")
    lines.append(hdr)
    lines.append("-" * len(hdr))
    failures = []
    for name, a, b, fields in pairs:
        cmp = compare_pair(a, b, F, fields)
        for k in fields:
            c = cmp[k]
            i = int(np.argmax(c["ratio"]))
            relsig = np.where(c["sig"], c["rel"], 0.0)
            nfail = int(np.sum(c["fail"]))
            ok &= nfail == 0
            lines.append(f"{name:<14} {k:<13} {np.max(relsig):11.3e} {np.max(c['ratio']):11.3e} {nfail:5d}"
                         f"  #{i} {_label(labels, i)}")
            if nfail:
                for j in np.argsort(-c["ratio"])[:min(nfail, verbose)]:
                    failures.append(f"  {name} {k} #{j} [{_label(labels, j)}]: {float(a[k][j])!r} vs {float(b[k][j])!r}"
                                    f" (err/tol {c['ratio'][j]:.3g}, F {F[k][j]:.3g})")
                groups = {}
                for j in np.nonzero(c["fail"])[0]:
                    g = _label(labels, j) or "?"
                    groups[g] = groups.get(g, 0) + 1
                failures.append(f"  {name} {k}: failing points by group: {groups}")
    # exact zeros in the clamp / antipode region
    lines.append("")
    zsrc = [("jax", res["jax"]), ("jax_rev", res["jax_rev"]), ("drjit", res["drjit"]),
            ("drjit_rev", res["drjit_rev"])]
    if rust is not None:
        zsrc.insert(0, ("rust", rust))
    tm = M.terms(model, q)
    dj_zero = np.asarray(tm.get("clamped", np.zeros(n, dtype=bool)), dtype=bool)
    if model == "directional":
        dj_zero = dj_zero | np.asarray(tm["antipode"], dtype=bool)
    nmis = int(np.sum(dj_zero != zero))
    ok &= nmis == 0
    lines.append(f"clamp/antipode region (exact zeros required): {int(zero.sum())} points; "
                 f"JAX and Dr.Jit disagree on the region at {nmis} points")
    for name, r in zsrc:
        zf = exact_zero_check(name, r, zero)
        nz = int(zf.sum())
        ok &= nz == 0
        msg = f"  {name:<10} non-zero outputs in the region: {nz}"
        if nz:
            j = int(np.nonzero(zf)[0][0])
            msg += f" (first #{j} [{_label(labels, j)}]: " + ", ".join(
                f"{k}={float(r[k][j])!r}" for k in OUTPUT_FIELDS) + ")"
        lines.append(msg)
    if failures:
        lines.append("")
        lines.append("worst failures:")
        lines.extend(failures)
    if rust is not None and model == "directional":
        lines.extend(_eta1_diagnosis(q, rust, F, labels))
    lines.append("")
    lines.append(f"{model}: {'PASS' if ok else 'FAIL'}")
    if not quiet:
        print("\n".join(lines))
    return ok, lines


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", required=True, choices=("directional", "dipole"))
    ap.add_argument("--queries", required=True)
    ap.add_argument("--rust", help="output JSON of `sssfit bssrdf` for the same queries")
    ap.add_argument("--labels", help="labels JSON (default: QUERIES with .labels.json, if it exists)")
    ap.add_argument("--skip-group", action="append", default=[],
                    help="leave out the points of this label group (repeatable)")
    ap.add_argument("--write-ref", help="write the JAX results in the Rust output format to this file")
    ap.add_argument("--verbose", type=int, default=3, help="failing points to print per quantity")
    ap.add_argument("--eta1-branch", choices=sorted(config.ETA1_RULES), default=None,
                    help="moment-fit branch rule at eta == 1 (default: $SSSFIT_XC_ETA1_BRANCH or 'reference'; "
                         "see sssfit_xc/config.py)")
    a = ap.parse_args(argv)
    if a.eta1_branch:
        config.set_eta1_rule(a.eta1_branch)
    try:
        q = read_queries(a.queries)
        n = len(q["sigma_a"])
        lab_path = a.labels or ((a.queries[:-5] if a.queries.endswith(".json") else a.queries) + ".labels.json")
        labels = None
        if os.path.exists(lab_path):
            with open(lab_path) as f:
                labels = json.load(f)
            if len(labels) != n:
                raise ValueError(f"{lab_path}: {len(labels)} labels for {n} queries")
        rust = read_output(a.rust, n) if a.rust else None
    except (OSError, ValueError) as e:
        print(f"compare_bssrdf: {e}", file=sys.stderr)
        return 2
    if a.skip_group:
        if labels is None:
            print("compare_bssrdf: --skip-group needs a labels file", file=sys.stderr)
            return 2
        keep = np.array([lab.get("group") not in a.skip_group for lab in labels])
        print(f"skipping groups {a.skip_group}: {int((~keep).sum())} points")
        q = subset(q, keep)
        labels = [lab for lab, k in zip(labels, keep) if k]
        if rust is not None:
            rust = subset(rust, keep)
    ok, _ = run(a.model, q, rust, labels, a.verbose, a.write_ref)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
