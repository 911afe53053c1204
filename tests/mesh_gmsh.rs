//! Gmsh MSH reading and writing: round trips, the shipped meshes, real-Gmsh files, bad input.

use modalflex::mesh::generate::{BoxSpec, TubeSpec, box_mesh, tube};
use modalflex::mesh::gmsh::{parse_msh, read_msh, write_msh22, write_msh41};
use modalflex::mesh::quality::{check_midside_nodes, check_orientation};
use modalflex::mesh::{ElementOrder, MeshError, TetMesh};
use std::path::{Path, PathBuf};

fn shipped(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("meshes")
        .join(name)
}

fn small_tube(order: ElementOrder) -> TetMesh {
    tube(&TubeSpec {
        outer_diameter: 0.018,
        inner_diameter: 0.008,
        length: 0.025,
        size: 0.004,
        order,
    })
    .unwrap()
}

fn small_box(order: ElementOrder) -> TetMesh {
    box_mesh(&BoxSpec {
        lx: 0.03,
        ly: 0.02,
        lz: 0.01,
        size: 0.01,
        order,
    })
    .unwrap()
}

/// Field-by-field comparison with short failure messages (the meshes are large).
fn assert_same(a: &TetMesh, b: &TetMesh, what: &str) {
    assert_eq!(a.order(), b.order(), "{what}: order");
    assert_eq!(a.n_nodes(), b.n_nodes(), "{what}: node count");
    if let Some(i) = (0..a.n_nodes()).find(|&i| a.nodes()[i] != b.nodes()[i]) {
        panic!("{what}: node {i}: {:?} vs {:?}", a.nodes()[i], b.nodes()[i]);
    }
    assert!(a.elements() == b.elements(), "{what}: connectivity differs");
    let keys =
        |m: &std::collections::BTreeMap<String, Vec<usize>>| m.keys().cloned().collect::<Vec<_>>();
    assert_eq!(
        keys(a.node_sets()),
        keys(b.node_sets()),
        "{what}: node set names"
    );
    assert_eq!(
        keys(a.face_sets()),
        keys(b.face_sets()),
        "{what}: face set names"
    );
    assert_eq!(
        keys(a.element_sets()),
        keys(b.element_sets()),
        "{what}: element set names"
    );
    for (k, v) in a.node_sets() {
        assert!(
            *v == b.node_sets()[k],
            "{what}: node set {k}: {} vs {} nodes",
            v.len(),
            b.node_sets()[k].len()
        );
    }
    for (k, v) in a.face_sets() {
        assert!(*v == b.face_sets()[k], "{what}: face set {k} differs");
    }
    for (k, v) in a.element_sets() {
        assert!(*v == b.element_sets()[k], "{what}: element set {k} differs");
    }
    assert!(a == b);
}

fn write_read(mesh: &TetMesh, v22: bool) -> (TetMesh, String) {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("m.msh");
    if v22 {
        write_msh22(mesh, &p).unwrap();
    } else {
        write_msh41(mesh, &p).unwrap();
    }
    let text = std::fs::read_to_string(&p).unwrap();
    let (m, report) = parse_msh(&text, "m.msh").unwrap();
    assert_same(&read_msh(&p).unwrap(), &m, "read_msh vs parse_msh");
    assert!(report.skipped.is_empty(), "{report}");
    assert_eq!(report.unused_nodes, 0);
    (m, text)
}

#[test]
fn write_then_read_gives_the_same_mesh_in_both_formats() {
    for order in [ElementOrder::Tet4, ElementOrder::Tet10] {
        for mesh in [small_tube(order), small_box(order)] {
            let (m41, text41) = write_read(&mesh, false);
            let (m22, text22) = write_read(&mesh, true);
            // Bit-for-bit: coordinates, connectivity, every set.
            assert_same(&m41, &mesh, "4.1");
            assert_same(&m22, &m41, "2.2");
            assert!(text41.starts_with("$MeshFormat\n4.1 0 8\n"));
            assert!(text22.starts_with("$MeshFormat\n2.2 0 8\n"));
            // Node-only sets are not needed for generated meshes: no point groups.
            let point_block = |l: &str| {
                let t: Vec<&str> = l.split_whitespace().collect();
                t.len() == 4 && t[0] == "0" && t[2] == "15"
            };
            assert!(!text41.lines().any(point_block), "point elements written");
            let n_groups = mesh.face_sets().len() + mesh.element_sets().len();
            assert!(text41.contains(&format!("$PhysicalNames\n{n_groups}\n")));
        }
    }
}

