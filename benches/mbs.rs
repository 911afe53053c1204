//! Criterion benchmarks of the multibody solver on `models/examples/finger-flexible.toml` with
//! its three wobbling masses at soft tissue (E = 0.1 MPa, so hundreds of fixed-interface modes
//! each below 1500 Hz — about 2 000 modal coordinates in all):
//!
//! - `mbs_frf/finger_flexible_0.1MPa`: the 10–500 Hz sweep in 1 Hz steps (491 frequencies,
//!   condensed solve, rayon over frequencies); target below 50 ms on the 2-core machine;
//! - `mbs_step/finger_flexible_0.1MPa`: 100 generalised-α steps of 1e-4 s (cost per step; the
//!   real-time factor is wall time / 0.01 s).
//!
//! The reductions are cached in `target/mbs-bench-cache` (the first run reduces, which takes
//! minutes). Run with `cargo bench --features bench --bench mbs`; set `MBS_BENCH_E` (Pa) for another modulus.

use criterion::{Criterion, criterion_group, criterion_main};
use modalflex::mbs::frf::{FrfOptions, Probe, frf};
use modalflex::mbs::integrate::{IntegratorOptions, OutputKind, TransientOutput, integrate};
use modalflex::mbs::linearise::linearise;
use modalflex::mbs::model::{FileFlexSource, read_model};
use modalflex::mbs::statics::solve_statics;
use nalgebra::Vector3;
use std::path::Path;
use std::time::{Duration, Instant};

fn setup() -> (
    modalflex::mbs::System,
    modalflex::mbs::LinearModel,
    FrfOptions,
) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let path = root.join("models/examples/finger-flexible.toml");
    let mut m = read_model(&path).expect("model");
    let e: f64 = std::env::var("MBS_BENCH_E")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1e5);
    for b in &mut m.bodies {
        if let Some(r) = &mut b.reduction {
            r.material.youngs_modulus = e;
        }
    }
    let mut src = FileFlexSource {
        cache_dir: Some(root.join("target/mbs-bench-cache")),
        ..Default::default()
    };
    let t = Instant::now();
    let sys = m.build(path.parent().unwrap(), &mut src).expect("build");
    eprintln!(
        "finger-flexible at E = {e} Pa: {} modal coordinates, {} DOFs, bodies from {:?} ({:.1} s)",
        sys.n_modal(),
        sys.n_dofs(),
        src.log,
        t.elapsed().as_secs_f64()
    );
    let eq = solve_statics(&sys, &Default::default()).expect("statics");
    let lin = linearise(&sys, &eq).expect("linearise");
    let p = Probe {
        marker: sys.marker("middle.cm").unwrap(),
        direction: Vector3::y(),
        rotational: false,
    };
    let freqs: Vec<f64> = (10..=500).map(|f| f as f64).collect();
    (
        sys,
        lin,
        FrfOptions {
            input: p.clone(),
            output: p,
            freqs_hz: freqs,
        },
    )
}

fn bench(c: &mut Criterion) {
    let (sys, lin, opts) = setup();
    let mut g = c.benchmark_group("mbs_frf");
    g.sample_size(10).measurement_time(Duration::from_secs(10));
    g.bench_function("finger_flexible_0.1MPa", |b| {
        b.iter(|| frf(&sys, &lin, &opts).unwrap())
    });
    g.finish();
    let mut g = c.benchmark_group("mbs_step");
    g.sample_size(10).measurement_time(Duration::from_secs(20));
    let mut s2 = sys.clone();
    let m = s2.marker("middle.cm").unwrap();
    s2.forces.push(modalflex::mbs::ForceElement::Load(
        modalflex::mbs::PointLoad {
            name: "drive".into(),
            marker: m,
            direction: Vector3::y(),
            torque: false,
            frame: modalflex::mbs::forces::LoadFrame::World,
            signal: modalflex::mbs::Signal::Harmonic {
                amplitude: 0.01,
                freq_hz: 100.0,
                phase_deg: 0.0,
            },
        },
    ));
    let outs = vec![TransientOutput {
        name: "y".into(),
        kind: OutputKind::Displacement(m, Vector3::y()),
    }];
    let o = IntegratorOptions {
        duration_s: 0.01,
        step_s: 1e-4,
        ..Default::default()
    };
    let st = lin.state.clone();
    g.bench_function("finger_flexible_0.1MPa_100_steps", |b| {
        b.iter(|| integrate(&s2, &st, &o, &outs).unwrap())
    });
    // The same with the partial floating-frame coupling, for the cost of the full one.
    let op = IntegratorOptions {
        flexible_inertia: modalflex::mbs::integrate::FlexInertia::Partial,
        ..o.clone()
    };
    g.bench_function("finger_flexible_0.1MPa_100_steps_partial", |b| {
        b.iter(|| integrate(&s2, &st, &op, &outs).unwrap())
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
