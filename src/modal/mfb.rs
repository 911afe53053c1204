//! The reduced-body file `.mfb`: everything a solver needs of a Craig–Bampton body (units,
//! material, provenance, interfaces, reduced matrices, modes, mass properties, shapes) as a
//! JSON header and little-endian binary arrays.
//!
//! Layout:
//! 1. 8 bytes magic `\x89MFB\r\n\x1a\n` (a text-mode transfer or a truncated start is caught
//!    at once, as with PNG);
//! 2. u64 LE: the header length H in bytes;
//! 3. H bytes: the header, UTF-8 JSON ([`MfbHeader`]): format version, units, material,
//!    provenance, cutoff, damping, interfaces (name, position, spider, slave nodes, weights),
//!    counts, mass properties, and an index of the arrays (name, type, shape, byte offset from
//!    the start of the data, SHA-256 of the bytes) and, from format version 2 on, as its last
//!    key `header_sha256`: the SHA-256 of the header's JSON without that key (version 1
//!    files have none and are still read);
//! 4. the arrays, back to back, column-major, f64 LE (u64 LE for the connectivity): reduced
//!    M, K, damping matrix, fixed-interface and orthonormal eigenvalues, the orthonormal
//!    basis, the node coordinates, the connectivity, the shape moments and the displacement
//!    field of every CB coordinate at every node (Ψ and Φ, m per unit coordinate).
//!
//! Every f64 is stored bit for bit and the header's numbers are printed shortest-round-trip
//! (serde_json with `float_roundtrip`), so `read(write(b)) == b` exactly. Writes are atomic
//! ([`crate::io::write_atomic`]). A wrong magic, a header that is not valid JSON or does not
//! match its checksum, an unknown `format_version`, any array of the index running past the
//! end of the file (truncation — checked against the file's length even when the arrays are
//! not read), an array checksum mismatch (corruption; every array that is read is checked,
//! the stored damping matrix too), inconsistent counts or header values no writer produces
//! (mass ≤ 0, cutoff ≤ 0, a repeated interface name, mode indices out of order or beyond the
//! Sturm count) is an [`MfbError`] naming the file and the array or value — never a panic.
//!
//! Size: the shapes dominate (3·n_nodes × n_r doubles: 1000 modes on 12 000 nodes ≈ 290 MB).
//! [`ReadOptions::shapes`] = false skips reading them (and checksumming them): the rest of
//! the body loads in milliseconds; `reduce --no-shapes` writes a body without them.
use std::io::Write;
use std::path::Path;
use std::sync::{Arc, OnceLock};

use faer::Mat;
use serde::{Deserialize, Serialize};

use super::craig_bampton::{CbTiming, ResidualInfo};
use super::damping::Damping;
use super::interface::InterfaceInfo;
use super::reduced::{BodyMesh, MassProperties, Provenance, ReducedBody, ShapeMoments, Shapes};
use crate::fe::Material;
use crate::mesh::ElementOrder;

/// The format version this build writes (and the newest it reads). Version 2 added the
/// header checksum (`header_sha256`, the last key of the JSON); the arrays are laid out as in
/// version 1, whose files (without a header checksum) are still read.
pub const FORMAT_VERSION: u32 = 2;

/// The first format version whose header carries `header_sha256`.
const HEADER_CHECKSUM_VERSION: u64 = 2;

/// The JSON text before the 64 hex digits of the header checksum, at the end of the header.
const CHECKSUM_KEY: &[u8] = b",\"header_sha256\":\"";

/// The format version recorded in reduction keys ([`super::build::ReduceOptions::key`]): it
/// names what a reduction computes, not the file layout, so it stays 1 while the layout
/// grows and cached bodies keep their keys.
pub const KEY_FORMAT_VERSION: u32 = 1;

/// The magic bytes at the start of every `.mfb` file.
pub const MAGIC: [u8; 8] = *b"\x89MFB\r\n\x1a\n";

