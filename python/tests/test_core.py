"""The numpy API against the command line (values to float precision, the same error messages), and
against independent values (finite differences, the mask's geometry)."""

from __future__ import annotations

import json
import math
import subprocess
import threading
from pathlib import Path

import numpy as np
import pytest

import sssfit

from conftest import ROOT, SMALL_TOML, cli_words


def differences(a, b, path: str = "") -> list[str]:
    """The fields where two reports differ, as `path: ours != theirs`."""
    if isinstance(a, dict) and isinstance(b, dict):
        keys = sorted(set(a) | set(b))
        return [d for k in keys for d in differences(a.get(k), b.get(k), f"{path}.{k}")]
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        return [d for i, (x, y) in enumerate(zip(a, b)) for d in differences(x, y, f"{path}[{i}]")]
    return [] if a == b else [f"{path}: {a!r} != {b!r}"]


def without_timings(*reports: dict) -> None:
    """Remove the wall times from fit reports, in place (a path fit's record and start times too): the
    fields in which two runs of the same fit may differ."""
    for r in reports:
        r.pop("wall_seconds", None)
        for c in r["channels"]:
            for key in ("wall_seconds", "record_seconds", "start_seconds"):
                c.pop(key, None)
                if c.get("path"):
                    c["path"].pop(key, None)


def assert_float_equal(ours: np.ndarray, exr: np.ndarray) -> None:
    """``ours`` (float64) equals a channel of the command line's EXR file (float32) to float
    precision: within two float32 units in the last place, relative to the channel's largest value
    where the values cross zero."""
    theirs = np.asarray(exr, np.float64)
    assert ours.shape == theirs.shape
    scale = np.abs(theirs).max()
    np.testing.assert_allclose(ours, theirs, rtol=2.0**-22, atol=2.0**-30 * scale)


# ---- scenes and materials ---------------------------------------------------------------------------


def test_the_forms_of_a_scene_agree(tmp_path: Path) -> None:
    path = tmp_path / "s.toml"
    path.write_text(SMALL_TOML)
    a = sssfit.Scene.from_toml(SMALL_TOML)
    b = sssfit.Scene(sphere={"radius": 5.0}, camera={"width": 24, "height": 24})
    c = sssfit.Scene.from_file(path)
    d = sssfit.Scene.from_toml(a.to_toml())
    assert a == b == c == d
    assert sssfit.Scene.paper_default(5.0) == sssfit.Scene(sphere={"radius": 5})
    assert a.shape == (24, 24) and a.radius == 5.0 and a.eta == 1.33 and a.g == 0.0
    assert a.light == "directional" and a.camera == "orthographic"
    # numpy values are accepted as TOML values.
    e = sssfit.Scene(sphere={"radius": np.float64(5.0), "center": np.zeros(3)}, camera={"width": np.int64(24), "height": 24})
    assert e == a


def test_the_mask_is_the_disk_of_the_sphere(small_scene: sssfit.Scene) -> None:
    # Orthographic view of extent 2.2 R: pixel centres within R of the centre, in units of the extent.
    mask = small_scene.mask()
    n = 24
    u = (np.arange(n) + 0.5) / n - 0.5
    disk = (u[None, :] ** 2 + u[:, None] ** 2) < (1 / 2.2) ** 2
    assert mask.dtype == np.bool_ and (mask == disk).all()


@pytest.mark.parametrize(
    "sections, key",
    [
        ({"sphere": {"radius": 5.0}, "camera": {"width": 0}}, "`camera.width`"),
        ({"sphere": {"radius": -1.0}}, "`sphere.radius`"),
        ({"sphere": {"radius": 5.0}, "light": {"kind": "laser"}}, "`light.kind`"),
        ({"sphere": {"radius": 5.0}, "camera": {"up": [1 / math.sqrt(2), 0, 1 / math.sqrt(2)]}}, "`camera.up`"),
        ({"camera": {"width": 8}}, "`sphere.radius` is missing"),
        ({"sphere": {"radius": 5.0, "colour": 1}}, "unknown field `colour`"),
        ({"sphere": {"radius": 5.0}, "camera": {"width": 2.5}}, "invalid type"),
        ({"sphere": {"radius": 5.0}, "camera": {"width": object()}}, "`camera.width`"),
    ],
)
def test_a_bad_scene_is_a_value_error_naming_the_key(sections: dict, key: str) -> None:
    with pytest.raises(ValueError, match=key.replace("(", r"\(")):
        sssfit.Scene(**sections)


