"""Fit the Mitsuba 3 fixtures (crosscheck/fixtures/, made by mitsuba_fixtures.py) with `sssfit fit`.

The path model (`--model path`) must recover the true coefficients of every fixture within 3 of its
reported standard errors and within 3%; the two dipole models are fitted beside it, for the record
(their model error is the point of the comparison, so they are not judged; they need a directional
light, so the constant environment has none). The observations come from an
independent renderer, so this is a fit without the inverse crime.

    python -m sssfit_xc.fit_fixtures --bin ../target/release/sssfit --out out/fixtures [--spp-scale K]

`--spp-scale K` multiplies the path model's samples per pixel (default 1: 1024 for the directional
scenes, 4096 for the constant environment, whose image separates sigma_a from sigma_s less well).
The fixture m6 is a mesh (a turned ellipsoid, issue 33): the path model fits it on the same triangles
Mitsuba rendered, with a snapshot to a model share of 0.75 (a mesh path costs about 13 times a sphere's
and has no mirror half, so the default 0.5 takes about 8 minutes; 0.75 about 2); the dipoles are fitted
to it on the same triangles (`forward::MeshIntegral`, about 35 s for both).
Exit status 1 if a path fit misses.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
FIXTURES = os.path.join(os.path.dirname(HERE), "fixtures")

# Samples per pixel of the path model's last record, per fixture.
PATH_SPP = {"m1_R10_eta1": 1024, "m2_R3_eta1": 1024, "m3_R5_eta133_constant": 4096,
            "m6_ellipsoid_eta1": 1024}
# Further options of the path fit, per fixture.
PATH_ARGS = {"m6_ellipsoid_eta1": ["--model-noise-share", "0.75"]}


def fit(binary: str, name: str, model: str, out: str, spp: int | None, extra=()) -> tuple[dict, float]:
    report = os.path.join(out, f"{name}_{model}.json")
    cmd = [binary, "-q", "fit", "--scene", os.path.join(FIXTURES, f"{name}.toml"), "--observed",
           os.path.join(FIXTURES, f"{name}.exr"), "--model", model, "--report", report]
    if spp is not None:
        cmd += ["--spp", str(spp)]
    cmd += list(extra)
    t = time.time()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    with open(report) as f:
        return json.load(f)["channels"][0], time.time() - t


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bin", required=True, help="the sssfit binary")
    ap.add_argument("--out", required=True, help="output folder")
    ap.add_argument("--spp-scale", type=int, default=1)
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    ok = True
    rows = []
    for name, spp in PATH_SPP.items():
        with open(os.path.join(FIXTURES, f"{name}.json")) as f:
            meta = json.load(f)
        truth = (meta["sigma_a"], meta["sigma_s"])
        path, seconds = fit(args.bin, name, "path", args.out, spp * args.spp_scale, PATH_ARGS.get(name, ()))
        # The BSSRDF models need a directional light.
        dipoles = ({m: fit(args.bin, name, m, args.out, None)[0] for m in ("directional", "dipole")}
                   if meta["light"] == "directional" else {})
        estimate = (path["sigma_a"], path["sigma_s"])
        stderr = (path["stderr_sigma_a"], path["stderr_sigma_s"])
        rel = [e / t - 1.0 for e, t in zip(estimate, truth)]
        z = [(e - t) / s if s else float("inf") for e, t, s in zip(estimate, truth, stderr)]
        passed = path["converged"] and all(abs(x) < 3.0 for x in z) and all(abs(r) < 0.03 for r in rel)
        ok &= passed
        rows.append({"fixture": name, "truth": truth, "path": path, "seconds": seconds, "z": z,
                     "relative_error": rel, "pass": passed, **{m: d for m, d in dipoles.items()}})
        shape = f"mesh {meta['mesh']}, sigma_t R_bound" if "mesh" in meta else "sigma_t R"
        print(f"{name} ({shape} = {meta['sigma_t_R']:.2f}, Mitsuba {meta['spp']} spp): "
              f"{'PASS' if passed else 'FAIL'} in {seconds:.1f} s")
        records = path["path"]["records"]
        print(f"    truth         sigma_a = {truth[0]:.5g}, sigma_s = {truth[1]:.5g}")
        print(f"    path          sigma_a = {estimate[0]:.5g} +- {stderr[0]:.2g} ({100 * rel[0]:+.2f}%, "
              f"z {z[0]:+.2f}), sigma_s = {estimate[1]:.5g} +- {stderr[1]:.2g} ({100 * rel[1]:+.2f}%, "
              f"z {z[1]:+.2f}); records {records} spp")
        for m, d in dipoles.items():
            print(f"    {m:<13} sigma_a = {d['sigma_a']:.5g} ({100 * (d['sigma_a'] / truth[0] - 1):+.0f}%), "
                  f"sigma_s = {d['sigma_s']:.5g} ({100 * (d['sigma_s'] / truth[1] - 1):+.0f}%), "
                  f"E' {d['e_prime']:.3g}")
    with open(os.path.join(args.out, "fit_fixtures.json"), "w") as f:
        json.dump(rows, f, indent=2)
    print("fit_fixtures:", "OK" if ok else "FAILED")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