/// Errors reading or writing `.mfb` files.
#[derive(Debug, thiserror::Error)]
pub enum MfbError {
    /// I/O error.
    #[error("{file}: {source}")]
    Io {
        /// File.
        file: String,
        /// Cause.
        #[source]
        source: std::io::Error,
    },
    /// Atomic write failed.
    #[error(transparent)]
    Write(#[from] crate::io::WriteError),
    /// Not an `.mfb` file.
    #[error("{file}: not a modalflex body file (bad magic bytes)")]
    BadMagic {
        /// File.
        file: String,
    },
    /// The file ends before the data it announces.
    #[error("{file}: truncated: {what} needs bytes {start}..{end}, but the file has {len} bytes")]
    Truncated {
        /// File.
        file: String,
        /// What was being read.
        what: String,
        /// Needed start.
        start: u64,
        /// Needed end.
        end: u64,
        /// File length.
        len: u64,
    },
    /// The header is not valid.
    #[error("{file}: corrupt header: {reason}")]
    BadHeader {
        /// File.
        file: String,
        /// Why.
        reason: String,
    },
    /// Written by a newer modalflex.
    #[error(
        "{file}: format version {found} is newer than this modalflex reads ({supported}); upgrade modalflex"
    )]
    FutureVersion {
        /// File.
        file: String,
        /// Version found.
        found: u32,
        /// Newest supported.
        supported: u32,
    },
    /// An array's bytes do not match their checksum.
    #[error("{file}: array `{array}` is corrupt (SHA-256 mismatch)")]
    Checksum {
        /// File.
        file: String,
        /// Array.
        array: String,
    },
    /// Counts or shapes disagree.
    #[error("{file}: inconsistent content: {reason}")]
    Inconsistent {
        /// File.
        file: String,
        /// Why.
        reason: String,
    },
}

/// One binary array in the file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArrayEntry {
    /// Array name.
    pub name: String,
    /// `f64` or `u64` (little-endian).
    pub dtype: String,
    /// Rows, columns (column-major).
    pub shape: [u64; 2],
    /// Byte offset from the start of the data section.
    pub offset: u64,
    /// SHA-256 (hex) of the array's bytes.
    pub sha256: String,
}

/// Units of everything in the file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Units {
    /// "m".
    pub length: String,
    /// "kg".
    pub mass: String,
    /// "s".
    pub time: String,
    /// "rad".
    pub angle: String,
    /// "Hz" (frequencies in the header; eigenvalues in rad²/s²).
    pub frequency: String,
}

impl Default for Units {
    fn default() -> Self {
        Units {
            length: "m".into(),
            mass: "kg".into(),
            time: "s".into(),
            angle: "rad".into(),
            frequency: "Hz".into(),
        }
    }
}

/// Counts of the body.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Counts {
    /// Mesh nodes.
    pub nodes: u64,
    /// Mesh elements (0 for a matrix bundle).
    pub elements: u64,
    /// Interfaces.
    pub interfaces: u64,
    /// Boundary coordinates (6 per interface).
    pub boundary_dofs: u64,
    /// Kept fixed-interface modes.
    pub modes: u64,
    /// Residual vectors (reduced coordinates after the modes; absent = 0).
    #[serde(default, skip_serializing_if = "is_zero_u64")]
    pub residual_vectors: u64,
    /// Reduced coordinates (boundary + modes + residual vectors).
    pub reduced_dofs: u64,
    /// Rigid orthonormal modes.
    pub rigid_modes: u64,
}

fn is_zero_u64(x: &u64) -> bool {
    *x == 0
}

/// The JSON header of a `.mfb` file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MfbHeader {
    /// "modalflex reduced body".
    pub format: String,
    /// [`FORMAT_VERSION`] of the writer.
    pub format_version: u32,
    /// Units.
    pub units: Units,
    /// Homogeneous material, if known.
    pub material: Option<Material>,
    /// Provenance.
    pub provenance: Provenance,
    /// Cutoff (Hz).
    pub max_freq_hz: f64,
    /// Frequency below which the kept modes are complete (Hz) when it differs from the
    /// cutoff (a body rescaled to another material); absent = the cutoff.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub effective_cutoff_hz: Option<f64>,
    /// The residual-vector block (order, count, dropped); absent = plain Craig–Bampton.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub residual_vectors: Option<ResidualInfo>,
    /// Damping model.
    pub damping: Damping,
    /// Interfaces.
    pub interfaces: Vec<InterfaceInfo>,
    /// Counts.
    pub counts: Counts,
    /// Mass properties.
    pub mass_properties: MassProperties,
    /// Sturm count of the fixed-interface problem below the cutoff.
    pub sturm_count: Option<usize>,
    /// Reduction timings (s).
    pub timing: CbTiming,
    /// Residuals: constraint modes, fixed-interface modes.
    pub residuals: [f64; 2],
    /// Original index of each kept fixed-interface mode.
    pub fixed_mode_index: Vec<usize>,
    /// Element order (1 or 2) of the mesh, if any.
    pub element_order: Option<usize>,
    /// Shape moments' scalar parts: w0 (kg), w1 (kg·m), w2 (kg·m²), if available.
    pub moments: Option<MomentScalars>,
    /// Fixed-interface frequencies (Hz, information; the eigenvalues array is authoritative).
    pub fixed_interface_frequencies_hz: Vec<f64>,
    /// Orthonormal frequencies (Hz, information).
    pub orthonormal_frequencies_hz: Vec<f64>,
    /// The binary arrays.
    pub arrays: Vec<ArrayEntry>,
    /// SHA-256 (hex) of the header's JSON without this key (format version 2 on; always the
    /// last key, written as `,"header_sha256":"…"}`); absent in version 1 files.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub header_sha256: Option<String>,
}

