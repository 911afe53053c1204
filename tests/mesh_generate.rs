//! Generated tube and box meshes: sets, orientation, midside nodes, volume, symmetry, normals.

use modalflex::mesh::generate::{BoxSpec, TubeSpec, box_mesh, tube, tube_divisions};
use modalflex::mesh::quality::{check_midside_nodes, check_orientation, quality};
use modalflex::mesh::{ElementOrder, TET10_EDGES, TetMesh};
use std::collections::{HashMap, HashSet};
use std::f64::consts::PI;

const OD: f64 = 0.018;
const ID: f64 = 0.008;
const L: f64 = 0.025;

fn spec(order: ElementOrder, size: f64) -> TubeSpec {
    TubeSpec {
        outer_diameter: OD,
        inner_diameter: ID,
        length: L,
        size,
        order,
    }
}

fn radius(p: [f64; 3]) -> f64 {
    p[0].hypot(p[1])
}

fn both_orders() -> Vec<TetMesh> {
    vec![
        tube(&spec(ElementOrder::Tet4, 0.003)).unwrap(),
        tube(&spec(ElementOrder::Tet10, 0.003)).unwrap(),
    ]
}

/// Unnormalised outward normal of the straight triangle through the first three face nodes.
fn normal(m: &TetMesh, f: &[usize]) -> [f64; 3] {
    let [a, b, c] = [m.nodes()[f[0]], m.nodes()[f[1]], m.nodes()[f[2]]];
    let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let v = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
    [
        u[1] * v[2] - u[2] * v[1],
        u[2] * v[0] - u[0] * v[2],
        u[0] * v[1] - u[1] * v[0],
    ]
}

