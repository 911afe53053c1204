//! The hand and rig models: structure, mass, the stiff-limit closed form, the preload balance,
//! and the flexible variant's rigid limit.

use modalflex::hand::HandParams;
use modalflex::hand::build::{FileLayout, Rig, Variant, build_hand, build_rig};
use modalflex::hand::compare::{MemoryFlexSource, ReducedSet, run_rig, run_variant};
use modalflex::mbs::statics::{StaticOptions, solve_statics};
use std::f64::consts::PI;
use std::path::Path;

fn layout(dir: &Path) -> FileLayout {
    FileLayout {
        mesh_dir: dir.join("meshes"),
        cache_dir: dir.join("cache"),
    }
}

/// Mass of every bone and wobbling mass from the parameter file alone (closed forms).
fn mass_from_params(p: &HandParams, digits: &[(&str, &[&str])], palm: bool) -> f64 {
    let g = |k: &str| p.get(k).unwrap();
    let (rb, rt) = (g("bone.density"), g("tissue.density"));
    let mut m = 0.0;
    for (d, segs) in digits {
        for s in *segs {
            let k = |x: &str| g(&format!("{d}.{s}.{x}"));
            let (r, ro, l) = (
                0.5 * k("bone_diameter"),
                0.5 * k("outer_diameter"),
                k("length"),
            );
            let lt = l + if *s == "distal" { k("tip_length") } else { 0.0 };
            m += rb * PI * r * r * l + rt * PI * (ro * ro - r * r) * lt;
        }
    }
    if palm {
        let vb = g("palm.bone_length") * g("palm.bone_width") * g("palm.bone_thickness");
        let vt = g("palm.length") * g("palm.width") * g("palm.thickness");
        m += rb * vb + rt * (vt - vb);
    }
    m
}

#[test]
fn the_hand_has_32_bodies_and_the_listed_joints() {
    let p = HandParams::defaults();
    let dir = tempfile::tempdir().unwrap();
    let h = build_hand(&p, Variant::Rigid, &layout(dir.path())).unwrap();
    assert_eq!(h.model.bodies.len(), 32);
    assert_eq!(h.bones.len(), 16);
    assert_eq!(h.wobbling.len(), 16);
    let count = |t: &str| h.model.joints.iter().filter(|j| j.kind == t).count();
    // MCP II–V, thumb CMC and MCP: cardans; PIP, DIP II–V and thumb IP: hinges; the palm is
    // welded to ground.
    assert_eq!(count("universal"), 6);
    assert_eq!(count("revolute"), 9);
    assert_eq!(count("fixed"), 1);
    // Joint torques on every joint axis: two per cardan, one per hinge.
    let springs: usize = h.model.joints.iter().map(|j| j.springs.len()).sum();
    assert_eq!(springs, 6 * 2 + 9);
    // One 6D bushing per wobbling mass.
    assert_eq!(
        h.model
            .forces
            .iter()
            .filter(|f| f.kind == "bushing")
            .count(),
        16
    );
    // It assembles and is in equilibrium at its posture: 15 bones' joint axes + 16 x 6
    // wobbling-mass DOFs.
    let sys = h
        .model
        .build(dir.path(), &mut MemoryFlexSource::default())
        .unwrap();
    assert_eq!(sys.n_dofs(), 21 + 96);
    let eq = solve_statics(&sys, &StaticOptions::default()).unwrap();
    assert!(eq.residual < 1e-9, "{}", eq.residual);
    // The flexible variant has the same structure with 16 meshed wobbling masses.
    let f = build_hand(&p, Variant::Flexible, &layout(dir.path())).unwrap();
    assert_eq!(f.model.bodies.len(), 32);
    assert_eq!(f.wobbling_masses.len(), 16);
    assert_eq!(
        f.model
            .bodies
            .iter()
            .filter(|b| b.kind == "flexible")
            .count(),
        16
    );
}

