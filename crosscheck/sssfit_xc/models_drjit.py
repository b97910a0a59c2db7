"""Directional dipole (Frisvad et al. 2014) and classic dipole (Jensen et al. 2001) in Dr.Jit.

Uses the LLVM backend in double precision (``drjit.llvm.ad.Float64`` / ``Array3f64``), one SIMD lane per
query point.  Derivatives with respect to sigma_a and sigma_s: forward mode (``dr.forward`` from one
parameter, ``dr.grad`` of the outputs) and reverse mode (``dr.backward`` from one output, ``dr.grad`` of
the parameters).  The lanes are independent, so the reverse-mode gradient of the per-lane output gives the
per-lane derivatives.

Same specification and the same degenerate-case rules as ``models_jax`` (see its docstring), but written
independently with different algebra where the maths allows it, so that the JAX/Dr.Jit comparison also
exercises rounding: Horner polynomials, n_i* in the cross-product form x^ x (n_i x x) / |n_i x x|,
d_v = sqrt(r^2 + (2 A d_e)^2), cos_beta = -sqrt(q / (r^2 + d_e^2)).

Requires DRJIT_LIBLLVM_PATH to point at LLVM 19's libLLVM (see crosscheck/README.md).
"""

from __future__ import annotations

import math

import drjit as dr
import numpy as np
from drjit.llvm.ad import Array3f64, Bool, Float64  # noqa: F401

from . import config

ANTIPODE_SIN = 1e-12
PI = math.pi


# ----------------------------------------------------------------------------------------------
# section 2: Fresnel

def fresnel_T(cos_i, eta):
    c = Float64(cos_i)
    sin2_t = (1.0 - c * c) / (eta * eta)
    tir = sin2_t >= 1.0
    c2 = dr.sqrt(dr.select(tir, 0.0, 1.0 - sin2_t))
    ec = eta * c
    ec2 = eta * c2
    bad = tir | (c + ec2 <= 0.0) | (ec + c2 <= 0.0)
    rs = (c - ec2) / dr.select(bad, 1.0, c + ec2)
    rp = (ec - c2) / dr.select(bad, 1.0, ec + c2)
    return dr.select(bad, 0.0, 1.0 - (rs * rs + rp * rp) * 0.5)


# ----------------------------------------------------------------------------------------------
# section 3: moments (Horner form)

def _horner(x, coeffs):
    acc = coeffs[-1]
    for c in reversed(coeffs[:-1]):
        acc = acc * x + c
    return acc


def two_c1(x):
    lo = _horner(x, [0.919317, -3.4793, 6.75335, -7.80989, 4.98554, -1.36881])
    hi = _horner(x, [-9.23372, 22.2272, -20.9292, 10.2291, -2.54396, 0.254913])
    high = (x >= 1.0) if config.c1_high_at_one() else (x > 1.0)
    return dr.select(high, hi, lo)


def three_c2(x):
    lo = _horner(x, [0.828421, -2.62051, 3.36231, -1.95284, 0.236494, 0.145787])
    xs = dr.select(x > 0.0, x, 1.0)
    inv = 1.0 / xs
    hi = _horner(xs, [-1641.1, 1213.67, -568.556, 164.798, -27.0181, 1.91826]) \
        + inv * (1376.53 + inv * (-656.175 + inv * 135.926))
    high = (x >= 1.0) if config.c2_high_at_one() else (x > 1.0)
    return dr.select(high, hi, lo)


def boundary_constants(eta):
    eta = Float64(eta)
    c_phi = (1.0 - two_c1(eta)) * 0.25
    c_phi_inv = (1.0 - two_c1(1.0 / eta)) * 0.25
    c_e = (1.0 - three_c2(eta)) * 0.5
    a = (1.0 + three_c2(eta)) / (1.0 - two_c1(eta))
    return c_phi, c_phi_inv, c_e, a


def jensen_a(eta):
    eta = Float64(eta)
    inv = 1.0 / eta
    f = 0.668 + 0.0636 * eta + inv * (0.710 - 1.440 * inv)
    return (1.0 + f) / (1.0 - f)


