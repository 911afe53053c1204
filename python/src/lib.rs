//! The native part of the Python package `modalflex` (module `modalflex._native`).
//!
//! It hands plain Python values (floats, lists, dicts, bytes) across; the Python layer
//! (`modalflex/__init__.py`) turns them into numpy arrays and raises the package's
//! exception classes. Errors leave here as `NativeError(kind, message)` with the message of
//! the command-line tool and `kind` one of `input` (a bad value or file content) or `file`
//! (a file that cannot be read or written). Long work runs with the GIL released.

mod hand;
mod matrices;
mod util;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use modalflex::fe::{AssemblyPlan, DofMap, Material};
use modalflex::mesh::generate::{TubeSpec, tube};
use modalflex::mesh::{ElementOrder, TetMesh, gmsh};
use modalflex::modal::ReducedBody;
use modalflex::modal::build::{ReductionSpec, sha256_hex};
use modalflex::modal::damping::Damping;
use modalflex::modal::eigen::{self, EigenOptions, ModeSelection};
use modalflex::modal::frf;
use modalflex::modal::interface::{InterfaceSpec, Spider, Weighting};
use modalflex::modal::mfb::{self, ReadOptions};
use modalflex::modal::participation;
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};

use util::{Callback, NativeError, c64_bytes, err, f64_bytes, input, kind_of};

/// A tetrahedral mesh (Tet4 or Tet10) with its named node sets.
#[pyclass(module = "modalflex._native")]
#[derive(Clone)]
struct NativeMesh {
    mesh: TetMesh,
}

#[pymethods]
impl NativeMesh {
    /// Node coordinates (m), flat x0, y0, z0, x1, …
    fn nodes_flat(&self) -> Vec<f64> {
        self.mesh.nodes().iter().flatten().copied().collect()
    }
    /// Connectivity, flat, `nodes_per_element` zero-based node indices per element.
    fn elements_flat(&self) -> Vec<usize> {
        self.mesh.elements().to_vec()
    }
    /// 4 (Tet4) or 10 (Tet10).
    fn nodes_per_element(&self) -> usize {
        self.mesh.nodes_per_element()
    }
    /// Named node sets: name → sorted zero-based node indices.
    fn node_sets(&self) -> BTreeMap<String, Vec<usize>> {
        self.mesh.node_sets().clone()
    }
    /// Writes the mesh as Gmsh MSH 4.1 (atomically).
    fn write(&self, path: PathBuf) -> PyResult<()> {
        gmsh::write_msh41(&self.mesh, &path).map_err(|e| err("file", e))
    }
    /// The MSH 4.1 bytes of the mesh (for pickling).
    fn to_bytes<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyBytes>> {
        let b = gmsh::msh41_bytes(&self.mesh).map_err(input)?;
        Ok(PyBytes::new(py, &b))
    }
}

/// A tube along z from 0 to `length` (m) with its sets (`bore`, `outer`, …).
#[pyfunction]
fn tube_mesh(
    py: Python<'_>,
    outer_diameter: f64,
    inner_diameter: f64,
    length: f64,
    size: f64,
    order: usize,
) -> PyResult<NativeMesh> {
    let order = ElementOrder::from_degree(order).map_err(input)?;
    let spec = TubeSpec {
        outer_diameter,
        inner_diameter,
        length,
        size,
        order,
    };
    let mesh = py.detach(|| tube(&spec)).map_err(input)?;
    Ok(NativeMesh { mesh })
}

/// Reads a Gmsh MSH file (4.1 or 2.2 ASCII).
#[pyfunction]
fn read_mesh(py: Python<'_>, path: PathBuf) -> PyResult<NativeMesh> {
    let mesh = py
        .detach(|| gmsh::read_msh(&path))
        .map_err(|e| err(kind_of(&path), e))?;
    Ok(NativeMesh { mesh })
}

/// A mesh from MSH 4.1 bytes (the inverse of `NativeMesh.to_bytes`).
#[pyfunction]
fn mesh_from_bytes(bytes: &[u8]) -> PyResult<NativeMesh> {
    let text = std::str::from_utf8(bytes).map_err(input)?;
    let (mesh, _) = gmsh::parse_msh(text, "<bytes>").map_err(input)?;
    Ok(NativeMesh { mesh })
}