#[test]
fn rigid_hand_mass_is_the_sum_of_volumes_times_densities() {
    let p = HandParams::defaults();
    let dir = tempfile::tempdir().unwrap();
    let h = build_hand(&p, Variant::Rigid, &layout(dir.path())).unwrap();
    let sys = h
        .model
        .build(dir.path(), &mut MemoryFlexSource::default())
        .unwrap();
    let total: f64 = sys.bodies.iter().map(|b| b.mass_inertia().0).sum();
    let digits: Vec<(&str, &[&str])> = vec![
        ("thumb", &["metacarpal", "proximal", "distal"]),
        ("index", &["proximal", "middle", "distal"]),
        ("middle", &["proximal", "middle", "distal"]),
        ("ring", &["proximal", "middle", "distal"]),
        ("little", &["proximal", "middle", "distal"]),
    ];
    let expect = mass_from_params(&p, &digits, true);
    assert!(
        (total - expect).abs() < 1e-12 * expect,
        "{total} vs {expect}"
    );
    assert!((h.mass_kg - expect).abs() < 1e-12 * expect);
    // Plausible: a hand of 0.4–0.6 kg (de Leva: 0.61 % of 73 kg = 0.445 kg).
    assert!(total > 0.3 && total < 0.7, "{total} kg");
    // The middle finger of the rig.
    let r = build_rig(&p, Variant::Rigid, &layout(dir.path())).unwrap();
    let finger = mass_from_params(&p, &[("middle", &["proximal", "middle", "distal"])], false);
    assert!((r.mass_kg - finger).abs() < 1e-12 * finger);
}

/// Every finger's rig at the defaults: the pull reaches ground through the coupling springs
/// alone, both pads press on the handle, the resonance lies inside the band, and the rig's
/// mass is its finger's.
#[test]
fn every_finger_rig_carries_the_preload_on_both_pads() {
    let p = HandParams::defaults();
    let dir = tempfile::tempdir().unwrap();
    assert_eq!(Rig::default(), Rig::Middle);
    for rig_kind in Rig::ALL
        .into_iter()
        .filter(|r| *r != Rig::Thumb && *r != Rig::Grip)
    {
        let name = rig_kind.name();
        let rig = rig_kind
            .build(&p, Variant::Rigid, &layout(dir.path()))
            .unwrap();
        assert_eq!(rig.model.model.name, format!("{name}-finger-rig-rigid"));
        let finger = mass_from_params(&p, &[(name, &["proximal", "middle", "distal"])], false);
        assert!((rig.mass_kg - finger).abs() < 1e-12 * finger, "{name}");
        let sys = rig
            .model
            .build(dir.path(), &mut MemoryFlexSource::default())
            .unwrap();
        let eq = solve_statics(&sys, &StaticOptions::default()).unwrap();
        let m = sys.marker("coupling.ground").unwrap();
        let d = sys.marker_position(&eq.state, m) - sys.marker_position(&sys.initial_state(), m);
        // The coupling dummy's springs to ground are the only path of the pull to ground along
        // the pull direction (the prismatic joint reacts across it only).
        let k = [
            p.get("rig.coupling_k_x").unwrap(),
            p.get("rig.coupling_k_y").unwrap(),
            p.get("rig.coupling_k_z").unwrap(),
        ];
        let spring = nalgebra::Vector3::new(-k[0] * d.x, -k[1] * d.y, -k[2] * d.z);
        let u = nalgebra::Vector3::from(rig.rig.as_ref().unwrap().pull);
        let preload = p.get("rig.preload").unwrap();
        assert!(
            (spring.dot(&u) + preload).abs() < 1e-9,
            "{name}: {} N",
            spring.dot(&u) + preload
        );
        // Both contacts carry load at the equilibrium (the hook grip presses on the handle).
        let contacts = sys.contact_states(&eq.state);
        assert_eq!(contacts.len(), 2, "{name}");
        for c in contacts {
            assert!(c.force > 0.0 && c.penetration > 0.0, "{name}: {c:?}");
        }
        // The resonance (|Z| minimum) strictly inside the band.
        let run = run_variant(&p, rig_kind, Variant::Rigid, dir.path(), &|_| {}).unwrap();
        let (f0, f1) = (p.get("rig.f_min").unwrap(), p.get("rig.f_max").unwrap());
        assert!(
            run.resonance_hz > f0 && run.resonance_hz < f1,
            "{name}: resonance {} Hz",
            run.resonance_hz
        );
        // The middle rig is build_rig's.
        if rig_kind == Rig::Middle {
            let z = build_rig(&p, Variant::Rigid, &layout(dir.path())).unwrap();
            assert_eq!(
                toml::to_string(&z.model).unwrap(),
                toml::to_string(&rig.model).unwrap()
            );
        }
    }
    assert!(
        Rig::parse("wrist")
            .unwrap_err()
            .to_string()
            .contains("index, middle, ring, little, thumb, grip")
    );
}

