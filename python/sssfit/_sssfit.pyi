"""Type stubs of the native module sssfit._sssfit (python/src/*.rs)."""

import os
from collections.abc import Mapping, Sequence
from typing import Any, Literal, TypedDict, Union, final

import numpy as np
from numpy.typing import ArrayLike, NDArray

__version__: str
__all__ = [
    "__version__",
    "Scene",
    "Material",
    "ForwardModel",
    "predict",
    "default_samples",
    "bssrdf",
    "render",
    "render_batches",
    "merge_batches",
    "fit",
    "fit_joint",
    "sensitivity",
    "sensitivity_sweep",
    "sensitivity_set",
    "design",
    "photograph",
    "read_exr",
    "read_image",
    "write_exr",
]

_ModelName = Literal["directional", "dipole"]
_FitModelName = Literal["directional", "dipole", "path"]
_IntegratorName = Literal["quadrature", "qmc", "mc"]
_MethodName = Literal["lm", "lbfgs", "nelder-mead"]
_PathLike = Union[str, os.PathLike[str]]
_Image = NDArray[np.float64]

class _ErrorEstimate(TypedDict):
    value: _Image
    d_sigma_a: _Image
    d_sigma_s: _Image

class _Prediction(TypedDict):
    value: _Image
    jacobian: tuple[_Image, _Image] | None
    stderr: _Image | None
    error: _ErrorEstimate | None
    mask: NDArray[np.bool_]

class _Truncation(TypedDict):
    k: int
    dropped: float

class _Rendered(TypedDict, total=False):
    value: _Image
    stderr: _Image
    mask: NDArray[np.bool_]
    max_share: _Image
    unscattered: _Image
    unscattered_stderr: _Image
    jacobian: tuple[_Image, _Image]
    jacobian_stderr: tuple[_Image, _Image]
    batches: int
    spp: int
    time_limited: bool
    paths: int
    vertices: int
    seconds: float
    truncation: _Truncation | None

@final
class Scene:
    def __new__(cls, **sections: Mapping[str, Any]) -> Scene: ...
    @staticmethod
    def paper_default(radius: float) -> Scene: ...
    @staticmethod
    def from_toml(text: str) -> Scene: ...
    @staticmethod
    def from_file(path: _PathLike) -> Scene: ...
    def to_toml(self) -> str: ...
    def __reduce__(self) -> tuple[Any, tuple[str]]: ...
    def material(self, sigma_a: float, sigma_s: float) -> Material: ...
    def mask(self) -> NDArray[np.bool_]: ...
    @property
    def radius(self) -> float: ...
    @property
    def center(self) -> tuple[float, float, float]: ...
    @property
    def width(self) -> int: ...
    @property
    def height(self) -> int: ...
    @property
    def shape(self) -> tuple[int, int]: ...
    @property
    def eta(self) -> float: ...
    @property
    def g(self) -> float: ...
    @property
    def light(self) -> Literal["directional", "constant"]: ...
    @property
    def camera(self) -> Literal["orthographic", "pinhole"]: ...

@final
class Material:
    def __new__(cls, sigma_a: float, sigma_s: float, g: float = 0.0, eta: float = 1.33) -> Material: ...
    @property
    def sigma_a(self) -> float: ...
    @property
    def sigma_s(self) -> float: ...
    @property
    def g(self) -> float: ...
    @property
    def eta(self) -> float: ...
    def coefficients(self) -> dict[str, float]: ...

@final
class ForwardModel:
    def __new__(
        cls,
        scene: Scene,
        model: _FitModelName,
        reference: tuple[float, float],
        *,
        integrator: _IntegratorName = "quadrature",
        samples: int | None = None,
        tolerance: float | None = None,
        seed: int = 1,
        spp: int = 1024,
        batches: int = 16,
        max_memory: float = 2.0,
    ) -> ForwardModel: ...
    def image(self, sigma_a: ArrayLike, sigma_s: ArrayLike) -> NDArray[np.float64]: ...
    def image_and_jacobian(
        self, sigma_a: ArrayLike, sigma_s: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]: ...
    def trusts(self, sigma_a: float, sigma_s: float) -> bool: ...
    def mask(self) -> NDArray[np.bool_]: ...
    @property
    def trust_box(self) -> tuple[float, float]: ...
    @property
    def scene(self) -> Scene: ...
    @property
    def model(self) -> _FitModelName: ...
    @property
    def reference(self) -> tuple[float, float]: ...
    @property
    def shape(self) -> tuple[int, int]: ...
    @property
    def token(self) -> int: ...

