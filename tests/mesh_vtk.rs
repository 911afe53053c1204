//! VTU output: counts, cell types, the Gmsh → VTK Tet10 node reorder, data validation.

use modalflex::mesh::generate::{TubeSpec, tube};
use modalflex::mesh::vtk::{PointData, write_vtu};
use modalflex::mesh::{ElementOrder, MeshError, TetMesh};

fn mesh(order: ElementOrder) -> TetMesh {
    tube(&TubeSpec {
        outer_diameter: 0.018,
        inner_diameter: 0.008,
        length: 0.025,
        size: 0.006,
        order,
    })
    .unwrap()
}

/// The whitespace-separated numbers inside the `<DataArray ... Name="name" ...>` element.
fn array(text: &str, name: &str) -> Vec<f64> {
    let tag = format!("Name=\"{name}\"");
    let start = text.find(&tag).unwrap_or_else(|| panic!("no array {name}"));
    let body_start = start + text[start..].find('>').unwrap() + 1;
    let body_end = body_start + text[body_start..].find("</DataArray>").unwrap();
    text[body_start..body_end]
        .split_whitespace()
        .map(|t| t.parse().unwrap())
        .collect()
}

fn attr(text: &str, name: &str) -> usize {
    let key = format!("{name}=\"");
    let s = text.find(&key).unwrap() + key.len();
    text[s..s + text[s..].find('"').unwrap()].parse().unwrap()
}

#[test]
fn tet10_vtu_has_right_counts_types_and_node_order() {
    let m = mesh(ElementOrder::Tet10);
    let n = m.n_nodes();
    let disp: Vec<f64> = m
        .nodes()
        .iter()
        .flat_map(|p| [p[1], -p[0], 0.5 * p[2]])
        .collect();
    let temp: Vec<f64> = (0..n).map(|i| i as f64).collect();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m.vtu");
    let data = [
        PointData::new("mode 1 <x&y>", 3, &disp),
        PointData::new("index", 1, &temp),
    ];
    write_vtu(&m, &data, &path).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(text.starts_with("<?xml"));
    assert!(text.trim_end().ends_with("</VTKFile>"));
    assert_eq!(
        text.matches("<DataArray").count(),
        text.matches("</DataArray>").count()
    );
    assert_eq!(text.matches("<DataArray").count(), 6);
    assert!(text.contains("Name=\"mode 1 &lt;x&amp;y&gt;\""));
    assert_eq!(attr(&text, "NumberOfPoints"), n);
    assert_eq!(attr(&text, "NumberOfCells"), m.n_elements());

    let points = array(&text, "Points");
    assert_eq!(points.len(), 3 * n);
    let flat: Vec<f64> = m.nodes().iter().flatten().copied().collect();
    assert_eq!(points, flat, "coordinates to full precision");
    assert_eq!(array(&text, "mode 1 &lt;x&amp;y&gt;"), disp);
    assert_eq!(array(&text, "index"), temp);

    let conn = array(&text, "connectivity");
    let offsets = array(&text, "offsets");
    let types = array(&text, "types");
    assert_eq!(conn.len(), 10 * m.n_elements());
    assert_eq!(offsets.last().copied(), Some(conn.len() as f64));
    assert!(types.iter().all(|&t| t == 24.0));
    for (e, gmsh) in m.element_iter().enumerate() {
        let vtk: Vec<usize> = conn[10 * e..10 * e + 10]
            .iter()
            .map(|&c| c as usize)
            .collect();
        // VTK: vertices, then edges 01, 12, 20, 03, 13, 23.
        let edges = [[0, 1], [1, 2], [2, 0], [0, 3], [1, 3], [2, 3]];
        assert_eq!(&vtk[..4], &gmsh[..4]);
        for (k, [a, b]) in edges.iter().enumerate() {
            let local = modalflex::mesh::tet10_midside_local(*a, *b).unwrap();
            assert_eq!(vtk[4 + k], gmsh[local], "element {e}, VTK node {}", 4 + k);
        }
        assert_eq!((vtk[8], vtk[9]), (gmsh[9], gmsh[8]));
    }
}

#[test]
fn tet4_vtu_uses_vtk_tetra() {
    let m = mesh(ElementOrder::Tet4);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m.vtu");
    write_vtu(&m, &[], &path).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(!text.contains("<PointData>"));
    let types = array(&text, "types");
    assert_eq!(types.len(), m.n_elements());
    assert!(types.iter().all(|&t| t == 10.0));
    let conn = array(&text, "connectivity");
    assert_eq!(
        conn,
        m.elements().iter().map(|&c| c as f64).collect::<Vec<_>>()
    );
}

#[test]
fn bad_point_data_is_an_error_and_writes_nothing() {
    let m = mesh(ElementOrder::Tet4);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m.vtu");
    let short = vec![0.0; 3 * m.n_nodes() - 1];
    let nan = {
        let mut v = vec![0.0; m.n_nodes()];
        v[5] = f64::NAN;
        v
    };
    let ok = vec![0.0; m.n_nodes()];
    for (d, needle) in [
        (PointData::new("u", 3, &short), "expected 3 components"),
        (PointData::new("t", 1, &nan), "node 5"),
        (PointData::new("z", 0, &ok), "at least one component"),
    ] {
        match write_vtu(&m, &[d], &path) {
            Err(e @ MeshError::InvalidParameter { .. }) => {
                let s = e.to_string();
                assert!(
                    s.contains(&format!("`{}`", d.name)) && s.contains(needle),
                    "{s}"
                );
            }
            other => panic!("expected InvalidParameter, got {other:?}"),
        }
        assert!(!path.exists());
    }
}
