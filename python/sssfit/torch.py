"""sssfit's forward model as a PyTorch operator.

``predict(sigma_a, sigma_s, forward)`` is the image of ``forward`` (a :class:`sssfit.ForwardModel`) at
the coefficients ``(sigma_a, sigma_s)`` (mm^-1) as the custom operator ``sssfit::predict``
(``torch.library.custom_op``, with ``register_fake`` for shape propagation under ``torch.compile`` and
``register_autograd``): its backward pass multiplies the incoming gradient by the exact Jacobian of the
image (the operator ``sssfit::jacobian``, the core's dual-number pass), so ``backward``,
``torch.autograd.grad`` and ``gradcheck`` work. First derivatives only: the Jacobian has no backward.

The two coefficients broadcast together to a shape ``S``; the result has the shape
``S + forward.shape`` and the dtype and device of ``sigma_a`` (the core computes in float64 on the CPU;
float32 inputs get the float64 result rounded once).

PyTorch is optional: this module imports without it (``available`` is then False) and ``predict``
raises ImportError.
"""

from __future__ import annotations

import weakref
from typing import Any

import numpy as np

from . import ForwardModel

try:
    import torch
except ImportError:  # pragma: no cover - exercised where torch is not installed
    torch = None

__all__ = ["available", "predict"]

#: Whether PyTorch is installed.
available = torch is not None

# The operators refer to their forward model by its token (an int, which the operator schema can carry
# and opcheck can replay); the models are held weakly, as long as the caller keeps them.
_models: "weakref.WeakValueDictionary[int, ForwardModel]" = weakref.WeakValueDictionary()


def _model(token: int) -> ForwardModel:
    forward = _models.get(token)
    if forward is None:
        raise ValueError(f"forward model {token} no longer exists: keep the sssfit.ForwardModel alive")
    return forward


def _to_numpy(t: "torch.Tensor") -> np.ndarray:
    return t.detach().to(device="cpu", dtype=torch.float64).contiguous().numpy()


if torch is not None:

    @torch.library.custom_op("sssfit::predict", mutates_args=())
    def _predict_op(sigma_a: torch.Tensor, sigma_s: torch.Tensor, forward: int) -> torch.Tensor:
        image = _model(forward).image(_to_numpy(sigma_a), _to_numpy(sigma_s))
        return torch.from_numpy(image).to(dtype=sigma_a.dtype, device=sigma_a.device)

    @_predict_op.register_fake
    def _predict_fake(sigma_a: torch.Tensor, sigma_s: torch.Tensor, forward: int) -> torch.Tensor:
        return sigma_a.new_empty(tuple(sigma_a.shape) + tuple(_model(forward).shape))

    @torch.library.custom_op("sssfit::jacobian", mutates_args=())
    def _jacobian_op(sigma_a: torch.Tensor, sigma_s: torch.Tensor, forward: int) -> torch.Tensor:
        _, jacobian = _model(forward).image_and_jacobian(_to_numpy(sigma_a), _to_numpy(sigma_s))
        return torch.from_numpy(jacobian).to(dtype=sigma_a.dtype, device=sigma_a.device)

    @_jacobian_op.register_fake
    def _jacobian_fake(sigma_a: torch.Tensor, sigma_s: torch.Tensor, forward: int) -> torch.Tensor:
        return sigma_a.new_empty(tuple(sigma_a.shape) + tuple(_model(forward).shape) + (2,))

    def _setup_context(ctx: Any, inputs: tuple, output: torch.Tensor) -> None:
        sigma_a, sigma_s, forward = inputs
        ctx.save_for_backward(sigma_a, sigma_s)
        ctx.forward = forward

    def _backward(ctx: Any, grad: torch.Tensor) -> tuple:
        sigma_a, sigma_s = ctx.saved_tensors
        jacobian = torch.ops.sssfit.jacobian(sigma_a, sigma_s, ctx.forward)
        grad_a = (grad * jacobian[..., 0]).sum(dim=(-2, -1))
        grad_s = (grad * jacobian[..., 1]).sum(dim=(-2, -1))
        return grad_a, grad_s, None

    _predict_op.register_autograd(_backward, setup_context=_setup_context)


def predict(sigma_a: Any, sigma_s: Any, forward: ForwardModel) -> "torch.Tensor":
    """The image of ``forward`` at ``(sigma_a, sigma_s)`` (mm^-1; tensors or numbers that broadcast
    together to a shape ``S``), differentiable in both: a tensor of shape ``S + forward.shape``."""
    if torch is None:
        raise ImportError("sssfit.torch.predict needs PyTorch (pip install torch)")
    if not isinstance(forward, ForwardModel):
        raise TypeError(f"forward must be an sssfit.ForwardModel, not {type(forward).__name__}")
    _models[forward.token] = forward
    dtype = torch.get_default_dtype()
    for x in (sigma_a, sigma_s):
        if isinstance(x, torch.Tensor) and x.is_floating_point():
            dtype = x.dtype
            break
    sigma_a, sigma_s = torch.broadcast_tensors(
        torch.as_tensor(sigma_a, dtype=dtype), torch.as_tensor(sigma_s, dtype=dtype)
    )
    if not torch.compiler.is_compiling():
        for a, s in zip(_to_numpy(sigma_a).ravel(), _to_numpy(sigma_s).ravel()):
            forward.scene.material(float(a), float(s))
    return torch.ops.sssfit.predict(sigma_a, sigma_s, forward.token)
