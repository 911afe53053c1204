//! Multibody models of the hand and of the middle-finger rig, generated from the parameters:
//! bones (rigid solid cylinders, the palm a block), wobbling masses (rigid tubes and a rigid
//! block with a cavity, or Craig–Bampton bodies meshed from the same geometry), 6D bushings
//! between each bone and its wobbling mass, hinges and cardans with joint torques on every axis.
//!
//! The result is a plain [`ModelFile`] (the `modalflex run` format), so a built model can be
//! written to TOML and run, and a [`WobblingMassMesh`] per flexible wobbling mass telling what to
//! reduce. Body names use underscores (`middle_proximal`, `middle_proximal_wm`); markers are
//! `body.name`. Every frame comes from [`super::geometry`].
//!
//! Conventions of the bodies (so that a rigid and a flexible wobbling mass carry the same frame):
//! the body frame of every finger bone and wobbling mass has its z axis along the bone and its
//! x axis palmar (the segment's −z); a rigid bone or tube is centred on its body origin, a
//! flexible tube's body origin is its mesh origin (the proximal end of its axis, the tube
//! generator's z = 0). Interaction dummies are patches of the tube's outer surface centred on
//! the palmar side (polar angle 0 in the mesh frame).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

use super::geometry::{HandGeometry, HandSegment, JointKind, hand_geometry, tube_mesh_to_segment};
use super::params::HandParams;
use crate::fe::Material;
use crate::mbs::model::{
    BodySpec, ContactSpec, ForceSpec, FreqRange, FrfSpec, JointSpec, JointSpringSpec, MarkerSpec,
    ModelFile, ModelHeader, OneOrSix, ProbeSpec, RotationSpec, ShapeSpec, SignalSpec, StaticsSpec,
};
use crate::mesh::generate::{BoxCavitySpec, BoxSpec, TubeSpec, box_with_cavity, tube};
use crate::mesh::{ElementOrder, TetMesh};
use crate::modal::build::ReductionSpec;
use crate::modal::damping::Damping;
use crate::modal::interface::{InterfaceSpec, Spider, Weighting};

/// How the wobbling masses are represented.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Variant {
    /// Rigid tubes (and a rigid palm block) with the mass properties of their geometry.
    Rigid,
    /// Craig–Bampton bodies meshed from the same geometry, reduced at the cutoff.
    Flexible,
}

impl Variant {
    /// `rigid` or `flexible`.
    pub fn name(self) -> &'static str {
        match self {
            Variant::Rigid => "rigid",
            Variant::Flexible => "flexible",
        }
    }
}

/// The impedance rigs: the hand paper's single-finger set-up (its Fig. 5) for each long
/// finger and for the thumb, and the whole hand gripping the handle. A rig is named on the
/// command line by [`Rig::name`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Rig {
    /// The index finger (digit II).
    Index,
    /// The middle finger (digit III), the paper's measured rig and the default.
    #[default]
    Middle,
    /// The ring finger (digit IV).
    Ring,
    /// The little finger (digit V).
    Little,
    /// The thumb (digit I): the single-digit rig with the coupling at the CMC joint, the
    /// proximal phalanx welded to the handle, metacarpal and distal pads in contact.
    Thumb,
    /// The whole hand closed on the handle (see [`super::grip`]).
    Grip,
}

impl Rig {
    /// Every rig, in list order.
    pub const ALL: [Rig; 6] = [
        Rig::Index,
        Rig::Middle,
        Rig::Ring,
        Rig::Little,
        Rig::Thumb,
        Rig::Grip,
    ];

    /// The rig's name, also the digit's key prefix in the parameter file (`middle`, `thumb`)
    /// for the single-digit rigs.
    pub fn name(self) -> &'static str {
        match self {
            Rig::Index => "index",
            Rig::Middle => "middle",
            Rig::Ring => "ring",
            Rig::Little => "little",
            Rig::Thumb => "thumb",
            Rig::Grip => "grip",
        }
    }

    /// The digit's segments (proximal to distal) and joints (base to tip) of a single-digit
    /// rig; `None` for the grip. The middle segment is the one welded to the handle.
    pub fn digit(self) -> Option<([&'static str; 3], [&'static str; 3])> {
        match self {
            Rig::Grip => None,
            Rig::Thumb => Some((super::params::THUMB_SEGMENTS, ["cmc", "mcp", "ip"])),
            _ => Some((super::params::FINGER_SEGMENTS, ["mcp", "pip", "dip"])),
        }
    }

    /// One line on what the rig is.
    pub fn describe(self) -> String {
        match self {
            Rig::Thumb => "thumb: coupling dummy on a 3D spring-damper at the CMC, CMC and MCP cardans, IP hinge, proximal phalanx welded to the handle, metacarpal (thenar) and distal pads in contact, preload and 1 N force along the pull (the finger rig of the hand paper's Fig. 5 for the thumb)".into(),
            Rig::Grip => "grip: the whole 32-body hand closed on the handle, palm and the pads of all five digits in contact, the palm's wrist end on the coupling spring-damper, grip force (rig.grip_force) across the instrumented handle's halves, push along the forearm (rig.push_force); impedance along x, y, z or the 3x3 matrix (--direction)".into(),
            _ => format!(
                "{} finger: coupling dummy on a 3D spring-damper at the MCP, MCP cardan, PIP and DIP hinges, middle phalanx welded to the handle, proximal and distal pads in contact, preload and 1 N force along the pull (hand paper, Fig. 5)",
                self.name()
            ),
        }
    }

    /// The rig named `name`, or an error listing the rigs.
    pub fn parse(name: &str) -> Result<Rig, HandError> {
        Rig::ALL
            .into_iter()
            .find(|r| r.name() == name)
            .ok_or_else(|| {
                HandError::Option(format!(
                    "unknown rig `{name}`; the rigs are {}",
                    Rig::ALL.map(|r| r.name()).join(", ")
                ))
            })
    }

    /// Builds this rig (see [`build_finger_rig`] and [`super::grip::build_grip_rig`]).
    pub fn build(
        self,
        p: &HandParams,
        variant: Variant,
        files: &FileLayout,
    ) -> Result<HandModel, HandError> {
        match self {
            Rig::Grip => super::grip::build_grip_rig(p, variant, files),
            _ => build_finger_rig(p, self, variant, files),
        }
    }
}

