//! Runs `examples/middle_finger.rs` on an 8 mm mesh and checks what it reports.

#[path = "../examples/middle_finger.rs"]
mod middle_finger;

use modalflex::hand::HandParams;

#[test]
fn middle_finger_example_runs_both_variants_and_the_modulus_study() {
    let mut p = HandParams::defaults();
    p.set("mesh.element_size", 0.008).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let s = middle_finger::study(&p, dir.path()).unwrap();
    assert_eq!(s.variants.len(), 2);
    for (v, bodies, dofs, f) in &s.variants {
        assert_eq!(*bodies, 8, "{v}");
        assert!(*dofs >= 20, "{v}");
        assert!((30.0..=70.0).contains(f), "{v}: resonance {f} Hz");
    }
    assert!(s.finger_mass_kg > 0.02 && s.finger_mass_kg < 0.06);
    // Softer tissue, same mass: no natural frequency of the rig may rise (Rayleigh). The
    // preload's geometric stiffness changes slightly with the static deflection, hence 1e-6.
    eprintln!("modulus study: {:?}", s.modulus);
    assert_eq!(s.modulus.len(), 4);
    for w in s.modulus.windows(2) {
        let (soft, stiff) = (&w[0].2, &w[1].2);
        assert_eq!(soft.len(), middle_finger::N_NATURAL);
        for (a, b) in soft.iter().zip(stiff) {
            assert!(*a <= b * (1.0 + 1e-6), "{:?}", s.modulus);
        }
        // The tissue carries load: the lowest frequencies move, not only the last digits.
        assert!(soft[0] < stiff[0] * 0.999, "{:?}", s.modulus);
    }
    // The impedance minimum is one of those resonances, inside the 10-500 Hz band.
    for (_, f, _) in &s.modulus {
        assert!((10.0..=500.0).contains(f), "{:?}", s.modulus);
    }
}
