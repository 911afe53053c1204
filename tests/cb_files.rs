//! The `.mfb` file (exact round trip, named errors for truncated, corrupt and future-version
//! files, nothing written on failure), the provenance cache and the interface input errors.

use modalflex::fe::Material;
use modalflex::mesh::ElementOrder;
use modalflex::mesh::generate::{TubeSpec, tube};
use modalflex::modal::ReducedBody;
use modalflex::modal::build::{BuildError, ReduceOptions, ReductionSpec, reduce_mesh};
use modalflex::modal::interface::{InterfaceError, InterfaceSpec};
use modalflex::modal::mfb::{self, MfbError, ReadOptions};

fn mesh() -> modalflex::mesh::TetMesh {
    tube(&TubeSpec {
        outer_diameter: 0.018,
        inner_diameter: 0.008,
        length: 0.025,
        size: 0.005,
        order: ElementOrder::Tet10,
    })
    .unwrap()
}

fn body() -> ReducedBody {
    reduce_mesh(
        &mesh(),
        &Material::new(1e6, 0.45, 1050.0).unwrap(),
        &[("dummy".into(), "sector:-36.87,36.87,0.0095,0.0155".into())],
        &[
            InterfaceSpec::parse("bone=bore").unwrap(),
            InterfaceSpec::parse("dummy=dummy:distributed").unwrap(),
        ],
        &ReduceOptions::default(),
    )
    .unwrap()
}

fn same_bits(a: faer::MatRef<'_, f64>, b: faer::MatRef<'_, f64>) -> bool {
    a.nrows() == b.nrows()
        && a.ncols() == b.ncols()
        && (0..a.ncols())
            .all(|j| (0..a.nrows()).all(|i| a[(i, j)].to_bits() == b[(i, j)].to_bits()))
}

#[test]
fn round_trip_is_exact() {
    let b = body();
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("b.mfb");
    mfb::write(&b, &p).unwrap();
    let r = mfb::read(&p, &ReadOptions::default()).unwrap();
    assert!(same_bits(b.mass_matrix(), r.mass_matrix()));
    assert!(same_bits(b.stiffness_matrix(), r.stiffness_matrix()));
    assert!(same_bits(b.orthonormal_basis(), r.orthonormal_basis()));
    assert!(same_bits(
        b.cb_shapes().unwrap().as_ref(),
        r.cb_shapes().unwrap().as_ref()
    ));
    assert!(same_bits(
        b.damping_matrix().as_ref(),
        r.damping_matrix().as_ref()
    ));
    assert_eq!(
        b.fixed_interface_eigenvalues(),
        r.fixed_interface_eigenvalues()
    );
    assert_eq!(b.orthonormal_eigenvalues(), r.orthonormal_eigenvalues());
    assert_eq!(b.interfaces(), r.interfaces());
    assert_eq!(b.mass_properties(), r.mass_properties());
    assert_eq!(b.nodes(), r.nodes());
    assert_eq!(b.mesh(), r.mesh());
    assert_eq!(b.provenance(), r.provenance());
    assert_eq!(b.material(), r.material());
    assert_eq!(b.inertia_invariants(), r.inertia_invariants());
    assert!(b.inertia_invariants().is_some());
    // Writing the read body again gives the same bytes.
    let p2 = dir.path().join("c.mfb");
    mfb::write(&r, &p2).unwrap();
    assert_eq!(std::fs::read(&p).unwrap(), std::fs::read(&p2).unwrap());
    // Without shapes: everything else still there.
    let ns = mfb::read(
        &p,
        &ReadOptions {
            shapes: false,
            verify: true,
        },
    )
    .unwrap();
    assert!(!ns.has_shapes());
    assert!(same_bits(b.mass_matrix(), ns.mass_matrix()));
    assert_eq!(b.inertia_invariants(), ns.inertia_invariants());
    let h = mfb::read_header(&p).unwrap();
    assert_eq!(h.counts.modes as usize, b.n_modes());
    assert_eq!(h.format_version, mfb::FORMAT_VERSION);
}

