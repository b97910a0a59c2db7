"""The forward model's image integral over a given sample set, in JAX (float64).

    L_p = T21_p * sum_{k in pixel p} weight_k * S_d(x_i,k, n_i,k, w_L; x_o,p, n_o,p)

The sample set, the weights (E T12 (n_i . w_L) dA / pdf) and T21 come from ``sssfit export-samples``
(``export_io``); S_d is an independent Python model (nothing else of the Rust side is used).
Derivatives are with respect to sigma_a and sigma_s (not log sigma).

Two implementations of S_d (``impl``):

* ``ref``: the reference model of ``models_jax`` (vectors as (N, 3) arrays);
* ``soa``: ``sd_soa`` with JAX arrays (vectors as three (N,) arrays; the fast one, see its docstring).

Two layouts, so that the two AD modes also sum in different orders:

* ``flat``: every sample is one lane; the pixel sums are ``jax.ops.segment_sum`` over the (sorted) pixel
  ids.  The image is a function R^2 -> R^P and its Jacobian is ``jax.jacfwd`` (two tangents).
* ``padded``: the samples of each pixel are a row of a (P, K) block (padded with weight-0 copies of the
  pixel's first sample); the per-pixel function R^2 -> R is differentiated with ``jax.jacrev`` (one
  cotangent per pixel) and mapped over the pixels with ``jax.vmap``.  ``jacfwd`` works on it too.

The big arrays are arguments of the jitted functions, never closure constants (which XLA would embed in
the program).  Every function returns the value with the Jacobian (``has_aux``), in one pass.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from . import export_io
from . import models_jax as J
from . import sd_soa

jax.config.update("jax_enable_x64", True)


def _sd_ref(model, sig, g, eta, xi, ni, wi, xo, no):
    """S_d of the reference model; w_o does not enter S_d (n_o stands in for it)."""
    return J.TERMS[model](sig[0], sig[1], g, eta, xi, ni, wi, xo, no, no)["sd"]


def _sd_soa(model, sig, g, eta, xi, ni, wi, xo, no):
    o = sd_soa.ops("jax")
    c = sd_soa.coefficients(o, model, sig[0], sig[1], g, eta)
    return sd_soa.SD[model](o, c, xi, ni, wi, xo, no)


def _soa(a):
    """(..., 3) numpy array -> tuple of three jnp arrays."""
    return tuple(jnp.asarray(np.ascontiguousarray(a[..., k])) for k in range(3))


class JaxImage:
    """The image integral of one export in JAX.  ``model`` defaults to the export's model."""

    def __init__(self, ex, model=None, impl="ref", layouts=("flat", "padded")):
        self.model = model or ex["model"]
        self.impl = impl
        self.n_pixels = len(ex["t21"])
        model, g, n_px = self.model, float(ex["g"]), self.n_pixels
        eta = float(ex["eta"])
        if impl == "ref":
            vec, wi, eta_arg = (lambda a: jnp.asarray(a)), jnp.asarray(ex["wi"]), jnp.asarray(eta)
            sd = _sd_ref

            def take(v, idx):
                return v[idx]

            def one(v):
                return v[None, :]
        elif impl == "soa":
            vec, wi, eta_arg = _soa, tuple(float(c) for c in ex["wi"]), eta
            sd = _sd_soa

            def take(v, idx):
                return tuple(c[idx] for c in v)

            def one(v):
                return v
        else:
            raise ValueError(impl)
        self.flat = self.pad = None
        if "flat" in layouts:
            self.flat = dict(xi=vec(ex["xi"]), ni=vec(ex["ni"]), w=jnp.asarray(ex["weight"]),
                             pixel=jnp.asarray(ex["pixel"]), xo=vec(ex["xo"]), no=vec(ex["no"]),
                             t21=jnp.asarray(ex["t21"]))
        if "padded" in layouts:
            pd = export_io.padded(ex)
            self.pad = dict(xi=vec(pd["xi"]), ni=vec(pd["ni"]), w=jnp.asarray(pd["weight"]),
                            xo=vec(ex["xo"]), no=vec(ex["no"]), t21=jnp.asarray(ex["t21"]))

        def image_flat(sig, d):
            s = sd(model, sig, g, eta_arg, d["xi"], d["ni"], wi, take(d["xo"], d["pixel"]),
                   take(d["no"], d["pixel"]))
            sums = jax.ops.segment_sum(d["w"] * s, d["pixel"], num_segments=n_px, indices_are_sorted=True)
            return d["t21"] * sums

        def pixel_padded(sig, xo, no, t21, xi, ni, w):
            return t21 * jnp.sum(w * sd(model, sig, g, eta_arg, xi, ni, wi, one(xo), one(no)))

        def with_value(f):
            return lambda *a: (f(*a), f(*a))   # (output, aux = the value) for has_aux

        self._value_flat = jax.jit(image_flat)
        self._fwd_flat = jax.jit(jax.jacfwd(with_value(image_flat), has_aux=True))
        axes = (None, 0, 0, 0, 0, 0, 0)

        def call_padded(f):
            return jax.jit(lambda sig, d: f(sig, d["xo"], d["no"], d["t21"], d["xi"], d["ni"], d["w"]))
        self._rev_pad = call_padded(jax.vmap(jax.jacrev(with_value(pixel_padded), has_aux=True), in_axes=axes))
        self._fwd_pad = call_padded(jax.vmap(jax.jacfwd(with_value(pixel_padded), has_aux=True), in_axes=axes))
        self._value_pad = call_padded(jax.vmap(pixel_padded, in_axes=axes))

    @staticmethod
    def _sig(sigma_a, sigma_s):
        return jnp.asarray([sigma_a, sigma_s], dtype=jnp.float64)

    # --- raw (device) results, for timing: call jax.block_until_ready on them -----------------------
    def value_raw(self, sigma_a, sigma_s, layout="flat"):
        sig = self._sig(sigma_a, sigma_s)
        return self._value_flat(sig, self.flat) if layout == "flat" else self._value_pad(sig, self.pad)

    def jacobian_raw(self, sigma_a, sigma_s, mode="fwd", layout=None):
        """(jacobian (P, 2), value (P,)) by ``mode`` "fwd" (default layout flat) or "rev" (padded)."""
        layout = layout or ("flat" if mode == "fwd" else "padded")
        sig = self._sig(sigma_a, sigma_s)
        if mode == "fwd":
            return self._fwd_flat(sig, self.flat) if layout == "flat" else self._fwd_pad(sig, self.pad)
        if mode == "rev" and layout == "padded":
            return self._rev_pad(sig, self.pad)
        raise ValueError(f"mode {mode!r} with layout {layout!r}")

    # --- numpy results ---------------------------------------------------------------------------------
    def value(self, sigma_a, sigma_s, layout="flat"):
        return np.asarray(self.value_raw(sigma_a, sigma_s, layout))

    def value_and_jacobian(self, sigma_a, sigma_s, mode="fwd", layout=None):
        """(L, dL/dsigma_a, dL/dsigma_s) as numpy arrays of shape (P,)."""
        jac, val = self.jacobian_raw(sigma_a, sigma_s, mode, layout)
        jac = np.asarray(jac)
        return np.asarray(val), jac[:, 0], jac[:, 1]


