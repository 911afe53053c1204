#!/usr/bin/env python3
"""All modes below a cutoff: a windowed scipy `eigsh` peer raced against `modalflex modes`.

eigen_speed.py gives scipy the mode count in advance and one eigsh call with k = count + 1.
That is fine for tens of modes but not what anyone does for hundreds: ARPACK's work grows
with k^2. This script's peer is what a strong scipy user writes for "every mode below f_c"
(SuperLU + ARPACK shift-invert, windows of at most `--window-k` eigenvalues):

1. **Cutoff factor and inertia.** K - sigma_c M, sigma_c = (2 pi f_c)^2, is factorised once
   with `scipy.sparse.linalg.splu` in SuperLU's symmetric mode (`permc_spec=MMD_AT_PLUS_A`,
   `diag_pivot_thresh=0`, `SymmetricMode=True`). SuperLU returns Pr A Pc = L U; when it kept
   every pivot on the diagonal (perm_r == perm_c, checked) this is P A P' = L U with L unit
   lower, so U = D L' and by Sylvester's law the number of eigenvalues below sigma_c is the
   number of negative entries of diag(U). If SuperLU pivoted off the diagonal
   (perm_r != perm_c) the signs of diag(U) say nothing about the inertia, and the target
   count is then modalflex's exported `sturm_count` -- the run says so ("inertia: modalflex
   sturm_count"). scipy has no sparse LDL' with inertia (scipy.linalg.ldl is dense). This
   no-pivot factor is also the fastest SuperLU set-up here (at the cutoff of the 3k and 6k
   DOF tubes 2-3x fewer factor values and 2-4x faster than splu's default, COLAMD with
   partial pivoting, which is what eigsh uses when it factorises itself), so every window
   uses it. Without pivoting the factor of an indefinite matrix has no stability guarantee:
   the residuals of the returned pairs are computed (JSON `max_residual` per window) and
   the frequencies are compared with modalflex's.
2. **Window 0** at sigma_0 = -(2 pi 0.01 f_c)^2 (below every eigenvalue, so free-free
   bodies work too), k = min(window_k, N + 1) with N the target count.
3. **Windows.** Each window is one `eigsh(K, k, M, sigma=s_j, which="LM", OPinv=...)` with a
   prebuilt OPinv (a LinearOperator on one splu of K - s_j M, so the factor is not made
   twice), returning the k eigenvalues nearest s_j and their vectors; d_j = max |lam - s_j|.
   A window owns [min(lowest lam, s_j - 0.98 d_j), s_j + 0.98 d_j); the covered bound b is
   the top of the owned intervals contiguous from below. The next shift is placed just
   above b: s = b + 0.75 h, h = (k/2)/rho the half-width that k eigenvalues take at the
   density rho of the eigenvalues found just below b. A window that leaves a gap (its lowest
   lam above b and s_j - 0.98 d_j above b, so it may have missed some) keeps its
   eigenvalues and is followed by a retry at the lower shift b + 0.7 d_j. Once at most
   (window_k - 10)/2.2 eigenvalues are missing, the last window sits at the cutoff and
   reuses the cutoff factor of step 1 (k = min(window_k, 2.2 missing + 10)). The windows
   stop when b reaches f_c, or as soon as the merged count below the cutoff equals N (the
   inertia count proves nothing is missing; e.g. the stiff case's single window k = N + 1).
4. **Merge and check.** Every eigenvalue below the cutoff from every window is collected;
   one from another window within a relative 1e-8 is the same mode (the one with the
   smaller residual ||K x - lam M x|| / (||K x|| + |lam| ||M x||) is kept; within one window
   eigsh's values are distinct modes). The merged count must equal N: the run FAILS LOUDLY
   otherwise (exit 1). Each window's own factor also gives the inertia at s_j; it is
   compared with the merged eigenvalues below s_j (a warning if it differs).

The peer's time is everything after reading the matrices: the cutoff factorisation, every
window's factorisation and eigsh (eigenvalues and vectors: modalflex computes vectors too),
the residuals and the merge. Against `modalflex modes`' `timing_s.eigen` (its complete,
inertia-proved solution). Each side runs in its own child process (peak RSS via os.wait4);
`--repeat` rounds alternate the order (modalflex first in odd rounds, scipy first in even
ones), the 1-minute load average is read before each round; the table gives medians and the
range of the per-round ratio (scipy time / modalflex time). The two codes' frequencies are
compared mode by mode (max relative difference, < `--freq-tol` = 1e-8 or exit 1; modes below
1e-3 f_c, rigid-body modes of a free-free body, are only counted).

Usage (from the repository root; run.sh makes the venv, gmsh_tube.py the meshes):
    benches/compare/.venv/bin/python benches/compare/eigen_windowed.py MESH.msh [MESH2 ...] \\
        [--youngs 1e6] [--poisson 0.45] [--density 1050] [--fix bore] [--max-freq 1500] \\
        [--window-k 300] [--repeat 3] [--threads N] [--modalflex PATH] [--json OUT.json]

`--threads N` sets RAYON_NUM_THREADS, OMP_NUM_THREADS, OPENBLAS_NUM_THREADS and
MKL_NUM_THREADS for both sides (default: unset, each library's own default).
Exit code: 0 counts and frequencies agree, 1 they do not (or the windows missed modes),
2 a usage, modalflex or scipy-run error.
"""
import argparse
import bisect
import datetime
import json
import math
import os
import statistics
import sys
import tempfile
import time
import traceback
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from eigen_speed import ROOT, load, run_child  # noqa: E402