#[test]
fn damaged_files_are_named_errors() {
    let b = body();
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("b.mfb");
    mfb::write(&b, &p).unwrap();
    let bytes = std::fs::read(&p).unwrap();
    let opts = ReadOptions::default();
    // Truncated anywhere: a named error, never a panic.
    for cut in [0, 5, 12, 20, 200, bytes.len() / 2, bytes.len() - 1] {
        let e = mfb::from_bytes(&bytes[..cut], "b.mfb", &opts)
            .err()
            .unwrap_or_else(|| panic!("cut at {cut} read"));
        let msg = e.to_string();
        assert!(msg.contains("b.mfb"), "{msg}");
        assert!(
            matches!(e, MfbError::Truncated { .. } | MfbError::BadHeader { .. }),
            "cut {cut}: {msg}"
        );
    }
    // Corrupt data byte: checksum error naming the array.
    let mut bad = bytes.clone();
    let n = bad.len();
    bad[n - 10] ^= 0x40;
    let e = mfb::from_bytes(&bad, "b.mfb", &opts).unwrap_err();
    assert!(
        matches!(&e, MfbError::Checksum { array, .. } if array == "shapes"),
        "{e}"
    );
    // Bad magic.
    let mut bad = bytes.clone();
    bad[1] = b'X';
    assert!(matches!(
        mfb::from_bytes(&bad, "b.mfb", &opts),
        Err(MfbError::BadMagic { .. })
    ));
    // Corrupt header JSON.
    let mut bad = bytes.clone();
    bad[20] = b'}';
    assert!(matches!(
        mfb::from_bytes(&bad, "b.mfb", &opts),
        Err(MfbError::BadHeader { .. })
    ));
    // Future version.
    let text = String::from_utf8_lossy(&bytes[16..]).to_string();
    let hlen = u64::from_le_bytes(bytes[8..16].try_into().unwrap()) as usize;
    let header = String::from_utf8(bytes[16..16 + hlen].to_vec()).unwrap();
    let current = format!("\"format_version\":{}", mfb::FORMAT_VERSION);
    let newer = header.replacen(&current, "\"format_version\":7", 1);
    assert_ne!(newer, header);
    let mut fut = bytes[..8].to_vec();
    fut.extend((newer.len() as u64).to_le_bytes());
    fut.extend(newer.as_bytes());
    fut.extend(&bytes[16 + hlen..]);
    let e = mfb::from_bytes(&fut, "b.mfb", &opts).unwrap_err();
    assert!(
        matches!(
            e,
            MfbError::FutureVersion {
                found: 7,
                supported: mfb::FORMAT_VERSION,
                ..
            }
        ),
        "{e}"
    );
    let _ = text;
    // An edited header no longer matches its checksum.
    let edited = header.replacen("\"rigid_modes\":6", "\"rigid_modes\":5", 1);
    let mut w = bytes[..8].to_vec();
    w.extend((edited.len() as u64).to_le_bytes());
    w.extend(edited.as_bytes());
    w.extend(&bytes[16 + hlen..]);
    assert!(matches!(
        mfb::from_bytes(&w, "b.mfb", &opts),
        Err(MfbError::BadHeader { .. })
    ));
    // Counts that do not add up (in a version 1 header, which has no checksum).
    let v1 = header
        .replacen(&current, "\"format_version\":1", 1)
        .split(",\"header_sha256\":")
        .next()
        .unwrap()
        .to_string()
        + "}";
    let wrong = v1.replacen("\"rigid_modes\":6", "\"rigid_modes\":5", 1);
    let mut w = bytes[..8].to_vec();
    w.extend((wrong.len() as u64).to_le_bytes());
    w.extend(wrong.as_bytes());
    w.extend(&bytes[16 + hlen..]);
    assert!(matches!(
        mfb::from_bytes(&w, "b.mfb", &opts),
        Err(MfbError::Inconsistent { .. })
    ));
    // A failed write leaves nothing behind.
    let missing = dir.path().join("no/such/dir/b.mfb");
    assert!(mfb::write(&b, &missing).is_err());
    assert!(!missing.exists());
}