#[test]
fn node_only_and_overlapping_sets_round_trip() {
    let mut mesh = small_tube(ElementOrder::Tet10);
    let n_el = mesh.n_elements();
    mesh.insert_element_set("half", (0..n_el / 2).collect())
        .unwrap();
    // Reading gives every volume group a node set too; here it is a different one, which the
    // writer must then store as a point group.
    mesh.insert_node_set("half", vec![7]);
    mesh.insert_node_set("patch", vec![3, 1, 4, 1, 5, 9, 26]);
    // A node set that differs from the face set of the same name must survive too.
    let mut ends = mesh.node_sets()["ends"].clone();
    ends.pop();
    mesh.insert_node_set("ends", ends);
    mesh.insert_node_set("empty", vec![]);
    for v22 in [false, true] {
        let (m, _) = write_read(&mesh, v22);
        assert_same(&m, &mesh, &format!("v22 = {v22}"));
    }
}

#[test]
fn writer_refuses_elements_outside_every_element_set() {
    let mut mesh = small_box(ElementOrder::Tet4);
    mesh.insert_element_set("volume", vec![0, 1, 2]).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("m.msh");
    let e = write_msh41(&mesh, &p).unwrap_err().to_string();
    assert!(e.contains("element 3"), "{e}");
    assert!(!p.exists());
}

#[test]
fn shipped_generated_meshes_are_what_the_generator_makes() {
    let cases = [
        ("middle-phalanx-tet10.msh", 0.018, 0.008, 0.025, 0.002),
        ("proximal-phalanx-tet10.msh", 0.020, 0.010, 0.035, 0.0025),
    ];
    for (file, od, id, l, size) in cases {
        let p = shipped(file);
        assert!(
            std::fs::metadata(&p).unwrap().len() < 2_000_000,
            "{file} too big"
        );
        let m = read_msh(&p).unwrap();
        let g = tube(&TubeSpec {
            outer_diameter: od,
            inner_diameter: id,
            length: l,
            size,
            order: ElementOrder::Tet10,
        })
        .unwrap();
        assert_same(&m, &g, file);
        check_midside_nodes(&m, 0.25).unwrap();
    }
}

fn radius(p: [f64; 3]) -> f64 {
    p[0].hypot(p[1])
}

