//! Criterion benchmarks of the two costly stages on Tet10 tube meshes of about 10⁴ and 10⁵
//! DOFs (the middle-phalanx cross-section, OD 18 mm, bore 8 mm, L 25 mm, bore clamped, soft
//! tissue E = 1 MPa, ν = 0.45, ρ = 1050 kg/m³):
//!
//! - `assembly/*`: K and M by a prepared [`AssemblyPlan`] (pattern and colouring reused, as
//!   when only the material changes), and the whole assembly including the plan;
//! - `eigen/*`: the complete solution below 1500 Hz, inertia proof included.
//!
//! Run with `cargo bench --features bench --bench fe_modal`; `-- assembly` or `-- eigen` selects a group.
//! The scipy/scikit-fem comparison on identical matrices is `benches/compare/run.sh`.

use criterion::{Criterion, criterion_group, criterion_main};
use modalflex::fe::{AssemblyPlan, DofMap, Material};
use modalflex::mesh::generate::{TubeSpec, tube};
use modalflex::mesh::{ElementOrder, TetMesh};
use modalflex::modal::eigen::{EigenOptions, ModeSelection, solve};
use std::time::Duration;

fn tube_mesh(size: f64) -> TetMesh {
    tube(&TubeSpec {
        outer_diameter: 0.018,
        inner_diameter: 0.008,
        length: 0.025,
        size,
        order: ElementOrder::Tet10,
    })
    .expect("tube mesh")
}

/// (label, element size): about 1.1·10⁴ and 1.0·10⁵ free DOFs.
const CASES: [(&str, f64); 2] = [("1e4", 0.003), ("1e5", 0.0013)];

fn material() -> Material {
    Material::new(1e6, 0.45, 1050.0).expect("material")
}

fn bench_assembly(c: &mut Criterion) {
    let mut g = c.benchmark_group("assembly");
    g.sample_size(10).measurement_time(Duration::from_secs(10));
    for (label, size) in CASES {
        let mesh = tube_mesh(size);
        let dm = DofMap::fixing_sets(&mesh, &["bore"]).expect("bore");
        let plan = AssemblyPlan::new(&mesh, &dm).expect("plan");
        let mat = material();
        eprintln!(
            "assembly {label}: {} free DOFs, {} elements",
            dm.n_free(),
            mesh.n_elements()
        );
        g.bench_function(format!("values_{label}dofs"), |b| {
            b.iter(|| plan.assemble(&mat).expect("assemble"))
        });
        g.bench_function(format!("plan_and_values_{label}dofs"), |b| {
            b.iter(|| {
                AssemblyPlan::new(&mesh, &dm)
                    .expect("plan")
                    .assemble(&mat)
                    .expect("assemble")
            })
        });
    }
    g.finish();
}

fn bench_eigen(c: &mut Criterion) {
    let mut g = c.benchmark_group("eigen");
    g.sample_size(10).measurement_time(Duration::from_secs(30));
    for (label, size) in CASES {
        let mesh = tube_mesh(size);
        let dm = DofMap::fixing_sets(&mesh, &["bore"]).expect("bore");
        let (k, m) = AssemblyPlan::new(&mesh, &dm)
            .expect("plan")
            .assemble(&material())
            .expect("assemble");
        let sel = ModeSelection::BelowFrequency { max_hz: 1500.0 };
        let opts = EigenOptions::default();
        let once = solve(k.as_ref(), m.as_ref(), sel, &opts).expect("modes");
        eprintln!(
            "eigen {label}: {} free DOFs, {} modes below 1500 Hz, {} shifts, {} factorisations",
            dm.n_free(),
            once.len(),
            once.stats.shifts_hz.len(),
            once.stats.factorizations
        );
        g.bench_function(format!("below_1500hz_{label}dofs"), |b| {
            b.iter(|| solve(k.as_ref(), m.as_ref(), sel, &opts).expect("modes"))
        });
    }
    g.finish();
}

criterion_group!(benches, bench_assembly, bench_eigen);
criterion_main!(benches);
