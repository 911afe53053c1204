"""The Python package against the command-line tool on the same inputs."""
import json
import pickle

import numpy as np
import pytest

import modalflex as mf
from conftest import ID, OD, ROOT, H, L, cli



def test_mesh_arrays_have_the_documented_shapes_and_equal_the_cli_mesh(tube, tmp_path):
    m = mf.tube_mesh(OD, ID, L, H, order=2)
    assert m.nodes.dtype == np.float64 and m.nodes.shape[1] == 3
    assert m.elements.dtype == np.int64 and m.elements.shape[1] == 10
    assert {"bore", "outer"} <= set(m.node_sets)
    assert all(v.dtype == np.int64 for v in m.node_sets.values())
    r = mf.read_mesh(tube)
    np.testing.assert_array_equal(r.nodes, m.nodes)
    np.testing.assert_array_equal(r.elements, m.elements)
    out = tmp_path / "again.msh"
    m.write(out)
    again = mf.read_mesh(out)
    np.testing.assert_array_equal(again.nodes, m.nodes)
    p = pickle.loads(pickle.dumps(m))
    np.testing.assert_array_equal(p.elements, m.elements)
    assert sorted(p.node_sets) == sorted(m.node_sets)


def test_modes_equal_the_cli(tube, tmp_path):
    m = mf.read_mesh(tube)
    md = mf.modes(m, youngs=1e6, poisson=0.45, density=1050, fix=("bore",), max_freq=1500)
    out = tmp_path / "modes.json"
    cli("modes", tube, "--youngs", 1e6, "--fix", "bore", "--max-freq", 1500, "--json", out,
        "--quiet")
    j = json.loads(out.read_text())
    f = np.asarray(j["frequencies_hz"])
    assert md.frequencies_hz.shape == f.shape and md.sturm_count == j["sturm_count"]
    np.testing.assert_allclose(md.frequencies_hz, f, rtol=1e-12, atol=0)
    assert md.free_dofs == j["dofs"]


def test_reduced_body_equals_the_cli_and_files_cross_over(tube, tmp_path):
    m = mf.read_mesh(tube)
    sector = "sector:-36.87,36.87,0.0095,0.0155"
    body = mf.reduce(m, {"bone": "bore", "dummy": "dummy"}, {"dummy": sector}, youngs=1e6,
                     max_freq=1500, residual_vectors=1)
    assert body.K.shape == body.M.shape == (len(body.orthonormal_frequencies_hz),) * 2
    assert body.inertia.shape == (3, 3) and body.com.shape == (3,)
    cli_mfb = tmp_path / "cli.mfb"
    cli("reduce", tube, "--interface", "bone=bore:rigid", "--patch", "dummy=" + sector,
        "--interface", "dummy=dummy:rigid", "--max-freq", 1500, "-o", cli_mfb)
    theirs = mf.load_body(cli_mfb)
    np.testing.assert_allclose(body.fixed_interface_frequencies_hz,
                               theirs.fixed_interface_frequencies_hz, rtol=1e-12)
    for a, b in [(body.K, theirs.K), (body.M, theirs.M)]:
        assert np.abs(a - b).max() <= 1e-10 * np.abs(b).max()
    assert body.mass == pytest.approx(theirs.mass, rel=1e-12)
    mine = tmp_path / "py.mfb"
    body.save(mine)
    r = cli("inspect", mine)
    assert "2 interfaces" in r.stdout, r.stdout
    again = mf.load_body(mine)
    np.testing.assert_array_equal(again.K, body.K)


def test_errors_carry_the_cli_messages(tmp_path, tube):
    missing = tmp_path / "nope.msh"
    with pytest.raises(mf.FileError) as e:
        mf.read_mesh(missing)
    assert isinstance(e.value, OSError) and isinstance(e.value, mf.Error)
    r = cli("modes", missing, check=False)
    assert r.returncode != 0 and str(e.value) in r.stderr, (str(e.value), r.stderr)
    with pytest.raises(mf.InputError) as e:
        mf.modes(mf.read_mesh(tube), youngs=-1.0)
    assert isinstance(e.value, ValueError)
    r = cli("modes", tube, "--youngs", -1, "--fix", "bore", check=False)
    assert r.returncode != 0 and str(e.value) in r.stderr, (str(e.value), r.stderr)


def test_run_returns_the_summary_the_cli_writes(tmp_path):
    model = ROOT / "models" / "examples" / "two-dof.toml"
    s = mf.run(model, tmp_path / "py")
    cli("run", model, "-o", tmp_path / "cli")
    c = json.loads((tmp_path / "cli" / "summary.json").read_text())
    for k in ["model", "bodies", "dofs", "analysis"]:
        assert s[k] == c[k], k
    assert mf.run(model)["dofs"] == c["dofs"]


def test_bodies_pickle_as_their_mfb_bytes(tube):
    body = mf.reduce(mf.read_mesh(tube), {"bone": "bore"}, youngs=1e6, max_freq=1500,
                     keep_shapes=False)
    again = pickle.loads(pickle.dumps(body))
    np.testing.assert_array_equal(again.K, body.K)
    np.testing.assert_array_equal(again.M, body.M)
    assert again.interfaces == body.interfaces and again.mass == body.mass


def test_hand_params_equal_the_cli_listing():
    p = mf.hand.params()
    r = cli("hand", "params")
    count = int(r.stdout.strip().splitlines()[-1].split()[0])
    assert len(p) == count
    line = next(l for l in r.stdout.splitlines() if l.split()[:1] == ["tissue.youngs_modulus"])
    assert p["tissue.youngs_modulus"]["value"] == float(line.split()[1])
    assert p["tissue.youngs_modulus"]["unit"] == "Pa"
    with pytest.raises(mf.FileError):
        mf.hand.params("/nonexistent/hand.toml")
