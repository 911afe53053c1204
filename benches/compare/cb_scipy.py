#!/usr/bin/env python3
"""Independent Craig-Bampton reduction with SciPy against `modalflex reduce` on the same mesh.

1. `modalflex modes MESH --count 1 --export-matrices DIR` (free-free) gives the bundle: K.mtx,
   M.mtx (all DOFs, node-major; fe_scipy.py checks them against scikit-fem to 1e-15),
   nodes.csv and sets/*.txt.
2. Here, with numpy/scipy only: the interaction-dummy patch by the same sector rule (outer
   nodes with polar angle and z in range), master points at the centroids, the RBE2 spiders as
   a sparse transformation T (u_s = u_m + theta x (x_s - x_m)), K^ = T'KT, M^ = T'MT,
   constraint modes Psi = -K_ii^-1 K_ib with one `splu` and a 12-column solve, fixed-interface
   modes by `eigsh` (shift-invert, sigma below the spectrum, k = modalflex's Sturm count + 1 so
   that the extra mode proves the count), reduced K_r, M_r, and the orthonormal frequencies
   by `scipy.linalg.eigh` of (K_r, M_r).
3. `modalflex reduce MESH ... --residual-vectors 0 --json` (plain Craig-Bampton, as here; its
   default adds residual vectors) in a child process (peak RSS from `os.wait4`).
4. Compares fixed-interface and orthonormal frequencies, prints the times of both codes
   (whole reduction from assembled matrices: modalflex's spiders + constraint_modes + eigen
   + reduced_matrices vs the same SciPy steps), the ratio, and the peak memory of both, with
   the load average before and after.

Usage: cb_scipy.py MESH [--youngs E --poisson NU --density RHO --max-freq F --modalflex EXE]
Exit code: 0 agreement, 1 disagreement, 2 usage or run error.
"""
import argparse
import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import scipy
import scipy.io
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

ROOT = Path(__file__).resolve().parents[2]


def loadavg():
    try:
        return open("/proc/loadavg").read().split()[:3]
    except OSError:
        return ["?"] * 3


def read_bundle(d):
    K = scipy.io.mmread(str(d / "K.mtx")).tocsc()
    M = scipy.io.mmread(str(d / "M.mtx")).tocsc()
    nodes = np.loadtxt(d / "nodes.csv", delimiter=",", skiprows=1)
    sets = {}
    for f in sorted((d / "sets").glob("*.txt")):
        txt = f.read_text().split()
        sets[f.stem] = np.array([int(t) for t in txt], dtype=np.int64)
    return K, M, nodes, sets


def sector(nodes, outer, th0, th1, z0, z1):
    diag = np.linalg.norm(nodes.max(0) - nodes.min(0))
    tol = 1e-9 * diag
    p = nodes[outer]
    th = np.degrees(np.arctan2(p[:, 1], p[:, 0]))
    ok_t = np.zeros(len(p), bool)
    for s in (-360.0, 0.0, 360.0):
        ok_t |= (th + s >= th0 - 1e-9) & (th + s <= th1 + 1e-9)
    ok_z = (p[:, 2] >= z0 - tol) & (p[:, 2] <= z1 + tol)
    return np.sort(outer[ok_t & ok_z])


def rbe2_transform(n_nodes, interfaces, nodes):
    """T (3n x (n_I + 6 n_i)) for rigid spiders; interior = all DOFs of non-slave nodes."""
    n = 3 * n_nodes
    slave = np.zeros(n, bool)
    for _name, s, _xm in interfaces:
        for c in range(3):
            slave[3 * s + c] = True
    interior = np.flatnonzero(~slave)
    ni = len(interior)
    rows, cols, vals = list(interior), list(range(ni)), [1.0] * ni
    for k, (_name, s, xm) in enumerate(interfaces):
        base = ni + 6 * k
        r = nodes[s] - xm
        for a, node in enumerate(s):
            rx, ry, rz = r[a]
            # u = u_m + theta x r
            g = [[1, 0, 0, 0, rz, -ry], [0, 1, 0, -rz, 0, rx], [0, 0, 1, ry, -rx, 0]]
            for c in range(3):
                for j in range(6):
                    if g[c][j] != 0.0:
                        rows.append(3 * node + c)
                        cols.append(base + j)
                        vals.append(g[c][j])
    T = sp.csc_matrix((vals, (rows, cols)), shape=(n, ni + 6 * len(interfaces)))
    return T, ni


