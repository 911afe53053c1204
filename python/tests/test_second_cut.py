"""Mode shapes and effective masses, receptances, material rescaling, reduction of matrices,
model dicts and their results, the hand comparison and progress callbacks: each against the
command-line tool on the same inputs or an independent numpy computation."""
import json
import pickle
import re

import numpy as np
import pytest

import modalflex as mf
from conftest import ROOT, cli

SECTOR = "sector:-36.87,36.87,0.0095,0.0155"


def read_mtx(path):
    """A coordinate Matrix Market file (general, 1-based) as a dense array, by numpy alone."""
    a = np.loadtxt(path, comments="%")
    n = int(a[0, 0])
    out = np.zeros((n, n))
    np.add.at(out, (a[1:, 0].astype(int) - 1, a[1:, 1].astype(int) - 1), a[1:, 2])
    return out


@pytest.fixture(scope="module")
def body(tube):
    """The tube reduced with a bone and a dummy interface."""
    return mf.reduce(mf.read_mesh(tube), {"bone": "bore", "dummy": "dummy"}, {"dummy": SECTOR},
                     youngs=1e6, max_freq=1500)


def test_mode_shapes_and_effective_masses_equal_the_cli_and_solve_the_eigenproblem(tube, tmp_path):
    mesh = mf.read_mesh(tube)
    msgs = []
    md = mf.modes(mesh, youngs=1e6, fix=("bore",), max_freq=1500, shapes=True,
                  progress=msgs.append)
    assert msgs and all(isinstance(m, str) for m in msgs)
    n, k = md.free_dofs, len(md.frequencies_hz)
    assert md.shapes.shape == (n, k) and md.shapes.dtype == np.float64
    assert md.dofs.shape == (n, 2) and md.dofs.dtype == np.int64
    for a in (md.effective_mass, md.effective_inertia):
        assert a.shape == (k, 3) and a.dtype == np.float64
    assert md.participation_factors.shape == (k, 6)
    out = tmp_path / "m.json"
    cli("modes", tube, "--youngs", 1e6, "--fix", "bore", "--max-freq", 1500, "--json", out,
        "--quiet", "--export-matrices", tmp_path / "mx")
    j = json.loads(out.read_text())
    for key, ours, total in [("effective_mass_kg", md.effective_mass, md.moving_mass),
                             ("effective_inertia_kg_m2", md.effective_inertia,
                              md.moving_inertia)]:
        theirs = np.column_stack([j[key][c] for c in "xyz"])
        # Relative to what moves with the base: tiny entries carry no digits of their own.
        assert np.abs(ours - theirs).max() <= 1e-12 * total.max(), key
    np.testing.assert_allclose(md.moving_mass, [j["moving_mass_kg"][c] for c in "xyz"],
                               rtol=1e-12)
    np.testing.assert_allclose(md.rotation_point, j["rotation_point_m"], rtol=0, atol=1e-15)
    # The DOF order is the CLI's dofs.csv; K φ = ω² M φ and φᵀ M φ = I on its K.mtx, M.mtx.
    rows = [l.split(",") for l in (tmp_path / "mx" / "dofs.csv").read_text().splitlines()[1:]]
    np.testing.assert_array_equal(md.dofs, [[int(r[1]), "xyz".index(r[2])] for r in rows])
    K, M = read_mtx(tmp_path / "mx" / "K.mtx"), read_mtx(tmp_path / "mx" / "M.mtx")
    lam = (2 * np.pi * md.frequencies_hz) ** 2
    phi = md.shapes
    res = np.linalg.norm(K @ phi - (M @ phi) * lam, axis=0) / np.linalg.norm(K @ phi, axis=0)
    assert res.max() < 1e-8, res.max()
    assert np.abs(phi.T @ M @ phi - np.eye(k)).max() < 1e-10
    # Effective masses are Γ² with Γ = φᵀ M r (r the unit base translation at the free DOFs).
    r = np.zeros((n, 3))
    r[np.arange(n), md.dofs[:, 1]] = 1.0
    gamma = phi.T @ M @ r
    np.testing.assert_allclose(gamma ** 2, md.effective_mass, rtol=1e-9,
                               atol=1e-12 * md.moving_mass.max())
    np.testing.assert_allclose(md.moving_mass, np.einsum("ic,ij,jc->c", r, M, r), rtol=1e-12)
    assert mf.modes(mesh, youngs=1e6, max_freq=1500).shapes is None