def test_a_missing_scene_file_is_a_value_error(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="cannot read the scene"):
        sssfit.Scene.from_file(tmp_path / "missing.toml")


def test_material() -> None:
    m = sssfit.Material(0.01, 0.3)
    c = m.coefficients()
    assert (m.sigma_a, m.sigma_s, m.g, m.eta) == (0.01, 0.3, 0.0, 1.33)
    assert c["sigma_t_p"] == pytest.approx(0.31, rel=1e-15)
    assert c["sigma_tr"] == pytest.approx(math.sqrt(3 * 0.01 * 0.31), rel=1e-15)
    with pytest.raises(ValueError, match="sigma_a = -1 is out of range"):
        sssfit.Material(-1.0, 0.3)
    with pytest.raises(ValueError, match="g = 1 is out of range"):
        sssfit.Material(0.01, 0.3, g=1.0)
    with pytest.raises(ValueError, match="sigma_s = NaN is not a finite number"):
        sssfit.Material(0.01, float("nan"))


def test_a_kernel_pinned_by_the_environment_is_checked_as_on_the_command_line(
        monkeypatch: pytest.MonkeyPatch) -> None:
    scene = sssfit.Scene.from_toml(SMALL_TOML)
    # A name that is no kernel's: a ValueError naming it, from every entry point that computes.
    monkeypatch.setenv("SSSFIT_KERNEL", "avx9000")
    for call in (lambda: sssfit.predict(scene, "directional", 0.01, 0.3),
                 lambda: sssfit.render(scene, 0.01, 0.3, spp=16, batches=2),
                 lambda: sssfit.fit(scene, "directional", np.zeros((24, 24)))):
        with pytest.raises(ValueError, match="SSSFIT_KERNEL=avx9000: "):
            call()
    # The scalar kernel, which every CPU runs, gives the detected kernel's image to rounding.
    monkeypatch.setenv("SSSFIT_KERNEL", "scalar")
    scalar = sssfit.predict(scene, "directional", 0.01, 0.3)["value"]
    monkeypatch.delenv("SSSFIT_KERNEL")
    detected = sssfit.predict(scene, "directional", 0.01, 0.3)["value"]
    np.testing.assert_allclose(scalar, detected, rtol=1e-12, atol=0)


# ---- the forward model ------------------------------------------------------------------------------


@pytest.mark.parametrize("model", ["directional", "dipole"])
@pytest.mark.parametrize("integrator", ["quadrature", "qmc"])
def test_predict_equals_the_command_line(
    cli, small_scene_file: Path, small_scene: sssfit.Scene, tmp_path: Path, model: str, integrator: str
) -> None:
    out = tmp_path / "p.exr"
    samples = ["--samples", "64"] if integrator == "qmc" else []
    cli("predict", "--scene", small_scene_file, "--model", model, "--sigma-a", 0.01, "--sigma-s", 0.3,
        "--integrator", integrator, *samples, "--gradients", "--out", out)
    exr = sssfit.read_exr(out)
    p = sssfit.predict(small_scene, model, 0.01, 0.3, integrator=integrator,
                       samples=64 if integrator == "qmc" else None, gradients=True)
    assert sorted(exr) == sorted(["B", "G", "R", "dL/dsigma_a", "dL/dsigma_s"] + (["stderr"] if integrator == "qmc" else []))
    for c in "RGB":
        assert_float_equal(p["value"], exr[c])
    assert_float_equal(p["jacobian"][0], exr["dL/dsigma_a"])
    assert_float_equal(p["jacobian"][1], exr["dL/dsigma_s"])
    if integrator == "qmc":
        assert_float_equal(p["stderr"], exr["stderr"])
    else:
        assert p["stderr"] is None
    assert (p["mask"] == small_scene.mask()).all()
    assert p["value"][~p["mask"]].max() == 0.0 and p["value"].max() > 0.0


