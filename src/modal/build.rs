//! Building bodies: from a mesh in memory (the hand builder meshes from parameters), from a
//! serde [`ReductionSpec`] a model file can embed, and through a provenance-keyed `.mfb`
//! cache.
//!
//! ```no_run
//! use modalflex::fe::Material;
//! use modalflex::mesh::{ElementOrder, generate::{TubeSpec, tube}};
//! use modalflex::modal::build::{ReduceOptions, reduce_mesh};
//! use modalflex::modal::interface::InterfaceSpec;
//!
//! let mesh = tube(&TubeSpec { outer_diameter: 0.018, inner_diameter: 0.008, length: 0.025,
//!                             size: 0.003, order: ElementOrder::Tet10 })?;
//! let body = reduce_mesh(
//!     &mesh,
//!     &Material::new(1e6, 0.45, 1050.0)?,
//!     &[("dummy".into(), "sector:-36.87,36.87,0.0095,0.0155".into())],
//!     &[InterfaceSpec::parse("bone=bore:rigid")?, InterfaceSpec::parse("dummy=dummy:rigid")?],
//!     &ReduceOptions::default(),
//! )?;
//! println!("{} modes below 1500 Hz, mass {:.4} kg", body.n_modes(), body.mass_kg());
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use super::craig_bampton::{self, CbError, CbOptions};
use super::damping::Damping;
use super::eigen::EigenOptions;
use super::interface::{self, InterfaceError, InterfaceInfo, InterfaceSpec, SetSource};
use super::reduced::{BodyError, BodyMesh, BodyParts, Provenance, ReducedBody};
use crate::fe::{AssemblyPlan, DofMap, FeError, Material};
use crate::mesh::{MeshError, TetMesh};

