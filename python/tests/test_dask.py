"""sssfit.dask on a LocalCluster of 2 worker processes: a render split over the workers equals
``sssfit.render`` byte for byte; a map of 8 fits returns the reports of 8 separate command-line runs;
the jobs of an ``sssfit batch`` manifest as tasks. Skipped without dask[distributed]."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import sssfit

distributed = pytest.importorskip(
    "dask.distributed", reason="dask[distributed] is not installed (pip install './python[dask]')"
)
import sssfit.dask  # noqa: E402

from conftest import SMALL_TOML  # noqa: E402
from test_core import differences, without_timings  # noqa: E402


@pytest.fixture(scope="module")
def client():
    cluster = distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    )
    with distributed.Client(cluster) as c:
        yield c
    cluster.close()


def _same_bytes(ours: dict, theirs: dict) -> None:
    assert set(ours) == set(theirs)
    for key, value in theirs.items():
        if key == "seconds":
            continue
        if isinstance(value, np.ndarray):
            assert ours[key].dtype == value.dtype and ours[key].tobytes() == value.tobytes(), key
        elif isinstance(value, tuple):
            assert [a.tobytes() for a in ours[key]] == [a.tobytes() for a in value], key
        else:
            assert ours[key] == value, key


def test_a_render_over_two_workers_is_the_render_byte_for_byte(client, small_scene: sssfit.Scene) -> None:
    assert len(client.scheduler_info()["workers"]) == 2
    settings = dict(spp=24, batches=6, seed=3, gradients=True)
    theirs = sssfit.render(small_scene, 0.02, 0.6, **settings)
    # One part per worker (the default), and more parts than workers.
    for parts in (None, 4):
        ours = sssfit.dask.render(small_scene, 0.02, 0.6, client=client, parts=parts, **settings)
        _same_bytes(ours, theirs)
    assert sssfit.dask.split(6, 4) == [(0, 2), (2, 4), (4, 5), (5, 6)]


def test_parts_that_are_not_one_render_are_refused(small_scene: sssfit.Scene) -> None:
    part = sssfit._sssfit.render_batches(small_scene, 0.02, 0.6, (0, 2), spp=8, batches=4)
    with pytest.raises(ValueError, match="the parts hold batches 0..2 of 4"):
        sssfit._sssfit.merge_batches(small_scene, 0.02, 0.6, [part], spp=8, batches=4)
    with pytest.raises(ValueError, match="of another render"):
        sssfit._sssfit.merge_batches(small_scene, 0.02, 0.6, [part, part], spp=8, batches=4, seed=2)
    with pytest.raises(ValueError, match="batch_range = 3..9"):
        sssfit._sssfit.render_batches(small_scene, 0.02, 0.6, (3, 9), spp=8, batches=4)


def test_a_map_of_eight_fits_returns_the_reports_of_eight_command_line_runs(
    cli, client, small_scene_file: Path, tmp_path: Path
) -> None:
    materials = [(0.005 * (k + 1), 0.4 + 0.1 * k) for k in range(8)]
    theirs, jobs = [], []
    for k, (sigma_a, sigma_s) in enumerate(materials):
        observed = tmp_path / f"o{k}.exr"
        cli("predict", "--scene", small_scene_file, "--model", "dipole", "--sigma-a", sigma_a, "--sigma-s", sigma_s,
            "--samples", 16, "--out", observed)
        report = tmp_path / f"r{k}.json"
        cli("fit", "--scene", small_scene_file, "--observed", observed, "--model", "directional", "--samples", 16,
            "--report", report)
        theirs.append(json.loads(report.read_text()))
        jobs.append(dict(scene=sssfit.Scene.from_file(small_scene_file), model="directional",
                         observed=str(observed), samples=16))
    ours = sssfit.dask.map_fits(jobs, client=client)
    assert len(ours) == 8
    for o, t in zip(ours, theirs):
        for key in ("sigma_a", "sigma_s", "stderr_sigma_a", "stderr_sigma_s"):
            assert o["channels"][0][key] == t["channels"][0][key], key
        without_timings(o, t)
        assert not differences(o, t), differences(o, t)


def test_the_jobs_of_a_batch_manifest_run_as_tasks(sssfit_bin: Path, client, tmp_path: Path) -> None:
    (tmp_path / "scene.toml").write_text(SMALL_TOML)
    predict = ["--scene", "scene.toml", "--model", "dipole", "--sigma-a", "0.02", "--sigma-s", "0.5",
               "--samples", "16", "--out", "p.exr"]
    manifest = tmp_path / "jobs.toml"
    manifest.write_text(
        f'[[job]]\nname = "good"\ncommand = "predict"\nargs = {json.dumps(predict)}\n\n'
        '[[job]]\nname = "bad"\ncommand = "fit"\nargs = ["--scene", "scene.toml", "--observed", "missing.exr", '
        '"--model", "dipole", "--report", "r.json"]\n'
    )
    summary = sssfit.dask.run_batch(manifest, tmp_path / "out", client=client, jobs=2, executable=str(sssfit_bin))
    assert [(j["name"], j["status"]) for j in summary["jobs"]] == [("good", "done"), ("bad", "failed")]
    assert "missing.exr" in summary["jobs"][1]["error"]
    assert (tmp_path / "out" / "good" / "p.exr").is_file() and not (tmp_path / "out" / "bad").exists()
