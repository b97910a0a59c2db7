"""Reader of the folder written by ``sssfit export-samples`` (the forward model's exact work).

    pixels.npy  (P x 12)  index, x_o (3), n_o (3), w_o (3), T21, first sample
    samples.npy (S x 7)   x_i (3), n_i (3), weight = E T12 (n_i . w_L) dA / pdf
    rust.npy    (P x 3)   L, dL/dsigma_a, dL/dsigma_s of every computed pixel
    meta.json             material, light, sphere, eta, g, model, integrator, column names

The samples of pixel p are the rows first[p] .. first[p + 1] (the last pixel's run to S).  The pixel value
is L_p = T21_p * sum_k weight_k * S_d(x_i,k, n_i,k, w_L; x_o,p, n_o,p); the incident direction is the
light direction at every sample.  Nothing here depends on JAX or Dr.Jit.
"""

from __future__ import annotations

import json
import os

import numpy as np

PIXEL_COLUMNS = ["index", "xo_x", "xo_y", "xo_z", "no_x", "no_y", "no_z", "wo_x", "wo_y", "wo_z", "t21",
                 "first_sample"]
SAMPLE_COLUMNS = ["xi_x", "xi_y", "xi_z", "ni_x", "ni_y", "ni_z", "weight"]
RUST_COLUMNS = ["L", "dL_dsigma_a", "dL_dsigma_s"]


class ExportError(ValueError):
    pass


def load(folder):
    """The export as a dict of numpy arrays and meta fields.

    Keys: meta (dict), index (P,) int, xo, no, wo (P, 3), t21 (P,), first (P,) int, count (P,) int,
    xi, ni (S, 3), weight (S,), pixel (S,) int32 (the pixel of every sample), wi (3,), rust (P, 3) or
    None, and the material as sigma_a, sigma_s, g, eta (floats)."""
    with open(os.path.join(folder, "meta.json")) as f:
        meta = json.load(f)
    if meta.get("pixels_columns") != PIXEL_COLUMNS or meta.get("samples_columns") != SAMPLE_COLUMNS:
        raise ExportError(f"{folder}: unexpected column layout in meta.json")
    px = np.load(os.path.join(folder, "pixels.npy"))
    sm = np.load(os.path.join(folder, "samples.npy"))
    if px.ndim != 2 or px.shape[1] != 12 or sm.ndim != 2 or sm.shape[1] != 7:
        raise ExportError(f"{folder}: shapes {px.shape}, {sm.shape}")
    n_px, n_s = px.shape[0], sm.shape[0]
    if n_px != meta["computed_pixels"] or n_s != meta["total_samples"]:
        raise ExportError(f"{folder}: {n_px} pixels / {n_s} samples, meta says "
                          f"{meta['computed_pixels']} / {meta['total_samples']}")
    first = px[:, 11].astype(np.int64)
    if first[0] != 0 or np.any(np.diff(first) < 0) or first[-1] > n_s or np.any(px[:, 11] != first):
        raise ExportError(f"{folder}: the first-sample column is not an increasing offset")
    count = np.diff(np.append(first, n_s))
    pixel = np.repeat(np.arange(n_px, dtype=np.int32), count)
    rust = None
    rp = os.path.join(folder, "rust.npy")
    if os.path.exists(rp):
        rust = np.load(rp)
        if rust.shape != (n_px, 3):
            raise ExportError(f"{folder}: rust.npy has shape {rust.shape}")
    return dict(
        meta=meta, index=px[:, 0].astype(np.int64), xo=np.ascontiguousarray(px[:, 1:4]),
        no=np.ascontiguousarray(px[:, 4:7]), wo=np.ascontiguousarray(px[:, 7:10]),
        t21=np.ascontiguousarray(px[:, 10]), first=first, count=count,
        xi=np.ascontiguousarray(sm[:, 0:3]), ni=np.ascontiguousarray(sm[:, 3:6]),
        weight=np.ascontiguousarray(sm[:, 6]), pixel=pixel,
        wi=np.asarray(meta["light_direction"], dtype=np.float64), rust=rust,
        sigma_a=float(meta["sigma_a"]), sigma_s=float(meta["sigma_s"]), g=float(meta["g"]),
        eta=float(meta["eta"]), model=meta["model"],
    )


def sample_queries(ex, sel=None):
    """The BSSRDF queries of the samples (all, or the index array/slice ``sel``) in the layout of
    ``queries.records_to_arrays``: one query per sample, at the export's material."""
    sel = slice(None) if sel is None else sel
    pix = ex["pixel"][sel]
    n = len(pix)
    return dict(
        sigma_a=np.full(n, ex["sigma_a"]), sigma_s=np.full(n, ex["sigma_s"]), g=np.full(n, ex["g"]),
        eta=np.full(n, ex["eta"]), xi=ex["xi"][sel], ni=ex["ni"][sel],
        wi=np.broadcast_to(ex["wi"], (n, 3)).copy(), xo=ex["xo"][pix], no=ex["no"][pix], wo=ex["wo"][pix],
    )


def padded(ex, multiple=8):
    """The samples as a (P, K) block per pixel, K = the largest count rounded up to ``multiple``.

    Padding slots repeat the pixel's first sample with weight 0 (finite S_d, so no 0 * inf)."""
    n_px, kmax = len(ex["first"]), int(ex["count"].max())
    k = -(-kmax // multiple) * multiple
    slot = np.arange(k)[None, :]
    valid = slot < ex["count"][:, None]
    rows = np.where(valid, ex["first"][:, None] + slot, ex["first"][:, None])
    rows = np.minimum(rows, len(ex["weight"]) - 1)   # a pixel without samples (never in practice)
    w = np.where(valid, ex["weight"][rows], 0.0)
    return dict(xi=ex["xi"][rows], ni=ex["ni"][rows], weight=w, valid=valid, k=k, pixels=n_px)