/// Every mode below `max_freq` (Hz) with the nodes of the `fix` sets clamped, and the
/// effective masses of the six rigid base motions about `about` (m; default the mean of the
/// fixed nodes, of all nodes when none is fixed), as `modalflex modes` computes them.
///
/// Returns a dict: `frequencies_hz` (f64 bytes), `sturm_count`, `free_dofs`, `dofs` (the
/// (node, component) of each free DOF, flat), `shapes` (f64 bytes, column-major
/// free DOFs × modes, M-orthonormal; `None` unless `shapes`), `participation` and
/// `effective_mass` (f64 bytes, row-major modes × 6: x, y, z translations in √kg and kg,
/// rx, ry, rz rotations in √kg·m and kg·m²), `moving_mass` (6 values, kg and kg·m²) and
/// `about` (m).
#[pyfunction]
#[pyo3(signature = (mesh, youngs, poisson, density, fix, max_freq, shapes=false, about=None, progress=None))]
#[allow(clippy::too_many_arguments)]
fn modes<'py>(
    py: Python<'py>,
    mesh: &NativeMesh,
    youngs: f64,
    poisson: f64,
    density: f64,
    fix: Vec<String>,
    max_freq: f64,
    shapes: bool,
    about: Option<[f64; 3]>,
    progress: Option<Py<PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let material = Material::new(youngs, poisson, density).map_err(input)?;
    if let Some(p) = about
        && p.iter().any(|x| !x.is_finite())
    {
        return Err(input(format!("about: {p:?} is not a finite point (m)")));
    }
    let mesh = &mesh.mesh;
    let cb = Callback::new(progress);
    let opts = EigenOptions {
        progress: cb.progress(),
        ..Default::default()
    };
    let solved = py.detach(|| {
        let names: Vec<&str> = fix.iter().map(String::as_str).collect();
        let dofmap = DofMap::fixing_sets(mesh, &names).map_err(input)?;
        if dofmap.n_free() == 0 {
            return Err(input(format!(
                "fix: the sets {fix:?} hold every node: no free DOF left"
            )));
        }
        let plan = AssemblyPlan::new(mesh, &dofmap).map_err(input)?;
        let (k, m) = plan.assemble(&material).map_err(input)?;
        cb.say(&format!(
            "assembled K and M: {} free DOFs, {} non-zeros each",
            dofmap.n_free(),
            plan.nnz()
        ));
        let modes = eigen::solve(
            k.as_ref(),
            m.as_ref(),
            ModeSelection::BelowFrequency { max_hz: max_freq },
            &opts,
        )
        .map_err(input)?;
        let about = about.unwrap_or_else(|| mean_position(mesh, &dofmap));
        let influence = dofmap.rigid_influence(mesh.nodes(), about).map_err(input)?;
        let part = participation(
            m.as_ref(),
            modes.shapes.as_ref(),
            influence.as_ref(),
            opts.par,
        )
        .map_err(input)?;
        Ok((modes, dofmap, part, about))
    });
    let (modes, dofmap, part, about) = cb.finish(solved)?;
    let d = PyDict::new(py);
    d.set_item("frequencies_hz", f64_bytes(py, modes.frequencies_hz()))?;
    d.set_item("sturm_count", modes.sturm_count)?;
    d.set_item("free_dofs", dofmap.n_free())?;
    let dofs: Vec<usize> = (0..dofmap.n_free())
        .flat_map(|i| {
            let (n, c) = dofmap.node_component(i).expect("free DOF");
            [n, c]
        })
        .collect();
    d.set_item("dofs", dofs)?;
    let sh = &modes.shapes;
    if shapes {
        let flat = (0..sh.ncols()).flat_map(|j| (0..sh.nrows()).map(move |i| sh[(i, j)]));
        d.set_item("shapes", f64_bytes(py, flat))?;
    } else {
        d.set_item("shapes", py.None())?;
    }
    let rows = |a: &faer::Mat<f64>| -> Vec<f64> {
        (0..a.nrows())
            .flat_map(|i| (0..a.ncols()).map(move |c| (i, c)))
            .map(|(i, c)| a[(i, c)])
            .collect()
    };
    d.set_item("participation", f64_bytes(py, rows(&part.factors)))?;
    d.set_item("effective_mass", f64_bytes(py, rows(&part.effective_mass)))?;
    d.set_item("moving_mass", part.moving_mass.clone())?;
    d.set_item("about", about)?;
    Ok(d)
}

/// Mean coordinates (m) of the fixed nodes, or of all nodes when none is fixed: the point the
/// CLI's effective-inertia report turns the base about by default.
fn mean_position(mesh: &TetMesh, dofmap: &DofMap) -> [f64; 3] {
    let mut fixed: Vec<usize> = (0..mesh.n_nodes())
        .filter(|&n| dofmap.is_node_fixed(n))
        .collect();
    if fixed.is_empty() {
        fixed = (0..mesh.n_nodes()).collect();
    }
    // Summed as x / n term by term, as the CLI does, so the two points agree to the bit.
    let mut c = [0.0; 3];
    for &n in &fixed {
        for (ci, x) in c.iter_mut().zip(mesh.nodes()[n]) {
            *ci += x / fixed.len() as f64;
        }
    }
    c
}

