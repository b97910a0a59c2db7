"""pytest of the image-integral cross-check (no Rust needed): the speed variant of S_d against the
reference models, and every image variant against the others on a small synthetic sample set."""

import math

import numpy as np
import pytest

from sssfit_xc import compare_bssrdf, compare_images, export_io, gen_queries, image_drjit, image_jax, sd_soa
from sssfit_xc import models_jax as J
from sssfit_xc.queries import OUTPUT_FIELDS, records_to_arrays


@pytest.fixture(scope="module")
def small():
    records, labels = gen_queries.generate(seed=5, scale=0.15)
    return records_to_arrays(records), labels


def _soa_jax(model, q):
    import jax
    import jax.numpy as jnp
    o = sd_soa.ops("jax")
    v3 = {k: tuple(jnp.asarray(q[k][:, i]) for i in range(3)) for k in ("xi", "ni", "wi", "xo", "no")}

    def sd(sa, ss):
        c = sd_soa.coefficients(o, model, sa, ss, jnp.asarray(q["g"]), jnp.asarray(q["eta"]))
        return sd_soa.SD[model](o, c, v3["xi"], v3["ni"], v3["wi"], v3["xo"], v3["no"])

    sa, ss = jnp.asarray(q["sigma_a"]), jnp.asarray(q["sigma_s"])
    one, zero = jnp.ones_like(sa), jnp.zeros_like(sa)
    v, da = jax.jvp(sd, (sa, ss), (one, zero))
    _, ds = jax.jvp(sd, (sa, ss), (zero, one))
    return {"sd": np.asarray(v), "dsd_dsigma_a": np.asarray(da), "dsd_dsigma_s": np.asarray(ds)}


def _soa_dual(model, q):
    from drjit.llvm.ad import Float64
    o = sd_soa.ops("dual")
    f = lambda k: Float64(np.ascontiguousarray(q[k]))  # noqa: E731
    v3 = {k: tuple(Float64(np.ascontiguousarray(q[k][:, i])) for i in range(3))
          for k in ("xi", "ni", "wi", "xo", "no")}
    sa = sd_soa.Dual(f("sigma_a"), 1.0, 0.0)
    ss = sd_soa.Dual(f("sigma_s"), 0.0, 1.0)
    c = sd_soa.coefficients(o, model, sa, ss, f("g"), f("eta"))
    sd = sd_soa.SD[model](o, c, v3["xi"], v3["ni"], v3["wi"], v3["xo"], v3["no"])
    return {"sd": np.array(sd.v), "dsd_dsigma_a": np.array(sd.a), "dsd_dsigma_s": np.array(sd.s)}


@pytest.mark.parametrize("model", ["directional", "dipole"])
@pytest.mark.parametrize("impl", ["jax", "dual"])
def test_soa_sd_matches_the_reference_model(small, model, impl):
    """sd_soa (the speed variant) agrees with models_jax on the query set, including r = 0, antipodes
    and the clamp (exact zeros there)."""
    q, labels = small
    ref = J.evaluate(model, q, "fwd", keys=("sd",))
    got = (_soa_jax if impl == "jax" else _soa_dual)(model, q)
    F, t = compare_bssrdf.scales(model, q)
    fields = ("sd", "dsd_dsigma_a", "dsd_dsigma_s")
    cmp = compare_bssrdf.compare_pair(got, ref, F, fields)
    worst = {k: float(np.max(cmp[k]["ratio"])) for k in fields}
    assert all(w <= 1.0 for w in worst.values()), worst
    zero = np.array(t["clamped"], dtype=bool)
    if model == "directional":
        zero |= np.asarray(t["antipode"], dtype=bool)
        groups = {lab["group"] for lab, z in zip(labels, zero) if z}
        assert {"antipode", "clamp"} <= groups
    for k in fields:
        assert np.all(got[k][zero] == 0.0), k
    assert set(fields) <= set(OUTPUT_FIELDS)