def scipy_cb(K, M, nodes, interfaces, fmax, k_modes):
    t = {}
    t0 = time.perf_counter()
    T, ni = rbe2_transform(len(nodes), interfaces, nodes)
    Kh = (T.T @ K @ T).tocsc()
    Mh = (T.T @ M @ T).tocsc()
    Kii, Kib, Kbb = Kh[:ni, :ni].tocsc(), Kh[:ni, ni:].toarray(), Kh[ni:, ni:].toarray()
    Mii, Mib, Mbb = Mh[:ni, :ni].tocsc(), Mh[:ni, ni:].toarray(), Mh[ni:, ni:].toarray()
    t["spiders"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    lu = spla.splu(Kii)
    Psi = -lu.solve(Kib)
    t["constraint_modes"] = time.perf_counter() - t0
    res = np.linalg.norm(Kii @ Psi + Kib) / np.linalg.norm(Kib)
    t0 = time.perf_counter()
    lam_c = (2 * math.pi * fmax) ** 2
    sigma = -(2 * math.pi * 0.01 * fmax) ** 2
    lam, Phi = spla.eigsh(Kii, k=k_modes + 1, M=Mii, sigma=sigma, which="LM")
    order = np.argsort(lam)
    lam, Phi = lam[order], Phi[:, order]
    keep = lam < lam_c
    lam, Phi = lam[keep], Phi[:, keep]
    t["eigen"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    Y = Mii @ Psi + Mib
    Kr_bb = Kbb + Kib.T @ Psi
    Mr_bb = Mbb + Psi.T @ Y + Mib.T @ Psi
    Mbq = Y.T @ Phi
    nb, nq = Kbb.shape[0], len(lam)
    Kr = np.zeros((nb + nq, nb + nq))
    Mr = np.zeros_like(Kr)
    Kr[:nb, :nb] = 0.5 * (Kr_bb + Kr_bb.T)
    Mr[:nb, :nb] = 0.5 * (Mr_bb + Mr_bb.T)
    Mr[:nb, nb:] = Mbq
    Mr[nb:, :nb] = Mbq.T
    Kr[nb:, nb:] = np.diag(lam)
    Mr[nb:, nb:] = np.eye(nq)
    mu = sla.eigh(Kr, Mr, eigvals_only=True)
    t["reduced_matrices"] = time.perf_counter() - t0
    f_fixed = np.sqrt(np.maximum(lam, 0)) / (2 * math.pi)
    f_ortho = np.sqrt(np.maximum(mu, 0)) / (2 * math.pi)
    return f_fixed, f_ortho, t, res, len(keep) - int(keep.sum())


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("mesh", nargs="?", default=str(ROOT / "meshes/middle-phalanx-tet10.msh"))
    ap.add_argument("--youngs", type=float, default=1e6)
    ap.add_argument("--poisson", type=float, default=0.45)
    ap.add_argument("--density", type=float, default=1050.0)
    ap.add_argument("--max-freq", type=float, default=1500.0)
    ap.add_argument("--sector", default="-36.87,36.87,0.0095,0.0155")
    ap.add_argument("--modalflex", default=str(ROOT / "target/release/modalflex"))
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    exe = a.modalflex
    if not Path(exe).exists():
        print("no modalflex binary at %s (cargo build --release)" % exe, file=sys.stderr)
        return 2
    work = Path(tempfile.mkdtemp(prefix="cb_scipy_"))
    mat = ["--youngs", str(a.youngs), "--poisson", str(a.poisson), "--density", str(a.density)]
    bundle = work / "bundle"
    r = subprocess.run([exe, "modes", a.mesh, *mat, "--count", "1", "--export-matrices", str(bundle), "--quiet"],
                       capture_output=True, text=True)
    if r.returncode != 0:
        print(r.stderr, file=sys.stderr)
        return 2
    load0 = loadavg()
    # modalflex reduce (child process: its peak RSS from RUSAGE_CHILDREN).
    out_json = work / "body.json"
    cmd = [exe, "reduce", a.mesh, *mat, "--interface", "bone=bore:rigid", "--patch", "dummy=sector:" + a.sector,
           "--interface", "dummy=dummy:rigid", "--max-freq", str(a.max_freq), "--residual-vectors", "0",
           "-o", str(work / "body.mfb"),
           "--json", str(out_json), "--no-shapes"]
    t0 = time.perf_counter()
    with open(work / "reduce.log", "w") as log:
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT)
        _pid, status, usage = os.wait4(proc.pid, 0)  # this child's own rusage
    proc.returncode = os.waitstatus_to_exitcode(status)
    wall_mf = time.perf_counter() - t0
    if proc.returncode != 0:
        print((work / "reduce.log").read_text(), file=sys.stderr)
        return 2
    rss_mf = usage.ru_maxrss / 1024.0
    j = json.loads(out_json.read_text())
    tm = j["timing_s"]
    mf_reduce = tm["spiders"] + tm["constraint_modes"] + tm["eigen"] + tm["reduced_matrices"]
    # SciPy.
    t0 = time.perf_counter()
    K, M, nodes, sets = read_bundle(bundle)
    t_read = time.perf_counter() - t0
    th0, th1, z0, z1 = (float(v) for v in a.sector.split(","))
    dummy = sector(nodes, sets["outer"], th0, th1, z0, z1)
    bore = sets["bore"]
    itfs = [("bone", bore, nodes[bore].mean(0)), ("dummy", dummy, nodes[dummy].mean(0))]
    f_fixed, f_ortho, ts, res, extra = scipy_cb(K, M, nodes, itfs, a.max_freq, int(j["sturm_count"]))
    sc_reduce = sum(ts.values())
    rss_py = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    load1 = loadavg()
    ff_mf = np.array(j["fixed_interface_frequencies_hz"])
    fo_mf = np.array(j["orthonormal_frequencies_hz"])
    okc = len(f_fixed) == len(ff_mf) and extra == 1
    d_fixed = float(np.max(np.abs(f_fixed - ff_mf) / ff_mf)) if okc and len(ff_mf) else float("nan")
    el = slice(6, None)
    d_ortho = float(np.max(np.abs(f_ortho[el] - fo_mf[el]) / fo_mf[el])) if len(f_ortho) == len(fo_mf) else float("nan")
    slaves_ok = [len(s) for _, s, _ in itfs] == [i["slave_nodes"] for i in j["interfaces"]]
    print("mesh %s: %d DOFs free-free; interfaces bone %d nodes, dummy %d nodes (same sets: %s)"
          % (a.mesh, K.shape[0], len(bore), len(dummy), slaves_ok))
    print("fixed-interface modes below %g Hz: scipy %d, modalflex %d (Sturm %d); max rel. diff %.2e"
          % (a.max_freq, len(f_fixed), len(ff_mf), j["sturm_count"], d_fixed))
    print("orthonormal elastic frequencies: max rel. diff %.2e; constraint-mode residual scipy %.1e" % (d_ortho, res))
    print("%-34s %12s %12s" % ("stage (s)", "scipy", "modalflex"))
    for k in ("spiders", "constraint_modes", "eigen", "reduced_matrices"):
        print("%-34s %12.3f %12.3f" % (k, ts[k], tm[k]))
    print("%-34s %12.3f %12.3f   ratio %.1fx" % ("whole reduction from K, M", sc_reduce, mf_reduce, sc_reduce / mf_reduce))
    print("%-34s %12.1f %12.1f" % ("peak RSS (MB)", rss_py, rss_mf))
    print("(scipy read of the bundle %.2f s not counted; modalflex wall incl. read+assembly %.2f s)" % (t_read, wall_mf))
    print("load average before %s, after %s; scipy %s, numpy %s" % (" ".join(load0), " ".join(load1), scipy.__version__, np.__version__))
    summary = {"mesh": a.mesh, "dofs": K.shape[0], "modes": len(ff_mf), "scipy_s": ts, "modalflex_s": tm,
               "ratio": sc_reduce / mf_reduce, "rss_mb": {"scipy": rss_py, "modalflex": rss_mf},
               "max_rel_diff_fixed": d_fixed, "max_rel_diff_orthonormal": d_ortho, "load_before": load0, "load_after": load1}
    if a.json:
        Path(a.json).write_text(json.dumps(summary, indent=1, default=float))
    good = okc and slaves_ok and d_fixed < 1e-8 and d_ortho < 1e-8
    return 0 if good else 1


if __name__ == "__main__":
    sys.exit(main())
