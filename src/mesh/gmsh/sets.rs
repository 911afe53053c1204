//! Physical groups → the named sets of a read mesh, and boundary faces turned outward.
//!
//! A volume group gives an element set and the node set of its elements' nodes; a surface
//! group gives a face set and the node set of its faces; a point group gives exactly its
//! nodes, replacing a node set derived from a surface or volume group of the same name.

use crate::mesh::TetMesh;
use std::collections::{BTreeMap, BTreeSet, HashMap};

/// The physical-group membership of what was read, node tags already resolved to mesh node
/// indices.
pub(super) struct Membership {
    /// Every declared group (dimension, physical tag), also those with no element.
    pub(super) declared: Vec<(i32, i64)>,
    /// Per mesh element, its physical volume tags.
    pub(super) volumes: Vec<Vec<i64>>,
    /// Faces of physical surfaces: their mesh nodes (`nodes_per_face`) and surface tags.
    pub(super) faces: Vec<(Vec<usize>, Vec<i64>)>,
    /// Point elements: their mesh node (`None` when no tetrahedron uses it) and point tags.
    pub(super) points: Vec<(Option<usize>, Vec<i64>)>,
}

/// Gives `mesh` the named sets of `groups` (`name(dim, tag)` names a group), its faces
/// turned outward; returns how many faces were turned.
pub(super) fn attach(
    mesh: &mut TetMesh,
    groups: Membership,
    name: impl Fn(i32, i64) -> String,
) -> usize {
    // Node sets from surfaces and volumes are unions; point groups replace.
    let mut node_sets: BTreeMap<String, BTreeSet<usize>> = BTreeMap::new();
    let mut face_sets: BTreeMap<String, Vec<usize>> = BTreeMap::new();
    let mut element_sets: BTreeMap<String, Vec<usize>> = BTreeMap::new();
    let mut point_sets: BTreeMap<String, BTreeSet<usize>> = BTreeMap::new();
    // Declared but empty groups still give (empty) sets.
    for (dim, tag) in groups.declared {
        let name = name(dim, tag);
        match dim {
            0 => {
                point_sets.entry(name).or_default();
            }
            2 => {
                face_sets.entry(name.clone()).or_default();
                node_sets.entry(name).or_default();
            }
            3 => {
                element_sets.entry(name.clone()).or_default();
                node_sets.entry(name).or_default();
            }
            _ => {}
        }
    }
    for (e, phys) in groups.volumes.iter().enumerate() {
        for &p in phys {
            let name = name(3, p);
            element_sets.entry(name.clone()).or_default().push(e);
            node_sets.entry(name).or_default().extend(mesh.element(e));
        }
    }
    for (face, phys) in &groups.faces {
        for &p in phys {
            let name = name(2, p);
            node_sets.entry(name.clone()).or_default().extend(face);
            face_sets.entry(name).or_default().extend(face);
        }
    }
    for (node, phys) in &groups.points {
        for &g in phys {
            let set = point_sets.entry(name(0, g)).or_default();
            if let Some(n) = node {
                set.insert(*n);
            }
        }
    }
    node_sets.extend(point_sets);
    for (name, s) in node_sets {
        mesh.node_sets.insert(name, s.into_iter().collect());
    }
    for v in element_sets.values_mut() {
        v.sort_unstable();
        v.dedup();
    }
    let flipped = orient_outward(mesh, &mut face_sets);
    mesh.face_sets = face_sets;
    mesh.element_sets = element_sets;
    flipped
}

/// Reverses the faces (of any set) that lie on the boundary but point into the body, and
/// returns how many it reversed. Interior faces (between two elements) are left as they are.
fn orient_outward(mesh: &TetMesh, face_sets: &mut BTreeMap<String, Vec<usize>>) -> usize {
    let mut outward: HashMap<[usize; 3], [usize; 3]> = HashMap::new();
    for (e, f) in mesh.boundary_faces() {
        let conn = mesh.element(e);
        let v = crate::mesh::TET_FACES[f].map(|i| conn[i]);
        let mut key = v;
        key.sort_unstable();
        outward.insert(key, v);
    }
    let npf = mesh.order.nodes_per_face();
    let mut flipped = 0;
    for faces in face_sets.values_mut() {
        for f in faces.chunks_exact_mut(npf) {
            let mut key = [f[0], f[1], f[2]];
            key.sort_unstable();
            let Some(o) = outward.get(&key) else {
                continue;
            };
            let same = (0..3).any(|k| (0..3).all(|i| f[(i + k) % 3] == o[i]));
            if !same {
                // (0, 2, 1) with the midside nodes of edges 02, 21, 10.
                f.swap(1, 2);
                if npf == 6 {
                    f.swap(3, 5);
                }
                flipped += 1;
            }
        }
    }
    flipped
}
