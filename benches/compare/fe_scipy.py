#!/usr/bin/env python3
"""Independent check of `modalflex modes` with scikit-fem + SciPy.

1. Reads a Gmsh MSH file (4.1 or 2.2 ASCII, Tet4 or Tet10, physical groups -> node sets) with
   meshio, numbering the nodes like modalflex (nodes used by a tetrahedron, in increasing node
   tag order).
2. Assembles the linear-elastic stiffness K and the consistent mass M with scikit-fem
   (ElementVector(ElementTetP1/P2); Tet10 meshes as MeshTet2, i.e. isoparametric, curved
   geometry like modalflex), maps skfem's DOF numbering to modalflex's node-major order
   (DOF 3 i + c for node i, component c), removes the DOFs of the `--fix` node sets.
3. Runs `modalflex modes MESH ... --json OUT --export-matrices DIR`, compares K and M with
   DIR/K.mtx and DIR/M.mtx (relative Frobenius difference), runs `scipy.sparse.linalg.eigsh`
   (shift-invert) on the exported matrices for all modes below `--max-freq` and compares the
   frequencies with modalflex's.
4. Prints assembly and eigen timings of both codes and their ratios; `--json` writes a summary.

Exit code: 0 all agreed, 1 matrices or frequencies disagree, 2 usage / run error.
"""

import argparse
import itertools
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import scipy
import scipy.io
import scipy.sparse as sp
import scipy.sparse.linalg as spla

import meshio
import skfem
from skfem import Basis, BilinearForm, ElementTetP1, ElementTetP2, ElementVector, MeshTet1, MeshTet2
from skfem.helpers import dot
from skfem.models.elasticity import lame_parameters, linear_elasticity

ROOT = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent

# Gmsh local order of the Tet10 midside nodes 4..9 (edges between local vertices).
GMSH_TET10_EDGES = [(0, 1), (1, 2), (2, 0), (3, 0), (3, 2), (3, 1)]
# skfem's RefTet edges, which are the local order of MeshTet2 / ElementTetP2 edge DOFs
# (skfem/refdom.py: [[0, 1], [1, 2], [0, 2], [0, 3], [1, 3], [2, 3]]); checked at run time.
SKFEM_TET_EDGES = [(0, 1), (1, 2), (0, 2), (0, 3), (1, 3), (2, 3)]
# Gmsh Tet10 -> skfem Tet10 local node order: skfem local k is Gmsh local GMSH_TO_SKFEM[k].
GMSH_TO_SKFEM = [0, 1, 2, 3, 4, 5, 6, 7, 9, 8]
# meshio stores 'tetra10' in VTK order, which it makes from Gmsh order with this (involutive)
# permutation (meshio/gmsh/common.py, _gmsh_to_meshio_order); we undo it to get Gmsh order.
MESHIO_TETRA10_FROM_GMSH = [0, 1, 2, 3, 4, 5, 6, 7, 9, 8]


# ----------------------------------------------------------------------------- quadrature

def _orbit(bary):
    """Distinct permutations of barycentric coordinates -> points (xi, eta, zeta) = (L1, L2, L3)."""
    pts = sorted(set(itertools.permutations(bary)))
    return np.array([[p[1], p[2], p[3]] for p in pts])


def walkington14():
    """Positive 14-point degree-5 tet rule (N. Walkington, 'Quadrature on simplices of arbitrary
    dimension', CMU 2000; libMesh QGauss FIFTH on Tet). Weights sum to 1/6. The rule modalflex
    documents as its default for Tet10 stiffness and mass."""
    a1, a2, b = 0.3108859192633006, 0.09273525031089123, 0.45449629587435036
    w1, w2, w3 = 0.018781320953002642, 0.012248840519393658, 0.007091003462846912
    X = np.vstack([_orbit((a1, a1, a1, 1 - 3 * a1)), _orbit((a2, a2, a2, 1 - 3 * a2)),
                   _orbit((b, b, 0.5 - b, 0.5 - b))])
    W = np.array([w1] * 4 + [w2] * 4 + [w3] * 6)
    return X.T.copy(), W


def tet_centroid1():
    return np.array([[0.25], [0.25], [0.25]]), np.array([1.0 / 6.0])


def tet_classic4():
    a = (5 - math.sqrt(5)) / 20
    return _orbit((a, a, a, 1 - 3 * a)).T.copy(), np.full(4, 1.0 / 24.0)