def _synthetic_export(model, n_px=24, per=40, seed=2):
    """A small export-like sample set on a sphere of radius 5 mm lit from +z, viewed at 45 degrees."""
    rng = np.random.default_rng(seed)
    R, eta = 5.0, 1.33
    wl = np.array([0.0, 0.0, 1.0])
    wo = np.array([0.0, -math.sqrt(0.5), math.sqrt(0.5)])
    no = rng.normal(size=(n_px, 3))
    no /= np.linalg.norm(no, axis=1, keepdims=True)
    no[:, 2] = np.abs(no[:, 2]) * np.sign(no @ wo + 1e-9)  # keep them visible-ish
    no /= np.linalg.norm(no, axis=1, keepdims=True)
    counts = rng.integers(per // 2, per, size=n_px)
    ni = rng.normal(size=(int(counts.sum()), 3))
    ni[:, 2] = np.abs(ni[:, 2]) + 0.05                     # on the lit cap
    ni /= np.linalg.norm(ni, axis=1, keepdims=True)
    first = np.concatenate([[0], np.cumsum(counts)[:-1]])
    cos_o = np.clip(no @ wo, 0.02, 1.0)
    t21 = np.asarray(J.fresnel_T(cos_o, eta))
    return dict(meta={}, index=np.arange(n_px), xo=R * no, no=no, wo=np.repeat(wo[None], n_px, 0), t21=t21,
                first=first, count=counts, xi=R * ni, ni=ni, weight=rng.uniform(0.1, 1.0, size=len(ni)),
                pixel=np.repeat(np.arange(n_px, dtype=np.int32), counts), wi=wl, rust=None,
                sigma_a=0.02, sigma_s=0.8, g=0.0, eta=eta, model=model)


@pytest.mark.parametrize("model", ["directional", "dipole"])
def test_image_variants_agree(model):
    ex = _synthetic_export(model)
    F, _ = compare_images.pixel_scales(ex, model)
    sa, ss = ex["sigma_a"], ex["sigma_s"]
    jr = image_jax.JaxImage(ex, impl="ref")
    ref = np.stack(jr.value_and_jacobian(sa, ss, "fwd"), axis=1)
    assert np.all(ref[:, 0] > 0)
    others = {"jax jacrev": jr.value_and_jacobian(sa, ss, "rev"),
              "jax padded jacfwd": jr.value_and_jacobian(sa, ss, "fwd", "padded")}
    js = image_jax.JaxImage(ex, impl="soa")
    others["soa jacfwd"] = js.value_and_jacobian(sa, ss, "fwd")
    others["soa jacrev"] = js.value_and_jacobian(sa, ss, "rev")
    dj = image_drjit.DrjitImage(ex)
    for v in image_drjit.VARIANTS:
        others[f"drjit {v}"] = dj.run(v, sa, ss)
    # direct sum over the reference model's per-sample values
    q = export_io.sample_queries(ex)
    per = J.evaluate(model, q, "fwd", keys=("sd",))
    direct = np.zeros((len(ex["t21"]), 3))
    for j, k in enumerate(("sd", "dsd_dsigma_a", "dsd_dsigma_s")):
        np.add.at(direct[:, j], ex["pixel"], ex["weight"] * per[k])
    others["direct"] = tuple((direct * ex["t21"][:, None]).T)
    for name, r in others.items():
        c = compare_images.compare(ref, np.stack(r, axis=1), F)
        assert all(x[2] == 0 for x in c), (name, c)
    # and a 1e-8 relative error is rejected
    bad = ref.copy()
    bad[:, 0] *= 1 + 1e-8
    assert compare_images.compare(ref, bad, F)[0][2] == len(ref)


def test_padded_layout_repeats_the_first_sample():
    ex = _synthetic_export("dipole", n_px=3, per=6)
    pd = export_io.padded(ex, multiple=8)
    assert pd["k"] == 8 and pd["weight"].shape == (3, 8)
    for p in range(3):
        n = ex["count"][p]
        assert np.array_equal(pd["weight"][p, :n], ex["weight"][ex["first"][p]:ex["first"][p] + n])
        assert np.all(pd["weight"][p, n:] == 0)
        assert np.all(pd["xi"][p, n:] == ex["xi"][ex["first"][p]])