def test_frf_equals_the_cli_csv(body, tmp_path):
    path = tmp_path / "b.mfb"
    body.save(path)
    csv = tmp_path / "frf.csv"
    cli("frf", path, "--fix", "bone", "--drive", "dummy:x", "--response", "dummy:y",
        "--response", "dummy:rz", "--freq", "10:1500:7.5", "--loss-factor", 0.2, "-o", csv)
    c = np.loadtxt(csv, delimiter=",", skiprows=1)
    f = c[:, 0]
    point = body.frf(fix="bone", drive="dummy:x", freq_hz=f, loss_factor=0.2)
    assert point.shape == f.shape and point.dtype == np.complex128
    cross = body.frf(fix=["bone"], drive="dummy:x", response=["dummy:y", "dummy:rz"],
                     freq_hz=f, loss_factor=0.2)
    assert cross.shape == (len(f), 2) and cross.dtype == np.complex128
    one = body.frf(fix="bone", drive="dummy:x", response="dummy:rz", freq_hz=f,
                   loss_factor=0.2)
    np.testing.assert_array_equal(one, cross[:, 1])
    for got, re_im in [(point, c[:, 1:3]), (cross[:, 0], c[:, 3:5]), (cross[:, 1], c[:, 5:7])]:
        want = re_im[:, 0] + 1j * re_im[:, 1]
        assert np.abs(got - want).max() <= 1e-12 * np.abs(want).max()
    # The body's own damping (no loss factor) is the CLI's default too.
    cli("frf", path, "--fix", "bone", "--drive", "dummy:x", "--freq", "10:500:10", "-o", csv)
    c = np.loadtxt(csv, delimiter=",", skiprows=1)
    got = body.frf(fix="bone", drive="dummy:x", freq_hz=c[:, 0])
    assert np.abs(got - (c[:, 1] + 1j * c[:, 2])).max() <= 1e-12 * np.abs(got).max()
    with pytest.raises(mf.InputError, match="no interface `palm`"):
        body.frf(drive="palm:x", freq_hz=[10.0])
    with pytest.raises(mf.InputError, match="held"):
        body.frf(fix="bone", drive="bone:x", freq_hz=[10.0])
    with pytest.raises(mf.InputError, match="freq_hz"):
        body.frf(drive="dummy:x", freq_hz=[-1.0])


def test_with_material_scales_k_with_e_m_with_rho_and_frequencies_with_their_root(body, tube):
    e, rho = 2.5e6, 1200.0
    scaled = body.with_material(e, rho)
    s = (e / 1e6) / (rho / 1050.0)
    assert scaled.material == pytest.approx((e, 0.45, rho), rel=1e-15)
    np.testing.assert_allclose(scaled.fixed_interface_frequencies_hz,
                               np.sqrt(s) * body.fixed_interface_frequencies_hz, rtol=1e-12)
    assert scaled.mass == pytest.approx(body.mass * rho / 1050.0, rel=1e-12)
    assert scaled.effective_cutoff_hz == pytest.approx(1500 * np.sqrt(s), rel=1e-12)
    # The interface block (boundary DOFs) of K scales with E, of M with ρ.
    nb = 6 * len(body.interfaces)
    np.testing.assert_allclose(scaled.K[:nb, :nb], body.K[:nb, :nb] * e / 1e6, rtol=1e-12,
                               atol=1e-12 * np.abs(body.K[:nb, :nb]).max())
    np.testing.assert_allclose(scaled.M[:nb, :nb], body.M[:nb, :nb] * rho / 1050.0, rtol=1e-12,
                               atol=1e-12 * np.abs(body.M[:nb, :nb]).max())
    # Independently: a fresh reduction at the new material, with the cutoff scaled alike.
    fresh = mf.reduce(mf.read_mesh(tube), {"bone": "bore", "dummy": "dummy"},
                      {"dummy": SECTOR}, youngs=e, density=rho, max_freq=1500 * np.sqrt(s))
    np.testing.assert_allclose(scaled.fixed_interface_frequencies_hz,
                               fresh.fixed_interface_frequencies_hz, rtol=1e-9)
    np.testing.assert_allclose(scaled.orthonormal_frequencies_hz[12:],
                               fresh.orthonormal_frequencies_hz[12:], rtol=1e-9)
    with pytest.raises(mf.InputError):
        body.with_material(-1.0, rho)


@pytest.fixture(scope="module")
def bundle(tube, tmp_path_factory):
    """The free-free K, M (dense), nodes and sets of the tube, as the CLI exports them."""
    d = tmp_path_factory.mktemp("bundle")
    cli("modes", tube, "--youngs", 1e6, "--max-freq", 100, "--quiet", "--export-matrices", d)
    K, M = read_mtx(d / "K.mtx"), read_mtx(d / "M.mtx")
    nodes = np.loadtxt(d / "nodes.csv", delimiter=",", skiprows=1)
    sets = {p.stem: np.loadtxt(p, dtype=np.int64, ndmin=1) for p in (d / "sets").glob("*.txt")}
    return K, M, nodes, sets