#[test]
fn real_gmsh_tet10_files_read_identically_and_are_valid() {
    let (m41, r41) = parse_msh(
        &std::fs::read_to_string(shipped("gmsh-tube-o2-v41.msh")).unwrap(),
        "v41",
    )
    .unwrap();
    let (m22, r22) = parse_msh(
        &std::fs::read_to_string(shipped("gmsh-tube-o2-v22.msh")).unwrap(),
        "v22",
    )
    .unwrap();
    assert_eq!(r41.version, "4.1");
    assert_eq!(r22.version, "2.2");
    assert_same(&m41, &m22, "gmsh 4.1 vs 2.2");
    assert_eq!(r41.flipped_faces, r22.flipped_faces);
    // Gmsh orients the bore triangles by the cylinder's parametrisation, i.e. into the body.
    assert!(r41.flipped_faces > 0);
    let m = m41;
    assert_eq!(m.order(), ElementOrder::Tet10);
    assert!(m.n_elements() > 100);
    check_orientation(&m).unwrap();
    check_midside_nodes(&m, 0.25).unwrap();
    let names: Vec<&str> = m.node_sets().keys().map(|s| s.as_str()).collect();
    assert_eq!(names, ["bore", "ends", "outer", "volume"]);
    assert_eq!(m.element_sets()["volume"].len(), m.n_elements());
    assert_eq!(m.node_sets()["volume"].len(), m.n_nodes());
    // Gmsh puts the midside nodes of curved boundary edges on the true cylinders.
    for (name, r0) in [("bore", 0.004), ("outer", 0.009)] {
        assert!(!m.face_sets()[name].is_empty());
        for &n in &m.node_sets()[name] {
            assert!((radius(m.nodes()[n]) - r0).abs() < 1e-9, "{name} node {n}");
        }
    }
    for &n in &m.node_sets()["ends"] {
        let z = m.nodes()[n][2];
        assert!(
            z.abs() < 1e-12 || (z - 0.025).abs() < 1e-12,
            "ends node {n}: z = {z}"
        );
    }
    // Every face of a set is a boundary face, with its normal pointing out of the body.
    let boundary: std::collections::HashSet<Vec<usize>> = m
        .boundary_faces()
        .into_iter()
        .map(|(e, f)| m.face_nodes(e, f))
        .collect();
    let n_set_faces: usize = m.face_sets().values().map(|f| f.len() / 6).sum();
    assert_eq!(n_set_faces, boundary.len());
    for faces in m.face_sets().values() {
        for f in faces.chunks_exact(6) {
            // Same face up to a cyclic rotation of its Tri6 node list.
            let rot = |k: usize| -> Vec<usize> {
                let mut v: Vec<usize> = (0..3).map(|i| f[(i + k) % 3]).collect();
                v.extend((0..3).map(|i| f[3 + (i + k) % 3]));
                v
            };
            assert!(
                (0..3).any(|k| boundary.contains(&rot(k))),
                "face {f:?} not outward"
            );
        }
    }
    let v: f64 = (0..m.n_elements()).map(|e| m.vertex_volume(e)).sum();
    let exact = std::f64::consts::PI / 4.0 * (0.018f64.powi(2) - 0.008f64.powi(2)) * 0.025;
    assert!(v < exact && v > 0.98 * exact, "{v} vs {exact}");
}

// ---------------------------------------------------------------------------------------
// Bad input. Each case names the line (1-based) or the element.

const TET4_41: &str = "$MeshFormat
4.1 0 8
$EndMeshFormat
$Nodes
1 4 1 4
3 1 0 4
1
2
3
4
0 0 0
1 0 0
0 1 0
0 0 1
$EndNodes
$Elements
1 1 1 1
3 1 4 1
1 1 2 3 4
$EndElements
";

fn parse_error(text: &str) -> (usize, String) {
    match parse_msh(text, "bad.msh") {
        Err(MeshError::Parse {
            file,
            line,
            message,
        }) => {
            assert_eq!(file, "bad.msh");
            (line, message)
        }
        Err(e) => panic!("expected a parse error, got {e}"),
        Ok(_) => panic!("expected a parse error, got a mesh"),
    }
}

fn replace_line(text: &str, line: usize, new: &str) -> String {
    text.lines()
        .enumerate()
        .map(|(i, l)| if i + 1 == line { new } else { l })
        .collect::<Vec<_>>()
        .join("\n")
}

#[test]
fn the_minimal_file_reads() {
    let (m, r) = parse_msh(TET4_41, "ok.msh").unwrap();
    assert_eq!(
        (m.n_nodes(), m.n_elements(), m.order()),
        (4, 1, ElementOrder::Tet4)
    );
    assert!(m.node_sets().is_empty() && r.skipped.is_empty());
}

#[test]
fn truncated_file_names_its_last_line() {
    let text: String = TET4_41.lines().take(12).collect::<Vec<_>>().join("\n");
    let (line, msg) = parse_error(&text);
    assert_eq!(line, 12);
    assert!(msg.contains("file ends"), "{msg}");
}

#[test]
fn malformed_number_names_its_line() {
    let (line, msg) = parse_error(&replace_line(TET4_41, 12, "1 0,5 0"));
    assert_eq!(line, 12);
    assert!(msg.contains("malformed") && msg.contains("0,5"), "{msg}");
    let (line, msg) = parse_error(&replace_line(TET4_41, 13, "0 nan 0"));
    assert_eq!(line, 13);
    assert!(msg.contains("non-finite"), "{msg}");
}

