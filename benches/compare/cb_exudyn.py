#!/usr/bin/env python3
"""Craig-Bampton with Exudyn's `FEMinterface.ComputeHurtyCraigBamptonModes` against `modalflex reduce`.

Both codes reduce the SAME matrices with the SAME interface node sets, so only the reduction
is compared and timed:

1. `modalflex modes MESH --count 1 --export-matrices DIR` (free-free) writes the bundle K.mtx,
   M.mtx (all 3n DOFs, node-major: node i has DOFs 3i, 3i+1, 3i+2), nodes.csv and sets/*.txt
   (the K and M that fe_scipy.py checks against scikit-fem). Exudyn's FEMinterface gets
   them as they are (`fem.nodes = {"Position": nodes}`, `fem.stiffnessMatrix = K`,
   `fem.massMatrix = M`, scipy CSR; Exudyn numbers node i's DOFs 3i..3i+2 as well).
2. Interfaces: bone = the `bore` set; dummy = the nodes of `outer` in the sector
   `--sector TH0,TH1,Z0,Z1` (degrees, m), by cb_scipy.py's `sector` rule, which is the rule
   of modalflex's `--patch dummy=sector:...` (the run checks that both codes' node counts are
   the same).
3. `modalflex reduce MESH --interface bone=bore:rigid --patch dummy=sector:... --interface
   dummy=dummy:rigid --max-freq F --residual-vectors 0 --no-shapes --json` (plain
   Craig-Bampton; modalflex's default adds one block of residual vectors, which Exudyn does
   not have). Its reduction time is the sum of its JSON timings spiders + constraint_modes +
   eigen + reduced_matrices (as cb_scipy.py takes it; reading and assembly excluded).
4. Exudyn (child process): `ComputeHurtyCraigBamptonModes([bore, dummy], nEigenModes=n_q,
   useSparseSolver=True, computationMode=HCBstaticModeSelection.RBE2,
   excludeRigidBodyMotion=False)` with n_q = the number of fixed-interface modes modalflex
   found below F (its inertia-proved count: Exudyn cannot find a cutoff count itself).
   Its time is that call alone. The projection V'KV, V'MV (what Exudyn's
   ObjectFFRFreducedOrderInterface does first with the basis) is timed separately and
   shown as a second ratio.

What Exudyn's HCB computes (exudyn 1.13.6, exudyn/FEM.py), versus modalflex:
  - fixed-interface modes: `eigsh(Kii, k=n_q, M=Mii, sigma=0, which="LM")` with Kii, Mii = K, M
    without ALL DOFs of every boundary node (SuperLU shift-invert, ARPACK). Holding a rigid
    (RBE2) spider's master fixed fixes all its slave nodes, so this is the same eigenproblem
    as modalflex's fixed-interface problem (the interior DOFs are the DOFs of the nodes in no
    interface) -> the fixed-interface frequencies are compared (max relative difference <
    `--freq-tol`, 1e-8). Exudyn computes exactly k = n_q modes; it does not prove that
    these are all the modes below F (modalflex's inertia count does).
  - static modes, RBE2 mode: per boundary list, the 6 rigid motions of its nodes about
    the weighted midpoint (weights 1/n_nodes by default: the centroid, as modalflex's
    master point), as columns [I, Skew(p)] on the boundary DOFs, and -Kii^-1 Kib T on the
    interior (`factorized(Kii)`, SuperLU). Skew(p) theta = p x theta = -(theta x p): Exudyn's
    rotation coordinates are minus modalflex's (u = u_m + theta x r), i.e. the same columns
    up to sign, so the same span as modalflex's rigid-spider constraint modes. With the
    default `excludeRigidBodyMotion=True` Exudyn drops the FIRST interface's 6 static modes
    (the bone interface becomes the floating frame's reference, the basis has 6 + n_q
    columns); this script passes False so that the basis has all 12 interface columns +
    n_q modes, like modalflex's body (12 + n_q reduced DOFs).
  - Exudyn returns the basis only (dense, 3n x (12 + n_q), `fem.modeBasis`), not orthonormal
    interface/modal coordinates; here the reduced K_r = V'KV and M_r = V'MV are formed and the
    free-free frequencies of (K_r, M_r) (`scipy.linalg.eigh`) are compared with modalflex's
    `orthonormal_frequencies_hz` (elastic ones, the 6 rigid ones only counted). The same
    span gives the same Ritz values, so they must agree to `--freq-tol` as well.
  - Not in Exudyn's HCB: RBE3 spiders with modalflex's tributary-area weights (Exudyn's RBE3
    mode is a different, SVD-based construction: not compared), residual vectors, damping,
    an inertia count, the reduced matrices in interface coordinates.

Timing: `--repeat` rounds, alternating the order (modalflex first in odd rounds, Exudyn first in
even ones), each side in its own child process (peak RSS via os.wait4; Exudyn's child also
reads the bundle and imports exudyn, which is in its RSS but not in its time), the 1-minute
load average before each round; medians and the range of the per-round ratio
(Exudyn time / modalflex time).

Usage (the venv must have exudyn: pip install -r benches/compare/requirements-exudyn.txt):
    python benches/compare/cb_exudyn.py MESH.msh [--youngs 1e6 --poisson 0.45 --density 1050] \\
        [--max-freq 1500] [--sector=-36.87,36.87,0.0095,0.0155] [--repeat 3] [--threads N] \\
        [--modalflex PATH] [--json OUT.json]
Exit code: 0 counts and frequencies agree, 1 they disagree, 2 a usage or run error (also when
exudyn cannot be imported).
"""
import argparse
import datetime
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
import traceback
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from eigen_speed import ROOT, load, run_child  # noqa: E402