def quadrature_rules(order, mode, intorder):
    """(stiffness rule, mass rule) as (X, W) pairs for skfem's `quadrature=`; None = intorder."""
    if mode == "modalflex":
        # modalflex's documented defaults: Tet4 1-point K, 4-point M (both exact);
        # Tet10 Walkington-14 for both (exact on straight Tet10, the same rule on curved ones).
        if order == 1:
            return tet_centroid1(), tet_classic4()
        r = walkington14()
        return r, r
    from skfem.quadrature import get_quadrature
    from skfem.refdom import RefTet
    q = intorder if intorder else (4 if order == 2 else 2)
    r = get_quadrature(RefTet, q)
    return r, r


# ----------------------------------------------------------------------------- mesh reading

def read_node_tags(path):
    """Node tags in file order (the order of meshio's points), from an ASCII MSH 4.1 or 2.x."""
    tags = []
    with open(path, "r") as f:
        version = None
        for line in f:
            s = line.strip()
            if s == "$MeshFormat":
                version, ftype = next(f).split()[:2]
                if int(float(version)) not in (2, 4) or ftype != "0":
                    raise ValueError("only ASCII MSH 2.x / 4.x is supported (got %s, file-type %s)"
                                     % (version, ftype))
            elif s == "$Nodes":
                if version is None:
                    raise ValueError("no $MeshFormat before $Nodes")
                if version.startswith("4"):
                    nblocks, _nn, _mn, _mx = (int(v) for v in next(f).split())
                    for _ in range(nblocks):
                        _dim, _ent, param, n = (int(v) for v in next(f).split())
                        if param:
                            raise ValueError("parametric nodes are not supported")
                        for _ in range(n):
                            tags.append(int(next(f)))
                        for _ in range(n):
                            next(f)
                else:
                    n = int(next(f))
                    for _ in range(n):
                        tags.append(int(next(f).split()[0]))
                break
    return np.array(tags, dtype=np.int64)


class FeMesh:
    """Nodes (N,3) in modalflex order, tets (E,4|10) in Gmsh local order, named node sets."""

    def __init__(self, points, tets, node_sets, version, skipped):
        self.points = points
        self.tets = tets
        self.node_sets = node_sets
        self.version = version
        self.skipped = skipped

    @property
    def order(self):
        return 1 if self.tets.shape[1] == 4 else 2


