"""What the command line has, Python has: joint fits (the path model too), the design search, the
sensitivity of several radii and of a set, and the image predicted at a fit's estimate; each against the
command line's own output, or against the truth it was made from."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import sssfit

from test_core import differences, without_timings

#: Two spheres of one material: the paper's scene at R = 3 and 8 mm, 20 x 20 pixels.
SPHERES = [
    "[sphere]\nradius = 3.0\n\n[camera]\nwidth = 20\nheight = 20\n",
    "[sphere]\nradius = 8.0\n\n[camera]\nwidth = 20\nheight = 20\n",
]


@pytest.fixture(scope="module")
def two_scenes() -> list[sssfit.Scene]:
    return [sssfit.Scene.from_toml(t) for t in SPHERES]


def test_a_joint_fit_recovers_two_predicted_images(two_scenes: list[sssfit.Scene]) -> None:
    truth = (0.02, 0.6)
    images = [sssfit.predict(s, "directional", *truth)["value"] for s in two_scenes]
    report = sssfit.fit_joint(list(zip(two_scenes, images)), "directional", init=(0.05, 1.0))
    c = report["channels"][0]
    assert c["converged"], c
    assert c["sigma_a"] == pytest.approx(truth[0], rel=1e-6) and c["sigma_s"] == pytest.approx(truth[1], rel=1e-6)
    # Each observation's share, named by default in order; the report lists the observations.
    assert [o["name"] for o in c["observations"]] == ["observation 1", "observation 2"]
    assert [o["radius"] for o in report["observations"]] == [3.0, 8.0]
    assert sum(o["pixels"] for o in c["observations"]) == c["pixels"]
    # The same fit from dicts with names, and with the predictions at the estimate.
    named = sssfit.fit_joint(
        [{"scene": s, "observed": v, "name": f"R{s.radius}"} for s, v in zip(two_scenes, images)],
        "directional", init=(0.05, 1.0), prediction=True)
    assert [o["name"] for o in named["channels"][0]["observations"]] == ["R3.0", "R8.0"]
    for image, predicted in zip(images, named["predictions"]):
        np.testing.assert_allclose(predicted, image, rtol=1e-5, atol=1e-9 * image.max())


def test_a_joint_path_fit_measures_two_renders_within_its_standard_errors(two_scenes: list[sssfit.Scene]) -> None:
    truth = (0.02, 0.6)
    renders = [sssfit.render(s, *truth, spp=256, batches=16, seed=3 + k) for k, s in enumerate(two_scenes)]
    observations = [(s, r["value"], r["stderr"]) for s, r in zip(two_scenes, renders)]
    report = sssfit.fit_joint(observations, "path", spp=256, batches=16, seed=7)
    c = report["channels"][0]
    assert report["model"] == "path" and c["converged"], c
    assert len(c["observations"]) == 2 and c["path"]["records"][-1] == 256
    for key, t in zip(("sigma_a", "sigma_s"), truth):
        z = (c[key] - t) / c[f"stderr_{key}"]
        assert abs(z) < 4.0, (key, c[key], c[f"stderr_{key}"], c)
    # The two images say more than either alone.
    alone = sssfit.fit(two_scenes[0], "path", renders[0]["value"], stderr=renders[0]["stderr"], spp=256, batches=16, seed=7)
    assert c["stderr_sigma_s"] < alone["channels"][0]["stderr_sigma_s"]


def test_a_joint_fit_equals_the_command_line(cli, two_scenes: list[sssfit.Scene], tmp_path: Path) -> None:
    args = []
    for k, toml in enumerate(SPHERES):
        scene, observed = tmp_path / f"s{k}.toml", tmp_path / f"o{k}.exr"
        scene.write_text(toml)
        cli("predict", "--scene", scene, "--model", "dipole", "--sigma-a", 0.01, "--sigma-s", 0.5, "--out", observed)
        args += ["--scene", scene, "--observed", observed]
    report = tmp_path / "fit.json"
    cli("fit", *args, "--model", "dipole", "--report", report, "--prediction", tmp_path / "pred.exr")
    theirs = json.loads(report.read_text())
    pairs = [(s, tmp_path / f"o{k}.exr") for k, s in enumerate(two_scenes)]
    ours = sssfit.fit_joint(pairs, "dipole", prediction=True)
    predictions = ours.pop("predictions")
    without_timings(theirs, ours)
    assert not differences(ours, theirs), differences(ours, theirs)
    # The predicted images are the command line's --prediction files (to float precision).
    for k, image in enumerate(predictions):
        exr = sssfit.read_exr(tmp_path / f"pred-{k + 1}.exr")
        np.testing.assert_allclose(image, exr["R"], rtol=2.0**-22, atol=2.0**-30 * image.max())


def test_a_joint_fit_names_its_bad_observation(two_scenes: list[sssfit.Scene]) -> None:
    good = np.ones(two_scenes[0].shape)
    with pytest.raises(ValueError, match=r"observation 2 \(`observation 2`\): observed is 12 x 20 pixels"):
        sssfit.fit_joint([(two_scenes[0], good), (two_scenes[1], np.ones((20, 12)))], "dipole")
    with pytest.raises(ValueError, match="at least one"):
        sssfit.fit_joint([], "dipole")
    with pytest.raises(ValueError, match="expected \\(scene, observed\\)"):
        sssfit.fit_joint([(two_scenes[0],)], "dipole")


def test_the_prediction_of_a_fit_is_the_command_lines(cli, small_scene_file: Path, small_scene: sssfit.Scene, tmp_path: Path) -> None:
    observed = tmp_path / "obs.exr"
    cli("predict", "--scene", small_scene_file, "--model", "directional", "--sigma-a", 0.02, "--sigma-s", 0.5, "--out", observed)
    cli("fit", "--scene", small_scene_file, "--model", "directional", "--observed", observed, "--report", tmp_path / "r.json",
        "--prediction", tmp_path / "p.exr")
    ours = sssfit.fit(small_scene, "directional", observed, prediction=True)["prediction"]
    theirs = sssfit.read_exr(tmp_path / "p.exr")["R"]
    np.testing.assert_allclose(ours, theirs, rtol=2.0**-22, atol=2.0**-30 * ours.max())
    # An RGB observation predicts (height, width, 3).
    truth = sssfit.predict(small_scene, "dipole", 0.02, 0.5)["value"]
    rgb = np.stack([truth, 1.5 * truth, 2.0 * truth], axis=-1)
    assert sssfit.fit(small_scene, "dipole", rgb, prediction=True)["prediction"].shape == (24, 24, 3)


def test_design_returns_the_command_lines_ranking(cli, tmp_path: Path) -> None:
    cli("design", "--radii", "1,20,100", "--size", 12, "--samples", 64, "--out", tmp_path)
    theirs = json.loads((tmp_path / "design.json").read_text())
    ours = sssfit.design([1.0, 20.0, 100.0], size=12, samples=64)
    assert [d["labels"] for d in ours["designs"]] == [d["labels"] for d in theirs["designs"]]
    assert ours == theirs
    with pytest.raises(ValueError, match="sizes = 4: a design of 4 images from 3 candidates"):
        sssfit.design([1.0, 20.0, 100.0], size=12, sizes=[4])
    with pytest.raises(ValueError, match="noise = 0: must be a positive fraction"):
        sssfit.design([1.0], size=12, sizes=[1], noise=0.0)


def test_the_sensitivity_of_several_radii_and_of_their_set_is_the_command_lines(cli, tmp_path: Path) -> None:
    cli("sensitivity", "--radii", "2,10", "--samples", 64, "--joint", "--out", tmp_path)
    rows = json.loads((tmp_path / "sensitivity.json").read_text())
    joint = json.loads((tmp_path / "sensitivity_joint.json").read_text())
    ours = sssfit.sensitivity_sweep([2.0, 10.0], samples=64, joint=True)
    assert ours["rows"] == rows and ours["joint"] == joint
    assert sssfit.sensitivity_sweep([2.0], samples=64)["joint"] is None
    # A set of any scenes: here the same two radii, labelled as the command line labels them.
    scenes = [sssfit.Scene.paper_default(r) for r in (2.0, 10.0)]
    for theirs in joint:
        ours = sssfit.sensitivity_set(scenes, theirs["model"], 0.01, 0.3, samples=64, labels=["R2", "R10"])
        assert ours == theirs
    with pytest.raises(ValueError, match="radii = -1: is not a positive radius"):
        sssfit.sensitivity_sweep([-1.0])
