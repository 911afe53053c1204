//! The native part of the Python package `modalflex` (module `modalflex._native`).
//!
//! It hands plain Python values (floats, lists, dicts, bytes) across; the Python layer
//! (`modalflex/__init__.py`) turns them into numpy arrays and raises the package's
//! exception classes. Errors leave here as `NativeError(kind, message)` with the message of
//! the command-line tool and `kind` one of `input` (a bad value or file content) or `file`
//! (a file that cannot be read or written). Long work runs with the GIL released.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use modalflex::fe::{AssemblyPlan, DofMap, Material};
use modalflex::mesh::generate::{TubeSpec, tube};
use modalflex::mesh::{ElementOrder, TetMesh, gmsh};
use modalflex::modal::ReducedBody;
use modalflex::modal::build::{ReductionSpec, sha256_hex};
use modalflex::modal::damping::Damping;
use modalflex::modal::eigen::{self, EigenOptions, ModeSelection};
use modalflex::modal::interface::{InterfaceSpec, Spider, Weighting};
use modalflex::modal::mfb::{self, ReadOptions};
use pyo3::create_exception;
use pyo3::exceptions::PyException;
use pyo3::prelude::*;
use pyo3::types::PyBytes;

create_exception!(
    _native,
    NativeError,
    PyException,
    "An error of modalflex: (kind, message)."
);

/// `NativeError(kind, message)`.
fn err(kind: &str, message: impl std::fmt::Display) -> PyErr {
    NativeError::new_err((kind.to_string(), message.to_string()))
}

fn input(e: impl std::fmt::Display) -> PyErr {
    err("input", e)
}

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
    let mesh = py.detach(|| gmsh::read_msh(&path)).map_err(|e| {
        let kind = if path.exists() { "input" } else { "file" };
        err(kind, e)
    })?;
    Ok(NativeMesh { mesh })
}

/// A mesh from MSH 4.1 bytes (the inverse of `NativeMesh.to_bytes`).
#[pyfunction]
fn mesh_from_bytes(bytes: &[u8]) -> PyResult<NativeMesh> {
    let text = std::str::from_utf8(bytes).map_err(input)?;
    let (mesh, _) = gmsh::parse_msh(text, "<bytes>").map_err(input)?;
    Ok(NativeMesh { mesh })
}

/// Every mode below `max_freq` (Hz) with the nodes of the `fix` sets clamped: returns
/// (frequencies in Hz, inertia count below the cutoff, free DOFs).
#[pyfunction]
fn modes(
    py: Python<'_>,
    mesh: &NativeMesh,
    youngs: f64,
    poisson: f64,
    density: f64,
    fix: Vec<String>,
    max_freq: f64,
) -> PyResult<(Vec<f64>, Option<usize>, usize)> {
    let material = Material::new(youngs, poisson, density).map_err(input)?;
    let mesh = &mesh.mesh;
    py.detach(|| {
        let names: Vec<&str> = fix.iter().map(String::as_str).collect();
        let dofmap = DofMap::fixing_sets(mesh, &names).map_err(input)?;
        let plan = AssemblyPlan::new(mesh, &dofmap).map_err(input)?;
        let (k, m) = plan.assemble(&material).map_err(input)?;
        let modes = eigen::solve(
            k.as_ref(),
            m.as_ref(),
            ModeSelection::BelowFrequency { max_hz: max_freq },
            &EigenOptions::default(),
        )
        .map_err(input)?;
        Ok((modes.frequencies_hz(), modes.sturm_count, dofmap.n_free()))
    })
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
}

/// A body from `.mfb` bytes (the inverse of `NativeBody.to_bytes`; every array checked).
#[pyfunction]
fn body_from_bytes(bytes: &[u8]) -> PyResult<NativeBody> {
    let body = mfb::from_bytes(bytes, "<bytes>", &ReadOptions::default()).map_err(input)?;
    Ok(NativeBody { body })
}

/// The hand's parameters: (key, value, unit, description) in file order, from `path` or
/// the built-in defaults.
#[pyfunction]
#[pyo3(signature = (path=None))]
fn hand_params(path: Option<PathBuf>) -> PyResult<Vec<(String, f64, String, String)>> {
    use modalflex::hand::{HandParams, schema};
    let p = match &path {
        Some(f) => HandParams::from_file(f).map_err(|e| {
            let kind = if f.exists() { "input" } else { "file" };
            err(kind, e)
        })?,
        None => HandParams::defaults(),
    };
    Ok(schema()
        .into_iter()
        .map(|s| {
            let v = p.get(&s.key).unwrap_or(f64::NAN);
            (s.key, v, s.unit.to_string(), s.doc)
        })
        .collect())
}

/// Reads a `.mfb` body file (every array checked against its SHA-256).
#[pyfunction]
fn load_body(py: Python<'_>, path: PathBuf) -> PyResult<NativeBody> {
    let body = py
        .detach(|| mfb::read(&path, &ReadOptions::default()))
        .map_err(|e| {
            let kind = if path.exists() { "input" } else { "file" };
            err(kind, e)
        })?;
    Ok(NativeBody { body })
}

/// Craig–Bampton reduction of `mesh`: `interfaces` maps interface names to node sets (rigid
/// spiders, RBE2), `patches` defines extra node sets by selector (`box:…`, `sector:…`).
#[pyfunction]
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
) -> PyResult<NativeBody> {
    let material = Material::new(youngs, poisson, density).map_err(input)?;
    let spec = ReductionSpec {
        mesh: PathBuf::from("<memory>"),
        material,
        patches,
        interfaces: interfaces
            .into_iter()
            .map(|(name, set)| InterfaceSpec {
                name,
                set,
                spider: Spider::Rigid,
                weighting: Weighting::default(),
                position: None,
            })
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
    let mesh = &mesh.mesh;
    let body = py
        .detach(|| {
            let bytes = gmsh::msh41_bytes(mesh).map_err(|e| e.to_string())?;
            spec.reduce_mesh_in_memory(mesh, &sha256_hex(&bytes), &EigenOptions::default())
                .map_err(|e| e.to_string())
        })
        .map_err(input)?;
    Ok(NativeBody { body })
}

/// Runs a model file (TOML) into `output` (created if missing); returns the summary JSON.
#[pyfunction]
fn run(py: Python<'_>, model: PathBuf, output: PathBuf) -> PyResult<String> {
    let summary = py
        .detach(|| {
            std::fs::create_dir_all(&output)?;
            modalflex::mbs::run::run_file(&model, &output).map_err(std::io::Error::other)
        })
        .map_err(|e| {
            let kind = if Path::new(&model).exists() {
                "input"
            } else {
                "file"
            };
            err(kind, e)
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
    m.add_function(wrap_pyfunction!(hand_params, m)?)?;
    m.add_function(wrap_pyfunction!(run, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