def default_samples(integrator: _IntegratorName) -> int: ...
def predict(
    scene: Scene,
    model: _ModelName,
    sigma_a: float,
    sigma_s: float,
    *,
    integrator: _IntegratorName = "quadrature",
    samples: int | None = None,
    tolerance: float | None = None,
    seed: int = 1,
    gradients: bool = False,
    error: bool = False,
) -> _Prediction: ...
def bssrdf(model: _ModelName, queries: Sequence[Mapping[str, Any]]) -> dict[str, NDArray[np.float64]]: ...
def render(
    scene: Scene,
    sigma_a: float,
    sigma_s: float,
    *,
    spp: int = 256,
    batches: int = 16,
    seed: int = 1,
    time_limit: float | None = None,
    jitter: bool = False,
    max_order: int | None = None,
    unscattered: bool = False,
    gradients: bool = False,
    threads: int | None = None,
    progress: bool = False,
) -> _Rendered: ...
def render_batches(
    scene: Scene,
    sigma_a: float,
    sigma_s: float,
    batch_range: tuple[int, int],
    *,
    spp: int = 256,
    batches: int = 16,
    seed: int = 1,
    jitter: bool = False,
    max_order: int | None = None,
    unscattered: bool = False,
    gradients: bool = False,
    threads: int | None = None,
    progress: bool = False,
) -> bytes: ...
def merge_batches(
    scene: Scene,
    sigma_a: float,
    sigma_s: float,
    parts: Sequence[bytes],
    *,
    spp: int = 256,
    batches: int = 16,
    seed: int = 1,
    jitter: bool = False,
    max_order: int | None = None,
    unscattered: bool = False,
    gradients: bool = False,
) -> _Rendered: ...
def fit(
    scene: Scene,
    model: _FitModelName,
    observed: _PathLike | ArrayLike,
    *,
    stderr: ArrayLike | None = None,
    method: _MethodName = "lm",
    init: tuple[float, float] | None = None,
    multistart: bool = False,
    extra_starts: Sequence[tuple[float, float]] | None = None,
    integrator: _IntegratorName = "quadrature",
    samples: int | None = None,
    tolerance: float | None = None,
    seed: int = 1,
    max_iterations: int = 200,
    ignore_nonfinite: bool = False,
    weighted: bool = True,
    weights: Literal["pooled", "observed"] = "pooled",
    spp: int = 1024,
    batches: int = 16,
    time_limit: float | None = None,
    max_memory: float = 2.0,
    model_noise_share: float = 0.5,
    start: Literal["directional", "init"] = "directional",
    progress: bool = False,
    prediction: bool = False,
    exposure: float | Literal["free", "shared"] | None = None,
    offset: float | Literal["free", "shared"] | None = None,
    noise: Literal["estimate"] | tuple[float, float] | None = None,
    mask: _PathLike | ArrayLike | None = None,
    saturation: float | None = None,
) -> dict[str, Any]: ...
_JointObservation = Union[
    tuple[Scene, _PathLike | ArrayLike],
    tuple[Scene, _PathLike | ArrayLike, ArrayLike | None],
    Mapping[str, Any],
]
def fit_joint(
    observations: Sequence[_JointObservation],
    model: _FitModelName,
    *,
    method: _MethodName = "lm",
    init: tuple[float, float] | None = None,
    multistart: bool = False,
    extra_starts: Sequence[tuple[float, float]] | None = None,
    integrator: _IntegratorName = "quadrature",
    samples: int | None = None,
    tolerance: float | None = None,
    seed: int = 1,
    max_iterations: int = 200,
    ignore_nonfinite: bool = False,
    weighted: bool = True,
    weights: Literal["pooled", "observed"] = "pooled",
    spp: int = 1024,
    batches: int = 16,
    time_limit: float | None = None,
    max_memory: float = 2.0,
    model_noise_share: float = 0.5,
    start: Literal["directional", "init"] = "directional",
    progress: bool = False,
    prediction: bool = False,
    exposure: float | Literal["free", "shared"] | None = None,
    offset: float | Literal["free", "shared"] | None = None,
    noise: Literal["estimate"] | tuple[float, float] | None = None,
    mask: _PathLike | ArrayLike | None = None,
    saturation: float | None = None,
) -> dict[str, Any]: ...
def sensitivity(
    scene: Scene,
    model: _ModelName,
    sigma_a: float,
    sigma_s: float,
    *,
    noise: float = 0.01,
    integrator: _IntegratorName = "quadrature",
    samples: int | None = None,
    tolerance: float | None = None,
    seed: int = 1,
    exposure: Literal["known", "free"] = "known",
) -> dict[str, Any]: ...
def read_exr(path: _PathLike) -> dict[str, NDArray[np.float32]]: ...
def read_image(
    path: _PathLike, *, linear: bool = False, srgb: bool = False
) -> dict[str, NDArray[np.float32]]: ...
def write_exr(path: _PathLike, channels: Mapping[str, ArrayLike] | ArrayLike) -> None: ...
def sensitivity_sweep(
    radii: Sequence[float] = ...,
    sigma_a: float = 0.01,
    sigma_s: float = 0.3,
    *,
    noise: float = 0.01,
    joint: bool = False,
    samples: int | None = None,
    tolerance: float | None = None,
    exposure: Literal["known", "free"] = "known",
) -> dict[str, Any]: ...
def sensitivity_set(
    scenes: Sequence[Scene],
    model: _ModelName,
    sigma_a: float,
    sigma_s: float,
    *,
    noise: float = 0.01,
    labels: Sequence[str] | None = None,
    samples: int | None = None,
    tolerance: float | None = None,
    exposure: Literal["known", "free"] = "known",
) -> dict[str, Any]: ...
def design(
    radii: Sequence[float] = ...,
    scenes: Sequence[Scene] = ...,
    *,
    labels: Sequence[str] | None = None,
    size: int = 128,
    sizes: Sequence[int] = ...,
    sigma_a: Sequence[float] = ...,
    sigma_s: Sequence[float] = ...,
    noise: float = 0.01,
    model: _ModelName = "directional",
    samples: int = 256,
    exposure: Literal["known", "free"] = "known",
) -> dict[str, Any]: ...
def photograph(
    radiance: ArrayLike,
    *,
    exposure: float = 1.0,
    black_level: float = 0.0,
    shot: float = 0.0,
    read_noise: float = 0.0,
    white_level: float | None = None,
    bits: int | None = None,
    seed: int = 1,
) -> NDArray[np.float64]: ...