/// Scalar parts of [`ShapeMoments`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct MomentScalars {
    /// Σ m_pq.
    pub w0: f64,
    /// Σ m_pq x_q.
    pub w1: [f64; 3],
    /// Σ m_pq x_pb x_qa.
    pub w2: [[f64; 3]; 3],
}

/// Options of [`read`].
#[derive(Clone, Copy, Debug)]
pub struct ReadOptions {
    /// Load the mode shapes at every node (default true).
    pub shapes: bool,
    /// Verify the SHA-256 of every loaded array (default true).
    pub verify: bool,
}

impl Default for ReadOptions {
    fn default() -> Self {
        ReadOptions {
            shapes: true,
            verify: true,
        }
    }
}

enum Data<'a> {
    F64(Vec<f64>),
    U64(&'a [usize]),
}

fn mat_vec(m: &Mat<f64>) -> Vec<f64> {
    let mut v = Vec::with_capacity(m.nrows() * m.ncols());
    for j in 0..m.ncols() {
        v.extend(m.col(j).iter());
    }
    v
}

/// Writes `body` to `path` atomically.
pub fn write(body: &ReducedBody, path: &Path) -> Result<(), MfbError> {
    let nr = body.n_coordinates();
    let mut arrays: Vec<(&str, [u64; 2], Data<'_>)> = vec![
        ("mass_matrix", [nr as u64; 2], Data::F64(mat_vec(&body.m_r))),
        (
            "stiffness_matrix",
            [nr as u64; 2],
            Data::F64(mat_vec(&body.k_r)),
        ),
        (
            "damping_matrix",
            [nr as u64; 2],
            Data::F64(mat_vec(&body.damping_matrix())),
        ),
        (
            "fixed_interface_eigenvalues",
            [body.n_modes() as u64, 1],
            Data::F64(body.fixed_eigenvalues.clone()),
        ),
        (
            "orthonormal_eigenvalues",
            [nr as u64, 1],
            Data::F64(body.ortho_eigenvalues.clone()),
        ),
        (
            "orthonormal_basis",
            [nr as u64; 2],
            Data::F64(mat_vec(&body.ortho_basis)),
        ),
        (
            "nodes",
            [body.nodes.len() as u64, 3],
            Data::F64({
                let mut v = Vec::with_capacity(3 * body.nodes.len());
                for c in 0..3 {
                    v.extend(body.nodes.iter().map(|p| p[c]));
                }
                v
            }),
        ),
    ];
    if let Some(mesh) = &body.mesh {
        let npe = mesh.order.nodes_per_element();
        arrays.push((
            "elements",
            [npe as u64, (mesh.elements.len() / npe) as u64],
            Data::U64(&mesh.elements),
        ));
    }
    if let Some(mo) = &body.moments {
        arrays.push(("moments_a1", [3, nr as u64], Data::F64(mat_vec(&mo.a1))));
        arrays.push(("moments_a2", [9, nr as u64], Data::F64(mat_vec(&mo.a2))));
        let mut v = Vec::with_capacity(9 * nr * nr);
        for b in &mo.a3 {
            v.extend(mat_vec(b));
        }
        arrays.push(("moments_a3", [nr as u64, 9 * nr as u64], Data::F64(v)));
    }
    if body.shapes.is_some() {
        let s = body.cb_shapes().map_err(|e| MfbError::Inconsistent {
            file: path.display().to_string(),
            reason: e.to_string(),
        })?;
        arrays.push((
            "shapes",
            [s.nrows() as u64, s.ncols() as u64],
            Data::F64(mat_vec(&s)),
        ));
    }
    // Bytes and index.
    let mut entries = Vec::with_capacity(arrays.len());
    let mut blobs: Vec<Vec<u8>> = Vec::with_capacity(arrays.len());
    let mut offset = 0u64;
    for (name, shape, data) in &arrays {
        let bytes: Vec<u8> = match data {
            Data::F64(v) => v.iter().flat_map(|x| x.to_le_bytes()).collect(),
            Data::U64(v) => v.iter().flat_map(|&x| (x as u64).to_le_bytes()).collect(),
        };
        entries.push(ArrayEntry {
            name: name.to_string(),
            dtype: match data {
                Data::F64(_) => "f64",
                Data::U64(_) => "u64",
            }
            .into(),
            shape: *shape,
            offset,
            sha256: super::build::sha256_hex(&bytes),
        });
        offset += bytes.len() as u64;
        blobs.push(bytes);
    }
    let header = MfbHeader {
        format: "modalflex reduced body".into(),
        format_version: FORMAT_VERSION,
        units: Units::default(),
        material: body.material,
        provenance: body.provenance.clone(),
        max_freq_hz: body.max_freq_hz,
        effective_cutoff_hz: (body.effective_cutoff_hz != body.max_freq_hz)
            .then_some(body.effective_cutoff_hz),
        residual_vectors: (body.residual.order != 0).then_some(body.residual),
        damping: body.damping.clone(),
        interfaces: body.interfaces.clone(),
        counts: Counts {
            nodes: body.nodes.len() as u64,
            elements: body.mesh.as_ref().map_or(0, |m| {
                (m.elements.len() / m.order.nodes_per_element()) as u64
            }),
            interfaces: body.interfaces.len() as u64,
            boundary_dofs: body.n_boundary() as u64,
            modes: body.n_modes() as u64,
            residual_vectors: body.n_residual_vectors() as u64,
            reduced_dofs: nr as u64,
            rigid_modes: body.n_rigid as u64,
        },
        mass_properties: body.mass,
        sturm_count: body.sturm_count,
        timing: body.timing,
        residuals: body.residuals,
        fixed_mode_index: body.fixed_mode_index.clone(),
        element_order: body.mesh.as_ref().map(|m| m.order.degree()),
        moments: body.moments.as_ref().map(|m| MomentScalars {
            w0: m.w0,
            w1: m.w1,
            w2: m.w2,
        }),
        fixed_interface_frequencies_hz: body.fixed_interface_frequencies_hz(),
        orthonormal_frequencies_hz: body.orthonormal_frequencies_hz(),
        arrays: entries,
        header_sha256: None,
    };
    let json = serde_json::to_vec(&header).map_err(|e| MfbError::BadHeader {
        file: path.display().to_string(),
        reason: format!("cannot serialise the header: {e}"),
    })?;
    let json = seal_header(json);
    crate::io::write_atomic(path, |w: &mut dyn Write| {
        w.write_all(&MAGIC)?;
        w.write_all(&(json.len() as u64).to_le_bytes())?;
        w.write_all(&json)?;
        for b in &blobs {
            w.write_all(b)?;
        }
        Ok(())
    })?;
    Ok(())
}

