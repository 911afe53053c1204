//! Criterion benchmarks of the Craig–Bampton reduction on Tet10 tubes of about 10⁴ and 10⁵
//! DOFs (the middle-phalanx cross-section, OD 18 mm, bore 8 mm, L 25 mm, soft tissue
//! E = 1 MPa, ν = 0.45, ρ = 1050 kg/m³), bone interface on the bore (rigid) and one
//! interaction-dummy sector patch (rigid), cutoff 1500 Hz:
//!
//! - `cb/constraint_modes_*`: LDLᵀ of K̂_II and the 12-column block solve;
//! - `cb/eigen_*`: every fixed-interface mode below 1500 Hz (inertia-checked);
//! - `cb/reduce_*`: the whole reduction from assembled K, M (spiders, both of the above, the
//!   refinement step, reduced matrices, shapes, orthonormal basis, mass properties).
//!
//! `cargo bench --features bench --bench cb` (all), `-- 1e4` (the small case only; the 1e5 case takes about
//! ten minutes per benchmark on 2 cores). The scipy Craig–Bampton comparison is
//! `benches/compare/cb_scipy.py` (see benches/compare/README.md).

use criterion::{Criterion, criterion_group, criterion_main};
use modalflex::fe::{AssemblyPlan, DofMap, Material};
use modalflex::mesh::generate::{TubeSpec, tube};
use modalflex::mesh::{ElementOrder, TetMesh};
use modalflex::modal::build::{ReduceOptions, reduce_matrices};
use modalflex::modal::craig_bampton::{
    HatSystem, SpiderTransform, common_pattern, constraint_modes,
};
use modalflex::modal::eigen::{EigenOptions, ModeSelection, solve};
use modalflex::modal::interface::{self, InterfaceSpec, SetSource};
use modalflex::modal::reduced::Provenance;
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

/// (label, element size): about 1.1·10⁴ and 1.0·10⁵ DOFs.
const CASES: [(&str, f64); 2] = [("1e4", 0.003), ("1e5", 0.0013)];

fn bench_cb(c: &mut Criterion) {
    let mut g = c.benchmark_group("cb");
    g.sample_size(10).measurement_time(Duration::from_secs(20));
    let mat = Material::new(1e6, 0.45, 1050.0).expect("material");
    for (label, size) in CASES {
        let mesh = tube_mesh(size);
        let (k, m) = AssemblyPlan::new(&mesh, &DofMap::all_free(mesh.n_nodes()))
            .and_then(|p| p.assemble(&mat))
            .expect("assembly");
        let specs = [
            InterfaceSpec::parse("bone=bore:rigid").unwrap(),
            InterfaceSpec::parse("dummy=dummy:rigid").unwrap(),
        ];
        let patches = [(
            "dummy".to_string(),
            "sector:-36.87,36.87,0.0095,0.0155".to_string(),
        )];
        let itfs =
            interface::resolve(&SetSource::from_mesh(&mesh), &patches, &specs).expect("interfaces");
        let (kc, mc) = common_pattern(k.as_ref(), m.as_ref()).unwrap();
        let t = SpiderTransform::new(mesh.nodes(), &itfs).unwrap();
        let hat = HatSystem::new(&t, kc.as_ref(), mc.as_ref()).unwrap();
        eprintln!(
            "cb {label}: {} DOFs free-free, {} interior",
            3 * mesh.n_nodes(),
            t.n_interior()
        );
        g.bench_function(format!("constraint_modes_{label}"), |b| {
            b.iter(|| constraint_modes(&hat, faer::Par::rayon(0)).unwrap())
        });
        g.bench_function(format!("eigen_{label}"), |b| {
            b.iter(|| {
                solve(
                    hat.kii.as_ref(),
                    hat.mii.as_ref(),
                    ModeSelection::BelowFrequency { max_hz: 1500.0 },
                    &EigenOptions::default(),
                )
                .unwrap()
            })
        });
        g.bench_function(format!("reduce_{label}"), |b| {
            b.iter(|| {
                reduce_matrices(
                    k.as_ref(),
                    m.as_ref(),
                    mesh.nodes().to_vec(),
                    itfs.clone(),
                    None,
                    Some(mat),
                    Provenance::default(),
                    &ReduceOptions::default(),
                )
                .unwrap()
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench_cb);
criterion_main!(benches);
