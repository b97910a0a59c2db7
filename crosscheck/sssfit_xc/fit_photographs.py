"""Measure photographs of the Mitsuba 3 fixtures: `sssfit photograph`, then `sssfit fit --model path
--exposure free --offset free --saturation`.

Each fixture (crosscheck/fixtures/, Mitsuba 3 renders sssfit has never seen) is made into a
photograph by sssfit's synthetic camera: an exposure of 1/30, 2.5 or 30 (unknown to the fit), a black
level, shot and read noise (1% of the peak signal at the peak), a white level that clips the
brightest pixels, 14-bit quantisation, and no `stderr` channel. Under the directional lamp (m1, m2)
the path model must measure sigma_a and sigma_s within 3% (or 2.5 of its standard errors, whichever
is larger) and the exposure within 2%, each fit within 15 minutes on 2 cores.

Under the constant environment (m3) a sphere's image barely tells a brighter camera from a whiter
material: with the exposure free its standard error is 15-25%, so the check there is that the
intervals say so (the truth within 2.5 of them, or no standard error at all), and that with the
exposure known (`--exposure 2.5`, a calibrated camera) the material is measured within 3% (or 2.5
standard errors).

    python -m sssfit_xc.fit_photographs --bin ../target/release/sssfit --out out/photographs [--seeds N]

`--seeds N` (default 1, CI) photographs every case with N noise seeds and prints the coverage of the
intervals: the fraction of estimates within 1 and 2 standard errors of the truth (about 68% and 95%
for honest ones); `--seeds 8` is 64 fits, about 8 minutes on 2 cores
(docs/photographs.md has its table). Exit status 1 if a fit misses.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time

import numpy as np

from .fit_fixtures import FIXTURES, PATH_SPP

# The exposures: 30x either way, and the 2.5 (one stop and a bit).
EXPOSURES = (1.0 / 30.0, 2.5, 30.0)
SECONDS_PER_FIT = 15 * 60
DIRECTIONAL = ("m1_R10_eta1", "m2_R3_eta1")
CONSTANT = "m3_R5_eta133_constant"
ESTIMATES = ("sigma_a", "sigma_s", "exposure")


def radiance(path: str) -> np.ndarray:
    import mitsuba as mi

    mi.set_variant("scalar_rgb")
    bitmap = mi.Bitmap(path)
    names = [f.name for f in bitmap.struct_()]
    return np.array(bitmap, dtype=np.float64)[..., names.index("R")]


def camera(values: np.ndarray, exposure: float) -> dict:
    """Camera settings in units of the photograph's peak signal `P = k max L`: shot noise of 1% at
    the peak, read noise 0.2%, a black level 5%, 14 bits; the white level is chosen from the
    photograph itself (`photograph`)."""
    peak = exposure * float(values.max())
    return {"exposure": exposure, "black_level": 0.05 * peak, "shot": 1e-4 * peak,
            "read_noise": 2e-3 * peak, "bits": 14}


def photograph(binary: str, source: str, settings: dict, seed: int, out: str) -> dict:
    """The photograph of `source` by the camera `settings` with the noise of `seed`, its white level
    at the brightest 1% of the sphere's pixels of the same photograph unclipped (the same seed draws
    the same noise): those clip. The settings with the white level."""
    def shoot(s: dict) -> None:
        cmd = [binary, "-q", "photograph", "--observed", source, "--out", out, "--seed", str(seed)]
        for key, value in s.items():
            if key != "bits" or "white_level" in s:
                cmd += [f"--{key.replace('_', '-')}", repr(value)]
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)

    shoot(settings)
    sphere = radiance(source) > 0
    white = float(np.quantile(radiance(out)[sphere], 0.99))
    settings = {**settings, "white_level": white}
    shoot(settings)
    return settings


def fit(binary: str, scene: str, image: str, settings: dict, exposure: str, spp: int,
        report: str) -> tuple[dict, float]:
    # Left out: the pixels at the white level (and their neighbours), where the sensor clipped.
    cmd = [binary, "-q", "fit", "--scene", scene, "--observed", image, "--model", "path",
           "--exposure", exposure, "--offset", "free", "--saturation", repr(settings["white_level"]),
           "--spp", str(spp), "--report", report]
    t = time.time()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    with open(report) as f:
        return json.load(f), time.time() - t


def z_scores(c: dict, truth: dict) -> dict:
    """(estimate - truth) / stderr of each estimate; None without a standard error."""
    out = {}
    for key, t in truth.items():
        se = c.get(f"stderr_{key}")
        out[key] = (c[key] - t) / se if se else None
    return out


def judge(c: dict, truth: dict, z: dict, seconds: float, exposure_known: bool, directional: bool) -> bool:
    """The issue's criteria under the lamp; the honesty of the intervals under the environment."""
    if not c["converged"] or seconds > SECONDS_PER_FIT:
        return False
    if directional or exposure_known:
        coefficients = all(
            z[key] is not None and (abs(c[key] / truth[key] - 1) <= 0.03 or abs(z[key]) <= 2.5)
            for key in ("sigma_a", "sigma_s"))
        return coefficients and (exposure_known or abs(c["exposure"] / truth["exposure"] - 1) <= 0.02)
    return all(v is None or abs(v) <= 2.5 for v in z.values())


