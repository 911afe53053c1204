//! Regression tests for bad or unusual multibody inputs: each model here made `modalflex run`
//! panic, exit 0 with NaN, or return a wrong number before its fix. Every test runs a small
//! model (a mass on a rail, a pendulum) through the library path of `modalflex run` and checks
//! either the closed-form answer or the named error.

use std::f64::consts::PI;
use std::path::Path;

use serde_json::Value;

/// A 2 kg mass on a prismatic joint along world x, a spring-damper (800 N/m, 4 N·s/m) from a
/// ground anchor: one DOF, ω = √(k/m) = 20 rad/s, ζ = c / (2√(km)) = 0.05.
const RAIL: &str = r#"
[model]
name = "rail"

[[bodies]]
name = "m"
type = "rigid"
mass = 2.0
inertia = [1e-3, 1e-3, 1e-3]
position = [0.1, 0.0, 0.0]

[[markers]]
name = "rail"
body = "ground"
position = [0.1, 0.0, 0.0]
rotation = { z_axis = [1.0, 0.0, 0.0] }

[[markers]]
name = "rail"
body = "m"
rotation = { z_axis = [1.0, 0.0, 0.0] }

[[markers]]
name = "anchor"
body = "ground"

[[joints]]
name = "slide"
type = "prismatic"
i = "ground.rail"
j = "m.rail"

[[forces]]
name = "k"
type = "spring_damper"
i = "ground.anchor"
j = "m.cm"
stiffness = 800.0
damping = 4.0
"#;

/// Runs model text from a temporary folder; the summary or the error message.
fn run(text: &str) -> (tempfile::TempDir, Result<Value, String>) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("model.toml");
    std::fs::write(&path, text).unwrap();
    let out = dir.path().join("out");
    let r = modalflex::mbs::run::run_file(&path, &out).map_err(|e| e.to_string());
    (dir, r)
}

fn run_err(text: &str) -> String {
    match run(text).1 {
        Ok(v) => panic!("accepted: {v}"),
        Err(e) => e,
    }
}

fn assert_names(err: &str, words: &[&str]) {
    for w in words {
        assert!(err.contains(w), "`{w}` not in: {err}");
    }
}