def test_the_forward_model_at_its_reference_is_predict(small_scene: sssfit.Scene, small_forward: sssfit.ForwardModel) -> None:
    p = sssfit.predict(small_scene, "directional", 0.01, 0.3, gradients=True)
    image = small_forward.image(0.01, 0.3)
    value, jacobian = small_forward.image_and_jacobian(0.01, 0.3)
    assert image.shape == (24, 24) and jacobian.shape == (24, 24, 2)
    # The dual-number pass's real part may differ from the f64 pass in the last bit.
    np.testing.assert_allclose(image, p["value"], rtol=1e-14, atol=0)
    np.testing.assert_array_equal(value, p["value"])
    np.testing.assert_array_equal(jacobian[..., 0], p["jacobian"][0])
    np.testing.assert_array_equal(jacobian[..., 1], p["jacobian"][1])


def test_the_jacobian_is_the_derivative(small_forward: sssfit.ForwardModel) -> None:
    # Central differences of the (smooth, fixed-sample-set) image, against the dual-number Jacobian.
    a, s = 0.012, 0.35
    _, jacobian = small_forward.image_and_jacobian(a, s)
    for k, (da, ds) in enumerate([(1e-6 * a, 0.0), (0.0, 1e-6 * s)]):
        h = da + ds
        fd = (small_forward.image(a + da, s + ds) - small_forward.image(a - da, s - ds)) / (2 * h)
        scale = np.abs(jacobian[..., k]).max()
        np.testing.assert_allclose(fd, jacobian[..., k], rtol=1e-6, atol=1e-8 * scale)


def test_batches_broadcast(small_forward: sssfit.ForwardModel) -> None:
    a = np.array([[0.005], [0.01], [0.02]])  # (3, 1)
    s = np.array([0.2, 0.4])  # (2,)
    images = small_forward.image(a, s)
    values, jacobians = small_forward.image_and_jacobian(a, s)
    assert images.shape == (3, 2, 24, 24) and jacobians.shape == (3, 2, 24, 24, 2)
    for i in range(3):
        for j in range(2):
            one = small_forward.image(a[i, 0], s[j])
            np.testing.assert_array_equal(images[i, j], one)
            np.testing.assert_allclose(values[i, j], one, rtol=1e-14, atol=0)
            np.testing.assert_array_equal(jacobians[i, j], small_forward.image_and_jacobian(a[i, 0], s[j])[1])
    with pytest.raises(ValueError, match="do not broadcast"):
        small_forward.image(np.zeros(3) + 0.01, np.zeros(2) + 0.3)
    with pytest.raises(ValueError, match=r"at flat index 1: material: sigma_a = -1 is out of range"):
        small_forward.image([0.01, -1.0], 0.3)


def test_the_rust_buffers_are_not_copied(small_scene: sssfit.Scene, small_forward: sssfit.ForwardModel) -> None:
    p = sssfit.predict(small_scene, "dipole", 0.01, 0.3, gradients=True)
    batch = small_forward.image_and_jacobian([0.01, 0.02], 0.3)
    for array in (p["value"], *p["jacobian"], small_forward.image(0.01, 0.3), *small_forward.image_and_jacobian(0.01, 0.3), *batch):
        # numpy does not own the memory: its base is the Rust vector's container, not another array.
        assert not array.flags.owndata
        assert not isinstance(array.base, np.ndarray)
        assert type(array.base).__name__ == "PySliceContainer"


