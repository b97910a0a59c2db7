"""From another renderer's camera image to a material: `sssfit locate`, then `sssfit fit --model path`.

The fixture `m4_R5_eta1_offcentre` (crosscheck/fixtures/, a Mitsuba 3 render sssfit has never seen) is
a sphere of 5 mm off-centre in a 160 x 120 frame, 50 pixels across its radius, lit at 45 degrees. sssfit
is told only the radius, the lamp's angle and eta: `locate` finds the sphere (its centre within 0.2
pixel and the extent within 0.3% of the truth), crops the frame to it and writes the scene and the mask
of the pixels to fit; the path model fitted with them must measure sigma_a and sigma_s within 3% (issue
30). The fit with the fixture's own scene is printed beside it. About 40 s on 2 cores.

    python -m sssfit_xc.fit_located --bin ../target/release/sssfit --out out/located [--binning N]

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

NAME = "m4_R5_eta1_offcentre"
TRUE_CENTRE = (70.3, 52.6)
TRUE_EXTENT = 16.0
SPP = 1024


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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bin", required=True, help="the sssfit binary")
    ap.add_argument("--out", required=True, help="output folder")
    ap.add_argument("--binning", type=int, default=1, help="bin the crop N x N")
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    with open(os.path.join(FIXTURES, f"{NAME}.json")) as f:
        meta = json.load(f)
    image = os.path.join(FIXTURES, f"{NAME}.exr")
    out = lambda name: os.path.join(args.out, name)  # noqa: E731
    run([args.bin, "-q", "locate", "--observed", image, "--radius", str(meta["radius"]), "--light-angle", "45",
         "--eta", "1", "--crop", out("crop.exr"), "--bin", str(args.binning), "--mask", out("mask.png"),
         "--out", out("located.toml"), "--report", out("locate.json")])
    with open(out("locate.json")) as f:
        located = json.load(f)
    dx = located["center_px"][0] - TRUE_CENTRE[0]
    dy = located["center_px"][1] - TRUE_CENTRE[1]
    rel = located["scale_mm"] / TRUE_EXTENT - 1.0
    geometry = (dx * dx + dy * dy) ** 0.5 < 0.2 and abs(rel) < 3e-3
    print(f"{NAME}: located centre ({located['center_px'][0]:.3f}, {located['center_px'][1]:.3f}) px "
          f"against {TRUE_CENTRE}, extent {located['scale_mm']:.5f} mm ({100 * rel:+.3f}%): "
          f"{'PASS' if geometry else 'FAIL'}")
    ok = geometry
    # The located scene with locate's mask (the band about the outline left out: there a pixel's light
    # changes fastest with the geometry, whose error no standard error holds); the fixture's own scene
    # with every pixel.
    for label, scene, observed, mask in [
            ("located scene and mask, crop", out("located.toml"), out("crop.exr"), out("mask.png")),
            ("fixture's scene", os.path.join(FIXTURES, f"{NAME}.toml"), image, None)]:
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
    print(f"fit_located: {'OK' if ok else 'FAILED'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
