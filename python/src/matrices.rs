//! Reduction of assembled matrices handed over from Python (scipy.sparse, dense numpy or
//! (rows, cols, vals) triplets, converted to triplets by the Python layer): the in-memory
//! counterpart of a matrix bundle (`reduce --matrices DIR`).

use std::collections::BTreeMap;

use faer::sparse::{SparseColMat, Triplet};
use modalflex::modal::build::{ReduceOptions, reduce_matrices, sha256_hex};
use modalflex::modal::interface::{self, InterfaceSpec, SetSource};
use modalflex::modal::reduced::Provenance;
use pyo3::prelude::*;

use crate::util::{Callback, f64_vec, index_vec, input};

/// One matrix as triplets: (rows, cols, vals) as int64, int64, float64 little-endian bytes.
pub type TripletBytes<'a> = (&'a [u8], &'a [u8], &'a [u8]);

/// The sparse matrix `name` (n × n) of the triplets (duplicates summed), checked: indices
/// in range, values finite, symmetric to 1e-10 of its largest entry (what a bundle's
/// Matrix Market files must satisfy too).
fn sparse(name: &str, t: TripletBytes<'_>, n: usize) -> PyResult<SparseColMat<usize, f64>> {
    let rows = index_vec(t.0, &format!("{name} rows"))?;
    let cols = index_vec(t.1, &format!("{name} cols"))?;
    let vals = f64_vec(t.2, &format!("{name} values"))?;
    if rows.len() != cols.len() || rows.len() != vals.len() {
        return Err(input(format!(
            "matrices: {name} has {} rows, {} cols and {} values; they must match",
            rows.len(),
            cols.len(),
            vals.len()
        )));
    }
    let mut trips = Vec::with_capacity(vals.len());
    for ((&i, &j), &v) in rows.iter().zip(&cols).zip(&vals) {
        if i >= n || j >= n {
            return Err(input(format!(
                "matrices: {name} entry ({i}, {j}) is outside the {n}x{n} matrix of 3 x {} nodes",
                n / 3
            )));
        }
        if !v.is_finite() {
            return Err(input(format!(
                "matrices: {name} entry ({i}, {j}) is not finite"
            )));
        }
        trips.push(Triplet::new(i, j, v));
    }
    let a = SparseColMat::try_new_from_triplets(n, n, &trips)
        .map_err(|e| input(format!("matrices: cannot build {name}: {e:?}")))?;
    // Symmetry: every stored (i, j) against (j, i), found by binary search in column i
    // (the rows of each column are sorted after the triplet conversion).
    let r = a.as_ref();
    let scale = r.val().iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let at = |i: usize, j: usize| -> f64 {
        let rows = r.row_idx_of_col_raw(j);
        rows.binary_search(&i).map_or(0.0, |p| r.val_of_col(j)[p])
    };
    for j in 0..n {
        for (&i, &v) in r.row_idx_of_col_raw(j).iter().zip(r.val_of_col(j)) {
            let d = (v - at(j, i)).abs();
            if d > 1e-10 * scale {
                return Err(input(format!(
                    "matrices: {name} is not symmetric: |{name}[{i}, {j}] - {name}[{j}, {i}]| = {d:e} (max |{name}| = {scale:e})"
                )));
            }
        }
    }
    Ok(a)
}

/// Craig–Bampton reduction of free-free K (N/m) and M (kg) over all 3·n DOFs (node-major
/// x, y, z) with `nodes` (flat x, y, z in m) and `sets` (name → node indices).
#[pyfunction]
#[pyo3(signature = (k, m, nodes, sets, interfaces, patches, max_freq, residual_vectors, damping_ratio, keep_shapes, progress=None))]
#[allow(clippy::too_many_arguments)]
pub fn reduce_matrices_native(
    py: Python<'_>,
    k: TripletBytes<'_>,
    m: TripletBytes<'_>,
    nodes: &[u8],
    sets: BTreeMap<String, Vec<i64>>,
    interfaces: Vec<(String, String)>,
    patches: Vec<(String, String)>,
    max_freq: f64,
    residual_vectors: usize,
    damping_ratio: f64,
    keep_shapes: bool,
    progress: Option<Py<PyAny>>,
) -> PyResult<crate::NativeBody> {
    let flat = f64_vec(nodes, "nodes")?;
    if flat.is_empty() || !flat.len().is_multiple_of(3) {
        return Err(input(format!(
            "matrices: nodes must be an (n, 3) array of coordinates in m, got {} values",
            flat.len()
        )));
    }
    if let Some(x) = flat.iter().find(|x| !x.is_finite()) {
        return Err(input(format!(
            "matrices: node coordinate {x} is not finite"
        )));
    }
    let nodes: Vec<[f64; 3]> = flat.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
    let n_nodes = nodes.len();
    let mut node_sets = BTreeMap::new();
    for (name, idx) in sets {
        let mut v = Vec::with_capacity(idx.len());
        for i in idx {
            match usize::try_from(i) {
                Ok(u) if u < n_nodes => v.push(u),
                _ => {
                    return Err(input(format!(
                        "matrices: set `{name}` holds node {i}, but there are {n_nodes} nodes"
                    )));
                }
            }
        }
        v.sort_unstable();
        v.dedup();
        node_sets.insert(name, v);
    }
    let cb = Callback::new(progress);
    let opts = ReduceOptions {
        max_freq_hz: max_freq,
        damping: modalflex::modal::damping::Damping::ConstantRatio {
            ratio: damping_ratio,
        },
        eigen: modalflex::modal::eigen::EigenOptions {
            progress: cb.progress(),
            ..Default::default()
        },
        keep_shapes,
        residual_vectors,
        ..Default::default()
    };
    // The provenance hash of in-memory matrices: their bytes as handed over, the nodes and
    // the sets (by name order), as a bundle's hash covers its files.
    let mut hashed: Vec<u8> =
        [k.0, k.1, k.2, m.0, m.1, m.2, nodes_bytes(&nodes).as_slice()].concat();
    for (name, v) in &node_sets {
        hashed.extend(name.as_bytes());
        hashed.extend(v.iter().flat_map(|i| (*i as u64).to_le_bytes()));
    }
    let n = 3 * n_nodes;
    let (kk, mm) = (sparse("K", k, n)?, sparse("M", m, n)?);
    let specs: Vec<InterfaceSpec> = interfaces
        .into_iter()
        .map(|(name, set)| crate::rigid_interface(name, set))
        .collect();
    let result = py.detach(|| {
        let source = SetSource {
            nodes: &nodes,
            sets: &node_sets,
            faces: Vec::new(),
        };
        let itfs = interface::resolve(&source, &patches, &specs).map_err(input)?;
        let mut prov = Provenance {
            mesh_sha256: sha256_hex(&hashed),
            hash_of: "matrices".into(),
            source: "matrices from Python".into(),
            ..Default::default()
        };
        prov.key_sha256 = opts.key(&prov.mesh_sha256, None, &itfs);
        prov.created_by = format!("modalflex {}", modalflex_version());
        reduce_matrices(
            kk.as_ref(),
            mm.as_ref(),
            nodes.clone(),
            itfs,
            None,
            None,
            prov,
            &opts,
        )
        .map_err(input)
    });
    cb.finish(result).map(|body| crate::NativeBody { body })
}

fn nodes_bytes(nodes: &[[f64; 3]]) -> Vec<u8> {
    nodes
        .iter()
        .flatten()
        .flat_map(|x| x.to_le_bytes())
        .collect()
}

/// The version of the library the package is built against (the same workspace version).
fn modalflex_version() -> &'static str {
    env!("CARGO_PKG_VERSION")
}