/// Reads only the header of an `.mfb` file (fast: the arrays are not touched).
pub fn read_header(path: &Path) -> Result<MfbHeader, MfbError> {
    use std::io::Read;
    let file = path.display().to_string();
    let io = |source| MfbError::Io {
        file: file.clone(),
        source,
    };
    let mut f = std::fs::File::open(path).map_err(io)?;
    let len = f.metadata().map_err(io)?.len();
    let mut head = [0u8; 16];
    if len < 16 {
        return Err(MfbError::Truncated {
            file,
            what: "the file header".into(),
            start: 0,
            end: 16,
            len,
        });
    }
    f.read_exact(&mut head).map_err(io)?;
    let hlen = check_start(&file, &head, len)?;
    let mut json = vec![0u8; hlen as usize];
    f.read_exact(&mut json).map_err(io)?;
    let h = parse_header(&file, &json)?;
    // The arrays are not read here, but a file too short for its index is refused all the
    // same (`inspect` would otherwise describe a truncated body).
    check_extent(&file, &h, 16 + hlen, len)?;
    Ok(h)
}

fn check_start(file: &str, head: &[u8], len: u64) -> Result<u64, MfbError> {
    if head[..8] != MAGIC {
        return Err(MfbError::BadMagic { file: file.into() });
    }
    let hlen = u64::from_le_bytes(head[8..16].try_into().unwrap_or([0; 8]));
    if hlen.checked_add(16).is_none_or(|e| e > len) {
        return Err(MfbError::Truncated {
            file: file.into(),
            what: "the JSON header".into(),
            start: 16,
            end: 16u64.saturating_add(hlen),
            len,
        });
    }
    Ok(hlen)
}

