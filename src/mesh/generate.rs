//! Structured tetrahedral mesh generators: a hollow tube (wobbling mass around a bone) and a
//! box (palm).
//!
//! Both generators build a structured hexahedral grid in a parameter space and split every
//! cell into six tetrahedra along its main diagonal (Kuhn/Freudenthal split). Because every
//! cell is split the same way, neighbouring cells share their face diagonals, and for the tube
//! every angular sector is an exact rotated copy of the first: the mesh has exact C_n symmetry
//! (n = number of sectors), so the bending-mode pairs of the tube stay exactly degenerate.
//!
//! Tet10 midside nodes are placed at the image of the *parametric* edge midpoint, so for the
//! tube the midside nodes of boundary edges lie exactly on the cylinders (curved
//! isoparametric elements, like Gmsh's), and the vertex mesh is the usual polygonal one.

use super::{ElementOrder, MeshError, TetMesh};
use std::f64::consts::PI;

/// Upper bound on the number of generated elements; more is almost surely a unit mistake
/// (e.g. a size given in mm instead of m) and would exhaust memory.
pub const MAX_ELEMENTS: usize = 20_000_000;

/// Parameters of a hollow circular cylinder along z: all lengths in metres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TubeSpec {
    /// Outer diameter (m).
    pub outer_diameter: f64,
    /// Inner (bore) diameter (m); must be smaller than the outer diameter.
    pub inner_diameter: f64,
    /// Length along z (m); the tube spans z ∈ [0, length].
    pub length: f64,
    /// Target element edge length (m); sets the angular, radial and axial divisions.
    pub size: f64,
    /// Element order (Tet4 or Tet10).
    pub order: ElementOrder,
}

/// Parameters of an axis-aligned box [0, lx] × [0, ly] × [0, lz]: lengths in metres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BoxSpec {
    /// Edge length along x (m).
    pub lx: f64,
    /// Edge length along y (m).
    pub ly: f64,
    /// Edge length along z (m).
    pub lz: f64,
    /// Target element edge length (m).
    pub size: f64,
    /// Element order (Tet4 or Tet10).
    pub order: ElementOrder,
}

/// Divisions of a generated tube: `n_theta` sectors (a multiple of 4), `n_radial` layers
/// through the wall and `n_axial` layers along z.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TubeDivisions {
    /// Number of angular sectors (multiple of 4, at least 4).
    pub n_theta: usize,
    /// Number of radial divisions through the wall (at least 1).
    pub n_radial: usize,
    /// Number of axial divisions (at least 2).
    pub n_axial: usize,
}

fn positive(name: &str, v: f64) -> Result<(), MeshError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(MeshError::InvalidParameter {
            name: name.into(),
            reason: format!("must be a positive finite length in metres, got {v}"),
        })
    }
}

/// Number of divisions of `len` for target size `size`, at least `min`, or an error naming
/// `size` when absurdly many.
fn divisions(len: f64, size: f64, min: usize) -> Result<usize, MeshError> {
    let n = (len / size).ceil();
    // NaN (from an infinite length over an infinite size) counts as too many.
    if n.is_nan() || n > MAX_ELEMENTS as f64 {
        return Err(too_many(n));
    }
    Ok((n as usize).max(min))
}

fn too_many(n: f64) -> MeshError {
    MeshError::InvalidParameter {
        name: "size".into(),
        reason: format!(
            "would give about {n:.3e} elements (limit {MAX_ELEMENTS}); is the size in metres?"
        ),
    }
}