#[test]
fn stiff_finger_is_one_rigid_assembly_on_the_coupling_spring() {
    let mut p = HandParams::defaults();
    for j in ["mcp", "pip", "dip"] {
        p.set(&format!("middle.{j}.k_flexion"), 1e5).unwrap();
        p.set(&format!("middle.{j}.c_flexion"), 0.0).unwrap();
    }
    p.set("middle.mcp.k_abduction", 1e5).unwrap();
    p.set("middle.mcp.c_abduction", 0.0).unwrap();
    for s in ["proximal", "middle", "distal"] {
        for (k, v) in [
            ("k_axial", 1e8),
            ("k_radial", 1e8),
            ("kr_axial", 1e4),
            ("kr_radial", 1e4),
            ("c_axial", 0.0),
            ("c_radial", 0.0),
            ("cr_axial", 0.0),
            ("cr_radial", 0.0),
        ] {
            p.set(&format!("middle.{s}.bushing.{k}"), v).unwrap();
        }
    }
    p.set("contact.damping", 0.0).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let rig = build_rig(&p, Variant::Rigid, &layout(dir.path())).unwrap();
    let run = run_rig(&p, &rig, &ReducedSet::default()).unwrap();
    // The whole finger translates with the handle along u on the coupling springs:
    // Z = c_u + i(ω m − k_u/ω), with k_u = Σ k_i u_i², c_u = Σ c_i u_i².
    let u = rig.rig.as_ref().unwrap().pull;
    let kc = |a: &str, i: usize| {
        p.get(&format!("rig.coupling_{a}_{}", ["x", "y", "z"][i]))
            .unwrap()
            * u[i]
            * u[i]
    };
    let (ku, cu): (f64, f64) = (
        (0..3).map(|i| kc("k", i)).sum(),
        (0..3).map(|i| kc("c", i)).sum(),
    );
    let m = rig.mass_kg;
    let mut worst = 0.0f64;
    for (f, z) in run.impedance.freqs_hz().iter().zip(run.impedance.values()) {
        let w = 2.0 * PI * f;
        let exact = modalflex::biodyn::c64::new(cu, w * m - ku / w);
        worst = worst.max((z - exact).norm() / exact.norm());
    }
    assert!(
        worst < 1e-2,
        "largest relative deviation from the closed form {worst:.2e}"
    );
}

#[test]
fn flexible_rig_with_stiff_tissue_equals_the_rigid_rig() {
    let mut p = HandParams::defaults();
    p.set("tissue.youngs_modulus", 1e10).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let rigid = run_variant(&p, Rig::Middle, Variant::Rigid, dir.path(), &|_| {}).unwrap();
    let flex = run_variant(&p, Rig::Middle, Variant::Flexible, dir.path(), &|_| {}).unwrap();
    // Stiff tissue: no fixed-interface mode below the cutoff, the bodies are (nearly) rigid.
    assert!(
        flex.reduced.iter().all(|r| r.modes_kept == 0),
        "{:?}",
        flex.reduced
    );
    let mut worst = 0.0f64;
    for (a, b) in rigid.impedance.values().iter().zip(flex.impedance.values()) {
        worst = worst.max((a - b).norm() / a.norm());
    }
    assert!(worst < 1e-2, "flexible vs rigid, stiff tissue: {worst:.2e}");
    // The meshed wobbling masses weigh what the rigid tubes do (curved Tet10: to mesh accuracy).
    let m_fe: f64 = flex.reduced.iter().map(|r| r.mass_kg).sum();
    let g = |k: &str| p.get(k).unwrap();
    let m_tubes: f64 = ["proximal", "middle", "distal"]
        .iter()
        .map(|s| {
            let k = |x: &str| g(&format!("middle.{s}.{x}"));
            let lt = k("length") + if *s == "distal" { k("tip_length") } else { 0.0 };
            g("tissue.density")
                * PI
                * 0.25
                * (k("outer_diameter").powi(2) - k("bone_diameter").powi(2))
                * lt
        })
        .sum();
    assert!(
        (m_fe - m_tubes).abs() < 1e-4 * m_tubes,
        "{m_fe} vs {m_tubes}"
    );
}

