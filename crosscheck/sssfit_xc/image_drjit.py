"""The forward model's image integral over a given sample set, in Dr.Jit (LLVM backend, Float64).

    L_p = T21_p * sum_{k in pixel p} weight_k * S_d(x_i,k, n_i,k, w_L; x_o,p, n_o,p)

Samples, weights and T21 come from ``sssfit export-samples`` (``export_io``).  Variants:

* ``ad_fwd``: the reference model of ``models_drjit``, one lane per sample, pixel sums by
  ``dr.scatter_reduce(ReduceOp.Add)``; the Jacobian by forward-mode AD (``dr.forward``, one pass per
  parameter).
* ``ad_rev``: the same graph with each parameter replicated per pixel (a Float64 of P entries, gathered
  per sample); one ``dr.backward`` from the whole image then gives dL_p/dsigma of every pixel in both
  columns at once, since pixel p depends only on its own copy (the Jacobian is block diagonal in the
  replicated parameters; the reverse of the gather is a per-pixel scatter-add).
* ``dual_loop``: ``sd_soa`` with hand-written dual numbers (value, d/dsigma_a, d/dsigma_s), one lane per
  pixel, a symbolic ``dr.while_loop`` over the pixel's samples: the whole integral with its Jacobian is
  one fused kernel, without atomics.
* ``dual_flat``: the same dual S_d, one lane per sample, three scatter-reductions.

The f64 image alone: ``value(layout="flat")`` (reference model, scatter) or ``layout="loop"``
(reference model inside the symbolic loop).  Atomic scatter-adds sum in a scheduling-dependent order, so
the flat variants are not bitwise reproducible (a few ulps of the pixel sum).
"""

from __future__ import annotations

import drjit as dr
import numpy as np
from drjit.llvm.ad import Array3f64, Float64, UInt32

from . import models_drjit as M
from . import sd_soa


def _v3(a):
    return Array3f64(np.ascontiguousarray(np.asarray(a, dtype=np.float64).T))