/// The divisions [`tube`] uses for `spec` (after validating it).
pub fn tube_divisions(spec: &TubeSpec) -> Result<TubeDivisions, MeshError> {
    positive("outer_diameter", spec.outer_diameter)?;
    positive("inner_diameter", spec.inner_diameter)?;
    positive("length", spec.length)?;
    positive("size", spec.size)?;
    if spec.inner_diameter >= spec.outer_diameter {
        return Err(MeshError::InvalidParameter {
            name: "inner_diameter".into(),
            reason: format!(
                "must be smaller than outer_diameter ({} m), got {} m",
                spec.outer_diameter, spec.inner_diameter
            ),
        });
    }
    let n_theta = divisions(PI * spec.outer_diameter, spec.size, 4)?.div_ceil(4) * 4;
    let wall = 0.5 * (spec.outer_diameter - spec.inner_diameter);
    let n_radial = divisions(wall, spec.size, 1)?;
    let n_axial = divisions(spec.length, spec.size, 2)?;
    let n_el = 6.0 * n_theta as f64 * n_radial as f64 * n_axial as f64;
    if n_el > MAX_ELEMENTS as f64 {
        return Err(too_many(n_el));
    }
    Ok(TubeDivisions {
        n_theta,
        n_radial,
        n_axial,
    })
}

/// `a + (b - a) k / n`, exactly `b` at `k == n` (so boundary nodes sit exactly on their faces).
fn lerp(a: f64, b: f64, k: usize, n: usize) -> f64 {
    if k == n {
        b
    } else {
        a + (b - a) * (k as f64 / n as f64)
    }
}

/// Hollow circular cylinder along z, centred on x = y = 0, z ∈ [0, length] (m).
///
/// Structured annular-sector mesh: `n_theta = ceil(π·OD/size)` rounded up to a multiple of 4,
/// `ceil(wall/size)` (≥ 1) radial and `ceil(length/size)` (≥ 2) axial divisions, each cell split
/// into six tetrahedra identically in every sector (exact C_n symmetry). Sets: face + node sets
/// `bore` (r = ID/2), `outer` (r = OD/2), `ends` (z = 0 and z = length), node set `volume`
/// (all nodes) and element set `volume` (all elements). Faces point out of the body.
pub fn tube(spec: &TubeSpec) -> Result<TetMesh, MeshError> {
    let d = tube_divisions(spec)?;
    let (ri, ro, len) = (
        0.5 * spec.inner_diameter,
        0.5 * spec.outer_diameter,
        spec.length,
    );
    let (nr, nt, nz) = (d.n_radial, d.n_theta, d.n_axial);
    let grid = Grid {
        n: [nr, nt, nz],
        periodic_1: true,
    };
    // Doubled indices: vertex i ↔ 2i, midside nodes at odd indices, so the parametric midpoint
    // of every edge is again a grid point.
    let coord = |p: [usize; 3]| {
        let r = lerp(ri, ro, p[0], 2 * nr);
        let theta = 2.0 * PI * (p[1] as f64) / (2 * nt) as f64;
        let z = lerp(0.0, len, p[2], 2 * nz);
        [r * theta.cos(), r * theta.sin(), z]
    };
    let classify = |f: &[[usize; 3]; 3]| {
        if f.iter().all(|p| p[0] == 0) {
            Some("bore")
        } else if f.iter().all(|p| p[0] == 2 * nr) {
            Some("outer")
        } else if f.iter().all(|p| p[2] == 0) || f.iter().all(|p| p[2] == 2 * nz) {
            Some("ends")
        } else {
            None
        }
    };
    grid.build(
        spec.order,
        coord,
        |_| true,
        classify,
        &["bore", "outer", "ends"],
    )
}

/// Axis-aligned box [0, lx] × [0, ly] × [0, lz] (m), `ceil(l/size)` (≥ 1) divisions per edge,
/// each cell split into six tetrahedra. Sets: face + node sets `xmin`, `xmax`, `ymin`, `ymax`,
/// `zmin`, `zmax`, node set `volume` (all nodes), element set `volume` (all elements).
pub fn box_mesh(spec: &BoxSpec) -> Result<TetMesh, MeshError> {
    box_grid(spec, None)
}

/// A box (see [`BoxSpec`]) with an axis-aligned box-shaped cavity removed, e.g. a palm with
/// room for the metacarpals; all in metres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BoxCavitySpec {
    /// The outer box.
    pub outer: BoxSpec,
    /// Minimum corner of the cavity (m); each coordinate in [0, l).
    pub cavity_min: [f64; 3],
    /// Maximum corner of the cavity (m); each coordinate in (min, l].
    pub cavity_max: [f64; 3],
}