SECTOR = "-36.87,36.87,0.0095,0.0155"


def interface_sets(bundle, sector_spec):
    from cb_scipy import read_bundle, sector
    K, M, nodes, sets = read_bundle(bundle)
    th0, th1, z0, z1 = (float(v) for v in sector_spec.split(","))
    dummy = sector(nodes, sets["outer"], th0, th1, z0, z1)
    return K, M, nodes, sets["bore"], dummy


def worker(a):
    """The Exudyn side: HCB on the bundle; writes a JSON (or {"error": ...})."""
    try:
        import numpy as np
        import scipy
        import scipy.linalg as sla
        import exudyn
        from exudyn.FEM import FEMinterface, HCBstaticModeSelection
        K, M, nodes, bore, dummy = interface_sets(Path(a.bundle), a.sector)
        K, M = K.tocsr(), M.tocsr()
        fem = FEMinterface()
        fem.nodes = {"Position": np.asarray(nodes, dtype=float)}
        fem.stiffnessMatrix = K
        fem.massMatrix = M
        t0 = time.perf_counter()
        fem.ComputeHurtyCraigBamptonModes(boundaryNodesList=[bore, dummy], nEigenModes=a.n_modes,
                                          useSparseSolver=True, computationMode=HCBstaticModeSelection.RBE2,
                                          excludeRigidBodyMotion=False)
        t_hcb = time.perf_counter() - t0
        V = fem.modeBasis["matrix"]
        t0 = time.perf_counter()
        Kr = V.T @ (K @ V)
        Mr = V.T @ (M @ V)
        t_proj = time.perf_counter() - t0
        Kr, Mr = 0.5 * (Kr + Kr.T), 0.5 * (Mr + Mr.T)
        mu = sla.eigh(Kr, Mr, eigvals_only=True)
        f_fixed = np.sort(np.asarray(fem.GetEigenFrequenciesHz(), dtype=float))
        f_ortho = np.sqrt(np.maximum(mu, 0.0)) / (2 * math.pi)
        # the static columns must be K-harmonic on the interior (K V = 0 on the interior rows)
        nb_cols = V.shape[1] - a.n_modes
        boundary = np.zeros(K.shape[0], bool)
        for s in (bore, dummy):
            for c in range(3):
                boundary[3 * s + c] = True
        KV = K @ V[:, :nb_cols]
        static_res = float(np.linalg.norm(KV[~boundary]) / np.linalg.norm(KV[boundary]))
        r = {"hcb_s": t_hcb, "projection_s": t_proj, "basis_shape": list(V.shape), "static_columns": nb_cols,
             "f_fixed": f_fixed.tolist(), "f_ortho": f_ortho.tolist(), "static_residual": static_res,
             "slave_nodes": [len(bore), len(dummy)],
             "midpoints": [nodes[bore].mean(0).tolist(), nodes[dummy].mean(0).tolist()],
             "versions": {"exudyn": exudyn.__version__, "scipy": scipy.__version__, "numpy": np.__version__},
             "dofs": int(K.shape[0])}
    except Exception as e:  # reported by the parent
        r = {"error": "%s: %s" % (type(e).__name__, e), "traceback": traceback.format_exc()}
    with open(a.out, "w") as f:
        json.dump(r, f)