def read_msh(path):
    m = meshio.read(str(path), file_format="gmsh")
    file_tags = read_node_tags(path)
    if len(file_tags) != len(m.points):
        raise ValueError("node tag count %d != meshio point count %d" % (len(file_tags), len(m.points)))
    with open(path) as f:
        f.readline()
        version = f.readline().split()[0]

    dim_of = {"vertex": 0, "line": 1, "line3": 1, "triangle": 2, "triangle6": 2,
              "tetra": 3, "tetra10": 3}
    nblocks = len(m.cells)
    # membership of each block's cells in each physical group: {(dim, tag): [mask per block]}
    names = {(int(d), int(t)): n for n, (t, d) in ((k, v[:2]) for k, v in m.field_data.items())}
    members = {}
    phys = m.cell_data.get("gmsh:physical")
    aligned = phys is not None and len(phys) == nblocks
    for (d, t), name in names.items():
        sets = m.cell_sets.get(name) if m.cell_sets else None
        if sets is not None and len(sets) == nblocks:
            masks = []
            for b, blk in enumerate(m.cells):
                mask = np.zeros(len(blk.data), dtype=bool)
                if sets[b] is not None and dim_of.get(blk.type) == d:
                    mask[np.asarray(sets[b], dtype=np.int64)] = True
                masks.append(mask)
            members[(d, t)] = masks
    if aligned:  # 2.x: per-element tags (also unnamed groups)
        for b, blk in enumerate(m.cells):
            d = dim_of.get(blk.type)
            if d is None:
                continue
            for t in np.unique(phys[b]):
                if t == 0:
                    continue
                key = (d, int(t))
                if key in members and version.startswith("4"):
                    continue
                if key not in members:
                    members[key] = [np.zeros(len(c.data), dtype=bool) for c in m.cells]
                members[key][b] |= phys[b] == t

    def group_name(d, t):
        if (d, t) in names:
            return names[(d, t)]
        return {0: "point_%d", 2: "surface_%d", 3: "volume_%d"}.get(d, "group_%d") % t

    tet_blocks = [b for b, blk in enumerate(m.cells) if blk.type in ("tetra", "tetra10")]
    if not tet_blocks:
        raise ValueError("no tetrahedra in %s" % path)
    kinds = {m.cells[b].type for b in tet_blocks}
    if len(kinds) != 1:
        raise ValueError("mixed Tet4/Tet10 mesh")
    kind = kinds.pop()
    in_vol = {b: np.zeros(len(m.cells[b].data), dtype=bool) for b in tet_blocks}
    for (d, t), masks in members.items():
        if d == 3:
            for b in tet_blocks:
                in_vol[b] |= masks[b]
    any_vol = any(v.any() for v in in_vol.values())
    keep = {b: (in_vol[b] if any_vol else np.ones(len(m.cells[b].data), dtype=bool)) for b in tet_blocks}
    tets = np.vstack([m.cells[b].data[keep[b]] for b in tet_blocks]).astype(np.int64)
    if kind == "tetra10":
        tets = tets[:, MESHIO_TETRA10_FROM_GMSH]  # back to Gmsh order

    # dense numbering in increasing node tag order over the nodes used by tetrahedra
    used = np.unique(tets)
    used = used[np.argsort(file_tags[used], kind="stable")]
    new_of = np.full(len(m.points), -1, dtype=np.int64)
    new_of[used] = np.arange(len(used))
    points = np.asarray(m.points[used], dtype=np.float64)
    tets = new_of[tets]

    node_sets = {}
    # point groups last: like modalflex, a point group replaces the node set of a surface or
    # volume group of the same name
    for (d, t), masks in sorted(members.items(), key=lambda kv: (kv[0][0] == 0, kv[0])):
        nodes = []
        for b, blk in enumerate(m.cells):
            if not masks[b].any():
                continue
            if d == 3 and blk.type in ("tetra", "tetra10"):
                sel = blk.data[masks[b] & keep[b]]
            elif d == 2 and blk.type in ("triangle", "triangle6"):
                sel = new_of[blk.data[masks[b]]]
                sel = sel[(sel >= 0).all(axis=1)]  # faces touching dropped nodes are dropped
                nodes.append(sel.ravel())
                continue
            elif d == 0 and blk.type == "vertex":
                sel = blk.data[masks[b]]
            else:
                continue
            nodes.append(new_of[sel.ravel()])
        if nodes:
            arr = np.unique(np.concatenate(nodes))
            node_sets[group_name(d, t)] = arr[arr >= 0]
    skipped = sorted({blk.type for blk in m.cells} - {"tetra", "tetra10"})
    fm = FeMesh(points, tets, node_sets, version, skipped)
    check_tets(fm)
    return fm


def check_tets(fm):
    x = fm.points[fm.tets[:, :4]]
    det = np.einsum("ij,ij->i", np.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0]), x[:, 3] - x[:, 0])
    if not np.all(det > 0):
        raise ValueError("%d tetrahedra are not positively oriented" % np.sum(det <= 0))
    if fm.order == 2:  # Gmsh midside order check: node 4 + j near the midpoint of edge j
        for j, (a, b) in enumerate(GMSH_TET10_EDGES):
            mid = 0.5 * (fm.points[fm.tets[:, a]] + fm.points[fm.tets[:, b]])
            h = np.linalg.norm(fm.points[fm.tets[:, a]] - fm.points[fm.tets[:, b]], axis=1)
            d = np.linalg.norm(fm.points[fm.tets[:, 4 + j]] - mid, axis=1)
            if np.any(d > 0.25 * h):
                raise ValueError("Tet10 midside node %d is not near the midpoint of edge %s "
                                 "(node order convention broken)" % (4 + j, (a, b)))


# ----------------------------------------------------------------------------- assembly

def fixed_mask(fm, fix):
    mask = np.zeros(3 * len(fm.points), dtype=bool)
    for name in fix:
        if name not in fm.node_sets:
            raise KeyError("no node set %r (have: %s)" % (name, ", ".join(sorted(fm.node_sets))))
        n = fm.node_sets[name]
        for c in range(3):
            mask[3 * n + c] = True
    return mask


