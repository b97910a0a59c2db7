"""Directional dipole (Frisvad et al. 2014) and classic dipole (Jensen et al. 2001) in JAX, float64.

Written from shared/docs/bssrdf-model.md only (sections 1-5 and 8); it does not look at the Rust code.
Everything is vectorised over query points: scalars have shape (N,), vectors shape (N, 3).  The
per-query functions are also valid for a single query (scalars of shape (), vectors (3,)), which is how
the derivatives are taken: ``vmap(jacfwd(f))`` and ``vmap(jacrev(f))`` over the queries.

Conventions (section 1): normals outward and unit; ``wi`` points from x_i toward the light and ``wo``
from x_o toward the camera; eta = n_inside / n_outside; lengths in mm, sigmas in 1/mm.

Degenerate cases (section 4.4, pitfalls 8.1-8.5):
* r = |x_o - x_i| == 0 exactly: n_i* = n_i (the paper's rule; S_d is finite there).
* antipode, i.e. n_i parallel to x = x_o - x_i with r > 0, tested as |n_i x x^| <= ANTIPODE_SIN
  (a sine of 1e-12; floating-point antipodes are never exactly parallel): S_d = 0, derivatives 0.
* the cos_beta radicand r^2 - (x.w12)^2 is clamped at 0.
* S_d = max(S_d, 0): where the difference is <= 0 the result and its derivatives are exactly 0.
Branches are written with the "double where" trick so that untaken branches never produce inf/NaN that
would poison the derivatives.

Moment-fit branches: the "eta > 1" fit for x > 1 and the "eta < 1" fit for x < 1; at x == 1 exactly the
choice is set by sssfit_xc.config (default "reference", as the authors' reference code: 2C1 takes the
"eta < 1" fit and 3C2 the "eta > 1" fit).  It matters only at eta == 1 exactly.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from . import config

jax.config.update("jax_enable_x64", True)

ANTIPODE_SIN = 1e-12
PI = math.pi


# ----------------------------------------------------------------------------------------------
# small vector helpers (last axis is the 3-vector axis)

def _dot(a, b):
    return jnp.sum(a * b, axis=-1)


def _cross(a, b):
    return jnp.cross(a, b)


def _sel(mask, a, b):
    """where() that broadcasts a scalar mask over a trailing 3-vector axis when needed."""
    mask = jnp.asarray(mask)
    a = jnp.asarray(a)
    b = jnp.asarray(b)
    if max(a.ndim, b.ndim) > mask.ndim:
        mask = mask[..., None]
    return jnp.where(mask, a, b)


# ----------------------------------------------------------------------------------------------
# section 2: Fresnel (unpolarized), external incidence n1 = 1, n2 = eta

def fresnel_R(cos_i, eta):
    """F_r for light from outside (index 1) hitting a medium of index eta; cos_i >= 0."""
    c = jnp.asarray(cos_i, dtype=jnp.float64)
    sin2_t = (1.0 - c * c) / (eta * eta)
    tir = sin2_t >= 1.0
    c2 = jnp.sqrt(jnp.where(tir, 0.0, 1.0 - sin2_t))
    den_s = c + eta * c2
    den_p = eta * c + c2
    bad = tir | (den_s <= 0.0) | (den_p <= 0.0)
    rs = (c - eta * c2) / jnp.where(bad, 1.0, den_s)
    rp = (eta * c - c2) / jnp.where(bad, 1.0, den_p)
    return jnp.where(bad, 1.0, 0.5 * (rs * rs + rp * rp))


def fresnel_T(cos_i, eta):
    return 1.0 - fresnel_R(cos_i, eta)


# ----------------------------------------------------------------------------------------------
# section 3: moments and boundary constants (polynomial fits)

def two_c1(x):
    x = jnp.asarray(x, dtype=jnp.float64)
    lo = 0.919317 - 3.4793 * x + 6.75335 * x**2 - 7.80989 * x**3 + 4.98554 * x**4 - 1.36881 * x**5
    hi = -9.23372 + 22.2272 * x - 20.9292 * x**2 + 10.2291 * x**3 - 2.54396 * x**4 + 0.254913 * x**5
    high = (x >= 1.0) if config.c1_high_at_one() else (x > 1.0)
    return jnp.where(high, hi, lo)


def three_c2(x):
    x = jnp.asarray(x, dtype=jnp.float64)
    lo = 0.828421 - 2.62051 * x + 3.36231 * x**2 - 1.95284 * x**3 + 0.236494 * x**4 + 0.145787 * x**5
    xs = jnp.where(x > 0.0, x, 1.0)
    hi = (-1641.1 + 135.926 / xs**3 - 656.175 / xs**2 + 1376.53 / xs
          + 1213.67 * xs - 568.556 * xs**2 + 164.798 * xs**3 - 27.0181 * xs**4 + 1.91826 * xs**5)
    high = (x >= 1.0) if config.c2_high_at_one() else (x > 1.0)
    return jnp.where(high, hi, lo)


def boundary_constants(eta):
    """C_phi(eta), C_phi(1/eta), C_E(eta), A (moment form) -- section 3."""
    eta = jnp.asarray(eta, dtype=jnp.float64)
    c_phi = (1.0 - two_c1(eta)) / 4.0
    c_phi_inv = (1.0 - two_c1(1.0 / eta)) / 4.0
    c_e = (1.0 - three_c2(eta)) / 2.0
    a = (1.0 - c_e) / (2.0 * c_phi)
    return c_phi, c_phi_inv, c_e, a


def jensen_fdr(eta):
    """Jensen 2001 internal diffuse reflectance fit (3 digits)."""
    eta = jnp.asarray(eta, dtype=jnp.float64)
    return -1.440 / (eta * eta) + 0.710 / eta + 0.668 + 0.0636 * eta


def jensen_a(eta):
    f = jensen_fdr(eta)
    return (1.0 + f) / (1.0 - f)


# ----------------------------------------------------------------------------------------------
# section 4: directional dipole

def _sp_d(x, w, r, no, sigma_tr, D, c_phi, c_e, norm):
    """S'_d(x, w, r) of section 4.3; r > 0 is guaranteed by the caller."""
    s_r = sigma_tr * r
    one = 1.0 + s_r
    xw = _dot(x, w)
    r2 = r * r
    pref = norm * jnp.exp(-s_r) / (r2 * r)
    t_phi = r2 / D + 3.0 * one * xw
    t_e = 3.0 * D * one * _dot(w, no) - (one + (3.0 * D / r2) * (3.0 * one + s_r * s_r) * xw) * _dot(x, no)
    return pref * (c_phi * t_phi - c_e * t_e)


