//! Tetrahedral meshes: the [`TetMesh`] type, generators, Gmsh and VTU I/O, quality checks.
//!
//! Coordinates are in metres. Connectivity follows Gmsh's node ordering: a Tet4 lists its
//! four vertices with positive orientation (`det[x1-x0, x2-x0, x3-x0] > 0`); a Tet10 adds six
//! midside nodes on the edges [`TET10_EDGES`] (01, 12, 20, 30, 32, 31). Boundary faces are
//! Tri3 or Tri6 in Gmsh order (vertices, then midside nodes on edges 01, 12, 20).

pub mod generate;
pub mod gmsh;
pub mod quality;
pub mod vtk;

use std::collections::BTreeMap;

/// The edges of a tetrahedron that carry the midside nodes 4..10 of a Tet10, in Gmsh order.
pub const TET10_EDGES: [[usize; 2]; 6] = [[0, 1], [1, 2], [2, 0], [3, 0], [3, 2], [3, 1]];

/// The edges of a triangle that carry the midside nodes 3..6 of a Tri6, in Gmsh order.
pub const TRI6_EDGES: [[usize; 2]; 3] = [[0, 1], [1, 2], [2, 0]];

/// Polynomial order of the tetrahedral elements of a mesh.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum ElementOrder {
    /// Linear 4-node tetrahedron (constant strain).
    Tet4,
    /// Quadratic 10-node tetrahedron, possibly curved (isoparametric).
    Tet10,
}

impl ElementOrder {
    /// Number of nodes of one element (4 or 10).
    pub fn nodes_per_element(self) -> usize {
        match self {
            ElementOrder::Tet4 => 4,
            ElementOrder::Tet10 => 10,
        }
    }

    /// Number of nodes of one boundary face (3 or 6).
    pub fn nodes_per_face(self) -> usize {
        match self {
            ElementOrder::Tet4 => 3,
            ElementOrder::Tet10 => 6,
        }
    }

    /// The order as an integer (1 or 2), as used on the command line.
    pub fn degree(self) -> usize {
        match self {
            ElementOrder::Tet4 => 1,
            ElementOrder::Tet10 => 2,
        }
    }

    /// The element order of polynomial degree 1 or 2.
    pub fn from_degree(degree: usize) -> Result<Self, MeshError> {
        match degree {
            1 => Ok(ElementOrder::Tet4),
            2 => Ok(ElementOrder::Tet10),
            d => Err(MeshError::InvalidParameter {
                name: "order".into(),
                reason: format!("must be 1 (Tet4) or 2 (Tet10), got {d}"),
            }),
        }
    }
}

