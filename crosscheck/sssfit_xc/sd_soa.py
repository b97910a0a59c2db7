"""S_d of both models written once over an array namespace, in structure-of-arrays form: the speed variant.

The reference models of ``models_jax`` and ``models_drjit`` are written for clarity and keep 3-vectors
as (N, 3) arrays (JAX) or ``Array3f64``; XLA's CPU code for reductions over a trailing axis of length 3
is several times slower than plain element-wise code (measured: a dot product over (N, 3) is 6x slower
than over three (N,) arrays), which would make a speed comparison meaningless.  This module evaluates
the same S_d (bssrdf-model.md sections 4 and 5, the same degenerate-case rules: r = 0 -> n_i* = n_i,
antipode -> 0, the cos_beta radicand clamped at 0, S_d clamped at 0) with every vector a tuple of three
arrays, and only on what S_d needs.  It is checked against the reference models and Rust in
``compare_images`` like every other variant.

``ops`` is one of:

* ``JAX``: jax.numpy; derivatives by JAX's AD around it;
* ``DRJIT``: drjit (plain or AD arrays; derivatives by Dr.Jit's AD around it);
* ``DUAL``: drjit arrays with hand-written forward-mode dual numbers ``Dual(value, d/dsigma_a,
  d/dsigma_s)`` for everything that depends on the coefficients; geometry stays plain.

The coefficient-dependent constants are computed once, on the host for ``DUAL`` (Python floats, which
Dr.Jit turns into literals of the kernel).  Untaken branches are guarded (their inputs are replaced by
safe values) so that no inf or NaN reaches a derivative.  Dr.Jit arrays do not defer to the reflected
operators of another type, so a ``Dual`` is always the left operand where it meets an array.
"""

from __future__ import annotations

import math

from . import config
from . import models_jax as J

PI = math.pi
ANTIPODE_SIN = 1e-12


# ----------------------------------------------------------------------------------------------
# namespaces

class _Jax:
    name = "jax"

    def __init__(self):
        import jax.numpy as jnp
        self.np = jnp
        self.sqrt, self.exp, self.select, self.maximum = jnp.sqrt, jnp.exp, jnp.where, jnp.maximum

    @staticmethod
    def value(x):
        return x

    @staticmethod
    def recip(x):
        return 1.0 / x

    @staticmethod
    def eta_constants(eta):
        return tuple(J.boundary_constants(eta)) + (J.jensen_a(eta),)


class _Drjit:
    name = "drjit"

    def __init__(self):
        import drjit as dr
        self.sqrt, self.exp, self.select, self.maximum = dr.sqrt, dr.exp, dr.select, dr.maximum

    @staticmethod
    def value(x):
        return x

    @staticmethod
    def recip(x):
        return x.recip() if isinstance(x, Dual) else 1.0 / x

    @staticmethod
    def eta_constants(eta):
        from . import models_drjit as M
        return tuple(M.boundary_constants(eta)) + (M.jensen_a(eta),)


class Dual:
    """v + a e_1 + s e_2: a value and its derivatives with respect to (sigma_a, sigma_s).

    Components are Python floats (host constants) or Dr.Jit arrays."""

    __slots__ = ("v", "a", "s")

    def __init__(self, v, a=0.0, s=0.0):
        self.v, self.a, self.s = v, a, s

    def __add__(self, o):
        if isinstance(o, Dual):
            return Dual(self.v + o.v, self.a + o.a, self.s + o.s)
        return Dual(self.v + o, self.a, self.s)

    __radd__ = __add__

    def __sub__(self, o):
        if isinstance(o, Dual):
            return Dual(self.v - o.v, self.a - o.a, self.s - o.s)
        return Dual(self.v - o, self.a, self.s)

    def __rsub__(self, o):
        return Dual(o - self.v, -self.a, -self.s)

    def __neg__(self):
        return Dual(-self.v, -self.a, -self.s)

    def __mul__(self, o):
        if isinstance(o, Dual):
            return Dual(self.v * o.v, self.a * o.v + self.v * o.a, self.s * o.v + self.v * o.s)
        return Dual(self.v * o, self.a * o, self.s * o)

    __rmul__ = __mul__

    def recip(self):
        r = 1.0 / self.v
        m = -r * r
        return Dual(r, self.a * m, self.s * m)

    def __truediv__(self, o):
        if isinstance(o, Dual):
            return self * o.recip()
        return self * (1.0 / o)

    def __rtruediv__(self, o):
        return self.recip() * o


