"""Fit the coefficients of a sphere together with an unknown exposure, in JAX, through sssfit.

The observation is sssfit's predicted image of the paper's default scene (R = 10 mm, 128 x 128 pixels,
directional dipole) for sigma_a = 0.01, sigma_s = 0.3 mm^-1, multiplied by an exposure k = 2.5 that the
fit does not know. The model of the pipeline is ``k * sssfit.jax.predict(sigma_a, sigma_s, forward)``
over the parameters p = (ln k, ln sigma_a, ln sigma_s).

1. Identifiability: the Fisher information of p at the truth, from the exact Jacobian (``jax.jacfwd``
   through sssfit), for a pixel noise of 1% of the image maximum: its condition number and the
   Cramer-Rao bounds. The three parameters are identifiable when it is well conditioned.
2. The fit: BFGS (``jax.scipy.optimize.minimize``) on the relative squared error, its gradient by
   ``jax.grad`` through sssfit, jitted. The forward model's sample set is fixed during a solve and
   re-centred on the estimate between solves (as ``sssfit fit`` does), until a solve moves the estimate
   by less than 1e-7 in log space.
3. The recovered values against the truth; exit status 1 if any is off by more than 1e-4 relative.

    python python/examples/jax_exposure_fit.py [--size 128] [--radius 10]
"""

from __future__ import annotations

import argparse
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)  # float64: a fit to 1e-4 and better

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from jax.scipy.optimize import minimize  # noqa: E402

import sssfit  # noqa: E402
import sssfit.jax  # noqa: E402

TRUTH = {"exposure": 2.5, "sigma_a": 0.01, "sigma_s": 0.3}
START = {"exposure": 1.0, "sigma_a": 0.005, "sigma_s": 0.6}
NAMES = ("exposure", "sigma_a", "sigma_s")


def model(p: jax.Array, forward: sssfit.ForwardModel) -> jax.Array:
    """The pipeline's image: exposure times sssfit's prediction, over log parameters."""
    return jnp.exp(p[0]) * sssfit.jax.predict(jnp.exp(p[1]), jnp.exp(p[2]), forward)


def fisher(p: jax.Array, forward: sssfit.ForwardModel, mask: np.ndarray, noise: float) -> np.ndarray:
    """The Fisher information of p for independent Gaussian pixel noise: J^T J / noise^2."""
    jacobian = np.asarray(jax.jacfwd(model)(p, forward))[mask]  # (pixels, 3)
    return jacobian.T @ jacobian / noise**2


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--radius", type=float, default=10.0, help="sphere radius (mm)")
    parser.add_argument("--size", type=int, default=128, help="image width and height (pixels)")
    args = parser.parse_args()
    scene = sssfit.Scene(sphere={"radius": args.radius}, camera={"width": args.size, "height": args.size})
    mask = scene.mask()
    truth = jnp.log(jnp.array([TRUTH[n] for n in NAMES]))
    # The observation: the command line's prediction (sample set around the truth), times the exposure.
    observed = TRUTH["exposure"] * sssfit.predict(scene, "directional", TRUTH["sigma_a"], TRUTH["sigma_s"])["value"]
    print(f"observation: {scene}, directional dipole, exposure {TRUTH['exposure']}")

    # 1. Identifiability at the truth.
    at_truth = sssfit.ForwardModel(scene, "directional", (TRUTH["sigma_a"], TRUTH["sigma_s"]))
    noise = 0.01 * observed.max()
    info = fisher(truth, at_truth, mask, noise)
    eigen = np.linalg.eigvalsh(info)
    bounds = np.sqrt(np.diag(np.linalg.inv(info)))
    print(f"Fisher information of (ln k, ln sigma_a, ln sigma_s): condition number {eigen[-1] / eigen[0]:.3e}")
    print("Cramer-Rao bounds at 1% pixel noise (relative): " + ", ".join(f"{n} {b:.2e}" for n, b in zip(NAMES, bounds)))

    # 2. The fit, in phases: a solve with a fixed sample set, then the sample set re-centred.
    scale = float(np.sum(observed**2))
    p = jnp.log(jnp.array([START[n] for n in NAMES]))
    start = time.time()
    for phase in range(1, 9):
        forward = sssfit.ForwardModel(scene, "directional", (float(jnp.exp(p[1])), float(jnp.exp(p[2]))))

        @jax.jit
        def loss(q: jax.Array, forward: sssfit.ForwardModel = forward) -> jax.Array:
            return 0.5 * jnp.sum((model(q, forward) - observed) ** 2) / scale

        result = minimize(loss, p, method="BFGS", options={"gtol": 1e-10, "maxiter": 200})
        move = float(jnp.max(jnp.abs(result.x - p)))
        p = result.x
        print(f"phase {phase}: {int(result.nit)} BFGS iterations ({int(result.nfev)} evaluations), loss {float(result.fun):.3e}, "
              f"estimate moved by {move:.1e} in log space")
        if move < 1e-7:
            break
    print(f"fit: {time.time() - start:.1f} s")

    # 3. The recovered values.
    print(f"\n| parameter | truth | recovered | relative error |\n|---|---|---|---|")
    worst = 0.0
    for name, value in zip(NAMES, np.exp(np.asarray(p))):
        error = value / TRUTH[name] - 1.0
        worst = max(worst, abs(error))
        print(f"| {name} | {TRUTH[name]} | {value:.8g} | {error:+.2e} |")
    ok = worst < 1e-4
    print(f"\nlargest relative error {worst:.2e}: {'recovered to 1e-4' if ok else 'NOT recovered to 1e-4'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
