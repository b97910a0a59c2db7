"""Reader/writer for the query and output files of ``sssfit bssrdf``.

Query file: a JSON array; each element is an object with exactly the fields
    sigma_a, sigma_s, g, eta            numbers (1/mm, 1/mm, -, -)
    xi, ni, wi, xo, no, wo              3-arrays (mm for points; unit vectors for the rest)
Normals are outward and unit; ``wi`` points from x_i toward the light, ``wo`` from x_o toward the camera.
No other field is allowed (the Rust side rejects unknown fields), so labels live in a separate, parallel
JSON file (``*.labels.json``: an array of objects, one per query, same order).

Output file (written by the Rust CLI, and by ``write_output`` here): a JSON array of objects, one per
query, in order, with the fields of OUTPUT_FIELDS (derivatives with respect to sigma, not log sigma).
"""

from __future__ import annotations

import json
import math

import numpy as np

SCALAR_FIELDS = ("sigma_a", "sigma_s", "g", "eta")
VECTOR_FIELDS = ("xi", "ni", "wi", "xo", "no", "wo")
QUERY_FIELDS = SCALAR_FIELDS + VECTOR_FIELDS
OUTPUT_FIELDS = ("sd", "s", "dsd_dsigma_a", "dsd_dsigma_s", "ds_dsigma_a", "ds_dsigma_s")


def _num(x):
    x = float(x)
    if not math.isfinite(x):
        raise ValueError(f"non-finite number {x!r} cannot be written to JSON")
    return x


def query_record(sigma_a, sigma_s, g, eta, xi, ni, wi, xo, no, wo):
    """One query object with only the allowed fields, as plain Python floats."""
    rec = {"sigma_a": _num(sigma_a), "sigma_s": _num(sigma_s), "g": _num(g), "eta": _num(eta)}
    for k, v in zip(VECTOR_FIELDS, (xi, ni, wi, xo, no, wo)):
        v = [_num(c) for c in v]
        if len(v) != 3:
            raise ValueError(f"{k} must have 3 components")
        rec[k] = v
    return rec


def write_queries(path, records):
    """Write a list of query records (dicts with exactly QUERY_FIELDS). Floats are written with
    Python's shortest round-trip repr, so they parse back to the same doubles."""
    for i, r in enumerate(records):
        if set(r) != set(QUERY_FIELDS):
            raise ValueError(f"query {i}: fields {sorted(r)} != {sorted(QUERY_FIELDS)}")
    with open(path, "w") as f:
        json.dump(records, f, indent=None, separators=(",", ":"))
        f.write("\n")


def records_to_arrays(records):
    q = {k: np.array([float(r[k]) for r in records], dtype=np.float64) for k in SCALAR_FIELDS}
    for k in VECTOR_FIELDS:
        q[k] = np.array([[float(c) for c in r[k]] for r in records], dtype=np.float64).reshape(-1, 3)
    return q


def read_queries(path):
    """Read a query file; returns a dict of numpy arrays: scalars (N,), vectors (N, 3)."""
    with open(path) as f:
        records = json.load(f)
    if not isinstance(records, list):
        raise ValueError(f"{path}: expected a JSON array")
    for i, r in enumerate(records):
        if not isinstance(r, dict) or set(r) != set(QUERY_FIELDS):
            raise ValueError(f"{path}: query {i} has fields {sorted(r) if isinstance(r, dict) else r}")
    return records_to_arrays(records)


def subset(q, idx):
    return {k: v[idx] for k, v in q.items()}


def concat(qs):
    return {k: np.concatenate([q[k] for q in qs]) for k in QUERY_FIELDS}


def read_output(path, n=None):
    """Read an output file (Rust's or ours); returns a dict of numpy arrays (N,).

    JSON null (how serde_json writes NaN/inf) is read as NaN."""
    with open(path) as f:
        rows = json.load(f)
    if not isinstance(rows, list):
        raise ValueError(f"{path}: expected a JSON array")
    if n is not None and len(rows) != n:
        raise ValueError(f"{path}: {len(rows)} rows, expected {n}")
    out = {}
    for k in OUTPUT_FIELDS:
        vals = []
        for i, r in enumerate(rows):
            if k not in r:
                raise ValueError(f"{path}: row {i} lacks field {k!r}")
            v = r[k]
            vals.append(math.nan if v is None else float(v))
        out[k] = np.array(vals, dtype=np.float64)
    return out


def write_output(path, res):
    rows = []
    n = len(res["sd"])
    for i in range(n):
        rows.append({k: float(res[k][i]) for k in OUTPUT_FIELDS})
    with open(path, "w") as f:
        json.dump(rows, f)
        f.write("\n")
