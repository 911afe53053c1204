//! Mesh quality checks: orientation, element volumes, aspect ratio, Tet10 midside nodes.
//!
//! Volumes here are those of the straight tetrahedra spanned by the four vertices (m³). For
//! curved Tet10 elements the FE module checks the Jacobian at its quadrature points; a
//! positive vertex volume is necessary, not sufficient.

use super::{MeshError, TET10_EDGES, TetMesh, dot, sub};
use std::fmt;

/// Summary of a mesh's size and shape quality.
#[derive(Clone, Debug, PartialEq)]
pub struct QualityReport {
    /// Number of nodes.
    pub n_nodes: usize,
    /// Number of elements.
    pub n_elements: usize,
    /// Element order (Tet4 or Tet10).
    pub order: super::ElementOrder,
    /// Total volume of the straight vertex tetrahedra (m³).
    pub volume: f64,
    /// Smallest vertex volume of one element (m³).
    pub min_element_volume: f64,
    /// Zero-based index of the element with the smallest volume.
    pub min_volume_element: usize,
    /// Largest vertex volume of one element (m³).
    pub max_element_volume: f64,
    /// Shortest vertex-to-vertex edge (m).
    pub min_edge: f64,
    /// Longest vertex-to-vertex edge (m).
    pub max_edge: f64,
    /// Largest aspect ratio (see [`aspect_ratio`]); 1 for a regular tetrahedron.
    pub worst_aspect_ratio: f64,
    /// Zero-based index of the element with the largest aspect ratio.
    pub worst_element: usize,
    /// Mean aspect ratio over all elements.
    pub mean_aspect_ratio: f64,
    /// Bounding box of the nodes: minimum corner (m).
    pub bbox_min: [f64; 3],
    /// Bounding box of the nodes: maximum corner (m).
    pub bbox_max: [f64; 3],
}

fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}

/// Aspect ratio of the straight tetrahedron (a, b, c, d): longest edge divided by
/// (2√6 × inradius), the inradius being 3·volume / (total face area). It is 1 for the regular
/// tetrahedron, grows without bound as the element degenerates, and is `inf` for zero volume.
pub fn aspect_ratio(p: [[f64; 3]; 4]) -> f64 {
    let vol = super::tet_volume(p[0], p[1], p[2], p[3]).abs();
    let mut lmax: f64 = 0.0;
    for i in 0..4 {
        for j in i + 1..4 {
            lmax = lmax.max(norm(sub(p[j], p[i])));
        }
    }
    let area: f64 = super::TET_FACES
        .iter()
        .map(|f| 0.5 * norm(super::cross(sub(p[f[1]], p[f[0]]), sub(p[f[2]], p[f[0]]))))
        .sum();
    if vol <= 0.0 || area <= 0.0 {
        return f64::INFINITY;
    }
    let inradius = 3.0 * vol / area;
    lmax / (2.0 * 6f64.sqrt() * inradius)
}

/// Checks that every coordinate is finite, every node index is in range and every element has
/// a positive vertex volume (`det[x1-x0, x2-x0, x3-x0] > 0`, beyond round-off: the volume must
/// exceed 1e-12 × (longest edge)³). The error names the first offending element.
pub fn check_orientation(mesh: &TetMesh) -> Result<(), MeshError> {
    if let Some((i, p)) = mesh
        .nodes
        .iter()
        .enumerate()
        .find(|(_, p)| !p.iter().all(|c| c.is_finite()))
    {
        return Err(MeshError::InvalidParameter {
            name: format!("node {i}"),
            reason: format!("non-finite coordinates {p:?}"),
        });
    }
    for e in 0..mesh.n_elements() {
        check_element_orientation(mesh, e)?;
    }
    Ok(())
}

