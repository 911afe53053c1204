//! ASCII VTU (VTK XML unstructured grid) output for ParaView, with per-node data such as mode
//! shapes.
//!
//! Tet4 cells are `VTK_TETRA` (10). Tet10 cells are `VTK_QUADRATIC_TETRA` (24), whose last two
//! midside nodes lie on edges 13 and 23, while Gmsh's (and this crate's) lie on edges 32 and 31:
//! the writer swaps local nodes 8 and 9.

use super::{ElementOrder, MeshError, TetMesh};
use std::path::Path;

/// VTK cell type of a linear tetrahedron.
pub const VTK_TETRA: u8 = 10;
/// VTK cell type of a quadratic (10-node) tetrahedron.
pub const VTK_QUADRATIC_TETRA: u8 = 24;

/// Local node order of a VTK quadratic tetra in terms of this crate's (Gmsh) Tet10 order:
/// VTK node `i` is Gmsh node `GMSH_TO_VTK_TET10[i]`.
pub const GMSH_TO_VTK_TET10: [usize; 10] = [0, 1, 2, 3, 4, 5, 6, 7, 9, 8];

/// One array of per-node values: `components` values per node (1 for a scalar, 3 for a
/// displacement vector in m), node-major (`values[node * components + c]`).
#[derive(Clone, Copy, Debug)]
pub struct PointData<'a> {
    /// Array name shown in ParaView (e.g. "mode 7 (412.3 Hz)").
    pub name: &'a str,
    /// Number of components per node (≥ 1).
    pub components: usize,
    /// Values, `components × n_nodes` of them.
    pub values: &'a [f64],
}

impl<'a> PointData<'a> {
    /// A per-node array named `name` with `components` values per node.
    pub fn new(name: &'a str, components: usize, values: &'a [f64]) -> Self {
        PointData {
            name,
            components,
            values,
        }
    }
}

fn xml_escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            c => out.push(c),
        }
    }
    out
}

/// Checks the point data against the mesh: at least one component, `components × n_nodes`
/// values, all finite. The error names the array.
fn validate(mesh: &TetMesh, point_data: &[PointData<'_>]) -> Result<(), MeshError> {
    for d in point_data {
        let bad = |reason: String| MeshError::InvalidParameter {
            name: format!("point data `{}`", d.name),
            reason,
        };
        if d.components == 0 {
            return Err(bad("must have at least one component".into()));
        }
        let want = d.components.checked_mul(mesh.n_nodes());
        if want != Some(d.values.len()) {
            return Err(bad(format!(
                "has {} values, expected {} components × {} nodes",
                d.values.len(),
                d.components,
                mesh.n_nodes()
            )));
        }
        if let Some(i) = d.values.iter().position(|v| !v.is_finite()) {
            return Err(bad(format!(
                "value {i} (node {}) is not finite: {}",
                i / d.components,
                d.values[i]
            )));
        }
    }
    Ok(())
}

/// Writes `mesh` with per-node arrays as an ASCII `.vtu` file (atomically, see
/// [`crate::io::write_atomic`]). Coordinates in m; values as given, printed to full precision.
pub fn write_vtu(
    mesh: &TetMesh,
    point_data: &[PointData<'_>],
    path: &Path,
) -> Result<(), MeshError> {
    validate(mesh, point_data)?;
    let n = mesh.n_nodes();
    if let Some((e, &bad)) = mesh.elements.iter().enumerate().find(|(_, k)| **k >= n) {
        return Err(MeshError::NodeOutOfRange {
            element: e / mesh.nodes_per_element(),
            node: bad,
            n_nodes: n,
        });
    }
    let (cell_type, perm): (u8, &[usize]) = match mesh.order {
        ElementOrder::Tet4 => (VTK_TETRA, &[0, 1, 2, 3]),
        ElementOrder::Tet10 => (VTK_QUADRATIC_TETRA, &GMSH_TO_VTK_TET10),
    };
    let npe = mesh.nodes_per_element();
    let n_el = mesh.n_elements();
    crate::io::write_atomic(path, |w| {
        writeln!(w, "<?xml version=\"1.0\"?>")?;
        writeln!(
            w,
            "<VTKFile type=\"UnstructuredGrid\" version=\"1.0\" byte_order=\"LittleEndian\" \
             header_type=\"UInt64\">"
        )?;
        writeln!(w, "<UnstructuredGrid>")?;
        writeln!(w, "<Piece NumberOfPoints=\"{n}\" NumberOfCells=\"{n_el}\">")?;
        if !point_data.is_empty() {
            writeln!(w, "<PointData>")?;
            for d in point_data {
                writeln!(
                    w,
                    "<DataArray type=\"Float64\" Name=\"{}\" NumberOfComponents=\"{}\" \
                     format=\"ascii\">",
                    xml_escape(d.name),
                    d.components
                )?;
                for node in d.values.chunks_exact(d.components) {
                    let s: Vec<String> = node.iter().map(|v| format!("{v:e}")).collect();
                    writeln!(w, "{}", s.join(" "))?;
                }
                writeln!(w, "</DataArray>")?;
            }
            writeln!(w, "</PointData>")?;
        }
        writeln!(w, "<Points>")?;
        writeln!(
            w,
            "<DataArray type=\"Float64\" Name=\"Points\" NumberOfComponents=\"3\" format=\"ascii\">"
        )?;
        for p in &mesh.nodes {
            writeln!(w, "{:e} {:e} {:e}", p[0], p[1], p[2])?;
        }
        writeln!(w, "</DataArray>\n</Points>\n<Cells>")?;
        writeln!(
            w,
            "<DataArray type=\"Int64\" Name=\"connectivity\" format=\"ascii\">"
        )?;
        for conn in mesh.element_iter() {
            let s: Vec<String> = perm.iter().map(|&i| conn[i].to_string()).collect();
            writeln!(w, "{}", s.join(" "))?;
        }
        writeln!(w, "</DataArray>")?;
        writeln!(
            w,
            "<DataArray type=\"Int64\" Name=\"offsets\" format=\"ascii\">"
        )?;
        for e in 1..=n_el {
            writeln!(w, "{}", e * npe)?;
        }
        writeln!(w, "</DataArray>")?;
        writeln!(
            w,
            "<DataArray type=\"UInt8\" Name=\"types\" format=\"ascii\">"
        )?;
        for _ in 0..n_el {
            writeln!(w, "{cell_type}")?;
        }
        writeln!(
            w,
            "</DataArray>\n</Cells>\n</Piece>\n</UnstructuredGrid>\n</VTKFile>"
        )
    })?;
    Ok(())
}
