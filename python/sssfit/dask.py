"""sssfit on Dask: a render split by its batches over the workers of a ``dask.distributed.Client`` and
merged, identical byte for byte to ``sssfit.render`` with the same arguments whatever the number of
workers; fits mapped over the workers; the jobs of an ``sssfit batch`` manifest as tasks.

Needs ``dask[distributed]`` (``pip install "./python[dask]"``); ``import sssfit`` does not, and this
module imports it only when a function is called. The same code runs on a cluster through
``dask_jobqueue`` (``SLURMCluster``, ``PBSCluster``, ...): docs/batch.md.

========================  ===========================================================================
``render``                ``sssfit.render`` split by its batches over the workers, merged by the core
``map_fits``              ``sssfit.fit`` (or ``fit_joint``) of every job's keyword arguments, on the workers
``run_batch``             every job of an ``sssfit batch`` manifest as a task (``--index``), then the summary
``split``                 the batches ``0..batches`` in contiguous ranges, one per part
========================  ===========================================================================
"""

from __future__ import annotations

import json
import subprocess
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Optional, Union

from . import _sssfit

if TYPE_CHECKING:
    from ._sssfit import _Rendered

_MISSING = (
    "sssfit.dask needs dask.distributed: pip install './python[dask]' (or pip install 'dask[distributed]')"
)


def _distributed() -> Any:
    """``dask.distributed``, imported when first needed, or an ImportError that says how to install it."""
    try:
        import dask.distributed
    except ImportError as e:
        raise ImportError(_MISSING) from e
    return dask.distributed


def split(batches: int, parts: int) -> list[tuple[int, int]]:
    """The batches ``0..batches`` in ``min(parts, batches)`` contiguous ranges ``(first, end)`` whose sizes
    differ by at most one (the first ones the larger)."""
    if batches < 1 or parts < 1:
        raise ValueError(f"split: batches = {batches}, parts = {parts}: both must be at least 1")
    parts = min(parts, batches)
    size, extra = divmod(batches, parts)
    ranges, first = [], 0
    for k in range(parts):
        end = first + size + (1 if k < extra else 0)
        ranges.append((first, end))
        first = end
    return ranges


def _workers(client: Any) -> int:
    return max(1, len(client.scheduler_info().get("workers", {})))


def render(
    scene: _sssfit.Scene,
    sigma_a: float,
    sigma_s: float,
    *,
    client: Any,
    spp: int = 256,
    batches: int = 16,
    seed: int = 1,
    jitter: bool = False,
    max_order: Optional[int] = None,
    unscattered: bool = False,
    gradients: bool = False,
    parts: Optional[int] = None,
    threads: Optional[int] = None,
) -> _Rendered:
    """``sssfit.render(scene, sigma_a, sigma_s, spp=..., batches=..., seed=..., ...)`` on the workers of
    ``client``: the batches split into ``parts`` contiguous ranges (default: one per worker), each
    rendered by ``sssfit._sssfit.render_batches`` on a worker (in ``threads`` threads, default all its
    cores), and the parts merged by the core's own fold (``merge_batches``). Every (pixel, batch) has its
    own seeded stream, so the result is ``sssfit.render``'s, byte for byte, whatever the split; only
    ``seconds`` differs (the sum of the parts' times). No ``time_limit``: each part would stop at its own
    count."""
    _distributed()
    settings: dict[str, Any] = dict(
        spp=spp, batches=batches, seed=seed, jitter=jitter, max_order=max_order,
        unscattered=unscattered, gradients=gradients,
    )
    n = parts if parts is not None else _workers(client)
    futures = [
        client.submit(
            _sssfit.render_batches, scene, sigma_a, sigma_s, batch_range, threads=threads, pure=False, **settings
        )
        for batch_range in split(batches, n)
    ]
    pieces = client.gather(futures)
    return _sssfit.merge_batches(scene, sigma_a, sigma_s, pieces, **settings)


def _fit(job: Mapping[str, Any]) -> dict[str, Any]:
    """One fit: ``fit_joint(**job)`` if the job has ``observations``, else ``fit(**job)``."""
    if "observations" in job:
        return _sssfit.fit_joint(**job)
    return _sssfit.fit(**job)


def map_fits(jobs: Sequence[Mapping[str, Any]], *, client: Any) -> list[dict[str, Any]]:
    """The fits of ``jobs`` on the workers of ``client``, one task each, their reports in the jobs' order.
    A job is the keyword arguments of ``sssfit.fit`` (``scene``, ``model``, ``observed``, ...), or of
    ``sssfit.fit_joint`` where it has ``observations``; scenes, arrays and paths travel to the workers
    (paths must be readable there). A report is the one ``sssfit.fit`` gives in one process (and the
    command line's ``--report``), but for its wall times. A failed fit raises its error here."""
    _distributed()
    futures = client.map(_fit, [dict(job) for job in jobs], pure=False)
    return client.gather(futures)


def _batch_task(executable: str, manifest: str, out: str, index: int) -> int:
    """``sssfit batch MANIFEST --out OUT --index I``: its exit status (the failure is in the records)."""
    done = subprocess.run(
        [executable, "--quiet", "batch", manifest, "--out", out, "--index", str(index)],
        capture_output=True, text=True,
    )
    if done.returncode == 2:
        raise ValueError(done.stderr.strip())
    return done.returncode


def run_batch(
    manifest: Union[str, Path],
    out: Union[str, Path],
    *,
    client: Any,
    jobs: int,
    executable: str = "sssfit",
) -> dict[str, Any]:
    """The ``jobs`` jobs of the ``sssfit batch`` manifest as tasks on the workers of ``client`` (each
    ``sssfit batch MANIFEST --out OUT --index I`` with the command line ``executable``; ``OUT`` must be a
    folder the workers share), then ``--summary``: the summary (``OUT/summary.json``) as a dict. Finished
    jobs are skipped as by ``sssfit batch``; a failed job is in the summary, not raised."""
    _distributed()
    manifest, out = str(Path(manifest).resolve()), str(Path(out).resolve())
    futures = client.map(_batch_task, [executable] * jobs, [manifest] * jobs, [out] * jobs, range(jobs), pure=False)
    client.gather(futures)
    done = subprocess.run([executable, "--quiet", "batch", manifest, "--out", out, "--summary"],
                          capture_output=True, text=True)
    if done.returncode == 2:
        raise ValueError(done.stderr.strip())
    summary: dict[str, Any] = json.loads((Path(out) / "summary.json").read_text())
    return summary
