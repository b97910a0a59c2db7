"""sssfit.jax.predict: gradients checked against finite differences (check_grads), exact Jacobians
under jacfwd and jacrev, jit, vmap, and the float32 mode."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

jax = pytest.importorskip("jax")
jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
from jax.test_util import check_grads  # noqa: E402

import sssfit  # noqa: E402
import sssfit.jax as sjax  # noqa: E402


@pytest.fixture(scope="module")
def forward(small_scene: sssfit.Scene) -> sssfit.ForwardModel:
    return sssfit.ForwardModel(small_scene, "directional", (0.01, 0.3))


def test_values_are_the_cores(forward: sssfit.ForwardModel) -> None:
    image = sjax.predict(0.012, 0.35, forward)
    assert image.dtype == jnp.float64 and image.shape == forward.shape
    np.testing.assert_array_equal(np.asarray(image), forward.image(0.012, 0.35))


@pytest.mark.parametrize("model", ["directional", "dipole", "path"])
def test_check_grads_forward_and_reverse(small_scene: sssfit.Scene, model: str) -> None:
    forward = sssfit.ForwardModel(small_scene, model, (0.01, 0.3), spp=16, batches=2)
    # Steps of 1e-6 relative to the coefficients: the central differences' truncation error is then
    # far below check_grads' tolerance, their rounding error too.
    check_grads(lambda a, s: sjax.predict(a, s, forward), (0.012, 0.35), order=1, modes=("fwd", "rev"), eps=1e-6)
    # And through a parameterisation of one's own: log coefficients, an exposure.
    check_grads(
        lambda p: p[2] * sjax.predict(jnp.exp(p[0]), jnp.exp(p[1]), forward),
        (jnp.array([np.log(0.012), np.log(0.35), 1.7]),),
        order=1,
        modes=("fwd", "rev"),
        eps=1e-6,
    )


def test_jacfwd_and_jacrev_are_the_exact_jacobian(forward: sssfit.ForwardModel) -> None:
    f = lambda x: sjax.predict(x[0], x[1], forward)  # noqa: E731
    x = jnp.array([0.012, 0.35])
    _, jacobian = forward.image_and_jacobian(0.012, 0.35)
    expected = jacobian  # (h, w, 2), the layout of jacfwd
    np.testing.assert_array_equal(np.asarray(jax.jacfwd(f)(x)), expected)
    np.testing.assert_array_equal(np.asarray(jax.jacrev(f)(x)), expected)


def test_jit_and_grad(forward: sssfit.ForwardModel) -> None:
    observed = forward.image(0.02, 0.5)

    def loss(a, s):
        return 0.5 * jnp.sum((sjax.predict(a, s, forward) - observed) ** 2)

    grad = jax.jit(jax.grad(loss, argnums=(0, 1)))
    g = grad(0.012, 0.35)
    # The gradient of the least-squares loss is J^T r, from the core's Jacobian.
    value, jacobian = forward.image_and_jacobian(0.012, 0.35)
    r = value - observed
    np.testing.assert_allclose([float(g[0]), float(g[1])], [np.sum(jacobian[..., 0] * r), np.sum(jacobian[..., 1] * r)], rtol=1e-13)
    assert float(jax.jit(loss)(0.02, 0.5)) == 0.0


def test_vmap(forward: sssfit.ForwardModel) -> None:
    a = jnp.array([0.005, 0.01, 0.02])
    images = jax.vmap(lambda x: sjax.predict(x, 0.3, forward))(a)
    np.testing.assert_array_equal(np.asarray(images), forward.image(np.asarray(a), 0.3))
    both = jax.vmap(lambda x, y: sjax.predict(x, y, forward))(a, jnp.array([0.2, 0.3, 0.4]))
    np.testing.assert_array_equal(np.asarray(both), forward.image(np.asarray(a), np.array([0.2, 0.3, 0.4])))
    # vmap of a gradient, and jit of the whole.
    loss = lambda x: jnp.sum(sjax.predict(x, 0.3, forward))  # noqa: E731
    grads = jax.jit(jax.vmap(jax.grad(loss)))(a)
    _, jacobians = forward.image_and_jacobian(np.asarray(a), 0.3)
    np.testing.assert_allclose(np.asarray(grads), jacobians[..., 0].sum(axis=(-2, -1)), rtol=1e-13)
    # Arrays broadcast without vmap too.
    assert sjax.predict(a[:, None], jnp.array([0.2, 0.3]), forward).shape == (3, 2) + forward.shape


def test_bad_coefficients_are_a_value_error(forward: sssfit.ForwardModel) -> None:
    with pytest.raises(ValueError, match="sigma_a = -0.5 is out of range"):
        sjax.predict(-0.5, 0.3, forward)
    with pytest.raises(TypeError, match="sssfit.ForwardModel"):
        sjax.predict(0.01, 0.3, "directional")


def test_float32_without_x64(small_scene: sssfit.Scene) -> None:
    # A fresh interpreter with JAX's default (x64 off): float32 values, the core's rounded once.
    code = """
import numpy as np, jax, jax.numpy as jnp, sssfit, sssfit.jax as sjax
assert not jax.config.jax_enable_x64
scene = sssfit.Scene.from_toml('''[sphere]\nradius = 5.0\n[camera]\nwidth = 24\nheight = 24\n''')
fm = sssfit.ForwardModel(scene, "directional", (0.01, 0.3))
image = sjax.predict(0.012, 0.35, fm)
g = jax.grad(lambda a: jnp.sum(sjax.predict(a, 0.35, fm)))(0.012)
assert image.dtype == jnp.float32 and g.dtype == jnp.float32, (image.dtype, g.dtype)
a, s = np.float32(0.012), np.float32(0.35)  # the float32 inputs
np.testing.assert_array_equal(np.asarray(image), fm.image(a, s).astype(np.float32))
exact = fm.image_and_jacobian(a, s)[1][..., 0].sum()
assert abs(float(g) / exact - 1) < 1e-5, (float(g), exact)
print("ok")
"""
    env = {k: v for k, v in os.environ.items() if k != "JAX_ENABLE_X64"}
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert done.returncode == 0 and done.stdout.strip() == "ok", done.stderr