OWN = 0.98          # a window owns s_j +- OWN d_j
MERGE_RTOL = 1e-8   # same eigenvalue from two windows
MAX_WINDOWS = 200


# ---------------------------------------------------------------------------------------------
# the scipy side (child process)

def factor(K, M, sigma, permc):
    """splu of K - sigma M in SuperLU's symmetric mode; returns (lu, inertia or None)."""
    import numpy as np
    import scipy.sparse.linalg as spla
    A = (K - sigma * M).tocsc()
    lu = spla.splu(A, permc_spec=permc, diag_pivot_thresh=0.0, options=dict(SymmetricMode=True))
    if np.array_equal(lu.perm_r, lu.perm_c):
        return lu, int((lu.U.diagonal() < 0).sum())
    return lu, None


def residuals(K, M, lam, X):
    import numpy as np
    KX = K @ X
    MX = M @ X
    r = np.linalg.norm(KX - MX * lam, axis=0)
    return r / (np.linalg.norm(KX, axis=0) + np.abs(lam) * np.linalg.norm(MX, axis=0))


def covered_bound(owned):
    """Top of the union of owned intervals that is contiguous from -inf."""
    b = -math.inf
    for lo, hi in sorted(owned):
        if lo <= b:
            b = max(b, hi)
        else:
            break
    return b