def max_rel(a, b, skip=0):
    if len(a) != len(b):
        return float("nan")
    d = [abs(x - y) / y for x, y in list(zip(a, b))[skip:]]
    return max(d) if d else 0.0


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("mesh", nargs="?", help="Gmsh MSH file (with sets bore and outer)")
    ap.add_argument("--youngs", type=float, default=1e6)
    ap.add_argument("--poisson", type=float, default=0.45)
    ap.add_argument("--density", type=float, default=1050.0)
    ap.add_argument("--max-freq", type=float, default=1500.0)
    ap.add_argument("--sector", default=SECTOR, help="dummy patch TH0,TH1,Z0,Z1 (default %s; write --sector=-30,... when it starts "
                    "with a minus)" % SECTOR)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--freq-tol", type=float, default=1e-8)
    ap.add_argument("--modalflex", default=str(ROOT / "target" / "release" / "modalflex"))
    ap.add_argument("--keep", default=None, help="work directory (default: a temp dir)")
    ap.add_argument("--json", default=None)
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--bundle", help=argparse.SUPPRESS)
    ap.add_argument("--n-modes", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--out", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.worker:
        return worker(a)
    if not a.mesh:
        ap.error("no mesh given")
    if a.repeat < 1:
        ap.error("--repeat must be >= 1")
    if not Path(a.mesh).exists():
        print("no mesh %s" % a.mesh, file=sys.stderr)
        return 2
    if not Path(a.modalflex).exists():
        print("no modalflex binary at %s (cargo build --release, or --modalflex PATH)" % a.modalflex, file=sys.stderr)
        return 2
    r = subprocess.run([sys.executable, "-c", "import exudyn, exudyn.FEM; print(exudyn.__version__)"],
                       capture_output=True, text=True)
    if r.returncode != 0:
        print("exudyn cannot be imported by %s (pip install -r %s):\n%s" % (
            sys.executable, HERE / "requirements-exudyn.txt", r.stderr.strip()), file=sys.stderr)
        return 2
    env = dict(os.environ)
    if a.threads:
        for v in ["RAYON_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"]:
            env[v] = str(a.threads)
    work = Path(a.keep) if a.keep else Path(tempfile.mkdtemp(prefix="cb_exudyn_"))
    work.mkdir(parents=True, exist_ok=True)
    mat = ["--youngs", repr(a.youngs), "--poisson", repr(a.poisson), "--density", repr(a.density)]
    bundle = work / "bundle"
    rc, _, _ = run_child([a.modalflex, "modes", a.mesh, *mat, "--count", "1", "--export-matrices", str(bundle),
                          "--quiet"], env)
    if rc != 0 or not (bundle / "K.mtx").exists():
        print("modalflex modes --export-matrices failed on %s (exit %d)" % (a.mesh, rc), file=sys.stderr)
        return 2
    reduce_cmd = [a.modalflex, "reduce", a.mesh, *mat, "--interface", "bone=bore:rigid",
                  "--patch", "dummy=sector:" + a.sector, "--interface", "dummy=dummy:rigid",
                  "--max-freq", repr(a.max_freq), "--residual-vectors", "0", "-o", str(work / "body.mfb"),
                  "--no-shapes"]
    first = work / "first.json"
    rc, _, _ = run_child(reduce_cmd + ["--json", str(first)], env)
    if rc != 0:
        print("modalflex reduce failed (exit %d): %s" % (rc, " ".join(reduce_cmd)), file=sys.stderr)
        return 2
    j0 = json.loads(first.read_text())
    n_q = len(j0["fixed_interface_frequencies_hz"])
    print("threads: %s; OMP %s, OPENBLAS %s, RAYON %s; %d fixed-interface modes below %g Hz (modalflex, inertia %s)" % (
        a.threads, env.get("OMP_NUM_THREADS"), env.get("OPENBLAS_NUM_THREADS"), env.get("RAYON_NUM_THREADS"),
        n_q, a.max_freq, j0.get("sturm_count")))
    rounds = []
    bad = False
    for rnd in range(a.repeat):
        rec = {"load": load()}
        order = ["mf", "ex"] if rnd % 2 == 0 else ["ex", "mf"]
        for side in order:
            if side == "mf":
                out = work / "mf.json"
                rec["load_modalflex"] = load()
                rc, wall, rss = run_child(reduce_cmd + ["--json", str(out)], env)
                if rc != 0:
                    print("modalflex reduce failed (exit %d)" % rc, file=sys.stderr)
                    return 2
                j = json.loads(out.read_text())
                tm = j["timing_s"]
                rec.update({"modalflex_s": tm, "modalflex_reduce_s": tm["spiders"] + tm["constraint_modes"]
                            + tm["eigen"] + tm["reduced_matrices"], "modalflex_wall_s": wall,
                            "modalflex_rss_mib": rss})
                mf = j
            else:
                eo = work / "exudyn.json"
                if eo.exists():
                    eo.unlink()
                rec["load_exudyn"] = load()
                rc, wall, rss = run_child([sys.executable, __file__, "--worker", "--bundle", str(bundle),
                                           "--sector=" + a.sector, "--n-modes", str(n_q), "--out", str(eo)], env)
                if rc != 0 or not eo.exists():
                    print("the Exudyn worker died (exit %d)" % rc, file=sys.stderr)
                    return 2
                ex = json.loads(eo.read_text())
                if "error" in ex:
                    print("Exudyn's HCB failed: %s\n%s" % (ex["error"], ex["traceback"]), file=sys.stderr)
                    return 2
                rec.update({"exudyn_hcb_s": ex["hcb_s"], "exudyn_projection_s": ex["projection_s"],
                            "exudyn_wall_s": wall, "exudyn_rss_mib": rss})
        ff_mf, fo_mf = mf["fixed_interface_frequencies_hz"], mf["orthonormal_frequencies_hz"]
        rigid = int(mf.get("rigid_modes", 6))
        rec["ratio"] = rec["exudyn_hcb_s"] / rec["modalflex_reduce_s"]
        rec["ratio_with_projection"] = (rec["exudyn_hcb_s"] + rec["exudyn_projection_s"]) / rec["modalflex_reduce_s"]
        rec["d_fixed"] = max_rel(ex["f_fixed"], ff_mf)
        rec["d_ortho"] = max_rel(ex["f_ortho"], fo_mf, skip=rigid)
        sets_ok = ex["slave_nodes"] == [i["slave_nodes"] for i in mf["interfaces"]]
        counts_ok = (len(ex["f_fixed"]) == len(ff_mf) == n_q and len(ex["f_ortho"]) == len(fo_mf)
                     and ex["basis_shape"][1] == mf["reduced_dofs"])
        rec["ok"] = bool(sets_ok and counts_ok and rec["d_fixed"] < a.freq_tol and rec["d_ortho"] < a.freq_tol)
        bad |= not rec["ok"]
        print("round %d (%s first): load %.2f; modalflex reduction %.3f s (%.0f MiB); Exudyn HCB %.3f s "
              "(+ projection %.3f s, %.0f MiB); ratio %.2f (%.2f with projection); max rel. diff fixed %.1e, "
              "free-free %.1e%s" % (
                  rnd + 1, "modalflex" if order[0] == "mf" else "Exudyn", rec["load"], rec["modalflex_reduce_s"],
                  rec["modalflex_rss_mib"], rec["exudyn_hcb_s"], rec["exudyn_projection_s"], rec["exudyn_rss_mib"],
                  rec["ratio"], rec["ratio_with_projection"], rec["d_fixed"], rec["d_ortho"],
                  "" if rec["ok"] else "  DISAGREE"), flush=True)
        rounds.append(rec)
    med = lambda k: statistics.median(x[k] for x in rounds)  # noqa: E731
    ratios = [x["ratio"] for x in rounds]
    print()
    print("mesh %s: %d DOFs free-free; interfaces bone %d nodes, dummy %d nodes (modalflex: %s; same: %s)" % (
        a.mesh, ex["dofs"], ex["slave_nodes"][0], ex["slave_nodes"][1],
        [i["slave_nodes"] for i in mf["interfaces"]], sets_ok))
    mid_d = max(math.dist(p, i["position"]) for p, i in zip(ex["midpoints"], mf["interfaces"]))
    print("master points: the centroids (Exudyn's midpoint rule with its default 1/n weights) vs modalflex's "
          "positions differ by %.1e m (the span does not depend on them)" % mid_d)
    print("fixed-interface modes: Exudyn %d (asked for %d), modalflex %d (inertia %s); max rel. diff %.2e" % (
        len(ex["f_fixed"]), n_q, len(ff_mf), mf.get("sturm_count"), rounds[-1]["d_fixed"]))
    print("reduced body: Exudyn basis %d x %d (%d static columns), modalflex %d reduced DOFs; free-free elastic "
          "frequencies max rel. diff %.2e; Exudyn static-column interior residual %.1e" % (
              ex["basis_shape"][0], ex["basis_shape"][1], ex["static_columns"], mf["reduced_dofs"],
              rounds[-1]["d_ortho"], ex["static_residual"]))
    print("%-44s %12s %12s" % ("median of %d rounds (s)" % a.repeat, "Exudyn", "modalflex"))
    print("%-44s %12.3f %12.3f" % ("reduction (Exudyn: HCB call)", med("exudyn_hcb_s"), med("modalflex_reduce_s")))
    print("%-44s %12.3f %12s" % ("  + projection V'KV, V'MV", med("exudyn_projection_s"), "(included)"))
    for k in ("spiders", "constraint_modes", "eigen", "reduced_matrices"):
        print("%-44s %12s %12.3f" % ("  modalflex " + k, "", statistics.median(x["modalflex_s"][k] for x in rounds)))
    print("ratio Exudyn / modalflex: median %.2f (range %.2f-%.2f); with the projection %.2f" % (
        statistics.median(ratios), min(ratios), max(ratios), med("ratio_with_projection")))
    print("peak RSS (MiB): Exudyn %.0f, modalflex %.0f; load median %.2f (range %.2f-%.2f); exudyn %s, scipy %s, numpy %s"
          % (max(x["exudyn_rss_mib"] for x in rounds), max(x["modalflex_rss_mib"] for x in rounds), med("load"),
             min(x["load"] for x in rounds), max(x["load"] for x in rounds), ex["versions"]["exudyn"],
             ex["versions"]["scipy"], ex["versions"]["numpy"]))
    print("%s (tolerance %g)" % ("agree" if not bad else "DISAGREE", a.freq_tol))
    if a.json:
        summary = {"date": datetime.date.today().isoformat(), "mesh": a.mesh, "dofs": ex["dofs"], "youngs": a.youngs,
                   "poisson": a.poisson, "density": a.density, "max_freq": a.max_freq, "sector": a.sector,
                   "threads": a.threads, "fixed_interface_modes": n_q, "slave_nodes": ex["slave_nodes"],
                   "rounds": rounds, "ratio_median": statistics.median(ratios), "ratio_min": min(ratios),
                   "ratio_max": max(ratios), "exudyn_hcb_median_s": med("exudyn_hcb_s"),
                   "modalflex_reduce_median_s": med("modalflex_reduce_s"), "load_median": med("load"),
                   "exudyn_rss_max_mib": max(x["exudyn_rss_mib"] for x in rounds),
                   "modalflex_rss_max_mib": max(x["modalflex_rss_mib"] for x in rounds),
                   "f_fixed_exudyn": ex["f_fixed"], "f_ortho_exudyn": ex["f_ortho"],
                   "versions": ex["versions"], "ok": not bad}
        Path(a.json).write_text(json.dumps(summary, indent=1))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