/// Weyl's mode-count estimate against the count the complete eigen solution finds, and the
/// memory pre-flight refusing, before any reduction, a body whose mode shapes cannot fit.
#[test]
fn weyl_estimate_matches_the_mode_count_and_an_impossible_reduction_is_refused_at_once() {
    use modalflex::hand::compare::{reduce_all, weyl_modes};
    // A fine-enough mesh of one small body: the middle finger's distal wobbling mass, 2.5 mm.
    let mut p = HandParams::defaults();
    p.set("mesh.element_size", 0.0025).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let rig = build_rig(&p, Variant::Flexible, &layout(dir.path())).unwrap();
    rig.write_meshes().unwrap();
    let w = rig
        .wobbling_masses
        .iter()
        .find(|w| w.body == "middle_distal_wm")
        .unwrap();
    std::fs::create_dir_all(w.cache.parent().unwrap()).unwrap();
    assert!(!w.spec.is_cached(&w.cache).unwrap());
    let (rb, from_cache) = w
        .spec
        .reduce_cached(&w.cache, &modalflex::modal::EigenOptions::default())
        .unwrap();
    assert!(!from_cache);
    // The cache now answers for this spec (the pre-flight skips it) and for no other.
    assert!(w.spec.is_cached(&w.cache).unwrap());
    let mut other = w.spec.clone();
    other.max_freq_hz = 1400.0;
    assert!(!other.is_cached(&w.cache).unwrap());
    let m = rb.material().unwrap();
    // The body's own volume from its mass (the tube incl. its tip), not a re-derivation.
    let v = rb.mass_kg() / m.density;
    let est = weyl_modes(v, &m, 1500.0);
    let found = rb.n_modes() as f64;
    eprintln!("middle distal, 2.5 mm: Weyl {est:.0}, found {found}");
    assert!(
        (found / est - 1.0).abs() < 0.25,
        "Weyl {est:.0} vs found {found} modes"
    );

    // 10 Pa tissue: ~10^9 modes; refused in well under a second, naming a body.
    p.set("tissue.youngs_modulus", 10.0).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let rig = build_rig(&p, Variant::Flexible, &layout(dir.path())).unwrap();
    let t = std::time::Instant::now();
    let e = reduce_all(&rig, &|_| {})
        .err()
        .expect("refused")
        .to_string();
    assert!(t.elapsed().as_secs_f64() < 5.0, "{e}");
    assert!(
        e.contains("_wm") && e.contains("GB") && e.contains("Weyl"),
        "{e}"
    );
}

