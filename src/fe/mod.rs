//! Finite elements: isotropic linear elasticity on Tet4/Tet10, quadrature, parallel assembly.
//!
//! Stiffness K (N/m) and consistent mass M (kg) are assembled into faer `SparseColMat`s that
//! share one sparsity pattern and store both triangles (SpMV needs the full matrix; the
//! Cholesky reads the lower one). Degrees of freedom are ordered node by node, x, y, z,
//! with the DOFs of fixed nodes removed (see [`assembly::DofMap`]).

pub mod assembly;
pub mod element;
pub mod material;
pub mod quadrature;

pub use assembly::{AssemblyPlan, DofMap, StiffnessMass, assemble, write_matrix_market};
pub use material::Material;

/// Errors of the finite-element stage.
#[derive(Debug, thiserror::Error)]
pub enum FeError {
    /// A material parameter is out of its physical range.
    #[error("invalid material parameter `{name}` = {value}: {reason}")]
    InvalidMaterial {
        /// Parameter name as the user spells it (`youngs`, `poisson`, `density`).
        name: &'static str,
        /// The value given.
        value: f64,
        /// Why it is rejected.
        reason: &'static str,
    },
    /// An element has a non-positive Jacobian at a quadrature point.
    #[error(
        "element {element}: non-positive Jacobian determinant {det_j:e} at quadrature point {point}"
    )]
    BadJacobian {
        /// Zero-based element index.
        element: usize,
        /// Zero-based quadrature point index.
        point: usize,
        /// The determinant found.
        det_j: f64,
    },
    /// A curved element's Jacobian determinant is non-positive at one of its nodes (an
    /// inverted region that the quadrature points may miss, e.g. a Tet10 midside node far off
    /// its edge's middle).
    #[error(
        "element {element}: non-positive Jacobian determinant {det_j:e} at its local node {node} (inverted region; check the midside nodes)"
    )]
    BadNodalJacobian {
        /// Zero-based element index.
        element: usize,
        /// Local node (0–3 vertices, 4–9 midside nodes in Gmsh order).
        node: usize,
        /// The determinant found.
        det_j: f64,
    },
    /// A node index given to a [`assembly::DofMap`] constructor does not exist.
    #[error("node {node} does not exist: the mesh has {n_nodes} nodes")]
    NodeOutOfRange {
        /// Offending zero-based node index.
        node: usize,
        /// Number of nodes of the mesh.
        n_nodes: usize,
    },
    /// A DOF component outside 0..3 (x, y, z) was given.
    #[error("DOF component {component} of node {node} does not exist (0 = x, 1 = y, 2 = z)")]
    ComponentOutOfRange {
        /// Zero-based node index.
        node: usize,
        /// Offending component.
        component: usize,
    },
    /// The DOF map was built for a different number of nodes than the mesh has.
    #[error("the DOF map has {dofmap_nodes} nodes but the mesh has {mesh_nodes}")]
    DofMapMismatch {
        /// Nodes of the DOF map.
        dofmap_nodes: usize,
        /// Nodes of the mesh.
        mesh_nodes: usize,
    },
    /// A node with free DOFs belongs to no element: its rows of K and M would be empty and K
    /// singular.
    #[error(
        "node {node} belongs to no element but has free DOFs (K would be singular): remove the node from the mesh or fix it"
    )]
    OrphanNode {
        /// Zero-based node index.
        node: usize,
    },
    /// A vector has the wrong length for the DOF map.
    #[error("vector length {got} does not match the DOF map (expected {expected})")]
    LengthMismatch {
        /// Expected length.
        expected: usize,
        /// Length given.
        got: usize,
    },
    /// A mesh-level error (e.g. an unknown node set given to `--fix`).
    #[error(transparent)]
    Mesh(#[from] crate::mesh::MeshError),
    /// An error while writing matrices.
    #[error(transparent)]
    Write(#[from] crate::io::WriteError),
    /// Sparse structure construction failed (should not happen for valid meshes).
    #[error("sparse matrix construction failed: {0}")]
    Sparse(String),
}