/// [`check_orientation`] for the single element `e` (coordinates are not checked for
/// finiteness here). Panics if `e` is out of range.
pub fn check_element_orientation(mesh: &TetMesh, e: usize) -> Result<(), MeshError> {
    let n = mesh.n_nodes();
    let conn = mesh.element(e);
    if let Some(&bad) = conn.iter().find(|&&k| k >= n) {
        return Err(MeshError::NodeOutOfRange {
            element: e,
            node: bad,
            n_nodes: n,
        });
    }
    let p: [[f64; 3]; 4] = std::array::from_fn(|i| mesh.nodes[conn[i]]);
    let vol = super::tet_volume(p[0], p[1], p[2], p[3]);
    let lmax = longest_edge(&p);
    // NaN volumes (from non-finite coordinates) fail too.
    if vol.is_nan() || vol <= 1e-12 * lmax.powi(3) {
        return Err(MeshError::InvertedElement {
            element: e,
            detail: format!(
                "vertex volume {vol:e} m³ (longest edge {lmax:e} m), vertices {:?}",
                &conn[..4]
            ),
        });
    }
    Ok(())
}

fn longest_edge(p: &[[f64; 3]; 4]) -> f64 {
    let mut l: f64 = 0.0;
    for i in 0..4 {
        for j in i + 1..4 {
            l = l.max(norm(sub(p[j], p[i])));
        }
    }
    l
}

/// Computes the [`QualityReport`] of a mesh after [`check_orientation`] (so it fails with
/// [`MeshError::InvertedElement`] naming the element for zero or negative volume).
pub fn quality(mesh: &TetMesh) -> Result<QualityReport, MeshError> {
    check_orientation(mesh)?;
    let mut r = QualityReport {
        n_nodes: mesh.n_nodes(),
        n_elements: mesh.n_elements(),
        order: mesh.order,
        volume: 0.0,
        min_element_volume: f64::INFINITY,
        min_volume_element: 0,
        max_element_volume: 0.0,
        min_edge: f64::INFINITY,
        max_edge: 0.0,
        worst_aspect_ratio: 0.0,
        worst_element: 0,
        mean_aspect_ratio: 0.0,
        bbox_min: [f64::INFINITY; 3],
        bbox_max: [f64::NEG_INFINITY; 3],
    };
    for p in &mesh.nodes {
        for (a, &c) in p.iter().enumerate() {
            r.bbox_min[a] = r.bbox_min[a].min(c);
            r.bbox_max[a] = r.bbox_max[a].max(c);
        }
    }
    let mut sum_ar = 0.0;
    for (e, conn) in mesh.element_iter().enumerate() {
        let p: [[f64; 3]; 4] = std::array::from_fn(|i| mesh.nodes[conn[i]]);
        let vol = super::tet_volume(p[0], p[1], p[2], p[3]);
        r.volume += vol;
        if vol < r.min_element_volume {
            r.min_element_volume = vol;
            r.min_volume_element = e;
        }
        r.max_element_volume = r.max_element_volume.max(vol);
        for i in 0..4 {
            for j in i + 1..4 {
                let l = norm(sub(p[j], p[i]));
                r.min_edge = r.min_edge.min(l);
                r.max_edge = r.max_edge.max(l);
            }
        }
        let ar = aspect_ratio(p);
        sum_ar += ar;
        if ar > r.worst_aspect_ratio {
            r.worst_aspect_ratio = ar;
            r.worst_element = e;
        }
    }
    if r.n_elements > 0 {
        r.mean_aspect_ratio = sum_ar / r.n_elements as f64;
    } else {
        r.min_element_volume = 0.0;
        r.min_edge = 0.0;
    }
    Ok(r)
}

