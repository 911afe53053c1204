#!/usr/bin/env python3
"""A curved second-order (Tet10) tube made by real Gmsh, for the eigen-speed comparison.

Same geometry and groups as meshes/gmsh-tube.py (OD 18 mm, bore 8 mm, length 25 mm along z,
OpenCASCADE cylinder minus bore; surfaces `bore`, `outer`, `ends`, volume `volume`), with the
target element size as an argument. Needs `pip install gmsh` (any venv):

    python gmsh_tube.py OUT.msh --size 0.0017      # ~6k free DOFs with the bore clamped
    python gmsh_tube.py OUT.msh --size 0.0012      # ~15k
    python gmsh_tube.py OUT.msh --size 0.00075     # ~60k
"""
import argparse

import gmsh

ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
ap.add_argument("out")
ap.add_argument("--size", type=float, required=True, help="target element size (m)")
ap.add_argument("--outer-diameter", type=float, default=0.018)
ap.add_argument("--inner-diameter", type=float, default=0.008)
ap.add_argument("--length", type=float, default=0.025)
a = ap.parse_args()
OD, ID, L = a.outer_diameter, a.inner_diameter, a.length

gmsh.initialize()
gmsh.option.setNumber("General.Terminal", 0)
gmsh.model.add("tube")
outer = gmsh.model.occ.addCylinder(0, 0, 0, 0, 0, L, OD / 2)
bore = gmsh.model.occ.addCylinder(0, 0, 0, 0, 0, L, ID / 2)
vol, _ = gmsh.model.occ.cut([(3, outer)], [(3, bore)])
gmsh.model.occ.synchronize()
groups = {"bore": [], "outer": [], "ends": []}
for dim, tag in gmsh.model.getEntities(2):
    xmin, ymin, zmin, xmax, ymax, zmax = gmsh.model.getBoundingBox(dim, tag)
    if zmax - zmin < L / 2:
        groups["ends"].append(tag)
    elif xmax - xmin < (OD + ID) / 2:
        groups["bore"].append(tag)
    else:
        groups["outer"].append(tag)
for name, tags in groups.items():
    assert tags, name
    gmsh.model.addPhysicalGroup(2, tags, name=name)
gmsh.model.addPhysicalGroup(3, [t for _, t in vol], name="volume")
gmsh.option.setNumber("Mesh.MeshSizeMin", a.size)
gmsh.option.setNumber("Mesh.MeshSizeMax", a.size)
gmsh.option.setNumber("Mesh.ElementOrder", 2)
gmsh.model.mesh.generate(3)
gmsh.option.setNumber("Mesh.MshFileVersion", 4.1)
gmsh.option.setNumber("Mesh.Binary", 0)
gmsh.write(a.out)
gmsh.finalize()
