"""Type stubs of the native module sssfit._sssfit (python/src/*.rs)."""

import os
from collections.abc import Mapping, Sequence
from typing import Any, Literal, TypedDict, Union, final

import numpy as np
from numpy.typing import ArrayLike, NDArray

__version__: str

ModelName = Literal["directional", "dipole"]
IntegratorName = Literal["quadrature", "qmc", "mc"]
MethodName = Literal["lm", "lbfgs", "nelder-mead"]
PathLike = Union[str, os.PathLike[str]]
Image = NDArray[np.float64]

class Prediction(TypedDict):
    value: Image
    jacobian: tuple[Image, Image] | None
    stderr: Image | None
    mask: NDArray[np.bool_]

class Truncation(TypedDict):
    k: int
    dropped: float

class Rendered(TypedDict, total=False):
    value: Image
    stderr: Image
    mask: NDArray[np.bool_]
    max_share: Image
    unscattered: Image
    unscattered_stderr: Image
    batches: int
    spp: int
    paths: int
    vertices: int
    seconds: float
    truncation: Truncation | None

@final
class Scene:
    def __init__(self, **sections: Mapping[str, Any]) -> None: ...
    @staticmethod
    def paper_default(radius: float) -> Scene: ...
    @staticmethod
    def from_toml(text: str) -> Scene: ...
    @staticmethod
    def from_file(path: PathLike) -> Scene: ...
    def to_toml(self) -> str: ...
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
    def __init__(self, sigma_a: float, sigma_s: float, g: float = 0.0, eta: float = 1.33) -> None: ...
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
    def __init__(
        self,
        scene: Scene,
        model: ModelName,
        reference: tuple[float, float],
        *,
        integrator: IntegratorName = "quadrature",
        samples: int | None = None,
        seed: int = 1,
    ) -> None: ...
    def image(self, sigma_a: ArrayLike, sigma_s: ArrayLike) -> NDArray[np.float64]: ...
    def image_and_jacobian(
        self, sigma_a: ArrayLike, sigma_s: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]: ...
    def predict(self, sigma_a: float, sigma_s: float, *, gradients: bool = False) -> Prediction: ...
    def mask(self) -> NDArray[np.bool_]: ...
    @property
    def scene(self) -> Scene: ...
    @property
    def model(self) -> ModelName: ...
    @property
    def reference(self) -> tuple[float, float]: ...
    @property
    def integrator(self) -> IntegratorName: ...
    @property
    def samples(self) -> int: ...
    @property
    def seed(self) -> int: ...
    @property
    def shape(self) -> tuple[int, int]: ...
    @property
    def computed_pixels(self) -> int: ...
    @property
    def sample_count(self) -> int: ...
    @property
    def token(self) -> int: ...

def default_samples(integrator: IntegratorName) -> int: ...
def predict(
    scene: Scene,
    model: ModelName,
    sigma_a: float,
    sigma_s: float,
    *,
    integrator: IntegratorName = "quadrature",
    samples: int | None = None,
    seed: int = 1,
    gradients: bool = False,
) -> Prediction: ...
def bssrdf(model: ModelName, queries: Sequence[Mapping[str, Any]]) -> dict[str, NDArray[np.float64]]: ...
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
    threads: int | None = None,
    progress: bool = False,
) -> Rendered: ...
def fit(
    scene: Scene,
    model: ModelName,
    observed: PathLike | ArrayLike,
    *,
    stderr: ArrayLike | None = None,
    method: MethodName = "lm",
    init: tuple[float, float] | None = None,
    multistart: bool = False,
    extra_starts: Sequence[tuple[float, float]] | None = None,
    integrator: IntegratorName = "quadrature",
    samples: int | None = None,
    seed: int = 1,
    max_iterations: int = 200,
    ignore_nonfinite: bool = False,
    weighted: bool = True,
) -> dict[str, Any]: ...
def sensitivity(
    scene: Scene,
    model: ModelName,
    sigma_a: float,
    sigma_s: float,
    *,
    noise: float = 0.01,
    integrator: IntegratorName = "quadrature",
    samples: int | None = None,
    seed: int = 1,
) -> dict[str, Any]: ...
def read_exr(path: PathLike) -> dict[str, NDArray[np.float32]]: ...
def write_exr(path: PathLike, channels: Mapping[str, ArrayLike] | ArrayLike) -> None: ...