class JaxImageDevices:
    """The ``flat`` jacfwd / f64 image split over several JAX devices (sharded along the parts).

    XLA's CPU backend runs one jitted element-wise program on one thread; with
    ``XLA_FLAGS=--xla_force_host_platform_device_count=N`` (set before JAX is imported) the host is N
    devices, and the pixels are split into N contiguous parts, each with its samples, padded to equal
    sizes (padding samples have weight 0, padding pixels T21 = 0), one part per device."""

    def __init__(self, ex, model=None, impl="soa", devices=None):
        devices = devices or jax.local_devices()
        self.n = n = len(devices)
        if n < 2:
            raise ValueError("JaxImageDevices needs at least 2 devices (XLA_FLAGS="
                             "--xla_force_host_platform_device_count=2)")
        first, count, n_px = ex["first"], ex["count"], len(ex["t21"])
        cuts = [round(i * n_px / n) for i in range(n + 1)]
        s_cut = [int(first[c]) if c < n_px else len(ex["weight"]) for c in cuts]
        p_max = max(cuts[i + 1] - cuts[i] for i in range(n))
        s_max = max(s_cut[i + 1] - s_cut[i] for i in range(n))
        parts = []
        for i in range(n):
            p0, p1, s0, s1 = cuts[i], cuts[i + 1], s_cut[i], s_cut[i + 1]
            sp, pp = s_max - (s1 - s0), p_max - (p1 - p0)
            pix = np.concatenate([ex["pixel"][s0:s1] - p0, np.full(sp, p1 - p0 - 1, dtype=np.int32)])
            pad_s = lambda a: np.concatenate([a[s0:s1], np.repeat(a[s0:s0 + 1], sp, axis=0)])  # noqa: E731
            pad_p = lambda a: np.concatenate([a[p0:p1], np.repeat(a[p0:p0 + 1], pp, axis=0)])  # noqa: E731
            parts.append(dict(xi=pad_s(ex["xi"]), ni=pad_s(ex["ni"]),
                              weight=np.concatenate([ex["weight"][s0:s1], np.zeros(sp)]), pixel=pix,
                              xo=pad_p(ex["xo"]), no=pad_p(ex["no"]),
                              t21=np.concatenate([ex["t21"][p0:p1], np.zeros(pp)])))
        self.cuts, self.p_max = cuts, p_max
        sub = dict(ex, first=None, count=None, t21=np.zeros(p_max))
        # one JaxImage builds the per-part function; its data arrays are replaced by stacked ones
        self.one = JaxImage(dict(sub, **parts[0]), model, impl, layouts=("flat",))
        vec = _soa if impl == "soa" else (lambda a: jnp.asarray(a))

        mesh = jax.sharding.Mesh(np.array(devices), ("part",))
        sharded = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("part"))

        def stack(key, conv):
            per = [conv(p[key]) for p in parts]
            return jax.tree.map(lambda *xs: jax.device_put(jnp.stack(xs), sharded), *per)
        self.data = dict(xi=stack("xi", vec), ni=stack("ni", vec), w=stack("weight", jnp.asarray),
                         pixel=stack("pixel", jnp.asarray), xo=stack("xo", vec), no=stack("no", vec),
                         t21=stack("t21", jnp.asarray))
        # the parts are the leading axis, split over the devices (XLA's SPMD partitioner)
        self._fwd = jax.jit(jax.vmap(self.one._fwd_flat, in_axes=(None, 0)), out_shardings=sharded)
        self._value = jax.jit(jax.vmap(self.one._value_flat, in_axes=(None, 0)), out_shardings=sharded)

    def _join(self, x):
        x = np.asarray(x)
        return np.concatenate([x[i, :self.cuts[i + 1] - self.cuts[i]] for i in range(self.n)])

    def value_raw(self, sigma_a, sigma_s):
        return self._value(JaxImage._sig(sigma_a, sigma_s), self.data)

    def jacobian_raw(self, sigma_a, sigma_s):
        return self._fwd(JaxImage._sig(sigma_a, sigma_s), self.data)

    def value_and_jacobian(self, sigma_a, sigma_s):
        jac, val = self.jacobian_raw(sigma_a, sigma_s)
        jac = self._join(jac)
        return self._join(val), jac[:, 0], jac[:, 1]