/// [`box_mesh`] with the cavity of `spec` removed. The grid lines pass through the cavity's
/// planes (each of the up to three segments per axis divided by `ceil(segment/size)`), so the
/// cavity walls are meshed exactly. A cavity touching the outer boundary opens through it.
/// Sets: those of [`box_mesh`] (with holes where the cavity opens) plus the face + node set
/// `cavity` (the cavity walls inside the box).
pub fn box_with_cavity(spec: &BoxCavitySpec) -> Result<TetMesh, MeshError> {
    box_grid(&spec.outer, Some((spec.cavity_min, spec.cavity_max)))
}

fn box_grid(spec: &BoxSpec, cavity: Option<([f64; 3], [f64; 3])>) -> Result<TetMesh, MeshError> {
    positive("lx", spec.lx)?;
    positive("ly", spec.ly)?;
    positive("lz", spec.lz)?;
    positive("size", spec.size)?;
    let l = [spec.lx, spec.ly, spec.lz];
    // Grid line coordinates per axis, exact at the box and cavity planes.
    let mut lines: [Vec<f64>; 3] = Default::default();
    let mut cavity_cells = [(0usize, 0usize); 3];
    for a in 0..3 {
        let mut breaks = vec![0.0];
        if let Some((lo, hi)) = cavity {
            let axis = ["x", "y", "z"][a];
            let ok = lo[a].is_finite()
                && hi[a].is_finite()
                && lo[a] >= 0.0
                && lo[a] < hi[a]
                && hi[a] <= l[a];
            if !ok {
                return Err(MeshError::InvalidParameter {
                    name: format!("cavity_min/cavity_max ({axis})"),
                    reason: format!(
                        "need 0 <= min < max <= {} m, got min {} m, max {} m",
                        l[a], lo[a], hi[a]
                    ),
                });
            }
            breaks.extend([lo[a], hi[a]]);
        }
        breaks.push(l[a]);
        breaks.dedup();
        let mut xs = vec![0.0];
        for w in breaks.windows(2) {
            if let Some((lo, hi)) = cavity {
                if w[0] == lo[a] {
                    cavity_cells[a].0 = xs.len() - 1;
                }
                if w[1] == hi[a] {
                    cavity_cells[a].1 = xs.len() - 1 + divisions(w[1] - w[0], spec.size, 1)?;
                }
            }
            let n = divisions(w[1] - w[0], spec.size, 1)?;
            if n > MAX_ELEMENTS {
                return Err(too_many(n as f64));
            }
            xs.extend((1..=n).map(|k| lerp(w[0], w[1], k, n)));
        }
        lines[a] = xs;
    }
    let n = [lines[0].len() - 1, lines[1].len() - 1, lines[2].len() - 1];
    let n_el = 6.0 * n.iter().map(|&k| k as f64).product::<f64>();
    if n_el > MAX_ELEMENTS as f64 {
        return Err(too_many(n_el));
    }
    if cavity.is_some() && (0..3).all(|a| cavity_cells[a] == (0, n[a])) {
        return Err(MeshError::InvalidParameter {
            name: "cavity_min/cavity_max".into(),
            reason: "the cavity fills the whole box".into(),
        });
    }
    let grid = Grid {
        n,
        periodic_1: false,
    };
    let coord = |p: [usize; 3]| {
        std::array::from_fn(|a| {
            let i = p[a] / 2;
            if p[a].is_multiple_of(2) {
                lines[a][i]
            } else {
                0.5 * (lines[a][i] + lines[a][i + 1])
            }
        })
    };
    let keep = |c: [usize; 3]| {
        cavity.is_none() || !(0..3).all(|a| c[a] >= cavity_cells[a].0 && c[a] < cavity_cells[a].1)
    };
    let classify = |f: &[[usize; 3]; 3]| {
        const NAMES: [[&str; 2]; 3] = [["xmin", "xmax"], ["ymin", "ymax"], ["zmin", "zmax"]];
        for a in 0..3 {
            if f.iter().all(|p| p[a] == 0) {
                return Some(NAMES[a][0]);
            }
            if f.iter().all(|p| p[a] == 2 * n[a]) {
                return Some(NAMES[a][1]);
            }
        }
        // Any other boundary face is a cavity wall.
        Some("cavity")
    };
    let mut names = vec!["xmin", "xmax", "ymin", "ymax", "zmin", "zmax"];
    if cavity.is_some() {
        names.push("cavity");
    }
    grid.build(spec.order, coord, keep, classify, &names)
}