/// Errors of mesh construction, generation, reading and checking.
#[derive(Debug, thiserror::Error)]
pub enum MeshError {
    /// A generator or constructor parameter is out of range.
    #[error("invalid mesh parameter `{name}`: {reason}")]
    InvalidParameter {
        /// Parameter name as the user spells it.
        name: String,
        /// What is wrong with it.
        reason: String,
    },
    /// An element references a node that does not exist.
    #[error("element {element} references node {node}, but the mesh has {n_nodes} nodes")]
    NodeOutOfRange {
        /// Zero-based element index.
        element: usize,
        /// Offending node index (zero-based).
        node: usize,
        /// Number of nodes in the mesh.
        n_nodes: usize,
    },
    /// An element has zero or negative volume (or a non-positive Jacobian somewhere inside).
    #[error("element {element} is inverted or degenerate: {detail}")]
    InvertedElement {
        /// Zero-based element index.
        element: usize,
        /// What was measured (volume, Jacobian at a point).
        detail: String,
    },
    /// A named node set was requested that the mesh does not have.
    #[error("unknown node set `{name}`; the mesh has: {available}")]
    UnknownSet {
        /// Requested name.
        name: String,
        /// Comma-separated list of the sets the mesh has.
        available: String,
    },
    /// A Gmsh file could not be parsed.
    #[error("{file}:{line}: {message}")]
    Parse {
        /// File name as given.
        file: String,
        /// One-based line number of the offending line (for a truncated file: its last line;
        /// 0 only if the file is empty).
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// An I/O error while reading.
    #[error("cannot read {file}: {source}")]
    Io {
        /// File name as given.
        file: String,
        /// Underlying error.
        #[source]
        source: std::io::Error,
    },
    /// An error while writing a file.
    #[error(transparent)]
    Write(#[from] crate::io::WriteError),
    /// A Tet10 midside node lies too far from the midpoint of its edge.
    #[error("element {element}, local node {local_node}: {detail}")]
    MidsideNode {
        /// Zero-based element index.
        element: usize,
        /// Local node index (4..10, Gmsh order) of the misplaced midside node.
        local_node: usize,
        /// What was measured (distance, edge length).
        detail: String,
    },
}

/// The four faces of a positively oriented tetrahedron as local vertex triples, each ordered
/// so that its right-hand normal points out of the element. Face `f` is opposite vertex
/// `[3, 2, 1, 0][f]`.
pub const TET_FACES: [[usize; 3]; 4] = [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]];

/// Local index (4..10, Gmsh order) of the Tet10 midside node on the edge between local
/// vertices `a` and `b` (either order), or `None` if `a`, `b` is not an edge.
pub fn tet10_midside_local(a: usize, b: usize) -> Option<usize> {
    TET10_EDGES
        .iter()
        .position(|&[i, j]| (i == a && j == b) || (i == b && j == a))
        .map(|k| 4 + k)
}

/// A tetrahedral mesh: node coordinates (m), Tet4 or Tet10 connectivity and named sets.
///
/// The fields are private so that the checks of [`TetMesh::new`] (connectivity length, node
/// indices in range) cannot be bypassed; read through the accessors, add sets through the
/// `insert_*` methods. Code outside the crate cannot reach them:
///
/// ```compile_fail
/// let mut mesh = modalflex::mesh::TetMesh::new(
///     vec![[0.0; 3]; 4], modalflex::mesh::ElementOrder::Tet4, vec![0, 1, 2, 3]).unwrap();
/// mesh.elements.push(99); // a node that does not exist: refused at compile time
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct TetMesh {
    /// Node coordinates in metres.
    pub(crate) nodes: Vec<[f64; 3]>,
    /// Element order (Tet4 or Tet10).
    pub(crate) order: ElementOrder,
    /// Flat connectivity, `order.nodes_per_element()` zero-based node indices per element.
    pub(crate) elements: Vec<usize>,
    /// Named node sets: sorted, unique zero-based node indices.
    pub(crate) node_sets: BTreeMap<String, Vec<usize>>,
    /// Named boundary face sets: flat Tri3/Tri6 connectivity (`order.nodes_per_face()` per face).
    pub(crate) face_sets: BTreeMap<String, Vec<usize>>,
    /// Named element sets (e.g. Gmsh volume groups): sorted, unique element indices.
    pub(crate) element_sets: BTreeMap<String, Vec<usize>>,
}

impl TetMesh {
    /// Builds a mesh without named sets, checking that the connectivity length fits the order
    /// and that every node index is in range.
    pub fn new(
        nodes: Vec<[f64; 3]>,
        order: ElementOrder,
        elements: Vec<usize>,
    ) -> Result<Self, MeshError> {
        let npe = order.nodes_per_element();
        if !elements.len().is_multiple_of(npe) {
            return Err(MeshError::InvalidParameter {
                name: "elements".into(),
                reason: format!(
                    "connectivity length {} is not a multiple of {npe}",
                    elements.len()
                ),
            });
        }
        if let Some(pos) = elements.iter().position(|&n| n >= nodes.len()) {
            return Err(MeshError::NodeOutOfRange {
                element: pos / npe,
                node: elements[pos],
                n_nodes: nodes.len(),
            });
        }
        Ok(TetMesh {
            nodes,
            order,
            elements,
            node_sets: BTreeMap::new(),
            face_sets: BTreeMap::new(),
            element_sets: BTreeMap::new(),
        })
    }

    /// Node coordinates in metres (use this accessor, not the field: the fields will become
    /// private so that `TetMesh::new`'s checks cannot be bypassed).
    pub fn nodes(&self) -> &[[f64; 3]] {
        &self.nodes
    }

    /// Element order (Tet4 or Tet10).
    pub fn order(&self) -> ElementOrder {
        self.order
    }

    /// Flat connectivity, [`Self::nodes_per_element`] zero-based node indices per element.
    pub fn elements(&self) -> &[usize] {
        &self.elements
    }

    /// All named node sets (sorted, unique zero-based node indices).
    pub fn node_sets(&self) -> &BTreeMap<String, Vec<usize>> {
        &self.node_sets
    }

    /// All named boundary face sets (flat Tri3/Tri6 connectivity).
    pub fn face_sets(&self) -> &BTreeMap<String, Vec<usize>> {
        &self.face_sets
    }

    /// All named element sets (sorted, unique element indices).
    pub fn element_sets(&self) -> &BTreeMap<String, Vec<usize>> {
        &self.element_sets
    }

    /// Number of nodes.
    pub fn n_nodes(&self) -> usize {
        self.nodes.len()
    }

    /// Number of elements.
    pub fn n_elements(&self) -> usize {
        self.elements.len() / self.order.nodes_per_element()
    }

    /// Nodes per element (4 or 10).
    pub fn nodes_per_element(&self) -> usize {
        self.order.nodes_per_element()
    }

    /// The node indices of element `e`.
    pub fn element(&self, e: usize) -> &[usize] {
        let npe = self.nodes_per_element();
        &self.elements[e * npe..(e + 1) * npe]
    }

    /// Iterator over the node lists of all elements.
    pub fn element_iter(&self) -> std::slice::ChunksExact<'_, usize> {
        self.elements.chunks_exact(self.nodes_per_element())
    }