/// `PATH: MESSAGE`, or the message alone when it already starts with the path (a reader's
/// `PATH:LINE:COL: …`), so a data error names its file once.
fn data_display(path: &std::path::Path, message: &str) -> String {
    let p = path.display().to_string();
    if message.starts_with(&p) {
        message.to_string()
    } else {
        format!("{p}: {message}")
    }
}

/// Errors of building a hand model.
#[derive(Debug, thiserror::Error)]
pub enum HandError {
    /// A parameter problem.
    #[error(transparent)]
    Params(#[from] super::params::ParamError),
    /// Meshing a wobbling mass failed.
    #[error("meshing wobbling mass `{body}`: {source}")]
    Mesh {
        /// The body.
        body: String,
        /// Underlying error.
        #[source]
        source: crate::mesh::MeshError,
    },
    /// The rig geometry is impossible with these parameters.
    #[error("rig geometry: {0}")]
    Geometry(String),
    /// A multibody error (model build, statics, FRF).
    #[error(transparent)]
    Mbs(#[from] crate::mbs::MbsError),
    /// A reduction failed.
    #[error("reducing wobbling mass `{body}`: {message}")]
    Reduction {
        /// The body.
        body: String,
        /// What went wrong.
        message: String,
    },
    /// A file could not be written.
    #[error(transparent)]
    Write(#[from] crate::io::WriteError),
    /// Measured data that cannot be used.
    #[error("{}", data_display(.path, .message))]
    Data {
        /// The data file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A bad option.
    #[error("{0}")]
    Option(String),
    /// I/O error on a folder.
    #[error("{path}: {source}")]
    Io {
        /// Path.
        path: PathBuf,
        /// Underlying error.
        #[source]
        source: std::io::Error,
    },
}

/// How a wobbling-mass mesh is generated (cheap to keep; [`MeshRecipe::mesh`] makes it).
#[derive(Clone, Debug, PartialEq)]
pub enum MeshRecipe {
    /// A finger tube along z (generator frame), sets `bore`, `outer`, `ends`.
    Tube(TubeSpec),
    /// The palm block with its bone cavity, sets `cavity`, `xmin` … `zmax`.
    Block(BoxCavitySpec),
}

impl MeshRecipe {
    /// Generates the mesh.
    pub fn mesh(&self) -> Result<TetMesh, crate::mesh::MeshError> {
        match self {
            MeshRecipe::Tube(t) => tube(t),
            MeshRecipe::Block(b) => box_with_cavity(b),
        }
    }
}

/// A flexible wobbling mass to reduce: how to mesh it (in its own frame) and the reduction spec
/// whose `mesh` path is where [`HandModel::write_meshes`] puts the mesh.
#[derive(Clone, Debug)]
pub struct WobblingMassMesh {
    /// Body name in the model.
    pub body: String,
    /// How its mesh is generated.
    pub recipe: MeshRecipe,
    /// Reduction spec (material, patches, interfaces, cutoff, damping).
    pub spec: ReductionSpec,
    /// Cache file of the reduced body.
    pub cache: PathBuf,
}

/// A generated wobbling-mass mesh and the SHA-256 (hex) of its MSH 4.1 bytes.
pub struct GeneratedMesh {
    /// The mesh.
    pub mesh: TetMesh,
    /// SHA-256 of [`crate::mesh::gmsh::msh41_bytes`] of it (its provenance hash).
    pub sha256: String,
}

/// Where a built model's flexible bodies keep their files.
#[derive(Clone, Debug)]
pub struct FileLayout {
    /// Folder of the generated wobbling-mass meshes (`NAME.msh`).
    pub mesh_dir: PathBuf,
    /// Folder of the reduced bodies (`NAME.mfb`), the provenance-checked cache.
    pub cache_dir: PathBuf,
}

/// A built model and what it needs.
#[derive(Clone, Debug)]
pub struct HandModel {
    /// The multibody model.
    pub model: ModelFile,
    /// The variant.
    pub variant: Variant,
    /// Flexible wobbling masses to mesh and reduce (empty for the rigid variant).
    pub wobbling_masses: Vec<WobblingMassMesh>,
    /// Total mass of bones and wobbling masses from their geometry and densities (kg).
    pub mass_kg: f64,
    /// Names of the bone bodies and of the wobbling-mass bodies.
    pub bones: Vec<String>,
    /// Names of the wobbling-mass bodies, in bone order.
    pub wobbling: Vec<String>,
    /// Rig only: geometric facts (handle centre, pull direction, initial penetrations).
    pub rig: Option<RigGeometry>,
    /// Grip rig only: the handle, its halves and contacts, and the digits' activation.
    pub grip: Option<super::grip::GripGeometry>,
}

impl HandModel {
    /// Generates every wobbling-mass mesh in memory and writes each to its spec's `mesh`
    /// path as an output (atomically; a file that already holds the same bytes is left
    /// untouched). The reductions use the meshes in memory with the SHA-256 of these bytes as
    /// their provenance, so they never read the files back (another run rewriting them cannot
    /// change what is reduced), and their cache keys equal those of a model file that reduces
    /// from the written files.
    pub fn generate_meshes(&self) -> Result<Vec<GeneratedMesh>, HandError> {
        let mut out = Vec::with_capacity(self.wobbling_masses.len());
        for w in &self.wobbling_masses {
            let err = |source| HandError::Mesh {
                body: w.body.clone(),
                source,
            };
            let mesh = w.recipe.mesh().map_err(err)?;
            let bytes = crate::mesh::gmsh::msh41_bytes(&mesh).map_err(err)?;
            if let Some(d) = w.spec.mesh.parent()
                && !d.as_os_str().is_empty()
            {
                std::fs::create_dir_all(d).map_err(|source| HandError::Io {
                    path: d.to_path_buf(),
                    source,
                })?;
            }
            if std::fs::read(&w.spec.mesh).ok().as_deref() != Some(&bytes[..]) {
                crate::io::write_atomic(&w.spec.mesh, |f| f.write_all(&bytes))
                    .map_err(|e| err(e.into()))?;
            }
            out.push(GeneratedMesh {
                sha256: crate::modal::build::sha256_hex(&bytes),
                mesh,
            });
        }
        Ok(out)
    }

    /// Writes every wobbling-mass mesh to its spec's `mesh` path ([`Self::generate_meshes`]);
    /// returns each one's node count, in the order of `wobbling_masses`.
    pub fn write_meshes(&self) -> Result<Vec<usize>, HandError> {
        Ok(self
            .generate_meshes()?
            .iter()
            .map(|g| g.mesh.n_nodes())
            .collect())
    }
}

/// Geometry of the middle-finger rig (palm frame = world, m).
#[derive(Clone, Debug, PartialEq)]
pub struct RigGeometry {
    /// Handle axis point (the centre of its cross-section in the finger plane).
    pub handle_centre: [f64; 3],
    /// Handle axis direction (unit).
    pub handle_axis: [f64; 3],
    /// Pull direction of the preload and the dynamic force (unit, from the handle axis towards
    /// the MCP joint: towards the palm, the direction of a gripping action).
    pub pull: [f64; 3],
    /// Initial penetration of the proximal and distal wobbling masses into the handle (m;
    /// negative: a gap).
    pub penetration: [f64; 2],
}

pub(super) fn arr(v: Vector3<f64>) -> [f64; 3] {
    [v.x, v.y, v.z]
}

pub(super) fn parr(v: Point3<f64>) -> [f64; 3] {
    [v.x, v.y, v.z]
}

/// Body name of a segment key (`middle.proximal` → `middle_proximal`).
pub fn body_name(segment_key: &str) -> String {
    segment_key.replace('.', "_")
}

/// Rotation spec of a frame given by its rotation.
fn rot(q: &UnitQuaternion<f64>) -> RotationSpec {
    let m = q.to_rotation_matrix();
    let c = |k: usize| {
        let v = m.matrix().column(k);
        Some([v[0], v[1], v[2]])
    };
    RotationSpec {
        z_axis: c(2),
        x_axis: c(0),
        ..Default::default()
    }
}

/// World frame of a segment body (z along the bone, x palmar).
pub(super) fn body_rotation(seg: &HandSegment) -> UnitQuaternion<f64> {
    seg.frame.rotation * tube_mesh_to_segment()
}

/// Assembles a hand or rig model body by body (shared by the rigs of this module and of
/// [`super::grip`]).
pub(super) struct Builder<'a> {
    pub(super) p: &'a HandParams,
    pub(super) variant: Variant,
    files: &'a FileLayout,
    pub(super) model: ModelFile,
    wobbling_masses: Vec<WobblingMassMesh>,
    mass: f64,
    bones: Vec<String>,
    wobbling: Vec<String>,
}

impl<'a> Builder<'a> {
    pub(super) fn new(
        p: &'a HandParams,
        variant: Variant,
        files: &'a FileLayout,
        name: &str,
    ) -> Self {
        Builder {
            p,
            variant,
            files,
            model: ModelFile {
                model: ModelHeader {
                    name: format!("{name}-{}", variant.name()),
                    description: Some(format!(
                        "generated by modalflex from {} ({} wobbling masses)",
                        p.source(),
                        variant.name()
                    )),
                    gravity: None,
                },
                ..Default::default()
            },
            wobbling_masses: Vec::new(),
            mass: 0.0,
            bones: Vec::new(),
            wobbling: Vec::new(),
        }
    }

    pub(super) fn marker(&mut self, body: &str, name: &str, frame: &Isometry3<f64>) {
        self.model.markers.push(MarkerSpec {
            name: name.to_string(),
            body: body.to_string(),
            position: parr(frame.translation.vector.into()),
            rotation: Some(rot(&frame.rotation)),
            frame: Some("world".into()),
        });
    }

    fn bushing(&mut self, seg_key: &str, bone: &str, wm: &str, wm_marker: &str) {
        let k = |s: &str| self.p.v(&format!("{seg_key}.bushing.{s}"));
        // Marker axes: z along the bone (axial), x and y radial.
        let stiffness = [
            k("k_radial"),
            k("k_radial"),
            k("k_axial"),
            k("kr_radial"),
            k("kr_radial"),
            k("kr_axial"),
        ];
        let damping = [
            k("c_radial"),
            k("c_radial"),
            k("c_axial"),
            k("cr_radial"),
            k("cr_radial"),
            k("cr_axial"),
        ];
        self.model.forces.push(ForceSpec {
            name: format!("{wm}_bushing"),
            kind: "bushing".into(),
            i: Some(format!("{bone}.wm")),
            j: Some(format!("{wm}.{wm_marker}")),
            stiffness: Some(OneOrSix::Six(stiffness)),
            damping: Some(OneOrSix::Six(damping)),
            ..Default::default()
        });
    }

    /// Adds a finger/thumb segment: bone, wobbling mass, bushing, and the dummy marker at
    /// `dummy_x` (m along the tube from its proximal end). Returns the wobbling-mass body name
    /// and the name of its dummy marker.
    pub(super) fn segment(
        &mut self,
        seg: &HandSegment,
        dummy_x: f64,
    ) -> Result<(String, String), HandError> {
        let bone = body_name(&seg.key);
        let wm = format!("{bone}_wm");
        let q = body_rotation(seg);
        let rho_b = self.p.v("bone.density");
        let rho_t = self.p.v("tissue.density");
        let (rb, ro) = (0.5 * seg.bone_diameter, 0.5 * seg.outer_diameter);
        let lt = seg.tube_length;
        self.model.bodies.push(BodySpec {
            name: bone.clone(),
            kind: "rigid".into(),
            shape: Some(ShapeSpec {
                kind: "cylinder".into(),
                radius: Some(rb),
                length: Some(seg.length),
                ..Default::default()
            }),
            density: Some(rho_b),
            position: Some(parr(seg.point([0.5 * seg.length, 0.0, 0.0]))),
            rotation: Some(rot(&q)),
            ..Default::default()
        });
        self.mass += rho_b * std::f64::consts::PI * rb * rb * seg.length;
        self.mass += rho_t * std::f64::consts::PI * (ro * ro - rb * rb) * lt;
        // Bushing point: the centre of the tube on the bone axis (the bore centroid).
        let centre = Isometry3::from_parts(
            Translation3::from(seg.point([0.5 * lt, 0.0, 0.0]).coords),
            q,
        );
        let dummy =
            Isometry3::from_parts(Translation3::from(seg.point([dummy_x, 0.0, 0.0]).coords), q);
        self.marker(&bone, "wm", &centre);
        match self.variant {
            Variant::Rigid => {
                self.model.bodies.push(BodySpec {
                    name: wm.clone(),
                    kind: "rigid".into(),
                    shape: Some(ShapeSpec {
                        kind: "tube".into(),
                        outer_radius: Some(ro),
                        inner_radius: Some(rb),
                        length: Some(lt),
                        ..Default::default()
                    }),
                    density: Some(rho_t),
                    position: Some(parr(centre.translation.vector.into())),
                    rotation: Some(rot(&q)),
                    ..Default::default()
                });
                self.marker(&wm, "bone", &centre);
                self.marker(&wm, "dummy", &dummy);
            }
            Variant::Flexible => {
                let recipe = MeshRecipe::Tube(self.tube_spec(seg));
                // Fail early (naming the body) on a geometry the generator refuses.
                crate::mesh::generate::tube_divisions(&self.tube_spec(seg)).map_err(|source| {
                    HandError::Mesh {
                        body: wm.clone(),
                        source,
                    }
                })?;
                let half = 0.5 * self.p.v("dummy.angle_deg");
                let len = (self.p.v("dummy.length_fraction") * lt).min(lt);
                let z0 = (dummy_x - 0.5 * len).clamp(0.0, lt - len);
                // A hair beyond the patch ends so that nodes on them are taken.
                let tol = 1e-9 * lt;
                let mut patches = BTreeMap::new();
                patches.insert(
                    "dummy".to_string(),
                    format!("sector:{},{},{},{}", -half, half, z0 - tol, z0 + len + tol),
                );
                let interfaces = vec![
                    InterfaceSpec {
                        name: "bone".into(),
                        set: "bore".into(),
                        spider: Spider::Rigid,
                        weighting: Weighting::default(),
                        position: Some([0.0, 0.0, 0.5 * lt]),
                    },
                    InterfaceSpec {
                        name: "dummy".into(),
                        set: "dummy".into(),
                        spider: Spider::Rigid,
                        weighting: Weighting::default(),
                        position: Some([0.0, 0.0, dummy_x]),
                    },
                ];
                let spec = ReductionSpec {
                    mesh: self.files.mesh_dir.join(format!("{wm}.msh")),
                    material: self.tissue()?,
                    patches,
                    interfaces,
                    max_freq_hz: self.p.v("reduction.cutoff"),
                    damping: Damping::ConstantRatio {
                        ratio: self.p.v("tissue.damping_ratio"),
                    },
                    keep_shapes: false,
                    // The refinement step changes the rig's impedance by 5e-9 (measured on
                    // the defaults) and costs a quarter of a cold compare: skipped.
                    refine: false,
                    invariants: true,
                    residual_vectors: self.p.v("reduction.residual_vectors") as usize,
                };
                let cache = self.files.cache_dir.join(format!("{wm}.mfb"));
                self.model.bodies.push(BodySpec {
                    name: wm.clone(),
                    kind: "flexible".into(),
                    position: Some(parr(seg.point([0.0, 0.0, 0.0]))),
                    rotation: Some(rot(&q)),
                    reduction: Some(spec.clone()),
                    cache: Some(cache.display().to_string()),
                    ..Default::default()
                });
                self.wobbling_masses.push(WobblingMassMesh {
                    body: wm.clone(),
                    recipe,
                    spec,
                    cache,
                });
            }
        }
        self.bushing(&seg.key, &bone, &wm, "bone");
        self.bones.push(bone);
        self.wobbling.push(wm.clone());
        Ok((wm, "dummy".into()))
    }

    fn tissue(&self) -> Result<Material, HandError> {
        Material::new(
            self.p.v("tissue.youngs_modulus"),
            self.p.v("tissue.poisson_ratio"),
            self.p.v("tissue.density"),
        )
        .map_err(|e| HandError::Geometry(e.to_string()))
    }

    fn order(&self) -> ElementOrder {
        if self.p.v("mesh.order") == 1.0 {
            ElementOrder::Tet4
        } else {
            ElementOrder::Tet10
        }
    }

    fn tube_spec(&self, seg: &HandSegment) -> TubeSpec {
        TubeSpec {
            outer_diameter: seg.outer_diameter,
            inner_diameter: seg.bone_diameter,
            length: seg.tube_length,
            size: self.p.v("mesh.element_size"),
            order: self.order(),
        }
    }

    /// A joint between two bodies at a hand joint (cardan: universal, hinge: revolute) with
    /// joint torques on every free axis, neutral at the posture.
    pub(super) fn joint(&mut self, j: &super::geometry::HandJoint, parent: &str, child: &str) {
        let (name, kind, frame) = (j.name.as_str(), j.kind, &j.frame);
        let (flexion, abduction) = (j.flexion, j.abduction);
        let p = self.p;
        let k = |s: &str| p.v(&format!("{name}.{s}"));
        // Marker axes: cardan — x = the parent's z (abduction, first axis), y = y (flexion,
        // second axis); hinge — z = y (flexion). The child marker is the parent one turned by
        // the posture, so the joint coordinates start at the posture angles.
        let axes = match kind {
            JointKind::Cardan => {
                nalgebra::Matrix3::from_columns(&[Vector3::z(), Vector3::y(), -Vector3::x()])
            }
            JointKind::Hinge => {
                nalgebra::Matrix3::from_columns(&[Vector3::x(), -Vector3::z(), Vector3::y()])
            }
        };
        let m = UnitQuaternion::from_matrix(&axes);
        let turn = match kind {
            JointKind::Cardan => {
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), abduction)
                    * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), flexion)
            }
            JointKind::Hinge => UnitQuaternion::from_axis_angle(&Vector3::y_axis(), flexion),
        };
        let a = Isometry3::from_parts(frame.translation, frame.rotation * m);
        let b = Isometry3::from_parts(frame.translation, frame.rotation * turn * m);
        let jn = name.replace('.', "_");
        self.marker(parent, &jn, &a);
        self.marker(child, &jn, &b);
        let springs = match kind {
            JointKind::Cardan => vec![
                JointSpringSpec {
                    axis: "rx".into(),
                    stiffness: k("k_abduction"),
                    damping: k("c_abduction"),
                    neutral: abduction,
                },
                JointSpringSpec {
                    axis: "ry".into(),
                    stiffness: k("k_flexion"),
                    damping: k("c_flexion"),
                    neutral: flexion,
                },
            ],
            JointKind::Hinge => vec![JointSpringSpec {
                axis: "rz".into(),
                stiffness: k("k_flexion"),
                damping: k("c_flexion"),
                neutral: flexion,
            }],
        };
        self.model.joints.push(JointSpec {
            name: jn.clone(),
            kind: match kind {
                JointKind::Cardan => "universal",
                JointKind::Hinge => "revolute",
            }
            .into(),
            i: format!("{parent}.{jn}"),
            j: format!("{child}.{jn}"),
            free: None,
            springs,
        });
    }

    pub(super) fn finish(self, rig: Option<RigGeometry>) -> HandModel {
        HandModel {
            model: self.model,
            variant: self.variant,
            wobbling_masses: self.wobbling_masses,
            mass_kg: self.mass,
            bones: self.bones,
            wobbling: self.wobbling,
            rig,
            grip: None,
        }
    }
}

