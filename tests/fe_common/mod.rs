//! Small structured test meshes for the FE tests (the crate's generators are not used here,
//! so these tests stand on their own).
// Index loops mirror the tensor notation (a, b: nodes; i, j: components).
#![allow(clippy::needless_range_loop)]
#![allow(dead_code)]

use faer::sparse::{SparseColMat, Triplet};
use modalflex::fe::element::{
    BlockMatrix, ElementRules, Shape, Tet4, Tet10, element_mass, element_stiffness,
};
use modalflex::fe::{DofMap, FeError, Material, StiffnessMass};
use modalflex::mesh::{ElementOrder, TET10_EDGES, TetMesh, tet_volume};
use std::collections::HashMap;

/// Unit cube [0, 1]³ split into n³ sub-cubes, each into 6 Kuhn tetrahedra sharing the
/// sub-cube's main diagonal (conforming across sub-cubes). Tet10 midside nodes are placed at
/// the edge midpoints and then moved by `curve(x)` (curved isoparametric elements).
///
/// Node sets: `x0` (x = 0), `x1` (x = 1), `boundary` (all faces), `interior`.
pub fn cube(n: usize, order: ElementOrder, curve: impl Fn([f64; 3]) -> [f64; 3]) -> TetMesh {
    let h = 1.0 / n as f64;
    let id = |i: usize, j: usize, k: usize| i + (n + 1) * (j + (n + 1) * k);
    let mut nodes = Vec::new();
    for k in 0..=n {
        for j in 0..=n {
            for i in 0..=n {
                nodes.push([i as f64 * h, j as f64 * h, k as f64 * h]);
            }
        }
    }
    let perms = [
        [0, 1, 2],
        [0, 2, 1],
        [1, 0, 2],
        [1, 2, 0],
        [2, 0, 1],
        [2, 1, 0],
    ];
    let mut tets: Vec<[usize; 4]> = Vec::new();
    for k in 0..n {
        for j in 0..n {
            for i in 0..n {
                for p in perms {
                    let mut c = [i, j, k];
                    let mut t = [id(c[0], c[1], c[2]), 0, 0, 0];
                    for s in 0..3 {
                        c[p[s]] += 1;
                        t[s + 1] = id(c[0], c[1], c[2]);
                    }
                    if tet_volume(nodes[t[0]], nodes[t[1]], nodes[t[2]], nodes[t[3]]) < 0.0 {
                        t.swap(1, 2);
                    }
                    tets.push(t);
                }
            }
        }
    }
    let n_vertices = nodes.len();
    let mut elements = Vec::new();
    match order {
        ElementOrder::Tet4 => {
            for t in &tets {
                elements.extend_from_slice(t);
            }
        }
        ElementOrder::Tet10 => {
            let mut edge: HashMap<(usize, usize), usize> = HashMap::new();
            for t in &tets {
                elements.extend_from_slice(t);
                for [p, q] in TET10_EDGES {
                    let key = (t[p].min(t[q]), t[p].max(t[q]));
                    let m = *edge.entry(key).or_insert_with(|| {
                        let (a, b) = (nodes[t[p]], nodes[t[q]]);
                        nodes.push([
                            0.5 * (a[0] + b[0]),
                            0.5 * (a[1] + b[1]),
                            0.5 * (a[2] + b[2]),
                        ]);
                        nodes.len() - 1
                    });
                    elements.push(m);
                }
            }
            for x in nodes.iter_mut().skip(n_vertices) {
                let d = curve(*x);
                for c in 0..3 {
                    x[c] += d[c];
                }
            }
        }
    }
    let mut mesh = TetMesh::new(nodes, order, elements).unwrap();
    let on = |x: f64, v: f64| (x - v).abs() < 1e-12;
    let sel = |mesh: &TetMesh, f: &dyn Fn([f64; 3]) -> bool| -> Vec<usize> {
        (0..mesh.n_nodes())
            .filter(|&i| f(mesh.nodes()[i]))
            .collect()
    };
    let x0 = sel(&mesh, &|x| on(x[0], 0.0));
    let x1 = sel(&mesh, &|x| on(x[0], 1.0));
    let bnd = sel(&mesh, &|x| x.iter().any(|&c| on(c, 0.0) || on(c, 1.0)));
    let int: Vec<usize> = (0..mesh.n_nodes())
        .filter(|i| bnd.binary_search(i).is_err())
        .collect();
    mesh.insert_node_set("x0", x0);
    mesh.insert_node_set("x1", x1);
    mesh.insert_node_set("boundary", bnd);
    mesh.insert_node_set("interior", int);
    mesh
}

/// No curving.
pub fn straight(_: [f64; 3]) -> [f64; 3] {
    [0.0; 3]
}

/// A smooth displacement that vanishes on the cube's boundary (so boundary faces stay flat),
/// of amplitude `amp` (m) in the interior.
pub fn interior_curve(amp: f64) -> impl Fn([f64; 3]) -> [f64; 3] {
    move |x: [f64; 3]| {
        let pi = std::f64::consts::PI;
        let s = (pi * x[0]).sin() * (pi * x[1]).sin() * (pi * x[2]).sin();
        [amp * s, -0.7 * amp * s, 0.5 * amp * s]
    }
}

/// A smooth displacement that also moves boundary midside nodes (curved outer surface).
pub fn bulge(amp: f64) -> impl Fn([f64; 3]) -> [f64; 3] {
    move |x: [f64; 3]| {
        let pi = std::f64::consts::PI;
        [
            amp * (pi * x[1]).sin() * (pi * x[2]).cos(),
            amp * (2.0 * pi * x[2]).sin() * x[0],
            amp * (pi * x[0]).cos() * (pi * x[1]).sin(),
        ]
    }
}