# ----------------------------------------------------------------------------------------------
# section 4: directional dipole

def _sp_d(x, w, r, no, sigma_tr, D, c_phi, c_e, norm):
    s_r = sigma_tr * r
    one = 1.0 + s_r
    xw = dr.dot(x, w)
    inv_r2 = 1.0 / (r * r)
    pref = norm * dr.exp(-s_r) * inv_r2 / r
    t_phi = r * r / D + 3.0 * one * xw
    t_e = 3.0 * D * one * dr.dot(w, no) \
        - (one + 3.0 * D * inv_r2 * (3.0 * one + s_r * s_r) * xw) * dr.dot(x, no)
    return pref * (c_phi * t_phi - c_e * t_e)


def directional_terms(sigma_a, sigma_s, g, eta, xi, ni, wi, xo, no, wo):
    sigma_sp = sigma_s * (1.0 - g)
    sigma_tp = sigma_a + sigma_sp
    sigma_t = sigma_a + sigma_s
    alpha_p = sigma_sp / sigma_tp
    D = 1.0 / (3.0 * sigma_tp)
    sigma_tr = dr.sqrt(3.0 * sigma_a * sigma_tp)
    de = 2.131 * D / dr.sqrt(alpha_p)
    c_phi, c_phi_inv, c_e, A = boundary_constants(eta)
    norm = 1.0 / (16.0 * PI * PI * c_phi_inv)

    cos_i = dr.dot(ni, wi)
    cos_o = dr.dot(no, wo)
    T12 = fresnel_T(cos_i, eta)
    T21 = fresnel_T(cos_o, eta)

    inv_eta = 1.0 / eta
    w12 = -inv_eta * wi - (dr.sqrt(1.0 - inv_eta * inv_eta * (1.0 - cos_i * cos_i)) - cos_i * inv_eta) * ni

    x = xo - xi
    r2 = dr.squared_norm(x)
    r_zero = r2 == 0.0
    r = dr.sqrt(r2)
    c = dr.cross(ni, x)
    c2 = dr.squared_norm(c)
    antipode = ~r_zero & (c2 <= (ANTIPODE_SIN * ANTIPODE_SIN) * r2)
    degenerate = r_zero | antipode
    # cross-product form: x^ x (n_i x x) / |n_i x x|
    r_safe = dr.select(r_zero, 1.0, r)
    cn_safe = dr.select(degenerate, 1.0, dr.sqrt(c2))
    ni_star_gen = dr.cross(x / r_safe, c / cn_safe)
    ni_star = dr.select(r_zero, ni, ni_star_gen)

    zb = 2.0 * A * de
    xov = xo - (xi + zb * ni_star)
    d_v = dr.sqrt(r2 + zb * zb)
    w_v = w12 - 2.0 * dr.dot(w12, ni_star) * ni_star

    mu0 = -dr.dot(no, w12)
    front = mu0 > 0.0
    xw = dr.dot(x, w12)
    q = dr.maximum(r2 - xw * xw, 0.0)
    q_pos = q > 0.0
    cos_beta = dr.select(q_pos, -dr.sqrt(dr.select(q_pos, q, 1.0) / (r2 + de * de)), 0.0)
    Dmu = D * dr.select(front, mu0, 1.0)
    d_front = dr.sqrt(dr.select(front, Dmu * (Dmu - 2.0 * de * cos_beta) + r2, 1.0))
    inv3st = 1.0 / (3.0 * sigma_t)
    d_back = dr.sqrt(inv3st * inv3st + r2)
    d_r = dr.select(front, d_front, d_back)

    real = _sp_d(x, w12, d_r, no, sigma_tr, D, c_phi, c_e, norm)
    virt = _sp_d(xov, w_v, d_v, no, sigma_tr, D, c_phi, c_e, norm)
    diff = real - virt
    active = ~antipode & (diff > 0.0)
    sd = dr.select(active, diff, 0.0)
    s = T12 * T21 * sd
    return dict(sd=sd, s=s, diff=diff, real=real, virt=virt, d_r=d_r, d_v=d_v, T12=T12, T21=T21,
                mu0=mu0, front=front, antipode=antipode, r_zero=r_zero, clamped=~active)