def test_the_path_model_is_the_renderers_paths_reweighted(small_scene: sssfit.Scene) -> None:
    # At its reference the path model is the render of the same paths (its contributions are stored in
    # float32: equal to about 1e-6) in the upper half of the image, which it traces (the lower half is
    # the mirror image); its Jacobian is the derivative of the reweighted estimate (central
    # differences) and, at the reference, the renderer's own derivative estimate from those paths.
    forward = sssfit.ForwardModel(small_scene, "path", (0.01, 0.3), spp=32, batches=4, seed=5)
    assert forward.model == "path" and forward.trusts(0.01, 0.3) and not forward.trusts(1.0, 0.3)
    rendered = sssfit.render(small_scene, 0.01, 0.3, spp=32, batches=4, seed=5, gradients=True)
    value, jacobian = forward.image_and_jacobian(0.01, 0.3)
    np.testing.assert_array_equal(value[12:], value[:12][::-1])
    upper = slice(0, 12)
    scale = rendered["value"].max()
    np.testing.assert_allclose(forward.image(0.01, 0.3)[upper], rendered["value"][upper], rtol=1e-5, atol=1e-7 * scale)
    np.testing.assert_allclose(value[upper], rendered["value"][upper], rtol=1e-5, atol=1e-7 * scale)
    for k in range(2):
        d = rendered["jacobian"][k][upper]
        np.testing.assert_allclose(jacobian[upper, :, k], d, rtol=1e-5, atol=1e-7 * np.abs(d).max())
    a, s = 0.012, 0.33
    _, jacobian = forward.image_and_jacobian(a, s)
    for k, (da, ds) in enumerate([(1e-6 * a, 0.0), (0.0, 1e-6 * s)]):
        fd = (forward.image(a + da, s + ds) - forward.image(a - da, s - ds)) / (2 * (da + ds))
        np.testing.assert_allclose(fd, jacobian[..., k], rtol=1e-6, atol=1e-9 * np.abs(jacobian[..., k]).max())
    with pytest.raises(ValueError, match="batches = 1"):
        sssfit.ForwardModel(small_scene, "path", (0.01, 0.3), spp=32, batches=1)


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda s: sssfit.predict(s, "tabulated", 0.01, 0.3), "unknown model `tabulated`"),
        (lambda s: sssfit.predict(s, "path", 0.01, 0.3), "unknown model `path`: expected `directional` or `dipole`"),
        (lambda s: sssfit.ForwardModel(s, "tabulated", (0.01, 0.3)), "expected `directional`, `dipole` or `path`"),
        (lambda s: sssfit.predict(s, "dipole", 0.01, 0.3, integrator="euler"), "unknown integrator `euler`"),
        (lambda s: sssfit.predict(s, "dipole", 0.01, 0.3, samples=3), "needs between 8 and"),
        (lambda s: sssfit.predict(s, "dipole", 0.01, 0.3, samples=-3), "samples = -3"),
        (lambda s: sssfit.predict(s, "dipole", float("inf"), 0.3), "sigma_a = inf is not a finite number"),
        (lambda s: sssfit.ForwardModel(s, "dipole", (0.01, 0.0)), "reference: material: sigma_s = 0 is out of range"),
        (lambda s: sssfit.predict(sssfit.Scene(sphere={"radius": 5}, light={"kind": "constant"}), "dipole", 0.01, 0.3), "needs a directional light"),
    ],
)
def test_bad_input_to_the_forward_model_is_a_value_error(small_scene: sssfit.Scene, call, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        call(small_scene)


def test_the_messages_are_the_command_lines(sssfit_bin: Path, small_scene_file: Path, small_scene: sssfit.Scene, tmp_path: Path) -> None:
    cases = [
        (["predict", "--scene", small_scene_file, "--model", "dipole", "--sigma-a", "-1", "--sigma-s", "0.3"],
         lambda: sssfit.predict(small_scene, "dipole", -1.0, 0.3)),
        (["predict", "--scene", small_scene_file, "--model", "dipole", "--sigma-a", "0.01", "--sigma-s", "0.3", "--samples", "3"],
         lambda: sssfit.predict(small_scene, "dipole", 0.01, 0.3, samples=3)),
        (["render", "--scene", small_scene_file, "--sigma-a", "0.01", "--sigma-s", "0.3", "--spp", "10", "--batches", "4"],
         lambda: sssfit.render(small_scene, 0.01, 0.3, spp=10, batches=4)),
        (["fit", "--scene", small_scene_file, "--model", "dipole", "--observed", tmp_path / "missing.exr"],
         lambda: sssfit.fit(small_scene, "dipole", tmp_path / "missing.exr")),
    ]
    for args, call in cases:
        done = subprocess.run([str(sssfit_bin), *map(str, args), "--out" if args[0] != "fit" else "--report", str(tmp_path / ("o.exr" if args[0] != "fit" else "r.json"))],
                              capture_output=True, text=True)
        assert done.returncode == 2, done.stderr
        with pytest.raises(ValueError) as error:
            call()
        message = str(error.value)
        # The command line spells the settings as its options; the message is otherwise the same.
        assert cli_words(message) in done.stderr, (message, done.stderr)


# ---- BSSRDF queries ---------------------------------------------------------------------------------


@pytest.mark.parametrize("model", ["directional", "dipole"])
def test_bssrdf_equals_the_command_line(cli, model: str) -> None:
    path = ROOT / "examples" / "queries.json"
    theirs = json.loads(cli("bssrdf", "--model", model, "--queries", path))
    ours = sssfit.bssrdf(model, json.loads(path.read_text()))
    for field in ("sd", "s", "dsd_dsigma_a", "dsd_dsigma_s", "ds_dsigma_a", "ds_dsigma_s"):
        assert ours[field].dtype == np.float64
        # JSON carries every f64 exactly.
        np.testing.assert_array_equal(ours[field], [q[field] for q in theirs])


def test_bssrdf_columns_equal_rows() -> None:
    rows = json.loads((ROOT / "examples" / "queries.json").read_text())
    columns = {k: np.array([q[k] for q in rows]) for k in rows[0]}
    columns["g"] = rows[0]["g"]  # a scalar broadcasts
    for q in rows:
        q["g"] = rows[0]["g"]
    a, b = sssfit.bssrdf("directional", rows), sssfit.bssrdf("directional", columns)
    for field in a:
        np.testing.assert_array_equal(a[field], b[field])


def test_a_bad_query_names_its_index_and_field(sssfit_bin: Path, tmp_path: Path) -> None:
    good = json.loads((ROOT / "examples" / "queries.json").read_text())[0]
    bad = [good, dict(good, eta=-1.0)]
    path = tmp_path / "q.json"
    path.write_text(json.dumps(bad))
    done = subprocess.run([str(sssfit_bin), "bssrdf", "--model", "dipole", "--queries", str(path)], capture_output=True, text=True)
    assert done.returncode == 2
    with pytest.raises(ValueError) as error:
        sssfit.bssrdf("dipole", bad)
    assert str(error.value).startswith("query 1: field `eta`")
    assert str(error.value) in done.stderr
    with pytest.raises(ValueError, match="query 0: field `sigma_a`: NaN is not a finite number"):
        sssfit.bssrdf("dipole", [dict(good, sigma_a=float("nan"))])
    with pytest.raises(ValueError, match="query 0: field `xo`: inf is not a finite number"):
        sssfit.bssrdf("dipole", [dict(good, xo=[0.0, float("inf"), 0.0])])
    with pytest.raises(ValueError, match="query 0: field `ni`: .* has zero length"):
        sssfit.bssrdf("dipole", [dict(good, ni=[0, 0, 0])])
    with pytest.raises(ValueError, match="query 0: field `sd`: unknown field"):
        sssfit.bssrdf("dipole", [dict(good, sd=1.0)])
    with pytest.raises(ValueError, match="not a JSON array"):
        sssfit.bssrdf("dipole", 3)


# ---- the renderer -----------------------------------------------------------------------------------


def test_render_equals_the_command_line(cli, small_scene_file: Path, small_scene: sssfit.Scene, tmp_path: Path) -> None:
    out = tmp_path / "r.exr"
    cli("render", "--scene", small_scene_file, "--sigma-a", 0.01, "--sigma-s", 0.3, "--spp", 32, "--batches", 4, "--seed", 7, "--gradients", "--out", out)
    exr = sssfit.read_exr(out)
    r = sssfit.render(small_scene, 0.01, 0.3, spp=32, batches=4, seed=7, gradients=True)
    assert_float_equal(r["value"], exr["R"])
    assert_float_equal(r["stderr"], exr["stderr"])
    for k, name in enumerate(["dL/dsigma_a", "dL/dsigma_s"]):
        assert_float_equal(r["jacobian"][k], exr[name])
        assert_float_equal(r["jacobian_stderr"][k], exr[name + ".stderr"])
    # The radiance does not depend on whether the derivatives are estimated too.
    plain = sssfit.render(small_scene, 0.01, 0.3, spp=32, batches=4, seed=7)
    np.testing.assert_array_equal(plain["value"], r["value"])
    assert "jacobian" not in plain
    assert (r["batches"], r["spp"]) == (4, 32)
    assert r["truncation"]["k"] >= 3 and 0 <= r["truncation"]["dropped"] < 1e-6
    # The same image whatever the thread count.
    one = sssfit.render(small_scene, 0.01, 0.3, spp=32, batches=4, seed=7, threads=1)
    np.testing.assert_array_equal(one["value"], r["value"])


def test_render_errors(small_scene: sssfit.Scene) -> None:
    with pytest.raises(ValueError, match="batches = 1: at least 2 batches"):
        sssfit.render(small_scene, 0.01, 0.3, spp=8, batches=1)
    with pytest.raises(ValueError, match="max_order = 0: must be at least 1"):
        sssfit.render(small_scene, 0.01, 0.3, max_order=0)
    with pytest.raises(ValueError, match="time_limit = -1"):
        sssfit.render(small_scene, 0.01, 0.3, time_limit=-1.0)
    with pytest.raises(ValueError, match="threads = 0"):
        sssfit.render(small_scene, 0.01, 0.3, threads=0)


# ---- fits and the sensitivity analysis -------------------------------------------------------------


def test_fit_equals_the_command_line(cli, small_scene_file: Path, small_scene: sssfit.Scene, tmp_path: Path) -> None:
    observed = tmp_path / "obs.exr"
    cli("predict", "--scene", small_scene_file, "--model", "directional", "--sigma-a", 0.02, "--sigma-s", 0.5, "--out", observed)
    report = tmp_path / "fit.json"
    cli("fit", "--scene", small_scene_file, "--model", "directional", "--observed", observed, "--report", report)
    theirs = json.loads(report.read_text())
    ours = sssfit.fit(small_scene, "directional", observed)
    without_timings(theirs, ours)
    assert not differences(ours, theirs), differences(ours, theirs)
    c = ours["channels"][0]
    assert c["converged"] and c["name"] == "R,G,B"
    # The observation is float32: the estimate is the truth to about float precision.
    assert c["sigma_a"] == pytest.approx(0.02, rel=1e-5) and c["sigma_s"] == pytest.approx(0.5, rel=1e-5)


def test_path_fit_equals_the_command_line(cli, small_scene_file: Path, small_scene: sssfit.Scene, tmp_path: Path) -> None:
    observed = tmp_path / "obs.exr"
    cli("render", "--scene", small_scene_file, "--sigma-a", 0.01, "--sigma-s", 0.3, "--spp", 64, "--batches", 4, "--out", observed)
    report = tmp_path / "fit.json"
    cli("fit", "--scene", small_scene_file, "--model", "path", "--spp", 64, "--batches", 4, "--observed", observed, "--report", report)
    theirs = json.loads(report.read_text())
    ours = sssfit.fit(small_scene, "path", observed, spp=64, batches=4)
    without_timings(theirs, ours)
    assert not differences(ours, theirs), differences(ours, theirs)
    records = ours["channels"][0]["path"]["records"]
    assert ours["model"] == "path" and records and all(0 < spp <= 64 for spp in records)
    with pytest.raises(ValueError, match=r"spp = 60: must be a positive multiple of the batches \(16\)"):
        sssfit.fit(small_scene, "path", observed, spp=60)


def test_fit_of_arrays(small_scene: sssfit.Scene) -> None:
    truth = sssfit.predict(small_scene, "dipole", 0.02, 0.5)["value"]
    report = sssfit.fit(small_scene, "dipole", truth, method="lbfgs")
    c = report["channels"][0]
    assert report["model"] == "dipole" and report["method"] == "lbfgs" and not report["weighted"]
    assert c["sigma_a"] == pytest.approx(0.02, rel=1e-6) and c["sigma_s"] == pytest.approx(0.5, rel=1e-6)
    # Three different channels are fitted one by one; standard errors weight the pixels.
    rgb = np.stack([truth, 1.5 * truth, 2.0 * truth], axis=-1)
    report = sssfit.fit(small_scene, "dipole", rgb, stderr=np.full(truth.shape, 1e-3))
    assert [c["name"] for c in report["channels"]] == ["R", "G", "B"] and report["weighted"]


def test_fit_errors(small_scene: sssfit.Scene) -> None:
    image = np.ones((24, 24))
    with pytest.raises(ValueError, match="observed is 12 x 24 pixels but the scene's camera is 24 x 24"):
        sssfit.fit(small_scene, "dipole", np.ones((24, 12)))
    with pytest.raises(ValueError, match="observed has shape"):
        sssfit.fit(small_scene, "dipole", np.ones((24, 24, 2)))
    nan = image.copy()
    nan[12, 12] = np.nan
    with pytest.raises(ValueError, match="1 sphere pixels with a non-finite value .* row 12, column 12"):
        sssfit.fit(small_scene, "dipole", nan)
    # The way out, in Python's keyword (the command line's is --ignore-nonfinite).
    with pytest.raises(ValueError, match="pass ignore_nonfinite=True to leave them out"):
        sssfit.fit(small_scene, "dipole", nan)
    truth = sssfit.predict(small_scene, "dipole", 0.02, 0.5)["value"]
    truth[12, 12] = np.nan
    left_out = sssfit.fit(small_scene, "dipole", truth, ignore_nonfinite=True)["channels"][0]
    assert left_out["pixels"] == int(small_scene.mask().sum()) - 1
    assert left_out["sigma_a"] == pytest.approx(0.02, rel=1e-6)
    with pytest.raises(ValueError, match="time_limit = -1: must be a positive number of seconds"):
        sssfit.fit(small_scene, "path", image, time_limit=-1.0)
    with pytest.raises(ValueError, match="max_memory = 0: must be a positive number of GB"):
        sssfit.fit(small_scene, "path", image, max_memory=0.0)
    with pytest.raises(ValueError, match="unknown method `newton`"):
        sssfit.fit(small_scene, "dipole", image, method="newton")
    with pytest.raises(ValueError, match="initial guess: material: sigma_s = -2 is out of range"):
        sssfit.fit(small_scene, "dipole", image, init=(0.01, -2.0))
    with pytest.raises(ValueError, match="zero in every sphere pixel"):
        sssfit.fit(small_scene, "dipole", np.zeros((24, 24)))


def test_sensitivity_equals_the_command_line(cli, tmp_path: Path) -> None:
    cli("sensitivity", "--radii", "10", "--out", tmp_path)
    theirs = json.loads((tmp_path / "sensitivity.json").read_text())
    scene = sssfit.Scene.paper_default(10.0)
    for row in theirs:
        ours = sssfit.sensitivity(scene, row["model"], 0.01, 0.3)
        assert ours == row
    with pytest.raises(ValueError, match="noise = 0: must be a positive fraction"):
        sssfit.sensitivity(scene, "dipole", 0.01, 0.3, noise=0.0)


# ---- image files ------------------------------------------------------------------------------------


def test_exr_files(tmp_path: Path) -> None:
    path = tmp_path / "x.exr"
    rng = np.random.default_rng(1)
    a, b = rng.random((5, 7)), -rng.random((5, 7))
    sssfit.write_exr(path, {"R": a, "dL/dsigma_a": b})
    back = sssfit.read_exr(path)
    assert sorted(back) == ["R", "dL/dsigma_a"]
    np.testing.assert_array_equal(back["R"], a.astype(np.float32))
    np.testing.assert_array_equal(back["dL/dsigma_a"], b.astype(np.float32))
    sssfit.write_exr(path, a)
    assert sorted(sssfit.read_exr(path)) == ["B", "G", "R"]
    with pytest.raises(ValueError, match=r"channel G has shape \(5, 6\) but channel R has \(5, 7\)"):
        sssfit.write_exr(path, {"R": a, "G": a[:, :6]})
    with pytest.raises(ValueError, match="cannot read"):
        sssfit.read_exr(tmp_path / "missing.exr")
    (tmp_path / "bad.exr").write_bytes(b"not an exr")
    with pytest.raises(ValueError, match="not a readable OpenEXR file"):
        sssfit.read_exr(tmp_path / "bad.exr")
    with pytest.raises(OSError):
        sssfit.write_exr(tmp_path / "no" / "such" / "folder.exr", a)


# ---- threads ----------------------------------------------------------------------------------------


def test_the_gil_is_released_during_a_computation() -> None:
    # While one thread is in the core, the main thread keeps running Python: with the GIL held for the
    # whole call it would not run at all until the call returned.
    forward = sssfit.ForwardModel(sssfit.Scene.paper_default(10.0), "directional", (0.01, 0.3))
    result = {}
    worker = threading.Thread(target=lambda: result.update(j=forward.image_and_jacobian([0.01, 0.02, 0.03], 0.3)))
    ticks = 0
    worker.start()
    while worker.is_alive():
        ticks += 1
    worker.join()
    assert result["j"][0].shape == (3, 128, 128)
    assert ticks > 10_000, ticks


def test_threads_share_a_forward_model(small_forward: sssfit.ForwardModel) -> None:
    expected = [small_forward.image(0.01 * (k + 1), 0.3) for k in range(4)]
    results = [None] * 4

    def work(k: int) -> None:
        results[k] = small_forward.image(0.01 * (k + 1), 0.3)

    threads = [threading.Thread(target=work, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for a, b in zip(results, expected):
        np.testing.assert_array_equal(a, b)