/// A rigid (RBE2) interface on a node set with the spider at the set's centroid: the
/// interfaces the Python `reduce` builds.
fn rigid_interface(name: String, set: String) -> InterfaceSpec {
    InterfaceSpec {
        name,
        set,
        spider: Spider::Rigid,
        weighting: Weighting::default(),
        position: None,
    }
}

/// A reduced flexible body (Craig–Bampton, optionally with residual vectors).
#[pyclass(module = "modalflex._native")]
#[derive(Clone)]
struct NativeBody {
    body: ReducedBody,
}

#[pymethods]
impl NativeBody {
    /// Mass (kg).
    fn mass(&self) -> f64 {
        self.body.mass_kg()
    }
    /// Centre of mass (m, mesh frame).
    fn com(&self) -> [f64; 3] {
        self.body.center_of_mass()
    }
    /// Inertia tensor about the centre of mass, mesh axes (kg·m²).
    fn inertia(&self) -> [[f64; 3]; 3] {
        self.body.inertia_about_com()
    }
    /// Fixed-interface frequencies (Hz).
    fn fixed_interface_frequencies_hz(&self) -> Vec<f64> {
        self.body.fixed_interface_frequencies_hz()
    }
    /// Frequencies of the orthonormal basis (Hz; rigid modes at 0).
    fn orthonormal_frequencies_hz(&self) -> Vec<f64> {
        self.body.orthonormal_frequencies_hz()
    }
    /// Reduced coordinates.
    fn n_coordinates(&self) -> usize {
        self.body.n_coordinates()
    }
    /// Reduced stiffness, flat column-major (n × n).
    fn stiffness_flat(&self) -> Vec<f64> {
        let k = self.body.stiffness_matrix();
        (0..k.ncols())
            .flat_map(|j| (0..k.nrows()).map(move |i| k[(i, j)]))
            .collect()
    }
    /// Reduced mass, flat column-major (n × n).
    fn mass_flat(&self) -> Vec<f64> {
        let m = self.body.mass_matrix();
        (0..m.ncols())
            .flat_map(|j| (0..m.nrows()).map(move |i| m[(i, j)]))
            .collect()
    }
    /// Interface names in their order in the reduced coordinates.
    fn interfaces(&self) -> Vec<String> {
        self.body
            .interfaces()
            .iter()
            .map(|i| i.name.clone())
            .collect()
    }
    /// Writes the body as a `.mfb` file (atomically).
    fn save(&self, py: Python<'_>, path: PathBuf) -> PyResult<()> {
        py.detach(|| mfb::write(&self.body, &path))
            .map_err(|e| err("file", e))
    }
    /// The body's `.mfb` bytes (for pickling: a body travels as its file).
    fn to_bytes<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyBytes>> {
        static COUNTER: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
        let n = COUNTER.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let path =
            std::env::temp_dir().join(format!("modalflex-pickle-{}-{n}.mfb", std::process::id()));
        let bytes = py
            .detach(|| {
                mfb::write(&self.body, &path).map_err(|e| e.to_string())?;
                let b = std::fs::read(&path).map_err(|e| e.to_string());
                let _ = std::fs::remove_file(&path);
                b
            })
            .map_err(|e| err("file", e))?;
        Ok(PyBytes::new(py, &bytes))
    }