/// Position along a tube (m from its proximal end, within [0, tube length]) of the point of its
/// axis nearest to a world point, and the distance from that axis point.
fn nearest_on_axis(seg: &HandSegment, world: &Point3<f64>) -> (f64, f64) {
    let local = seg.frame.inverse() * world;
    let x = local.x.clamp(0.0, seg.tube_length);
    let d = (local - Point3::new(x, 0.0, 0.0)).norm();
    (x, d)
}

/// The middle-finger impedance rig of the hand paper (Fig. 5): a massless coupling dummy on a
/// 3D spring-damper to ground (translations only), the MCP cardan and the PIP and DIP hinges
/// with joint torques, the middle wobbling mass's interaction dummy fixed to a massless handle
/// that slides on a prismatic joint along the pull direction (towards the palm: from the handle
/// axis to the MCP joint), the proximal and distal wobbling masses in penalty contact with the handle
/// cylinder, a static preload and the driving-point impedance at the handle.
pub fn build_rig(
    p: &HandParams,
    variant: Variant,
    files: &FileLayout,
) -> Result<HandModel, HandError> {
    build_finger_rig(p, Rig::Middle, variant, files)
}

/// The single-digit impedance rig of [`build_rig`] for the digit of `rig`, from that
/// digit's segments, joints and bushings in the parameter file. The model is named
/// `DIGIT-finger-rig-VARIANT` (the thumb's `thumb-rig-VARIANT`); the middle finger's is
/// [`build_rig`]'s. For the thumb the chain is CMC cardan – metacarpal – MCP cardan –
/// proximal – IP hinge – distal: the coupling dummy sits at the CMC, the proximal phalanx is
/// welded to the handle and the metacarpal (thenar) and distal pads touch it.
pub fn build_finger_rig(
    p: &HandParams,
    rig: Rig,
    variant: Variant,
    files: &FileLayout,
) -> Result<HandModel, HandError> {
    let finger = rig.name();
    let (segments, _) = rig
        .digit()
        .ok_or_else(|| HandError::Option(format!("`{finger}` is not a single-digit rig")))?;
    let g = hand_geometry(p);
    let seg = |s: &str| {
        g.segment(&format!("{finger}.{s}"))
            .cloned()
            .ok_or_else(|| HandError::Geometry(format!("no segment {finger}.{s}")))
    };
    let (prox, mid, dist) = (seg(segments[0])?, seg(segments[1])?, seg(segments[2])?);
    let place = RigPlacement::new(p, &prox, &mid, &dist)?;
    let name = if rig == Rig::Thumb {
        "thumb-rig".to_string()
    } else {
        format!("{finger}-finger-rig")
    };
    let mut b = Builder::new(p, variant, files, &name);
    b.model.statics = Some(StaticsSpec {
        tolerance: 1e-10,
        max_iterations: 100,
    });
    b.coupling_dummy(place.mcp);
    let (xp, _) = nearest_on_axis(&prox, &place.centre);
    let (xd, _) = nearest_on_axis(&dist, &place.centre);
    let (wm_p, _) = b.segment(&prox, xp)?;
    let (wm_m, _) = b.segment(&mid, place.x_mid)?;
    let (wm_d, _) = b.segment(&dist, xd)?;
    let prefix = format!("{finger}.");
    for j in g.joints.iter().filter(|j| j.name.starts_with(&prefix)) {
        let parent = if j.parent == "palm" {
            "coupling".to_string()
        } else {
            body_name(&j.parent)
        };
        b.joint(j, &parent, &body_name(&j.child));
    }
    b.handle(&place, &mid, &wm_m);
    for (wm, seg) in [(&wm_p, &prox), (&wm_d, &dist)] {
        b.handle_contact(
            wm,
            "dummy",
            "handle.axis",
            0.5 * seg.outer_diameter,
            place.r_handle,
        );
    }
    b.model.forces.push(ForceSpec {
        name: "preload".into(),
        kind: "force".into(),
        marker: Some("handle.slide".into()),
        direction: Some(arr(place.pull)),
        signal: Some(SignalSpec {
            kind: "constant".into(),
            value: Some(p.v("rig.preload")),
            ..Default::default()
        }),
        ..Default::default()
    });
    b.model.frf = Some(impedance_spec(p, "handle.slide", place.pull));
    let rig = RigGeometry {
        handle_centre: parr(place.centre),
        handle_axis: arr(place.axis),
        pull: arr(place.pull),
        penetration: place.penetration,
    };
    Ok(b.finish(Some(rig)))
}