def windowed(K, M, f_c, window_k, target, permc, tol, log=print):
    import numpy as np
    import scipy.sparse.linalg as spla
    n = K.shape[0]
    lam_c = (2 * math.pi * f_c) ** 2
    t_all = time.perf_counter()
    t0 = time.perf_counter()
    lu_c, nu_c = factor(K, M, lam_c, permc)
    t_fc = time.perf_counter() - t0
    if nu_c is not None:
        N, method = nu_c, "scipy SuperLU symmetric mode, negative diag(U)"
    else:
        N, method = target, "modalflex sturm_count (SuperLU pivoted off the diagonal: no scipy inertia)"
    log("  inertia at %g Hz: %d (%s; modalflex %s), factor %.3f s" % (f_c, N, method, target, t_fc))
    kept = []     # [lam, residual, window index], sorted by lam (keys: the lams)
    keys = []
    owned = []
    windows = []
    cutoff_done = False

    def count_below(x):
        return bisect.bisect_left(keys, x)

    def run_window(sigma, k, lu=None, nu=None, kind="window"):
        t0 = time.perf_counter()
        tf = 0.0
        if lu is None:
            lu, nu = factor(K, M, sigma, permc)
            tf = time.perf_counter() - t0
        op = spla.LinearOperator((n, n), matvec=lu.solve, matmat=lu.solve, dtype=float)
        k = max(1, min(k, n - 1))
        lam, X = spla.eigsh(K, k=k, M=M, sigma=sigma, which="LM", OPinv=op, tol=tol)
        res = residuals(K, M, lam, X)
        order = np.argsort(lam)
        lam, res = lam[order], res[order]
        d = float(np.max(np.abs(lam - sigma)))
        wi = len(windows)
        # merge: an eigenvalue of another window within MERGE_RTOL is the same mode
        used = set()
        new = dup = 0
        for lv, rv in zip(lam.tolist(), res.tolist()):
            if lv >= lam_c:
                continue
            tol_v = MERGE_RTOL * abs(lv)
            i0 = bisect.bisect_left(keys, lv - tol_v)
            i1 = bisect.bisect_right(keys, lv + tol_v)
            cand = [i for i in range(i0, i1) if kept[i][2] != wi and id(kept[i]) not in used]
            if not cand:
                i = bisect.bisect_left(keys, lv)
                keys.insert(i, lv)
                e = [lv, rv, wi]
                kept.insert(i, e)
                used.add(id(e))
                new += 1
            else:
                i = min(cand, key=lambda j: abs(keys[j] - lv))
                used.add(id(kept[i]))
                dup += 1
                if rv < kept[i][1]:          # keep the one with the smaller residual
                    e = kept.pop(i)
                    keys.pop(i)
                    e[:] = [lv, rv, wi]
                    j = bisect.bisect_left(keys, lv)
                    keys.insert(j, lv)
                    kept.insert(j, e)
        used.clear()
        lo = min(float(lam[0]), sigma - OWN * d)
        hi = sigma + OWN * d
        w = {"kind": kind, "sigma": sigma, "shift_hz": math.copysign(math.sqrt(abs(sigma)), sigma) / (2 * math.pi),
             "k": k, "d": d, "lowest": float(lam[0]), "highest": float(lam[-1]), "owned": [lo, hi],
             "new": new, "duplicates": dup, "inertia": nu, "max_residual": float(res.max()),
             "factor_s": tf, "s": time.perf_counter() - t0}
        windows.append(w)
        log("  %-7s %9.2f Hz k=%3d: %.2f..%.2f Hz, %d new, %d duplicates, max residual %.1e, %.3f s" % (
            kind, w["shift_hz"], k, math.sqrt(max(lam[0], 0)) / (2 * math.pi),
            math.sqrt(max(lam[-1], 0)) / (2 * math.pi), new, dup, w["max_residual"], w["s"]))
        return w

    sigma0 = -(2 * math.pi * 0.01 * f_c) ** 2
    w = run_window(sigma0, min(window_k, N + 1), kind="bottom")
    owned.append((-math.inf, w["owned"][1]))
    gaps = 0
    while True:
        b = covered_bound(owned)
        below = count_below(lam_c)
        if b >= lam_c or below == N:
            break
        if len(windows) >= MAX_WINDOWS:
            raise RuntimeError("more than %d windows" % MAX_WINDOWS)
        missing = max(N - below, 1)
        if not cutoff_done and 2.2 * missing + 10 <= window_k:
            w = run_window(lam_c, int(math.ceil(2.2 * missing)) + 10, lu=lu_c, nu=nu_c, kind="cutoff")
            cutoff_done = True
            owned.append((w["owned"][0], math.inf))
            if w["owned"][0] > b:
                gaps += 1
            continue
        # density just below b from the eigenvalues found there
        found = keys[:count_below(b)]
        m = max(2, min(len(found) // 2, window_k // 3))
        if len(found) >= 2:
            rho = (m - 1) / max(found[-1] - found[-m], 1e-300)
        else:
            rho = 1.0 / max(b, 1.0)
        h = 0.5 * window_k / rho
        top = min([lo for lo, hi in owned if lo > b] + [lam_c])   # the next owned interval (or the cutoff)
        s = b + 0.75 * h
        if s >= top:
            s = 0.5 * (b + top)
        k = min(window_k, int(math.ceil(2.2 * missing)) + 10)
        while True:
            w = run_window(s, k)
            owned.append(tuple(w["owned"]))
            if w["owned"][0] <= b or count_below(lam_c) == N:
                break
            gaps += 1                               # may have missed some in [b, owned lo)
            s = min(b + 0.7 * w["d"], b + 0.5 * (s - b))
            if len(windows) >= MAX_WINDOWS:
                raise RuntimeError("more than %d windows" % MAX_WINDOWS)
    t_total = time.perf_counter() - t_all
    nb = count_below(lam_c)
    lams, res = keys[:nb], [e[1] for e in kept[:nb]]
    inertia_warnings = []
    for w in windows:
        if w["inertia"] is not None and w["kind"] != "cutoff":
            c = bisect.bisect_left(lams, w["sigma"])
            if c != w["inertia"]:
                inertia_warnings.append("inertia %d below %.2f Hz, %d eigenvalues collected there" % (
                    w["inertia"], w["shift_hz"], c))
    return {"eigsh_windowed_s": t_total, "lambdas": lams, "residuals": res, "target": N,
            "target_method": method, "inertia_scipy": nu_c, "sturm_modalflex": target,
            "cutoff_factor_s": t_fc, "windows": windows, "gap_retries": gaps,
            "inertia_warnings": inertia_warnings, "n": n}


def worker(a):
    import scipy.io
    try:
        K = scipy.io.mmread(a.k).tocsc()
        M = scipy.io.mmread(a.m).tocsc()
        r = windowed(K, M, a.max_freq, a.window_k, a.target, a.permc_spec, a.tol,
                     log=lambda s: print(s, file=sys.stderr, flush=True))
    except Exception as e:  # reported by the parent
        r = {"error": "%s: %s" % (type(e).__name__, e), "traceback": traceback.format_exc()}
    with open(a.out, "w") as f:
        json.dump(r, f)


# ---------------------------------------------------------------------------------------------
# the driver

def hz(lam):
    return math.sqrt(max(lam, 0.0)) / (2 * math.pi)


def freq_diff(f_sc, f_mf, f_c):
    """max relative difference mode by mode, ignoring modes below 1e-3 f_c (rigid modes)."""
    if len(f_sc) != len(f_mf):
        return float("nan")
    d = 0.0
    for x, y in zip(f_sc, f_mf):
        if y >= 1e-3 * f_c:
            d = max(d, abs(x - y) / y)
    return d


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("meshes", nargs="*", help="Gmsh MSH files")
    ap.add_argument("--youngs", type=float, default=1e6)
    ap.add_argument("--poisson", type=float, default=0.45)
    ap.add_argument("--density", type=float, default=1050.0)
    ap.add_argument("--fix", action="append", default=None, help="clamped set (repeatable; default bore)")
    ap.add_argument("--free", action="store_true", help="no --fix: free-free")
    ap.add_argument("--max-freq", type=float, default=1500.0)
    ap.add_argument("--window-k", type=int, default=300, help="eigenvalues per eigsh window (default 300)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--freq-tol", type=float, default=1e-8)
    ap.add_argument("--tol", type=float, default=0.0, help="eigsh tol (default 0: machine precision)")
    ap.add_argument("--permc-spec", default="MMD_AT_PLUS_A", help="SuperLU column ordering (default MMD_AT_PLUS_A)")
    ap.add_argument("--modalflex", default=str(ROOT / "target" / "release" / "modalflex"))
    ap.add_argument("--modalflex-arg", action="append", default=[])
    ap.add_argument("--keep", default=None, help="directory for the exported matrices and JSON (default: a temp dir)")
    ap.add_argument("--json", default=None)
    # internal worker mode
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--k", help=argparse.SUPPRESS)
    ap.add_argument("--m", help=argparse.SUPPRESS)
    ap.add_argument("--target", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--out", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.worker:
        return worker(a)
    if not a.meshes:
        ap.error("no mesh given")
    if a.repeat < 1 or a.window_k < 2:
        ap.error("--repeat must be >= 1 and --window-k >= 2")
    if not Path(a.modalflex).exists():
        print("no modalflex binary at %s (cargo build --release, or --modalflex PATH)" % a.modalflex, file=sys.stderr)
        return 2
    for mesh in a.meshes:
        if not Path(mesh).exists():
            print("no mesh %s" % mesh, file=sys.stderr)
            return 2
    fix = [] if a.free else (a.fix if a.fix is not None else ["bore"])
    env = dict(os.environ)
    if a.threads:
        for v in ["RAYON_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"]:
            env[v] = str(a.threads)
    tmp = Path(a.keep) if a.keep else Path(tempfile.mkdtemp(prefix="eigen_windowed_"))
    tmp.mkdir(parents=True, exist_ok=True)
    print("threads: %s; OMP %s, OPENBLAS %s, RAYON %s; window k %d" % (
        a.threads, env.get("OMP_NUM_THREADS"), env.get("OPENBLAS_NUM_THREADS"), env.get("RAYON_NUM_THREADS"), a.window_k))
    rows = []
    bad = False
    for mesh in a.meshes:
        base = [a.modalflex, "modes", mesh, "--youngs", repr(a.youngs), "--poisson", repr(a.poisson),
                "--density", repr(a.density), "--max-freq", repr(a.max_freq), "--quiet"]
        for s in fix:
            base += ["--fix", s]
        base += a.modalflex_arg
        mats = tmp / Path(mesh).stem
        first = tmp / (Path(mesh).stem + ".first.json")
        rc, _, _ = run_child(base + ["--json", str(first), "--export-matrices", str(mats)], env)
        if rc != 0:
            print("modalflex failed on %s (exit %d): %s" % (mesh, rc, " ".join(base)), file=sys.stderr)
            return 2
        mf0 = json.load(open(first))
        nu = mf0.get("sturm_count")
        if nu is None:
            print("modalflex's JSON has no sturm_count", file=sys.stderr)
            return 2
        rounds = []
        for r in range(a.repeat):
            l0 = load()
            rec = {"load": l0}
            order = ["mf", "sc"] if r % 2 == 0 else ["sc", "mf"]
            for side in order:
                if side == "mf":
                    out = tmp / "mf.json"
                    rec["load_modalflex"] = load()
                    rc, wall, rss = run_child(base + ["--json", str(out)], env)
                    if rc != 0:
                        print("modalflex failed on %s (exit %d)" % (mesh, rc), file=sys.stderr)
                        return 2
                    mf = json.load(open(out))
                    rec.update({"modalflex_eigen_s": mf["timing_s"]["eigen"], "modalflex_wall_s": wall,
                                "modalflex_rss_mib": rss, "modalflex_modes": len(mf["frequencies_hz"]),
                                "modalflex_sturm": mf["sturm_count"],
                                "modalflex_shifts": len(mf["eigen"].get("shifts_hz", [])),
                                "modalflex_factorizations": mf["eigen"].get("factorizations")})
                    f_mf = mf["frequencies_hz"]
                else:
                    eo = tmp / "windowed.json"
                    if eo.exists():
                        eo.unlink()
                    rec["load_scipy"] = load()
                    rc, wall, rss = run_child(
                        [sys.executable, __file__, "--worker", "--k", str(mats / "K.mtx"), "--m", str(mats / "M.mtx"),
                         "--max-freq", repr(a.max_freq), "--window-k", str(a.window_k), "--target", str(nu),
                         "--permc-spec", a.permc_spec, "--tol", repr(a.tol), "--out", str(eo)], env)
                    if rc != 0 or not eo.exists():
                        print("the scipy worker died (exit %d) on %s" % (rc, mesh), file=sys.stderr)
                        return 2
                    ej = json.load(open(eo))
                    if "error" in ej:
                        print("scipy windowed eigsh failed on %s: %s\n%s" % (mesh, ej["error"], ej["traceback"]),
                              file=sys.stderr)
                        return 2
                    rec.update({"eigsh_windowed_s": ej["eigsh_windowed_s"], "eigsh_rss_mib": rss,
                                "eigsh_modes": len(ej["lambdas"]), "target": ej["target"],
                                "target_method": ej["target_method"], "inertia_scipy": ej["inertia_scipy"],
                                "windows": ej["windows"], "gap_retries": ej["gap_retries"],
                                "cutoff_factor_s": ej["cutoff_factor_s"],
                                "inertia_warnings": ej["inertia_warnings"],
                                "max_residual": max(ej["residuals"]) if ej["residuals"] else None})
                    f_sc = [hz(x) for x in ej["lambdas"]]
            rec["ratio"] = rec["eigsh_windowed_s"] / rec["modalflex_eigen_s"]
            rec["max_rel_freq_diff"] = freq_diff(f_sc, f_mf, a.max_freq)
            counts_ok = rec["eigsh_modes"] == rec["target"] == rec["modalflex_modes"] == rec["modalflex_sturm"]
            if rec["inertia_scipy"] is not None and rec["inertia_scipy"] != rec["modalflex_sturm"]:
                counts_ok = False
            rec["counts_ok"] = counts_ok
            ok = counts_ok and rec["max_rel_freq_diff"] < a.freq_tol
            rec["ok"] = ok
            bad |= not ok
            print("  %s round %d (%s first): load %.2f; modalflex %.3f s (%.0f MiB, %d modes); "
                  "eigsh windowed %.3f s (%.0f MiB, %d modes in %d windows, %d gap retries); ratio %.2f; "
                  "max rel. freq diff %.2e%s" % (
                      Path(mesh).name, r + 1, "modalflex" if order[0] == "mf" else "scipy", l0,
                      rec["modalflex_eigen_s"], rec["modalflex_rss_mib"], rec["modalflex_modes"],
                      rec["eigsh_windowed_s"], rec["eigsh_rss_mib"], rec["eigsh_modes"], len(rec["windows"]),
                      rec["gap_retries"], rec["ratio"], rec["max_rel_freq_diff"], "" if ok else "  DISAGREE"),
                  flush=True)
            if not counts_ok:
                print("  COUNTS DISAGREE: eigsh windows collected %d below %g Hz, target %d (%s), scipy inertia %s, "
                      "modalflex %d modes, Sturm count %d" % (
                          rec["eigsh_modes"], a.max_freq, rec["target"], rec["target_method"], rec["inertia_scipy"],
                          rec["modalflex_modes"], rec["modalflex_sturm"]))
            if r == 0:
                for w in rec["windows"]:
                    print("    %-6s shift %9.2f Hz k=%3d: %8.2f..%8.2f Hz, %3d new, %3d duplicates, inertia %s, "
                          "max residual %.1e, %.3f s (factor %.3f s)" % (
                              w["kind"], w["shift_hz"], w["k"], hz(w["lowest"]), hz(w["highest"]), w["new"],
                              w["duplicates"], w["inertia"], w["max_residual"], w["s"], w["factor_s"]))
            for wmsg in rec["inertia_warnings"]:
                print("  warning: " + wmsg)
            rounds.append(rec)
        ratios = [x["ratio"] for x in rounds]
        row = {"date": datetime.date.today().isoformat(), "mesh": mesh, "dofs": mf0["dofs"], "modes": nu,
               "youngs": a.youngs, "fix": fix, "max_freq": a.max_freq, "window_k": a.window_k, "threads": a.threads,
               "env_threads": {v: env.get(v) for v in ["RAYON_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS"]},
               "rounds": rounds,
               "eigsh_windowed_median_s": statistics.median(x["eigsh_windowed_s"] for x in rounds),
               "modalflex_eigen_median_s": statistics.median(x["modalflex_eigen_s"] for x in rounds),
               "ratio_median": statistics.median(ratios), "ratio_min": min(ratios), "ratio_max": max(ratios),
               "load_median": statistics.median(x["load"] for x in rounds),
               "load_min": min(x["load"] for x in rounds), "load_max": max(x["load"] for x in rounds),
               "eigsh_rss_max_mib": max(x["eigsh_rss_mib"] for x in rounds),
               "modalflex_rss_max_mib": max(x["modalflex_rss_mib"] for x in rounds),
               "windows": len(rounds[-1]["windows"]), "target_method": rounds[-1]["target_method"],
               "max_rel_freq_diff": max(x["max_rel_freq_diff"] for x in rounds),
               "ok": all(x["ok"] for x in rounds)}
        rows.append(row)
        print("  %s: inertia %s; max rel. frequency difference %.2e over %d rounds (tolerance %g): %s" % (
            Path(mesh).name, row["target_method"], row["max_rel_freq_diff"], a.repeat, a.freq_tol,
            "agree" if row["ok"] else "DISAGREE"))
    print()
    print("| date | mesh | DOFs | E (Pa) | modes | windows | eigsh windowed (s) | modalflex (s) | ratio median (range) "
          "| load | RSS scipy / modalflex (MiB) | max rel. freq diff |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print("| %s | %s | %d | %g | %d | %d | %.3f | %.3f | %.2f (%.2f–%.2f) | %.2f (%.2f–%.2f) | %.0f / %.0f | %.1e |" % (
            r["date"], Path(r["mesh"]).name, r["dofs"], r["youngs"], r["modes"], r["windows"],
            r["eigsh_windowed_median_s"], r["modalflex_eigen_median_s"], r["ratio_median"], r["ratio_min"],
            r["ratio_max"], r["load_median"], r["load_min"], r["load_max"], r["eigsh_rss_max_mib"],
            r["modalflex_rss_max_mib"], r["max_rel_freq_diff"]))
    if a.json:
        with open(a.json, "w") as f:
            json.dump(rows, f, indent=1)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
