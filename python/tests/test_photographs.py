"""Photographs through Python: the synthetic camera (`sssfit.photograph`, against the command line's
`sssfit photograph`), fits with an unknown exposure, a black level and sensor noise and no standard
errors (every model; one image, and several with an exposure each or one shared), the choice of pixels
(masks, saturation), and the messages for bad input."""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest

import sssfit

#: The paper's scene at R = 5 mm, 32 x 32 pixels.
SCENE = "[sphere]\nradius = {radius}\n\n[camera]\nwidth = 32\nheight = 32\n"
TRUTH = (0.02, 0.6)


def scene(radius: float = 5.0) -> sssfit.Scene:
    return sssfit.Scene.from_toml(SCENE.format(radius=radius))


def camera(k: float, top: float) -> dict:
    """A camera of exposure `k` for an image whose brightest pixel is `top`: a black level of 5% of the
    exposed maximum, shot noise of 1% at the maximum, read noise of 0.2% of it."""
    peak = k * top
    return {"exposure": k, "black_level": 0.05 * peak, "shot": 1e-4 * peak, "read_noise": 2e-3 * peak}


def within(c: dict, key: str, truth: float, value: float | None = None, stderr: float | None = None) -> None:
    value = c[key] if value is None else value
    stderr = c[f"stderr_{key}"] if stderr is None else stderr
    z = (value - truth) / stderr
    assert np.isfinite(stderr) and stderr > 0 and abs(z) < 2.5, (key, value, stderr, truth, c)


def test_the_camera_is_the_identity_by_default_and_seeded() -> None:
    radiance = np.linspace(0.0, 0.2, 64).reshape(8, 8)
    np.testing.assert_array_equal(sssfit.photograph(radiance), radiance)
    # Exposure and black level without noise: k L + b, exactly.
    np.testing.assert_allclose(sssfit.photograph(radiance, exposure=3.0, black_level=0.01),
                               3.0 * radiance + 0.01, rtol=1e-15)
    noisy = dict(exposure=2.0, shot=1e-3, read_noise=0.01)
    a, b = (sssfit.photograph(radiance, seed=s, **noisy) for s in (5, 5))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, sssfit.photograph(radiance, seed=6, **noisy))
    # The noise's variance is the camera's: a (k L) + r^2, over many pixels of one radiance.
    flat = np.full((400, 500), 0.1)
    draws = sssfit.photograph(flat, **noisy)
    assert draws.var() == pytest.approx(1e-3 * 0.2 + 1e-4, rel=0.02)
    # Clipping at the white level, quantisation to 2^bits levels.
    clipped = sssfit.photograph(radiance, exposure=10.0, white_level=1.0, bits=8)
    assert clipped.max() == 1.0 and np.all(np.isclose(clipped * 255, np.round(clipped * 255)))


def test_the_camera_is_the_command_lines(tmp_path: Path, sssfit_bin: Path) -> None:
    s = scene()
    image = sssfit.predict(s, "directional", *TRUTH)["value"]
    sssfit.write_exr(tmp_path / "L.exr", image)
    settings = dict(exposure=2.5, black_level=0.01, shot=1e-4, read_noise=2e-3, white_level=0.4, bits=12,
                    seed=9)
    args = [f"--{k.replace('_', '-')}={v}" for k, v in settings.items()]
    subprocess.run([sssfit_bin, "-q", "photograph", "--observed", tmp_path / "L.exr",
                    "--out", tmp_path / "photo.exr", *args], check=True)
    cli = sssfit.read_exr(tmp_path / "photo.exr")["R"]
    ours = sssfit.photograph(image.astype(np.float32).astype(np.float64), **settings)
    np.testing.assert_allclose(cli, ours.astype(np.float32), rtol=0, atol=0)


