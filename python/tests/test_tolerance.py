"""The quadrature's error control (`tolerance=`, the command line's `--tolerance`) against the command
line: the same images, error maps, fit reports and sensitivity rows, and the same refusals of bad
settings; and against the control's own promise (every pixel within the tolerance at the material the
rules were chosen for)."""

from __future__ import annotations

import json
import math
import subprocess
from pathlib import Path

import numpy as np
import pytest

import sssfit

from conftest import cli_words
from test_core import assert_float_equal, differences, without_timings

ERROR_CHANNELS = {"value": "error", "d_sigma_a": "dL/dsigma_a.error", "d_sigma_s": "dL/dsigma_s.error"}


@pytest.mark.parametrize("model", ["directional", "dipole"])
@pytest.mark.parametrize("rule", [{}, {"tolerance": 1e-3}, {"samples": 256}])
def test_predict_with_a_tolerance_equals_the_command_line(
    cli, small_scene_file: Path, small_scene: sssfit.Scene, tmp_path: Path, model: str, rule: dict
) -> None:
    # No rule given is the default, the error control at 1e-3, on the command line and in Python.
    tolerance = rule.get("tolerance", None if rule else 1e-3)
    out, error_map = tmp_path / "p.exr", tmp_path / "e.exr"
    options = [x for key, value in rule.items() for x in (f"--{key}", value)]
    cli("predict", "--scene", small_scene_file, "--model", model, "--sigma-a", 0.01, "--sigma-s", 0.3,
        *options, "--gradients", "--error-map", error_map, "--out", out)
    exr, errors = sssfit.read_exr(out), sssfit.read_exr(error_map)
    p = sssfit.predict(small_scene, model, 0.01, 0.3, **rule, gradients=True, error=True)
    assert_float_equal(p["value"], exr["R"])
    assert_float_equal(p["jacobian"][0], exr["dL/dsigma_a"])
    assert_float_equal(p["jacobian"][1], exr["dL/dsigma_s"])
    assert p["stderr"] is None and sorted(p["error"]) == sorted(ERROR_CHANNELS)
    for key, name in ERROR_CHANNELS.items():
        assert_float_equal(p["error"][key], errors[name])
    mask = p["mask"]
    if tolerance:
        # The control refines every pixel until its estimate is within the tolerance (the gradients':
        # 10 times it) at the material its rules were chosen for; off the sphere the estimate is 0.
        assert p["error"]["value"][mask].max() <= tolerance
        assert max(p["error"][k][mask].max() for k in ("d_sigma_a", "d_sigma_s")) <= 10 * tolerance
        # It is not the fixed rule.
        fixed = sssfit.predict(small_scene, model, 0.01, 0.3, samples=256)
        assert not np.array_equal(fixed["value"], p["value"])
        # ...but near it: the fixed rule of 256 points reaches about 1e-3 in relative L2 (single pixels
        # may be off by percents, docs/forward-model.md).
        difference = np.linalg.norm(p["value"] - fixed["value"]) / np.linalg.norm(p["value"])
        assert difference < 1e-2, difference
    for key in ERROR_CHANNELS:
        assert (p["error"][key][~mask] == 0.0).all() and (p["error"][key][mask] >= 0.0).all()
    # Without `error`, no estimate and the same image (without `gradients`, the f64 pass: it may differ
    # from the dual-number pass's real part in the last bit).
    plain = sssfit.predict(small_scene, model, 0.01, 0.3, **rule, gradients=True)
    assert plain["error"] is None
    np.testing.assert_array_equal(plain["value"], p["value"])
    values = sssfit.predict(small_scene, model, 0.01, 0.3, **rule)["value"]
    np.testing.assert_allclose(values, p["value"], rtol=1e-14, atol=0)


def test_the_forward_model_under_a_tolerance_at_its_reference_is_predict(
    cli, small_scene_file: Path, small_scene: sssfit.Scene, tmp_path: Path
) -> None:
    out = tmp_path / "p.exr"
    cli("predict", "--scene", small_scene_file, "--model", "dipole", "--sigma-a", 0.02, "--sigma-s", 0.6,
        "--tolerance", "1e-4", "--gradients", "--out", out)
    exr = sssfit.read_exr(out)
    forward = sssfit.ForwardModel(small_scene, "dipole", (0.02, 0.6), tolerance=1e-4)
    assert "tolerance=0.0001" in repr(forward)
    value, jacobian = forward.image_and_jacobian(0.02, 0.6)
    p = sssfit.predict(small_scene, "dipole", 0.02, 0.6, tolerance=1e-4, gradients=True)
    np.testing.assert_array_equal(value, p["value"])
    np.testing.assert_array_equal(jacobian[..., 0], p["jacobian"][0])
    np.testing.assert_array_equal(jacobian[..., 1], p["jacobian"][1])
    assert_float_equal(value, exr["R"])
    assert_float_equal(jacobian[..., 0], exr["dL/dsigma_a"])
    assert_float_equal(jacobian[..., 1], exr["dL/dsigma_s"])
    # The sample set is fixed: away from the reference the image is still the same smooth function.
    np.testing.assert_allclose(forward.image(0.02, 0.6), value, rtol=1e-14, atol=0)