/// Where the rig's handle sits and which way it pulls (world frame, m).
struct RigPlacement {
    /// Handle radius (m).
    r_handle: f64,
    /// Axial position of the handle along the middle wobbling mass (its midpoint, m).
    x_mid: f64,
    /// Handle axis centre, resting on the palmar surface of the middle wobbling mass.
    centre: Point3<f64>,
    /// Handle axis direction.
    axis: Vector3<f64>,
    /// MCP joint centre.
    mcp: Point3<f64>,
    /// Unit pull direction: from the handle axis to the MCP joint.
    pull: Vector3<f64>,
    /// Initial penetration of the proximal and distal wobbling masses into the handle (m).
    penetration: [f64; 2],
}

impl RigPlacement {
    fn new(
        p: &HandParams,
        prox: &HandSegment,
        mid: &HandSegment,
        dist: &HandSegment,
    ) -> Result<Self, HandError> {
        let r_handle = 0.5 * p.v("handle.diameter");
        let x_mid = 0.5 * mid.tube_length;
        let centre = mid.point([x_mid, 0.0, -(0.5 * mid.outer_diameter + r_handle)]);
        let axis = mid.frame.rotation * Vector3::y();
        let mcp = prox.point([0.0, 0.0, 0.0]);
        let to_mcp = mcp - centre;
        if to_mcp.norm() < r_handle {
            return Err(HandError::Geometry(
                "the rig's base joint (a finger's MCP, the thumb's CMC) lies inside the handle: check the posture and the handle diameter"
                    .into(),
            ));
        }
        // Preload and dynamic force pull the handle towards the palm, the direction of a
        // gripping action (hand paper, sec. 2.2): along the line from the handle axis to the
        // MCP joint.
        let pull = to_mcp.normalize();
        let (_, dp) = nearest_on_axis(prox, &centre);
        let (_, dd) = nearest_on_axis(dist, &centre);
        Ok(RigPlacement {
            r_handle,
            x_mid,
            centre,
            axis,
            mcp,
            pull,
            penetration: [
                r_handle + 0.5 * prox.outer_diameter - dp,
                r_handle + 0.5 * dist.outer_diameter - dd,
            ],
        })
    }
}

