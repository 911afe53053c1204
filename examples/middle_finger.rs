//! # The middle finger on the handle, scripted
//!
//! Build and run: `cargo run --release --example middle_finger [-- PARAMS.toml]`
//!
//! What it computes: the hand paper's middle-finger impedance rig (Fig. 5) for the rigid and the
//! flexible wobbling-mass variants, then a small parameter study that its authors could not
//! script — the in-vivo range of the tissue modulus (0.07–0.2 MPa), each flexible evaluation a
//! rescale of the reductions (`ReducedBody::with_material`), not a new reduction.
//!
//! What to look at: the resonance (impedance-magnitude minimum) of each variant, near 50 Hz with
//! the defaults, and how the flexible rig's undamped natural frequencies fall with the tissue
//! modulus (Rayleigh: less stiffness, same mass, no frequency rises). The impedance minimum is
//! the most pronounced of those resonances under 30 % tissue damping, so it can jump from one
//! mode to another as the modulus changes; the natural frequencies cannot. The reduced bodies are cached in `target/middle-finger-cache`, so a second run is
//! quick. `tests/example_middle_finger.rs` runs [`study`] on an 8 mm mesh.

use modalflex::hand::HandParams;
use modalflex::hand::build::{Rig, Variant, build_rig};
use modalflex::hand::compare::{layout, reduce_all, run_rig, run_variant, settle_rig};
use modalflex::mbs::linearise::linearise;
use modalflex::mbs::modes::modes;
use std::path::Path;

/// How many natural frequencies the study keeps.
pub const N_NATURAL: usize = 6;

/// What the example prints: per variant (name, bodies, DOFs, resonance Hz), the finger mass
/// (kg), and for each tissue modulus (Pa) the flexible resonance and natural frequencies (Hz).
pub struct Study {
    /// (variant, bodies, DOFs, resonance in Hz).
    pub variants: Vec<(&'static str, usize, usize, f64)>,
    /// Finger mass (kg).
    pub finger_mass_kg: f64,
    /// Per tissue modulus: (modulus in Pa, impedance minimum in Hz, the lowest undamped
    /// natural frequencies of the linearised rig in Hz, ascending).
    pub modulus: Vec<(f64, f64, Vec<f64>)>,
}

/// Runs both variants and the tissue-modulus study with the reductions cached in `cache`.
pub fn study(p: &HandParams, cache: &Path) -> Result<Study, Box<dyn std::error::Error>> {
    let mut s = Study {
        variants: Vec::new(),
        finger_mass_kg: 0.0,
        modulus: Vec::new(),
    };
    for v in [Variant::Rigid, Variant::Flexible] {
        let r = run_variant(p, Rig::Middle, v, cache, &|m| eprintln!("{m}"))?;
        s.finger_mass_kg = r.finger_mass_kg;
        s.variants
            .push((v.name(), r.bodies, r.dofs, r.resonance_hz));
    }
    // Reduce once (or read the cache), then rescale for each modulus.
    let model = build_rig(p, Variant::Flexible, &layout(cache))?;
    let (set, _, _) = reduce_all(&model, &|_| {})?;
    for e in [0.07e6, 0.1e6, 0.15e6, 0.2e6] {
        let mut q = p.clone();
        q.set("tissue.youngs_modulus", e)?;
        let model = build_rig(&q, Variant::Flexible, &layout(cache))?;
        let r = run_rig(&q, &model, &set)?;
        let (sys, eq, _) = settle_rig(&q, &model, &set)?;
        let f = modes(&sys, &linearise(&sys, &eq)?)?.frequencies_hz;
        s.modulus
            .push((e, r.resonance_hz, f.into_iter().take(N_NATURAL).collect()));
    }
    Ok(s)
}

#[allow(dead_code)] // the test includes this file as a module and calls `study`
fn main() -> Result<(), Box<dyn std::error::Error>> {
    let p = match std::env::args().nth(1) {
        Some(f) => HandParams::from_file(Path::new(&f))?,
        None => HandParams::defaults(),
    };
    let s = study(&p, Path::new("target/middle-finger-cache"))?;
    println!(
        "finger mass {:.1} g ({})",
        1e3 * s.finger_mass_kg,
        p.source()
    );
    for (v, bodies, dofs, f) in &s.variants {
        println!("{v:8} variant: {bodies} bodies, {dofs} DOFs, resonance {f} Hz");
    }
    for (e, f, nat) in &s.modulus {
        let nat: Vec<String> = nat.iter().map(|x| format!("{x:.1}")).collect();
        println!(
            "flexible, tissue E = {:.2} MPa: resonance {f} Hz; natural frequencies {} Hz",
            e / 1e6,
            nat.join(", ")
        );
    }
    Ok(())
}