def test_fit_with_a_tolerance_equals_the_command_line(
    cli, small_scene_file: Path, small_scene: sssfit.Scene, tmp_path: Path
) -> None:
    observed = tmp_path / "obs.exr"
    cli("predict", "--scene", small_scene_file, "--model", "directional", "--sigma-a", 0.02, "--sigma-s", 0.5,
        "--tolerance", "1e-5", "--out", observed)
    report = tmp_path / "fit.json"
    cli("fit", "--scene", small_scene_file, "--model", "directional", "--observed", observed,
        "--tolerance", "1e-3", "--report", report)
    theirs = json.loads(report.read_text())
    ours = sssfit.fit(small_scene, "directional", observed, tolerance=1e-3)
    without_timings(theirs, ours)
    assert not differences(ours, theirs), differences(ours, theirs)
    c = ours["channels"][0]
    assert ours["tolerance"] == 1e-3 and c["converged"]
    value_error, gradient_error = c["estimated_error"]
    assert 0 < value_error <= 1e-3 and 0 < gradient_error <= 1e-2
    assert c["sigma_a"] == pytest.approx(0.02, rel=1e-3) and c["sigma_s"] == pytest.approx(0.5, rel=1e-3)
    # No rule given is the default, this tolerance.
    default = sssfit.fit(small_scene, "directional", observed)
    without_timings(default, ours)
    assert not differences(default, ours), differences(default, ours)
    # A fixed rule's report has no tolerance and no estimate.
    fixed = sssfit.fit(small_scene, "directional", observed, samples=256)
    assert fixed["tolerance"] is None and "estimated_error" not in fixed["channels"][0]


def test_sensitivity_with_a_tolerance_equals_the_command_line(cli, tmp_path: Path) -> None:
    cli("sensitivity", "--radii", "5", "--tolerance", "1e-3", "--out", tmp_path)
    theirs = json.loads((tmp_path / "sensitivity.json").read_text())
    scene = sssfit.Scene.paper_default(5.0)
    assert sorted(row["model"] for row in theirs) == ["dipole", "directional"]
    for row in theirs:
        ours = sssfit.sensitivity(scene, row["model"], 0.01, 0.3, tolerance=1e-3)
        assert ours == row
        # No rule given is the default, this tolerance; a fixed rule differs.
        assert ours == sssfit.sensitivity(scene, row["model"], 0.01, 0.3)
        assert ours != sssfit.sensitivity(scene, row["model"], 0.01, 0.3, samples=256)


def _calls(scene: sssfit.Scene, observed: np.ndarray, **settings):
    """Every function that builds a BSSRDF forward model, with integrator `settings`."""
    return {
        "predict": lambda: sssfit.predict(scene, "dipole", 0.01, 0.3, **settings),
        "ForwardModel": lambda: sssfit.ForwardModel(scene, "dipole", (0.01, 0.3), **settings),
        "fit": lambda: sssfit.fit(scene, "dipole", observed, **settings),
        "sensitivity": lambda: sssfit.sensitivity(scene, "dipole", 0.01, 0.3, **settings),
    }


@pytest.mark.parametrize("tolerance", [0.0, -1e-3, math.nan, math.inf, 1.0])
def test_a_bad_tolerance_is_the_command_lines_value_error(
    sssfit_bin: Path, small_scene_file: Path, small_scene: sssfit.Scene, tmp_path: Path, tolerance: float
) -> None:
    done = subprocess.run(
        [str(sssfit_bin), "predict", "--scene", str(small_scene_file), "--model", "dipole", "--sigma-a", "0.01",
         "--sigma-s", "0.3", f"--tolerance={tolerance}", "--out", str(tmp_path / "o.exr")],
        capture_output=True, text=True)
    assert done.returncode == 2, done.stderr
    assert not (tmp_path / "o.exr").exists()
    observed = np.ones(small_scene.shape)
    for name, call in _calls(small_scene, observed, tolerance=tolerance).items():
        with pytest.raises(ValueError, match="tolerance") as error:
            call()
        # The command line spells the setting as its option: `--tolerance 0` for `tolerance = 0`.
        theirs = cli_words(str(error.value))
        assert theirs in done.stderr, (name, str(error.value), done.stderr)


@pytest.mark.parametrize(
    "settings, cli_args",
    [
        ({"integrator": "qmc", "tolerance": 1e-3}, ["--integrator", "qmc", "--tolerance", "1e-3"]),
        ({"integrator": "mc", "tolerance": 1e-3}, ["--integrator", "mc", "--tolerance", "1e-3"]),
        ({"samples": 64, "tolerance": 1e-3}, ["--samples", "64", "--tolerance", "1e-3"]),
    ],
)
def test_tolerance_and_other_integrator_settings_are_refused_as_on_the_command_line(
    sssfit_bin: Path, small_scene_file: Path, small_scene: sssfit.Scene, tmp_path: Path, settings: dict, cli_args: list
) -> None:
    done = subprocess.run(
        [str(sssfit_bin), "predict", "--scene", str(small_scene_file), "--model", "dipole", "--sigma-a", "0.01",
         "--sigma-s", "0.3", *cli_args, "--out", str(tmp_path / "o.exr")],
        capture_output=True, text=True)
    assert done.returncode == 2 and "--tolerance" in done.stderr, done.stderr
    observed = np.ones(small_scene.shape)
    for name, call in _calls(small_scene, observed, **settings).items():
        with pytest.raises(ValueError, match="tolerance") as error:
            call()
        message = str(error.value)
        if "samples" in settings:
            # clap's own message for `conflicts_with`; ours names both arguments.
            assert "samples = 64 cannot be used with tolerance = 0.001" in message, (name, message)
        else:
            # The command line spells the setting as its option; the message is otherwise the same.
            theirs = cli_words(message)
            assert theirs in done.stderr, (name, message, done.stderr)


def test_the_error_estimate_needs_the_quadrature(small_scene: sssfit.Scene) -> None:
    with pytest.raises(ValueError, match="error needs the quadrature; qmc gives its standard errors"):
        sssfit.predict(small_scene, "dipole", 0.01, 0.3, integrator="qmc", samples=64, error=True)