/// Appends the checksum key to a header's JSON: `{…}` becomes `{…,"header_sha256":"HEX"}`
/// with HEX the SHA-256 of `{…}`.
fn seal_header(mut json: Vec<u8>) -> Vec<u8> {
    let digest = super::build::sha256_hex(&json);
    json.pop(); // the closing brace
    json.extend_from_slice(CHECKSUM_KEY);
    json.extend_from_slice(digest.as_bytes());
    json.extend_from_slice(b"\"}");
    json
}

/// Checks the header checksum of a sealed header (see [`seal_header`]).
fn check_header_checksum(file: &str, json: &[u8]) -> Result<(), MfbError> {
    let bad = |reason: &str| MfbError::BadHeader {
        file: file.into(),
        reason: reason.into(),
    };
    let n = json.len();
    let tail = CHECKSUM_KEY.len() + 64 + 2;
    if n < tail + 1 || &json[n - tail..n - 66] != CHECKSUM_KEY || &json[n - 2..] != b"\"}" {
        return Err(bad(
            "no header checksum (`header_sha256` must be the last key from format version 2 on)",
        ));
    }
    let mut unsealed = json[..n - tail].to_vec();
    unsealed.push(b'}');
    if super::build::sha256_hex(&unsealed).as_bytes() != &json[n - 66..n - 2] {
        return Err(bad("the header does not match its checksum (SHA-256)"));
    }
    Ok(())
}

/// Values of a parsed header that no writer produces: refused before any array is used.
fn check_header_values(file: &str, h: &MfbHeader) -> Result<(), MfbError> {
    let bad = |reason: String| MfbError::Inconsistent {
        file: file.into(),
        reason,
    };
    let m = h.mass_properties.mass_kg;
    if !(m.is_finite() && m > 0.0) {
        return Err(bad(format!("mass_kg must be positive, got {m}")));
    }
    if !(h.max_freq_hz.is_finite() && h.max_freq_hz > 0.0) {
        return Err(bad(format!(
            "max_freq_hz must be positive, got {}",
            h.max_freq_hz
        )));
    }
    if let Some(f) = h.effective_cutoff_hz
        && !(f.is_finite() && f > 0.0)
    {
        return Err(bad(format!(
            "effective_cutoff_hz must be positive, got {f}"
        )));
    }
    let p = &h.mass_properties;
    if !(p.center_of_mass.iter().all(|x| x.is_finite())
        && p.inertia_about_com.iter().flatten().all(|x| x.is_finite()))
    {
        return Err(bad("the centre of mass or the inertia is not finite".into()));
    }
    for (i, a) in h.interfaces.iter().enumerate() {
        if h.interfaces[..i].iter().any(|b| b.name == a.name) {
            return Err(bad(format!("interface name `{}` appears twice", a.name)));
        }
    }
    // Kept fixed-interface modes: original indices, ascending, below the Sturm count when
    // there is one (the modes found below the cutoff).
    let idx = &h.fixed_mode_index;
    if idx.windows(2).any(|w| w[1] <= w[0]) {
        return Err(bad("fixed_mode_index is not strictly ascending".into()));
    }
    if let (Some(&last), Some(n)) = (idx.last(), h.sturm_count)
        && last >= n.max(idx.len())
    {
        return Err(bad(format!(
            "fixed_mode_index names mode {last}, but only {} modes were found below the cutoff",
            n.max(idx.len())
        )));
    }
    Ok(())
}