class DrjitImage:
    """The image integral of one export in Dr.Jit.  ``model`` defaults to the export's model."""

    def __init__(self, ex, model=None):
        self.model = model or ex["model"]
        self.n_pixels = len(ex["t21"])
        self.g, self.eta = float(ex["g"]), float(ex["eta"])
        self.wi_np = np.asarray(ex["wi"], dtype=np.float64)
        self.xi, self.ni = _v3(ex["xi"]), _v3(ex["ni"])
        self.w = Float64(np.ascontiguousarray(ex["weight"]))
        self.pix = UInt32(np.ascontiguousarray(ex["pixel"], dtype=np.uint32))
        self.xo, self.no = _v3(ex["xo"]), _v3(ex["no"])
        self.t21 = Float64(np.ascontiguousarray(ex["t21"]))
        self.first = UInt32(np.ascontiguousarray(ex["first"], dtype=np.uint32))
        self.end = UInt32(np.ascontiguousarray(ex["first"] + ex["count"], dtype=np.uint32))
        dr.eval(self.xi, self.ni, self.w, self.pix, self.xo, self.no, self.t21, self.first, self.end)

    def _wi(self):
        return Array3f64(*(float(c) for c in self.wi_np))

    # --- the reference model, one lane per sample -------------------------------------------------
    def _image_flat(self, sigma_a, sigma_s):
        xo = dr.gather(Array3f64, self.xo, self.pix)
        no = dr.gather(Array3f64, self.no, self.pix)
        sd = M.TERMS[self.model](sigma_a, sigma_s, self.g, self.eta, self.xi, self.ni, self._wi(), xo, no,
                                 no)["sd"]
        image = dr.zeros(Float64, self.n_pixels)
        dr.scatter_reduce(dr.ReduceOp.Add, image, self.w * sd, self.pix)
        return image * self.t21

    def _image_loop(self, sigma_a, sigma_s):
        wi, model, g, eta = self._wi(), self.model, self.g, self.eta

        def body(k, acc):
            xi = dr.gather(Array3f64, self.xi, k)
            ni = dr.gather(Array3f64, self.ni, k)
            w = dr.gather(Float64, self.w, k)
            sd = M.TERMS[model](sigma_a, sigma_s, g, eta, xi, ni, wi, self.xo, self.no, self.no)["sd"]
            return k + 1, acc + w * sd

        k, acc = dr.while_loop(state=(UInt32(self.first), dr.zeros(Float64, self.n_pixels)),
                               cond=lambda k, acc: k < self.end, body=body, label="image")
        return acc * self.t21

    def value(self, sigma_a, sigma_s, layout="flat"):
        """The f64 image (P,), evaluated (a Dr.Jit array)."""
        f = self._image_flat if layout == "flat" else self._image_loop
        image = f(Float64(sigma_a), Float64(sigma_s))
        dr.eval(image)
        return image

    def ad_fwd(self, sigma_a, sigma_s):
        """(L, dL/dsigma_a, dL/dsigma_s) by forward-mode AD, one pass per parameter."""
        out = []
        for p in range(2):
            sig = [Float64(sigma_a), Float64(sigma_s)]
            dr.enable_grad(sig[p])
            image = self._image_flat(*sig)
            dr.forward(sig[p])
            grad = dr.grad(image)
            value = dr.detach(image)
            dr.eval(value, grad)
            out.append((value, grad))
        return out[0][0], out[0][1], out[1][1]

    def ad_rev(self, sigma_a, sigma_s):
        """(L, dL/dsigma_a, dL/dsigma_s) by one reverse-mode pass over per-pixel copies of the parameters."""
        sa = dr.full(Float64, sigma_a, self.n_pixels)
        ss = dr.full(Float64, sigma_s, self.n_pixels)
        dr.enable_grad(sa, ss)
        image = self._image_flat(dr.gather(Float64, sa, self.pix), dr.gather(Float64, ss, self.pix))
        value = dr.detach(image)
        dr.backward(image)
        ga, gs = dr.grad(sa), dr.grad(ss)
        dr.eval(value, ga, gs)
        return value, ga, gs

    # --- hand-written duals ------------------------------------------------------------------------
    def _dual_coefficients(self, sigma_a, sigma_s):
        o = sd_soa.ops("dual")
        sa, ss = sd_soa.seeded(sigma_a, sigma_s)
        return o, sd_soa.coefficients(o, self.model, sa, ss, self.g, self.eta)

    def dual_loop(self, sigma_a, sigma_s):
        """(L, dL/dsigma_a, dL/dsigma_s): dual numbers in a symbolic loop over each pixel's samples."""
        o, c = self._dual_coefficients(sigma_a, sigma_s)
        sd_fn = sd_soa.SD[self.model]
        wi = tuple(float(v) for v in self.wi_np)
        xo, no = (self.xo.x, self.xo.y, self.xo.z), (self.no.x, self.no.y, self.no.z)

        def body(k, v, a, s):
            xi = dr.gather(Array3f64, self.xi, k)
            ni = dr.gather(Array3f64, self.ni, k)
            w = dr.gather(Float64, self.w, k)
            sd = sd_fn(o, c, (xi.x, xi.y, xi.z), (ni.x, ni.y, ni.z), wi, xo, no)
            sd = sd if isinstance(sd, sd_soa.Dual) else sd_soa.Dual(sd)
            return k + 1, v + w * sd.v, a + w * sd.a, s + w * sd.s

        zero = dr.zeros(Float64, self.n_pixels)
        _, v, a, s = dr.while_loop(state=(UInt32(self.first), zero, Float64(zero), Float64(zero)),
                                   cond=lambda k, v, a, s: k < self.end, body=body, label="dual_image")
        v, a, s = v * self.t21, a * self.t21, s * self.t21
        dr.eval(v, a, s)
        return v, a, s

    def dual_flat(self, sigma_a, sigma_s):
        """(L, dL/dsigma_a, dL/dsigma_s): dual numbers, one lane per sample, three scatter-adds."""
        o, c = self._dual_coefficients(sigma_a, sigma_s)
        xo = dr.gather(Array3f64, self.xo, self.pix)
        no = dr.gather(Array3f64, self.no, self.pix)
        sd = sd_soa.SD[self.model](o, c, (self.xi.x, self.xi.y, self.xi.z), (self.ni.x, self.ni.y, self.ni.z),
                                   tuple(float(v) for v in self.wi_np), (xo.x, xo.y, xo.z), (no.x, no.y, no.z))
        out = []
        for comp in (sd.v, sd.a, sd.s):
            image = dr.zeros(Float64, self.n_pixels)
            dr.scatter_reduce(dr.ReduceOp.Add, image, self.w * comp, self.pix)
            out.append(image * self.t21)
        dr.eval(*out)
        return tuple(out)

    def run(self, variant, sigma_a, sigma_s):
        """(L, dL/dsigma_a, dL/dsigma_s) as numpy arrays, by ``variant``."""
        f = {"ad_fwd": self.ad_fwd, "ad_rev": self.ad_rev, "dual_loop": self.dual_loop,
             "dual_flat": self.dual_flat}[variant]
        return tuple(np.array(x, dtype=np.float64) for x in f(sigma_a, sigma_s))


VARIANTS = ("ad_fwd", "ad_rev", "dual_loop", "dual_flat")