def as_input(kind, a):
    if kind == "dense":
        return a
    if kind == "triplets":
        r, c = np.nonzero(a)
        return (r, c, a[r, c])
    sp = pytest.importorskip("scipy.sparse")
    return sp.csc_matrix(a) if kind == "scipy-csc" else sp.coo_array(a)


@pytest.mark.parametrize("kind", ["dense", "triplets", "scipy-csc", "scipy-coo"])
def test_reduce_from_matrices_equals_the_mesh_path(bundle, body, kind):
    K, M, nodes, sets = bundle
    b = mf.reduce(matrices=(as_input(kind, K), as_input(kind, M), nodes, sets),
                  interfaces={"bone": "bore", "dummy": "dummy"}, patches={"dummy": SECTOR},
                  max_freq=1500)
    assert b.material is None
    np.testing.assert_allclose(b.fixed_interface_frequencies_hz,
                               body.fixed_interface_frequencies_hz, rtol=1e-10)
    np.testing.assert_allclose(b.orthonormal_frequencies_hz[12:],
                               body.orthonormal_frequencies_hz[12:], rtol=1e-10)
    # The interface block is unique; the modal columns are so only up to their signs (and
    # rotations inside the tube's paired modes), which a sparsity pattern without the mesh
    # path's explicit zeros may change: compare what is invariant, the receptances.
    nb = 6 * len(body.interfaces)
    for a, w in [(b.K, body.K), (b.M, body.M)]:
        assert a.shape == w.shape and a.dtype == np.float64
        assert np.abs(a[:nb, :nb] - w[:nb, :nb]).max() <= 1e-10 * np.abs(w).max()
    f = np.linspace(10.0, 1500.0, 40)
    for fix, dof in [("bone", "dummy:x"), ("bone", "dummy:rz"), ((), "bone:y")]:
        got = b.frf(fix=fix, drive=dof, freq_hz=f)
        want = body.frf(fix=fix, drive=dof, freq_hz=f)
        assert np.abs(got - want).max() <= 1e-9 * np.abs(want).max(), dof
    assert b.mass == pytest.approx(body.mass, rel=1e-12)
    with pytest.raises(mf.InputError, match="cannot rescale"):
        b.with_material(2e6, 1050.0)


def test_reduce_from_matrices_names_what_is_wrong(bundle):
    K, M, nodes, sets = bundle
    bad = K.copy()
    bad[0, 1] += 1.0
    with pytest.raises(mf.InputError, match="K is not symmetric"):
        mf.reduce(matrices=(bad, M, nodes, sets), interfaces={"bone": "bore"})
    with pytest.raises(mf.InputError, match="must be"):
        mf.reduce(matrices=(K[:-3, :-3], M, nodes, sets), interfaces={"bone": "bore"})
    with pytest.raises(mf.InputError, match="set `bore` holds node"):
        mf.reduce(matrices=(K, M, nodes, {**sets, "bore": [len(nodes)]}),
                  interfaces={"bone": "bore"})
    with pytest.raises(mf.InputError, match="M entry"):
        r, c = np.nonzero(M)
        mf.reduce(matrices=(K, (r, c + 10**6, M[r, c]), nodes, sets),
                  interfaces={"bone": "bore"})


def test_run_of_a_model_dict_equals_the_file_and_returns_arrays(tmp_path):
    tomllib = pytest.importorskip("tomllib")
    model = ROOT / "models" / "examples" / "pendulum.toml"
    cli("run", model, "-o", tmp_path / "cli")
    want = np.loadtxt(tmp_path / "cli" / "transient.csv", delimiter=",", skiprows=1)
    from_file = mf.run(model)
    with open(model, "rb") as f:
        d = tomllib.load(f)
    from_dict = mf.run(d, tmp_path / "py", base_dir=model.parent)
    for res in (from_file, from_dict):
        assert res.frf is None and set(res.transient) == {"t_s", "angle"}
        for i, k in enumerate(["t_s", "angle"]):
            assert res.transient[k].dtype == np.float64
            np.testing.assert_array_equal(res.transient[k], want[:, i])
        assert res["dofs"] == res.summary["dofs"] == 1
    two = ROOT / "models" / "examples" / "two-dof.toml"
    cli("run", two, "-o", tmp_path / "two")
    c = np.loadtxt(tmp_path / "two" / "frf.csv", delimiter=",", skiprows=1)
    res = mf.run(two)
    assert res.frf.dtype == np.complex128 and res.frf.shape == (len(c),)
    np.testing.assert_array_equal(res.frf_freq_hz, c[:, 0])
    np.testing.assert_array_equal(res.frf, c[:, 1] + 1j * c[:, 2])
    assert pickle.loads(pickle.dumps(res)).summary == res.summary
    d["model"]["nmae"] = "typo"
    with pytest.raises(mf.InputError, match="nmae"):
        mf.run(d)