/// Smallest det J / (6 × vertex volume) of the Tet10 map over the vertices, edge midpoints
/// and centroid of every element: positive means no element folds over itself there.
fn min_tet10_jacobian_ratio(m: &TetMesh) -> f64 {
    let mut pts: Vec<[f64; 3]> = vec![[0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let corner = pts.clone();
    for [a, b] in TET10_EDGES {
        pts.push(std::array::from_fn(|i| 0.5 * (corner[a][i] + corner[b][i])));
    }
    pts.push([0.25; 3]);
    let mut worst = f64::INFINITY;
    for (e, conn) in m.element_iter().enumerate() {
        for &[r, s, t] in &pts {
            // Barycentric coordinates L0..L3 and dL/d(r,s,t).
            let l = [1.0 - r - s - t, r, s, t];
            let dl = [
                [-1.0, -1.0, -1.0],
                [1.0, 0.0, 0.0],
                [0.0, 1.0, 0.0],
                [0.0, 0.0, 1.0],
            ];
            let mut dn = [[0.0; 3]; 10];
            for i in 0..4 {
                for k in 0..3 {
                    dn[i][k] = (4.0 * l[i] - 1.0) * dl[i][k];
                }
            }
            for (q, [a, b]) in TET10_EDGES.iter().enumerate() {
                for k in 0..3 {
                    dn[4 + q][k] = 4.0 * (l[*a] * dl[*b][k] + l[*b] * dl[*a][k]);
                }
            }
            let mut j = [[0.0; 3]; 3];
            for (i, &node) in conn.iter().enumerate() {
                for (row, x) in j.iter_mut().zip(m.nodes()[node]) {
                    for k in 0..3 {
                        row[k] += x * dn[i][k];
                    }
                }
            }
            let det = j[0][0] * (j[1][1] * j[2][2] - j[1][2] * j[2][1])
                - j[0][1] * (j[1][0] * j[2][2] - j[1][2] * j[2][0])
                + j[0][2] * (j[1][0] * j[2][1] - j[1][1] * j[2][0]);
            worst = worst.min(det / (6.0 * m.vertex_volume(e)));
        }
    }
    worst
}

fn centroid(m: &TetMesh, f: &[usize]) -> [f64; 3] {
    std::array::from_fn(|a| (0..3).map(|i| m.nodes()[f[i]][a]).sum::<f64>() / 3.0)
}

#[test]
fn tube_sets_hold_exactly_the_surface_nodes() {
    for m in both_orders() {
        let set = |n: &str| {
            m.node_set(n)
                .unwrap()
                .iter()
                .copied()
                .collect::<HashSet<_>>()
        };
        let (bore, outer, ends) = (set("bore"), set("outer"), set("ends"));
        for (i, &p) in m.nodes().iter().enumerate() {
            let r = radius(p);
            assert_eq!(
                bore.contains(&i),
                (r - ID / 2.0).abs() < 1e-12,
                "node {i} r={r}"
            );
            assert_eq!(
                outer.contains(&i),
                (r - OD / 2.0).abs() < 1e-12,
                "node {i} r={r}"
            );
            assert_eq!(
                ends.contains(&i),
                p[2] == 0.0 || p[2] == L,
                "node {i} z={}",
                p[2]
            );
            assert!(r > ID / 2.0 - 1e-12 && r < OD / 2.0 + 1e-12);
        }
        assert!(!bore.is_empty() && !outer.is_empty() && !ends.is_empty());
        assert_eq!(
            m.node_sets()["volume"],
            (0..m.n_nodes()).collect::<Vec<_>>()
        );
        assert_eq!(
            m.element_sets()["volume"],
            (0..m.n_elements()).collect::<Vec<_>>()
        );
        // The face sets tile the whole boundary, each face once.
        let npf = m.order().nodes_per_face();
        let n_faces: usize = m.face_sets().values().map(|f| f.len() / npf).sum();
        assert_eq!(n_faces, m.boundary_faces().len());
        let d = tube_divisions(&spec(m.order(), 0.003)).unwrap();
        assert_eq!(m.face_sets()["bore"].len() / npf, 2 * d.n_theta * d.n_axial);
        assert_eq!(
            m.face_sets()["ends"].len() / npf,
            2 * 2 * d.n_theta * d.n_radial
        );
    }
}

#[test]
fn tube_elements_are_positive_and_midside_nodes_sit_on_edges_and_cylinders() {
    for m in both_orders() {
        check_orientation(&m).unwrap();
        for e in 0..m.n_elements() {
            assert!(m.vertex_volume(e) > 0.0, "element {e}");
        }
        check_midside_nodes(&m, 0.25).unwrap();
    }
    let m = tube(&spec(ElementOrder::Tet10, 0.003)).unwrap();
    let n = tube_divisions(&spec(ElementOrder::Tet10, 0.003))
        .unwrap()
        .n_theta as f64;
    let mut n_arcs = 0;
    for conn in m.element_iter() {
        for (k, [a, b]) in TET10_EDGES.iter().enumerate() {
            let (pa, pb, pm) = (
                m.nodes()[conn[*a]],
                m.nodes()[conn[*b]],
                m.nodes()[conn[4 + k]],
            );
            let dist = |p: [f64; 3], q: [f64; 3]| {
                (0..3).map(|i| (p[i] - q[i]).powi(2)).sum::<f64>().sqrt()
            };
            let mid = std::array::from_fn(|i| 0.5 * (pa[i] + pb[i]));
            let d = dist(pm, mid);
            // Parametric midpoints curve the edges that cross a sector, but only mildly.
            assert!(d < 0.1 * dist(pa, pb), "edge deviation {d}");
            // Midside node z is the mean of the vertex z (straight along the axis).
            assert!((pm[2] - mid[2]).abs() < 1e-15);
            // An edge along one circle (same r and z) is an arc of one sector: its midside
            // node sits on the circle, off the chord by the sagitta r (1 - cos(π/n)).
            let (ra, rb) = (radius(pa), radius(pb));
            if (ra - rb).abs() < 1e-15 && pa[2] == pb[2] {
                n_arcs += 1;
                assert!((radius(pm) - ra).abs() < 1e-15);
                let sagitta = ra * (1.0 - (PI / n).cos());
                assert!((d - sagitta).abs() < 1e-12 * ra, "{d} vs {sagitta}");
            }
        }
    }
    assert!(n_arcs > 0);
    assert!(min_tet10_jacobian_ratio(&m) > 0.5);
    // Midside nodes of boundary faces lie exactly on their cylinder.
    for (name, r0) in [("bore", ID / 2.0), ("outer", OD / 2.0)] {
        for f in m.face_sets()[name].chunks_exact(6) {
            for &n in f {
                assert!((radius(m.nodes()[n]) - r0).abs() < 1e-15, "{name} node {n}");
            }
        }
    }
}

#[test]
fn tube_vertex_volume_is_that_of_the_inscribed_polygonal_tube() {
    for order in [ElementOrder::Tet4, ElementOrder::Tet10] {
        let s = spec(order, 0.002);
        let m = tube(&s).unwrap();
        let n = tube_divisions(&s).unwrap().n_theta as f64;
        let v: f64 = (0..m.n_elements()).map(|e| m.vertex_volume(e)).sum();
        // Straight faces between vertices on the circles: the region is exactly the outer
        // polygonal prism minus the inner one, each polygon inscribed (area n/2 r² sin(2π/n)).
        let polygon =
            0.5 * n * (2.0 * PI / n).sin() * ((OD / 2.0).powi(2) - (ID / 2.0).powi(2)) * L;
        let exact = PI / 4.0 * (OD * OD - ID * ID) * L;
        assert!((v - polygon).abs() < 1e-12 * polygon, "{v} vs {polygon}");
        assert!(v < exact && v > 0.99 * exact);
        let q = quality(&m).unwrap();
        assert!((q.volume - v).abs() < 1e-12 * v);
        assert!(
            q.worst_aspect_ratio >= 1.0 && q.worst_aspect_ratio < 4.0,
            "{q}"
        );
    }
}

#[test]
fn tube_has_exact_rotational_symmetry() {
    for m in both_orders() {
        let n = tube_divisions(&spec(m.order(), 0.003)).unwrap().n_theta;
        let key = |p: [f64; 3]| {
            [
                (p[0] * 1e9).round() as i64,
                (p[1] * 1e9).round() as i64,
                (p[2] * 1e9).round() as i64,
            ]
        };
        let lookup: HashMap<[i64; 3], usize> = m
            .nodes()
            .iter()
            .enumerate()
            .map(|(i, &p)| (key(p), i))
            .collect();
        assert_eq!(lookup.len(), m.n_nodes(), "distinct nodes");
        let (s, c) = (2.0 * PI / n as f64).sin_cos();
        let image: Vec<usize> = m
            .nodes()
            .iter()
            .map(|p| {
                let q = [c * p[0] - s * p[1], s * p[0] + c * p[1], p[2]];
                let j = *lookup.get(&key(q)).expect("rotated node is a node");
                let d = (0..3)
                    .map(|a| (m.nodes()[j][a] - q[a]).abs())
                    .fold(0.0, f64::max);
                assert!(d < 1e-15, "rotated node off by {d}");
                j
            })
            .collect();
        // The rotation maps every element onto an element with the same local node order.
        let elements: HashSet<Vec<usize>> = m.element_iter().map(|c| c.to_vec()).collect();
        for conn in m.element_iter() {
            let rotated: Vec<usize> = conn.iter().map(|&k| image[k]).collect();
            assert!(elements.contains(&rotated));
        }
        for name in ["bore", "outer", "ends"] {
            let set: HashSet<usize> = m.node_sets()[name].iter().copied().collect();
            assert!(set.iter().all(|k| set.contains(&image[*k])), "{name}");
        }
    }
}

#[test]
fn tube_face_normals_point_out_of_the_body() {
    for m in both_orders() {
        let npf = m.order().nodes_per_face();
        for (name, sign) in [("bore", -1.0), ("outer", 1.0)] {
            for f in m.face_sets()[name].chunks_exact(npf) {
                let (nv, c) = (normal(&m, f), centroid(&m, f));
                let radial = (nv[0] * c[0] + nv[1] * c[1]) / radius(c);
                let len = (nv[0].powi(2) + nv[1].powi(2) + nv[2].powi(2)).sqrt();
                assert!(sign * radial > 0.9 * len, "{name} face {f:?}");
            }
        }
        for f in m.face_sets()["ends"].chunks_exact(npf) {
            let (nv, c) = (normal(&m, f), centroid(&m, f));
            let want = if c[2] == 0.0 { -1.0 } else { 1.0 };
            assert!(want * nv[2] > 0.0 && nv[0].abs() + nv[1].abs() < 1e-20);
        }
    }
}

#[test]
fn box_faces_volume_and_midside_nodes_are_exact() {
    for order in [ElementOrder::Tet4, ElementOrder::Tet10] {
        let (lx, ly, lz) = (0.08, 0.05, 0.02);
        let m = box_mesh(&BoxSpec {
            lx,
            ly,
            lz,
            size: 0.011,
            order,
        })
        .unwrap();
        check_orientation(&m).unwrap();
        check_midside_nodes(&m, 1e-12).unwrap();
        let v: f64 = (0..m.n_elements()).map(|e| m.vertex_volume(e)).sum();
        assert!((v - lx * ly * lz).abs() < 1e-13 * lx * ly * lz, "{v}");
        let npf = order.nodes_per_face();
        let l = [lx, ly, lz];
        let mut n_faces = 0;
        for (axis, names) in [["xmin", "xmax"], ["ymin", "ymax"], ["zmin", "zmax"]]
            .iter()
            .enumerate()
        {
            for (side, name) in names.iter().enumerate() {
                let plane = if side == 0 { 0.0 } else { l[axis] };
                let mut area = 0.0;
                for f in m.face_sets()[*name].chunks_exact(npf) {
                    assert!(f.iter().all(|&n| m.nodes()[n][axis] == plane), "{name}");
                    let nv = normal(&m, f);
                    let outward = if side == 0 { -nv[axis] } else { nv[axis] };
                    assert!(outward > 0.0, "{name} face normal");
                    area += 0.5 * outward;
                    n_faces += 1;
                }
                let want = l[(axis + 1) % 3] * l[(axis + 2) % 3];
                assert!((area - want).abs() < 1e-13 * want, "{name} area {area}");
                for (i, p) in m.nodes().iter().enumerate() {
                    let on = p[axis] == plane;
                    assert_eq!(
                        on,
                        m.node_sets()[*name].binary_search(&i).is_ok(),
                        "{name} {i}"
                    );
                }
            }
        }
        assert_eq!(n_faces, m.boundary_faces().len());
    }
}

#[test]
fn invalid_tube_parameters_name_the_parameter() {
    let cases = [
        (
            TubeSpec {
                inner_diameter: 0.0,
                ..spec(ElementOrder::Tet4, 0.002)
            },
            "inner_diameter",
        ),
        (
            TubeSpec {
                outer_diameter: f64::INFINITY,
                ..spec(ElementOrder::Tet4, 0.002)
            },
            "outer_diameter",
        ),
        (
            TubeSpec {
                inner_diameter: OD,
                ..spec(ElementOrder::Tet4, 0.002)
            },
            "inner_diameter",
        ),
        (
            TubeSpec {
                length: -1.0,
                ..spec(ElementOrder::Tet4, 0.002)
            },
            "length",
        ),
        (
            TubeSpec {
                size: 0.0,
                ..spec(ElementOrder::Tet4, 0.002)
            },
            "size",
        ),
        (
            TubeSpec {
                size: 1e-6,
                ..spec(ElementOrder::Tet4, 0.002)
            },
            "size",
        ),
    ];
    for (s, name) in cases {
        let e = tube(&s).unwrap_err().to_string();
        assert!(e.contains(&format!("`{name}`")), "{e}");
    }
}

#[test]
fn box_with_cavity_has_exact_volume_and_cavity_walls() {
    use modalflex::mesh::generate::{BoxCavitySpec, box_with_cavity};
    for order in [ElementOrder::Tet4, ElementOrder::Tet10] {
        let outer = BoxSpec {
            lx: 0.08,
            ly: 0.06,
            lz: 0.03,
            size: 0.01,
            order,
        };
        // Closed cavity, and one that opens through the top (z = lz).
        for (lo, hi) in [
            ([0.02, 0.015, 0.01], [0.055, 0.04, 0.02]),
            ([0.02, 0.015, 0.01], [0.055, 0.04, 0.03]),
        ] {
            let m = box_with_cavity(&BoxCavitySpec {
                outer,
                cavity_min: lo,
                cavity_max: hi,
            })
            .unwrap();
            check_orientation(&m).unwrap();
            check_midside_nodes(&m, 1e-12).unwrap();
            let v: f64 = (0..m.n_elements()).map(|e| m.vertex_volume(e)).sum();
            let want = 0.08 * 0.06 * 0.03 - (0..3).map(|a| hi[a] - lo[a]).product::<f64>();
            assert!((v - want).abs() < 1e-12 * want, "{v} vs {want}");
            let npf = order.nodes_per_face();
            let n_faces: usize = m.face_sets().values().map(|f| f.len() / npf).sum();
            assert_eq!(n_faces, m.boundary_faces().len());
            // Cavity wall faces lie on a cavity plane, inside the cavity's extent, and their
            // normals point into the cavity (out of the body).
            let mut area = 0.0;
            for f in m.face_sets()["cavity"].chunks_exact(npf) {
                let c = centroid(&m, f);
                let nv = normal(&m, f);
                let axis = (0..3)
                    .max_by(|&a, &b| nv[a].abs().total_cmp(&nv[b].abs()))
                    .unwrap();
                let on_lo = f.iter().all(|&n| m.nodes()[n][axis] == lo[axis]);
                let on_hi = f.iter().all(|&n| m.nodes()[n][axis] == hi[axis]);
                assert!(on_lo || on_hi, "cavity face off the cavity planes");
                assert!((0..3).all(|a| c[a] > lo[a] - 1e-12 && c[a] < hi[a] + 1e-12));
                assert!(if on_lo {
                    nv[axis] > 0.0
                } else {
                    nv[axis] < 0.0
                });
                area += 0.5 * nv[axis].abs();
            }
            let d: Vec<f64> = (0..3).map(|a| hi[a] - lo[a]).collect();
            let closed = 2.0 * (d[0] * d[1] + d[1] * d[2] + d[0] * d[2]);
            let want_area = if hi[2] == 0.03 {
                closed - d[0] * d[1]
            } else {
                closed
            };
            assert!(
                (area - want_area).abs() < 1e-12 * want_area,
                "{area} vs {want_area}"
            );
        }
    }
    let bad = BoxCavitySpec {
        outer: BoxSpec {
            lx: 1.0,
            ly: 1.0,
            lz: 1.0,
            size: 0.5,
            order: ElementOrder::Tet4,
        },
        cavity_min: [0.2, 0.2, 0.6],
        cavity_max: [0.8, 0.8, 0.4],
    };
    let e = box_with_cavity(&bad).unwrap_err().to_string();
    assert!(e.contains("cavity") && e.contains("(z)"), "{e}");
}