#[test]
fn wrong_element_count_names_the_line() {
    let (line, msg) = parse_error(&replace_line(TET4_41, 17, "1 2 1 2"));
    assert_eq!(line, 17);
    assert!(msg.contains("header says 2 elements"), "{msg}");
    let (line, msg) = parse_error(&replace_line(TET4_41, 18, "3 1 4 2"));
    assert_eq!(line, 18);
    assert!(msg.contains("more elements than the 1"), "{msg}");
    // MSH 2.2: the count says 2, only one element follows.
    let v22 = "$MeshFormat\n2.2 0 8\n$EndMeshFormat\n$Nodes\n4\n1 0 0 0\n2 1 0 0\n3 0 1 0\n\
               4 0 0 1\n$EndNodes\n$Elements\n2\n1 4 0 1 2 3 4\n$EndElements\n";
    let (line, msg) = parse_error(v22);
    assert_eq!(line, 14);
    assert!(msg.contains("$EndElements"), "{msg}");
    let (line, msg) = parse_error(&v22.replace("$Elements\n2\n", "$Elements\n0\n"));
    assert_eq!(line, 13);
    assert!(msg.contains("expected $EndElements"), "{msg}");
}

#[test]
fn unknown_node_tag_names_the_element_line() {
    let (line, msg) = parse_error(&replace_line(TET4_41, 19, "1 1 2 3 5"));
    assert_eq!(line, 19);
    assert!(msg.contains("unknown node tag 5"), "{msg}");
}

#[test]
fn inverted_element_is_named() {
    match parse_msh(&replace_line(TET4_41, 19, "7 1 3 2 4"), "bad.msh") {
        Err(MeshError::InvertedElement { element, detail }) => {
            assert_eq!(element, 0);
            assert!(
                detail.contains("Gmsh element 7") && detail.contains("bad.msh:19"),
                "{detail}"
            );
        }
        other => panic!("expected InvertedElement, got {other:?}"),
    }
    // A degenerate (flat) element too.
    let flat = replace_line(TET4_41, 14, "1 1 0");
    assert!(matches!(
        parse_msh(&flat, "bad.msh"),
        Err(MeshError::InvertedElement { element: 0, .. })
    ));
}

#[test]
fn binary_file_is_refused() {
    let (line, msg) = parse_error(&replace_line(TET4_41, 2, "4.1 1 8"));
    assert_eq!(line, 2);
    assert!(msg.contains("binary"), "{msg}");
    // Also through read_msh with real binary bytes after the header.
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("b.msh");
    let mut bytes = b"$MeshFormat\n4.1 1 8\n".to_vec();
    bytes.extend([1u8, 0, 0, 0, 0xff, 0xfe, 0x80]);
    std::fs::write(&p, bytes).unwrap();
    let e = read_msh(&p).unwrap_err().to_string();
    assert!(e.contains("b.msh:2") && e.contains("binary"), "{e}");
}

#[test]
fn unsupported_version_is_refused() {
    for v in ["4.0 0 8", "3.0 0 8", "1 0 8"] {
        let (line, msg) = parse_error(&replace_line(TET4_41, 2, v));
        assert_eq!(line, 2);
        assert!(msg.contains("unsupported MSH version"), "{msg}");
    }
    let (line, msg) = parse_error("$NOD\n1\n1 0 0 0\n$ENDNOD\n");
    assert_eq!(line, 1);
    assert!(msg.contains("$MeshFormat"), "{msg}");
}