@pytest.fixture(scope="module")
def coarse(tmp_path_factory):
    """Hand parameters that make the flexible variant quick: coarse Tet4 wobbling masses, a
    low cutoff, a 10 Hz sweep step (the defaults with four lines changed)."""
    changes = {"mesh.element_size": 0.006, "mesh.order": 1, "reduction.cutoff": 600.0,
               "rig.f_step": 10.0}
    text = (ROOT / "models" / "hand" / "default.toml").read_text().splitlines()
    section = ""
    for i, line in enumerate(text):
        m = re.match(r"^\[(\w+)\]", line)
        if m:
            section = m.group(1)
        m = re.match(r"^(\w+)(\s*=\s*)\S+", line)
        if m and f"{section}.{m.group(1)}" in changes:
            text[i] = f"{m.group(1)}{m.group(2)}{changes[f'{section}.{m.group(1)}']}"
    path = tmp_path_factory.mktemp("hand") / "coarse.toml"
    path.write_text("\n".join(text) + "\n")
    return path, changes


def test_hand_compare_equals_the_cli(coarse, tmp_path):
    path, changes = coarse
    out = tmp_path / "cli"
    cli("compare", "--params", path, "--cutoffs", "500,900", "-o", out)
    msgs = []
    res = mf.hand.compare(changes, cutoffs=[500, 900], cache=tmp_path / "cache",
                          progress=msgs.append)
    assert any("flexible variant" in m for m in msgs)
    c = np.loadtxt(out / "impedance.csv", delimiter=",", skiprows=1)
    np.testing.assert_array_equal(res.freq_hz, c[:, 0])
    for i, v in [(1, "rigid"), (3, "flexible")]:
        z = res.impedance[v]
        assert z.dtype == np.complex128 and z.shape == (len(c),)
        np.testing.assert_allclose(np.abs(z), c[:, i], rtol=1e-12)
        np.testing.assert_allclose(np.degrees(np.angle(z)), c[:, i + 1], rtol=0, atol=1e-10)
    s = json.loads((out / "summary.json").read_text())
    for k in ["rig", "bodies", "dofs", "modes_kept", "resonance_hz", "finger_mass_kg"]:
        assert res.summary[k] == s[k], k
    assert len(res.truncation_impedance) == len(s["truncation"]) == 2
    for ours, theirs in zip(res.summary["truncation"], s["truncation"]):
        assert ours["max_rel_dev"] == pytest.approx(theirs["max_rel_dev"], rel=1e-12, abs=1e-15)
        assert ours["modes_kept"] == theirs["modes_kept"]
    # The file route and the rigid variant alone give the rigid curve again.
    rigid = mf.hand.compare(path, variants=("rigid",))
    assert list(rigid.impedance) == ["rigid"]
    np.testing.assert_array_equal(rigid.impedance["rigid"], res.impedance["rigid"])
    with pytest.raises(mf.InputError, match="cutoffs"):
        mf.hand.compare(cutoffs=[600.0])
    with pytest.raises(mf.InputError, match="rig"):
        mf.hand.compare(path, rig="wrist", variants=("rigid",))
    with pytest.raises(mf.InputError, match="grip"):
        mf.hand.compare(path, rig="grip", variants=("rigid",))
    with pytest.raises(mf.InputError, match="no_such"):
        mf.hand.compare({"no_such.key": 1.0})


def test_a_failing_progress_callback_is_raised_after_the_work(tube):
    def boom(msg):
        raise RuntimeError("stop: " + msg)

    with pytest.raises(RuntimeError, match="stop: "):
        mf.modes(mf.read_mesh(tube), max_freq=1000, progress=boom)


def test_a_cache_folder_returns_the_same_body_the_second_time(tube, tmp_path):
    mesh = mf.read_mesh(tube)
    args = ({"bone": "bore"},)
    first = mf.reduce(mesh, *args, max_freq=1000, keep_shapes=False, cache=tmp_path / "c")
    again = mf.reduce(mesh, *args, max_freq=1000, keep_shapes=False, cache=tmp_path / "c")
    assert not first.from_cache and again.from_cache
    np.testing.assert_array_equal(again.K, first.K)
    (file,) = (tmp_path / "c").glob("*.mfb")
    assert f"{len(first.fixed_interface_frequencies_hz)} fixed-interface modes below 1000 Hz" \
        in cli("inspect", file).stdout
    other = mf.reduce(mesh, *args, max_freq=900, keep_shapes=False, cache=tmp_path / "c")
    assert not other.from_cache and len(list((tmp_path / "c").glob("*.mfb"))) == 2