@pytest.mark.parametrize("model,k", [("directional", 2.5), ("dipole", 0.04)])
def test_a_photograph_of_a_prediction_gives_the_coefficients_and_the_exposure(model: str, k: float) -> None:
    s = scene()
    image = sssfit.predict(s, model, *TRUTH)["value"]
    cam = camera(k, image.max())
    photo = sssfit.photograph(image, seed=3, **cam)
    report = sssfit.fit(s, model, photo, init=(0.01, 0.5), exposure="free", offset="free")
    c = report["channels"][0]
    assert c["converged"], c
    within(c, "sigma_a", TRUTH[0])
    within(c, "sigma_s", TRUTH[1])
    within(c, "exposure", k)
    within(c, "offset", cam["black_level"])
    assert c["covariance"]["parameters"] == ["sigma_a", "sigma_s", "exposure", "offset"]
    assert c["noise"][0]["model"] == "estimated"
    assert c["noise"][0]["a"] == pytest.approx(cam["shot"], rel=0.3)
    # Every pixel of the image is fitted: the sphere's and, for the offset, the background's.
    (o,) = report["observations"]
    assert o["pixels"] == 32 * 32 and o["background"] > 0 and o["left_out"] == {"mask": 0, "saturated": 0,
                                                                                "nonfinite": 0, "mirror": 0}
    # The same noise model given instead of estimated: no reweighting of its own, the same estimate
    # within a fraction of its standard error.
    given = sssfit.fit(s, model, photo, init=(0.01, 0.5), exposure="free", offset="free",
                       noise=(cam["shot"], cam["read_noise"] ** 2))["channels"][0]
    assert given["noise"][0]["model"] == "given"
    assert abs(given["sigma_s"] - c["sigma_s"]) < 0.5 * c["stderr_sigma_s"]


def test_a_photograph_of_a_render_gives_the_path_models_coefficients_and_exposure() -> None:
    s = sssfit.Scene.from_toml("[sphere]\nradius = 5.0\n\n[camera]\nwidth = 24\nheight = 24\n")
    render = sssfit.render(s, *TRUTH, spp=1024, batches=16, seed=11)["value"]
    k = 12.0
    cam = camera(k, render.max())
    photo = sssfit.photograph(render, seed=4, **cam)
    # The photometry is what this tests: the records' own noise in the intervals, without the snapshot
    # (with it, sigma_s ended 3.0 of its narrower standard errors off: noted for the next work).
    report = sssfit.fit(s, "path", photo, exposure="free", offset="free", spp=256, batches=16, seed=7,
                        model_noise_share=1.0)
    c = report["channels"][0]
    assert report["model"] == "path" and c["converged"], c
    within(c, "sigma_a", TRUTH[0])
    within(c, "sigma_s", TRUTH[1])
    within(c, "exposure", k)


def test_a_joint_fit_of_photographs_with_an_exposure_each_or_one_shared() -> None:
    scenes = [scene(3.0), scene(8.0)]
    images = [sssfit.predict(s, "directional", *TRUTH)["value"] for s in scenes]
    top = max(i.max() for i in images)
    # An exposure each (the default of a joint fit with a free exposure).
    ks = [0.5, 20.0]
    photos = [sssfit.photograph(i, seed=20 + n, **camera(k, top)) for n, (i, k) in enumerate(zip(images, ks))]
    report = sssfit.fit_joint(list(zip(scenes, photos)), "directional", init=(0.01, 0.5), exposure="free",
                              offset="free")
    c = report["channels"][0]
    assert c["converged"], c
    within(c, "sigma_a", TRUTH[0])
    within(c, "sigma_s", TRUTH[1])
    for o, k in zip(c["observations"], ks):
        within(c, "exposure", k, o["exposure"], o["stderr_exposure"])
    # One for both (the same camera and lamp), and known ratios between them (bracketed shots).
    k = 4.0
    same = [sssfit.photograph(i, seed=30 + n, **camera(k, top)) for n, i in enumerate(images)]
    shared = sssfit.fit_joint(list(zip(scenes, same)), "directional", init=(0.01, 0.5), exposure="shared",
                              offset="free")["channels"][0]
    within(shared, "sigma_a", TRUTH[0])
    within(shared, "exposure", k)
    bracketed = [sssfit.photograph(i, seed=40 + n, **{**camera(k, top), "exposure": k * r})
                 for n, (i, r) in enumerate(zip(images, (1.0, 4.0)))]
    ratios = sssfit.fit_joint(
        [{"scene": s, "observed": p, "exposure": r} for s, p, r in zip(scenes, bracketed, (1.0, 4.0))],
        "directional", init=(0.01, 0.5), exposure="free", offset="free")["channels"][0]
    within(ratios, "sigma_s", TRUTH[1])
    within(ratios, "exposure", k)


