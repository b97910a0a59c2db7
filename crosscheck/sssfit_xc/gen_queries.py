"""Write a deterministic (seeded) query file for ``sssfit bssrdf`` and a parallel labels file.

    python -m sssfit_xc.gen_queries --out out/queries.json [--seed 20240601] [--scale 1.0]

The query file holds only the fields the Rust CLI accepts; ``<out>.labels.json`` (or --labels) is a JSON
array, one object per query in the same order, with a ``group`` name and a few descriptive fields.

Groups (bssrdf-model.md section in brackets):
  table_plane_P1, table_plane_P2   plane configurations of the section-9 tables, exactly
  table_curved                     the R = 5 mm sphere configurations of section 9 (phi 100/150 back-lit)
  table_recip                      the two reciprocity examples of section 4.5, both directions
  table_cancel                     the cancellation example of pitfall 8.6
  table_variants                   the table geometries with other w_o (T21), other eta and materials
  r0                               coincident points x_o == x_i (plane and spheres, random incidence) [8.1]
  antipode                         exact antipodes, axis-aligned, normals exactly +-e_k [8.2]
  antipode_random                  antipodes in random directions: x_o = -x_i, n_o = -n_i; n_i and x are
                                   parallel only to rounding (|n_i x x^| ~ 1e-17), so an implementation
                                   must test parallelism with a tolerance to return 0 there
  sphere_random                    random points on spheres of radius 0.5..100 mm, random lit incidence
                                   and random exit directions, random materials
  scene                            the project scene: w_i = (0,0,1), w_o = (sin45, 0, cos45)
  plane_random                     random plane configurations
  clamp                            S_d difference < 0 so the clamp is active (low albedo, oblique, far,
                                   toward the light) [8.5]; checked with the JAX model
  eta1                             eta == 1 exactly (moment-fit branch choice, no refraction); the only
                                   group with eta == 1 (random materials elsewhere have eta in 1.001..1.6)
  g_nonzero                        g != 0 (sigma_s' = sigma_s (1-g); back-lit d_r uses unreduced sigma_t)

Ill-conditioned points are rejected from the random groups (not from the tables), because there an
implementation's result depends on rounding and a 1e-10 comparison is meaningless:
  |mu0| < 1e-6 (front/back-lit switch, pitfall 8.4); 0 < sin(n_i, x) < 1e-6 (near-antipode);
  |diff| < 1e-6 (|real| + |virtual|) (clamp boundary); n.w < 0.02 (grazing); values below 1e-250.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys

import numpy as np

if __package__ in (None, ""):
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    __package__ = "sssfit_xc"

from . import config  # noqa: E402
from . import models_jax as J  # noqa: E402
from .queries import QUERY_FIELDS, query_record, records_to_arrays, write_queries  # noqa: E402

NAMED_MATERIALS = [  # (sigma_a, sigma_s)
    (0.01, 1.0),     # P1
    (0.5, 0.5),      # P2
    (0.1, 1.0),
    (0.0021, 2.19),  # marble-like, alpha' = 0.999
    (1.0, 0.1),      # low albedo (clamp region)
    (0.001, 10.0),
    (1e-4, 0.1),
    (1e-4, 10.0),
    (1.0, 10.0),
]
# eta == 1 exactly only in the group "eta1" (the moment-fit branch there is a convention, see config.py)
ETAS = [1.1, 1.2, 1.33, 1.4, 1.5, 1.6]


def _unit(v):
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


def _frame(n):
    n = _unit(n)
    a = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    t1 = _unit(np.cross(n, a))
    t2 = np.cross(n, t1)
    return t1, t2


def _hemi_dir(rng, n, cmin=0.02):
    """Random unit direction with n.w >= cmin (uniform in the cosine)."""
    t1, t2 = _frame(n)
    c = rng.uniform(cmin, 1.0)
    s = math.sqrt(max(0.0, 1.0 - c * c))
    psi = rng.uniform(0.0, 2.0 * math.pi)
    return _unit(c * np.asarray(n) + s * (math.cos(psi) * t1 + math.sin(psi) * t2))


def _rand_unit(rng):
    while True:
        v = rng.normal(size=3)
        nv = np.linalg.norm(v)
        if nv > 1e-3:
            return v / nv


def _material(rng, eta=None, g=None):
    if rng.uniform() < 0.3:
        sa, ss = NAMED_MATERIALS[rng.integers(len(NAMED_MATERIALS))]
    else:
        sa = 10.0 ** rng.uniform(-4.0, 0.0)
        ss = 10.0 ** rng.uniform(-1.0, 1.0)
    if eta is None:
        eta = float(ETAS[rng.integers(len(ETAS))]) if rng.uniform() < 0.6 else float(rng.uniform(1.001, 1.6))
    if g is None:
        g = 0.0
    return float(sa), float(ss), float(g), float(eta)


class Builder:
    def __init__(self):
        self.records = []
        self.labels = []

    def add(self, group, mat, xi, ni, wi, xo, no, wo, **info):
        sa, ss, g, eta = mat
        self.records.append(query_record(sa, ss, g, eta, xi, ni, wi, xo, no, wo))
        lab = {"group": group}
        lab.update(info)
        self.labels.append(lab)


# ------------------------------------------------------------------------------------------------
# section-9 table configurations (exact)

def add_tables(b):
    ez = [0.0, 0.0, 1.0]
    o = [0.0, 0.0, 0.0]
    p1, p2 = (0.01, 1.0, 0.0, 1.33), (0.5, 0.5, 0.0, 1.33)
    plane_p1 = [(0, 0), (0, 0.1), (0, 0.5), (0, 1), (0, 2), (0, 5), (45, 1), (45, -1), (80, 1), (80, -1)]
    plane_p2 = [(0, 0), (0, 1), (0, 5), (45, -1), (80, 1), (80, -1)]
    for group, mat, cases in (("table_plane_P1", p1, plane_p1), ("table_plane_P2", p2, plane_p2)):
        for th, xo in cases:
            t = math.radians(th)
            b.add(group, mat, o, ez, [math.sin(t), 0.0, math.cos(t)], [float(xo), 0.0, 0.0], ez, ez,
                  theta_i=th, x_o=xo)
    for mat, name, phis in ((p1, "P1", (30, 80, 100, 150)), (p2, "P2", (30, 100))):
        for phi in phis:
            f = math.radians(phi)
            n_o = [math.sin(f), 0.0, math.cos(f)]
            b.add("table_curved", mat, [0.0, 0.0, 5.0], ez, ez, [5.0 * n_o[0], 0.0, 5.0 * n_o[2]], n_o,
                  n_o, material=name, phi=phi, R=5.0)
    # section 4.5 reciprocity examples (and the swapped calls)
    w60 = [math.sin(math.radians(60)), 0.0, math.cos(math.radians(60))]
    w30 = [-math.sin(math.radians(30)), 0.0, math.cos(math.radians(30))]
    for xo in (-1.0, 1.0):
        b.add("table_recip", p1, o, ez, w60, [xo, 0.0, 0.0], ez, w30, direction="i->o", x_o=xo)
        b.add("table_recip", p1, [xo, 0.0, 0.0], ez, w30, o, ez, w60, direction="o->i", x_o=xo)
    # pitfall 8.6
    b.add("table_cancel", (0.0021, 2.19, 0.0, 1.33), o, ez, ez, [5.0, 0.0, 0.0], ez, ez)


def add_table_variants(rng, b, n):
    """Table geometries with other exit directions, eta and materials."""
    ez = np.array([0.0, 0.0, 1.0])
    for _ in range(n):
        mat = _material(rng)
        if rng.uniform() < 0.5:
            th = math.radians(float(rng.choice([0, 30, 45, 60, 80])))
            xo = float(rng.choice([0.0, 0.1, 0.5, 1.0, 2.0, 5.0, -1.0, -2.0]))
            b.add("table_variants", mat, [0, 0, 0], ez, [math.sin(th), 0.0, math.cos(th)], [xo, 0.0, 0.0],
                  ez, _hemi_dir(rng, ez), kind="plane")
        else:
            f = math.radians(float(rng.choice([30, 80, 100, 150])))
            n_o = np.array([math.sin(f), 0.0, math.cos(f)])
            b.add("table_variants", mat, [0, 0, 5.0], ez, ez, 5.0 * n_o, n_o, _hemi_dir(rng, n_o),
                  kind="curved", R=5.0)


# ------------------------------------------------------------------------------------------------
# random groups (candidates; filtered afterwards)

def _sphere_pair(rng, R, centre, dmin=1e-3):
    u_i = _rand_unit(rng)
    t1, t2 = _frame(u_i)
    if rng.uniform() < 0.15:
        u_o = _rand_unit(rng)
    else:
        chord = 10.0 ** rng.uniform(math.log10(dmin), math.log10(2.0 * R))
        th = 2.0 * math.asin(min(1.0, chord / (2.0 * R)))
        ph = rng.uniform(0.0, 2.0 * math.pi)
        u_o = _unit(math.cos(th) * u_i + math.sin(th) * (math.cos(ph) * t1 + math.sin(ph) * t2))
    xi = centre + R * u_i
    xo = centre + R * u_o
    # normals from the points, as a renderer would compute them
    return xi, _unit(xi - centre), xo, _unit(xo - centre)


def _radius(rng):
    return float(10.0 ** rng.uniform(math.log10(0.5), 2.0))


def _centre(rng):
    return np.zeros(3) if rng.uniform() < 0.5 else rng.uniform(-20.0, 20.0, size=3)


def add_sphere_random(rng, b, n, group="sphere_random", eta=None, g_choices=None):
    for _ in range(n):
        g = None if g_choices is None else float(rng.choice(g_choices))
        mat = _material(rng, eta=eta, g=g)
        R = _radius(rng)
        c = _centre(rng)
        xi, ni, xo, no = _sphere_pair(rng, R, c)
        b.add(group, mat, xi, ni, _hemi_dir(rng, ni), xo, no, _hemi_dir(rng, no), R=R)


def add_scene(rng, b, n):
    wl = np.array([0.0, 0.0, 1.0])
    wo = np.array([math.sin(math.pi / 4), 0.0, math.cos(math.pi / 4)])
    k = 0
    while k < n:
        mat = _material(rng)
        R = float(rng.choice([0.5, 1.0, 2.0, 5.0, 10.0, 25.0, 100.0]))
        xi, ni, xo, no = _sphere_pair(rng, R, np.zeros(3))
        if ni @ wl < 0.02 or no @ wo < 0.02:
            continue
        b.add("scene", mat, xi, ni, wl, xo, no, wo, R=R)
        k += 1


def add_plane_random(rng, b, n):
    for _ in range(n):
        mat = _material(rng)
        nrm = _rand_unit(rng) if rng.uniform() < 0.5 else np.array([0.0, 0.0, 1.0])
        t1, t2 = _frame(nrm)
        xi = rng.uniform(-5, 5, size=3) if rng.uniform() < 0.5 else np.zeros(3)
        r = 10.0 ** rng.uniform(-3.0, 1.5)
        ph = rng.uniform(0, 2 * math.pi)
        xo = xi + r * (math.cos(ph) * t1 + math.sin(ph) * t2)
        b.add("plane_random", mat, xi, nrm, _hemi_dir(rng, nrm), xo, nrm, _hemi_dir(rng, nrm), r=r)


def add_r0(rng, b, n):
    for k in range(n):
        mat = _material(rng)
        if k % 3 == 0:
            nrm = np.array([0.0, 0.0, 1.0])
            xi = np.zeros(3) if k % 2 else rng.uniform(-3, 3, size=3)
            R = None
        else:
            R = _radius(rng)
            c = _centre(rng)
            u = _rand_unit(rng)
            xi = c + R * u
            nrm = _unit(xi - c)
        wi = _hemi_dir(rng, nrm)
        wo = _hemi_dir(rng, nrm)
        b.add("r0", mat, xi, nrm, wi, xi.copy(), nrm.copy(), wo, R=R)


def add_antipodes(rng, b, n_axis, n_random):
    axes = [np.eye(3)[i] * s for i in range(3) for s in (1.0, -1.0)]
    radii = [0.5, 1.0, 2.0, 4.0, 5.0, 3.7, 10.0, 100.0]
    for k in range(n_axis):
        mat = _material(rng)
        a = axes[k % len(axes)]
        R = radii[(k // len(axes)) % len(radii)]
        ni = a.copy()
        b.add("antipode", mat, R * a, ni, _hemi_dir(rng, ni), -R * a, -ni, _hemi_dir(rng, -ni), R=R)
    for _ in range(n_random):
        mat = _material(rng)
        R = _radius(rng)
        u = _rand_unit(rng)
        xi = R * u
        b.add("antipode_random", mat, xi, u, _hemi_dir(rng, u), -xi, -u, _hemi_dir(rng, -u), R=R)


def add_clamp_candidates(rng, b, n):
    mats = [(1.0, 0.1), (1.0, 0.15), (0.8, 0.1), (1.0, 0.12)]
    for _ in range(n):
        sa, ss = mats[rng.integers(len(mats))]
        eta = float(rng.choice([1.33, 1.33, 1.2, 1.5]))
        mat = (sa, ss, 0.0, eta)
        th = math.radians(rng.uniform(60.0, 85.0))
        az = math.radians(rng.uniform(-30.0, 30.0))    # azimuth of x_o measured from the light side
        r = 10.0 ** rng.uniform(math.log10(3.0), math.log10(30.0))
        wi = np.array([math.sin(th), 0.0, math.cos(th)])
        ez = np.array([0.0, 0.0, 1.0])
        if rng.uniform() < 0.6:
            xo = np.array([r * math.cos(az), r * math.sin(az), 0.0])
            b.add("clamp", mat, np.zeros(3), ez, wi, xo, ez, _hemi_dir(rng, ez), kind="plane")
        else:
            R = float(rng.choice([50.0, 100.0]))
            c = np.array([0.0, 0.0, -R])
            th_o = r / R
            u_o = np.array([math.sin(th_o) * math.cos(az), math.sin(th_o) * math.sin(az), math.cos(th_o)])
            xo = c + R * u_o
            b.add("clamp", mat, np.zeros(3), ez, wi, xo, u_o, _hemi_dir(rng, u_o), kind="sphere", R=R)


# ------------------------------------------------------------------------------------------------

EXACT_GROUPS = {"table_plane_P1", "table_plane_P2", "table_curved", "table_recip", "table_cancel",
                "table_variants", "antipode", "antipode_random", "r0"}


def _classify(records):
    q = records_to_arrays(records)
    td = J.terms("directional", q)
    tc = J.terms("dipole", q)
    x = q["xo"] - q["xi"]
    r = np.linalg.norm(x, axis=1)
    cr = np.linalg.norm(np.cross(q["ni"], x), axis=1)
    sin_nx = np.where(r > 0, cr / np.where(r > 0, r, 1.0), 0.0)
    return q, td, tc, r, sin_nx


def _keep_mask(b):
    q, td, tc, r, sin_nx = _classify(b.records)
    cos_i = np.sum(q["ni"] * q["wi"], axis=1)
    cos_o = np.sum(q["no"] * q["wo"], axis=1)
    # the clamp-boundary test under every eta == 1 branch rule, so the file does not depend on the rule
    rule = config.eta1_rule()
    diffs = []
    try:
        for name in config.ETA1_RULES:
            config.set_eta1_rule(name)
            diffs.append(J.terms("directional", q)["diff"])
    finally:
        config.set_eta1_rule(rule)
    diff_min = np.min(np.abs(diffs), axis=0)
    diff_neg = np.all(np.array(diffs) < 0.0, axis=0)
    scale = np.abs(td["real"]) + np.abs(td["virt"])
    keep = np.ones(len(b.records), dtype=bool)
    for i, lab in enumerate(b.labels):
        grp = lab["group"]
        if grp in ("table_plane_P1", "table_plane_P2", "table_curved", "table_recip", "table_cancel"):
            continue
        ok = cos_i[i] >= 0.02 and cos_o[i] >= 0.02
        ok &= abs(td["mu0"][i]) >= 1e-6
        ok &= tc["sd"][i] > 1e-250
        if grp not in ("antipode", "antipode_random"):
            ok &= (r[i] == 0.0) or (sin_nx[i] >= 1e-6)
            ok &= scale[i] > 1e-250
            ok &= diff_min[i] >= 1e-6 * scale[i]
        if grp == "antipode":
            ok &= bool(td["antipode"][i]) and sin_nx[i] == 0.0
        if grp == "antipode_random":
            ok &= bool(td["antipode"][i])
        if grp == "clamp":
            ok &= bool(diff_neg[i])
        keep[i] = ok
    return keep


def generate(seed=20240601, scale=1.0):
    rng = np.random.default_rng(seed)
    b = Builder()

    def n(k):
        return max(1, int(round(k * scale)))

    add_tables(b)
    add_table_variants(rng, b, n(60))
    add_r0(rng, b, n(120))
    add_antipodes(rng, b, n(48), n(30))
    add_sphere_random(rng, b, n(1100))
    add_scene(rng, b, n(300))
    add_plane_random(rng, b, n(200))
    add_clamp_candidates(rng, b, n(400))
    add_sphere_random(rng, b, n(120), group="eta1", eta=1.0)
    add_sphere_random(rng, b, n(100), group="g_nonzero", g_choices=[0.25, 0.5, 0.9])
    keep = _keep_mask(b)
    records = [r for r, k in zip(b.records, keep) if k]
    labels = [lab for lab, k in zip(b.labels, keep) if k]
    # descriptive classification (from the JAX model) for the labels file
    q, td, tc, r, sin_nx = _classify(records)
    for i, lab in enumerate(labels):
        lab["index"] = i
        lab["branch"] = "front" if td["front"][i] else "back"
        lab["clamped"] = bool(td["clamped"][i])
        lab["r"] = float(r[i])
    return records, labels


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", required=True, help="query file to write (JSON)")
    ap.add_argument("--labels", help="labels file (default: OUT with .labels.json)")
    ap.add_argument("--seed", type=int, default=20240601)
    ap.add_argument("--scale", type=float, default=1.0, help="multiply the random group sizes")
    a = ap.parse_args(argv)
    records, labels = generate(a.seed, a.scale)
    assert all(set(r) == set(QUERY_FIELDS) for r in records)
    write_queries(a.out, records)
    lab_path = a.labels or (a.out[:-5] if a.out.endswith(".json") else a.out) + ".labels.json"
    with open(lab_path, "w") as f:
        f.write("[\n" + ",\n".join(json.dumps(lab) for lab in labels) + "\n]\n")
    counts = {}
    for lab in labels:
        counts[lab["group"]] = counts.get(lab["group"], 0) + 1
    nb = sum(lab["branch"] == "back" for lab in labels)
    nc = sum(lab["clamped"] for lab in labels)
    print(f"wrote {len(records)} queries to {a.out} (labels: {lab_path}); "
          f"back-lit {nb}, clamped/zero {nc}")
    print("  " + ", ".join(f"{k}={v}" for k, v in counts.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
