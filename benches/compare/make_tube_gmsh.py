#!/usr/bin/env python3
"""Write a small structured tetrahedral tube mesh as Gmsh MSH (4.1 or 2.2 ASCII), numpy only.

The tube has its axis on z (x = y = 0), z from 0 to the length; all lengths in metres.
A structured (r, theta, z) grid of hexahedra, periodic in theta, is cut into 6 tetrahedra
per cell (Kuhn split, conforming across cells and across the theta seam). With ``--order 2``
(default) the elements are Tet10 whose midside nodes are the images of the midpoints in
(r, theta, z): edges along theta are curved onto the cylinders, so the mesh exercises the
isoparametric (curved) geometry of both codes.

Physical groups (same names as the meshes made by ``modalflex mesh tube``):
  surface ``bore`` (r = inner radius), ``ends`` (z = 0 and z = L), ``outer`` (r = outer
  radius), all Tri3/Tri6 oriented outwards; volume ``volume`` (all tetrahedra).

Usage: make_tube_gmsh.py OUT.msh [--inner-radius R] [--outer-radius R] [--length L]
       [--n-theta N] [--n-r N] [--n-z N] [--order 1|2] [--format 4.1|2.2]
"""

import argparse

import numpy as np

# Gmsh local edge order of the Tet10 midside nodes 4..9 and of the Tri6 midside nodes 3..5.
TET10_EDGES = [(0, 1), (1, 2), (2, 0), (3, 0), (3, 2), (3, 1)]
TRI6_EDGES = [(0, 1), (1, 2), (2, 0)]
# Local vertex triples of the four faces of a positively oriented tet, outward normals.
TET_FACES = [(0, 2, 1), (0, 1, 3), (0, 3, 2), (1, 2, 3)]

# Kuhn split of the unit cube: the 6 monotone paths from corner (0,0,0) to (1,1,1).
_PERMS = [(0, 1, 2), (0, 2, 1), (1, 0, 2), (1, 2, 0), (2, 0, 1), (2, 1, 0)]

GROUPS = [(2, 1, "bore"), (2, 2, "ends"), (2, 3, "outer"), (3, 4, "volume")]


def build(ri, ro, length, nt, nr, nz, order):
    """Returns (xyz (N,3), rtz (N,3), tets (E,4|10), faces {name: (F,3|6)})."""
    # vertex grid, index (ir, it, iz)
    def vid(ir, it, iz):
        return (iz * nt + (it % nt)) * (nr + 1) + ir

    r = np.linspace(ri, ro, nr + 1)
    th = 2 * np.pi * np.arange(nt) / nt
    z = np.linspace(0.0, length, nz + 1)
    R, T, Z = np.meshgrid(r, th, z, indexing="ij")  # (nr+1, nt, nz+1)
    nv = (nr + 1) * nt * (nz + 1)
    rtz = np.zeros((nv, 3))
    for ir in range(nr + 1):
        for it in range(nt):
            for iz in range(nz + 1):
                rtz[vid(ir, it, iz)] = (r[ir], th[it], z[iz])
    del R, T, Z

    tets = []
    for ir in range(nr):
        for it in range(nt):
            for iz in range(nz):
                for perm in _PERMS:
                    c = [0, 0, 0]
                    path = [vid(ir, it, iz)]
                    for axis in perm:
                        c[axis] += 1
                        path.append(vid(ir + c[0], it + c[1], iz + c[2]))
                    tets.append(path)
    tets = np.array(tets, dtype=np.int64)

    def to_xyz(p):
        return np.column_stack([p[:, 0] * np.cos(p[:, 1]), p[:, 0] * np.sin(p[:, 1]), p[:, 2]])

    xyz = to_xyz(rtz)
    # orient positively
    d = xyz[tets]
    det = np.einsum("ij,ij->i", np.cross(d[:, 1] - d[:, 0], d[:, 2] - d[:, 0]), d[:, 3] - d[:, 0])
    assert np.all(np.abs(det) > 0)
    neg = det < 0
    tets[neg, 1], tets[neg, 2] = tets[neg, 2].copy(), tets[neg, 1].copy()

    # boundary faces (vertex triples), outward
    on = {
        "bore": lambda p: np.isclose(p[:, 0], ri),
        "outer": lambda p: np.isclose(p[:, 0], ro),
        "ends": lambda p: np.isclose(p[:, 2], 0.0) | np.isclose(p[:, 2], length),
    }
    faces = {k: [] for k in on}
    for tet in tets:
        for f in TET_FACES:
            tri = tet[list(f)]
            p = rtz[tri]
            for name, test in on.items():
                m = test(p)
                if m.all() and (name != "ends" or np.ptp(p[:, 2]) == 0.0):
                    faces[name].append(tri)
    faces = {k: np.array(v, dtype=np.int64) for k, v in faces.items()}

    if order == 1:
        return xyz, rtz, tets, faces

    # midside nodes: parametric midpoints, one per unique edge
    mid = {}
    extra = []

    def mid_node(a, b):
        key = (min(a, b), max(a, b))
        if key not in mid:
            pa, pb = rtz[a], rtz[b]
            dth = (pb[1] - pa[1] + np.pi) % (2 * np.pi) - np.pi
            m = np.array([(pa[0] + pb[0]) / 2, pa[1] + dth / 2, (pa[2] + pb[2]) / 2])
            mid[key] = nv + len(extra)
            extra.append(m)
        return mid[key]

    t10 = np.zeros((len(tets), 10), dtype=np.int64)
    t10[:, :4] = tets
    for e, tet in enumerate(tets):
        for j, (a, b) in enumerate(TET10_EDGES):
            t10[e, 4 + j] = mid_node(tet[a], tet[b])
    f6 = {}
    for k, tris in faces.items():
        out = np.zeros((len(tris), 6), dtype=np.int64)
        out[:, :3] = tris
        for i, tri in enumerate(tris):
            for j, (a, b) in enumerate(TRI6_EDGES):
                out[i, 3 + j] = mid[(min(tri[a], tri[b]), max(tri[a], tri[b]))]
        f6[k] = out
    rtz = np.vstack([rtz, np.array(extra)])
    return to_xyz(rtz), rtz, t10, f6