/// A structured grid of `n[0] × n[1] × n[2]` cells in parameter space, optionally periodic in
/// direction 1 (the angle of the tube).
struct Grid {
    n: [usize; 3],
    periodic_1: bool,
}

/// The six permutations of the axes with their parity; each gives one Kuhn tetrahedron
/// 0 → e_p0 → e_p0 + e_p1 → (1,1,1) of the unit cell.
const PERMUTATIONS: [([usize; 3], bool); 6] = [
    ([0, 1, 2], true),
    ([1, 2, 0], true),
    ([2, 0, 1], true),
    ([0, 2, 1], false),
    ([2, 1, 0], false),
    ([1, 0, 2], false),
];

impl Grid {
    /// Size of the doubled-index node grid in each direction.
    fn dims(&self) -> [usize; 3] {
        [
            2 * self.n[0] + 1,
            if self.periodic_1 {
                2 * self.n[1]
            } else {
                2 * self.n[1] + 1
            },
            2 * self.n[2] + 1,
        ]
    }

    fn wrap(&self, mut p: [usize; 3]) -> [usize; 3] {
        if self.periodic_1 {
            p[1] %= 2 * self.n[1];
        }
        p
    }

    /// Builds the mesh. `coord` maps a doubled grid index to physical coordinates; the map
    /// must preserve orientation (positive Jacobian). `classify` names the boundary face with
    /// the given doubled vertex indices; `face_set_names` lists every name it can return.
    /// Only the cells for which `keep` (cell index) is true are meshed.
    fn build(
        &self,
        order: ElementOrder,
        coord: impl Fn([usize; 3]) -> [f64; 3],
        keep: impl Fn([usize; 3]) -> bool,
        classify: impl Fn(&[[usize; 3]; 3]) -> Option<&'static str>,
        face_set_names: &[&str],
    ) -> Result<TetMesh, MeshError> {
        let dims = self.dims();
        let lin = |p: [usize; 3]| (p[2] * dims[1] + p[1]) * dims[0] + p[0];
        let n_cells = self.n.iter().product::<usize>();
        let npe = order.nodes_per_element();
        // Connectivity first in grid indices, then compacted to the nodes actually used.
        let mut conn_grid: Vec<usize> = Vec::with_capacity(6 * n_cells * npe);
        for k in 0..self.n[2] {
            for j in 0..self.n[1] {
                for i in 0..self.n[0] {
                    if !keep([i, j, k]) {
                        continue;
                    }
                    let c = [2 * i, 2 * j, 2 * k];
                    for (perm, even) in PERMUTATIONS {
                        let mut v = [c; 4];
                        v[1][perm[0]] += 2;
                        v[2] = v[1];
                        v[2][perm[1]] += 2;
                        v[3] = [c[0] + 2, c[1] + 2, c[2] + 2];
                        // An odd permutation gives a negatively oriented Kuhn tetrahedron.
                        if !even {
                            v.swap(1, 2);
                        }
                        for p in v {
                            conn_grid.push(lin(self.wrap(p)));
                        }
                        if order == ElementOrder::Tet10 {
                            for [a, b] in super::TET10_EDGES {
                                let m = std::array::from_fn(|x| (v[a][x] + v[b][x]) / 2);
                                conn_grid.push(lin(self.wrap(m)));
                            }
                        }
                    }
                }
            }
        }
        let n_grid = dims.iter().product::<usize>();
        let mut index = vec![usize::MAX; n_grid];
        for &g in &conn_grid {
            index[g] = 0;
        }
        let mut grid_of_node: Vec<[usize; 3]> = Vec::new();
        let mut nodes = Vec::new();
        for (g, slot) in index.iter_mut().enumerate() {
            if *slot == usize::MAX {
                continue;
            }
            *slot = nodes.len();
            let p = [
                g % dims[0],
                (g / dims[0]) % dims[1],
                g / (dims[0] * dims[1]),
            ];
            grid_of_node.push(p);
            nodes.push(coord(p));
        }
        let elements = conn_grid.iter().map(|&g| index[g]).collect();
        let mut mesh = TetMesh::new(nodes, order, elements)?;
        super::quality::check_orientation(&mesh)?;

        let mut faces: std::collections::BTreeMap<&str, Vec<usize>> =
            face_set_names.iter().map(|&n| (n, Vec::new())).collect();
        for (e, f) in mesh.boundary_faces() {
            let fnodes = mesh.face_nodes(e, f);
            let g = [
                grid_of_node[fnodes[0]],
                grid_of_node[fnodes[1]],
                grid_of_node[fnodes[2]],
            ];
            if let Some(name) = classify(&g) {
                faces.entry(name).or_default().extend(fnodes);
            }
        }
        for (name, f) in faces {
            mesh.insert_face_set(name, f);
        }
        let n_nodes = mesh.n_nodes();
        let n_el = mesh.n_elements();
        mesh.insert_node_set("volume", (0..n_nodes).collect());
        mesh.element_sets
            .insert("volume".to_string(), (0..n_el).collect());
        Ok(mesh)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(order: ElementOrder) -> TubeSpec {
        TubeSpec {
            outer_diameter: 0.018,
            inner_diameter: 0.008,
            length: 0.025,
            size: 0.004,
            order,
        }
    }

    #[test]
    fn divisions_follow_size() {
        let d = tube_divisions(&spec(ElementOrder::Tet4)).unwrap();
        // π·18/4 = 14.1 → 15 → 16 sectors; wall 5/4 → 2; length 25/4 → 7.
        assert_eq!(
            d,
            TubeDivisions {
                n_theta: 16,
                n_radial: 2,
                n_axial: 7
            }
        );
    }

    #[test]
    fn tube_counts() {
        let m = tube(&spec(ElementOrder::Tet4)).unwrap();
        assert_eq!(m.n_elements(), 6 * 16 * 2 * 7);
        assert_eq!(m.n_nodes(), 16 * 3 * 8);
        let m2 = tube(&spec(ElementOrder::Tet10)).unwrap();
        assert_eq!(m2.n_elements(), 6 * 16 * 2 * 7);
        // Every face set of a closed surface: each face lies in exactly one set.
        let nf: usize = m2.face_sets.values().map(|f| f.len() / 6).sum();
        assert_eq!(nf, m2.boundary_faces().len());
    }

    #[test]
    fn bad_parameters_are_named() {
        let mut s = spec(ElementOrder::Tet4);
        s.inner_diameter = 0.02;
        let e = tube(&s).unwrap_err().to_string();
        assert!(e.contains("inner_diameter"), "{e}");
        s = spec(ElementOrder::Tet4);
        s.size = 1e-7;
        let e = tube(&s).unwrap_err().to_string();
        assert!(e.contains("size"), "{e}");
        s = spec(ElementOrder::Tet4);
        s.length = f64::NAN;
        assert!(tube(&s).unwrap_err().to_string().contains("length"));
        let b = BoxSpec {
            lx: -1.0,
            ly: 1.0,
            lz: 1.0,
            size: 0.5,
            order: ElementOrder::Tet4,
        };
        assert!(box_mesh(&b).unwrap_err().to_string().contains("lx"));
    }
}