    /// The body's material (Young's modulus in Pa, Poisson's ratio, density in kg/m³);
    /// `None` for a body made from matrices.
    fn material(&self) -> Option<(f64, f64, f64)> {
        self.body
            .material()
            .map(|m| (m.youngs_modulus, m.poisson_ratio, m.density))
    }
    /// The frequency (Hz) below which the kept modes are complete: the cutoff, scaled by
    /// √((E′/E)/(ρ′/ρ)) after `with_material`.
    fn effective_cutoff_hz(&self) -> f64 {
        self.body.effective_cutoff_hz()
    }
    /// The same body for Young's modulus `youngs` (Pa) and density `density` (kg/m³), the
    /// same Poisson's ratio: the reduced K scaled by E′/E, M by ρ′/ρ, no re-solve.
    fn with_material(&self, youngs: f64, density: f64) -> PyResult<NativeBody> {
        let body = self.body.with_material(youngs, density).map_err(input)?;
        Ok(NativeBody { body })
    }
    /// Receptances of the reduced body at `freqs` (Hz) with the interfaces `fix` held: the
    /// response at each of `dofs` (`NAME:DIR`, the first the drive) to a unit load at
    /// `dofs[0]`, as complex bytes row-major (frequencies × DOFs), m/N, rad/(N·m) or across.
    /// `loss_factor` replaces the body's damping by K → K(1 + iη), as `frf --loss-factor`.
    #[pyo3(signature = (fix, dofs, freqs, loss_factor=None))]
    fn frf<'py>(
        &self,
        py: Python<'py>,
        fix: Vec<String>,
        dofs: Vec<String>,
        freqs: Vec<f64>,
        loss_factor: Option<f64>,
    ) -> PyResult<Bound<'py, PyBytes>> {
        if let Some(f) = freqs.iter().find(|f| !(f.is_finite() && **f >= 0.0)) {
            return Err(input(format!(
                "freq_hz: every frequency must be a finite number >= 0 Hz, got {f}"
            )));
        }
        let itfs = self.body.interfaces();
        let fixed = frf::interface_indices(itfs, &fix).map_err(|e| input(format!("fix: {e}")))?;
        let idx = dofs
            .iter()
            .enumerate()
            .map(|(i, d)| {
                let what = if i == 0 { "drive" } else { "response" };
                frf::parse_dof(itfs, d).map_err(|e| input(format!("{what}: {e}")))
            })
            .collect::<PyResult<Vec<usize>>>()?;
        let damping = match loss_factor {
            Some(eta) => Damping::LossFactor { eta },
            None => self.body.damping().clone(),
        };
        damping
            .validate()
            .map_err(|e| input(format!("loss_factor: {e}")))?;
        let h = py
            .detach(|| frf::reduced_receptance(&self.body, &fixed, &idx, &freqs, &damping))
            .map_err(input)?;
        // Column 0 of each receptance matrix: every DOF's response to the unit drive load.
        let mut out = Vec::with_capacity(freqs.len() * idx.len());
        for (f, m) in freqs.iter().zip(&h) {
            for j in 0..m.nrows() {
                let z = m[(j, 0)];
                if !(z.re.is_finite() && z.im.is_finite()) {
                    return Err(input(format!("the receptance at {f} Hz is not finite")));
                }
                out.push(z);
            }
        }
        Ok(c64_bytes(py, &out))
    }
}

/// A body from `.mfb` bytes (the inverse of `NativeBody.to_bytes`; every array checked).
#[pyfunction]
fn body_from_bytes(bytes: &[u8]) -> PyResult<NativeBody> {
    let body = mfb::from_bytes(bytes, "<bytes>", &ReadOptions::default()).map_err(input)?;
    Ok(NativeBody { body })
}

/// Reads a `.mfb` body file (every array checked against its SHA-256).
#[pyfunction]
fn load_body(py: Python<'_>, path: PathBuf) -> PyResult<NativeBody> {
    let body = py
        .detach(|| mfb::read(&path, &ReadOptions::default()))
        .map_err(|e| err(kind_of(&path), e))?;
    Ok(NativeBody { body })
}