def build_skfem_mesh(fm):
    """skfem mesh and, for the vector basis later, the node of every skfem vertex / edge."""
    if fm.order == 1:
        mesh = MeshTet1(fm.points.T.copy(), fm.tets.T.copy())
        node_of_vertex = np.arange(len(fm.points))
        return mesh, node_of_vertex, None
    t_sk = fm.tets[:, GMSH_TO_SKFEM]
    # MeshTet2 takes (points, 10-row t) as from external formats and renumbers itself
    # (Mesh.__post_init__): vertices first, then one DOF per edge in skfem's edge order.
    mesh = MeshTet2(fm.points.T.copy(), t_sk.T.copy())
    node_of_vertex = np.full(mesh.nvertices, -1, dtype=np.int64)
    node_of_vertex[mesh.t] = t_sk[:, :4].T
    node_of_edge = np.full(mesh.nedges, -1, dtype=np.int64)
    node_of_edge[mesh.t2e] = t_sk[:, 4:].T
    # skfem's t2e local edge j must be the edge of the vertices SKFEM_TET_EDGES[j]
    for j, (a, b) in enumerate(SKFEM_TET_EDGES):
        ev = np.sort(mesh.edges[:, mesh.t2e[j]], axis=0)
        tv = np.sort(mesh.t[[a, b]], axis=0)
        if not np.array_equal(ev, tv):
            raise RuntimeError("skfem local edge %d is not %s: node order assumption broken" % (j, (a, b)))
    return mesh, node_of_vertex, node_of_edge


def node_major_index(basis, node_of_vertex, node_of_edge, n_nodes):
    """For every skfem vector DOF g, the modalflex DOF 3 node + component."""
    nm = np.full(basis.N, -1, dtype=np.int64)
    nd = basis.nodal_dofs  # (3, nvertices): row c = component c ('u^1', 'u^2', 'u^3')
    for c in range(3):
        nm[nd[c]] = 3 * node_of_vertex + c
    if node_of_edge is not None:
        ed = basis.edge_dofs  # (3, nedges)
        for c in range(3):
            nm[ed[c]] = 3 * node_of_edge + c
    if np.any(nm < 0) or len(np.unique(nm)) != 3 * n_nodes or basis.N != 3 * n_nodes:
        raise RuntimeError("skfem DOF -> node-major map is not a permutation")
    return nm


def check_dof_map(basis, nm, points):
    """DOF locations and components of the map, checked against skfem itself."""
    node = nm // 3
    if not np.allclose(basis.doflocs.T, points[node], rtol=0, atol=1e-12 * np.ptp(points, axis=0).max()):
        raise RuntimeError("skfem DOF locations do not match the mapped nodes")
    for c in range(3):
        u = np.zeros(basis.N)
        u[nm % 3 == c] = 1.0
        val = basis.interpolate(u).value  # (3, nelems, nqp); partition of unity
        want = np.zeros(3)
        want[c] = 1.0
        if not np.allclose(val, want[:, None, None], atol=1e-10):
            raise RuntimeError("skfem vector DOF component layout is not the assumed one")


def permute_and_condense(A, nm, keep):
    """A in skfem numbering -> node-major numbering, fixed DOFs removed (CSR)."""
    A = A.tocoo()
    n = A.shape[0]
    B = sp.csr_matrix((A.data, (nm[A.row], nm[A.col])), shape=(n, n))
    return B[keep][:, keep]


