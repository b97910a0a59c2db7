"""Shared fixtures: small scenes, and the `sssfit` command line that the values are compared with.

The command line is found at $SSSFIT_BIN, else target/release/sssfit, else target/debug/sssfit (the
repository's build). Tests that need it are skipped when there is none, unless
SSSFIT_REQUIRE_BIN=1 (as in .ci/run), where its absence is a failure.
"""

from __future__ import annotations

import os
import re
import subprocess
from pathlib import Path

import pytest

import sssfit

ROOT = Path(__file__).resolve().parents[2]

#: A small scene: the paper's scene at R = 5 mm, 24 x 24 pixels (a mirror plane: 12 computed rows).
SMALL_TOML = "[sphere]\nradius = 5.0\n\n[camera]\nwidth = 24\nheight = 24\n"


#: The settings that the core names by key: Python's `spp = 3` is the command line's `--spp 3`.
_KEYS = ("spp", "batches", "samples", "tolerance", "time_limit", "max_memory", "max_order", "threads",
         "noise", "seed", "radii", "sizes", "size", "start")


def cli_words(message: str) -> str:
    """A core message in Python's words as the command line says it: every setting it names spelled as
    the option (`time_limit = -1` -> `--time-limit -1`, `ignore_nonfinite=True` -> `--ignore-nonfinite`)."""
    message = re.sub(r"\b(" + "|".join(_KEYS) + r") = ", lambda m: "--" + m.group(1).replace("_", "-") + " ", message)
    return re.sub(r"\b(\w+)=True\b", lambda m: "--" + m.group(1).replace("_", "-"), message)


def _find_bin() -> Path | None:
    env = os.environ.get("SSSFIT_BIN")
    if env:
        return Path(env)
    for profile in ("release", "debug"):
        candidate = ROOT / "target" / profile / "sssfit"
        if candidate.is_file() and os.access(candidate, os.X_OK):
            return candidate
    return None


@pytest.fixture(scope="session")
def sssfit_bin() -> Path:
    path = _find_bin()
    if path is None or not path.is_file():
        message = "no sssfit command line (set SSSFIT_BIN, or cargo build)"
        if os.environ.get("SSSFIT_REQUIRE_BIN") == "1":
            pytest.fail(message)
        pytest.skip(message)
    return path


@pytest.fixture(scope="session")
def cli(sssfit_bin: Path):
    """Run the command line quietly; return its standard output, fail with its standard error."""

    def run(*args: str) -> str:
        done = subprocess.run(
            [str(sssfit_bin), "--quiet", *map(str, args)], capture_output=True, text=True
        )
        if done.returncode != 0:
            raise AssertionError(f"sssfit {' '.join(map(str, args))}: {done.stderr}")
        return done.stdout

    return run


@pytest.fixture(scope="session")
def small_scene_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("scene") / "small.toml"
    path.write_text(SMALL_TOML)
    return path


@pytest.fixture(scope="session")
def small_scene() -> sssfit.Scene:
    return sssfit.Scene.from_toml(SMALL_TOML)


@pytest.fixture(scope="session")
def small_forward(small_scene: sssfit.Scene) -> sssfit.ForwardModel:
    return sssfit.ForwardModel(small_scene, "directional", (0.01, 0.3))