/// The z axis of a marker frame turned onto `dir` (a half turn about x if opposite).
pub(super) fn z_onto(dir: &Vector3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::rotation_between(&Vector3::z(), dir).unwrap_or_else(|| {
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
    })
}

impl Builder<'_> {
    /// A preset joint (`fixed`, `prismatic`, …) between markers `i` and `j`, without springs.
    pub(super) fn preset_joint(&mut self, name: &str, kind: &str, i: &str, j: &str) {
        self.model.joints.push(JointSpec {
            name: name.into(),
            kind: kind.into(),
            i: i.into(),
            j: j.into(),
            free: None,
            springs: vec![],
        });
    }

    /// The massless coupling dummy at the MCP joint on a translational spring-damper to
    /// ground per world axis (the rest of the hand and the arm).
    pub(super) fn coupling_dummy(&mut self, mcp: Point3<f64>) {
        let p = self.p;
        self.model.bodies.push(BodySpec {
            name: "coupling".into(),
            kind: "massless".into(),
            position: Some(parr(mcp)),
            ..Default::default()
        });
        let at_mcp =
            Isometry3::from_parts(Translation3::from(mcp.coords), UnitQuaternion::identity());
        self.marker("ground", "coupling", &at_mcp);
        self.marker("coupling", "ground", &at_mcp);
        let springs = ["x", "y", "z"]
            .iter()
            .map(|ax| JointSpringSpec {
                axis: ax.to_string(),
                stiffness: p.v(&format!("rig.coupling_k_{ax}")),
                damping: p.v(&format!("rig.coupling_c_{ax}")),
                neutral: 0.0,
            })
            .collect();
        self.model.joints.push(JointSpec {
            name: "coupling".into(),
            kind: "generic".into(),
            i: "ground.coupling".into(),
            j: "coupling.ground".into(),
            free: Some(vec!["x".into(), "y".into(), "z".into()]),
            springs,
        });
    }

    /// The massless handle, sliding on a prismatic joint along the pull direction and welded
    /// to the interaction dummy of the middle wobbling mass `wm_mid`.
    fn handle(&mut self, place: &RigPlacement, mid: &HandSegment, wm_mid: &str) {
        self.model.bodies.push(BodySpec {
            name: "handle".into(),
            kind: "massless".into(),
            position: Some(parr(place.centre)),
            ..Default::default()
        });
        let at_centre = Translation3::from(place.centre.coords);
        let slide = Isometry3::from_parts(at_centre, z_onto(&place.pull));
        self.marker("ground", "handle", &slide);
        self.marker("handle", "slide", &slide);
        self.marker(
            "handle",
            "axis",
            &Isometry3::from_parts(at_centre, z_onto(&place.axis)),
        );
        let weld = Isometry3::from_parts(
            Translation3::from(mid.point([place.x_mid, 0.0, 0.0]).coords),
            body_rotation(mid),
        );
        self.marker("handle", "weld", &weld);
        self.preset_joint("handle_slide", "prismatic", "ground.handle", "handle.slide");
        self.preset_joint(
            "handle_weld",
            "fixed",
            "handle.weld",
            &format!("{wm_mid}.dummy"),
        );
    }

    /// Penalty contact of the wobbling mass `wm` (a sphere of `radius`, m, at its interaction
    /// dummy: a finger tube's outer radius) with the handle cylinder of radius `r_handle` (m)
    /// about the z axis of the marker `handle`.
    /// Returns the contact's name: `WM_handle` at the marker `dummy`, `WM_MARKER_handle` at
    /// another.
    pub(super) fn handle_contact(
        &mut self,
        wm: &str,
        marker: &str,
        handle: &str,
        radius: f64,
        r_handle: f64,
    ) -> String {
        let p = self.p;
        let name = if marker == "dummy" {
            format!("{wm}_handle")
        } else {
            format!("{wm}_{marker}_handle")
        };
        self.model.contacts.push(ContactSpec {
            name: name.clone(),
            handle: handle.into(),
            handle_radius: r_handle,
            handle_length: None,
            other: format!("{wm}.{marker}"),
            shape: "sphere".into(),
            radius,
            length: None,
            stiffness: p.v("contact.stiffness"),
            exponent: p.v("contact.exponent"),
            damping: p.v("contact.damping"),
            penetration_depth: p.v("contact.penetration_depth"),
        });
        name
    }
}