/// Population members: the P50 member is the defaults, percentiles follow the normal
/// quantiles of the file's ANSUR II statistics, a scaled member's finger mass scales with the
/// volume ratio (length × breadth²), and bad population files are named errors.
#[test]
fn population_members_scale_the_geometry_and_bad_files_are_named() {
    use modalflex::hand::population::{
        Member, member_params, normal_quantile, percentile_members, read_population,
    };
    let p = HandParams::defaults();
    // Quantiles against tabulated values of the standard normal distribution.
    for (q, z) in [
        (0.05, -1.6448536269514722),
        (0.5, 0.0),
        (0.975, 1.959963984540054),
    ] {
        assert!(
            (normal_quantile(q) - z).abs() < 1e-8,
            "{q}: {}",
            normal_quantile(q)
        );
    }
    let m = percentile_members(&p, &[5.0, 50.0, 95.0]).unwrap();
    assert_eq!(m[0].name, "P5");
    // ANSUR II men: P5 hand length 177 mm, P95 210 mm.
    assert!((m[0].hand_length_m - 0.177).abs() < 5e-4, "{:?}", m[0]);
    assert!((m[2].hand_length_m - 0.210).abs() < 5e-4, "{:?}", m[2]);
    assert_eq!(member_params(&p, &m[1]).unwrap().values(), p.values());
    let dir = tempfile::tempdir().unwrap();
    let mass = |q: &HandParams| {
        Rig::Middle
            .build(q, Variant::Rigid, &layout(dir.path()))
            .unwrap()
            .mass_kg
    };
    let big = Member {
        name: "big".into(),
        hand_length_m: 1.1 * 0.1933,
        hand_breadth_m: 1.2 * 0.0883,
    };
    let q = member_params(&p, &big).unwrap();
    let ratio = mass(&q) / mass(&p);
    assert!(
        (ratio - 1.1 * 1.2 * 1.2).abs() < 1e-12,
        "mass ratio {ratio}"
    );
    assert!(
        (q.get("middle.proximal.length").unwrap() - 1.1 * p.get("middle.proximal.length").unwrap())
            .abs()
            < 1e-15
    );
    assert_eq!(
        q.get("handle.diameter").unwrap(),
        p.get("handle.diameter").unwrap()
    );
    for pc in [[0.0].as_slice(), &[100.0], &[5.0, 5.0], &[f64::NAN]] {
        assert!(percentile_members(&p, pc).is_err(), "{pc:?}");
    }
    let bad = [
        ("member,hand_length_m\nA,0.19\n", "hand_breadth_m"),
        (
            "member,hand_length_m,hand_breadth_m\nA,0.19,0.088\nA,0.2,0.09\n",
            "line 3",
        ),
        (
            "member,hand_length_m,hand_breadth_m\nA,-0.19,0.088\n",
            "positive",
        ),
        (
            "member,hand_length_m,hand_breadth_m\nA,big,0.088\n",
            "not a number",
        ),
        ("member,hand_length_m,hand_breadth_m\n", "no members"),
    ];
    for (text, want) in bad {
        let f = dir.path().join("pop.csv");
        std::fs::write(&f, text).unwrap();
        let e = read_population(&f).unwrap_err().to_string();
        assert!(e.contains(want) && e.contains("pop.csv"), "{text:?}: {e}");
    }
    let f = dir.path().join("ok.csv");
    std::fs::write(&f, "# two hands\nmember,hand_length_m,hand_breadth_m,note\nsmall,0.18,0.08,x\nlarge,0.21,0.095,y\n").unwrap();
    let ms = read_population(&f).unwrap();
    assert_eq!(ms.len(), 2);
    assert_eq!(ms[1].name, "large");
    assert_eq!(ms[1].hand_breadth_m, 0.095);
}