/// Craig–Bampton reduction of `mesh`: `interfaces` maps interface names to node sets (rigid
/// spiders, RBE2), `patches` defines extra node sets by selector (`box:…`, `sector:…`).
#[pyfunction]
///
/// With `cache` (a folder) the body is read from `cache/<reduction key>.mfb` when a
/// reduction with the same key (mesh, material, interfaces, cutoff, options) is there, else
/// reduced and written there (atomically, so parallel workers can share the folder); the
/// second value says whether it came from the cache.
#[pyo3(signature = (mesh, interfaces, patches, youngs, poisson, density, max_freq, residual_vectors, damping_ratio, keep_shapes, progress=None, cache=None))]
#[allow(clippy::too_many_arguments)]
fn reduce(
    py: Python<'_>,
    mesh: &NativeMesh,
    interfaces: Vec<(String, String)>,
    patches: BTreeMap<String, String>,
    youngs: f64,
    poisson: f64,
    density: f64,
    max_freq: f64,
    residual_vectors: usize,
    damping_ratio: f64,
    keep_shapes: bool,
    progress: Option<Py<PyAny>>,
    cache: Option<PathBuf>,
) -> PyResult<(NativeBody, bool)> {
    let material = Material::new(youngs, poisson, density).map_err(input)?;
    let spec = ReductionSpec {
        mesh: PathBuf::from("<memory>"),
        material,
        patches,
        interfaces: interfaces
            .into_iter()
            .map(|(name, set)| rigid_interface(name, set))
            .collect(),
        max_freq_hz: max_freq,
        damping: Damping::ConstantRatio {
            ratio: damping_ratio,
        },
        // The CLI's `reduce` defaults: refined modes, shapes kept unless asked not to.
        keep_shapes,
        refine: true,
        invariants: true,
        residual_vectors,
    };
    let cb = Callback::new(progress);
    let eigen = EigenOptions {
        progress: cb.progress(),
        ..Default::default()
    };
    let mesh = &mesh.mesh;
    let body = py.detach(|| {
        let sha = sha256_hex(&gmsh::msh41_bytes(mesh).map_err(input)?);
        let Some(dir) = &cache else {
            let body = spec.reduce_mesh_in_memory(mesh, &sha, &eigen);
            return body.map(|b| (b, false)).map_err(input);
        };
        std::fs::create_dir_all(dir).map_err(|e| {
            err(
                "file",
                format!("cache: cannot create the folder {}: {e}", dir.display()),
            )
        })?;
        let key = spec.key_for(mesh, &sha).map_err(input)?;
        let file = dir.join(format!("{key}.mfb"));
        let r = spec.reduce_cached_in_memory(mesh, &sha, &file, &eigen);
        if let Ok((_, hit)) = &r {
            cb.say(&format!(
                "{} {}",
                if *hit {
                    "read from the cache"
                } else {
                    "reduced and cached in"
                },
                file.display()
            ));
        }
        r.map_err(input)
    });
    cb.finish(body)
        .map(|(body, hit)| (NativeBody { body }, hit))
}

/// Runs a model file (TOML) into `output` (created if missing); returns the summary JSON.
#[pyfunction]
fn run(py: Python<'_>, model: PathBuf, output: PathBuf) -> PyResult<String> {
    let summary = py
        .detach(|| {
            std::fs::create_dir_all(&output)?;
            modalflex::mbs::run::run_file(&model, &output).map_err(std::io::Error::other)
        })
        .map_err(|e| err(kind_of(&model), e))?;
    Ok(summary.to_string())
}

/// Runs a model given as JSON text (a Python dict): converted to TOML text and read by the
/// model parser as a file named `<model dict>` would be (its messages quote that text);
/// relative paths in it are resolved against `base_dir`. Returns the summary JSON.
#[pyfunction]
fn run_dict(py: Python<'_>, json: String, base_dir: PathBuf, output: PathBuf) -> PyResult<String> {
    let value: serde_json::Value =
        serde_json::from_str(&json).map_err(|e| input(format!("model dict: {e}")))?;
    let text = toml::to_string(&value).map_err(|e| {
        input(format!(
            "model dict: not expressible as TOML ({e}); use tables, arrays, strings, numbers and booleans (no None)"
        ))
    })?;
    let name = Path::new("<model dict>");
    let model = modalflex::mbs::model::parse_model(&text, name).map_err(input)?;
    let summary = py.detach(|| {
        std::fs::create_dir_all(&output).map_err(|e| {
            err(
                "file",
                format!("cannot create the output folder {}: {e}", output.display()),
            )
        })?;
        let mut flex = modalflex::mbs::model::FileFlexSource::default();
        modalflex::mbs::run::run_model(&model, &base_dir, &output, &mut flex, 0.0).map_err(input)
    })?;
    Ok(summary.to_string())
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("NativeError", m.py().get_type::<NativeError>())?;
    m.add_class::<NativeMesh>()?;
    m.add_class::<NativeBody>()?;
    m.add_function(wrap_pyfunction!(tube_mesh, m)?)?;
    m.add_function(wrap_pyfunction!(read_mesh, m)?)?;
    m.add_function(wrap_pyfunction!(mesh_from_bytes, m)?)?;
    m.add_function(wrap_pyfunction!(modes, m)?)?;
    m.add_function(wrap_pyfunction!(reduce, m)?)?;
    m.add_function(wrap_pyfunction!(load_body, m)?)?;
    m.add_function(wrap_pyfunction!(body_from_bytes, m)?)?;
    m.add_function(wrap_pyfunction!(hand::hand_params, m)?)?;
    m.add_function(wrap_pyfunction!(run, m)?)?;
    m.add_function(wrap_pyfunction!(run_dict, m)?)?;
    m.add_function(wrap_pyfunction!(matrices::reduce_matrices_native, m)?)?;
    m.add_function(wrap_pyfunction!(hand::hand_compare, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
