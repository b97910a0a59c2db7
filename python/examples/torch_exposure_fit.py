"""Fit the coefficients of a sphere together with an unknown exposure, in PyTorch, through sssfit.

The same pipeline as jax_exposure_fit.py: the observation is sssfit's predicted image of the paper's
default scene (R = 10 mm, 128 x 128 pixels, directional dipole) for sigma_a = 0.01, sigma_s = 0.3 mm^-1
times an unknown exposure k = 2.5; the model is ``k * sssfit.torch.predict(sigma_a, sigma_s, forward)``
over p = (ln k, ln sigma_a, ln sigma_s), in float64. ``torch.optim.LBFGS`` (strong Wolfe line search)
minimises the squared error, with gradients from autograd, whose backward pass is sssfit's
exact Jacobian; the forward model's sample set is re-centred on the estimate between solves. Prints the
recovered values against the truth; exit status 1 if any is off by more than 1e-4 relative.

    python python/examples/torch_exposure_fit.py [--size 128] [--radius 10]
"""

from __future__ import annotations

import argparse
import math
import sys
import time

import torch

import sssfit
import sssfit.torch

TRUTH = {"exposure": 2.5, "sigma_a": 0.01, "sigma_s": 0.3}
START = {"exposure": 1.0, "sigma_a": 0.005, "sigma_s": 0.6}
NAMES = ("exposure", "sigma_a", "sigma_s")


def model(p: torch.Tensor, forward: sssfit.ForwardModel) -> torch.Tensor:
    """The pipeline's image: exposure times sssfit's prediction, over log parameters."""
    return torch.exp(p[0]) * sssfit.torch.predict(torch.exp(p[1]), torch.exp(p[2]), forward)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--radius", type=float, default=10.0, help="sphere radius (mm)")
    parser.add_argument("--size", type=int, default=128, help="image width and height (pixels)")
    args = parser.parse_args()
    scene = sssfit.Scene(sphere={"radius": args.radius}, camera={"width": args.size, "height": args.size})
    prediction = sssfit.predict(scene, "directional", TRUTH["sigma_a"], TRUTH["sigma_s"])["value"]
    observed = TRUTH["exposure"] * torch.from_numpy(prediction)
    # The loss is a chi-square for a pixel noise of 1e-3 of the image maximum: scaled so that the
    # curvature pairs of L-BFGS stay above its fixed threshold (y.s > 1e-10) down to the optimum.
    noise = 1e-3 * float(observed.max())
    print(f"observation: {scene}, directional dipole, exposure {TRUTH['exposure']}")

    p = torch.tensor([math.log(START[n]) for n in NAMES], dtype=torch.float64, requires_grad=True)
    start = time.time()
    for phase in range(1, 9):
        before = p.detach().clone()
        forward = sssfit.ForwardModel(scene, "directional", (math.exp(p[1].item()), math.exp(p[2].item())))
        optimiser = torch.optim.LBFGS(
            [p], lr=1.0, max_iter=200, tolerance_grad=1e-8, tolerance_change=1e-20,
            history_size=20, line_search_fn="strong_wolfe",
        )

        def closure() -> torch.Tensor:
            optimiser.zero_grad()
            loss = 0.5 * (((model(p, forward) - observed) / noise) ** 2).sum()
            loss.backward()
            return loss

        optimiser.step(closure)
        with torch.no_grad():
            loss = 0.5 * (((model(p, forward) - observed) / noise) ** 2).sum()
        move = float((p.detach() - before).abs().max())
        iterations = optimiser.state[optimiser._params[0]]["n_iter"]
        print(f"phase {phase}: {iterations} L-BFGS iterations, loss {float(loss):.3e}, "
              f"estimate moved by {move:.1e} in log space")
        if move < 1e-7:
            break
    print(f"fit: {time.time() - start:.1f} s")

    print(f"\n| parameter | truth | recovered | relative error |\n|---|---|---|---|")
    worst = 0.0
    for name, value in zip(NAMES, torch.exp(p.detach()).tolist()):
        error = value / TRUTH[name] - 1.0
        worst = max(worst, abs(error))
        print(f"| {name} | {TRUTH[name]} | {value:.8g} | {error:+.2e} |")
    ok = worst < 1e-4
    print(f"\nlargest relative error {worst:.2e}: {'recovered to 1e-4' if ok else 'NOT recovered to 1e-4'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