/// Boundary faces of a cube mesh (faces appearing in exactly one element), each as its node
/// list: 3 vertices (Tet4) or 3 vertices + 3 midside nodes (Tet10, edges 01, 12, 20 of the
/// face), oriented with outward normal.
pub fn boundary_faces(mesh: &TetMesh) -> Vec<Vec<usize>> {
    // Local faces opposite each vertex, ordered so that (v1-v0)×(v2-v0) points outward for a
    // positively oriented tet.
    let local = [[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]];
    let mut count: HashMap<[usize; 3], (usize, Vec<usize>)> = HashMap::new();
    for (e, conn) in mesh.element_iter().enumerate() {
        let _ = e;
        for f in local {
            let v = [conn[f[0]], conn[f[1]], conn[f[2]]];
            let mut key = v;
            key.sort_unstable();
            let mut nodes = v.to_vec();
            if mesh.order() == ElementOrder::Tet10 {
                for s in 0..3 {
                    let (p, q) = (f[s], f[(s + 1) % 3]);
                    let k = TET10_EDGES
                        .iter()
                        .position(|&[a, b]| (a == p && b == q) || (a == q && b == p))
                        .unwrap();
                    nodes.push(conn[4 + k]);
                }
            }
            let entry = count.entry(key).or_insert((0, nodes));
            entry.0 += 1;
        }
    }
    let mut faces: Vec<Vec<usize>> = count
        .into_values()
        .filter(|(c, _)| *c == 1)
        .map(|(_, f)| f)
        .collect();
    faces.sort();
    faces
}

/// The full nodal vector (3 · n_nodes) of the field `u(x)` evaluated at the nodes.
pub fn nodal(mesh: &TetMesh, u: impl Fn([f64; 3]) -> [f64; 3]) -> Vec<f64> {
    mesh.nodes().iter().flat_map(|&x| u(x)).collect()
}

/// y = A x for a sparse A (both triangles stored).
pub fn spmv(a: &faer::sparse::SparseColMat<usize, f64>, x: &[f64]) -> Vec<f64> {
    let mut y = vec![0.0; a.nrows()];
    for j in 0..a.ncols() {
        for (i, v) in a.symbolic().row_idx_of_col(j).zip(a.val_of_col(j)) {
            y[i] += v * x[j];
        }
    }
    y
}

/// Frobenius norm of the stored values.
pub fn fro(a: &faer::sparse::SparseColMat<usize, f64>) -> f64 {
    a.val().iter().map(|v| v * v).sum::<f64>().sqrt()
}

/// Euclidean norm.
pub fn norm(x: &[f64]) -> f64 {
    x.iter().map(|v| v * v).sum::<f64>().sqrt()
}

/// Slow serial reference assembly (triplets → `SparseColMat::try_new_from_triplets`) with
/// the default rules, for the tests that check `AssemblyPlan::assemble`; it shares no code with the plan
/// (pattern, offsets, colouring), only the element matrices. Same pattern
/// (the zero x–y couplings of M are kept as explicit entries), values equal up to the
/// summation order.
pub fn assemble_reference_triplets(
    mesh: &TetMesh,
    material: &Material,
    dofmap: &DofMap,
) -> Result<StiffnessMass, FeError> {
    fn run<S: Shape<N>, const N: usize>(
        mesh: &TetMesh,
        material: &Material,
        dofmap: &DofMap,
    ) -> Result<StiffnessMass, FeError> {
        let rules = ElementRules::default_for(mesh.order());
        let (lambda, mu) = (material.lame_lambda(), material.shear_modulus());
        let mut kt = Vec::new();
        let mut mt = Vec::new();
        for e in 0..mesh.n_elements() {
            let x = mesh.element_coords::<N>(e);
            let mut k: BlockMatrix<N> = [[[[0.0; 3]; 3]; N]; N];
            let mut m = [[0.0; N]; N];
            element_stiffness::<S, N>(&x, lambda, mu, &rules.stiffness, e, &mut k)?;
            element_mass::<S, N>(&x, material.density, &rules.mass, e, &mut m)?;
            let conn = mesh.element(e);
            for a in 0..N {
                for b in 0..N {
                    for i in 0..3 {
                        for j in 0..3 {
                            if let (Some(r), Some(c)) =
                                (dofmap.free_dof(conn[a], i), dofmap.free_dof(conn[b], j))
                            {
                                kt.push(Triplet::new(r, c, k[a][b][i][j]));
                                mt.push(Triplet::new(r, c, if i == j { m[a][b] } else { 0.0 }));
                            }
                        }
                    }
                }
            }
        }
        let n = dofmap.n_free();
        let err = |e: faer::sparse::CreationError| FeError::Sparse(format!("{e:?}"));
        Ok((
            SparseColMat::try_new_from_triplets(n, n, &kt).map_err(err)?,
            SparseColMat::try_new_from_triplets(n, n, &mt).map_err(err)?,
        ))
    }
    material.validate()?;
    if dofmap.n_nodes() != mesh.n_nodes() {
        return Err(FeError::DofMapMismatch {
            dofmap_nodes: dofmap.n_nodes(),
            mesh_nodes: mesh.n_nodes(),
        });
    }
    match mesh.order() {
        ElementOrder::Tet4 => run::<Tet4, 4>(mesh, material, dofmap),
        ElementOrder::Tet10 => run::<Tet10, 10>(mesh, material, dofmap),
    }
}
