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
    // Softer tissue, lower (or equal) flexible resonance: the study is monotone.
    assert_eq!(s.modulus.len(), 4);
    for w in s.modulus.windows(2) {
        assert!(w[0].1 <= w[1].1, "{:?}", s.modulus);
    }
}