fn parse_header(file: &str, json: &[u8]) -> Result<MfbHeader, MfbError> {
    // Check the version first, so a future file with new fields says "newer", not "corrupt".
    let value: serde_json::Value =
        serde_json::from_slice(json).map_err(|e| MfbError::BadHeader {
            file: file.into(),
            reason: e.to_string(),
        })?;
    let version = value
        .get("format_version")
        .and_then(|v| v.as_u64())
        .ok_or_else(|| MfbError::BadHeader {
            file: file.into(),
            reason: "no format_version".into(),
        })?;
    if version > FORMAT_VERSION as u64 {
        return Err(MfbError::FutureVersion {
            file: file.into(),
            found: version.min(u32::MAX as u64) as u32,
            supported: FORMAT_VERSION,
        });
    }
    if version == 0 {
        return Err(MfbError::BadHeader {
            file: file.into(),
            reason: "format_version 0 does not exist (versions start at 1)".into(),
        });
    }
    if version >= HEADER_CHECKSUM_VERSION {
        check_header_checksum(file, json)?;
    }
    let h: MfbHeader = serde_json::from_value(value).map_err(|e| MfbError::BadHeader {
        file: file.into(),
        reason: e.to_string(),
    })?;
    check_header_values(file, &h)?;
    Ok(h)
}

/// Byte length of an array's data (8 bytes per element), `None` on overflow.
fn array_bytes(e: &ArrayEntry) -> Option<u64> {
    e.shape[0]
        .checked_mul(e.shape[1])
        .and_then(|n| n.checked_mul(8))
}

/// Checks that every array of the index lies inside a data section of `data_len` bytes (so a
/// truncated file is refused even when the arrays at its end are not read).
fn check_extent(file: &str, h: &MfbHeader, base: u64, len: u64) -> Result<(), MfbError> {
    let data_len = len.saturating_sub(base);
    for e in &h.arrays {
        let end = array_bytes(e).and_then(|n| e.offset.checked_add(n));
        if end.is_none_or(|end| end > data_len) {
            return Err(MfbError::Truncated {
                file: file.into(),
                what: format!("array `{}`", e.name),
                start: base.saturating_add(e.offset),
                end: end.map_or(u64::MAX, |x| base.saturating_add(x)),
                len,
            });
        }
    }
    Ok(())
}

/// Reads a body. See [`ReadOptions`]. Without shapes only the bytes before the shapes array
/// (written last) are read, so a large soft-tissue body loads in milliseconds.
pub fn read(path: &Path, opts: &ReadOptions) -> Result<ReducedBody, MfbError> {
    use std::io::Read;
    let file = path.display().to_string();
    let io = |source| MfbError::Io {
        file: file.clone(),
        source,
    };
    if !opts.shapes {
        // Checks the whole index against the file's length.
        let h = read_header(path)?;
        let mut f = std::fs::File::open(path).map_err(io)?;
        let mut head = [0u8; 16];
        f.read_exact(&mut head).map_err(io)?;
        let header_len = u64::from_le_bytes(head[8..16].try_into().unwrap_or([0; 8]));
        if let Some(shapes) = h.arrays.iter().find(|a| a.name == "shapes") {
            let others_end = h
                .arrays
                .iter()
                .filter(|a| a.name != "shapes")
                .map(|a| {
                    a.offset
                        .saturating_add(8u64.saturating_mul(a.shape[0]).saturating_mul(a.shape[1]))
                })
                .max()
                .unwrap_or(0);
            if others_end <= shapes.offset {
                let mut bytes = head.to_vec();
                f.take(header_len.saturating_add(others_end))
                    .read_to_end(&mut bytes)
                    .map_err(io)?;
                return decode(&bytes, &file, opts, false);
            }
        }
    }
    let bytes = std::fs::read(path).map_err(io)?;
    from_bytes(&bytes, &file, opts)
}

/// Decodes a body from the bytes of an `.mfb` file (`file` names it in errors).
pub fn from_bytes(bytes: &[u8], file: &str, opts: &ReadOptions) -> Result<ReducedBody, MfbError> {
    decode(bytes, file, opts, true)
}