class _Dual(_Drjit):
    name = "dual"

    def __init__(self):
        import drjit as dr
        self._dr = dr
        self.maximum = dr.maximum   # on geometry only
        # (instance attributes of _Drjit would shadow the methods below)

    def sqrt(self, x):
        if isinstance(x, Dual):
            q = self._dr.sqrt(x.v)
            h = 0.5 / q
            return Dual(q, x.a * h, x.s * h)
        return self._dr.sqrt(x)

    def exp(self, x):
        if isinstance(x, Dual):
            e = self._dr.exp(x.v)
            return Dual(e, x.a * e, x.s * e)
        return self._dr.exp(x)

    def select(self, m, x, y):
        sel = self._dr.select
        if isinstance(x, Dual) or isinstance(y, Dual):
            x = x if isinstance(x, Dual) else Dual(x)
            y = y if isinstance(y, Dual) else Dual(y)
            return Dual(sel(m, x.v, y.v), sel(m, x.a, y.a), sel(m, x.s, y.s))
        return sel(m, x, y)

    @staticmethod
    def value(x):
        return x.v if isinstance(x, Dual) else x


_NS = {}


def ops(name):
    """The namespace "jax", "drjit" or "dual" (created on first use)."""
    if name not in _NS:
        _NS[name] = {"jax": _Jax, "drjit": _Drjit, "dual": _Dual}[name]()
    return _NS[name]


def seeded(sigma_a, sigma_s):
    """sigma_a, sigma_s as host duals seeded as variables 0 and 1 (for ``DUAL``)."""
    return Dual(float(sigma_a), 1.0, 0.0), Dual(float(sigma_s), 0.0, 1.0)


# ----------------------------------------------------------------------------------------------
# constants

def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


_CONST = {}


def _eta_constants(eta):
    """(C_phi, C_phi(1/eta), C_E, A, A_J) as floats, from models_jax, evaluated eagerly (also when called
    inside a JAX trace) and cached per eta and eta == 1 branch rule."""
    key = (float(eta), config.eta1_rule())
    if key not in _CONST:
        import jax
        with jax.ensure_compile_time_eval():
            _CONST[key] = tuple(float(v) for v in J.boundary_constants(float(eta))) + (
                float(J.jensen_a(float(eta))),)
    return _CONST[key]


def coefficients(o, model, sigma_a, sigma_s, g, eta):
    """The derived constants S_d needs (sections 1, 3, 4.2, 5).  The eta-only boundary constants come
    from models_jax as floats when eta is a float (then Dr.Jit sees literals), otherwise (one eta per
    query) from the namespace's own reference model: models_jax or models_drjit."""
    sigma_sp = sigma_s * (1.0 - g)
    sigma_tp = sigma_a + sigma_sp
    alpha_p = sigma_sp / sigma_tp
    D = 1.0 / (3.0 * sigma_tp)
    sigma_tr = o.sqrt(3.0 * sigma_a * sigma_tp)
    scalar_eta = isinstance(eta, (float, int))
    consts = _eta_constants(eta) if scalar_eta else o.eta_constants(eta)
    c = dict(eta=float(eta) if scalar_eta else eta, D=D, sigma_tr=sigma_tr)
    if model == "directional":
        c_phi, c_phi_inv, c_e, A, _ = consts
        de = 2.131 * D / o.sqrt(alpha_p)
        inv3st = 1.0 / (3.0 * (sigma_a + sigma_s))
        # (a Dual is kept on the left of an array: see the module docstring)
        c.update(de=de, de2=de * de, zb=de * (2.0 * A), d_back_sq=inv3st * inv3st, D2=D * D, Dde2=2.0 * D * de,
                 c_phi3=3.0 * c_phi, c_e=c_e, c_e_3d=D * (3.0 * c_e), c_phi_over_d=o.recip(D) * c_phi,
                 norm=1.0 / (4.0 * c_phi_inv) / (4.0 * PI * PI))
    elif model == "dipole":
        A_J = consts[4]
        z_r = 1.0 / sigma_tp
        z_v = z_r + D * (4.0 * A_J)
        c.update(z_r=z_r, z_v=z_v, z_r2=z_r * z_r, z_v2=z_v * z_v, k=alpha_p / (4.0 * PI * PI))
    else:
        raise ValueError(model)
    return c


# ----------------------------------------------------------------------------------------------
# S_d

