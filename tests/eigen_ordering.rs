//! The nested-dissection ordering (METIS on the node graph) against faer's AMD: the same
//! pencil must give the same eigenvalues and the same inertia counts whatever the ordering;
//! only the factor size may differ.

use modalflex::fe::{DofMap, Material, assemble};
use modalflex::mesh::ElementOrder;
use modalflex::mesh::generate::{TubeSpec, tube};
use modalflex::modal::eigen::{EigenOptions, ModeSelection, hz_to_lambda, solve};
use modalflex::modal::ordering::FillOrdering;
use modalflex::modal::shift::ShiftAnalysis;

#[test]
fn nested_dissection_gives_the_eigenvalues_and_inertia_of_amd() {
    // A soft Tet10 tube clamped at its bore: about 30 modes below 1500 Hz, several shifts.
    let mesh = tube(&TubeSpec {
        outer_diameter: 0.018,
        inner_diameter: 0.008,
        length: 0.025,
        size: 0.004,
        order: ElementOrder::Tet10,
    })
    .unwrap();
    let dm = DofMap::fixing_sets(&mesh, &["bore"]).unwrap();
    let (k, m) = assemble(&mesh, &Material::new(4e5, 0.45, 1050.0).unwrap(), &dm).unwrap();

    // Inertia at shifts spread over the spectrum, including one beyond the cutoff.
    let amd = ShiftAnalysis::with_ordering(k.as_ref(), m.as_ref(), FillOrdering::Amd).unwrap();
    let nd = ShiftAnalysis::with_ordering(k.as_ref(), m.as_ref(), FillOrdering::NestedDissection)
        .unwrap();
    assert_eq!(nd.ordering(), FillOrdering::NestedDissection);
    for f_hz in [100.0, 700.0, 1500.0, 4000.0] {
        let s = hz_to_lambda(f_hz);
        let (a, b) = (
            amd.factor(s, faer::Par::Seq).unwrap(),
            nd.factor(s, faer::Par::Seq).unwrap(),
        );
        assert_eq!(a.negative_pivots, b.negative_pivots, "inertia at {f_hz} Hz");
    }

    let sel = ModeSelection::BelowFrequency { max_hz: 1500.0 };
    let run = |ordering| {
        solve(
            k.as_ref(),
            m.as_ref(),
            sel,
            &EigenOptions {
                ordering,
                slice_modes: 10,
                ..Default::default()
            },
        )
        .unwrap()
    };
    let (ea, en) = (run(FillOrdering::Amd), run(FillOrdering::NestedDissection));
    assert_eq!(ea.sturm_count, en.sturm_count);
    assert!(ea.sturm_count.unwrap() > 20, "{:?}", ea.sturm_count);
    assert_eq!(ea.len(), en.len());
    for (i, (a, b)) in ea.eigenvalues.iter().zip(&en.eigenvalues).enumerate() {
        assert!(
            (a - b).abs() <= 1e-10 * a.abs(),
            "mode {i}: AMD {a:e}, ND {b:e}, rel {:e}",
            (a - b).abs() / a.abs()
        );
    }
}
