#!/usr/bin/env python3
"""Quick self-test of the comparison scripts; needs no Rust binary (about a minute).

1. The Walkington 14-point rule typed into fe_scipy.py integrates every monomial of degree
   <= 5 exactly on the reference tetrahedron.
2. Small tubes from make_tube_gmsh.py (curved Tet10 MSH 4.1, Tet10 MSH 2.2, Tet4 MSH 2.2):
   the skfem assembly in node-major order passes physics checks that do not depend on the
   code under test: rigid translations and rotations have zero strain energy; a linear
   displacement field has energy V (lam tr(eps)^2 + 2 mu eps:eps); the mass of a unit
   translation is rho V, with V the exact polyhedral volume for Tet4 and, for the curved
   Tet10, between that and the true annulus volume (so the midside nodes really curve it).
3. fe_scipy.py against fake_modalflex.py (same CLI contract, dense scipy eigh) reports
   agreement: clamped at the bore, free-free, and without a Sturm count in the JSON.
4. Negative cases: K off by 1e-6, a mode missing -> fe_scipy.py exits 1 and says DISAGREE.
5. Informational: how far skfem's own intorder-4 rule is from the modalflex rule on the
   curved mesh (the reason fe_scipy.py defaults to --quadrature modalflex).

Runs with OMP/OpenBLAS threads = 1 (it times nothing that matters).
"""

import json
import math
import os
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = "1"

import numpy as np  # noqa: E402

sys.path.insert(0, str(HERE))
import fe_scipy  # noqa: E402
import make_tube_gmsh  # noqa: E402

PY = sys.executable
RESULTS = []


def check(name, ok, detail=""):
    RESULTS.append((name, bool(ok)))
    print("%s %s%s" % ("ok  " if ok else "FAIL", name, ("  (" + detail + ")") if detail else ""), flush=True)


def quadrature_test():
    X, W = fe_scipy.walkington14()
    worst = 0.0
    for a in range(6):
        for b in range(6 - a):
            for c in range(6 - a - b):
                exact = math.factorial(a) * math.factorial(b) * math.factorial(c) / math.factorial(a + b + c + 3)
                q = np.sum(W * X[0] ** a * X[1] ** b * X[2] ** c)
                worst = max(worst, abs(q - exact) / exact)
    check("walkington14 exact to degree 5", worst < 1e-13 and np.all(W > 0), "max rel err %.1e" % worst)
    for name, (X, W), deg in [("centroid1", fe_scipy.tet_centroid1(), 1), ("classic4", fe_scipy.tet_classic4(), 2)]:
        worst = 0.0
        for a in range(deg + 1):
            for b in range(deg + 1 - a):
                for c in range(deg + 1 - a - b):
                    exact = math.factorial(a) * math.factorial(b) * math.factorial(c) / math.factorial(a + b + c + 3)
                    worst = max(worst, abs(np.sum(W * X[0] ** a * X[1] ** b * X[2] ** c) - exact) / exact)
        check("%s exact to degree %d" % (name, deg), worst < 1e-13, "max rel err %.1e" % worst)


def physics_test(path, ri, ro, length, nt):
    E, nu, rho = 1e6, 0.45, 1050.0
    fm = fe_scipy.read_msh(path)
    K, M, _ = fe_scipy.assemble(fm, E, nu, rho, [], check=True)  # free-free, node-major
    x = fm.points
    n = len(x)
    tag = "%s (Tet%d)" % (path.name, fm.tets.shape[1])
    kn = np.abs(K).max()
    # rigid-body modes: zero energy
    worst = 0.0
    for c in range(3):
        u = np.zeros(3 * n)
        u[c::3] = 1.0
        worst = max(worst, np.abs(K @ u).max() / (kn * np.abs(u).max()))
    for axis in range(3):
        w = np.zeros(3)
        w[axis] = 1.0
        u = np.cross(w, x).ravel()
        worst = max(worst, np.abs(K @ u).max() / (kn * np.abs(u).max()))
    check("%s: rigid-body modes have zero force" % tag, worst < 1e-11, "max |K u|/(|K| |u|) = %.1e" % worst)
    # volume from the mass of a unit translation
    u = np.zeros(3 * n)
    u[0::3] = 1.0
    V = u @ (M @ u) / rho
    # exact volume of the straight-sided (polyhedral) mesh
    t = x[fm.tets[:, :4]]
    Vpoly = np.sum(np.einsum("ij,ij->i", np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), t[:, 3] - t[:, 0])) / 6
    Vtrue = math.pi * (ro ** 2 - ri ** 2) * length
    if fm.order == 1:
        check("%s: mass of translation = rho V_polyhedron" % tag, abs(V / Vpoly - 1) < 1e-12,
              "V/Vpoly - 1 = %.1e" % (V / Vpoly - 1))
    else:
        # chords cut the outer cylinder and bulge into the bore: the polygonal volume is off
        # by O(h^2); the curved Tet10 volume must be much closer to the annulus
        e10, e4 = abs(V / Vtrue - 1), abs(Vpoly / Vtrue - 1)
        check("%s: curved Tet10 volume closer to the annulus than the polygon" % tag, e10 < 0.05 * e4,
              "|V/Vtrue-1| = %.2e vs polygon %.2e" % (e10, e4))
    # mass symmetric positive definite-ish, K symmetric
    asym = max(abs(K - K.T).max() / kn, abs(M - M.T).max() / abs(M).max())
    check("%s: K and M symmetric" % tag, asym < 1e-14, "%.1e" % asym)
    # linear displacement field u = A x: energy = V (lam tr(eps)^2 + 2 mu eps:eps)
    rng = np.random.default_rng(1)
    A = rng.standard_normal((3, 3)) * 1e-3
    u = (x @ A.T).ravel()
    eps = 0.5 * (A + A.T)
    lam, mu = fe_scipy.lame_parameters(E, nu)
    want = V * (lam * np.trace(eps) ** 2 + 2 * mu * np.sum(eps * eps))
    got = u @ (K @ u)
    check("%s: energy of a uniform strain field" % tag, abs(got / want - 1) < 1e-11,
          "rel err %.1e" % abs(got / want - 1))