def _sp_d(o, c, r2, xw, wn, xn):
    """S'_d(x, w, r) of section 4.3 from r^2, x.w, w.n_o, x.n_o, regrouped as
    pref exp(-s r)/r^3 [ (C_phi/D) r^2 + (1 + s r)(3 C_phi x.w + C_E x.n_o - 3 C_E D w.n_o)
                         + 3 C_E D (3 (1 + s r) + (s r)^2) (x.w)(x.n_o) / r^2 ]."""
    r = o.sqrt(r2)
    inv_r = 1.0 / r
    inv_r2 = inv_r * inv_r
    s_r = c["sigma_tr"] * r
    one = s_r + 1.0
    linear = c["c_e_3d"] * (-wn) + (xw * c["c_phi3"] + xn * c["c_e"])
    quad = c["c_e_3d"] * inv_r2 * (one * 3.0 + s_r * s_r) * (xw * xn)
    bracket = c["c_phi_over_d"] * r2 + one * linear + quad
    return o.exp(-s_r) * (inv_r2 * inv_r) * bracket * c["norm"]


def directional_sd(o, c, xi, ni, wi, xo, no):
    """S_d of the directional dipole; vectors are 3-tuples of arrays (wi may be a tuple of floats)."""
    inv_eta = 1.0 / c["eta"]
    cos_i = _dot(ni, wi)
    cos_t = o.sqrt(o.maximum(1.0 - inv_eta * inv_eta * (1.0 - cos_i * cos_i), 0.0))
    f = cos_t - cos_i * inv_eta
    w12 = tuple(-inv_eta * wi[k] - f * ni[k] for k in range(3))
    x = tuple(xo[k] - xi[k] for k in range(3))
    r2 = _dot(x, x)
    r_zero = r2 == 0.0
    cr = (ni[1] * x[2] - ni[2] * x[1], ni[2] * x[0] - ni[0] * x[2], ni[0] * x[1] - ni[1] * x[0])
    c2 = _dot(cr, cr)                                   # |n_i x x|^2 = r^2 sin^2
    antipode = ~r_zero & (c2 <= (ANTIPODE_SIN * ANTIPODE_SIN) * r2)
    degenerate = r_zero | antipode
    r2_safe = o.select(r_zero, 1.0, r2)
    t = _dot(ni, x) / r2_safe
    inv_p = o.sqrt(r2_safe / o.select(degenerate, 1.0, c2))  # 1 / |n_i - (n_i . x^) x^|
    ni_star = tuple(o.select(r_zero, ni[k], (ni[k] - t * x[k]) * inv_p) for k in range(3))
    # virtual source: x_o - x_v = x - zb n_i*, |x_o - x_v|^2 = r^2 + zb^2 (n_i* perpendicular to x)
    zb = c["zb"]
    wn_star = _dot(w12, ni_star)
    w_v = tuple(w12[k] - 2.0 * wn_star * ni_star[k] for k in range(3))
    xv_w = zb * (-_dot(ni_star, w_v)) + _dot(x, w_v)
    xv_n = zb * (-_dot(ni_star, no)) + _dot(x, no)
    d_v2 = zb * zb + r2
    # real source
    mu0 = -_dot(no, w12)
    front = mu0 > 0.0
    xw = _dot(x, w12)
    q = o.maximum(r2 - xw * xw, 0.0)
    q_pos = q > 0.0
    minus_cos_beta = o.select(q_pos, o.sqrt(o.recip(c["de2"] + r2) * o.select(q_pos, q, 1.0)), 0.0)
    d_front2 = c["D2"] * (mu0 * mu0) + c["Dde2"] * minus_cos_beta * mu0 + r2
    d_r2 = o.select(front, d_front2, c["d_back_sq"] + r2)
    real = _sp_d(o, c, d_r2, xw, -mu0, _dot(x, no))
    virt = _sp_d(o, c, d_v2, xv_w, _dot(w_v, no), xv_n)
    diff = real - virt
    active = ~antipode & (o.value(diff) > 0.0)
    return o.select(active, diff, 0.0)


def dipole_sd(o, c, xi, ni, wi, xo, no):
    """S_d = R_d(|x_o - x_i|) / pi of the classic dipole (Jensen's normalisation)."""
    x = tuple(xo[k] - xi[k] for k in range(3))
    r2 = _dot(x, x)
    s = c["sigma_tr"]

    def term(z, z2):
        d = o.sqrt(z2 + r2)
        inv_d = 1.0 / d
        sd_ = s * d
        return z * (sd_ + 1.0) * o.exp(-sd_) * (inv_d * inv_d * inv_d)

    return (term(c["z_r"], c["z_r2"]) + term(c["z_v"], c["z_v2"])) * c["k"]


SD = {"directional": directional_sd, "dipole": dipole_sd}
