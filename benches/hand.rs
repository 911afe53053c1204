//! Whole-pipeline timings of the hand model, printed as medians with the stage split.
//! Not criterion: a cold run reduces three soft-tissue wobbling masses and lasts about a minute,
//! so each case is timed `MODALFLEX_BENCH_REPEAT` times (default 3 for the cached cases, 1 for
//! the cold ones) and the median printed, with the machine load (`/proc/loadavg`).
//!
//! - `compare-cold`: `modalflex compare` on the shipped defaults from an empty cache: mesh,
//!   reduce the three middle-finger wobbling masses, build both variants, statics, both sweeps;
//! - `compare-cached`: the same with every `.mfb` in the cache (the reductions skipped);
//! - `hand-flexible`: the 32-body hand with 16 flexible wobbling masses: build, reduce all 16
//!   (in parallel), statics and one sweep (impedance at the middle finger's middle dummy). On the
//!   defaults the palm block alone (≈3·10⁵ DOFs, ≈1.2·10⁴ modes below 1500 Hz by Weyl's law)
//!   needs more memory than this machine has, and the memory pre-flight refuses it; set
//!   `MODALFLEX_BENCH_HAND_SIZE` (element size, m) and `MODALFLEX_BENCH_HAND_CUTOFF` (Hz) to
//!   time a configuration that fits (the README's figure: 0.004 m and 500 Hz).
//!
//! Run: `cargo bench --bench hand` (all) or `cargo bench --bench hand -- compare` (by prefix).

use modalflex::hand::HandParams;
use modalflex::hand::build::{FileLayout, Rig, Variant, build_hand};
use modalflex::hand::compare::{MemoryFlexSource, reduce_all, run_variant};
use modalflex::mbs::frf::{FrfOptions, Probe, frf};
use modalflex::mbs::linearise::linearise;
use modalflex::mbs::statics::{StaticOptions, solve_statics};
use std::path::Path;
use std::time::Instant;

fn load() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|_| "?".into())
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

fn repeat(default: usize) -> usize {
    std::env::var("MODALFLEX_BENCH_REPEAT")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(default)
}

/// One timed comparison: total s, per-stage sums (meshing, reduction, build, statics, sweep),
/// modes kept per wobbling mass.
type Run = (f64, [f64; 5], Vec<(String, usize)>);

/// One comparison (both variants).
fn compare_once(p: &HandParams, cache: &Path) -> Run {
    let t = Instant::now();
    let mut st = [0.0; 5];
    let mut modes = Vec::new();
    for v in [Variant::Rigid, Variant::Flexible] {
        let r = run_variant(p, Rig::Middle, v, cache, &|_| {}).expect("rig run");
        st[0] += r.timing.meshing;
        st[1] += r.timing.reduction;
        st[2] += r.timing.build;
        st[3] += r.timing.statics;
        st[4] += r.timing.sweep;
        if v == Variant::Flexible {
            modes = r
                .reduced
                .iter()
                .map(|w| (w.body.clone(), w.modes_kept))
                .collect();
        }
    }
    (t.elapsed().as_secs_f64(), st, modes)
}

fn report(name: &str, runs: &[Run], before: &str) {
    let tot = median(runs.iter().map(|r| r.0).collect());
    let stage = |i: usize| median(runs.iter().map(|r| r.1[i]).collect());
    println!(
        "{name}: median {tot:.3} s over {} run(s) | meshing {:.3} s, reduction {:.3} s, build {:.3} s, statics {:.3} s, sweep {:.3} s | modes kept {:?} | load before {before}, after {}",
        runs.len(),
        stage(0),
        stage(1),
        stage(2),
        stage(3),
        stage(4),
        runs[0].2,
        load()
    );
}

fn main() {
    let filter: Option<String> = std::env::args().skip(1).find(|a| !a.starts_with('-'));
    let want = |n: &str| filter.as_deref().is_none_or(|f| n.starts_with(f));
    let p = HandParams::defaults();
    if want("compare-cold") {
        let before = load();
        let runs: Vec<_> = (0..repeat(1))
            .map(|_| {
                let dir = tempfile::tempdir().expect("temp dir");
                compare_once(&p, dir.path())
            })
            .collect();
        report("compare-cold", &runs, &before);
    }
    if want("compare-cached") {
        let dir = tempfile::tempdir().expect("temp dir");
        compare_once(&p, dir.path());
        let before = load();
        let runs: Vec<_> = (0..repeat(3))
            .map(|_| compare_once(&p, dir.path()))
            .collect();
        report("compare-cached", &runs, &before);
    }
    if want("hand-flexible") {
        let mut p = p.clone();
        let env = |k: &str| std::env::var(k).ok().and_then(|s| s.parse::<f64>().ok());
        if let Some(h) = env("MODALFLEX_BENCH_HAND_SIZE") {
            p.set("mesh.element_size", h).expect("element size");
        }
        if let Some(f) = env("MODALFLEX_BENCH_HAND_CUTOFF") {
            p.set("reduction.cutoff", f).expect("cutoff");
        }
        println!(
            "hand-flexible: element size {} m, cutoff {} Hz, tissue E {} Pa",
            p.get("mesh.element_size").expect("key"),
            p.get("reduction.cutoff").expect("key"),
            p.get("tissue.youngs_modulus").expect("key")
        );
        let before = load();
        let dir = tempfile::tempdir().expect("temp dir");
        let files = FileLayout {
            mesh_dir: dir.path().join("meshes"),
            cache_dir: dir.path().join("cache"),
        };
        let t0 = Instant::now();
        let h = build_hand(&p, Variant::Flexible, &files).expect("hand");
        let (set, meshing, reduction) = match reduce_all(&h, &|s| eprintln!("{s}")) {
            Ok(x) => x,
            Err(e) => {
                println!("hand-flexible: not run: {e}");
                return;
            }
        };
        let mut src = MemoryFlexSource::default();
        for w in &h.wobbling_masses {
            let (rb, _) = &set.bodies[&w.body];
            let rb = rb.with_damping(w.spec.damping.clone()).expect("damping");
            src.insert(&w.body, &rb, "bench").expect("flexible body");
        }
        let t = Instant::now();
        let sys = h.model.build(dir.path(), &mut src).expect("build");
        let build = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let eq = solve_statics(&sys, &StaticOptions::default()).expect("statics");
        let statics = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let lin = linearise(&sys, &eq).expect("linearise");
        let spec = h.model.frf.as_ref().expect("frf spec");
        let probe = Probe {
            marker: sys.marker(&spec.input.marker).expect("marker"),
            direction: nalgebra::Vector3::from(spec.input.direction),
            rotational: false,
        };
        let freqs = spec.freq_hz.values().expect("freqs");
        let r = frf(&sys, &lin, &FrfOptions::driving_point(probe, freqs)).expect("frf");
        let sweep = t.elapsed().as_secs_f64();
        let modes: usize = set.bodies.values().map(|(_, i)| i.modes_kept).sum();
        println!(
            "hand-flexible: {:.1} s in all | meshing {meshing:.2} s, reduction of 16 wobbling masses {reduction:.1} s, build {build:.2} s, statics {statics:.3} s, sweep of {} frequencies {sweep:.2} s | {} bodies, {} DOFs ({} modal coordinates, {modes} fixed-interface modes kept) | load before {before}, after {}",
            t0.elapsed().as_secs_f64(),
            r.freqs_hz.len(),
            sys.bodies.len() - 1,
            sys.n_dofs(),
            sys.n_modal(),
            load()
        );
    }
}