def case(args, name: str, k: float, seed: int, exposure_known: bool) -> dict:
    with open(os.path.join(FIXTURES, f"{name}.json")) as f:
        meta = json.load(f)
    source = os.path.join(FIXTURES, f"{name}.exr")
    tag = f"{name}_k{k:.4g}_s{seed}" + ("_known" if exposure_known else "")
    image = os.path.join(args.out, f"{tag}.exr")
    settings = photograph(args.bin, source, camera(radiance(source), k), seed, image)
    report, seconds = fit(args.bin, os.path.join(FIXTURES, f"{name}.toml"), image, settings,
                          repr(k) if exposure_known else "free", PATH_SPP[name] * args.spp_scale,
                          os.path.join(args.out, f"{tag}.json"))
    c = report["channels"][0]
    truth = {"sigma_a": meta["sigma_a"], "sigma_s": meta["sigma_s"]}
    if not exposure_known:
        truth["exposure"] = k
    z = z_scores(c, truth)
    passed = judge(c, truth, z, seconds, exposure_known, meta["light"] == "directional")
    words = []
    for key, t in truth.items():
        se = c.get(f"stderr_{key}")
        interval = f"+- {se:.2g}" if se else "(no standard error)"
        zs = f", z {z[key]:+.2f}" if z[key] is not None else ""
        words.append(f"{key} = {c[key]:.5g} {interval} ({100 * (c[key] / t - 1):+.2f}%{zs})")
    print(f"{tag}: {'PASS' if passed else 'FAIL'} in {seconds:.1f} s; {report['observations'][0]['left_out']['saturated']} "
          f"pixels left out as saturated\n    " + ", ".join(words))
    return {"case": tag, "fixture": name, "camera": settings, "seed": seed, "exposure_known": exposure_known,
            "seconds": seconds, "pass": passed, "z": z, "pixels": report["observations"][0],
            "estimate": {key: c.get(key) for key in ("sigma_a", "sigma_s", "stderr_sigma_a", "stderr_sigma_s",
                                                     "exposure", "stderr_exposure", "offset",
                                                     "stderr_offset", "noise", "covariance")}}


def coverage(rows: list[dict]) -> None:
    """The fraction of estimates within 1 and 2 standard errors of the truth, per estimate."""
    for key in ESTIMATES:
        zs = [r["z"][key] for r in rows if r["z"].get(key) is not None]
        if zs:
            within = [sum(abs(z) <= n for z in zs) / len(zs) for n in (1, 2)]
            print(f"coverage of {key}: {100 * within[0]:.0f}% within 1 stderr, {100 * within[1]:.0f}% within 2 "
                  f"(of {len(zs)}; honest: 68%, 95%)")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bin", required=True, help="the sssfit binary")
    ap.add_argument("--out", required=True, help="output folder")
    ap.add_argument("--seeds", type=int, default=1, help="noise seeds per case")
    ap.add_argument("--spp-scale", type=int, default=1, help="multiplies the path model's samples per pixel")
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    rows = []
    # Every case its own noise: a camera's noise scales with its exposure, so one seed at every
    # exposure would give the same fit, scaled (a check of its own, not an independent sample).
    for s in range(args.seeds):
        seed = 1 + 10 * s
        for n, name in enumerate(DIRECTIONAL):
            rows += [case(args, name, k, seed + 3 * n + i, False) for i, k in enumerate(EXPOSURES)]
        rows.append(case(args, CONSTANT, 2.5, seed + 6, False))
        rows.append(case(args, CONSTANT, 2.5, seed + 7, True))
    with open(os.path.join(args.out, "fit_photographs.json"), "w") as f:
        json.dump(rows, f, indent=2)
    coverage([r for r in rows if r["fixture"] in DIRECTIONAL])
    ok = all(r["pass"] for r in rows)
    print(f"fit_photographs: {'OK' if ok else 'FAILED'} ({sum(r['pass'] for r in rows)} of {len(rows)} passed, "
          f"the slowest fit {max(r['seconds'] for r in rows):.0f} s)")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
