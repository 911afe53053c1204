//! Fill-reducing orderings of the shared pattern of K and M for the shifted LDLᵀ.
//!
//! faer orders with AMD on the scalar DOF graph. On 3D solid meshes a nested dissection of
//! the *node* graph does better (George 1973; Karypis & Kumar, SIAM J. Sci. Comput. 20
//! (1998) 359–392): the DOFs of a node have identical columns, so the graph is first
//! compressed to supervariables (one per node, weighted by its number of free DOFs), ordered
//! by METIS's `METIS_NodeND`, and expanded back with the DOFs of a node kept together, which
//! also gives the supernodal factorisation dense 3-wide blocks. Measured on the Gmsh tubes of
//! the eigen-speed study of 2026-12-16 (see `benches/compare/README.md`): the nested dissection factors faster
//! than AMD at every size from 6k DOFs up and stores fewer factor values from ~15k up.

// Index loops over supervariables mirror the CSR arrays METIS takes.
#![allow(clippy::needless_range_loop)]

use faer::sparse::SymbolicSparseColMatRef;

use super::eigen::EigenError;

/// Which fill-reducing ordering the shifted factorisations use.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub enum FillOrdering {
    /// faer's approximate minimum degree on the scalar DOF graph.
    Amd,
    /// METIS nested dissection of the compressed (node) graph (the default).
    #[default]
    NestedDissection,
}

/// The nested-dissection permutation of a symmetric pattern as (fwd, inv): position i of
/// the permuted matrix holds row/column fwd\[i\] of the original, inv\[fwd\[i\]\] = i.
pub(crate) fn nested_dissection(
    a: SymbolicSparseColMatRef<'_, usize>,
) -> Result<(Vec<usize>, Vec<usize>), EigenError> {
    let n = a.ncols();
    if n == 0 {
        return Ok((Vec::new(), Vec::new()));
    }
    let rows = |j: usize| -> &[usize] {
        let start = a.col_ptr()[j];
        let len = a.col_nnz().map_or(a.col_ptr()[j + 1] - start, |nz| nz[j]);
        &a.row_idx()[start..start + len]
    };
    // Supervariables: runs of consecutive columns with identical row patterns.
    let mut sv_of = vec![0usize; n];
    let mut sv_start = vec![0usize];
    for j in 1..n {
        if rows(j) != rows(j - 1) {
            sv_start.push(j);
        }
        sv_of[j] = sv_start.len() - 1;
    }
    let nsv = sv_start.len();
    sv_start.push(n);
    // Symmetrised supervariable graph without self loops.
    let mut pairs: Vec<(u32, u32)> = Vec::new();
    for s in 0..nsv {
        for &i in rows(sv_start[s]) {
            let t = sv_of[i];
            if t != s {
                pairs.push((s as u32, t as u32));
                pairs.push((t as u32, s as u32));
            }
        }
    }
    pairs.sort_unstable();
    pairs.dedup();
    let too_big = |what: &str| EigenError::Factorization(format!("{what} too large for METIS"));
    let mut xadj: Vec<i32> = Vec::with_capacity(nsv + 1);
    let mut adjncy: Vec<i32> = Vec::with_capacity(pairs.len());
    xadj.push(0);
    let mut p = 0usize;
    for s in 0..nsv {
        while p < pairs.len() && pairs[p].0 as usize == s {
            adjncy.push(i32::try_from(pairs[p].1).map_err(|_| too_big("graph"))?);
            p += 1;
        }
        xadj.push(i32::try_from(adjncy.len()).map_err(|_| too_big("graph"))?);
    }
    let mut vwgt: Vec<i32> = (0..nsv)
        .map(|s| (sv_start[s + 1] - sv_start[s]) as i32)
        .collect();
    let mut nv = i32::try_from(nsv).map_err(|_| too_big("matrix"))?;
    let mut options = [0i32; metis_sys::METIS_NOPTIONS as usize];
    let mut perm = vec![0i32; nsv];
    let mut iperm = vec![0i32; nsv];
    // SAFETY: every array has the length METIS_NodeND reads or writes (xadj nsv+1, adjncy
    // xadj[nsv], vwgt/perm/iperm nsv, options METIS_NOPTIONS); the graph is symmetric and
    // loop-free with 0-based indices in range, as METIS requires. METIS keeps no pointer
    // after returning.
    let status = unsafe {
        metis_sys::METIS_SetDefaultOptions(options.as_mut_ptr());
        metis_sys::METIS_NodeND(
            &mut nv,
            xadj.as_mut_ptr(),
            adjncy.as_mut_ptr(),
            vwgt.as_mut_ptr(),
            options.as_mut_ptr(),
            perm.as_mut_ptr(),
            iperm.as_mut_ptr(),
        )
    };
    if status != metis_sys::rstatus_et_METIS_OK {
        return Err(EigenError::Factorization(format!(
            "METIS nested dissection failed (status {status})"
        )));
    }
    // METIS: the vertex eliminated i-th is perm[i] (with iperm in its place the 15k-DOF tube
    // stored 142 M factor values instead of 4.6 M).
    let mut fwd = Vec::with_capacity(n);
    for &s in &perm {
        let s = s as usize;
        fwd.extend(sv_start[s]..sv_start[s + 1]);
    }
    let mut inv = vec![0usize; n];
    for (i, &f) in fwd.iter().enumerate() {
        inv[f] = i;
    }
    Ok((fwd, inv))
}