/// [`from_bytes`]; `whole` = false for the leading part of a file whose index was already
/// checked against its length.
fn decode(
    bytes: &[u8],
    file: &str,
    opts: &ReadOptions,
    whole: bool,
) -> Result<ReducedBody, MfbError> {
    let len = bytes.len() as u64;
    if len < 16 {
        return Err(MfbError::Truncated {
            file: file.into(),
            what: "the file header".into(),
            start: 0,
            end: 16,
            len,
        });
    }
    let hlen = check_start(file, &bytes[..16], len)?;
    let h = parse_header(file, &bytes[16..16 + hlen as usize])?;
    let data = &bytes[16 + hlen as usize..];
    let base = 16 + hlen;
    // The whole index against the whole file, also for the arrays not read here (the shapes
    // without `opts.shapes`); a partial read has checked it against the file's length.
    if whole {
        check_extent(file, &h, base, len)?;
    }
    let arrays = Arrays {
        file,
        h: &h,
        data,
        base,
        len,
        verify: opts.verify,
    };
    let inconsistent = |reason: String| arrays.inconsistent(reason);
    let f64s = |name: &str, shape: [u64; 2]| arrays.f64s(name, shape);
    check_counts(&arrays)?;
    let c = h.counts;
    let nr = c.reduced_dofs;
    let nn = c.nodes as usize;
    let nru = nr as usize;
    let m_r = to_mat(f64s("mass_matrix", [nr, nr])?, nru, nru);
    let k_r = to_mat(f64s("stiffness_matrix", [nr, nr])?, nru, nru);
    // The damping matrix is rebuilt from the header's model, but its stored bytes are still
    // checked: a damaged file is refused, not half-used.
    f64s("damping_matrix", [nr, nr])?;
    let fixed = f64s("fixed_interface_eigenvalues", [c.modes, 1])?;
    let ortho = f64s("orthonormal_eigenvalues", [nr, 1])?;
    let basis = to_mat(f64s("orthonormal_basis", [nr, nr])?, nru, nru);
    let xyz = f64s("nodes", [c.nodes, 3])?;
    let nodes: Vec<[f64; 3]> = (0..nn)
        .map(|i| [xyz[i], xyz[nn + i], xyz[2 * nn + i]])
        .collect();
    let mesh = decode_mesh(&arrays)?;
    let moments = decode_moments(&arrays)?;
    let shapes = match (opts.shapes, arrays.find("shapes")) {
        (true, Some(_)) => {
            let v = f64s("shapes", [3 * c.nodes, nr])?;
            Some(Shapes {
                data: Arc::new(to_mat(v, 3 * nn, nru)),
                columns: (0..nru).collect(),
                modal_scale: 1.0,
            })
        }
        _ => None,
    };
    if let Err(e) = h.damping.validate() {
        return Err(inconsistent(e.to_string()));
    }
    Ok(ReducedBody {
        interfaces: h.interfaces,
        k_r,
        m_r,
        fixed_eigenvalues: fixed,
        fixed_mode_index: h.fixed_mode_index,
        residual: h.residual_vectors.unwrap_or_default(),
        ortho_eigenvalues: ortho,
        ortho_basis: basis,
        n_rigid: c.rigid_modes as usize,
        damping: h.damping,
        mass: h.mass_properties,
        moments,
        invariants: OnceLock::new(),
        shapes,
        nodes: Arc::new(nodes),
        mesh,
        material: h.material,
        max_freq_hz: h.max_freq_hz,
        effective_cutoff_hz: h.effective_cutoff_hz.unwrap_or(h.max_freq_hz),
        sturm_count: h.sturm_count,
        provenance: h.provenance,
        timing: h.timing,
        residuals: h.residuals,
    })
}

/// The arrays of a file being read: the index, the bytes after the header, and how to
/// check them.
struct Arrays<'a> {
    file: &'a str,
    h: &'a MfbHeader,
    /// The bytes after the JSON header.
    data: &'a [u8],
    /// Offset of `data` in the file.
    base: u64,
    /// Length of the file (bytes).
    len: u64,
    verify: bool,
}

impl Arrays<'_> {
    fn inconsistent(&self, reason: String) -> MfbError {
        MfbError::Inconsistent {
            file: self.file.into(),
            reason,
        }
    }

    fn find(&self, name: &str) -> Option<&ArrayEntry> {
        self.h.arrays.iter().find(|a| a.name == name)
    }

    /// The bytes of an array, checked against the file's length and (with `verify`) its
    /// SHA-256.
    fn raw(&self, e: &ArrayEntry) -> Result<&[u8], MfbError> {
        let n = e.shape[0]
            .checked_mul(e.shape[1])
            .and_then(|n| n.checked_mul(8));
        let end = n.and_then(|n| e.offset.checked_add(n));
        match end {
            Some(end) if end <= self.data.len() as u64 => {
                let s = &self.data[e.offset as usize..end as usize];
                if self.verify && super::build::sha256_hex(s) != e.sha256 {
                    return Err(MfbError::Checksum {
                        file: self.file.into(),
                        array: e.name.clone(),
                    });
                }
                Ok(s)
            }
            _ => Err(MfbError::Truncated {
                file: self.file.into(),
                what: format!("array `{}`", e.name),
                start: self.base + e.offset,
                end: end.map_or(u64::MAX, |x| self.base + x),
                len: self.len,
            }),
        }
    }

    /// An f64 array of the given shape (column-major values).
    fn f64s(&self, name: &str, shape: [u64; 2]) -> Result<Vec<f64>, MfbError> {
        let e = self
            .find(name)
            .ok_or_else(|| self.inconsistent(format!("array `{name}` is missing")))?;
        if e.dtype != "f64" || e.shape != shape {
            return Err(self.inconsistent(format!(
                "array `{name}` is {} {:?}, expected f64 {shape:?}",
                e.dtype, e.shape
            )));
        }
        let s = self.raw(e)?;
        Ok(s.chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().unwrap_or([0; 8])))
            .collect())
    }
}