    /// The node set called `name`, or an error listing the sets the mesh has.
    pub fn node_set(&self, name: &str) -> Result<&[usize], MeshError> {
        self.node_sets
            .get(name)
            .map(|v| v.as_slice())
            .ok_or_else(|| MeshError::UnknownSet {
                name: name.to_string(),
                available: self.set_names(),
            })
    }

    /// Comma-separated names of all node sets (for error messages).
    pub fn set_names(&self) -> String {
        if self.node_sets.is_empty() {
            "(none)".to_string()
        } else {
            self.node_sets
                .keys()
                .cloned()
                .collect::<Vec<_>>()
                .join(", ")
        }
    }

    /// Adds (or replaces) a node set; indices are sorted and deduplicated.
    pub fn insert_node_set(&mut self, name: &str, mut nodes: Vec<usize>) {
        nodes.sort_unstable();
        nodes.dedup();
        self.node_sets.insert(name.to_string(), nodes);
    }

    /// Adds (or replaces) an element set; indices are sorted and deduplicated and must name
    /// existing elements.
    pub fn insert_element_set(
        &mut self,
        name: &str,
        mut elements: Vec<usize>,
    ) -> Result<(), MeshError> {
        elements.sort_unstable();
        elements.dedup();
        if let Some(&e) = elements.last().filter(|&&e| e >= self.n_elements()) {
            return Err(MeshError::InvalidParameter {
                name: format!("element set {name}"),
                reason: format!(
                    "element {e} does not exist (the mesh has {})",
                    self.n_elements()
                ),
            });
        }
        self.element_sets.insert(name.to_string(), elements);
        Ok(())
    }

    /// Adds (or replaces) a face set and the node set of its nodes under the same name.
    pub fn insert_face_set(&mut self, name: &str, faces: Vec<usize>) {
        self.insert_node_set(name, faces.clone());
        self.face_sets.insert(name.to_string(), faces);
    }

    /// Node list of face `f` (see [`TET_FACES`]) of element `e`: Tri3, or Tri6 in Gmsh order
    /// (vertices, then the midside nodes of edges 01, 12, 20) for a Tet10 mesh. The face is
    /// oriented with its normal pointing out of the element.
    pub fn face_nodes(&self, e: usize, f: usize) -> Vec<usize> {
        let conn = self.element(e);
        let v = TET_FACES[f];
        let mut out: Vec<usize> = v.iter().map(|&i| conn[i]).collect();
        if self.order == ElementOrder::Tet10 {
            for [a, b] in TRI6_EDGES {
                // Every pair of face vertices is a tet edge, so the lookup cannot fail.
                let m = tet10_midside_local(v[a], v[b]).unwrap_or(4);
                out.push(conn[m]);
            }
        }
        out
    }

    /// The boundary faces of the mesh, as `(element, local face)` pairs (see [`TET_FACES`]):
    /// the faces that belong to exactly one element, in element order. Use
    /// [`TetMesh::face_nodes`] for their outward-oriented node lists.
    pub fn boundary_faces(&self) -> Vec<(usize, usize)> {
        let mut seen: std::collections::HashMap<[usize; 3], (usize, usize, usize)> =
            std::collections::HashMap::with_capacity(2 * self.n_elements());
        for (e, conn) in self.element_iter().enumerate() {
            for (f, v) in TET_FACES.iter().enumerate() {
                let mut key = [conn[v[0]], conn[v[1]], conn[v[2]]];
                key.sort_unstable();
                seen.entry(key)
                    .and_modify(|c| c.0 += 1)
                    .or_insert((1, e, f));
            }
        }
        let mut out: Vec<(usize, usize)> = seen
            .into_values()
            .filter(|c| c.0 == 1)
            .map(|c| (c.1, c.2))
            .collect();
        out.sort_unstable();
        out
    }

    /// Coordinates of the nodes of element `e`, in element order.
    pub fn element_coords<const N: usize>(&self, e: usize) -> [[f64; 3]; N] {
        let conn = self.element(e);
        debug_assert_eq!(conn.len(), N);
        std::array::from_fn(|i| self.nodes[conn[i]])
    }

    /// Signed volume (m³) of the straight tetrahedron spanned by the four vertices of `e`.
    pub fn vertex_volume(&self, e: usize) -> f64 {
        let c = self.element(e);
        tet_volume(
            self.nodes[c[0]],
            self.nodes[c[1]],
            self.nodes[c[2]],
            self.nodes[c[3]],
        )
    }
}

/// Signed volume (m³) of the tetrahedron (a, b, c, d): positive when (b-a, c-a, d-a) is
/// right-handed.
pub fn tet_volume(a: [f64; 3], b: [f64; 3], c: [f64; 3], d: [f64; 3]) -> f64 {
    let u = sub(b, a);
    let v = sub(c, a);
    let w = sub(d, a);
    dot(u, cross(v, w)) / 6.0
}

pub(crate) fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

pub(crate) fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

pub(crate) fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