/// The whole hand (hand paper, Fig. 2): 16 bones each with a wobbling mass on a 6D bushing (32
/// bodies), the palm bone welded to ground, CMC and MCP cardans, thumb IP, PIP and DIP hinges
/// with joint torques on every axis. Interaction dummies sit at the middle of each finger
/// wobbling mass's palmar side (and at the palmar face of the palm's).
pub fn build_hand(
    p: &HandParams,
    variant: Variant,
    files: &FileLayout,
) -> Result<HandModel, HandError> {
    let g: HandGeometry = hand_geometry(p);
    let mut b = Builder::new(p, variant, files, "hand");
    b.model.statics = Some(StaticsSpec {
        tolerance: 1e-10,
        max_iterations: 100,
    });
    let t = g.palm_tissue[2];
    palm(
        &mut b,
        &g,
        "ground.palm",
        &[PalmDummy {
            name: "dummy",
            x: 0.0,
            patch_x: 0.0,
            half_length: 0.3 * g.palm_tissue[0],
            z: -0.5 * t,
        }],
    )?;
    for s in &g.segments {
        b.segment(s, 0.5 * s.tube_length)?;
    }
    for j in &g.joints {
        b.joint(j, &body_name(&j.parent), &body_name(&j.child));
    }
    // One analysis so that `modalflex run` has something to show: the driving-point impedance
    // at the middle finger's middle interaction dummy, pressed palmar (−z of its segment).
    let mid = g
        .segment("middle.middle")
        .ok_or_else(|| HandError::Geometry("no segment middle.middle".into()))?;
    b.model.frf = Some(impedance_spec(
        p,
        "middle_middle_wm.dummy",
        mid.frame.rotation * -Vector3::z(),
    ));
    Ok(b.finish(None))
}

