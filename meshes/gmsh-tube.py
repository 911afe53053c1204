"""Make small curved second-order tube meshes with real Gmsh, for modalflex's reader tests.

Tube: outer diameter 18 mm, bore 8 mm, length 25 mm, along z from 0 (all in metres),
OpenCASCADE cylinder minus bore, target size 4 mm, Mesh.ElementOrder = 2 (midside nodes of
boundary edges on the true cylinders), HighOrderOptimize left at its default.
Physical groups: surfaces `bore`, `outer`, `ends`; volume `volume`.

    python3 -m venv /tmp/gmshvenv && /tmp/gmshvenv/bin/pip install gmsh
    /tmp/gmshvenv/bin/python meshes/gmsh-tube.py      # run from the repository root
"""
import math
import os
import gmsh

OD, ID, L, SIZE = 0.018, 0.008, 0.025, 0.004
here = os.path.dirname(os.path.abspath(__file__))

gmsh.initialize()
gmsh.option.setNumber("General.Terminal", 1)
gmsh.model.add("tube")
outer = gmsh.model.occ.addCylinder(0, 0, 0, 0, 0, L, OD / 2)
bore = gmsh.model.occ.addCylinder(0, 0, 0, 0, 0, L, ID / 2)
vol, _ = gmsh.model.occ.cut([(3, outer)], [(3, bore)])
gmsh.model.occ.synchronize()

groups = {"bore": [], "outer": [], "ends": []}
for dim, tag in gmsh.model.getEntities(2):
    xmin, ymin, zmin, xmax, ymax, zmax = gmsh.model.getBoundingBox(dim, tag)
    if zmax - zmin < L / 2:  # OCC bounding boxes carry a small tolerance
        groups["ends"].append(tag)
    elif xmax - xmin < (OD + ID) / 2:
        groups["bore"].append(tag)
    else:
        groups["outer"].append(tag)
for name, tags in groups.items():
    assert tags, name
    gmsh.model.addPhysicalGroup(2, tags, name=name)
gmsh.model.addPhysicalGroup(3, [t for _, t in vol], name="volume")

gmsh.option.setNumber("Mesh.MeshSizeMin", SIZE)
gmsh.option.setNumber("Mesh.MeshSizeMax", SIZE)
gmsh.option.setNumber("Mesh.ElementOrder", 2)
gmsh.model.mesh.generate(3)

for version, suffix in [(4.1, "v41"), (2.2, "v22")]:
    gmsh.option.setNumber("Mesh.MshFileVersion", version)
    gmsh.option.setNumber("Mesh.Binary", 0)
    gmsh.write(os.path.join(here, f"gmsh-tube-o2-{suffix}.msh"))
gmsh.finalize()