def write_msh41(path, xyz, tets, faces):
    npe = tets.shape[1]
    tet_type = {4: 4, 10: 11}[npe]
    tri_type = {4: 2, 10: 9}[npe]
    lo, hi = xyz.min(0), xyz.max(0)
    box = " ".join(repr(float(v)) for v in (*lo, *hi))
    names = ["bore", "ends", "outer"]
    with open(path, "w") as f:
        f.write("$MeshFormat\n4.1 0 8\n$EndMeshFormat\n")
        f.write("$PhysicalNames\n%d\n" % len(GROUPS))
        for dim, tag, name in GROUPS:
            f.write('%d %d "%s"\n' % (dim, tag, name))
        f.write("$EndPhysicalNames\n")
        f.write("$Entities\n0 0 3 1\n")
        for i, name in enumerate(names):
            f.write("%d %s 1 %d 0\n" % (i + 1, box, i + 1))
        f.write("1 %s 1 4 0\n" % box)
        f.write("$EndEntities\n")
        n = len(xyz)
        f.write("$Nodes\n1 %d 1 %d\n3 1 0 %d\n" % (n, n, n))
        f.write("".join("%d\n" % (i + 1) for i in range(n)))
        f.write("".join("%r %r %r\n" % (float(a), float(b), float(c)) for a, b, c in xyz))
        f.write("$EndNodes\n")
        nel = len(tets) + sum(len(v) for v in faces.values())
        f.write("$Elements\n%d %d 1 %d\n" % (len(names) + 1, nel, nel))
        tag = 1
        for i, name in enumerate(names):
            tris = faces[name]
            f.write("2 %d %d %d\n" % (i + 1, tri_type, len(tris)))
            for tri in tris:
                f.write("%d %s\n" % (tag, " ".join(str(v + 1) for v in tri)))
                tag += 1
        f.write("3 1 %d %d\n" % (tet_type, len(tets)))
        for tet in tets:
            f.write("%d %s\n" % (tag, " ".join(str(v + 1) for v in tet)))
            tag += 1
        f.write("$EndElements\n")


def write_msh22(path, xyz, tets, faces):
    npe = tets.shape[1]
    tet_type = {4: 4, 10: 11}[npe]
    tri_type = {4: 2, 10: 9}[npe]
    phys = {name: tag for _, tag, name in GROUPS}
    with open(path, "w") as f:
        f.write("$MeshFormat\n2.2 0 8\n$EndMeshFormat\n")
        f.write("$PhysicalNames\n%d\n" % len(GROUPS))
        for dim, tag, name in GROUPS:
            f.write('%d %d "%s"\n' % (dim, tag, name))
        f.write("$EndPhysicalNames\n")
        f.write("$Nodes\n%d\n" % len(xyz))
        f.write("".join("%d %r %r %r\n" % (i + 1, float(a), float(b), float(c))
                        for i, (a, b, c) in enumerate(xyz)))
        f.write("$EndNodes\n")
        lines = []
        for name in ["bore", "ends", "outer"]:
            for tri in faces[name]:
                lines.append((tri_type, phys[name], tri))
        for tet in tets:
            lines.append((tet_type, phys["volume"], tet))
        f.write("$Elements\n%d\n" % len(lines))
        for i, (t, p, nodes) in enumerate(lines):
            f.write("%d %d 2 %d %d %s\n" % (i + 1, t, p, p, " ".join(str(v + 1) for v in nodes)))
        f.write("$EndElements\n")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("out")
    ap.add_argument("--inner-radius", type=float, default=0.004)
    ap.add_argument("--outer-radius", type=float, default=0.009)
    ap.add_argument("--length", type=float, default=0.025)
    ap.add_argument("--n-theta", type=int, default=8)
    ap.add_argument("--n-r", type=int, default=1)
    ap.add_argument("--n-z", type=int, default=3)
    ap.add_argument("--order", type=int, choices=[1, 2], default=2)
    ap.add_argument("--format", choices=["4.1", "2.2"], default="4.1")
    a = ap.parse_args()
    if a.n_theta < 3 or a.n_r < 1 or a.n_z < 1 or not 0 < a.inner_radius < a.outer_radius:
        ap.error("need n-theta >= 3, n-r >= 1, n-z >= 1, 0 < inner-radius < outer-radius")
    xyz, _, tets, faces = build(a.inner_radius, a.outer_radius, a.length,
                                a.n_theta, a.n_r, a.n_z, a.order)
    (write_msh41 if a.format == "4.1" else write_msh22)(a.out, xyz, tets, faces)
    print("%s: %d nodes, %d Tet%d, faces: %s" % (
        a.out, len(xyz), len(tets), tets.shape[1],
        ", ".join("%s %d" % (k, len(v)) for k, v in faces.items())))


if __name__ == "__main__":
    main()