/// Checks that every Tet10 midside node lies within `rel_tol` × (edge length) of the midpoint
/// of its edge ([`TET10_EDGES`]). Curved boundary edges deviate a little (for a chord of angle
/// φ on a circle, by about φ/8 of the chord length), so 0.25 is a sensible tolerance. Does
/// nothing for Tet4 meshes. The error names the element and the local node (4..10).
pub fn check_midside_nodes(mesh: &TetMesh, rel_tol: f64) -> Result<(), MeshError> {
    if mesh.order != super::ElementOrder::Tet10 {
        return Ok(());
    }
    let n = mesh.n_nodes();
    for (e, conn) in mesh.element_iter().enumerate() {
        if let Some(&bad) = conn.iter().find(|&&k| k >= n) {
            return Err(MeshError::NodeOutOfRange {
                element: e,
                node: bad,
                n_nodes: n,
            });
        }
        for (k, [a, b]) in TET10_EDGES.iter().enumerate() {
            let pa = mesh.nodes[conn[*a]];
            let pb = mesh.nodes[conn[*b]];
            let pm = mesh.nodes[conn[4 + k]];
            let mid = std::array::from_fn(|i| 0.5 * (pa[i] + pb[i]));
            let len = norm(sub(pb, pa));
            let dist = norm(sub(pm, mid));
            if dist.is_nan() || dist > rel_tol * len {
                return Err(MeshError::MidsideNode {
                    element: e,
                    local_node: 4 + k,
                    detail: format!(
                        "midside node {} of edge {a}{b} is {dist:e} m from the edge midpoint \
                         (edge length {len:e} m, tolerance {rel_tol} × length)",
                        conn[4 + k]
                    ),
                });
            }
        }
    }
    Ok(())
}

impl fmt::Display for QualityReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "{} nodes, {} {:?} elements",
            self.n_nodes, self.n_elements, self.order
        )?;
        writeln!(
            f,
            "bounding box      [{:.6e}, {:.6e}, {:.6e}] .. [{:.6e}, {:.6e}, {:.6e}] m",
            self.bbox_min[0],
            self.bbox_min[1],
            self.bbox_min[2],
            self.bbox_max[0],
            self.bbox_max[1],
            self.bbox_max[2]
        )?;
        writeln!(
            f,
            "volume            {:.6e} m³ (straight vertex tets)",
            self.volume
        )?;
        writeln!(
            f,
            "element volume    {:.3e} (element {}) .. {:.3e} m³",
            self.min_element_volume, self.min_volume_element, self.max_element_volume
        )?;
        writeln!(
            f,
            "edge length       {:.3e} .. {:.3e} m",
            self.min_edge, self.max_edge
        )?;
        write!(
            f,
            "aspect ratio      mean {:.3}, worst {:.3} (element {}); 1 = regular tet",
            self.mean_aspect_ratio, self.worst_aspect_ratio, self.worst_element
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::ElementOrder;

    fn regular() -> [[f64; 3]; 4] {
        [
            [1.0, 1.0, 1.0],
            [1.0, -1.0, -1.0],
            [-1.0, 1.0, -1.0],
            [-1.0, -1.0, 1.0],
        ]
    }

    #[test]
    fn regular_tet_has_aspect_ratio_one() {
        assert!((aspect_ratio(regular()) - 1.0).abs() < 1e-14);
        let mut flat = regular();
        flat[3] = [0.0, 0.0, -0.9];
        assert!(aspect_ratio(flat) > 5.0);
    }

    #[test]
    fn inverted_element_is_named() {
        let mut nodes = vec![
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, 0.0, 1.0],
        ];
        nodes.extend(nodes.clone());
        let m = TetMesh::new(nodes, ElementOrder::Tet4, vec![0, 1, 2, 3, 4, 6, 5, 7]).unwrap();
        match quality(&m) {
            Err(MeshError::InvertedElement { element, .. }) => assert_eq!(element, 1),
            other => panic!("expected InvertedElement, got {other:?}"),
        }
    }

    #[test]
    fn misplaced_midside_node_is_named() {
        let mut nodes = vec![
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, 0.0, 1.0],
        ];
        for [a, b] in TET10_EDGES {
            nodes.push(std::array::from_fn(|i| 0.5 * (nodes[a][i] + nodes[b][i])));
        }
        let mut m = TetMesh::new(nodes, ElementOrder::Tet10, (0..10).collect()).unwrap();
        check_midside_nodes(&m, 1e-12).unwrap();
        m.nodes[8] = [0.0, 0.3, 0.5]; // edge 32 midpoint is (0, 0.5, 0.5)
        match check_midside_nodes(&m, 0.1) {
            Err(MeshError::MidsideNode {
                element,
                local_node,
                ..
            }) => assert_eq!((element, local_node), (0, 8)),
            other => panic!("expected MidsideNode, got {other:?}"),
        }
    }
}