def run_compare(mesh, out, extra=(), env_extra=None):
    env = dict(os.environ)
    env.update(env_extra or {})
    js = out / "summary.json"
    cmd = [PY, str(HERE / "fe_scipy.py"), str(mesh), "--modalflex", str(HERE / "fake_modalflex.py"),
           "--out-dir", str(out), "--json", str(js), "--repeat", "1", *extra]
    r = subprocess.run(cmd, env=env, capture_output=True, text=True)
    log = r.stdout + r.stderr
    (out / "log.txt").write_text(log)
    s = json.loads(js.read_text()) if js.exists() and r.returncode in (0, 1) else None
    return r.returncode, s, log


def main():
    quadrature_test()
    with tempfile.TemporaryDirectory(prefix="modalflex-compare-selftest-") as tmp:
        tmp = Path(tmp)
        ri, ro, L, nt = 0.004, 0.009, 0.025, 8
        meshes = {}
        for name, order, fmt in [("tube10-v41", 2, "4.1"), ("tube10-v22", 2, "2.2"), ("tube4-v22", 1, "2.2")]:
            p = tmp / (name + ".msh")
            xyz, _, tets, faces = make_tube_gmsh.build(ri, ro, L, nt, 1, 3, order)
            (make_tube_gmsh.write_msh41 if fmt == "4.1" else make_tube_gmsh.write_msh22)(p, xyz, tets, faces)
            meshes[name] = p
        # the same mesh through both readers
        a, b = fe_scipy.read_msh(meshes["tube10-v41"]), fe_scipy.read_msh(meshes["tube10-v22"])
        same = (np.array_equal(a.points, b.points) and np.array_equal(a.tets, b.tets)
                and all(np.array_equal(a.node_sets[k], b.node_sets[k]) for k in ("bore", "outer", "ends")))
        check("MSH 4.1 and 2.2 read to the same mesh and node sets", same)
        # node numbering follows node tags, not file order: shuffle the $Nodes lines of a 2.2 file
        lines = meshes["tube10-v22"].read_text().splitlines()
        i0 = lines.index("$Nodes") + 2
        n = int(lines[i0 - 1])
        body = lines[i0:i0 + n]
        np.random.default_rng(0).shuffle(body)
        shuffled = tmp / "tube10-v22-shuffled.msh"
        shuffled.write_text("\n".join(lines[:i0] + body + lines[i0 + n:]) + "\n")
        c = fe_scipy.read_msh(shuffled)
        check("nodes are numbered in tag order whatever the file order",
              np.array_equal(c.points, b.points) and np.array_equal(c.tets, b.tets)
              and np.array_equal(c.node_sets["bore"], b.node_sets["bore"]))
        # the real-Gmsh meshes shipped in the repo (lines/points/other entities skipped)
        g41, g22 = fe_scipy.ROOT / "meshes" / "gmsh-tube-o2-v41.msh", fe_scipy.ROOT / "meshes" / "gmsh-tube-o2-v22.msh"
        if g41.exists() and g22.exists():
            a41, a22 = fe_scipy.read_msh(g41), fe_scipy.read_msh(g22)
            same = (np.array_equal(a41.points, a22.points) and np.array_equal(a41.tets, a22.tets)
                    and set(a41.node_sets) == set(a22.node_sets)
                    and all(np.array_equal(a41.node_sets[k], a22.node_sets[k]) for k in a41.node_sets))
            check("shipped real-Gmsh tube: MSH 4.1 and 2.2 read alike", same and a41.order == 2,
                  "%d nodes, %d Tet%d, sets %s" % (len(a41.points), len(a41.tets), a41.tets.shape[1],
                                                   sorted(a41.node_sets)))
        bore = a.node_sets["bore"]
        check("bore node set is exactly the nodes at r = inner radius",
              np.array_equal(bore, np.flatnonzero(np.isclose(np.hypot(a.points[:, 0], a.points[:, 1]), ri))))
        for p in meshes.values():
            physics_test(p, ri, ro, L, nt)

        cases = [
            ("Tet10 v4.1 clamped bore", "tube10-v41", ["--fix", "bore"], {}, 0),
            ("Tet10 v2.2 clamped bore+ends", "tube10-v22", ["--fix", "bore", "--fix", "ends"], {}, 0),
            ("Tet4 v2.2 clamped bore", "tube4-v22", ["--fix", "bore", "--max-freq", "3000"], {}, 0),
            ("Tet10 free-free", "tube10-v41", ["--free", "--max-freq", "1000"], {}, 0),
            ("Tet10 no sturm_count (k grows)", "tube10-v41", ["--fix", "bore", "--max-freq", "2500"],
             {"FAKE_MODALFLEX_NO_STURM": "1"}, 0),
            ("negative: K off by 1e-6", "tube10-v41", ["--fix", "bore"], {"FAKE_MODALFLEX_PERTURB": "1e-6"}, 1),
            ("negative: a mode missing", "tube10-v41", ["--fix", "bore"], {"FAKE_MODALFLEX_DROP_MODE": "1"}, 1),
        ]
        for i, (name, mesh, extra, env, want_rc) in enumerate(cases):
            out = tmp / ("case%d" % i)
            rc, s, log = run_compare(meshes[mesh], out, extra, env)
            if s is None:
                check(name, False, "rc %d, no summary:\n%s" % (rc, log[-2000:]))
                continue
            detail = "rc %d, modes %d/%d, dK %.1e, dM %.1e, dfreq %.1e, eigsh calls %s" % (
                rc, s["modes_eigsh"], s["modes_modalflex"], s["rel_fro_K"], s["rel_fro_M"],
                s["max_rel_freq_diff"], [c[0] for c in s["eigsh_calls"]])
            if want_rc == 0:
                ok = rc == 0 and s["agree"] and s["modes_eigsh"] > 0 and "RESULT: agree" in log
            else:
                ok = rc == 1 and not s["agree"] and "RESULT: DISAGREE" in log
            check(name, ok, detail)
            if not ok:
                print(log[-3000:])

        # a missing / contract-less modalflex is a run error (exit 2), before any work
        r = subprocess.run([PY, str(HERE / "fe_scipy.py"), str(meshes["tube4-v22"]),
                            "--modalflex", str(tmp / "no-such-modalflex"), "--out-dir", str(tmp / "nx")],
                           capture_output=True, text=True)
        check("missing modalflex binary: exit 2", r.returncode == 2 and "does not exist" in r.stderr,
              "rc %d" % r.returncode)

        # free-free: six rigid-body modes at ~0 Hz must be among the modes
        s = json.loads((tmp / "case3" / "summary.json").read_text())
        f = np.array(s["frequencies_eigsh_hz"])
        check("free-free has exactly 6 near-zero modes", np.sum(np.abs(f) < 1.0) == 6,
              "first: %s" % np.array2string(f[:8], precision=3))
        # the k-growing loop of modes_below, started far too low, against dense eigh
        fm = fe_scipy.read_msh(meshes["tube10-v41"])
        K, M, _ = fe_scipy.assemble(fm, 1e6, 0.45, 1050.0, ["bore"])
        import scipy.linalg as sla
        fd = fe_scipy.freqs_of(sla.eigh(K.toarray(), M.toarray(), eigvals_only=True))
        fd = fd[fd < 2500.0]
        fs, calls, _ = fe_scipy.modes_below(K, M, 2500.0, count=None, estimate=5)
        check("modes_below without a count: k grows until past the cutoff",
              len(calls) > 1 and len(fs) == len(fd) and np.allclose(fs, fd, rtol=1e-10, atol=0),
              "%d modes, calls k = %s" % (len(fs), [c[0] for c in calls]))

        # informational: skfem intorder 4 vs the modalflex rule on the curved mesh
        out = tmp / "quad"
        rc, s, log = run_compare(meshes["tube10-v41"], out, ["--fix", "bore", "--quadrature", "skfem"])
        if s:
            print("info: curved Tet10 tube (8 sectors), skfem intorder 4 vs the 14-point rule: "
                  "rel. Frobenius diff K %.2e, M %.2e" % (s["rel_fro_K"], s["rel_fro_M"]))
        out = tmp / "quad4"
        rc, s, log = run_compare(meshes["tube4-v22"], out, ["--fix", "bore", "--quadrature", "skfem"])
        check("Tet4: skfem intorder 2 gives the same matrices (both rules exact)", rc == 0 and s and s["agree"],
              "dK %.1e, dM %.1e" % (s["rel_fro_K"], s["rel_fro_M"]) if s else "rc %d" % rc)

    n_ok = sum(ok for _, ok in RESULTS)
    n_fail = len(RESULTS) - n_ok
    print("%d passed, %d failed" % (n_ok, n_fail))
    return 0 if n_fail == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