def _sp_d_monomials(x, w, r, no, sigma_tr, D, c_phi, c_e, norm):
    """The five signed monomials whose sum is S'_d (used only for error scales, see compare_bssrdf)."""
    s_r = sigma_tr * r
    one = 1.0 + s_r
    xw = _dot(x, w)
    r2 = r * r
    pref = norm * jnp.exp(-s_r) / (r2 * r)
    return [pref * c_phi * r2 / D,
            pref * c_phi * 3.0 * one * xw,
            -pref * c_e * 3.0 * D * one * _dot(w, no),
            pref * c_e * one * _dot(x, no),
            pref * c_e * (3.0 * D / r2) * (3.0 * one + s_r * s_r) * xw * _dot(x, no)]


def directional_terms(sigma_a, sigma_s, g, eta, xi, ni, wi, xo, no, wo):
    """All intermediate quantities of the directional dipole (dict of arrays)."""
    sigma_a = jnp.asarray(sigma_a, dtype=jnp.float64)
    sigma_s = jnp.asarray(sigma_s, dtype=jnp.float64)
    sigma_sp = sigma_s * (1.0 - g)
    sigma_tp = sigma_a + sigma_sp
    sigma_t = sigma_a + sigma_s                 # unreduced, for the back-lit d_r (section 4.4 step 5)
    alpha_p = sigma_sp / sigma_tp
    D = 1.0 / (3.0 * sigma_tp)
    sigma_tr = jnp.sqrt(sigma_a / D)
    de = 2.131 * D / jnp.sqrt(alpha_p)
    c_phi, c_phi_inv, c_e, A = boundary_constants(eta)
    norm = 1.0 / (4.0 * c_phi_inv) / (4.0 * PI * PI)

    # Fresnel at both ends (external angles)
    cos_i = _dot(ni, wi)
    cos_o = _dot(no, wo)
    T12 = fresnel_T(cos_i, eta)
    T21 = fresnel_T(cos_o, eta)

    # refracted real-source direction
    w12 = -(1.0 / eta)[..., None] * wi - ni * (
        jnp.sqrt(1.0 - (1.0 - cos_i * cos_i) / (eta * eta)) - cos_i / eta)[..., None]

    x = xo - xi
    r2 = _dot(x, x)
    r = jnp.sqrt(r2)
    r_zero = r2 == 0.0
    cr = _cross(ni, x)
    antipode = (~r_zero) & (_dot(cr, cr) <= (ANTIPODE_SIN * ANTIPODE_SIN) * r2)
    degenerate = r_zero | antipode

    # modified tangent-plane normal: projection form n_i - (n_i.x^) x^, normalised
    r_safe = jnp.where(r_zero, 1.0, r)
    xh = x / r_safe[..., None]
    p = ni - _dot(ni, xh)[..., None] * xh
    pn = jnp.sqrt(_dot(p, p))
    pn_safe = jnp.where(degenerate, 1.0, pn)
    ni_star = _sel(r_zero, ni, p / pn_safe[..., None])

    # virtual source
    zb = 2.0 * A * de
    xv = xi + zb[..., None] * ni_star
    xov = xo - xv
    d_v = jnp.sqrt(_dot(xov, xov))
    w_v = w12 - 2.0 * _dot(w12, ni_star)[..., None] * ni_star

    # real-source distance
    mu0 = -_dot(no, w12)
    front = mu0 > 0.0
    xw = _dot(x, w12)
    num = jnp.maximum(r2 - xw * xw, 0.0)       # geometry only
    cos_beta = -jnp.sqrt(num) / jnp.sqrt(r2 + de * de)
    Dmu = D * jnp.where(front, mu0, 1.0)
    rad_front = r2 + Dmu * (Dmu - 2.0 * de * cos_beta)
    rad_front = jnp.where(front, rad_front, 1.0)
    d_front = jnp.sqrt(rad_front)
    d_back = jnp.sqrt(r2 + (1.0 / (3.0 * sigma_t)) ** 2)
    d_r = jnp.where(front, d_front, d_back)

    real = _sp_d(x, w12, d_r, no, sigma_tr, D, c_phi, c_e, norm)
    virt = _sp_d(xov, w_v, d_v, no, sigma_tr, D, c_phi, c_e, norm)
    diff = real - virt
    mono = (_sp_d_monomials(x, w12, d_r, no, sigma_tr, D, c_phi, c_e, norm)
            + [-m for m in _sp_d_monomials(xov, w_v, d_v, no, sigma_tr, D, c_phi, c_e, norm)])
    active = (~antipode) & (diff > 0.0)
    sd = jnp.where(active, diff, 0.0)
    s = T12 * sd * T21
    return dict(sd=sd, s=s, diff=diff, real=real, virt=virt, d_r=d_r, d_v=d_v, T12=T12, T21=T21,
                mu0=mu0, front=front, antipode=antipode, r_zero=r_zero, clamped=~active, r=r,
                D=D, sigma_tr=sigma_tr, alpha_p=alpha_p, de=de, zb=zb,
                **{f"m{k}": m for k, m in enumerate(mono)})


