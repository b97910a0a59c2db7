"""The package: it imports without PyTorch, and ships its type information."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

import sssfit


def test_the_package_imports_without_torch() -> None:
    # With torch hidden, `import sssfit, sssfit.jax` works, sssfit.torch says it has no torch and its
    # predict raises ImportError.
    code = """
import sys
sys.modules["torch"] = None
import sssfit, sssfit.jax, sssfit.torch
assert not sssfit.torch.available
try:
    sssfit.torch.predict(0.01, 0.3, None)
except ImportError as e:
    print("ok:", e)
"""
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0 and done.stdout.startswith("ok: sssfit.torch.predict needs PyTorch"), done.stderr


def test_the_package_imports_without_dask() -> None:
    # With dask hidden, `import sssfit, sssfit.dask` works, and its functions say how to install it.
    code = """
import sys
sys.modules["dask"] = None
sys.modules["distributed"] = None
import sssfit, sssfit.dask
try:
    sssfit.dask.render(None, 0.01, 0.3, client=None)
except ImportError as e:
    print("ok:", e)
"""
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0 and done.stdout.startswith("ok: sssfit.dask needs dask.distributed"), done.stderr


def test_a_scene_pickles(small_scene: sssfit.Scene) -> None:
    # Dask sends scenes to its workers by pickle: through their TOML, the same scene.
    import pickle

    for scene in (small_scene, sssfit.Scene.paper_default(3.0)):
        assert pickle.loads(pickle.dumps(scene)) == scene


def test_type_information_is_installed() -> None:
    package = Path(sssfit.__file__).parent
    assert (package / "py.typed").is_file()
    stubs = (package / "_sssfit.pyi").read_text()
    for name in ("class Scene", "class Material", "class ForwardModel", "def predict", "def render", "def fit",
                 "def fit_joint", "def sensitivity", "def sensitivity_sweep", "def sensitivity_set", "def design",
                 "def bssrdf", "def read_exr", "def write_exr"):
        assert name in stubs, name
    assert sssfit.__version__ == "0.1.0"


def test_the_stubs_match_the_native_module() -> None:
    # mypy's stubtest compares every signature of _sssfit.pyi with the module's own.
    pytest.importorskip("mypy")
    done = subprocess.run([sys.executable, "-m", "mypy.stubtest", "sssfit._sssfit"], capture_output=True, text=True)
    assert done.returncode == 0, done.stdout + done.stderr



def test_the_readme_example_runs() -> None:
    # The Python example of the repository's README, as a user would paste it.
    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    section = readme[readme.index("## Python") :]
    code = section[section.index("```python\n") + 10 :]
    code = code[: code.index("```")]
    assert len(code.strip().splitlines()) == 5
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    sigma_a, derivative = (float(x) for x in done.stdout.split())
    assert abs(sigma_a / 0.01 - 1) < 1e-6
    # The image darkens with absorption.
    assert derivative < 0
