"""The triangle meshes of the mesh cross-checks (issue 33): a turned ellipsoid, written as a Wavefront OBJ.

An icosahedron subdivided `subdivisions` times (each triangle split in four at its edges' midpoints, the
new vertices pushed onto the unit sphere), scaled to the semi-axes and turned by a fixed rotation, so that
no axis of the ellipsoid lies along the light (+z) or the camera ((1, 0, 1) / sqrt 2). Written here
independently of sssfit's own `Mesh::ellipsoid`; both renderers read the same file.

    python -m sssfit_xc.meshes --out fixtures/ellipsoid_6x4x3.obj
"""
from __future__ import annotations

import argparse
import math
import os
import sys

import numpy as np

# The ellipsoid of the fixtures: semi-axes (mm) and the rotation's Euler angles (degrees, about x, then
# y, then z).
SEMI_AXES = (6.0, 4.0, 3.0)
EULER_DEG = (50.0, 25.0, 35.0)
SUBDIVISIONS = 4


def icosphere(subdivisions: int):
    """Unit-sphere vertices (n, 3) and outward counter-clockwise triangles (m, 3)."""
    p = (1.0 + math.sqrt(5.0)) / 2.0
    v = [(-1, p, 0), (1, p, 0), (-1, -p, 0), (1, -p, 0), (0, -1, p), (0, 1, p), (0, -1, -p), (0, 1, -p),
         (p, 0, -1), (p, 0, 1), (-p, 0, -1), (-p, 0, 1)]
    verts = [np.array(x, dtype=float) / np.linalg.norm(x) for x in v]
    tris = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4), (11, 10, 2),
            (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8), (3, 8, 9), (4, 9, 5),
            (2, 4, 11), (6, 2, 10), (8, 6, 7), (9, 8, 1)]
    for _ in range(subdivisions):
        mid = {}

        def midpoint(a, b):
            key = (min(a, b), max(a, b))
            if key not in mid:
                m = verts[a] + verts[b]
                verts.append(m / np.linalg.norm(m))
                mid[key] = len(verts) - 1
            return mid[key]

        nxt = []
        for a, b, c in tris:
            ab, bc, ca = midpoint(a, b), midpoint(b, c), midpoint(c, a)
            nxt += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
        tris = nxt
    return np.array(verts), np.array(tris, dtype=np.int64)


def rotation(euler_deg) -> np.ndarray:
    """R = Rz Ry Rx for the angles about x, y, z (degrees)."""
    ax, ay, az = (math.radians(a) for a in euler_deg)
    rx = np.array([[1, 0, 0], [0, math.cos(ax), -math.sin(ax)], [0, math.sin(ax), math.cos(ax)]])
    ry = np.array([[math.cos(ay), 0, math.sin(ay)], [0, 1, 0], [-math.sin(ay), 0, math.cos(ay)]])
    rz = np.array([[math.cos(az), -math.sin(az), 0], [math.sin(az), math.cos(az), 0], [0, 0, 1]])
    return rz @ ry @ rx


def ellipsoid(semi_axes=SEMI_AXES, euler_deg=EULER_DEG, subdivisions=SUBDIVISIONS):
    """The turned ellipsoid's vertices and triangles (a linear map keeps the winding outward)."""
    v, t = icosphere(subdivisions)
    return (v * np.array(semi_axes)) @ rotation(euler_deg).T, t


#: Every mesh a fixture may name, by its file name: what makes it, and what its OBJ's first line says.
MESHES = {
    "ellipsoid_6x4x3.obj": (ellipsoid, f"ellipsoid, semi-axes {SEMI_AXES} mm, turned by {EULER_DEG} degrees (x, y, z)"),
}


def write_mesh(path: str, name: str) -> None:
    """Write the mesh named `name` (a key of `MESHES`) to `path`; an unknown name is a ValueError that
    lists the known ones (a fixture naming another mesh would otherwise get the ellipsoid's triangles)."""
    if name not in MESHES:
        raise ValueError(f"no mesh named {name!r} in sssfit_xc/meshes.py (known: {', '.join(sorted(MESHES))})")
    make, description = MESHES[name]
    write_obj(path, *make(), description)


def write_obj(path: str, vertices: np.ndarray, triangles: np.ndarray, description: str) -> None:
    """`v` lines with repr (round-trip) coordinates and 1-based `f` lines, atomically."""
    lines = [f"# {description}, {len(triangles)} triangles; sssfit_xc/meshes.py"]
    lines += [f"v {x!r} {y!r} {z!r}" for x, y, z in vertices.tolist()]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in triangles.tolist()]
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        f.write("\n".join(lines) + "\n")
    os.replace(tmp, path)


def bounding_radius(vertices: np.ndarray) -> float:
    """The largest distance of a vertex from the origin (mm)."""
    return float(np.linalg.norm(vertices, axis=1).max())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", required=True, help="the OBJ file to write")
    args = ap.parse_args(argv)
    v, t = ellipsoid()
    write_obj(args.out, v, t, MESHES["ellipsoid_6x4x3.obj"][1])
    print(f"{args.out}: {len(v)} vertices, {len(t)} triangles, bounding radius {bounding_radius(v):.4f} mm")
    return 0


if __name__ == "__main__":
    sys.exit(main())
