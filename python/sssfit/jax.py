"""sssfit's forward model as a JAX function.

``predict(sigma_a, sigma_s, forward)`` is the image of ``forward`` (a :class:`sssfit.ForwardModel`) at
the coefficients ``(sigma_a, sigma_s)`` (mm^-1), as a ``jax.custom_jvp`` function whose primal and JVP
call the Rust core through ``jax.pure_callback``. It works under ``jit``, ``grad``, ``jacfwd``,
``jacrev`` and ``vmap``, and its tangent is the exact Jacobian of the image (the core's dual-number
pass), not a finite difference. The two coefficients broadcast together to a shape ``S``; the result
has the shape ``S + (height, width)``.

Precision: the core computes in float64 always. With ``jax_enable_x64`` on, inputs, outputs and
tangents are float64 and equal the core's values exactly; otherwise (JAX's default) they are float32,
the core's float64 results rounded once. A fit to better than about 1e-4 relative wants x64.

The forward model is fixed once built (the BSSRDF models' sample set, or the path model's recorded
paths, around its reference material), so that the image is a smooth function of the coefficients; to
follow an estimate, build a new ``ForwardModel`` around it (``forward.trusts(sigma_a, sigma_s)`` says
when), as ``sssfit.fit`` does between its phases and python/examples/jax_exposure_fit.py does.
"""

from __future__ import annotations

import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from . import ForwardModel

__all__ = ["predict"]


def _dtype() -> Any:
    """JAX's default float: float64 with x64 enabled, else float32."""
    return jnp.result_type(float)


def _host_image(forward: ForwardModel, dtype: Any, sigma_a: np.ndarray, sigma_s: np.ndarray) -> np.ndarray:
    """The callback of the primal: images of shape ``batch + (height, width)``."""
    image = forward.image(np.asarray(sigma_a, np.float64), np.asarray(sigma_s, np.float64))
    return np.asarray(image, dtype)


def _host_image_and_jacobian(
    forward: ForwardModel, dtype: Any, sigma_a: np.ndarray, sigma_s: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The callback of the JVP: images and Jacobians ``batch + (height, width, 2)``, one dual pass."""
    image, jacobian = forward.image_and_jacobian(
        np.asarray(sigma_a, np.float64), np.asarray(sigma_s, np.float64)
    )
    return np.asarray(image, dtype), np.asarray(jacobian, dtype)


@functools.partial(jax.custom_jvp, nondiff_argnums=(2,))
def _predict(sigma_a: jax.Array, sigma_s: jax.Array, forward: ForwardModel) -> jax.Array:
    dtype = sigma_a.dtype
    shape = jax.ShapeDtypeStruct(sigma_a.shape + tuple(forward.shape), dtype)
    return jax.pure_callback(
        functools.partial(_host_image, forward, dtype),
        shape,
        sigma_a,
        sigma_s,
        vmap_method="broadcast_all",
    )


@_predict.defjvp
def _predict_jvp(forward: ForwardModel, primals: tuple, tangents: tuple) -> tuple:
    sigma_a, sigma_s = primals
    t_a, t_s = tangents
    dtype = sigma_a.dtype
    h, w = forward.shape
    shapes = (
        jax.ShapeDtypeStruct(sigma_a.shape + (h, w), dtype),
        jax.ShapeDtypeStruct(sigma_a.shape + (h, w, 2), dtype),
    )
    image, jacobian = jax.pure_callback(
        functools.partial(_host_image_and_jacobian, forward, dtype),
        shapes,
        sigma_a,
        sigma_s,
        vmap_method="broadcast_all",
    )
    # The tangent is linear in (t_a, t_s) with the exact Jacobian as coefficients, so that JAX can
    # transpose it for reverse mode.
    tangent = jacobian[..., 0] * t_a[..., None, None] + jacobian[..., 1] * t_s[..., None, None]
    return image, tangent


def _check(forward: ForwardModel, sigma_a: jax.Array, sigma_s: jax.Array) -> None:
    """Raise the core's ValueError for invalid coefficients, when their values are known (outside
    ``jit``); inside ``jit`` the same error comes from the callback, wrapped by JAX."""
    if isinstance(sigma_a, jax.core.Tracer) or isinstance(sigma_s, jax.core.Tracer):
        return
    for a, s in zip(np.ravel(sigma_a), np.ravel(sigma_s)):
        forward.scene.material(float(a), float(s))


def predict(sigma_a: Any, sigma_s: Any, forward: ForwardModel) -> jax.Array:
    """The image of ``forward`` at ``(sigma_a, sigma_s)`` (mm^-1), differentiable in both.

    ``sigma_a`` and ``sigma_s`` broadcast together to a shape ``S``; the result has the shape
    ``S + forward.shape``, in float64 with ``jax_enable_x64`` and float32 otherwise.
    """
    if not isinstance(forward, ForwardModel):
        raise TypeError(f"forward must be an sssfit.ForwardModel, not {type(forward).__name__}")
    dtype = _dtype()
    sigma_a, sigma_s = jnp.broadcast_arrays(jnp.asarray(sigma_a, dtype), jnp.asarray(sigma_s, dtype))
    _check(forward, sigma_a, sigma_s)
    return _predict(sigma_a, sigma_s, forward)
