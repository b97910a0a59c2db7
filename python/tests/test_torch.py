"""sssfit.torch.predict: torch.autograd.gradcheck in float64, torch.library.opcheck, gradients from the
exact Jacobian. Skipped where PyTorch is not installed (see the README: a venv with torch)."""

from __future__ import annotations

import numpy as np
import pytest

import sssfit
import sssfit.torch as storch

torch = pytest.importorskip("torch")


@pytest.fixture(scope="module")
def forward() -> sssfit.ForwardModel:
    scene = sssfit.Scene(sphere={"radius": 5.0}, camera={"width": 10, "height": 10})
    return sssfit.ForwardModel(scene, "directional", (0.01, 0.3))


def test_values_are_the_cores(forward: sssfit.ForwardModel) -> None:
    image = storch.predict(torch.tensor(0.012, dtype=torch.float64), 0.35, forward)
    assert image.dtype == torch.float64 and tuple(image.shape) == forward.shape
    np.testing.assert_array_equal(image.numpy(), forward.image(0.012, 0.35))
    single = storch.predict(torch.tensor([0.012, 0.02]), torch.tensor(0.35), forward)
    assert single.dtype == torch.float32 and tuple(single.shape) == (2,) + forward.shape
    # float32 inputs: the core's image at those inputs, rounded to float32 once.
    at = forward.image(np.float32([0.012, 0.02]), np.float32(0.35))
    np.testing.assert_array_equal(single.numpy(), at.astype(np.float32))


def test_gradcheck_float64(forward: sssfit.ForwardModel) -> None:
    a = torch.tensor([0.012, 0.02], dtype=torch.float64, requires_grad=True)
    s = torch.tensor([0.35, 0.5], dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda a, s: storch.predict(a, s, forward), (a, s), eps=1e-7, atol=1e-7, rtol=1e-5)


def test_backward_is_j_transpose_times_the_gradient(forward: sssfit.ForwardModel) -> None:
    a = torch.tensor(0.012, dtype=torch.float64, requires_grad=True)
    s = torch.tensor(0.35, dtype=torch.float64, requires_grad=True)
    weights = torch.linspace(0.0, 1.0, 100, dtype=torch.float64).reshape(10, 10)
    (storch.predict(a, s, forward) * weights).sum().backward()
    _, jacobian = forward.image_and_jacobian(0.012, 0.35)
    w = weights.numpy()
    np.testing.assert_allclose([a.grad.item(), s.grad.item()], [(jacobian[..., 0] * w).sum(), (jacobian[..., 1] * w).sum()], rtol=1e-14)


def test_opcheck(forward: sssfit.ForwardModel) -> None:
    a = torch.tensor([0.012, 0.02], dtype=torch.float64, requires_grad=True)
    s = torch.tensor([0.35, 0.5], dtype=torch.float64, requires_grad=True)
    storch.predict(a, s, forward)  # registers the forward model's token
    torch.library.opcheck(torch.ops.sssfit.predict.default, (a, s, forward.token))
    torch.library.opcheck(torch.ops.sssfit.jacobian.default, (a.detach(), s.detach(), forward.token))


def test_bad_coefficients_are_a_value_error(forward: sssfit.ForwardModel) -> None:
    with pytest.raises(ValueError, match="sigma_s = -1 is out of range"):
        storch.predict(0.01, -1.0, forward)
