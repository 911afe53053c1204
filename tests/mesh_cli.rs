//! The `modalflex mesh` command line: writes what the library generates; errors name things.

use modalflex::mesh::ElementOrder;
use modalflex::mesh::generate::{TubeSpec, tube};
use modalflex::mesh::gmsh::read_msh;
use std::process::Command;

fn modalflex(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_modalflex"))
        .args(args)
        .output()
        .expect("run modalflex")
}

#[test]
fn mesh_tube_writes_the_generated_mesh_and_reports_sets() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("t.msh");
    let o = modalflex(&[
        "mesh",
        "tube",
        "--outer-diameter",
        "0.018",
        "--inner-diameter",
        "0.008",
        "--length",
        "0.025",
        "--size",
        "0.004",
        "-o",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout);
    for needle in [
        "aspect ratio",
        "set bore",
        "set outer",
        "set ends",
        "set volume",
        "wrote",
    ] {
        assert!(stdout.contains(needle), "{needle} missing in:\n{stdout}");
    }
    let want = tube(&TubeSpec {
        outer_diameter: 0.018,
        inner_diameter: 0.008,
        length: 0.025,
        size: 0.004,
        order: ElementOrder::Tet10, // the default order is 2
    })
    .unwrap();
    assert!(read_msh(&out).unwrap() == want);
}

#[test]
fn mesh_box_with_cavity_and_errors_name_the_parameter_or_file() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("b.msh");
    let o = modalflex(&[
        "mesh",
        "box",
        "--lx",
        "0.08",
        "--ly",
        "0.06",
        "--lz",
        "0.03",
        "--size",
        "0.01",
        "--order",
        "1",
        "--cavity-min",
        "0.02,0.015,0.01",
        "--cavity-max",
        "0.055,0.04,0.02",
        "-o",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let m = read_msh(&out).unwrap();
    assert_eq!(m.order(), ElementOrder::Tet4);
    assert!(!m.face_sets()["cavity"].is_empty());

    let o = modalflex(&[
        "mesh",
        "tube",
        "--outer-diameter",
        "0.008",
        "--inner-diameter",
        "0.018",
        "--length",
        "0.025",
        "--size",
        "0.004",
        "-o",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("inner_diameter"));

    let bad = dir.path().join("no-such-dir").join("x.msh");
    let o = modalflex(&[
        "mesh",
        "box",
        "--lx",
        "1",
        "--ly",
        "1",
        "--lz",
        "1",
        "--size",
        "1",
        "-o",
        bad.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("x.msh"));

    let broken = dir.path().join("broken.msh");
    std::fs::write(
        &broken,
        "$MeshFormat\n4.1 0 8\n$EndMeshFormat\n$Nodes\n1 4 1 4\n",
    )
    .unwrap();
    let o = modalflex(&["mesh", "check", broken.to_str().unwrap()]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("broken.msh:5"), "{err}");
}