# ----------------------------------------------------------------------------------------------
# section 5: classic dipole, Jensen's 1/pi normalisation

def dipole_terms(sigma_a, sigma_s, g, eta, xi, ni, wi, xo, no, wo):
    sigma_a = jnp.asarray(sigma_a, dtype=jnp.float64)
    sigma_s = jnp.asarray(sigma_s, dtype=jnp.float64)
    sigma_sp = sigma_s * (1.0 - g)
    sigma_tp = sigma_a + sigma_sp
    alpha_p = sigma_sp / sigma_tp
    D = 1.0 / (3.0 * sigma_tp)
    sigma_tr = jnp.sqrt(3.0 * sigma_a * sigma_tp)
    A_J = jensen_a(eta)
    z_r = 1.0 / sigma_tp
    z_v = z_r + 4.0 * A_J * D
    x = xo - xi
    r2 = _dot(x, x)
    d_r = jnp.sqrt(r2 + z_r * z_r)
    d_v = jnp.sqrt(r2 + z_v * z_v)
    real = alpha_p / (4.0 * PI) * z_r * (1.0 + sigma_tr * d_r) * jnp.exp(-sigma_tr * d_r) / d_r**3
    virt = alpha_p / (4.0 * PI) * z_v * (1.0 + sigma_tr * d_v) * jnp.exp(-sigma_tr * d_v) / d_v**3
    R_d = real + virt
    T12 = fresnel_T(_dot(ni, wi), eta)
    T21 = fresnel_T(_dot(no, wo), eta)
    sd = R_d / PI
    s = T12 * sd * T21
    # "real"/"virt" are the two (positive) R_d terms divided by pi, so real + virt = sd
    return dict(sd=sd, s=s, R_d=R_d, real=real / PI, virt=virt / PI, d_r=d_r, d_v=d_v, T12=T12,
                T21=T21, z_r=z_r, z_v=z_v, A_J=A_J, sigma_tr=sigma_tr, alpha_p=alpha_p,
                clamped=jnp.zeros_like(sd, dtype=bool), r=jnp.sqrt(r2), m0=real / PI, m1=virt / PI)