# ----------------------------------------------------------------------------------------------
# section 5: classic dipole

def dipole_terms(sigma_a, sigma_s, g, eta, xi, ni, wi, xo, no, wo):
    sigma_sp = sigma_s * (1.0 - g)
    sigma_tp = sigma_a + sigma_sp
    alpha_p = sigma_sp / sigma_tp
    D = 1.0 / (3.0 * sigma_tp)
    sigma_tr = dr.sqrt(sigma_a / D)
    A_J = jensen_a(eta)
    z_r = 1.0 / sigma_tp
    z_v = z_r * (1.0 + 4.0 * A_J / 3.0)
    r2 = dr.squared_norm(xo - xi)
    d_r = dr.sqrt(r2 + z_r * z_r)
    d_v = dr.sqrt(r2 + z_v * z_v)
    k = alpha_p / (4.0 * PI * PI)

    def term(z, d):
        return k * z * (sigma_tr + 1.0 / d) * dr.exp(-sigma_tr * d) / (d * d)

    real = term(z_r, d_r)
    virt = term(z_v, d_v)
    sd = real + virt
    T12 = fresnel_T(dr.dot(ni, wi), eta)
    T21 = fresnel_T(dr.dot(no, wo), eta)
    s = T12 * T21 * sd
    return dict(sd=sd, s=s, R_d=sd * PI, real=real, virt=virt, d_r=d_r, d_v=d_v, T12=T12, T21=T21,
                z_r=z_r, z_v=z_v)


TERMS = {"directional": directional_terms, "dipole": dipole_terms}


def _inputs(q):
    def f(k):
        return Float64(np.ascontiguousarray(q[k], dtype=np.float64))

    def v(k):
        a = np.ascontiguousarray(np.asarray(q[k], dtype=np.float64).T)
        return Array3f64(a)
    return dict(sigma_a=f("sigma_a"), sigma_s=f("sigma_s"), g=f("g"), eta=f("eta"),
                xi=v("xi"), ni=v("ni"), wi=v("wi"), xo=v("xo"), no=v("no"), wo=v("wo"))


def _np(x):
    if isinstance(x, Bool):
        return np.array(x, dtype=bool)
    return np.array(x, dtype=np.float64)


def terms(model, q):
    args = _inputs(q)
    out = TERMS[model](**args)
    dr.eval(out)
    return {k: _np(v) for k, v in out.items()}


def evaluate(model, q, mode="fwd", keys=("sd", "s")):
    """Values and derivatives d/dsigma_a, d/dsigma_s of ``keys``; mode "fwd" or "rev".

    The AD graph is rebuilt for every propagation pass (cheap; kernels are cached by Dr.Jit)."""
    f = TERMS[model]
    out = {}
    if mode == "fwd":
        for p, name in (("sigma_a", "dsigma_a"), ("sigma_s", "dsigma_s")):
            args = _inputs(q)
            dr.enable_grad(args[p])
            res = f(**args)
            # ClearNone: keep the gradients of interior nodes (sd is an interior node of s)
            dr.forward(args[p], flags=dr.ADFlag.ClearNone)
            for k in keys:
                out.setdefault(k, _np(dr.detach(res[k])))
                out[f"d{k}_{name}"] = _np(dr.grad(res[k]))
    elif mode == "rev":
        for k in keys:
            args = _inputs(q)
            dr.enable_grad(args["sigma_a"], args["sigma_s"])
            res = f(**args)
            out[k] = _np(dr.detach(res[k]))
            dr.backward(res[k])
            out[f"d{k}_dsigma_a"] = _np(dr.grad(args["sigma_a"]))
            out[f"d{k}_dsigma_s"] = _np(dr.grad(args["sigma_s"]))
    else:
        raise ValueError(mode)
    return out