/// The whole flexible hand on a coarse setting: all 16 wobbling masses (the palm with its own
/// mesh size and cutoff) meshed and reduced, the 32-body model settled under its preload and
/// swept. The defaults' run is the `hand-flexible` benchmark (`benches/hand.rs`).
#[test]
fn whole_flexible_hand_reduces_all_sixteen_settles_and_sweeps() {
    use modalflex::hand::compare::reduce_all;
    use modalflex::mbs::frf::{FrfOptions, Probe, frf};
    use modalflex::mbs::linearise::linearise;
    let mut p = HandParams::defaults();
    p.set("mesh.element_size", 0.008).unwrap();
    p.set("reduction.cutoff", 400.0).unwrap();
    p.set("palm.element_size", 0.014).unwrap();
    p.set("palm.cutoff", 250.0).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let h = build_hand(&p, Variant::Flexible, &layout(dir.path())).unwrap();
    assert_eq!(h.wobbling_masses.len(), 16);
    let palm = h
        .wobbling_masses
        .iter()
        .find(|w| w.body == "palm_wm")
        .expect("the palm is flexible");
    assert_eq!(palm.spec.max_freq_hz, 250.0, "the palm's own cutoff");
    let (set, _, _) = reduce_all(&h, &|_| {}).unwrap();
    assert_eq!(set.bodies.len(), 16);
    for (name, (rb, info)) in &set.bodies {
        assert!(info.modes_kept > 0, "{name}: no mode kept");
        assert!(rb.mass_kg() > 0.0, "{name}");
    }
    let mut src = MemoryFlexSource::default();
    for w in &h.wobbling_masses {
        let (rb, _) = &set.bodies[&w.body];
        let rb = rb.with_damping(w.spec.damping.clone()).unwrap();
        src.insert(&w.body, &rb, "test").unwrap();
    }
    let sys = h.model.build(dir.path(), &mut src).unwrap();
    assert_eq!(sys.bodies.len() - 1, 32, "32 bodies besides ground");
    assert!(sys.n_modal() > 0);
    let eq = solve_statics(&sys, &StaticOptions::default()).unwrap();
    assert!(eq.residual < 1e-6, "statics residual {:e}", eq.residual);
    let lin = linearise(&sys, &eq).unwrap();
    let spec = h.model.frf.as_ref().expect("the hand model has a sweep");
    let probe = Probe {
        marker: sys.marker(&spec.input.marker).unwrap(),
        direction: nalgebra::Vector3::from(spec.input.direction),
        rotational: false,
    };
    let r = frf(
        &sys,
        &lin,
        &FrfOptions::driving_point(probe, vec![20.0, 100.0, 300.0]),
    )
    .unwrap();
    assert_eq!(r.freqs_hz.len(), 3);
    for (f, h) in r.freqs_hz.iter().zip(&r.receptance) {
        assert!(h.norm().is_finite() && h.norm() > 0.0, "{f} Hz: {h}");
        // A passive damped system dissipates at its driving point: Re(iωH) ≥ 0, Im H ≤ 0.
        assert!(
            h.im <= 1e-9 * h.norm(),
            "{f} Hz: receptance {h} is not passive"
        );
    }
}

/// The population band of a variant is the pointwise minimum, mean and maximum of |Z| and of
/// its phase over the members; members on different frequency grids give no band.
#[test]
fn population_band_is_the_pointwise_min_mean_max_over_members() {
    use modalflex::biodyn::{FrequencyResponse, ResponseKind};
    use modalflex::hand::population::members_band;
    let f = vec![10.0, 20.0, 40.0];
    let r = |mag: [f64; 3], ph: [f64; 3]| {
        FrequencyResponse::from_mag_phase(ResponseKind::Impedance, f.clone(), &mag, &ph).unwrap()
    };
    let a = r([1.0, 5.0, 2.0], [-80.0, 10.0, 40.0]);
    let b = r([3.0, 4.0, 6.0], [-60.0, -20.0, 50.0]);
    let c = r([2.0, 9.0, 1.0], [-70.0, 40.0, 30.0]);
    let band = members_band(&[&a, &b, &c]).unwrap();
    assert_eq!(band.freqs_hz, f);
    let close = |x: &[f64], y: &[f64]| x.iter().zip(y).all(|(p, q)| (p - q).abs() < 1e-9);
    assert!(close(&band.mag[0], &[1.0, 4.0, 1.0]), "{:?}", band.mag);
    assert!(close(&band.mag[1], &[2.0, 6.0, 3.0]), "{:?}", band.mag);
    assert!(close(&band.mag[2], &[3.0, 9.0, 6.0]), "{:?}", band.mag);
    assert!(
        close(&band.phase_deg[0], &[-80.0, -20.0, 30.0]),
        "{:?}",
        band.phase_deg
    );
    assert!(
        close(&band.phase_deg[1], &[-70.0, 10.0, 40.0]),
        "{:?}",
        band.phase_deg
    );
    assert!(
        close(&band.phase_deg[2], &[-60.0, 40.0, 50.0]),
        "{:?}",
        band.phase_deg
    );
    let other = FrequencyResponse::from_mag_phase(
        ResponseKind::Impedance,
        vec![10.0, 20.0, 50.0],
        &[1.0, 1.0, 1.0],
        &[0.0, 0.0, 0.0],
    )
    .unwrap();
    assert!(members_band(&[&a, &other]).is_none());
    assert!(members_band(&[]).is_none());
}
