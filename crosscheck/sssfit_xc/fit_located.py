"""From another renderer's camera image to a material: `sssfit locate`, then `sssfit fit --model path`.

The fixtures `m4_R5_eta1_offcentre` and `m5_R5_eta1_pinhole` (crosscheck/fixtures/, Mitsuba 3 renders
sssfit has never seen) are a sphere of 5 mm off-centre in a larger frame, lit at 45 degrees: m4 through
an orthographic camera (160 x 120, 50 pixels across its radius), m5 through a pinhole of 20 degrees
aimed past it (200 x 150, 47 pixels). sssfit is told only the radius, the lamp's angle, eta and (m5)
the field of view: `locate` finds the sphere (its centre within 0.2
pixel and the extent within 0.3% of the truth), crops the frame to it and writes the scene and the mask
of the pixels to fit; the path model fitted with them must measure sigma_a and sigma_s within 3% (issue
30). With `--baseline` the fit with the fixture's own scene is printed beside it (what the located
scene's error costs; about 85 s more, so CI leaves it out). About 80 s on 2 cores without it.

    python -m sssfit_xc.fit_located --bin ../target/release/sssfit --out out/located [--binning N] [--baseline]

`--binning 2` crops and bins 2 x 2 (the scene says so, and the path model averages each binned pixel's
four frame pixels). Exit status 1 if a check fails.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

from .fit_fixtures import FIXTURES

SPP = 1024


def pinhole_centre(case) -> tuple[float, float]:
    """Where the pinhole camera of `case` sees the sphere's centre (frame pixels)."""
    import numpy as np

    eye, _ = case.pinhole_rays()
    d = np.array(case.center, dtype=float) - eye
    toward = eye - np.array(case.center, dtype=float)
    axis = toward - np.array(case.look, dtype=float)
    axis /= np.linalg.norm(axis)
    right = np.cross([0.0, 1.0, 0.0], axis)
    right /= np.linalg.norm(right)
    up2 = np.cross(axis, right)
    t = 2.0 * np.tan(np.radians(0.5 * case.fov_deg))
    sx, sy = d.dot(right) / -d.dot(axis) / t, d.dot(up2) / -d.dot(axis) / t
    w, h = case.width, case.height
    return (sx + 0.5) * w, (0.5 - sy * w / h) * h


def truths() -> list[tuple[str, tuple[float, float], float, list[str]]]:
    """Each fixture: its name, where its sphere's centre is (frame pixels), its extent or eye distance
    (mm), and what `locate` is told of its camera."""
    from .mitsuba_fixtures import FIXTURES as CASES

    case = {c.name: c for c in CASES}
    m5 = case["m5_R5_eta1_pinhole"]
    return [("m4_R5_eta1_offcentre", (70.3, 52.6), 16.0, []),
            ("m5_R5_eta1_pinhole", pinhole_centre(m5), m5.distance, ["--fov-deg", repr(m5.fov_deg)])]


def run(cmd: list[str]) -> float:
    t = time.time()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    return time.time() - t


def fit(binary: str, scene: str, observed: str, report: str, mask: str | None) -> tuple[dict, float]:
    cmd = [binary, "-q", "fit", "--scene", scene, "--observed", observed, "--model", "path", "--spp", str(SPP),
           "--report", report]
    seconds = run(cmd + (["--mask", mask] if mask else []))
    with open(report) as f:
        return json.load(f)["channels"][0], seconds


def check(args, name: str, centre: tuple[float, float], scale: float, lens: list[str]) -> bool:
    """Locate fixture `name`, then fit it with the located scene and mask; the checks of the module."""
    with open(os.path.join(FIXTURES, f"{name}.json")) as f:
        meta = json.load(f)
    image = os.path.join(FIXTURES, f"{name}.exr")
    out = lambda file: os.path.join(args.out, f"{name}_{file}")  # noqa: E731
    run([args.bin, "-q", "locate", "--observed", image, "--radius", str(meta["radius"]), "--light-angle", "45",
         "--eta", "1", *lens, "--crop", out("crop.exr"), "--bin", str(args.binning), "--mask", out("mask.png"),
         "--out", out("located.toml"), "--report", out("locate.json")])
    with open(out("locate.json")) as f:
        located = json.load(f)
    dx = located["center_px"][0] - centre[0]
    dy = located["center_px"][1] - centre[1]
    rel = located["scale_mm"] / scale - 1.0
    ok = (dx * dx + dy * dy) ** 0.5 < 0.2 and abs(rel) < 3e-3
    print(f"{name}: located centre ({located['center_px'][0]:.3f}, {located['center_px'][1]:.3f}) px against "
          f"({centre[0]:.3f}, {centre[1]:.3f}), {'extent' if not lens else 'distance'} {located['scale_mm']:.5f} mm "
          f"({100 * rel:+.3f}%): {'PASS' if ok else 'FAIL'}")
    # The located scene with locate's mask (the band about the outline left out: there a pixel's light
    # changes fastest with the geometry, whose error no standard error holds); the fixture's own scene
    # with every pixel.
    fits = [("located scene and mask, crop", out("located.toml"), out("crop.exr"), out("mask.png"))]
    if args.baseline:
        fits.append(("fixture's scene", os.path.join(FIXTURES, f"{name}.toml"), image, None))
    for label, scene, observed, mask in fits:
        c, seconds = fit(args.bin, scene, observed, out(f"fit_{label.split()[0]}.json"), mask)
        words = []
        for key in ("sigma_a", "sigma_s"):
            err = c[key] / meta[key] - 1.0
            se = c.get(f"stderr_{key}")
            z = f", z {(c[key] - meta[key]) / se:+.2f}" if se else ""
            words.append(f"{key} = {c[key]:.5g} ({100 * err:+.2f}%{z})")
            if label.startswith("located"):
                ok &= abs(err) <= 0.03
        print(f"  path fit with the {label} in {seconds:.0f} s: " + ", ".join(words))
    return ok


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bin", required=True, help="the sssfit binary")
    ap.add_argument("--out", required=True, help="output folder")
    ap.add_argument("--binning", type=int, default=1, help="bin the crop N x N")
    ap.add_argument("--baseline", action="store_true",
                    help="also fit with the fixture's own scene and every pixel, for comparison")
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    ok = all([check(args, *t) for t in truths()])
    print(f"fit_located: {'OK' if ok else 'FAILED'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