TERMS = {"directional": directional_terms, "dipole": dipole_terms}
# keys of the signed monomials whose sum is sd (the sums of their magnitudes set the error floor)
MONOMIALS = {"directional": tuple(f"m{k}" for k in range(10)), "dipole": ("m0", "m1")}
FIELDS = ("sigma_a", "sigma_s", "g", "eta", "xi", "ni", "wi", "xo", "no", "wo")


def _padded_size(n):
    """Inputs are padded to a few sizes so that XLA compiles each function only a few times."""
    return max(16, 1 << max(0, int(n - 1).bit_length()))


def _args(q):
    """(padded jnp arguments, n): the query arrays padded by repeating the first query."""
    n = len(q["sigma_a"])
    m = _padded_size(n)
    out = []
    for k in FIELDS:
        a = np.asarray(q[k], dtype=np.float64)
        if m > n:
            a = np.concatenate([a, np.repeat(a[:1], m - n, axis=0)])
        out.append(jnp.asarray(a))
    return tuple(out), n


_JIT_TERMS = {}
_CACHE = {}


def _reset():
    """(Re)build the jitted functions; fresh wrappers so that a changed config is traced anew."""
    _CACHE.clear()
    for k in TERMS:
        _JIT_TERMS[k] = jax.jit(lambda *a, _k=k: TERMS[_k](*a))


_reset()
config.on_change(_reset)


def terms(model, q):
    """Evaluate all intermediate terms for a query dict of numpy arrays; returns numpy arrays."""
    args, n = _args(q)
    out = _JIT_TERMS[model](*args)
    return {k: np.asarray(v)[:n] for k, v in out.items()}


# ----------------------------------------------------------------------------------------------
# derivatives: forward (jacfwd) and reverse (jacrev) mode, per query via vmap

def _scalar_fn(model, keys=("sd", "s")):
    f = TERMS[model]

    def fn(sa, ss, g, eta, xi, ni, wi, xo, no, wo):
        t = f(sa, ss, g, eta, xi, ni, wi, xo, no, wo)
        return jnp.stack([t[k] for k in keys])
    return fn


def _compiled(model, mode, keys=("sd", "s")):
    key = (model, mode, keys)
    if key not in _CACHE:
        fn = _scalar_fn(model, keys)   # a fresh closure each time, so a config change is traced anew
        jac = {"fwd": jax.jacfwd, "rev": jax.jacrev}[mode](fn, argnums=(0, 1))

        def both(*a):
            return fn(*a), jac(*a)
        _CACHE[key] = jax.jit(jax.vmap(both))
    return _CACHE[key]


def evaluate(model, q, mode="fwd", keys=("sd", "s")):
    """Values and d/dsigma_a, d/dsigma_s of the quantities ``keys``.

    Returns a dict with, for each key k: k, d{k}_dsigma_a, d{k}_dsigma_s (numpy arrays).
    mode: "fwd" (jax.jacfwd) or "rev" (jax.jacrev).
    """
    args, n = _args(q)
    vals, (da, ds) = _compiled(model, mode, tuple(keys))(*args)
    vals, da, ds = np.asarray(vals)[:n], np.asarray(da)[:n], np.asarray(ds)[:n]
    out = {}
    for j, k in enumerate(keys):
        out[k] = vals[:, j]
        out[f"d{k}_dsigma_a"] = da[:, j]
        out[f"d{k}_dsigma_s"] = ds[:, j]
    return out