def assemble(fm, E, nu, rho, fix, quad_mode="modalflex", intorder=None, check=False):
    """K, M over the free DOFs in node-major order, and the timing breakdown (s)."""
    t = {}
    t0 = time.perf_counter()
    mesh, node_of_vertex, node_of_edge = build_skfem_mesh(fm)
    elem = ElementVector(ElementTetP2() if fm.order == 2 else ElementTetP1())
    t["mesh"] = time.perf_counter() - t0
    qk, qm = quadrature_rules(fm.order, quad_mode, intorder)
    t0 = time.perf_counter()
    bk = Basis(mesh, elem, quadrature=qk)
    bm = bk if qm is qk else Basis(mesh, elem, quadrature=qm)
    t["basis"] = time.perf_counter() - t0
    lam, mu = lame_parameters(E, nu)

    @BilinearForm
    def mass(u, v, w):
        return dot(u, v) * rho

    t0 = time.perf_counter()
    K = linear_elasticity(lam, mu).assemble(bk)
    t["K"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    M = mass.assemble(bm)
    t["M"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    nm = node_major_index(bk, node_of_vertex, node_of_edge, len(fm.points))
    keep = ~fixed_mask(fm, fix)
    Kf = permute_and_condense(K, nm, keep)
    Mf = permute_and_condense(M, nm, keep)
    t["reorder"] = time.perf_counter() - t0
    t["total"] = sum(t.values())
    if check:
        check_dof_map(bk, nm, fm.points)
    return Kf, Mf, t


# ----------------------------------------------------------------------------- eigen

def freqs_of(lams):
    lams = np.sort(np.asarray(lams))
    return np.sign(lams) * np.sqrt(np.abs(lams)) / (2 * np.pi)


def modes_below(K, M, fmax, count=None, estimate=None, sigma=None):
    """All eigenfrequencies (Hz) of K x = lam M x below fmax, with eigsh in shift-invert mode.

    k: count + 1 if a Sturm count is known (the extra mode proves that the next one lies above
    the cutoff), else the estimate; then k := 1.5 k + 10 until the largest found frequency
    exceeds the cutoff. Returns (freqs below fmax, calls [(k, seconds)], sigma)."""
    n = K.shape[0]
    lam_c = (2 * np.pi * fmax) ** 2
    if sigma is None:
        sigma = -(2 * np.pi * 0.01 * fmax) ** 2  # below every eigenvalue; K may be singular
    k = (count + 1) if count is not None else max(int(estimate or 20), 6)
    calls = []
    while True:
        if k >= n - 1:  # eigsh needs k < n: small problems go dense
            t0 = time.perf_counter()
            import scipy.linalg as sla
            lams = sla.eigh(K.toarray(), M.toarray(), eigvals_only=True)
            calls.append(("dense", time.perf_counter() - t0))
            f = freqs_of(lams)
            return f[f < fmax], calls, sigma
        t0 = time.perf_counter()
        lams = spla.eigsh(K.tocsc(), k=k, M=M.tocsc(), sigma=sigma, which="LM",
                          return_eigenvectors=False)
        calls.append((k, time.perf_counter() - t0))
        lams = np.sort(lams)
        if lams[-1] > lam_c:
            f = freqs_of(lams)
            return f[f < fmax], calls, sigma
        k = int(1.5 * k) + 10


# ----------------------------------------------------------------------------- comparison

def rel_fro(A, B):
    nb = spla.norm(B)
    return spla.norm(A - B) / (nb if nb > 0 else 1.0)


def read_mtx(path):
    return sp.csr_matrix(scipy.io.mmread(str(path)))


def modalflex_cmd(exe):
    return [sys.executable, str(exe)] if str(exe).endswith(".py") else [str(exe)]


def preflight(exe):
    """None if `exe modes --help` offers --export-matrices, else why not."""
    if not Path(exe).exists():
        return "%s does not exist (build it with `cargo build --release`)" % exe
    try:
        r = subprocess.run(modalflex_cmd(exe) + ["modes", "--help"], capture_output=True, text=True, timeout=60)
    except (OSError, subprocess.TimeoutExpired) as e:
        return "%s modes --help failed: %s" % (exe, e)
    if r.returncode != 0 or "--export-matrices" not in r.stdout:
        return ("`%s modes --help` does not offer --export-matrices: this modalflex does not "
                "implement the contract yet" % exe)
    return None


def run_modalflex(exe, mesh, a, out_json, mat_dir):
    exe = modalflex_cmd(exe)
    cmd = exe + ["modes", str(mesh), "--youngs", repr(a.youngs), "--poisson", repr(a.poisson),
           "--density", repr(a.density)]
    for s in a.fix:
        cmd += ["--fix", s]
    cmd += ["--max-freq", repr(a.max_freq), "--json", str(out_json), "--export-matrices", str(mat_dir)]
    cmd += a.modalflex_arg
    print("+ " + " ".join(cmd), flush=True)
    t0 = time.perf_counter()
    r = subprocess.run(cmd)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        raise RuntimeError("modalflex exited with %d" % r.returncode)
    with open(out_json) as f:
        return json.load(f), wall


def num(x, spec="%.4f"):
    return spec % x if isinstance(x, (int, float)) else "n/a"


def ratio(a, b):
    return a / b if b and b > 0 else float("nan")


def main(argv=None):
    ap = argparse.ArgumentParser(description="Compare modalflex with scikit-fem + SciPy eigsh.")
    ap.add_argument("mesh", nargs="?", default=str(ROOT / "meshes" / "middle-phalanx-tet10.msh"))
    ap.add_argument("--youngs", type=float, default=1e6, help="Young's modulus E (Pa)")
    ap.add_argument("--poisson", type=float, default=0.45, help="Poisson ratio")
    ap.add_argument("--density", type=float, default=1050.0, help="density (kg/m^3)")
    ap.add_argument("--fix", action="append", default=None, help="node set to clamp (repeatable)")
    ap.add_argument("--free", action="store_true", help="clamp nothing (free-free)")
    ap.add_argument("--max-freq", type=float, default=1500.0, help="cutoff (Hz)")
    ap.add_argument("--modalflex", default=str(ROOT / "target" / "release" / "modalflex"),
                    help="modalflex binary, or a script (run as is)")
    ap.add_argument("--modalflex-arg", action="append", default=[],
                    help="extra argument passed to `modalflex modes` (repeatable)")
    ap.add_argument("--repeat", type=int, default=3, help="skfem assembly runs (median is timed)")
    ap.add_argument("--quadrature", choices=["modalflex", "skfem"], default="modalflex",
                    help="modalflex: the rules modalflex documents (Tet10: Walkington 14-point, "
                         "Tet4: 1-point K, 4-point M); skfem: skfem's rule of --intorder")
    ap.add_argument("--intorder", type=int, default=None,
                    help="with --quadrature skfem: degree (default 4 for Tet10, 2 for Tet4)")
    ap.add_argument("--matrix-tol", type=float, default=1e-10)
    ap.add_argument("--freq-tol", type=float, default=1e-8)
    ap.add_argument("--skfem-only", action="store_true",
                    help="do not run modalflex: assemble, time, and run eigsh on skfem's own K, M")
    ap.add_argument("--estimate", type=int, default=20,
                    help="with --skfem-only: first k for eigsh (grown until past the cutoff)")
    ap.add_argument("--out-dir", default=None, help="where modalflex writes (default out/<mesh>)")
    ap.add_argument("--json", default=None, help="write the summary here")
    a = ap.parse_args(argv)
    a.fix = [] if a.free else (a.fix if a.fix is not None else ["bore"])

    mesh_path = Path(a.mesh)
    out_dir = Path(a.out_dir) if a.out_dir else HERE / "out" / mesh_path.stem
    mat_dir = out_dir / "matrices"
    mf_json = out_dir / "modalflex.json"

    print("versions: python %s, numpy %s, scipy %s, scikit-fem %s, meshio %s" % (
        sys.version.split()[0], np.__version__, scipy.__version__,
        getattr(skfem, "__version__", "?"), meshio.__version__))
    print("threads: OMP_NUM_THREADS=%s OPENBLAS_NUM_THREADS=%s" % (
        os.environ.get("OMP_NUM_THREADS", "-"), os.environ.get("OPENBLAS_NUM_THREADS", "-")))
    if not a.skfem_only:
        why = preflight(a.modalflex)
        if why:
            print("error: %s (use --skfem-only for the scikit-fem side alone)" % why, file=sys.stderr)
            return 2
    # ---- read
    t0 = time.perf_counter()
    try:
        fm = read_msh(mesh_path)
    except (OSError, ValueError) as e:
        print("error: reading %s: %s" % (mesh_path, e), file=sys.stderr)
        return 2
    t_read = time.perf_counter() - t0
    print("mesh %s: MSH %s, %d nodes, %d Tet%d, sets: %s" % (
        mesh_path, fm.version, len(fm.points), len(fm.tets), fm.tets.shape[1],
        ", ".join("%s (%d nodes)" % (k, len(v)) for k, v in sorted(fm.node_sets.items()))))

    # ---- skfem assembly (first run checked, then timed)
    try:
        Ks, Ms, _ = assemble(fm, a.youngs, a.poisson, a.density, a.fix, a.quadrature, a.intorder, check=True)
    except KeyError as e:
        print("error: %s" % e.args[0], file=sys.stderr)
        return 2
    times = []
    for _ in range(max(1, a.repeat)):
        _, _, t = assemble(fm, a.youngs, a.poisson, a.density, a.fix, a.quadrature, a.intorder)
        times.append(t)
    order = np.argsort([t["total"] for t in times])
    t_asm = times[order[len(order) // 2]]
    print("skfem: %d free DOFs, assembly median of %d: %.3f s (mesh %.3f, basis %.3f, K %.3f, "
          "M %.3f, reorder %.3f)" % (Ks.shape[0], len(times), t_asm["total"], t_asm["mesh"],
                                     t_asm["basis"], t_asm["K"], t_asm["M"], t_asm["reorder"]))

    if a.skfem_only:  # baseline without modalflex: eigsh on skfem's own matrices
        f_sc, calls, sigma = modes_below(Ks, Ms, a.max_freq, estimate=a.estimate)
        print("eigsh on skfem's K, M (sigma %.4g, shift-invert): calls %s" % (
            sigma, ", ".join("k=%s %.3f s" % c for c in calls)))
        print("skfem-only: %d modes below %g Hz; assembly %.3f s; eigsh (last call) %.3f s, all calls %.3f s"
              % (len(f_sc), a.max_freq, t_asm["total"], calls[-1][1], sum(c[1] for c in calls)))
        print("  first frequencies (Hz): %s" % np.array2string(f_sc[:6], precision=6))
        if a.json:
            with open(a.json, "w") as f:
                json.dump({"mesh": str(mesh_path), "nodes": len(fm.points), "elements": len(fm.tets),
                           "free_dofs": int(Ks.shape[0]), "fix": a.fix, "max_freq_hz": a.max_freq,
                           "skfem_read_s": t_read, "skfem_assembly_s": t_asm,
                           "skfem_assembly_runs": [t["total"] for t in times],
                           "eigsh_calls": calls, "eigsh_sigma": sigma, "modes_eigsh": len(f_sc),
                           "frequencies_eigsh_hz": f_sc.tolist()}, f, indent=1, default=float)
        return 0

    # ---- modalflex
    mat_dir.mkdir(parents=True, exist_ok=True)
    try:
        mf, mf_wall = run_modalflex(a.modalflex, mesh_path, a, mf_json, mat_dir)
    except (OSError, RuntimeError) as e:
        print("error: running modalflex: %s" % e, file=sys.stderr)
        return 2
    Kr = read_mtx(mat_dir / "K.mtx")
    Mr = read_mtx(mat_dir / "M.mtx")
    failures = []
    if mf.get("nodes") != len(fm.points) or mf.get("elements") != len(fm.tets):
        failures.append("mesh size: modalflex %s nodes %s elements, here %d, %d" % (
            mf.get("nodes"), mf.get("elements"), len(fm.points), len(fm.tets)))
    if Kr.shape != Ks.shape or Mr.shape != Ms.shape or mf.get("dofs") != Ks.shape[0]:
        failures.append("DOF count: modalflex %s (K.mtx %s), here %d" % (mf.get("dofs"), Kr.shape, Ks.shape[0]))
        dK = dM = float("inf")
    else:
        dK, dM = rel_fro(Ks, Kr), rel_fro(Ms, Mr)
        asym = max(rel_fro(Kr, Kr.T), rel_fro(Mr, Mr.T))
        print("matrices: ||K_skfem - K_mf||_F/||K_mf||_F = %.3e, same for M: %.3e, "
              "asymmetry of modalflex's: %.1e" % (dK, dM, asym))
        if not (dK < a.matrix_tol and dM < a.matrix_tol):
            failures.append("matrices differ: K %.3e, M %.3e (tol %.0e)" % (dK, dM, a.matrix_tol))

    # ---- eigsh on modalflex's matrices
    f_mf = np.asarray(mf.get("frequencies_hz", []), dtype=float)
    sturm = mf.get("sturm_count")
    n_rigid = None
    f_sc, calls, sigma = modes_below(Kr, Mr, a.max_freq, count=sturm, estimate=len(f_mf) + 1)
    t_eig = calls[-1][1]
    t_eig_all = sum(c[1] for c in calls)
    print("eigsh (sigma %.4g, shift-invert): calls %s" % (
        sigma, ", ".join("k=%s %.3f s" % c for c in calls)))
    if len(f_sc) != len(f_mf) or (sturm is not None and sturm != len(f_mf)):
        failures.append("mode count below %g Hz: modalflex %d (sturm_count %s), eigsh %d" % (
            a.max_freq, len(f_mf), sturm, len(f_sc)))
        dfreq = float("inf")
    else:
        # rigid-body modes (free-free) are numerically zero: their "frequencies" are rounding
        # noise, so below the band they are only required to be there in both lists
        band = 1e-3 * a.max_freq
        near0 = np.abs(f_mf) < band
        n_rigid = int(near0.sum())
        if not np.array_equal(near0, np.abs(f_sc) < band):
            failures.append("near-zero (< %g Hz) modes differ: modalflex %d, eigsh %d" % (
                band, n_rigid, int(np.sum(np.abs(f_sc) < band))))
        el = ~near0
        dfreq = float(np.max(np.abs(f_sc[el] - f_mf[el]) / f_mf[el])) if el.any() else 0.0
        if not dfreq < a.freq_tol:
            failures.append("frequencies differ: max rel %.3e (tol %.0e)" % (dfreq, a.freq_tol))

    # ---- table
    ts = mf.get("timing_s", {}) or {}
    r_asm = ratio(t_asm["total"], ts.get("assemble"))
    r_eig = ratio(t_eig, ts.get("eigen"))
    fmt = "  %-28s %12s %12s %10s   %s"
    print()
    print(fmt % ("", "scipy/skfem", "modalflex", "ratio", "target"))
    print(fmt % ("read mesh (s)", "%.4f" % t_read, num(ts.get("read")),
                 "%.1fx" % ratio(t_read, ts.get("read")), ""))
    print(fmt % ("assemble K+M (s)", "%.4f" % t_asm["total"], num(ts.get("assemble")),
                 "%.1fx" % r_asm, ">= 20x %s" % ("ok" if r_asm >= 20 else "NOT MET")))
    print(fmt % ("eigen below %g Hz (s)" % a.max_freq, "%.4f" % t_eig, num(ts.get("eigen")),
                 "%.1fx" % r_eig, ">= 3x %s" % ("ok" if r_eig >= 3 else "NOT MET")))
    print(fmt % ("modes below cutoff", str(len(f_sc)), "%d (sturm %s)" % (len(f_mf), sturm), "",
                 "" if not n_rigid else "%d near-zero (rigid-body)" % n_rigid))
    print(fmt % ("free DOFs", str(Ks.shape[0]), str(mf.get("dofs")), "", ""))
    print("  rel. Frobenius diff K %.2e, M %.2e (tol %.0e); max rel. freq diff %.2e (tol %.0e)" % (
        dK, dM, a.matrix_tol, dfreq, a.freq_tol))
    if len(f_mf):
        print("  first frequencies (Hz): modalflex %s" % np.array2string(f_mf[:6], precision=6))
        print("                          eigsh     %s" % np.array2string(f_sc[:6], precision=6))
    print()
    for f in failures:
        print("DISAGREE: " + f)
    print("RESULT: %s" % ("agree" if not failures else "DISAGREE"))

    if a.json:
        summary = {
            "mesh": str(mesh_path), "msh_version": fm.version, "nodes": len(fm.points),
            "elements": len(fm.tets), "element": "Tet%d" % fm.tets.shape[1],
            "free_dofs": int(Ks.shape[0]),
            "material": {"youngs": a.youngs, "poisson": a.poisson, "density": a.density},
            "fix": a.fix, "max_freq_hz": a.max_freq, "quadrature": a.quadrature,
            "versions": {"numpy": np.__version__, "scipy": scipy.__version__,
                         "scikit-fem": getattr(skfem, "__version__", "?"), "meshio": meshio.__version__},
            "skfem_read_s": t_read, "skfem_assembly_s": t_asm, "skfem_assembly_runs": [t["total"] for t in times],
            "modalflex_timing_s": ts, "modalflex_wall_s": mf_wall,
            "assembly_ratio": r_asm, "assembly_target": 20.0,
            "eigsh_s": t_eig, "eigsh_all_calls_s": t_eig_all, "eigsh_calls": calls, "eigsh_sigma": sigma,
            "eigen_ratio": r_eig, "eigen_target": 3.0,
            "rel_fro_K": dK, "rel_fro_M": dM, "matrix_tol": a.matrix_tol,
            "modes_modalflex": len(f_mf), "sturm_count": sturm, "modes_eigsh": len(f_sc),
            "near_zero_modes": n_rigid,
            "max_rel_freq_diff": dfreq, "freq_tol": a.freq_tol,
            "frequencies_modalflex_hz": f_mf.tolist(), "frequencies_eigsh_hz": f_sc.tolist(),
            "failures": failures, "agree": not failures,
        }
        with open(a.json, "w") as f:
            json.dump(summary, f, indent=1, default=float)
    return 0 if not failures else 1


if __name__ == "__main__":
    sys.exit(main())