/// The driving-point impedance at `marker` along `direction` over the rig's band.
pub(super) fn impedance_spec(p: &HandParams, marker: &str, direction: Vector3<f64>) -> FrfSpec {
    FrfSpec {
        input: ProbeSpec {
            marker: marker.into(),
            direction: arr(direction),
            rotational: false,
        },
        output: None,
        quantity: "impedance".into(),
        freq_hz: FreqRange {
            start: p.v("rig.f_min"),
            stop: p.v("rig.f_max"),
            step: p.v("rig.f_step"),
        },
        method: None,
    }
}

/// Makes the mesh and cache paths of a model's flexible bodies relative to `base` (the folder
/// the model file is written to), so that the written model runs from anywhere.
pub fn relative_to(model: &mut ModelFile, base: &Path) {
    let rel = |p: &Path| -> PathBuf {
        p.strip_prefix(base)
            .map(Path::to_path_buf)
            .unwrap_or_else(|_| p.to_path_buf())
    };
    for b in &mut model.bodies {
        if let Some(r) = &mut b.reduction {
            r.mesh = rel(&r.mesh);
        }
        if let Some(c) = &b.cache {
            b.cache = Some(rel(Path::new(c)).display().to_string());
        }
    }
}

/// An interaction dummy of the palm wobbling mass (palm frame, m): its patch is a strip of the
/// palmar face, the middle 60 % of its width and `patch_x ± half_length` along it (kept on the
/// face), and its marker sits at (`x`, 0, `z`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct PalmDummy {
    /// Marker and interface name (`dummy`, …).
    pub(super) name: &'static str,
    /// Marker position along the palm (m, palm x).
    pub(super) x: f64,
    /// Patch centre along the palm (m, palm x).
    pub(super) patch_x: f64,
    /// Half the patch's length along the palm (m).
    pub(super) half_length: f64,
    /// Height of the dummy marker (m, palm z): the palmar face, or inside the block where a
    /// contact sphere centred on the marker must reach the face.
    pub(super) z: f64,
}

/// The palm: its bone block welded to the marker `base` (`ground.palm` for the hand; the
/// marker is made at the palm origin), its wobbling mass (a block with the bone's cavity,
/// rigid or reduced) with its interaction dummies (the whole hand's: one in the middle of the
/// palmar face) and the bushing between them.
pub(super) fn palm(
    b: &mut Builder<'_>,
    g: &HandGeometry,
    base: &str,
    dummies: &[PalmDummy],
) -> Result<(), HandError> {
    let rho_b = b.p.v("bone.density");
    let rho_t = b.p.v("tissue.density");
    let (lb, lt) = (g.palm_bone, g.palm_tissue);
    b.model.bodies.push(BodySpec {
        name: "palm".into(),
        kind: "rigid".into(),
        shape: Some(ShapeSpec {
            kind: "box".into(),
            size: Some(lb),
            ..Default::default()
        }),
        density: Some(rho_b),
        ..Default::default()
    });
    b.mass += rho_b * lb[0] * lb[1] * lb[2];
    b.mass += rho_t * (lt[0] * lt[1] * lt[2] - lb[0] * lb[1] * lb[2]);
    let origin = Isometry3::identity();
    let (base_body, base_marker) = base
        .split_once('.')
        .ok_or_else(|| HandError::Geometry(format!("palm base `{base}` is not BODY.MARKER")))?;
    b.marker(base_body, base_marker, &origin);
    b.marker("palm", base_body, &origin);
    b.marker("palm", "wm", &origin);
    b.preset_joint(
        &format!("palm_{base_body}"),
        "fixed",
        base,
        &format!("palm.{base_body}"),
    );
    match b.variant {
        Variant::Rigid => palm_wm_rigid(b, g, dummies),
        Variant::Flexible => palm_wm_flexible(b, g, dummies)?,
    }
    palm_bushing(b);
    b.bones.push("palm".into());
    b.wobbling.push("palm_wm".into());
    Ok(())
}