/// A column-major `r × c` matrix from its values.
fn to_mat(v: Vec<f64>, r: usize, c: usize) -> Mat<f64> {
    Mat::<f64>::from_fn(r, c, |i, j| v[j * r + i])
}

/// The header's counts must add up and its interfaces name nodes of the file.
fn check_counts(a: &Arrays<'_>) -> Result<(), MfbError> {
    let h = a.h;
    let c = h.counts;
    if c.boundary_dofs != 6 * c.interfaces
        || c.reduced_dofs != c.boundary_dofs + c.modes + c.residual_vectors
        || h.residual_vectors.map_or(0, |r| r.count as u64) != c.residual_vectors
        || h.interfaces.len() as u64 != c.interfaces
        || h.fixed_mode_index.len() as u64 != c.modes
        || !(c.rigid_modes == 0 || c.rigid_modes == 6)
    {
        return Err(a.inconsistent(format!("counts do not add up: {c:?}")));
    }
    let nn = c.nodes as usize;
    for itf in &h.interfaces {
        if let Some(&bad) = itf.slave_nodes.iter().find(|&&n| n >= nn) {
            return Err(
                a.inconsistent(format!("interface `{}` names node {bad} of {nn}", itf.name))
            );
        }
    }
    Ok(())
}

/// The mesh of the body, if the file holds one (element order and connectivity).
fn decode_mesh(a: &Arrays<'_>) -> Result<Option<Arc<BodyMesh>>, MfbError> {
    let (h, nn) = (a.h, a.h.counts.nodes as usize);
    let c = h.counts;
    let inconsistent = |reason: String| a.inconsistent(reason);
    Ok(match (h.element_order, a.find("elements")) {
        (Some(deg), Some(e)) => {
            let order = ElementOrder::from_degree(deg).map_err(|e| inconsistent(e.to_string()))?;
            let npe = order.nodes_per_element() as u64;
            if e.dtype != "u64" || e.shape != [npe, c.elements] {
                return Err(inconsistent(format!(
                    "array `elements` has shape {:?}",
                    e.shape
                )));
            }
            let s = a.raw(e)?;
            let elements: Vec<usize> = s
                .chunks_exact(8)
                .map(|b| u64::from_le_bytes(b.try_into().unwrap_or([0; 8])) as usize)
                .collect();
            if let Some(&bad) = elements.iter().find(|&&n| n >= nn) {
                return Err(inconsistent(format!("an element names node {bad} of {nn}")));
            }
            Some(Arc::new(BodyMesh { order, elements }))
        }
        (None, None) => None,
        _ => {
            return Err(inconsistent(
                "element order and connectivity disagree".into(),
            ));
        }
    })
}

/// The shape moments behind the inertia invariants, if the file holds them.
fn decode_moments(a: &Arrays<'_>) -> Result<Option<ShapeMoments>, MfbError> {
    let nr = a.h.counts.reduced_dofs;
    let nru = nr as usize;
    Ok(match &a.h.moments {
        Some(s) => {
            let a1 = to_mat(a.f64s("moments_a1", [3, nr])?, 3, nru);
            let a2 = to_mat(a.f64s("moments_a2", [9, nr])?, 9, nru);
            let a3v = a.f64s("moments_a3", [nr, 9 * nr])?;
            let a3 = (0..9)
                .map(|b| {
                    let off = b * nru * nru;
                    Mat::<f64>::from_fn(nru, nru, |i, j| a3v[off + j * nru + i])
                })
                .collect();
            Some(ShapeMoments {
                w0: s.w0,
                w1: s.w1,
                w2: s.w2,
                a1,
                a2,
                a3,
            })
        }
        None => None,
    })
}
