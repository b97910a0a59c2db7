"""Compare `sssfit render` with Mitsuba 3 (volpath) on the scenes of reference-renderer.md section 9.

(a) Index-matched spheres (eta = 1) under the directional light: Mitsuba renders them correctly with a
    `null` boundary, whose light connection then works. Two default views and an off-centre sphere with a
    tilted light on a non-square film. Mitsuba's background must be exactly 0 (no unscattered light
    reaches a 45-degree camera).
(b) eta = 1.33 under a constant environment (L_env = 1): sssfit's scattered-only image against Mitsuba's
    `full - unscattered`, where "unscattered" is the same scene with sigma_s = 0 and sigma_a = sigma_t (the
    same transmittance: only the glint and the straight-through light). Mitsuba's unscattered image is also
    compared with sssfit's analytic unscattered part (`--unscattered`), which checks the reference scene.

Both sides hold centre-ray values (scene-format.md): Mitsuba's rays are built per section 11 of the design
note (orthographic, origin `c + image-plane offset + D back`, direction `-back`) and traced with
`integrator.sample`, one lane per (pixel, sample), summed with `dr.scatter_reduce`. Mitsuba renders in 16
independent passes (seeds); its standard error is the spread of the pass means. sssfit's comes from its own
16 batches.

Statistic, over the pixels whose centre ray hits the sphere: z = (ours - ref) / sqrt(se_ours^2 + se_ref^2);
pass if max |z| < 5, rms z in [0.8, 1.25], and the image sums agree within 4 combined standard errors.

    python -m sssfit_xc.mitsuba_compare --bin ../target/release/sssfit --out out/mitsuba [--full]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from dataclasses import dataclass, field

import numpy as np

# Passes per Mitsuba image. The z statistic with an estimated standard error follows a t distribution:
# with 16 passes against an exact reference its rms is sqrt(15/13) = 1.07 and |z| > 5 has probability
# 1.6e-4 per pixel, too often for 2660 pixels; so the image compared with the (exact) analytic
# unscattered part gets 64 passes, and every image compared with sssfit (whose own standard error comes
# from 16 batches) at least 16.
PASSES = 16
PASSES_UNSCATTERED = 64


@dataclass
class Case:
    name: str
    kind: str  # "directional" (eta = 1) or "constant" (eta = 1.33)
    radius: float
    sigma_a: float
    sigma_s: float
    eta: float
    center: tuple = (0.0, 0.0, 0.0)
    light: tuple = (0.0, 0.0, 1.0)
    width: int = 64
    height: int = 64
    notes: list = field(default_factory=list)
    # The framing (docs/scene-format.md): the view's width (default 2.2 R) and where it looks,
    # relative to the sphere's centre (mm; default at it): a sphere off-centre in a larger frame.
    extent: float | None = None
    look: tuple = (0.0, 0.0, 0.0)
    # A pinhole camera (docs/scene-format.md): its horizontal field of view (degrees) and the eye's
    # distance from the sphere's centre along the camera direction; None: orthographic.
    fov_deg: float | None = None
    distance: float | None = None
    # A triangle mesh in place of the sphere (issue 33): the OBJ file's path (absolute, or relative to
    # the folder the scene TOML is written to); `radius` is then its bounding radius about the origin
    # (for the rays' start), `center` the origin, and `extent` is required.
    mesh: str | None = None

    @property
    def sigma_t(self) -> float:
        return self.sigma_a + self.sigma_s

    @property
    def view_extent(self) -> float:
        return 2.2 * self.radius if self.extent is None else self.extent

    def pinhole_rays(self):
        """A pinhole camera's eye, and its rays' unit directions per pixel (h, w, 3), by the mapping of
        docs/scene-format.md: the axis from look_at toward the eye."""
        toward, _, _ = camera_frame(self.width, self.height)
        c = np.array(self.center, dtype=float)
        eye = c + self.distance * toward
        axis = eye - (c + np.array(self.look, dtype=float))
        axis /= np.linalg.norm(axis)
        right = np.cross(np.array([0.0, 1.0, 0.0]), axis)
        right /= np.linalg.norm(right)
        up2 = np.cross(axis, right)
        w, h = self.width, self.height
        j, i = np.meshgrid(np.arange(w), np.arange(h))
        sx = (j + 0.5) / w - 0.5
        sy = (0.5 - (i + 0.5) / h) * h / w
        t = 2.0 * math.tan(math.radians(0.5 * self.fov_deg))
        d = -axis + t * (sx[..., None] * right + sy[..., None] * up2)
        return eye, d / np.linalg.norm(d, axis=-1, keepdims=True)

    def look_across(self, back: np.ndarray) -> np.ndarray:
        """The view's centre relative to the sphere's, in the plane through it (orthographic)."""
        look = np.array(self.look, dtype=float)
        return look - look.dot(back) * back

    def toml(self) -> str:
        c = ", ".join(repr(x) for x in self.center)
        if self.mesh is None:
            lines = ["[sphere]", f"radius = {self.radius!r}", f"center = [{c}]", "", "[light]"]
        else:
            lines = ["[mesh]", f"path = {json.dumps(self.mesh)}", "", "[light]"]
        if self.kind == "directional":
            d = ", ".join(repr(x) for x in self.light)
            lines += ['kind = "directional"', f"direction = [{d}]", "irradiance = 1.0"]
        else:
            lines += ['kind = "constant"', "radiance = 1.0"]
        lines += [
            "",
            "[camera]",
            f"width = {self.width}",
            f"height = {self.height}",
        ]
        if self.fov_deg is None:
            lines += [f"extent = {self.view_extent!r}"]
        else:
            lines += ['kind = "pinhole"', f"distance = {self.distance!r}", f"fov_deg = {self.fov_deg!r}"]
        if any(x != 0.0 for x in self.look):
            at = ", ".join(repr(c + d) for c, d in zip(self.center, self.look))
            lines += [f"look_at = [{at}]"]
        lines += [
            "",
            "[material]",
            f"eta = {self.eta!r}",
            "g = 0.0",
        ]
        return "\n".join(lines) + "\n"


# The turned ellipsoid of sssfit_xc/meshes.py, as committed in crosscheck/fixtures, and its bounding
# radius about the origin (mm).
ELLIPSOID_OBJ = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "fixtures",
                             "ellipsoid_6x4x3.obj")
ELLIPSOID_BOUND = 6.0

CASES = [
    Case("a1_R10", "directional", 10.0, 0.02, 0.5, 1.0),
    Case("a2_R2", "directional", 2.0, 0.1, 2.0, 1.0),
    Case("a3_offcentre_tilted", "directional", 3.0, 0.05, 1.0, 1.0, center=(1.0, -0.5, 0.3),
         light=(0.3, 0.2, 1.0), width=64, height=48),
    # A turned ellipsoid mesh (semi-axes 6, 4, 3 mm, 5120 triangles, crosscheck/fixtures; issue 33;
    # sigma_t a = 3.7).
    Case("a4_ellipsoid_mesh", "directional", ELLIPSOID_BOUND, 0.02, 0.6, 1.0, extent=14.0,
         mesh=ELLIPSOID_OBJ),
    Case("b1_R4", "constant", 4.0, 0.03, 0.8, 1.33),
    Case("b2_R1", "constant", 1.0, 0.05, 0.5, 1.33),
]


def camera_frame(width: int, height: int):
    """The default camera of scene-format.md: back = (sin 45, 0, cos 45), up = y."""
    s = math.sqrt(0.5)
    back = np.array([s, 0.0, s])
    up = np.array([0.0, 1.0, 0.0])
    right = np.cross(up, back)
    right /= np.linalg.norm(right)
    up2 = np.cross(back, right)
    return back, right, up2


def sphere_mask(case: Case, folder: str = ".") -> np.ndarray:
    """Pixels whose centre ray hits the sphere (a mesh: the mesh, by Mitsuba's ray queries; its OBJ path
    relative to `folder`)."""
    if case.mesh is not None:
        return mesh_mask(case, folder)
    if case.fov_deg is not None:
        eye, d = case.pinhole_rays()
        oc = eye - np.array(case.center, dtype=float)
        b = (d * oc).sum(axis=-1)
        return (b * b - oc.dot(oc) + case.radius**2 > 0.0) & (b < 0.0)
    w, h = case.width, case.height
    ext = case.view_extent
    back, right, up2 = camera_frame(w, h)
    look = case.look_across(back)
    j, i = np.meshgrid(np.arange(w), np.arange(h))
    sx = ((j + 0.5) / w - 0.5) * ext + look.dot(right)
    sy = (0.5 - (i + 0.5) / h) * ext * h / w + look.dot(up2)
    return sx * sx + sy * sy < case.radius * case.radius


def mitsuba_render(case: Case, spp_per_pass: int, passes: int, sigma_s: float, sigma_a: float, seed0: int,
                   folder: str = "."):
    """Mitsuba's centre-ray image (mean and standard error over `passes` independent passes); a mesh's
    OBJ path is relative to `folder`."""
    import drjit as dr
    import mitsuba as mi

    sigma_t = sigma_a + sigma_s
    medium = {"type": "homogeneous", "sigma_t": sigma_t, "albedo": sigma_s / sigma_t, "scale": 1.0}
    if case.eta == 1.0:
        bsdf = {"type": "null"}
    else:
        bsdf = {"type": "dielectric", "int_ior": case.eta, "ext_ior": 1.0}
    if case.kind == "directional":
        l = np.array(case.light, dtype=float)
        l /= np.linalg.norm(l)
        emitter = {"type": "directional", "direction": (-l).tolist(), "irradiance": 1.0}
    else:
        emitter = {"type": "constant", "radiance": 1.0}
    scene = mi.load_dict({
        "type": "scene",
        "integrator": {"type": "volpath", "max_depth": -1},
        "light": emitter,
        "object": object_shape(case, folder) | {"bsdf": bsdf, "interior": medium},
    })
    integrator = scene.integrator()
    ray, pixel, n = centre_rays(case, spp_per_pass)
    means = []
    for k in range(passes):
        sampler = mi.load_dict({"type": "independent"})
        sampler.seed(seed0 + k, n)
        value, _, _ = integrator.sample(scene, sampler, ray, None, True)
        acc = dr.zeros(mi.Float, case.width * case.height)
        dr.scatter_reduce(dr.ReduceOp.Add, acc, value[0], pixel)
        means.append(np.array(acc, dtype=np.float64).reshape(case.height, case.width) / spp_per_pass)
    means = np.array(means)
    return means.mean(axis=0), means.std(axis=0, ddof=1) / math.sqrt(passes)


def object_shape(case: Case, folder: str) -> dict:
    """Mitsuba's shape of the case: its sphere, or its OBJ mesh with face normals (the flat triangles
    sssfit draws; at eta = 1 the normals do not matter)."""
    if case.mesh is None:
        return {"type": "sphere", "center": [float(x) for x in case.center], "radius": case.radius}
    return {"type": "obj", "filename": os.path.join(folder, case.mesh), "face_normals": True}


def mesh_mask(case: Case, folder: str) -> np.ndarray:
    """The pixels whose centre ray hits the case's mesh (Mitsuba's ray query)."""
    import mitsuba as mi

    scene = mi.load_dict({"type": "scene", "object": object_shape(case, folder)})
    ray, _, _ = centre_rays(case, 1)
    hit = np.array(scene.ray_intersect(ray).is_valid(), dtype=bool)
    return hit.reshape(case.height, case.width)


def centre_rays(case: Case, spp_per_pass: int):
    """The centre rays of the scene format, one lane per (pixel, sample): the rays, each lane's pixel,
    and the number of lanes."""
    import drjit as dr
    import mitsuba as mi

    c = [float(x) for x in case.center]
    w, h = case.width, case.height
    back, right, up2 = camera_frame(w, h)
    ext = case.view_extent
    n = w * h * spp_per_pass
    idx = dr.arange(mi.UInt32, n)
    pixel = idx // spp_per_pass
    row = pixel // w
    col = pixel % w
    sx = (mi.Float(col) + 0.5) / w - 0.5
    sy = (0.5 - (mi.Float(row) + 0.5) / h) * (h / w)
    distance = case.radius + 1.0
    to_v = lambda v: mi.Vector3f(float(v[0]), float(v[1]), float(v[2]))  # noqa: E731
    if case.fov_deg is None:
        origin = (to_v(c) + to_v(case.look_across(back)) + ext * (sx * to_v(right) + sy * to_v(up2))
                  + distance * to_v(back))
        ray = mi.Ray3f(origin, -to_v(back))
    else:
        eye, d = case.pinhole_rays()
        d = d.reshape(-1, 3)
        dirs = dr.gather(mi.Vector3f, mi.Vector3f(d[:, 0], d[:, 1], d[:, 2]), pixel)
        ray = mi.Ray3f(to_v(eye), dirs)
    return ray, pixel, n


def read_exr(path: str):
    import mitsuba as mi

    a = np.array(mi.Bitmap(path), dtype=np.float64)
    names = [f.name for f in mi.Bitmap(path).struct_()]
    return a[..., names.index("R")], a[..., names.index("stderr")]


def statistic(ours, se_ours, ref, se_ref, mask):
    var = se_ours**2 + se_ref**2
    sel = mask & (var > 0)
    z = (ours - ref)[sel] / np.sqrt(var[sel])
    sum_z = (ours[mask].sum() - ref[mask].sum()) / math.sqrt(var[mask].sum())
    return {
        "pixels": int(sel.sum()),
        "max_abs_z": float(np.abs(z).max()),
        "rms_z": float(np.sqrt(np.mean(z**2))),
        "sum_ours": float(ours[mask].sum()),
        "sum_ref": float(ref[mask].sum()),
        "sum_z": float(sum_z),
    }


def passed(s) -> bool:
    return s["max_abs_z"] < 5.0 and 0.8 <= s["rms_z"] <= 1.25 and abs(s["sum_z"]) < 4.0


def run_ours(binary: str, case: Case, spp: int, out: str, unscattered: bool):
    scene = os.path.join(out, f"{case.name}.toml")
    with open(scene, "w") as f:
        f.write(case.toml())
    exr = os.path.join(out, f"{case.name}_sssfit.exr")
    cmd = [binary, "render", "--scene", scene, "--sigma-a", repr(case.sigma_a), "--sigma-s",
           repr(case.sigma_s), "--spp", str(spp), "--batches", "16", "--seed", "7", "--out", exr, "-q"]
    direct = os.path.join(out, f"{case.name}_sssfit_unscattered.exr")
    if unscattered:
        cmd += ["--unscattered", direct]
    t = time.time()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    return exr, direct, time.time() - t


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bin", required=True, help="the sssfit binary")
    ap.add_argument("--out", required=True, help="output folder")
    ap.add_argument("--full", action="store_true", help="full precision: 16x the samples")
    ap.add_argument("--only", default=None, help="run only the cases whose name contains this")
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    import mitsuba as mi

    mi.set_variant("llvm_ad_rgb")
    scale = 16 if args.full else 1
    ok = True
    report = {}
    for case in CASES:
        if args.only and args.only not in case.name:
            continue
        # The unscattered part of the constant-light reference is a sum of rare events per sample (a
        # glint or a straight passage, each 0 or 1, with probability down to 0.02): large passes keep the
        # pass means close to Gaussian. It is cheap (a path ends at its first collision).
        spp_ours = (1024 if case.kind == "directional" else 4096) * scale
        spp_pass = (64 if case.kind == "directional" else 256) * scale
        spp_pass_unscattered = 512 * scale
        mask = sphere_mask(case)
        t0 = time.time()
        exr, direct, t_ours = run_ours(args.bin, case, spp_ours, args.out, case.kind == "constant")
        ours, se_ours = read_exr(exr)
        results = {}
        if case.kind == "directional":
            ref, se_ref = mitsuba_render(case, spp_pass, PASSES, case.sigma_s, case.sigma_a, 1000)
            results["scattered vs Mitsuba"] = statistic(ours, se_ours, ref, se_ref, mask)
            background = float(np.abs(ref[~mask]).max()) if (~mask).any() else 0.0
            ours_background = float(np.abs(ours[~mask]).max()) if (~mask).any() else 0.0
            results["background"] = {"mitsuba_max": background, "sssfit_max": ours_background}
            ok_bg = background == 0.0 and ours_background == 0.0
        else:
            full, se_full = mitsuba_render(case, spp_pass, PASSES, case.sigma_s, case.sigma_a, 2000)
            unsc, se_unsc = mitsuba_render(case, spp_pass_unscattered, PASSES_UNSCATTERED, 0.0,
                                           case.sigma_t, 3000)
            ref = full - unsc
            se_ref = np.sqrt(se_full**2 + se_unsc**2)
            results["scattered vs Mitsuba full - unscattered"] = statistic(ours, se_ours, ref, se_ref, mask)
            analytic, se_analytic = read_exr(direct)
            results["Mitsuba unscattered vs analytic"] = statistic(analytic, se_analytic, unsc, se_unsc, mask)
            ok_bg = True
        t_total = time.time() - t0
        case_ok = ok_bg and all(passed(s) for k, s in results.items() if k != "background")
        ok &= case_ok
        report[case.name] = {"results": results, "sssfit_seconds": t_ours, "seconds": t_total,
                             "spp_sssfit": spp_ours, "spp_mitsuba": spp_pass * PASSES, "pass": case_ok}
        extra = (f", unscattered {PASSES_UNSCATTERED} x {spp_pass_unscattered} spp"
                 if case.kind == "constant" else "")
        print(f"{case.name}: {'PASS' if case_ok else 'FAIL'} ({t_total:.1f} s; sssfit {t_ours:.1f} s, "
              f"{spp_ours} spp; Mitsuba {PASSES} x {spp_pass} spp{extra})")
        for k, s in results.items():
            if k == "background":
                print(f"    background: Mitsuba max {s['mitsuba_max']}, sssfit max {s['sssfit_max']}")
            else:
                print(f"    {k}: {s['pixels']} pixels, max|z| {s['max_abs_z']:.2f}, rms z {s['rms_z']:.3f}, "
                      f"sums {s['sum_ours']:.5g} vs {s['sum_ref']:.5g} (z {s['sum_z']:+.2f})")
    with open(os.path.join(args.out, "mitsuba_compare.json"), "w") as f:
        json.dump(report, f, indent=2)
    print("mitsuba_compare:", "OK" if ok else "FAILED")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
