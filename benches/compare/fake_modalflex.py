#!/usr/bin/env python3
"""Stand-in for `modalflex modes`, for selftest.py: the same CLI contract, no Rust.

  fake_modalflex.py modes MESH --youngs E --poisson NU --density RHO [--fix SET]...
                    --max-freq F --json OUT.json --export-matrices DIR

Assembles with fe_scipy.py's own skfem code, solves the dense generalized problem with
scipy.linalg.eigh, and writes the JSON (nodes, elements, dofs, frequencies_hz ascending,
sturm_count, timing_s {read, assemble, eigen}) and DIR/K.mtx, DIR/M.mtx (Matrix Market
coordinate real general, free DOFs, node-major order) the way modalflex is specified to.

Fault injection for the negative tests (environment variables):
  FAKE_MODALFLEX_PERTURB=x   export K scaled by (1 + x) (frequencies still from the true K)
  FAKE_MODALFLEX_DROP_MODE=1 leave the highest mode below the cutoff out of the list
  FAKE_MODALFLEX_NO_STURM=1  write "sturm_count": null
"""

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import scipy.io
import scipy.linalg as sla

sys.path.insert(0, str(Path(__file__).resolve().parent))
import fe_scipy  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(prog="modalflex")
    sub = ap.add_subparsers(dest="cmd", required=True)
    m = sub.add_parser("modes", help="modes below a cutoff frequency")
    m.add_argument("mesh")
    m.add_argument("--youngs", type=float, required=True)
    m.add_argument("--poisson", type=float, required=True)
    m.add_argument("--density", type=float, required=True)
    m.add_argument("--fix", action="append", default=[])
    m.add_argument("--max-freq", type=float, required=True)
    m.add_argument("--json", required=True)
    m.add_argument("--export-matrices", metavar="DIR", default=None)
    a = ap.parse_args(argv)

    t0 = time.perf_counter()
    fm = fe_scipy.read_msh(Path(a.mesh))
    t_read = time.perf_counter() - t0
    t0 = time.perf_counter()
    K, M, _ = fe_scipy.assemble(fm, a.youngs, a.poisson, a.density, a.fix)
    t_asm = time.perf_counter() - t0
    t0 = time.perf_counter()
    lams = sla.eigh(K.toarray(), M.toarray(), eigvals_only=True)
    t_eig = time.perf_counter() - t0
    lam_c = (2 * np.pi * a.max_freq) ** 2
    sturm = int(np.sum(lams < lam_c))
    f = fe_scipy.freqs_of(lams[lams < lam_c])
    if os.environ.get("FAKE_MODALFLEX_DROP_MODE") and len(f):
        f = f[:-1]
    if a.export_matrices:
        d = Path(a.export_matrices)
        d.mkdir(parents=True, exist_ok=True)
        scale = 1.0 + float(os.environ.get("FAKE_MODALFLEX_PERTURB", "0"))
        scipy.io.mmwrite(str(d / "K.mtx"), (K * scale).tocoo(), symmetry="general", precision=17)
        scipy.io.mmwrite(str(d / "M.mtx"), M.tocoo(), symmetry="general", precision=17)
    out = {
        "nodes": int(len(fm.points)),
        "elements": int(len(fm.tets)),
        "dofs": int(K.shape[0]),
        "frequencies_hz": [float(x) for x in f],
        "sturm_count": None if os.environ.get("FAKE_MODALFLEX_NO_STURM") else sturm,
        "timing_s": {"read": t_read, "assemble": t_asm, "eigen": t_eig},
    }
    with open(a.json, "w") as fh:
        json.dump(out, fh, indent=1)
    print("fake modalflex: %d DOFs, %d modes below %g Hz" % (K.shape[0], len(f), a.max_freq))
    return 0


if __name__ == "__main__":
    sys.exit(main())
