"""pytest wrapper of the cross-check harness (no Rust needed): tables, I/O, and the comparison logic."""

import json
from pathlib import Path

import numpy as np
import pytest

from sssfit_xc import check_tables, compare_bssrdf, config, gen_queries
from sssfit_xc import models_jax as J
from sssfit_xc.queries import (OUTPUT_FIELDS, QUERY_FIELDS, read_output, read_queries, records_to_arrays,
                               write_output, write_queries)


@pytest.fixture(scope="module")
def small():
    records, labels = gen_queries.generate(seed=3, scale=0.15)
    return records, labels, records_to_arrays(records)


def test_reference_tables():
    assert check_tables.main([]) == 0


def test_query_file_roundtrip(tmp_path, small):
    records, _, q = small
    assert all(set(r) == set(QUERY_FIELDS) for r in records)
    p = tmp_path / "q.json"
    write_queries(p, records)
    q2 = read_queries(p)
    for k in QUERY_FIELDS:
        assert np.array_equal(q[k], q2[k]), k       # bit-exact round trip
    groups = {lab["group"] for lab in small[1]}
    for g in ("r0", "antipode", "antipode_random", "clamp", "eta1", "sphere_random", "table_curved"):
        assert g in groups


def test_generator_is_deterministic():
    a, _ = gen_queries.generate(seed=11, scale=0.05)
    b, _ = gen_queries.generate(seed=11, scale=0.05)
    assert json.dumps(a) == json.dumps(b)


def test_compare_accepts_rounding_and_rejects_errors(tmp_path, small):
    _, labels, q = small
    ref = J.evaluate("directional", q, "fwd")
    ok, _ = compare_bssrdf.run("directional", q, ref, labels, quiet=True)
    assert ok
    t = J.terms("directional", q)
    live = np.nonzero(~t["clamped"] & (t["sd"] > 1e-200))[0]
    dead = np.nonzero(t["clamped"])[0]
    assert len(live) > 100 and len(dead) > 10
    i, j = live[len(live) // 2], dead[0]
    # rounding-level noise (1e-14 relative everywhere) passes
    noisy = {k: v * (1 + 1e-14 * np.cos(np.arange(len(v)))) for k, v in ref.items()}
    assert compare_bssrdf.run("directional", q, noisy, labels, quiet=True)[0]
    # a 1e-8 relative error at one point fails
    bad = {k: v.copy() for k, v in ref.items()}
    bad["sd"][i] *= 1 + 1e-8
    assert not compare_bssrdf.run("directional", q, bad, labels, quiet=True)[0]
    # a non-zero derivative in the clamp region fails, however small
    bad = {k: v.copy() for k, v in ref.items()}
    bad["dsd_dsigma_a"][j] = 1e-300
    assert not compare_bssrdf.run("directional", q, bad, labels, quiet=True)[0]
    # NaN fails
    bad = {k: v.copy() for k, v in ref.items()}
    bad["ds_dsigma_s"][i] = np.nan
    assert not compare_bssrdf.run("directional", q, bad, labels, quiet=True)[0]
    # output file round trip
    p = tmp_path / "out.json"
    write_output(p, ref)
    back = read_output(p, len(q["sigma_a"]))
    assert all(np.array_equal(back[k], ref[k]) for k in OUTPUT_FIELDS)


def test_dipole_compare_self(small):
    _, labels, q = small
    ref = J.evaluate("dipole", q, "rev")
    assert compare_bssrdf.run("dipole", q, ref, labels, quiet=True)[0]


def test_eta1_rule_only_changes_eta1(small):
    _, labels, q = small
    prev = config.eta1_rule()
    try:
        config.set_eta1_rule("reference")
        base = J.terms("directional", q)["sd"]
        config.set_eta1_rule("high")
        high = J.terms("directional", q)["sd"]
    finally:
        config.set_eta1_rule(prev)
    e1 = q["eta"] == 1.0
    assert np.array_equal(base[~e1], high[~e1])
    assert np.any(base[e1] != high[e1])


def test_every_fixture_mesh_is_made_from_its_own_name_and_is_the_committed_file(tmp_path):
    # The Mitsuba fixtures write the mesh their case names (not the ellipsoid whatever the name), and it
    # is byte for byte the OBJ committed beside the fixture that sssfit reads.
    from sssfit_xc import meshes
    from sssfit_xc.mitsuba_fixtures import FIXTURES

    named = [c for c in FIXTURES if c.mesh is not None]
    assert named
    for case in named:
        meshes.write_mesh(str(tmp_path / case.mesh), case.mesh)
        committed = Path(__file__).resolve().parents[1] / "fixtures" / case.mesh
        assert (tmp_path / case.mesh).read_bytes() == committed.read_bytes(), case.name
    with pytest.raises(ValueError, match="no mesh named 'torus.obj'.*known: ellipsoid_6x4x3.obj"):
        meshes.write_mesh(str(tmp_path / "torus.obj"), "torus.obj")