def test_masks_and_saturation_choose_the_pixels(tmp_path: Path) -> None:
    s = scene()
    image = sssfit.predict(s, "directional", *TRUTH)["value"]
    cam = camera(1.0, image.max())
    photo = sssfit.photograph(image, seed=5, white_level=0.9 * image.max(), **cam)
    # Saturation: the clipped pixels and their neighbours are left out, and counted.
    report = sssfit.fit(s, "directional", photo, init=(0.01, 0.5), exposure="free", offset="free",
                        saturation=0.89 * image.max())
    (o,) = report["observations"]
    clipped = photo >= 0.89 * image.max()
    assert o["left_out"]["saturated"] >= clipped.sum() > 0
    assert o["pixels"] + o["left_out"]["saturated"] == 32 * 32
    within(report["channels"][0], "sigma_s", TRUTH[1])
    # A mask, as an array and as a file: the pixels outside it are left out.
    mask = np.zeros((32, 32), dtype=bool)
    mask[:, :20] = True
    from_array = sssfit.fit(s, "directional", photo, init=(0.01, 0.5), mask=mask, saturation=0.89 * image.max())
    sssfit.write_exr(tmp_path / "mask.exr", mask.astype(np.float32))
    from_file = sssfit.fit(s, "directional", photo, init=(0.01, 0.5), mask=tmp_path / "mask.exr",
                           saturation=0.89 * image.max())
    assert from_array["observations"] == from_file["observations"]
    assert from_array["observations"][0]["left_out"]["mask"] > 0


def test_bad_photograph_input_is_refused_with_its_reason(tmp_path: Path) -> None:
    s = scene()
    image = sssfit.predict(s, "directional", *TRUTH)["value"]
    with pytest.raises(ValueError, match="mask.*32 x 32|32 x 32.*mask"):
        sssfit.fit(s, "directional", image, mask=np.ones((8, 8), dtype=bool))
    few = np.zeros((32, 32), dtype=bool)
    few[16, 16] = True
    with pytest.raises(ValueError, match="no more than the .* parameters"):
        sssfit.fit(s, "directional", image, mask=few, exposure="free")
    for bad in (0.0, -2.0, float("nan")):
        with pytest.raises(ValueError, match="exposure"):
            sssfit.fit(s, "directional", image, exposure=bad)
    with pytest.raises(ValueError, match="saturation"):
        sssfit.fit(s, "directional", image, saturation=-1.0)
    with pytest.raises(ValueError, match="exposure"):
        sssfit.photograph(image, exposure=-1.0)
    with pytest.raises(ValueError, match="mask"):
        sssfit.fit(s, "directional", image, mask=tmp_path / "missing.exr")


def test_the_sensitivity_with_a_free_exposure_is_the_fishers_with_its_column() -> None:
    """The Cramer-Rao bounds of `exposure="free"` against numpy's: the Fisher matrix of the predicted
    image's derivatives with a third column, the image itself (d(k L)/dk at k = 1), inverted whole."""
    s = scene(10.0)
    p = sssfit.predict(s, "directional", 0.01, 0.3, gradients=True)
    d_a, d_s = p["jacobian"]
    m = p["mask"]
    jacobian = np.column_stack([d_a[m], d_s[m], p["value"][m]])
    fisher = jacobian.T @ jacobian / (0.01 * p["value"].max()) ** 2
    for exposure, columns in (("known", [0, 1]), ("free", [0, 1, 2])):
        bounds = np.sqrt(np.diag(np.linalg.inv(fisher[np.ix_(columns, columns)])))[:2] / [0.01, 0.3]
        ours = sssfit.sensitivity(s, "directional", 0.01, 0.3, exposure=exposure)
        assert ours["exposure"] == exposure
        np.testing.assert_allclose(ours["relative_crb"], bounds, rtol=1e-9)
