"""sssfit: measure the absorption and scattering coefficients of a translucent sphere by inverse
rendering with analytic BSSRDF models.

The classes and functions of this module are sssfit's Rust core over numpy arrays: images are float64
arrays of shape ``(height, width)`` (row 0 at the top), handed over from Rust without copies; bad input
raises ``ValueError`` with the command line's message; the GIL is released while the core computes.

========================  ===========================================================================
``Scene``                 the scene (docs/scene-format.md): ``Scene.paper_default(radius)``,
                          ``Scene.from_toml(text)``, ``Scene.from_file(path)``, ``Scene(sphere={...})``
``Material``              a validated material ``(sigma_a, sigma_s, g, eta)``
``ForwardModel``          the forward model with a fixed sample set: images and exact Jacobians, batched
``predict``               ``sssfit predict``: the image (and Jacobian images) of a scene
``render``                ``sssfit render``: the ground truth by path tracing, with standard errors
``fit``                   ``sssfit fit``: the fit of ``(sigma_a, sigma_s)``, its report as a dict
``fit_joint``             ``sssfit fit`` of several images of one material at once
``sensitivity``           Fisher information and Cramer-Rao bounds of one scene
``sensitivity_sweep``     ``sssfit sensitivity``: the bounds against the radius (``joint=True``: of all)
``sensitivity_set``       the bounds of a set of images as one measurement
``design``                ``sssfit design``: which images to take, ranked by their worst bound
``photograph``            ``sssfit photograph``: an image of radiance made into a photograph
``bssrdf``                ``sssfit bssrdf``: a model and its derivatives at given queries
``read_exr``/``write_exr``  OpenEXR files in the scene format's channels
``read_image``            PNG and TIFF images of radiance, read only as declared (linear or sRGB)
``sssfit.jax``            ``predict`` as a JAX function (``jit``, ``grad``, ``jacfwd``, ``vmap``)
``sssfit.torch``          ``predict`` as a PyTorch operator with autograd (needs torch)
``sssfit.dask``           ``render`` split over Dask workers (byte for byte), fits and batch jobs as tasks
                          (needs dask[distributed]: ``pip install './python[dask]'``)
========================  ===========================================================================
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Literal, Sequence, Union

import numpy as np

from ._sssfit import (
    ForwardModel,
    Material,
    Scene,
    __version__,
    default_samples,
    design,
    fit,
    fit_joint,
    photograph,
    predict,
    read_exr,
    read_image,
    render,
    sensitivity,
    sensitivity_set,
    sensitivity_sweep,
    write_exr,
)
from ._sssfit import bssrdf as _bssrdf

__all__ = [
    "ForwardModel",
    "Material",
    "Scene",
    "__version__",
    "bssrdf",
    "default_samples",
    "design",
    "fit",
    "fit_joint",
    "photograph",
    "predict",
    "read_exr",
    "read_image",
    "render",
    "sensitivity",
    "sensitivity_set",
    "sensitivity_sweep",
    "write_exr",
]

ModelName = Literal["directional", "dipole"]
_VECTORS = ("xi", "ni", "wi", "xo", "no", "wo")


def _rows(columns: Mapping[str, Any]) -> list[dict[str, Any]]:
    """Queries given as columns (numbers of shape () or (N,), vectors of shape (3,) or (N, 3)), as
    one dict per query. Fields are checked by the core afterwards; only the shapes are checked here."""
    arrays = {}
    lengths = []
    for field, value in columns.items():
        a = np.asarray(value, dtype=np.float64)
        vector = field in _VECTORS
        if a.ndim != (1 if vector else 0) and a.ndim != (2 if vector else 1):
            expected = "(3,) or (N, 3)" if vector else "() or (N,)"
            raise ValueError(f"queries: field `{field}` has shape {a.shape}: expected {expected}")
        if vector and a.shape[-1] != 3:
            raise ValueError(f"queries: field `{field}` has shape {a.shape}: expected (3,) or (N, 3)")
        if a.ndim == (2 if vector else 1):
            lengths.append(a.shape[0])
        arrays[field] = a
    n = max(lengths, default=1)
    if any(length not in (1, n) for length in lengths):
        raise ValueError(f"queries: the columns have different lengths {sorted(set(lengths))}")

    def row(field: str, a: np.ndarray, k: int) -> Any:
        batched = a.ndim == (2 if field in _VECTORS else 1)
        item = a[k if a.shape[0] > 1 else 0] if batched else a
        return item.tolist()

    return [{field: row(field, a, k) for field, a in arrays.items()} for k in range(n)]


QueryColumns = Mapping[str, Any]
Queries = Union[Sequence[Mapping[str, Any]], QueryColumns]


def bssrdf(model: ModelName, queries: Queries) -> dict[str, np.ndarray]:
    """Evaluate a BSSRDF model (``"directional"`` or ``"dipole"``) and its derivatives at queries.

    ``queries`` is a sequence of dicts in the format of ``sssfit bssrdf --queries`` (the numbers
    ``sigma_a``, ``sigma_s`` (mm^-1), ``g``, ``eta`` and the 3-vectors ``xi``, ``ni``, ``wi``, ``xo``,
    ``no``, ``wo``), or one dict of columns (numbers of shape ``()`` or ``(N,)``, vectors of shape
    ``(3,)`` or ``(N, 3)``). Returns arrays of shape ``(N,)``: ``sd``, ``s``, ``dsd_dsigma_a``,
    ``dsd_dsigma_s``, ``ds_dsigma_a``, ``ds_dsigma_s``. An invalid query raises ``ValueError`` naming
    its index and field.
    """
    if isinstance(queries, Mapping):
        queries = _rows(queries)
    return _bssrdf(model, queries)