/// Errors of building a body.
#[derive(Debug, thiserror::Error)]
pub enum BuildError {
    /// Interface or selector definition.
    #[error(transparent)]
    Interface(#[from] InterfaceError),
    /// The reduction.
    #[error(transparent)]
    Cb(#[from] CbError),
    /// Body-level step.
    #[error(transparent)]
    Body(#[from] BodyError),
    /// Assembly.
    #[error(transparent)]
    Fe(#[from] FeError),
    /// Mesh reading.
    #[error(transparent)]
    Mesh(#[from] MeshError),
    /// The spec is invalid.
    #[error("reduction spec: {0}")]
    Spec(String),
    /// Reading or writing the cache.
    #[error(transparent)]
    File(#[from] super::mfb::MfbError),
}

/// Options of [`reduce_mesh`] besides the material and interfaces.
#[derive(Clone)]
pub struct ReduceOptions {
    /// Cutoff of the fixed-interface modes (Hz), default 1500 (the hand paper's value).
    pub max_freq_hz: f64,
    /// Damping model (default: [`Damping::default`], a stated constant ratio).
    pub damping: Damping,
    /// Eigen solver options (progress lines go to its `progress`).
    pub eigen: EigenOptions,
    /// Keep the displacement fields at every node (default true).
    pub keep_shapes: bool,
    /// Refine the fixed-interface modes by one subspace step (default true; see
    /// [`CbOptions::refine`]). Without it the modes keep the eigen solver's accuracy (true
    /// relative residuals ≤ 1e-6, typically 1e-9) and the reduction of many modes is
    /// cheaper: the step costs a block solve and three dense products of DOFs × modes².
    pub refine: bool,
    /// Compute the shape moments behind Shabana's inertia invariants (default true). Only
    /// the full floating-frame coupling of a transient needs them (without them it falls
    /// back to the partial coupling, and says so); statics, modes and frequency responses
    /// do not. They cost six dense products of nodes × modes² and the mode shapes at every
    /// node during the reduction.
    pub invariants: bool,
    /// Residual-vector order (default 1): 0 plain Craig–Bampton, 1 one block of residual
    /// vectors per set of constraint modes, 2 two blocks (see [`super::craig_bampton`]). The
    /// first block restores the truncated modes' quasi-static inertia at the interfaces for
    /// one extra coordinate per interface DOF and no new factorisation.
    pub residual_vectors: usize,
    /// Provenance to record; default: the SHA-256 of the nodes and elements.
    pub provenance: Option<Provenance>,
}

impl Default for ReduceOptions {
    fn default() -> Self {
        ReduceOptions {
            max_freq_hz: 1500.0,
            damping: Damping::default(),
            eigen: EigenOptions::default(),
            keep_shapes: true,
            refine: true,
            invariants: true,
            residual_vectors: DEFAULT_RESIDUAL_VECTORS,
            provenance: None,
        }
    }
}

/// The residual-vector order of the body builders, the CLI, model files and the hand: one
/// block (measured on a soft tube, bone clamped: the worst driving-point error at 1500 Hz
/// drops from 1.2 % to 0.07 % for six more reduced coordinates).
pub const DEFAULT_RESIDUAL_VECTORS: usize = 1;

impl ReduceOptions {
    /// The reduction key of these options for a mesh hash, a material and resolved
    /// interfaces: SHA-256 (hex) of the canonical JSON of mesh hash, material, interfaces
    /// (name, spider, position, slave nodes, weights), cutoff, the keep-shapes flag and,
    /// when they differ from their first defaults, the refinement, invariant and
    /// residual-vector switches (so plain Craig–Bampton bodies keep the key they always
    /// had and existing caches stay valid). Two bodies with equal keys are the same
    /// reduction; damping is not part of it (it is applied after the reduction).
    pub fn key(
        &self,
        mesh_hash: &str,
        material: Option<&Material>,
        interfaces: &[InterfaceInfo],
    ) -> String {
        let mut doc = serde_json::json!({
            "mesh_sha256": mesh_hash,
            "material": material,
            "interfaces": interfaces,
            "max_freq_hz": self.max_freq_hz,
            "keep_shapes": self.keep_shapes,
            "format": super::mfb::KEY_FORMAT_VERSION,
        });
        if !self.refine {
            doc["refine"] = serde_json::json!(false);
        }
        if !self.invariants {
            doc["invariants"] = serde_json::json!(false);
        }
        if self.residual_vectors != 0 {
            doc["residual_vectors"] = serde_json::json!(self.residual_vectors);
        }
        sha256_hex(doc.to_string().as_bytes())
    }

    /// Checks the cutoff, the residual-vector order and the damping before any work.
    pub fn validate(&self) -> Result<(), BuildError> {
        if !(self.max_freq_hz.is_finite() && self.max_freq_hz > 0.0) {
            return Err(BuildError::Spec(format!(
                "the cutoff must be a positive number of Hz, got {}",
                self.max_freq_hz
            )));
        }
        if self.residual_vectors > super::craig_bampton::MAX_RESIDUAL_ORDER {
            return Err(BuildError::Spec(format!(
                "residual_vectors must be 0 (plain Craig-Bampton), 1 or 2, got {}",
                self.residual_vectors
            )));
        }
        self.damping
            .validate()
            .map_err(|e| BuildError::Spec(e.to_string()))
    }
}

/// SHA-256 (hex) of bytes.
pub fn sha256_hex(bytes: &[u8]) -> String {
    hex(&Sha256::digest(bytes))
}

fn hex(d: &[u8]) -> String {
    d.iter().map(|b| format!("{b:02x}")).collect()
}

/// SHA-256 (hex) of a mesh's geometry and connectivity: element degree, node count, every
/// coordinate (f64 LE), element count and every node index (u64 LE).
pub fn mesh_sha256(mesh: &TetMesh) -> String {
    let mut h = Sha256::new();
    h.update((mesh.order().degree() as u64).to_le_bytes());
    h.update((mesh.n_nodes() as u64).to_le_bytes());
    for p in mesh.nodes() {
        for c in p {
            h.update(c.to_le_bytes());
        }
    }
    h.update((mesh.n_elements() as u64).to_le_bytes());
    for &n in mesh.elements() {
        h.update((n as u64).to_le_bytes());
    }
    hex(&h.finalize())
}

/// Reduces a mesh in memory: free-free assembly of K and M, interfaces from the mesh's sets
/// and `patches` (name → `box:`/`sector:` selector), Craig–Bampton at `opts.max_freq_hz`.
pub fn reduce_mesh(
    mesh: &TetMesh,
    material: &Material,
    patches: &[(String, String)],
    interfaces: &[InterfaceSpec],
    opts: &ReduceOptions,
) -> Result<ReducedBody, BuildError> {
    let mut bodies = reduce_mesh_orders(
        mesh,
        material,
        patches,
        interfaces,
        opts,
        &[opts.residual_vectors],
    )?;
    Ok(bodies.remove(0))
}

/// [`reduce_mesh`] for several residual-vector orders at once (`opts.residual_vectors` is
/// ignored): one assembly, one constraint-mode solve and one eigen solution shared by all;
/// one body per order, in the order given.
pub fn reduce_mesh_orders(
    mesh: &TetMesh,
    material: &Material,
    patches: &[(String, String)],
    interfaces: &[InterfaceSpec],
    opts: &ReduceOptions,
    orders: &[usize],
) -> Result<Vec<ReducedBody>, BuildError> {
    material.validate()?;
    opts.validate()?;
    let source = SetSource::from_mesh(mesh);
    let itfs = interface::resolve(&source, patches, interfaces)?;
    let dofmap = DofMap::all_free(mesh.n_nodes());
    let plan = AssemblyPlan::new(mesh, &dofmap)?;
    let (k, m) = plan.assemble(material)?;
    let mut prov = opts.provenance.clone().unwrap_or_else(|| Provenance {
        mesh_sha256: mesh_sha256(mesh),
        hash_of: "nodes_elements".into(),
        source: "in-memory mesh".into(),
        ..Default::default()
    });
    prov.created_by = format!("modalflex {}", env!("CARGO_PKG_VERSION"));
    let body_mesh = BodyMesh {
        order: mesh.order(),
        elements: mesh.elements().to_vec(),
    };
    // Each body's key is set for its own order in reduce_matrices_orders.
    reduce_matrices_orders(
        k.as_ref(),
        m.as_ref(),
        mesh.nodes().to_vec(),
        itfs,
        Some(body_mesh),
        Some(*material),
        prov,
        opts,
        orders,
    )
}

/// Reduces assembled free-free matrices (all 3·n DOFs, node-major) with resolved interfaces.
#[allow(clippy::too_many_arguments)]
pub fn reduce_matrices(
    k: faer::sparse::SparseColMatRef<'_, usize, f64>,
    m: faer::sparse::SparseColMatRef<'_, usize, f64>,
    nodes: Vec<[f64; 3]>,
    interfaces: Vec<InterfaceInfo>,
    mesh: Option<BodyMesh>,
    material: Option<Material>,
    provenance: Provenance,
    opts: &ReduceOptions,
) -> Result<ReducedBody, BuildError> {
    let mut bodies = reduce_matrices_orders(
        k,
        m,
        nodes,
        interfaces,
        mesh,
        material,
        provenance,
        opts,
        &[opts.residual_vectors],
    )?;
    Ok(bodies.remove(0))
}

/// [`reduce_matrices`] for several residual-vector orders at once (`opts.residual_vectors`
/// is ignored): the constraint modes and the fixed-interface eigen solution are shared
/// ([`craig_bampton::reduce_orders`]). One body per order, in the order given; each body's
/// provenance key is that of its own order.
#[allow(clippy::too_many_arguments)]
pub fn reduce_matrices_orders(
    k: faer::sparse::SparseColMatRef<'_, usize, f64>,
    m: faer::sparse::SparseColMatRef<'_, usize, f64>,
    nodes: Vec<[f64; 3]>,
    interfaces: Vec<InterfaceInfo>,
    mesh: Option<BodyMesh>,
    material: Option<Material>,
    provenance: Provenance,
    opts: &ReduceOptions,
    orders: &[usize],
) -> Result<Vec<ReducedBody>, BuildError> {
    opts.validate()?;
    for &o in orders {
        ReduceOptions {
            residual_vectors: o,
            ..opts.clone()
        }
        .validate()?;
    }
    let cb_opts = CbOptions {
        max_freq_hz: opts.max_freq_hz,
        eigen: opts.eigen.clone(),
        // The invariant moments need the shapes; dropped below if not kept.
        keep_shapes: opts.keep_shapes || opts.invariants,
        refine: opts.refine,
        residual_vectors: opts.residual_vectors,
    };
    let all = craig_bampton::reduce_orders(k, m, &nodes, &interfaces, &cb_opts, orders)?;
    let mesh = mesh.map(std::sync::Arc::new);
    let mut bodies = Vec::with_capacity(all.len());
    for parts in all {
        // Each body's key is that of its own order (the caller's was made for one order).
        let mut prov = provenance.clone();
        if !prov.mesh_sha256.is_empty() {
            prov.key_sha256 = ReduceOptions {
                residual_vectors: parts.residual.order,
                ..opts.clone()
            }
            .key(&prov.mesh_sha256, material.as_ref(), &interfaces);
        }
        bodies.push(ReducedBody::from_parts(
            parts,
            m,
            BodyParts {
                interfaces: interfaces.clone(),
                nodes: nodes.clone(),
                mesh: mesh.as_deref().cloned(),
                material,
                max_freq_hz: opts.max_freq_hz,
                damping: opts.damping.clone(),
                provenance: prov,
            },
            opts.keep_shapes,
            opts.invariants,
            opts.eigen.par,
        )?);
    }
    Ok(bodies)
}

/// A reduction described in a file (JSON or TOML through serde), e.g. embedded in a hand
/// model: `mesh`, `material`, `patches`, `interfaces`, `max_freq_hz`, `damping`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReductionSpec {
    /// Gmsh mesh file (relative paths are resolved against the spec file's folder by the
    /// caller, see [`ReductionSpec::resolve_paths`]).
    pub mesh: PathBuf,
    /// Homogeneous material: `youngs_modulus` (Pa), `poisson_ratio`, `density` (kg/m³).
    pub material: Material,
    /// Patches: name → `box:…` or `sector:…` selector.
    #[serde(default)]
    pub patches: std::collections::BTreeMap<String, String>,
    /// Interfaces.
    pub interfaces: Vec<InterfaceSpec>,
    /// Cutoff (Hz), default 1500.
    #[serde(default = "default_cutoff")]
    pub max_freq_hz: f64,
    /// Damping model; default the stated constant ratio.
    #[serde(default)]
    pub damping: Damping,
    /// Keep the mode shapes at every node (default true).
    #[serde(default = "default_true")]
    pub keep_shapes: bool,
    /// Refine the fixed-interface modes by one subspace step (default true; see
    /// [`ReduceOptions::refine`]).
    #[serde(default = "default_true", skip_serializing_if = "is_true")]
    pub refine: bool,
    /// Compute the inertia invariants' shape moments (default true; see
    /// [`ReduceOptions::invariants`]).
    #[serde(default = "default_true", skip_serializing_if = "is_true")]
    pub invariants: bool,
    /// Residual-vector order (default 1; 0 = plain Craig–Bampton; see
    /// [`ReduceOptions::residual_vectors`]).
    #[serde(default = "default_residual_vectors")]
    pub residual_vectors: usize,
}

fn default_residual_vectors() -> usize {
    DEFAULT_RESIDUAL_VECTORS
}

fn is_true(b: &bool) -> bool {
    *b
}

fn default_cutoff() -> f64 {
    1500.0
}

fn default_true() -> bool {
    true
}

impl ReductionSpec {
    /// Makes a relative `mesh` path relative to `base` (the folder of the file the spec was
    /// read from).
    pub fn resolve_paths(&mut self, base: &Path) {
        if self.mesh.is_relative() {
            self.mesh = base.join(&self.mesh);
        }
    }

    fn patches_vec(&self) -> Vec<(String, String)> {
        self.patches
            .iter()
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect()
    }

    /// The mesh and the bytes of its file (for the provenance hash).
    fn read_mesh(&self) -> Result<(TetMesh, Vec<u8>), BuildError> {
        let bytes = std::fs::read(&self.mesh).map_err(|e| {
            BuildError::Mesh(MeshError::Io {
                file: self.mesh.display().to_string(),
                source: e,
            })
        })?;
        let (mesh, _) = crate::mesh::gmsh::parse_msh(
            &String::from_utf8_lossy(&bytes),
            &self.mesh.display().to_string(),
        )?;
        Ok((mesh, bytes))
    }

    /// The reduction options of this spec with `eigen` (no provenance).
    pub fn options(&self, eigen: &EigenOptions) -> ReduceOptions {
        ReduceOptions {
            max_freq_hz: self.max_freq_hz,
            damping: self.damping.clone(),
            eigen: eigen.clone(),
            keep_shapes: self.keep_shapes,
            refine: self.refine,
            invariants: self.invariants,
            residual_vectors: self.residual_vectors,
            provenance: None,
        }
    }

    /// Reads the mesh and reduces (no cache).
    pub fn reduce(&self, eigen: &EigenOptions) -> Result<ReducedBody, BuildError> {
        let (mesh, bytes) = self.read_mesh()?;
        self.reduce_mesh_in_memory(&mesh, &sha256_hex(&bytes), eigen)
    }

    /// Reduces `mesh` — the mesh of this spec's `mesh` file, given in memory; `mesh_sha256`
    /// is the SHA-256 of that file's bytes (the provenance), e.g. of
    /// [`crate::mesh::gmsh::msh41_bytes`] for a generated mesh. The file is not read.
    pub fn reduce_mesh_in_memory(
        &self,
        mesh: &TetMesh,
        mesh_sha256: &str,
        eigen: &EigenOptions,
    ) -> Result<ReducedBody, BuildError> {
        let opts = ReduceOptions {
            provenance: Some(Provenance {
                mesh_sha256: mesh_sha256.to_string(),
                hash_of: "file".into(),
                source: self.mesh.display().to_string(),
                ..Default::default()
            }),
            ..self.options(eigen)
        };
        reduce_mesh(
            mesh,
            &self.material,
            &self.patches_vec(),
            &self.interfaces,
            &opts,
        )
    }

    /// The reduction key this spec gives (reads the mesh file to hash it and resolve the
    /// interfaces; no assembly).
    pub fn key(&self) -> Result<String, BuildError> {
        let (mesh, bytes) = self.read_mesh()?;
        self.key_for(&mesh, &sha256_hex(&bytes))
    }

    /// The reduction key for the spec's mesh given in memory with the SHA-256 of its file
    /// bytes (see [`ReductionSpec::reduce_mesh_in_memory`]).
    pub fn key_for(&self, mesh: &TetMesh, mesh_sha256: &str) -> Result<String, BuildError> {
        let itfs = interface::resolve(
            &SetSource::from_mesh(mesh),
            &self.patches_vec(),
            &self.interfaces,
        )?;
        Ok(self
            .options(&EigenOptions::default())
            .key(mesh_sha256, Some(&self.material), &itfs))
    }

    /// Whether `cache` (a `.mfb` path) holds this spec's reduction by its provenance key;
    /// reads only the file's header (the arrays are verified when the body is read).
    pub fn is_cached(&self, cache: &Path) -> Result<bool, BuildError> {
        Ok(cache_holds(cache, &self.key()?))
    }

    /// The body of this spec from `cache` (a `.mfb` path, read and checked) when its
    /// provenance key matches, with the spec's damping; `None` when the cache does not hold
    /// it (nothing is reduced).
    pub fn read_cached(&self, cache: &Path) -> Result<Option<ReducedBody>, BuildError> {
        self.read_cached_with_key(cache, &self.key()?)
    }

    /// [`Self::read_cached`] with this spec's key ([`Self::key`]) already computed.
    pub fn read_cached_with_key(
        &self,
        cache: &Path,
        key: &str,
    ) -> Result<Option<ReducedBody>, BuildError> {
        if cache.exists()
            && let Ok(body) = super::mfb::read(cache, &super::mfb::ReadOptions::default())
            && body.provenance().key_sha256 == key
        {
            return Ok(Some(body.with_damping(self.damping.clone())?));
        }
        Ok(None)
    }

    /// The body of this spec from `cache` (a `.mfb` path) when its provenance key matches,
    /// else a fresh reduction written to `cache` (atomically). Returns the body and whether
    /// it came from the cache. The damping of the spec is applied either way.
    pub fn reduce_cached(
        &self,
        cache: &Path,
        eigen: &EigenOptions,
    ) -> Result<(ReducedBody, bool), BuildError> {
        let (mesh, bytes) = self.read_mesh()?;
        self.reduce_cached_in_memory(&mesh, &sha256_hex(&bytes), cache, eigen)
    }

    /// [`ReductionSpec::reduce_cached`] for the spec's mesh given in memory with the SHA-256
    /// of its file bytes: the mesh file is never read, so another process rewriting it
    /// cannot change what is reduced.
    pub fn reduce_cached_in_memory(
        &self,
        mesh: &TetMesh,
        mesh_sha256: &str,
        cache: &Path,
        eigen: &EigenOptions,
    ) -> Result<(ReducedBody, bool), BuildError> {
        let key = self.key_for(mesh, mesh_sha256)?;
        if let Some(body) = self.read_cached_with_key(cache, &key)? {
            return Ok((body, true));
        }
        let body = self.reduce_mesh_in_memory(mesh, mesh_sha256, eigen)?;
        super::mfb::write(&body, cache)?;
        Ok((body, false))
    }
}

impl ReductionSpec {
    /// [`ReductionSpec::reduce_cached_in_memory`] for several residual-vector orders of this
    /// spec at once: `targets` holds (order, cache file) pairs. The orders whose cache misses
    /// are reduced together, sharing one eigen solution; each body is written to its own
    /// cache. Returns (body, from the cache) per target, in the order given.
    pub fn reduce_cached_orders(
        &self,
        mesh: &TetMesh,
        mesh_sha256: &str,
        targets: &[(usize, PathBuf)],
        eigen: &EigenOptions,
    ) -> Result<Vec<(ReducedBody, bool)>, BuildError> {
        let mut out: Vec<Option<(ReducedBody, bool)>> = vec![None; targets.len()];
        let mut missing = Vec::new();
        for (i, (order, cache)) in targets.iter().enumerate() {
            let spec = ReductionSpec {
                residual_vectors: *order,
                ..self.clone()
            };
            let key = spec.key_for(mesh, mesh_sha256)?;
            if cache.exists()
                && let Ok(body) = super::mfb::read(cache, &super::mfb::ReadOptions::default())
                && body.provenance().key_sha256 == key
            {
                out[i] = Some((body.with_damping(self.damping.clone())?, true));
            } else {
                missing.push(i);
            }
        }
        if !missing.is_empty() {
            let orders: Vec<usize> = missing.iter().map(|&i| targets[i].0).collect();
            let opts = ReduceOptions {
                provenance: Some(Provenance {
                    mesh_sha256: mesh_sha256.to_string(),
                    hash_of: "file".into(),
                    source: self.mesh.display().to_string(),
                    ..Default::default()
                }),
                ..self.options(eigen)
            };
            let bodies = reduce_mesh_orders(
                mesh,
                &self.material,
                &self.patches_vec(),
                &self.interfaces,
                &opts,
                &orders,
            )?;
            for (&i, body) in missing.iter().zip(bodies) {
                super::mfb::write(&body, &targets[i].1)?;
                out[i] = Some((body, false));
            }
        }
        Ok(out.into_iter().flatten().collect())
    }
}

/// Whether the `.mfb` at `cache` carries the provenance key `key` (header only).
pub fn cache_holds(cache: &Path, key: &str) -> bool {
    cache.exists() && super::mfb::read_header(cache).is_ok_and(|h| h.provenance.key_sha256 == key)
}

/// Reduces a matrix bundle directory ([`super::bundle`]): K, M, nodes and sets from the
/// files, interfaces from the sets and `patches`. A bundle has no faces, so distributing
/// spiders use equal weights; and no material (the body cannot be rescaled).
pub fn reduce_bundle(
    dir: &Path,
    patches: &[(String, String)],
    interfaces: &[InterfaceSpec],
    opts: &ReduceOptions,
) -> Result<ReducedBody, BuildError> {
    opts.validate()?;
    let b = super::bundle::read_bundle(dir).map_err(|e| BuildError::Spec(e.to_string()))?;
    let source = SetSource {
        nodes: &b.nodes,
        sets: &b.sets,
        faces: Vec::new(),
    };
    let itfs = interface::resolve(&source, patches, interfaces)?;
    let mut prov = Provenance {
        mesh_sha256: b.sha256.clone(),
        hash_of: "matrices".into(),
        source: dir.display().to_string(),
        ..Default::default()
    };
    prov.key_sha256 = opts.key(&prov.mesh_sha256, None, &itfs);
    prov.created_by = format!("modalflex {}", env!("CARGO_PKG_VERSION"));
    reduce_matrices(
        b.k.as_ref(),
        b.m.as_ref(),
        b.nodes.clone(),
        itfs,
        None,
        None,
        prov,
        opts,
    )
}