fn f64s(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

/// A model with one independent DOF and `[modal]` panicked inside the QZ of the 2 × 2
/// first-order pencil; the frequency, the damped frequency |s|/2π and ζ now equal the closed
/// form.
#[test]
fn one_dof_modes_equal_the_closed_form() {
    let (_d, r) = run(&format!("{RAIL}\n[modal]\n"));
    let s = r.unwrap();
    let m = &s["modes"];
    let f0 = 20.0 / (2.0 * PI);
    let f = f64s(&m["frequencies_hz"]);
    assert_eq!(f.len(), 1);
    assert!((f[0] - f0).abs() < 1e-12 * f0, "{f:?}");
    let fd = f64s(&m["damped_frequencies_hz"]);
    let z = f64s(&m["damping_ratios"]);
    assert_eq!((fd.len(), z.len()), (1, 1));
    assert!((fd[0] - f0).abs() < 1e-12 * f0, "{fd:?}");
    assert!((z[0] - 0.05).abs() < 1e-12, "{z:?}");
}

/// The same DOF left by two redundant prismatic joints (the second one's five locked axes
/// repeat the first's).
#[test]
fn one_dof_left_by_redundant_joints_has_its_closed_form_mode() {
    let extra = r#"
[[markers]]
name = "rail2"
body = "ground"
position = [0.1, 0.0, 0.0]
rotation = { z_axis = [1.0, 0.0, 0.0] }

[[markers]]
name = "rail2"
body = "m"
rotation = { z_axis = [1.0, 0.0, 0.0] }

[[joints]]
name = "slide2"
type = "prismatic"
i = "ground.rail2"
j = "m.rail2"

[modal]
"#;
    let (_d, r) = run(&format!("{RAIL}{extra}"));
    let s = r.unwrap();
    assert_eq!(s["redundant_constraints"].as_array().unwrap().len(), 5);
    let f0 = 20.0 / (2.0 * PI);
    let fd = f64s(&s["modes"]["damped_frequencies_hz"]);
    assert_eq!(fd.len(), 1);
    assert!((fd[0] - f0).abs() < 1e-12 * f0, "{fd:?}");
}

/// Two masses on rails coupled by a spring, each tied to ground by a spring-damper, and a
/// massless slider between them on a damper (a first-order direction) and on a spring only
/// (an algebraic one): the damped roots satisfy det(s²M + sC + K) = 0 to rounding, checked
/// by the smallest singular value of the quadratic matrix in the independent coordinates.
#[test]
fn damped_roots_with_massless_directions_are_roots_of_the_quadratic_pencil() {
    let text = r#"
[model]
name = "chain"

[[bodies]]
name = "a"
mass = 1.0
inertia = [1e-3, 1e-3, 1e-3]
position = [0.1, 0.0, 0.0]

[[bodies]]
name = "b"
mass = 0.5
inertia = [1e-3, 1e-3, 1e-3]
position = [0.2, 0.0, 0.0]

[[bodies]]
name = "d"
type = "massless"
position = [0.3, 0.0, 0.0]

[[bodies]]
name = "e"
type = "massless"
position = [0.4, 0.0, 0.0]

[[markers]]
name = "ra"
body = "ground"
position = [0.1, 0.0, 0.0]
rotation = { z_axis = [1.0, 0.0, 0.0] }
[[markers]]
name = "rb"
body = "ground"
position = [0.2, 0.0, 0.0]
rotation = { z_axis = [1.0, 0.0, 0.0] }
[[markers]]
name = "rd"
body = "ground"
position = [0.3, 0.0, 0.0]
rotation = { z_axis = [1.0, 0.0, 0.0] }
[[markers]]
name = "re"
body = "ground"
position = [0.4, 0.0, 0.0]
rotation = { z_axis = [1.0, 0.0, 0.0] }
[[markers]]
name = "r"
body = "a"
rotation = { z_axis = [1.0, 0.0, 0.0] }
[[markers]]
name = "r"
body = "b"
rotation = { z_axis = [1.0, 0.0, 0.0] }
[[markers]]
name = "r"
body = "d"
rotation = { z_axis = [1.0, 0.0, 0.0] }
[[markers]]
name = "r"
body = "e"
rotation = { z_axis = [1.0, 0.0, 0.0] }
[[markers]]
name = "anchor"
body = "ground"
position = [-0.1, 0.0, 0.0]
[[markers]]
name = "end"
body = "ground"
position = [0.6, 0.0, 0.0]

[[joints]]
name = "ja"
type = "prismatic"
i = "ground.ra"
j = "a.r"
[[joints]]
name = "jb"
type = "prismatic"
i = "ground.rb"
j = "b.r"
[[joints]]
name = "jd"
type = "prismatic"
i = "ground.rd"
j = "d.r"
[[joints]]
name = "je"
type = "prismatic"
i = "ground.re"
j = "e.r"

[[forces]]
name = "ka"
type = "spring_damper"
i = "ground.anchor"
j = "a.cm"
stiffness = 1.0e4
damping = 2.0
[[forces]]
name = "kab"
type = "spring_damper"
i = "a.cm"
j = "b.cm"
stiffness = 5.0e3
damping = 1.0
[[forces]]
name = "kbd"
type = "spring_damper"
i = "b.cm"
j = "d.cm"
stiffness = 2.0e3
[[forces]]
name = "cd"
type = "spring_damper"
i = "ground.end"
j = "d.cm"
damping = 30.0
[[forces]]
name = "kbe"
type = "spring_damper"
i = "b.cm"
j = "e.cm"
stiffness = 3.0e3
[[forces]]
name = "ke"
type = "spring_damper"
i = "ground.end"
j = "e.cm"
stiffness = 4.0e3
"#;
    let damped = check_damped_roots(text, Path::new("."));
    // Two massive DOFs (two complex pairs) and one damped massless DOF (one real root).
    let complex = damped.iter().filter(|d| d.eigenvalue.im > 0.0).count();
    let real = damped.iter().filter(|d| d.eigenvalue.im == 0.0).count();
    assert_eq!((complex, real), (2, 1), "{damped:?}");
}

/// Builds a model, linearises it at its equilibrium and checks that every damped root s is a
/// root of det(s²M + sC + K): the smallest singular value of the quadratic matrix on the
/// independent coordinates, relative to |s|²‖M‖ + |s|‖C‖ + ‖K‖, is at rounding level.
fn check_damped_roots(text: &str, base: &Path) -> Vec<modalflex::mbs::modes::DampedMode> {
    use modalflex::mbs::linearise::linearise;
    use modalflex::mbs::model::{FileFlexSource, parse_model};
    use modalflex::mbs::modes::modes;
    use modalflex::mbs::statics::{StaticOptions, solve_statics};
    let model = parse_model(text, Path::new("model.toml")).unwrap();
    let sys = model.build(base, &mut FileFlexSource::default()).unwrap();
    let eq = solve_statics(&sys, &StaticOptions::default()).unwrap();
    let lin = linearise(&sys, &eq).unwrap();
    let md = modes(&sys, &lin).unwrap();
    let dm = lin.dense(&sys).unwrap();
    let damped = md.damped.unwrap();
    let norm = |a: &faer::Mat<f64>| a.norm_l2();
    let (nk, nc, nm) = (norm(&dm.k), norm(&dm.c), norm(&dm.m));
    for d in &damped {
        let s = d.eigenvalue;
        let q = faer::Mat::<faer::c64>::from_fn(dm.k.nrows(), dm.k.ncols(), |i, j| {
            s * s * dm.m[(i, j)] + s * dm.c[(i, j)] + faer::c64::new(dm.k[(i, j)], 0.0)
        });
        let sv = q.singular_values().unwrap();
        let smin = sv.iter().cloned().fold(f64::INFINITY, f64::min);
        let eta = smin / (s.norm() * s.norm() * nm + s.norm() * nc + nk);
        assert!(eta < 1e-13, "root {s:?}: backward error {eta:e}");
    }
    damped
}

/// A reduced tube (the shipped 4 mm Gmsh mesh, 1500 Hz) on a stiff bushing to ground: stiffness
/// ~1e8 against unit modal masses, the pencil whose QZ was slow. Every damped root is a root
/// of the quadratic pencil to rounding.
#[test]
fn damped_roots_of_a_reduced_tube_on_a_bushing_are_roots_of_the_pencil() {
    let mesh = Path::new(env!("CARGO_MANIFEST_DIR")).join("meshes/gmsh-tube-o2-v41.msh");
    let dir = tempfile::tempdir().unwrap();
    let text = format!(
        r#"
[model]
name = "tube-on-bushing"

[[bodies]]
name = "tube"
type = "flexible"
cache = "tube.mfb"

[bodies.reduction]
mesh = "{}"
max_freq_hz = 1500.0
keep_shapes = false

[bodies.reduction.material]
youngs_modulus = 1.0e6
poisson_ratio = 0.45
density = 1050.0

[[bodies.reduction.interfaces]]
name = "bone"
set = "bore"
spider = "rigid"

[bodies.reduction.damping]
model = "constant_ratio"
ratio = 0.05

[[markers]]
name = "anchor"
body = "ground"
position = [0.0, 0.0, 0.0125]

[[forces]]
name = "mount"
type = "bushing"
i = "ground.anchor"
j = "tube.bone"
stiffness = [1.0e5, 1.0e5, 1.0e5, 50.0, 50.0, 50.0]
damping = [5.0, 5.0, 5.0, 0.01, 0.01, 0.01]
"#,
        mesh.display()
    );
    let damped = check_damped_roots(&text, dir.path());
    assert!(damped.len() > 20, "{}", damped.len());
}

/// `RAIL` with one text replaced (the replaced text must be there).
fn rail_with(from: &str, to: &str) -> String {
    assert!(RAIL.contains(from), "{from}");
    RAIL.replacen(from, to, 1)
}

/// Non-finite gravity, a non-finite position and a load whose forces overflow made statics
/// panic ("line search evaluated at least once"); the first two are refused when the model is
/// built, naming the key, the third is a numerical error of statics.
#[test]
fn non_finite_inputs_are_named_before_statics() {
    let statics = "\n[statics]\n";
    let e = run_err(&format!(
        "{}{statics}",
        rail_with(
            "name = \"rail\"\n",
            "name = \"rail\"\ngravity = [nan, 0.0, 0.0]\n"
        )
    ));
    assert_names(&e, &["gravity", "finite"]);
    let e = run_err(&format!(
        "{}{statics}",
        rail_with(
            "position = [0.1, 0.0, 0.0]\n\n[[markers]]",
            "position = [nan, 0.0, 0.0]\n\n[[markers]]"
        )
    ));
    assert_names(&e, &["body `m`", "position", "finite"]);
    let e = run_err(&format!(
        "{}{statics}",
        rail_with(
            "name = \"anchor\"\nbody = \"ground\"\n",
            "name = \"anchor\"\nbody = \"ground\"\nposition = [inf, 0.0, 0.0]\n"
        )
    ));
    assert_names(&e, &["marker `ground.anchor`", "position", "finite"]);
    let e = run_err(&format!(
        "{RAIL}{statics}\n[[forces]]\nname = \"push\"\ntype = \"force\"\nmarker = \"m.cm\"\n\
         direction = [1.0, 0.0, 0.0]\nsignal = {{ type = \"constant\", value = 1e308 }}\n"
    ));
    assert_names(&e, &["statics", "not finite", "overflows"]);
}

/// An `[frf]` input on a ground marker exited 0 with NaN in every row; it is refused by name.
#[test]
fn frf_on_a_ground_marker_is_refused() {
    let frf = "\n[frf]\ninput = { marker = \"ground.anchor\", direction = [1.0, 0.0, 0.0] }\n\
               quantity = \"receptance\"\nfreq_hz = { start = 1.0, stop = 3.0, step = 1.0 }\n";
    let (dir, r) = run(&format!("{RAIL}{frf}"));
    let e = r.unwrap_err();
    assert_names(&e, &["frf.input", "ground.anchor", "ground"]);
    assert!(!dir.path().join("out/frf.csv").exists());
    // The same request on the mass is fine and finite (the closed form at 1 Hz: 1/(k − ω²m + iωc)).
    let (_d, r) = run(&format!("{RAIL}{}", frf.replace("ground.anchor", "m.cm")));
    r.unwrap();
}

/// Rotations that are not "one of" the documented forms, a repeated free axis, a contact of a
/// body with itself and a non-positive statics tolerance: each a named error before any
/// analysis. (The four rotation forms were already refused by `RotationSpec::matrix`; a
/// non-finite `euler` was not.)
#[test]
fn bad_rotations_axes_contacts_and_tolerances_are_named() {
    let anchor = "name = \"anchor\"\nbody = \"ground\"\n";
    let with_rot = |rot: &str| rail_with(anchor, &format!("{anchor}rotation = {rot}\n"));
    for (rot, words) in [
        (
            "{ z_axis = [0.0, 0.0, 0.0] }",
            &["ground.anchor", "z_axis"][..],
        ),
        (
            "{ axis = [0.0, 0.0, 0.0], angle = 0.5 }",
            &["ground.anchor", "axis"],
        ),
        (
            "{ z_axis = [0.0, 0.0, 1.0], x_axis = [0.0, 0.0, 2.0] }",
            &["ground.anchor", "parallel"],
        ),
        (
            "{ z_axis = [0.0, 0.0, 1.0], euler = [0.0, 0.0, 0.0] }",
            &["ground.anchor", "one of"],
        ),
        (
            "{ euler = [nan, 0.0, 0.0] }",
            &["ground.anchor", "euler", "finite"],
        ),
    ] {
        assert_names(&run_err(&with_rot(rot)), words);
    }
    let generic = r#"
[[markers]]
name = "g"
body = "ground"
position = [0.1, 0.0, 0.0]
[[markers]]
name = "g"
body = "m"
[[joints]]
name = "gen"
type = "generic"
i = "ground.g"
j = "m.g"
free = ["z", "z", "x", "rx", "ry", "rz"]
"#;
    assert_names(
        &run_err(&format!("{RAIL}{generic}")),
        &["joint `gen`", "`z`", "twice"],
    );
    let contact = r#"
[[contacts]]
name = "touch"
handle = "m.rail"
handle_radius = 0.02
other = "m.cm"
shape = "sphere"
radius = 0.01
stiffness = 1e5
"#;
    assert_names(
        &run_err(&format!("{RAIL}{contact}")),
        &["contact `touch`", "same body"],
    );
    for tol in ["-1.0", "0.0", "nan"] {
        let e = run_err(&format!("{RAIL}\n[statics]\ntolerance = {tol}\n"));
        assert_names(&e, &["[statics] tolerance", "positive"]);
    }
}

/// A compound pendulum hanging at rest: a 0.3 kg bone, centre of mass 0.12 m below a
/// revolute pivot about world y, gravity along −z. Only gravity restrains it, through the
/// constraint force at the pivot; statics refused it as "unrestrained" (its first Newton
/// tangent had no multipliers). It now settles, and the modal frequency equals
/// √(m g d / I_pivot) / 2π.
#[test]
fn a_pendulum_restrained_by_gravity_alone_settles_and_has_its_frequency() {
    let (m, d, g, iyy): (f64, f64, f64, f64) = (0.3, 0.12, 9.81, 4.0e-4);
    let text = format!(
        r#"
[model]
name = "hanging"
gravity = [0.0, 0.0, -{g}]

[[bodies]]
name = "bone"
mass = {m}
com = [0.0, 0.0, -{d}]
inertia = [4.0e-4, {iyy}, 1.0e-5]

[[markers]]
name = "pivot"
body = "ground"
rotation = {{ z_axis = [0.0, 1.0, 0.0] }}

[[markers]]
name = "pivot"
body = "bone"
rotation = {{ z_axis = [0.0, 1.0, 0.0] }}

[[joints]]
name = "hinge"
type = "revolute"
i = "ground.pivot"
j = "bone.pivot"

[statics]

[modal]
"#
    );
    let (_d, r) = run(&text);
    let s = r.unwrap();
    assert!(s["statics"]["residual"].as_f64().unwrap() < 1e-10);
    let f = f64s(&s["modes"]["frequencies_hz"]);
    let f0 = (m * g * d / (iyy + m * d * d)).sqrt() / (2.0 * PI);
    assert_eq!(f.len(), 1);
    assert!((f[0] - f0).abs() < 1e-9 * f0, "{f:?} vs {f0}");
}

/// A free-free reduced tube: its `frf` at 0 Hz returned a finite wrong value and at 1e-4 Hz
/// the wrong sign, because the stored rigid eigenvalues (round-off, 1e-8 … 1e-6 rad²/s²)
/// were used as they are. The rigid modes are now exactly rigid: at low frequency the
/// driving-point receptance along x at the bone interface (on the tube axis, at mid-length:
/// the centre of mass) equals the rigid-body value −1/(ω² m) to 1e-6; 0 Hz is refused by
/// name.
#[test]
fn free_free_body_receptance_at_low_frequency_is_the_rigid_body_one() {
    use modalflex::modal::damping::Damping;
    use modalflex::modal::frf::reduced_receptance;
    let body = small_body(false);
    assert_eq!(body.n_rigid(), 6);
    let m = body.mass_kg();
    let damping = Damping::LossFactor { eta: 0.0 };
    // At these frequencies the elastic static compliance (~5e-6 m/N) is below 1e-9 of the
    // rigid term; with the stored round-off eigenvalues 1e-4 Hz had the wrong sign.
    let h = |f: f64| reduced_receptance(&body, &[], &[0], &[f], &damping).unwrap()[0][(0, 0)];
    for f in [1e-4, 1e-3, 1e-2] {
        let w = 2.0 * PI * f;
        let rigid = -1.0 / (w * w * m);
        let v = h(f);
        assert!(v.im.abs() < 1e-12 * rigid.abs(), "{f} Hz: {v:?}");
        assert!(
            ((v.re - rigid) / rigid).abs() < 1e-6,
            "{f} Hz: {} vs {rigid}",
            v.re
        );
    }
    match reduced_receptance(&body, &[], &[0], &[0.0], &damping) {
        Err(e) => assert!(e.to_string().contains("0 Hz") && e.to_string().contains("free")),
        Ok(v) => panic!("0 Hz accepted: {:?}", v[0][(0, 0)]),
    }
}

/// A small free-free reduced tube (8 mm Tet10, 3 kHz) with interfaces `bone` (bore) and
/// `end` (a patch of the outer surface at x ≥ 8 mm), with or without the mode shapes.
fn small_body(shapes: bool) -> modalflex::modal::ReducedBody {
    use modalflex::fe::Material;
    use modalflex::mesh::ElementOrder;
    use modalflex::mesh::generate::{TubeSpec, tube};
    use modalflex::modal::build::{ReduceOptions, reduce_mesh};
    use modalflex::modal::interface::InterfaceSpec;
    let mesh = tube(&TubeSpec {
        outer_diameter: 0.018,
        inner_diameter: 0.008,
        length: 0.025,
        size: 0.008,
        order: ElementOrder::Tet10,
    })
    .unwrap();
    let itf = |t: &str| -> InterfaceSpec { serde_json::from_str(t).unwrap() };
    let opts = ReduceOptions {
        max_freq_hz: 3000.0,
        keep_shapes: shapes,
        invariants: false,
        ..Default::default()
    };
    let itfs = [
        itf(r#"{"name": "bone", "set": "bore"}"#),
        itf(r#"{"name": "end", "set": "pad"}"#),
    ];
    let patches = [(
        "pad".to_string(),
        "box:0.008,0.01,-0.01,0.01,0,0.025".to_string(),
    )];
    let mat = Material::new(1e6, 0.45, 1050.0).unwrap();
    reduce_mesh(&mesh, &mat, &patches, &itfs, &opts).unwrap()
}

/// The header JSON and the data section of `.mfb` bytes.
fn mfb_parts(bytes: &[u8]) -> (String, Vec<u8>) {
    let hlen = u64::from_le_bytes(bytes[8..16].try_into().unwrap()) as usize;
    (
        String::from_utf8(bytes[16..16 + hlen].to_vec()).unwrap(),
        bytes[16 + hlen..].to_vec(),
    )
}

/// `.mfb` bytes from a header and a data section.
fn mfb_join(header: &str, data: &[u8]) -> Vec<u8> {
    let mut out = modalflex::modal::mfb::MAGIC.to_vec();
    out.extend((header.len() as u64).to_le_bytes());
    out.extend(header.as_bytes());
    out.extend(data);
    out
}

/// The header as a version 1 file has it: `format_version` 1, no checksum.
fn as_version_1(header: &str) -> String {
    let v = format!(
        "\"format_version\":{}",
        modalflex::modal::mfb::FORMAT_VERSION
    );
    assert!(header.contains(&v));
    let h = header.replacen(&v, "\"format_version\":1", 1);
    let cut = h.rfind(",\"header_sha256\":").expect("a sealed header");
    format!("{}}}", &h[..cut])
}

/// Truncated `.mfb` files were accepted when the shapes (the last array) were not read — by
/// `inspect` (the header only), `frf` and `run` (without shapes): a file cut to half its
/// length or missing its last 8 bytes read fine. Every array of the index is now checked
/// against the file's length.
#[test]
fn truncated_mfb_files_are_refused_without_reading_the_shapes() {
    use modalflex::modal::mfb::{self, MfbError, ReadOptions};
    let body = small_body(true);
    let dir = tempfile::tempdir().unwrap();
    let whole = dir.path().join("whole.mfb");
    mfb::write(&body, &whole).unwrap();
    let bytes = std::fs::read(&whole).unwrap();
    let no_shapes = ReadOptions {
        shapes: false,
        verify: true,
    };
    mfb::read(&whole, &no_shapes).unwrap();
    for cut in [bytes.len() / 2, bytes.len() - 8, bytes.len() - 1] {
        let p = dir.path().join("cut.mfb");
        std::fs::write(&p, &bytes[..cut]).unwrap();
        for e in [
            mfb::read_header(&p).map(|_| ()).unwrap_err(),
            mfb::read(&p, &no_shapes).map(|_| ()).unwrap_err(),
            mfb::read(&p, &ReadOptions::default())
                .map(|_| ())
                .unwrap_err(),
        ] {
            assert!(matches!(e, MfbError::Truncated { .. }), "cut {cut}: {e}");
            assert_names(&e.to_string(), &["cut.mfb", "truncated"]);
        }
    }
}

/// A flipped byte in the stored damping matrix exited 0 (the matrix is rebuilt from the
/// header, its bytes were never checked); a changed header value was taken as written. Both
/// are refused, and a version 1 file (no header checksum) is still read.
#[test]
fn damaged_mfb_damping_and_header_are_refused() {
    use modalflex::modal::mfb::{self, MfbError, ReadOptions};
    let body = small_body(false);
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("b.mfb");
    mfb::write(&body, &p).unwrap();
    let bytes = std::fs::read(&p).unwrap();
    let (header, data) = mfb_parts(&bytes);
    let h = mfb::read_header(&p).unwrap();
    let damp = h
        .arrays
        .iter()
        .find(|a| a.name == "damping_matrix")
        .unwrap();
    let mut bad = data.clone();
    bad[damp.offset as usize + 3] ^= 0x10;
    for opts in [
        ReadOptions::default(),
        ReadOptions {
            shapes: false,
            verify: true,
        },
    ] {
        let e = mfb::from_bytes(&mfb_join(&header, &bad), "b.mfb", &opts).unwrap_err();
        assert!(
            matches!(&e, MfbError::Checksum { array, .. } if array == "damping_matrix"),
            "{e}"
        );
    }
    // A header digit changed: the checksum no longer matches.
    let m = format!("{}", body.mass_kg());
    assert!(header.contains(&m));
    let edited = header.replacen(&m, &format!("{}", 2.0 * body.mass_kg()), 1);
    let e =
        mfb::from_bytes(&mfb_join(&edited, &data), "b.mfb", &ReadOptions::default()).unwrap_err();
    assert!(matches!(e, MfbError::BadHeader { .. }), "{e}");
    assert_names(&e.to_string(), &["b.mfb", "checksum"]);
    // Version 1 (no checksum): read as before, and its header values are checked.
    let v1 = as_version_1(&header);
    let back = mfb::from_bytes(&mfb_join(&v1, &data), "b.mfb", &ReadOptions::default()).unwrap();
    assert_eq!(back.mass_kg(), body.mass_kg());
    let max = format!("\"max_freq_hz\":{:?}", body.max_freq_hz());
    for (from, to, words) in [
        (m.clone(), format!("-{m}"), &["mass_kg"][..]),
        (
            max.clone(),
            "\"max_freq_hz\":0.0".to_string(),
            &["max_freq_hz"],
        ),
        (
            "\"name\":\"end\"".to_string(),
            "\"name\":\"bone\"".to_string(),
            &["`bone`", "twice"],
        ),
        (
            "\"format_version\":1".to_string(),
            "\"format_version\":0".to_string(),
            &["format_version 0"],
        ),
    ] {
        assert!(v1.contains(&from), "{from}");
        let e = mfb::from_bytes(
            &mfb_join(&v1.replacen(&from, &to, 1), &data),
            "b.mfb",
            &ReadOptions::default(),
        )
        .map(|_| ())
        .unwrap_err();
        assert_names(&e.to_string(), &["b.mfb"]);
        assert_names(&e.to_string(), words);
    }
}

/// `summary.json` reports where statics put the joints: the 8 N load on the 800 N/m spring
/// moves the slider 10 mm along its axis (the rail marker's z, world x).
#[test]
fn summary_reports_joint_coordinates_at_equilibrium() {
    let load = "\n[[forces]]\nname = \"push\"\ntype = \"force\"\nmarker = \"m.cm\"\n\
                direction = [1.0, 0.0, 0.0]\nsignal = { type = \"constant\", value = 8.0 }\n\
                \n[statics]\n";
    let (_d, r) = run(&format!("{RAIL}{load}"));
    let s = r.unwrap();
    let q = &s["statics"]["joint_coordinates"]["slide"];
    let z = q["z"].as_f64().unwrap();
    assert!((z - 0.01).abs() < 1e-12, "{q}");
    for a in ["x", "y", "rx", "ry", "rz"] {
        assert!(q[a].as_f64().unwrap().abs() < 1e-12, "{q}");
    }
}

/// The command line printed an error's cause twice (`Is a directory (os error 21): Is a
/// directory (os error 21)`); and a receptance asked of a held interface named it
/// "interface 0" instead of by its name.
#[test]
fn errors_say_their_cause_once_and_name_interfaces() {
    let dir = tempfile::tempdir().unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_modalflex"))
        .arg("run")
        .arg(dir.path())
        .arg("-o")
        .arg(dir.path().join("out"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.matches("os error 21").count(), 1, "{err}");
    use modalflex::modal::damping::Damping;
    use modalflex::modal::frf::reduced_receptance;
    let body = small_body(false);
    let e = reduced_receptance(
        &body,
        &[0],
        &[2],
        &[10.0],
        &Damping::LossFactor { eta: 0.1 },
    )
    .unwrap_err()
    .to_string();
    assert_names(&e, &["`bone`", "held"]);
}

/// Measured data with a bad number was reported as `d.csv: d.csv:4:2: …`: the file is named
/// once.
#[test]
fn a_bad_data_file_is_named_once() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().join("d.csv");
    std::fs::write(&d, "freq_hz,mag,phase_deg\n5,1,2\n10,1,2\n20,x,3\n").unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_modalflex"))
        .arg("compare")
        .arg("--data")
        .arg(&d)
        .arg("-o")
        .arg(dir.path().join("out"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.matches("d.csv").count(), 1, "{err}");
    assert!(err.contains("d.csv:4:2"), "{err}");
}

/// The clamped tube of `models/examples/clamped-tube.toml` on the shipped 4 mm Gmsh mesh at
/// E = 1.5 MPa (38 DOFs): the QZ of its first-order pencil took 9.8 s and its roots had a
/// backward error of 4e-13; every root now satisfies the quadratic pencil to rounding
/// (5e-17 measured).
#[test]
fn damped_roots_of_the_clamped_gmsh_tube_are_roots_of_the_pencil() {
    let mesh = Path::new(env!("CARGO_MANIFEST_DIR")).join("meshes/gmsh-tube-o2-v41.msh");
    let dir = tempfile::tempdir().unwrap();
    let text = format!(
        r#"
[model]
name = "clamped-gmsh-tube"

[[bodies]]
name = "tube"
type = "flexible"
cache = "tube.mfb"

[bodies.reduction]
mesh = "{}"
max_freq_hz = 1500.0
keep_shapes = false

[bodies.reduction.material]
youngs_modulus = 1.5e6
poisson_ratio = 0.45
density = 1050.0

[bodies.reduction.patches]
dummy = "sector:-36.87,36.87,0.0095,0.0155"

[[bodies.reduction.interfaces]]
name = "bone"
set = "bore"
spider = "rigid"

[[bodies.reduction.interfaces]]
name = "dummy"
set = "dummy"
spider = "rigid"

[bodies.reduction.damping]
model = "constant_ratio"
ratio = 0.05

# The bone interface's master point: the centroid of the Gmsh mesh's bore nodes.
[[markers]]
name = "bone"
body = "ground"
position = [1.5031442886495727e-05, 1.0204310173040878e-05, 0.012475993027930567]

[[joints]]
name = "clamp"
type = "fixed"
i = "ground.bone"
j = "tube.bone"
"#,
        mesh.display()
    );
    let damped = check_damped_roots(&text, dir.path());
    assert!(damped.len() >= 30, "{}", damped.len());
}

/// A model whose reductions are cached builds its flexible bodies from the caches side by
/// side (the file source's prefetch): the second build reports both bodies as cached and
/// gives exactly the bodies of the first build, which reduced them; a cache that no longer
/// matches its reduction (another material) is reduced again, not taken.
#[test]
fn cached_flexible_bodies_are_prefetched_and_equal_the_fresh_reductions() {
    use modalflex::mbs::bodies::BodyKind;
    use modalflex::mbs::model::{FileFlexSource, parse_model};
    let mesh = Path::new(env!("CARGO_MANIFEST_DIR")).join("meshes/gmsh-tube-o2-v41.msh");
    let dir = tempfile::tempdir().unwrap();
    let body = |name: &str, cache: &str, e: f64| {
        format!(
            r#"
[[bodies]]
name = "{name}"
type = "flexible"
{cache}

[bodies.reduction]
mesh = "{}"
max_freq_hz = 1500.0
keep_shapes = false

[bodies.reduction.material]
youngs_modulus = {e:e}
poisson_ratio = 0.45
density = 1050.0

[[bodies.reduction.interfaces]]
name = "bone"
set = "bore"
spider = "rigid"
"#,
            mesh.display()
        )
    };
    let text = |e2: f64| {
        format!(
            "[model]\nname = \"two-tubes\"\n{}{}",
            body("a", "cache = \"a.mfb\"", 1e6),
            body("b", "", e2)
        )
    };
    let build = |t: &str| {
        let model = parse_model(t, Path::new("model.toml")).unwrap();
        let mut src = FileFlexSource {
            cache_dir: Some(dir.path().join("cache")),
            ..Default::default()
        };
        let sys = model.build(dir.path(), &mut src).unwrap();
        let flex: Vec<(Vec<f64>, faer::Mat<f64>, f64)> = sys
            .bodies
            .iter()
            .filter_map(|b| match &b.kind {
                BodyKind::Flexible(f) => Some((f.lambda.clone(), f.phi.clone(), f.mass.mass)),
                _ => None,
            })
            .collect();
        let cached: Vec<bool> = src.log.iter().map(|(_, c, _)| *c).collect();
        (flex, cached)
    };
    let (first, c1) = build(&text(2e6));
    assert_eq!(c1, [false, false]);
    let (second, c2) = build(&text(2e6));
    assert_eq!(c2, [true, true]);
    assert_eq!(first.len(), 2);
    for ((l1, p1, m1), (l2, p2, m2)) in first.iter().zip(&second) {
        assert_eq!(l1, l2);
        assert_eq!((p1 - p2).norm_max(), 0.0);
        assert_eq!(m1, m2);
    }
    // Body `b` with another modulus: its default cache file is keyed by the new reduction,
    // so it is reduced again; `a` still comes from its cache.
    let (third, c3) = build(&text(3e6));
    assert_eq!(c3, [true, false]);
    let ratio = third[1].0[0] / first[1].0[0];
    assert!(
        (ratio - 1.5).abs() < 1e-6,
        "eigenvalues scale with E: {ratio}"
    );
}
