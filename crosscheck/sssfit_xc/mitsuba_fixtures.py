"""Observations rendered by Mitsuba 3 for the fits without the inverse crime (issue 12).

Each fixture is a scene that both renderers support, rendered by Mitsuba 3 (volpath, llvm_ad_rgb) at a
high sample count along the centre rays of the scene format, and written as a small OpenEXR file with the
channels R, G, B (equal) and stderr (the spread of independent passes), beside its scene TOML and a JSON
file with the truth and the sample counts. `fit_fixtures.py` fits them with `sssfit fit`.

    python -m sssfit_xc.mitsuba_fixtures --out fixtures [--only NAME] [--passes P] [--spp-per-pass S]

The fixtures of the repository (crosscheck/fixtures/) were made with the defaults: 64 passes of
1024 samples per pixel for the directional scenes; for the constant environment 64 passes of 1024 for the
full image and 64 passes of 2048 for Mitsuba's own unscattered image (sigma_s = 0 at the same sigma_t),
whose difference is the scattered part. Mitsuba is a trustworthy reference up to sigma_t R of about 5
(shared/docs/mitsuba-notes.md): every fixture stays below it.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

import numpy as np

from . import meshes
from .mitsuba_compare import Case, mitsuba_render, sphere_mask

FIXTURES = [
    # The paper's material at eta = 1 (sigma_t R = 3.1).
    Case("m1_R10_eta1", "directional", 10.0, 0.01, 0.3, 1.0),
    # A denser, more absorbing material on a smaller sphere (sigma_t R = 3.15).
    Case("m2_R3_eta1", "directional", 3.0, 0.05, 1.0, 1.0),
    # eta = 1.33 under a constant environment, the scattered part (sigma_t R = 2.6).
    Case("m3_R5_eta133_constant", "constant", 5.0, 0.02, 0.5, 1.33),
    # Off-centre in a larger frame, as a camera frames it (issue 30): 160 x 120 pixels, 50 across the
    # sphere's radius, its centre at (70.3, 52.6); for `sssfit locate` (fit_located.py; sigma_t R = 3.1).
    # Made with --passes 16 --spp-per-pass 256.
    Case("m4_R5_eta1_offcentre", "directional", 5.0, 0.02, 0.6, 1.0, width=160, height=120,
         extent=16.0, look=(0.6858935777509516, -0.7399999999999998, -0.6858935777509516)),
    # The same material through a pinhole camera (field of view 20 degrees, the eye 60 mm away) aimed
    # past the sphere: off-axis in a 200 x 150 frame, 47 pixels across its radius. Made with --passes 64
    # --spp-per-pass 128.
    Case("m5_R5_eta1_pinhole", "directional", 5.0, 0.02, 0.6, 1.0, width=200, height=150,
         fov_deg=20.0, distance=60.0, look=(1.7677669529663687, -1.5, -1.7677669529663687)),
    # A mesh (issue 33): the turned ellipsoid of meshes.py (semi-axes 6, 4, 3 mm, 5120 triangles, no axis
    # along the light or the camera), lit at 45 degrees from the camera, index-matched (sigma_t a = 3.7;
    # the OBJ file is written beside the fixture). Made with --passes 64 --spp-per-pass 512.
    Case("m6_ellipsoid_eta1", "directional", meshes.bounding_radius(meshes.ellipsoid()[0]), 0.02, 0.6,
         1.0, extent=14.0, mesh="ellipsoid_6x4x3.obj"),
]


def write_exr(path: str, value: np.ndarray, stderr: np.ndarray) -> None:
    """R = G = B = value and stderr, 32-bit float, through Mitsuba's Bitmap (atomic: temp + rename)."""
    import mitsuba as mi

    data = np.stack([value, value, value, stderr], axis=-1).astype(np.float32)
    bitmap = mi.Bitmap(data, mi.Bitmap.PixelFormat.MultiChannel, ["R", "G", "B", "stderr"])
    tmp = path + ".tmp.exr"
    bitmap.write(tmp)
    os.replace(tmp, path)


def render_fixture(case: Case, passes: int, spp_per_pass: int, seed: int, folder: str):
    """The scattered image and its standard error (0 outside the object; a mesh's OBJ file in `folder`)."""
    if case.kind == "directional":
        value, se = mitsuba_render(case, spp_per_pass, passes, case.sigma_s, case.sigma_a, seed, folder)
    else:
        full, se_full = mitsuba_render(case, spp_per_pass, passes, case.sigma_s, case.sigma_a, seed)
        unsc, se_unsc = mitsuba_render(case, 2 * spp_per_pass, passes, 0.0, case.sigma_t, seed + 10 * passes)
        value, se = full - unsc, np.sqrt(se_full**2 + se_unsc**2)
    mask = sphere_mask(case, folder)
    return np.where(mask, value, 0.0), np.where(mask, se, 0.0)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", required=True, help="output folder")
    ap.add_argument("--only", default=None, help="only the fixtures whose name contains this")
    ap.add_argument("--passes", type=int, default=64)
    ap.add_argument("--spp-per-pass", type=int, default=1024)
    ap.add_argument("--seed", type=int, default=50000)
    args = ap.parse_args(argv)
    import mitsuba as mi

    mi.set_variant("llvm_ad_rgb")
    os.makedirs(args.out, exist_ok=True)
    for case in FIXTURES:
        if args.only and args.only not in case.name:
            continue
        if case.mesh is not None:
            meshes.write_mesh(os.path.join(args.out, case.mesh), case.mesh)
        t = time.time()
        value, se = render_fixture(case, args.passes, args.spp_per_pass, args.seed, args.out)
        seconds = time.time() - t
        write_exr(os.path.join(args.out, f"{case.name}.exr"), value, se)
        with open(os.path.join(args.out, f"{case.name}.toml"), "w") as f:
            f.write(case.toml())
        mask = sphere_mask(case, args.out)
        rel = se[mask & (value > 0)] / value[mask & (value > 0)]
        meta = {
            "name": case.name,
            "light": case.kind,
            "radius": case.radius,
            "sigma_a": case.sigma_a,
            "sigma_s": case.sigma_s,
            "eta": case.eta,
            "sigma_t_R": case.sigma_t * case.radius,
            **({"mesh": case.mesh} if case.mesh is not None else {}),
            "renderer": f"Mitsuba {mi.__version__} volpath, llvm_ad_rgb, centre rays",
            "passes": args.passes,
            "spp": args.passes * args.spp_per_pass,
            "unscattered_spp": (2 * args.passes * args.spp_per_pass) if case.kind == "constant" else 0,
            "seed": args.seed,
            "seconds": round(seconds, 1),
            "median_relative_stderr": float(np.median(rel)),
        }
        with open(os.path.join(args.out, f"{case.name}.json"), "w") as f:
            json.dump(meta, f, indent=2)
            f.write("\n")
        print(f"{case.name}: {meta['spp']} spp in {seconds:.0f} s, median relative stderr "
              f"{100 * meta['median_relative_stderr']:.2f}%", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