/// The rigid palm wobbling mass: the tissue block minus the bone cavity.
fn palm_wm_rigid(b: &mut Builder<'_>, g: &HandGeometry, dummies: &[PalmDummy]) {
    let (lb, lt) = (g.palm_bone, g.palm_tissue);
    let rho_t = b.p.v("tissue.density");
    let origin = Isometry3::identity();
    let block = super::geometry::block_with_cavity(lt, lb, rho_t);
    let i = block.inertia;
    b.model.bodies.push(BodySpec {
        name: "palm_wm".into(),
        kind: "rigid".into(),
        mass: Some(block.mass),
        inertia: Some([i[(0, 0)], i[(1, 1)], i[(2, 2)]]),
        ..Default::default()
    });
    b.marker("palm_wm", "bone", &origin);
    for d in dummies {
        b.marker("palm_wm", d.name, &Isometry3::translation(d.x, 0.0, d.z));
    }
}

/// The flexible palm wobbling mass: a meshed block with a box cavity, reduced with the bone
/// interface on the cavity and an interaction dummy on the palmar face.
fn palm_wm_flexible(
    b: &mut Builder<'_>,
    g: &HandGeometry,
    dummies: &[PalmDummy],
) -> Result<(), HandError> {
    let (lb, lt) = (g.palm_bone, g.palm_tissue);
    // The box generator spans [0, l]: the mesh frame is shifted by half the edges.
    // The palm has its own mesh size and cutoff: at the fingers' settings its block has
    // about 300 000 FE DOFs and 11 800 modes below 1500 Hz (the parameter file gives the
    // truncation check behind the defaults).
    let h = b.p.v("palm.element_size");
    let half = Vector3::new(0.5 * lt[0], 0.5 * lt[1], 0.5 * lt[2]);
    let cmin = [
        half.x - 0.5 * lb[0],
        half.y - 0.5 * lb[1],
        half.z - 0.5 * lb[2],
    ];
    let cmax = [
        half.x + 0.5 * lb[0],
        half.y + 0.5 * lb[1],
        half.z + 0.5 * lb[2],
    ];
    let recipe = MeshRecipe::Block(BoxCavitySpec {
        outer: BoxSpec {
            lx: lt[0],
            ly: lt[1],
            lz: lt[2],
            size: h,
            order: b.order(),
        },
        cavity_min: cmin,
        cavity_max: cmax,
    });
    let (y0, y1) = (half.y - 0.3 * lt[1], half.y + 0.3 * lt[1]);
    let tol = 1e-9 * lt[2];
    let mut patches = BTreeMap::new();
    let mut interfaces = vec![InterfaceSpec {
        name: "bone".into(),
        set: "cavity".into(),
        spider: Spider::Rigid,
        weighting: Weighting::default(),
        position: Some([half.x, half.y, half.z]),
    }];
    for d in dummies {
        let hl = d.half_length.min(0.5 * lt[0]);
        let xc = (half.x + d.patch_x).clamp(hl, lt[0] - hl);
        let (x0, x1) = (xc - hl, xc + hl);
        patches.insert(
            d.name.to_string(),
            format!("box:{x0},{x1},{y0},{y1},{},{}", -tol, tol),
        );
        interfaces.push(InterfaceSpec {
            name: d.name.into(),
            set: d.name.into(),
            spider: Spider::Rigid,
            weighting: Weighting::default(),
            position: Some([half.x + d.x, half.y, half.z + d.z]),
        });
    }
    let spec = ReductionSpec {
        mesh: b.files.mesh_dir.join("palm_wm.msh"),
        material: b.tissue()?,
        patches,
        interfaces,
        max_freq_hz: b.p.v("palm.cutoff"),
        damping: Damping::ConstantRatio {
            ratio: b.p.v("tissue.damping_ratio"),
        },
        keep_shapes: false,
        refine: false, // as for the finger wobbling masses
        invariants: true,
        residual_vectors: b.p.v("reduction.residual_vectors") as usize,
    };
    let cache = b.files.cache_dir.join("palm_wm.mfb");
    b.model.bodies.push(BodySpec {
        name: "palm_wm".into(),
        kind: "flexible".into(),
        position: Some(arr(-half)),
        reduction: Some(spec.clone()),
        cache: Some(cache.display().to_string()),
        ..Default::default()
    });
    b.wobbling_masses.push(WobblingMassMesh {
        body: "palm_wm".into(),
        recipe,
        spec,
        cache,
    });
    Ok(())
}

/// The palm's bone–wobbling-mass bushing.
fn palm_bushing(b: &mut Builder<'_>) {
    // The palm's bushing markers keep the palm axes (those of the flexible mesh's interface):
    // axial = palm x.
    let k = |s: &str| b.p.v(&format!("palm.bushing.{s}"));
    let stiffness = [
        k("k_axial"),
        k("k_radial"),
        k("k_radial"),
        k("kr_axial"),
        k("kr_radial"),
        k("kr_radial"),
    ];
    let damping = [
        k("c_axial"),
        k("c_radial"),
        k("c_radial"),
        k("cr_axial"),
        k("cr_radial"),
        k("cr_radial"),
    ];
    b.model.forces.push(ForceSpec {
        name: "palm_wm_bushing".into(),
        kind: "bushing".into(),
        i: Some("palm.wm".into()),
        j: Some("palm_wm.bone".into()),
        stiffness: Some(OneOrSix::Six(stiffness)),
        damping: Some(OneOrSix::Six(damping)),
        ..Default::default()
    });
}

/// Paths for an exported model: meshes in `STEM-meshes/` and the cache in `STEM-cache/` beside
/// the model file (see [`relative_to`] for the paths written into the model).
pub fn export_layout(model_path: &Path) -> FileLayout {
    let stem = model_path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "hand".into());
    let dir = model_path.parent().unwrap_or(Path::new(""));
    FileLayout {
        mesh_dir: dir.join(format!("{stem}-meshes")),
        cache_dir: dir.join(format!("{stem}-cache")),
    }
}