#[test]
fn mixed_tet4_and_tet10_is_refused() {
    let mut text = String::from("$MeshFormat\n2.2 0 8\n$EndMeshFormat\n$Nodes\n10\n");
    let v = [
        [0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, 0.0, 1.0],
    ];
    let mut nodes = v.to_vec();
    for [a, b] in modalflex::mesh::TET10_EDGES {
        nodes.push(std::array::from_fn(|i| 0.5 * (v[a][i] + v[b][i])));
    }
    for (i, p) in nodes.iter().enumerate() {
        text += &format!("{} {} {} {}\n", i + 1, p[0], p[1], p[2]);
    }
    text += "$EndNodes\n$Elements\n2\n1 11 0 1 2 3 4 5 6 7 8 9 10\n2 4 0 1 2 3 4\n$EndElements\n";
    let (line, msg) = parse_error(&text);
    assert_eq!(line, 20);
    assert!(msg.contains("mixed element orders"), "{msg}");
    // Without the Tet4 the same file is a valid Tet10 mesh.
    let ok = text
        .replace("$Elements\n2\n", "$Elements\n1\n")
        .replace("2 4 0 1 2 3 4\n", "");
    let (m, _) = parse_msh(&ok, "ok.msh").unwrap();
    assert_eq!(m.order(), ElementOrder::Tet10);
    check_midside_nodes(&m, 1e-12).unwrap();
}

#[test]
fn missing_sections_and_garbage_are_errors() {
    let no_elements: String = TET4_41.lines().take(15).collect::<Vec<_>>().join("\n");
    let (_, msg) = parse_error(&no_elements);
    assert!(msg.contains("no $Elements"), "{msg}");
    let (line, _) = parse_error("");
    assert_eq!(line, 0);
    let (line, msg) = parse_error("hello\n");
    assert_eq!(line, 1);
    assert!(msg.contains("not a Gmsh MSH file"), "{msg}");
    let (line, msg) = parse_error(&replace_line(TET4_41, 6, "3 1 0 5"));
    assert_eq!(line, 6);
    assert!(msg.contains("more nodes"), "{msg}");
}

#[test]
fn skipped_types_are_counted_and_unnamed_groups_get_names() {
    // 2.2 file with a line (type 1), a point without group, a physical surface without a name.
    let text = "$MeshFormat\n2.2 0 8\n$EndMeshFormat\n$Nodes\n5\n1 0 0 0\n2 1 0 0\n3 0 1 0\n\
                4 0 0 1\n5 9 9 9\n$EndNodes\n$Elements\n5\n1 1 2 0 1 1 2\n2 15 2 0 1 5\n\
                3 2 2 7 1 1 3 2\n4 4 2 0 1 1 2 3 4\n5 1 2 0 1 2 3\n$EndElements\n";
    let (m, r) = parse_msh(text, "s.msh").unwrap();
    assert_eq!(r.skipped.get(&1), Some(&2));
    assert_eq!(r.skipped.get(&15), Some(&1));
    assert_eq!(r.unused_nodes, 1);
    assert_eq!(m.n_nodes(), 4);
    assert_eq!(m.face_sets()["surface_7"], vec![0, 2, 1]);
    assert_eq!(m.node_sets()["surface_7"], vec![0, 1, 2]);
}

/// Deletes and damages every line of valid files: the parser must return (Ok or Err), never
/// panic.
#[test]
fn parser_never_panics_on_damaged_files() {
    let dir = tempfile::tempdir().unwrap();
    let mut texts = Vec::new();
    let mut mesh = small_box(ElementOrder::Tet10);
    mesh.insert_node_set("patch", vec![0, 2]);
    for v22 in [false, true] {
        let p = dir.path().join("m.msh");
        if v22 {
            write_msh22(&mesh, &p).unwrap();
        } else {
            write_msh41(&mesh, &p).unwrap();
        }
        texts.push(std::fs::read_to_string(&p).unwrap());
    }
    texts.push(TET4_41.to_string());
    for text in &texts {
        let lines: Vec<&str> = text.lines().collect();
        for i in 0..lines.len() {
            let mut del = lines.clone();
            del.remove(i);
            let _ = parse_msh(&del.join("\n"), "f");
            for junk in [
                "",
                "-1",
                "x",
                "18446744073709551616",
                "0 0 0 0 0 0 0 0 0 0 0 0",
                "$End",
            ] {
                let mut d = lines.clone();
                d[i] = junk;
                let _ = parse_msh(&d.join("\n"), "f");
            }
            let _ = parse_msh(&lines[..i].join("\n"), "f");
        }
    }
}