#[test]
fn interface_input_errors_name_what_is_wrong() {
    let m = mesh();
    let mat = Material::new(1e6, 0.45, 1050.0).unwrap();
    let run = |patches: &[(&str, &str)], itfs: &[&str]| -> BuildError {
        let p: Vec<(String, String)> = patches
            .iter()
            .map(|(a, b)| (a.to_string(), b.to_string()))
            .collect();
        let s: Vec<InterfaceSpec> = itfs
            .iter()
            .map(|t| InterfaceSpec::parse(t).unwrap())
            .collect();
        reduce_mesh(&m, &mat, &p, &s, &ReduceOptions::default()).expect_err("must fail")
    };
    let e = run(&[("p", "sector:90,100,0.1,0.2")], &["bone=bore", "p=p"]);
    assert!(
        matches!(&e, BuildError::Interface(InterfaceError::EmptySelector { selector, .. }) if selector == "sector:90,100,0.1,0.2"),
        "{e}"
    );
    let e = run(&[("p", "box:1,2,3")], &["bone=bore", "p=p"]);
    assert!(
        e.to_string().contains("box:1,2,3") && e.to_string().contains("6 numbers"),
        "{e}"
    );
    let e = run(&[("p", "sector:10,0,0,1")], &["p=p"]);
    assert!(e.to_string().contains("THETA0"), "{e}");
    let e = run(&[("p", "sector:-200,0,0,1")], &["p=p"]);
    assert!(e.to_string().contains("-180"), "{e}");
    let e = run(&[("p", "disk:1,2")], &["p=p"]);
    assert!(e.to_string().contains("unknown selector kind"), "{e}");
    let e = run(&[("p", "sector:-40,40,0.0,0.025")], &["a=outer", "p=p"]);
    match &e {
        BuildError::Interface(InterfaceError::SharedNode {
            first,
            second,
            node,
            ..
        }) => {
            assert_eq!((first.as_str(), second.as_str()), ("a", "p"));
            assert!(m.node_set("outer").unwrap().contains(node));
        }
        other => panic!("{other}"),
    }
    // A single line of nodes: the axial edge at angle 0 on the outer surface.
    let e = run(
        &[("line", "box:0.0089,0.0091,-1e-6,1e-6,0,0.025")],
        &["bone=bore", "line=line"],
    );
    assert!(
        matches!(&e, BuildError::Interface(InterfaceError::Degenerate { .. })),
        "{e}"
    );
    assert!(
        e.to_string().contains("collinear") && e.to_string().contains("line"),
        "{e}"
    );
    let e = run(
        &[("two", "box:0.0089,0.0091,-1e-6,1e-6,0,0.002")],
        &["two=two"],
    );
    assert!(e.to_string().contains("node(s)"), "{e}");
    let e = run(&[], &["bone=nowhere"]);
    assert!(
        matches!(&e, BuildError::Interface(InterfaceError::UnknownSet { .. }))
            && e.to_string().contains("bore"),
        "{e}"
    );
    let e = run(&[("bore", "box:0,1,0,1,0,1")], &["bone=bore"]);
    assert!(
        matches!(
            &e,
            BuildError::Interface(InterfaceError::PatchShadowsSet(_))
        ),
        "{e}"
    );
    let e = run(&[], &["a=bore", "a=outer"]);
    assert!(e.to_string().contains("defined twice"), "{e}");
    let e = run(&[], &[]);
    assert!(e.to_string().contains("at least one interface"), "{e}");
    assert!(InterfaceSpec::parse("bone").is_err());
    assert!(
        InterfaceSpec::parse("bone=bore:glued")
            .unwrap_err()
            .to_string()
            .contains("glued")
    );
    // A mesh without `outer`: sector selectors say so.
    let mut m2 =
        modalflex::mesh::TetMesh::new(m.nodes().to_vec(), m.order(), m.elements().to_vec())
            .unwrap();
    m2.insert_node_set("bore", m.node_set("bore").unwrap().to_vec());
    let s = [InterfaceSpec::parse("p=p").unwrap()];
    let e = reduce_mesh(
        &m2,
        &mat,
        &[("p".into(), "sector:0,10,0,1".into())],
        &s,
        &ReduceOptions::default(),
    )
    .unwrap_err();
    assert!(e.to_string().contains("outer"), "{e}");
}

#[test]
fn spec_and_cache() {
    let dir = tempfile::tempdir().unwrap();
    let mesh_path = dir.path().join("tube.msh");
    modalflex::mesh::gmsh::write_msh41(&mesh(), &mesh_path).unwrap();
    let toml_text = r#"
        mesh = "tube.msh"
        max_freq_hz = 1200.0
        [material]
        youngs_modulus = 1.0e6
        poisson_ratio = 0.45
        density = 1050.0
        [patches]
        dummy = "sector:-36.87,36.87,0.0095,0.0155"
        [[interfaces]]
        name = "bone"
        set = "bore"
        [[interfaces]]
        name = "dummy"
        set = "dummy"
        spider = "distributed"
        [damping]
        model = "rayleigh"
        alpha = 0.0
        beta = 1e-5
    "#;
    let mut spec: ReductionSpec = toml::from_str(toml_text).unwrap();
    spec.resolve_paths(dir.path());
    let cache = dir.path().join("cache.mfb");
    let eig = Default::default();
    let (b1, hit1) = spec.reduce_cached(&cache, &eig).unwrap();
    assert!(!hit1 && cache.exists());
    let (b2, hit2) = spec.reduce_cached(&cache, &eig).unwrap();
    assert!(hit2);
    assert_eq!(
        b1.fixed_interface_eigenvalues(),
        b2.fixed_interface_eigenvalues()
    );
    assert_eq!(b2.damping(), &spec.damping);
    // A different cutoff misses the cache.
    let mut other = spec.clone();
    other.max_freq_hz = 1000.0;
    let (b3, hit3) = other.reduce_cached(&cache, &eig).unwrap();
    assert!(!hit3 && b3.n_modes() < b1.n_modes());
    // Unknown keys are refused.
    let bad = toml_text.replace("max_freq_hz", "max_freq");
    assert!(
        toml::from_str::<ReductionSpec>(&bad)
            .unwrap_err()
            .to_string()
            .contains("max_freq")
    );
}
