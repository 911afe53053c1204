//! The assembled system: bodies, markers, joints, forces and contacts with their coordinate
//! layout, the state, and the evaluation of generalised forces, tangents and constraints that
//! every analysis uses.
//!
//! Coordinates x (length `n_x`): six per moving body — δx (world translation of the centre of
//! mass, m) and δθ (rotation in body axes, rad, R ← R exp([δθ]×)) — then six per interface of
//! each flexible body: w = (t, r), the elastic displacement and small rotation of the interface
//! in body axes. The elastic coordinates ξ (length `n_xi`) of the flexible bodies are separate:
//! w = Φ ξ holds exactly, and the solvers eliminate ξ through it (see `solve.rs`).
//!
//! Every element acts on markers. A marker's world pose (p, R_m) varies with its body's
//! coordinates as δp = δx − [R b]× R δθ + R δt, δφ = R δθ + R J_l(r) δr (b = arm from the
//! centre of mass in body axes, J_l the left Jacobian of SO(3)); an element returns the wrench
//! (f, m) it applies at each marker (world, about the marker origin) and its derivatives with
//! respect to marker motions; the generalised force is Jᵀ(f, m) and the tangent
//! −∂(Jᵀw)/∂x = Jᵀ K_m J plus the geometric term of J's own variation at fixed w:
//! −([b]×[f_b]× + [m_b]×) on (δθ, δθ), [f_b]× on (δθ, δt), −[f_b]× on (δt, δθ),
//! −J_lᵀ[m_b]× on (δr, δθ) and −∂(J_lᵀ m_b)/∂r on (δr, δr), with f_b = Rᵀf, m_b = Rᵀm.

use std::sync::Arc;

use faer::Mat;
use nalgebra::{DMatrix, Isometry3, Matrix3, SMatrix, SVector, UnitQuaternion, Vector3};

use super::bodies::{Body, BodyKind, FlexBody};
use super::contact::Contact;
use super::forces::{ForceElement, LoadFrame};
use super::joints::{Axis, Joint};
use super::kinematics::{self, Frame, Relative, skew};
use super::{MbsError, Result, invalid};

/// Index of a marker in [`System::markers`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct MarkerId(pub usize);

/// A named frame fixed on a body (or an interface node of a flexible body).
#[derive(Clone, Debug)]
pub struct Marker {
    /// Full name `body.marker`.
    pub name: String,
    /// Body index.
    pub body: usize,
    /// Pose relative to the body's centre-of-mass frame (body axes).
    pub local: Frame,
    /// Interface index for the interface markers of a flexible body.
    pub interface: Option<usize>,
}

/// Position of `name` among `names`, or an error naming it as a `what` ("body", "joint").
fn named_index<'a>(
    mut names: impl Iterator<Item = &'a str>,
    what: &'static str,
    name: &str,
) -> Result<usize> {
    names
        .position(|n| n == name)
        .ok_or_else(|| MbsError::UnknownName {
            what,
            name: name.to_string(),
            context: String::new(),
        })
}

/// Index of the body called `name` in `bodies`, or an error naming it.
fn body_index(bodies: &[Body], name: &str) -> Result<usize> {
    named_index(bodies.iter().map(|b| b.name.as_str()), "body", name)
}

/// Assembles a [`System`] step by step (names checked as they are used).
#[derive(Clone, Debug)]
pub struct SystemBuilder {
    bodies: Vec<Body>,
    markers: Vec<Marker>,
    joints: Vec<Joint>,
    forces: Vec<ForceElement>,
    contacts: Vec<Contact>,
    gravity: Vector3<f64>,
}

impl Default for SystemBuilder {
    fn default() -> Self {
        Self::new()
    }
}

impl SystemBuilder {
    /// An empty system with the body `ground` and its marker `ground.origin`.
    pub fn new() -> Self {
        let mut b = Self {
            bodies: vec![Body {
                name: "ground".into(),
                kind: BodyKind::Ground,
                placement: Isometry3::identity(),
            }],
            markers: Vec::new(),
            joints: Vec::new(),
            forces: Vec::new(),
            contacts: Vec::new(),
            gravity: Vector3::zeros(),
        };
        b.markers.push(Marker {
            name: "ground.origin".into(),
            body: 0,
            local: Frame::identity(),
            interface: None,
        });
        b
    }

    /// Gravity acceleration vector (m/s², world); zero = off.
    pub fn set_gravity(&mut self, g: Vector3<f64>) {
        self.gravity = g;
    }

    /// Adds a body (validating its mass data). Creates the marker `name.cm` at the centre of
    /// mass (body axes) and, for a flexible body, one marker `name.<interface>` per interface.
    pub fn add_body(&mut self, body: Body) -> Result<usize> {
        if body.name.is_empty() || body.name.contains('.') {
            return Err(invalid(
                format!("body `{}`", body.name),
                "body names must be non-empty and contain no `.`",
            ));
        }
        if self.bodies.iter().any(|b| b.name == body.name) {
            return Err(MbsError::DuplicateName {
                what: "body",
                name: body.name.clone(),
            });
        }
        let item = format!("body `{}`", body.name);
        let t = body.placement.translation.vector;
        let q = body.placement.rotation.coords;
        if !(t.iter().all(|x| x.is_finite()) && q.iter().all(|x| x.is_finite())) {
            return Err(invalid(
                item,
                "the placement (position, rotation) is not finite",
            ));
        }
        match &body.kind {
            BodyKind::Ground => return Err(invalid(item, "there is only one ground")),
            BodyKind::Rigid(mp) => mp.validate(&item)?,
            BodyKind::Massless => {}
            BodyKind::Flexible(f) => f.validate(&item)?,
        }
        let idx = self.bodies.len();
        let name = body.name.clone();
        let com = body.com();
        let ifaces: Vec<(String, Vector3<f64>)> = match &body.kind {
            BodyKind::Flexible(f) => f
                .interface_names
                .iter()
                .cloned()
                .zip(f.interface_positions.iter().copied())
                .collect(),
            _ => vec![],
        };
        self.bodies.push(body);
        self.markers.push(Marker {
            name: format!("{name}.cm"),
            body: idx,
            local: Frame::identity(),
            interface: None,
        });
        for (k, (iname, pos)) in ifaces.into_iter().enumerate() {
            self.markers.push(Marker {
                name: format!("{name}.{iname}"),
                body: idx,
                local: Frame {
                    p: pos - com,
                    r: Matrix3::identity(),
                },
                interface: Some(k),
            });
        }
        Ok(idx)
    }

    /// Body index by name.
    pub fn body(&self, name: &str) -> Result<usize> {
        body_index(&self.bodies, name)
    }

    /// Adds a marker `body.name` at `position` with axes `rotation` (both in the body frame,
    /// i.e. relative to the body's placement frame, not its centre of mass).
    pub fn add_marker(
        &mut self,
        body: &str,
        name: &str,
        position: Vector3<f64>,
        rotation: Matrix3<f64>,
    ) -> Result<MarkerId> {
        let b = self.body(body)?;
        let full = format!("{body}.{name}");
        if name.is_empty() || name.contains('.') {
            return Err(invalid(
                format!("marker `{full}`"),
                "marker names must be non-empty and contain no `.`",
            ));
        }
        if self.markers.iter().any(|m| m.name == full) {
            return Err(MbsError::DuplicateName {
                what: "marker",
                name: full,
            });
        }
        if !position.iter().all(|x| x.is_finite()) {
            return Err(invalid(
                format!("marker `{full}`"),
                "the position is not finite",
            ));
        }
        if !is_rotation(&rotation) {
            return Err(invalid(
                format!("marker `{full}`"),
                "orientation is not a proper rotation (orthonormal, det = +1)",
            ));
        }
        if let BodyKind::Flexible(_) = self.bodies[b].kind {
            return Err(invalid(
                format!("marker `{full}`"),
                "markers on a flexible body are its interfaces (and `cm`); add the point as an interface of the reduction",
            ));
        }
        let com = self.bodies[b].com();
        self.markers.push(Marker {
            name: full,
            body: b,
            local: Frame {
                p: position - com,
                r: rotation,
            },
            interface: None,
        });
        Ok(MarkerId(self.markers.len() - 1))
    }

    /// Adds a marker given in world coordinates at the initial placement.
    pub fn add_marker_world(
        &mut self,
        body: &str,
        name: &str,
        position: Vector3<f64>,
        rotation: Matrix3<f64>,
    ) -> Result<MarkerId> {
        let b = self.body(body)?;
        let inv = self.bodies[b].placement.inverse();
        let p = inv * nalgebra::Point3::from(position);
        let r = inv.rotation.to_rotation_matrix().into_inner() * rotation;
        self.add_marker(body, name, p.coords, r)
    }

    /// Marker by full name `body.marker`.
    pub fn marker(&self, name: &str) -> Result<MarkerId> {
        find_marker(&self.markers, &self.bodies, name, "")
    }

    /// Marker by full name, naming the user in the error (e.g. " in joint `mcp`").
    pub fn marker_in(&self, name: &str, context: &str) -> Result<MarkerId> {
        find_marker(&self.markers, &self.bodies, name, context)
    }

    /// Adds a joint.
    pub fn add_joint(&mut self, joint: Joint) -> Result<()> {
        if self.joints.iter().any(|j| j.name == joint.name) {
            return Err(MbsError::DuplicateName {
                what: "joint",
                name: joint.name,
            });
        }
        if self.markers[joint.i.0].body == self.markers[joint.j.0].body {
            return Err(invalid(
                format!("joint `{}`", joint.name),
                "both markers are on the same body",
            ));
        }
        self.joints.push(joint);
        Ok(())
    }

    /// Adds a force element.
    pub fn add_force(&mut self, f: ForceElement) -> Result<()> {
        f.validate()?;
        if self.forces.iter().any(|g| g.name() == f.name()) {
            return Err(MbsError::DuplicateName {
                what: "force",
                name: f.name().to_string(),
            });
        }
        self.forces.push(f);
        Ok(())
    }

    /// Adds a contact.
    pub fn add_contact(&mut self, c: Contact) -> Result<()> {
        c.validate()?;
        if self.markers[c.handle.0].body == self.markers[c.other.0].body {
            return Err(invalid(
                format!("contact `{}`", c.name),
                "the handle and the other marker are on the same body (a body cannot touch itself)",
            ));
        }
        if self.contacts.iter().any(|g| g.name == c.name) {
            return Err(MbsError::DuplicateName {
                what: "contact",
                name: c.name,
            });
        }
        self.contacts.push(c);
        Ok(())
    }

    /// Lays out the coordinates, resolves neutral positions at assembly, checks that every
    /// joint is assembled and finds redundant constraint equations (reported, then dropped).
    pub fn build(self) -> Result<System> {
        if !self.gravity.iter().all(|x| x.is_finite()) {
            return Err(invalid(
                "gravity",
                format!("must be finite (m/s^2), got {:?}", self.gravity.as_slice()),
            ));
        }
        let mut body_off = vec![None; self.bodies.len()];
        let mut n = 0;
        for (b, body) in self.bodies.iter().enumerate() {
            if !matches!(body.kind, BodyKind::Ground) {
                body_off[b] = Some(n);
                n += 6;
            }
        }
        let mut iface_off = vec![Vec::new(); self.bodies.len()];
        let mut flex = Vec::new();
        let mut n_xi = 0;
        for (b, body) in self.bodies.iter().enumerate() {
            if let BodyKind::Flexible(f) = &body.kind {
                let w_off = n;
                for _ in 0..f.n_interfaces() {
                    iface_off[b].push(n);
                    n += 6;
                }
                flex.push(FlexSlot {
                    body: b,
                    xi_off: n_xi,
                    w_off,
                    data: f.clone(),
                });
                n_xi += f.n_modes();
            }
        }
        let mut sys = System {
            bodies: self.bodies,
            markers: self.markers,
            joints: self.joints,
            forces: self.forces,
            contacts: self.contacts,
            gravity: self.gravity,
            body_off,
            iface_off,
            flex,
            n_x: n,
            n_xi,
            rows: Vec::new(),
            redundant: Vec::new(),
            spring_lengths: Vec::new(),
            bushing_neutral: Vec::new(),
        };
        let st = sys.initial_state();
        // Resolve assembly-length defaults.
        let mut lens = Vec::new();
        let mut neut = Vec::new();
        for f in &sys.forces {
            match f {
                ForceElement::SpringDamper(s) => {
                    let l = (sys.marker_frame(&st, s.j).p - sys.marker_frame(&st, s.i).p).norm();
                    if l < 1e-12 {
                        return Err(invalid(
                            format!("force `{}`", s.name),
                            "the markers of a line-of-action spring-damper coincide; use a bushing for a 3D spring-damper",
                        ));
                    }
                    lens.push(s.free_length.unwrap_or(l));
                    neut.push(SVector::zeros());
                }
                ForceElement::Bushing(b) => {
                    let rel = kinematics::relative(
                        &sys.marker_frame(&st, b.i),
                        &sys.marker_frame(&st, b.j),
                    );
                    lens.push(0.0);
                    neut.push(b.neutral.unwrap_or(rel.s));
                }
                ForceElement::Load(_) => {
                    lens.push(0.0);
                    neut.push(SVector::zeros());
                }
            }
        }
        sys.spring_lengths = lens;
        sys.bushing_neutral = neut;
        // Assembly check of locked axes.
        let mut rows = Vec::new();
        for (ji, j) in sys.joints.iter().enumerate() {
            let rel =
                kinematics::relative(&sys.marker_frame(&st, j.i), &sys.marker_frame(&st, j.j));
            for a in j.locked_axes() {
                let v = rel.s[a.index()];
                let tol = 1e-9; // m or rad
                if v.abs() > tol {
                    let unit = if a.is_rotation() { "rad" } else { "m" };
                    let what = match (j.kind, a) {
                        ("universal", Axis::Rz) => {
                            " (the cardan axes, x of the first marker and y of the second, are not orthogonal)"
                        }
                        _ => "",
                    };
                    return Err(MbsError::NotAssembled {
                        joint: j.name.clone(),
                        message: format!(
                            "locked axis `{}` is off by {v:e} {unit} between `{}` and `{}`{what}",
                            a.name(),
                            sys.markers[j.i.0].name,
                            sys.markers[j.j.0].name
                        ),
                    });
                }
                rows.push((ji, a.index()));
            }
            for s in &j.springs {
                if j.locked[s.axis.index()] {
                    return Err(invalid(
                        format!("joint `{}`", j.name),
                        format!("spring on locked axis `{}`", s.axis.name()),
                    ));
                }
            }
        }
        sys.rows = rows;
        let g = sys.constraint_jacobian(&st);
        let (keep, drop) = super::dense::independent_rows(g.as_ref(), 1e-9);
        sys.redundant = drop
            .iter()
            .map(|&r| {
                let (ji, a) = sys.rows[r];
                format!(
                    "joint `{}` axis `{}`",
                    sys.joints[ji].name,
                    Axis::ALL[a].name()
                )
            })
            .collect();
        sys.rows = keep.iter().map(|&r| sys.rows[r]).collect();
        Ok(sys)
    }
}

fn find_marker(markers: &[Marker], bodies: &[Body], name: &str, context: &str) -> Result<MarkerId> {
    if let Some(i) = markers.iter().position(|m| m.name == name) {
        return Ok(MarkerId(i));
    }
    let hint = match name.split_once('.') {
        None => " (markers are named `body.marker`)".to_string(),
        Some((b, _)) if !bodies.iter().any(|x| x.name == b) => format!(" (no body `{b}`)"),
        Some((b, _)) => {
            let have: Vec<&str> = markers
                .iter()
                .filter(|m| m.name.starts_with(&format!("{b}.")))
                .map(|m| m.name.as_str())
                .collect();
            format!(" (body `{b}` has {})", have.join(", "))
        }
    };
    Err(MbsError::UnknownName {
        what: "marker",
        name: name.to_string(),
        context: format!("{context}{hint}"),
    })
}

fn is_rotation(r: &Matrix3<f64>) -> bool {
    (r.transpose() * r - Matrix3::identity()).abs().max() < 1e-9
        && (r.determinant() - 1.0).abs() < 1e-9
}

/// A flexible body's place in the coordinates.
#[derive(Clone, Debug)]
pub(crate) struct FlexSlot {
    pub body: usize,
    pub xi_off: usize,
    pub w_off: usize,
    pub data: Arc<FlexBody>,
}

/// Positions, rotations, velocities of all bodies and the elastic coordinates.
#[derive(Clone, Debug)]
pub struct State {
    /// Time, s.
    pub t: f64,
    /// Centre-of-mass position per body (world, m).
    pub x: Vec<Vector3<f64>>,
    /// Orientation per body (body axes → world).
    pub q: Vec<UnitQuaternion<f64>>,
    /// Centre-of-mass velocity per body (world, m/s).
    pub v: Vec<Vector3<f64>>,
    /// Angular velocity per body (body axes, rad/s).
    pub w: Vec<Vector3<f64>>,
    /// Elastic coordinates of all flexible bodies.
    pub xi: Vec<f64>,
    /// Their rates.
    pub xi_dot: Vec<f64>,
}

/// A marker evaluated at a state: pose, velocity and how it moves with the coordinates.
#[derive(Clone, Debug)]
pub(crate) struct MarkerEval {
    pub frame: Frame,
    /// World [v; ω] of the marker origin.
    pub vel: SVector<f64, 6>,
    /// (coordinate offset, 6×6 block of ∂(δp, δφ)/∂coords).
    pub blocks: Vec<(usize, SMatrix<f64, 6, 6>)>,
    /// Body rotation.
    pub rot: Matrix3<f64>,
    /// Arm from the centre of mass in body axes (deformed).
    pub arm: Vector3<f64>,
    /// For interface markers: the w offset and the rotation vector r.
    pub iface: Option<(usize, Vector3<f64>)>,
    /// Body offset (None for ground).
    pub body_off: Option<usize>,
}

/// Generalised forces and tangents at a state.
#[derive(Clone, Debug)]
pub(crate) struct Eval {
    /// Applied + internal + constraint generalised forces on x (inertia excluded).
    pub q: Vec<f64>,
    /// −∂q/∂x (with geometric terms), if requested.
    pub k: Option<Mat<f64>>,
    /// −∂q/∂ẋ, if requested.
    pub c: Option<Mat<f64>>,
}

/// How to evaluate.
#[derive(Clone, Copy, Debug)]
pub(crate) struct EvalMode {
    /// Compute tangents.
    pub tangent: bool,
    /// Static loads (signals at their static value, no time dependence).
    pub statics: bool,
    /// Include the geometric (second-derivative) stiffness of loaded joints, springs and
    /// bushings in the tangent. Linearisation needs it; a time step's Newton converges without
    /// it (at a slightly lower rate) and is several times cheaper.
    pub geometric: bool,
}

/// The assembled multibody system.
#[derive(Clone, Debug)]
pub struct System {
    /// Bodies; index 0 is the ground.
    pub bodies: Vec<Body>,
    /// Markers.
    pub markers: Vec<Marker>,
    /// Joints.
    pub joints: Vec<Joint>,
    /// Force elements.
    pub forces: Vec<ForceElement>,
    /// Contacts.
    pub contacts: Vec<Contact>,
    /// Gravity, m/s² (world).
    pub gravity: Vector3<f64>,
    pub(crate) body_off: Vec<Option<usize>>,
    pub(crate) iface_off: Vec<Vec<usize>>,
    pub(crate) flex: Vec<FlexSlot>,
    pub(crate) n_x: usize,
    pub(crate) n_xi: usize,
    /// Independent constraint equations (joint index, axis index).
    pub(crate) rows: Vec<(usize, usize)>,
    /// Redundant constraint equations found at assembly (dropped), e.g. "joint `a` axis `rx`".
    pub redundant: Vec<String>,
    spring_lengths: Vec<f64>,
    bushing_neutral: Vec<SVector<f64, 6>>,
}

/// Left Jacobian of SO(3): exp([r + δr]) ≈ exp([J_l δr]) exp([r]).
pub(crate) fn left_jacobian(r: &Vector3<f64>) -> Matrix3<f64> {
    let th = r.norm();
    let k = skew(r);
    if th < 1e-6 {
        return Matrix3::identity() + 0.5 * k + k * k / 6.0;
    }
    Matrix3::identity()
        + (1.0 - th.cos()) / (th * th) * k
        + (th - th.sin()) / (th * th * th) * k * k
}

impl System {
    /// Number of body + interface coordinates (rigid/frame and interface w).
    pub fn n_coordinates(&self) -> usize {
        self.n_x
    }
    /// Number of elastic modal coordinates.
    pub fn n_modal(&self) -> usize {
        self.n_xi
    }
    /// Number of independent constraint equations.
    pub fn n_constraints(&self) -> usize {
        self.rows.len()
    }
    /// Degrees of freedom: body and modal coordinates minus independent constraints
    /// (interface coordinates are not independent: w = Φξ).
    pub fn n_dofs(&self) -> usize {
        let n_w: usize = self.flex.iter().map(|f| 6 * f.data.n_interfaces()).sum();
        self.n_x - n_w + self.n_xi - self.rows.len()
    }

    /// Body index by name.
    pub fn body_index(&self, name: &str) -> Result<usize> {
        body_index(&self.bodies, name)
    }
    /// Marker by full name `body.marker`.
    pub fn marker(&self, name: &str) -> Result<MarkerId> {
        find_marker(&self.markers, &self.bodies, name, "")
    }
    /// Marker by full name, naming where it is used in the error.
    pub fn marker_in(&self, name: &str, context: &str) -> Result<MarkerId> {
        find_marker(&self.markers, &self.bodies, name, context)
    }
    /// Joint index by name.
    pub fn joint_index(&self, name: &str) -> Result<usize> {
        named_index(self.joints.iter().map(|j| j.name.as_str()), "joint", name)
    }

    /// The state of the initial placement, at rest.
    pub fn initial_state(&self) -> State {
        let nb = self.bodies.len();
        let mut st = State {
            t: 0.0,
            x: vec![Vector3::zeros(); nb],
            q: vec![UnitQuaternion::identity(); nb],
            v: vec![Vector3::zeros(); nb],
            w: vec![Vector3::zeros(); nb],
            xi: vec![0.0; self.n_xi],
            xi_dot: vec![0.0; self.n_xi],
        };
        for (b, body) in self.bodies.iter().enumerate() {
            let p = body.placement * nalgebra::Point3::from(body.com());
            st.x[b] = p.coords;
            st.q[b] = body.placement.rotation;
        }
        st
    }

    pub(crate) fn flex_slot(&self, body: usize) -> Option<&FlexSlot> {
        self.flex.iter().find(|f| f.body == body)
    }

    /// Interface deformation (t, r) of interface `k` of a flexible body from ξ (or ξ̇).
    pub(crate) fn iface_deformation(
        &self,
        slot: &FlexSlot,
        k: usize,
        xi: &[f64],
    ) -> (Vector3<f64>, Vector3<f64>) {
        let f = &slot.data;
        let x = &xi[slot.xi_off..slot.xi_off + f.n_modes()];
        let mut out = [0.0; 6];
        for (r, o) in out.iter_mut().enumerate() {
            let row = 6 * k + r;
            let mut s = 0.0;
            for (j, xj) in x.iter().enumerate() {
                s += f.phi[(row, j)] * xj;
            }
            *o = s;
        }
        (
            Vector3::new(out[0], out[1], out[2]),
            Vector3::new(out[3], out[4], out[5]),
        )
    }

    /// World frame of a marker.
    pub fn marker_frame(&self, st: &State, m: MarkerId) -> Frame {
        self.marker_eval(st, m).frame
    }

    /// World position of a marker origin, m.
    pub fn marker_position(&self, st: &State, m: MarkerId) -> Vector3<f64> {
        self.marker_eval(st, m).frame.p
    }

    /// World [v; ω] of a marker origin (m/s, rad/s).
    pub fn marker_velocity(&self, st: &State, m: MarkerId) -> SVector<f64, 6> {
        self.marker_eval(st, m).vel
    }

    pub(crate) fn marker_eval(&self, st: &State, m: MarkerId) -> MarkerEval {
        let mk = &self.markers[m.0];
        let b = mk.body;
        let rot = st.q[b].to_rotation_matrix().into_inner();
        let x = st.x[b];
        let omega_w = rot * st.w[b];
        let (mut arm, mut rloc, mut iface) = (mk.local.p, mk.local.r, None);
        let mut vrel = Vector3::zeros();
        let mut wrel = Vector3::zeros();
        let mut jl = Matrix3::identity();
        if let Some(k) = mk.interface {
            let slot = self
                .flex_slot(b)
                .expect("interface marker on a flexible body");
            let (t, r) = self.iface_deformation(slot, k, &st.xi);
            let (td, rd) = self.iface_deformation(slot, k, &st.xi_dot);
            arm += t;
            jl = left_jacobian(&r);
            rloc = kinematics::exp_so3(&r) * rloc;
            vrel = rot * td;
            wrel = rot * (jl * rd);
            iface = Some((self.iface_off[b][k], r));
        }
        let ra = rot * arm;
        let frame = Frame {
            p: x + ra,
            r: rot * rloc,
        };
        let mut vel = SVector::<f64, 6>::zeros();
        vel.fixed_rows_mut::<3>(0)
            .copy_from(&(st.v[b] + omega_w.cross(&ra) + vrel));
        vel.fixed_rows_mut::<3>(3).copy_from(&(omega_w + wrel));
        let mut blocks = Vec::with_capacity(2);
        let body_off = self.body_off[b];
        if let Some(off) = body_off {
            let mut j = SMatrix::<f64, 6, 6>::zeros();
            let a = -skew(&ra) * rot;
            for r in 0..3 {
                j[(r, r)] = 1.0;
                for c in 0..3 {
                    j[(r, 3 + c)] = a[(r, c)];
                    j[(3 + r, 3 + c)] = rot[(r, c)];
                }
            }
            blocks.push((off, j));
        }
        if let Some((woff, _)) = iface {
            let mut j = SMatrix::<f64, 6, 6>::zeros();
            let rj = rot * jl;
            for r in 0..3 {
                for c in 0..3 {
                    j[(r, c)] = rot[(r, c)];
                    j[(3 + r, 3 + c)] = rj[(r, c)];
                }
            }
            blocks.push((woff, j));
        }
        MarkerEval {
            frame,
            vel,
            blocks,
            rot,
            arm,
            iface,
            body_off,
        }
    }

    /// Applies increments: dx on x (w rows ignored), dxi on ξ, scaled by `s`.
    pub(crate) fn apply_increment(&self, st: &mut State, dx: &[f64], dxi: &[f64], s: f64) {
        for (b, off) in self.body_off.iter().enumerate() {
            if let Some(o) = *off {
                st.x[b] += s * Vector3::new(dx[o], dx[o + 1], dx[o + 2]);
                let th = s * Vector3::new(dx[o + 3], dx[o + 4], dx[o + 5]);
                st.q[b] *= UnitQuaternion::from_scaled_axis(th);
            }
        }
        for (x, d) in st.xi.iter_mut().zip(dxi) {
            *x += s * d;
        }
    }

    /// Relative coordinates of a joint at a state.
    pub fn joint_relative(&self, st: &State, joint: usize) -> Relative {
        let j = &self.joints[joint];
        kinematics::relative(&self.marker_frame(st, j.i), &self.marker_frame(st, j.j))
    }

    /// A joint coordinate (m or rad) at a state.
    pub fn joint_coordinate(&self, st: &State, joint: usize, axis: Axis) -> f64 {
        self.joint_relative(st, joint).s[axis.index()]
    }

    /// Constraint values g (independent rows).
    pub(crate) fn constraint_values(&self, st: &State) -> Vec<f64> {
        let mut cache: Vec<Option<Relative>> = vec![None; self.joints.len()];
        self.rows
            .iter()
            .map(|&(ji, a)| {
                let rel = cache[ji].get_or_insert_with(|| self.joint_relative(st, ji));
                rel.s[a]
            })
            .collect()
    }

    /// Constraint Jacobian G (independent rows × n_x).
    pub(crate) fn constraint_jacobian(&self, st: &State) -> Mat<f64> {
        let mut g = Mat::zeros(self.rows.len(), self.n_x);
        let mut last: Option<(usize, Relative, MarkerEval, MarkerEval)> = None;
        for (r, &(ji, a)) in self.rows.iter().enumerate() {
            if last.as_ref().map(|l| l.0) != Some(ji) {
                let j = &self.joints[ji];
                let ea = self.marker_eval(st, j.i);
                let eb = self.marker_eval(st, j.j);
                let rel = kinematics::relative(&ea.frame, &eb.frame);
                last = Some((ji, rel, ea, eb));
            }
            let (_, rel, ea, eb) = last.as_ref().unwrap();
            for (side, me) in [(0usize, ea), (1, eb)] {
                for (off, blk) in &me.blocks {
                    for c in 0..6 {
                        let mut s = 0.0;
                        for k in 0..6 {
                            s += rel.j[(a, 6 * side + k)] * blk[(k, c)];
                        }
                        g[(r, off + c)] += s;
                    }
                }
            }
        }
        g
    }

    /// Adds Jᵀw of a marker to q and, with tangents, the geometric term to k.
    fn scatter_wrench(
        &self,
        me: &MarkerEval,
        w: &SVector<f64, 6>,
        q: &mut [f64],
        k: Option<&mut Mat<f64>>,
    ) {
        for (off, blk) in &me.blocks {
            let g = blk.transpose() * w;
            for i in 0..6 {
                q[off + i] += g[i];
            }
        }
        let Some(k) = k else { return };
        let Some(bo) = me.body_off else {
            // Ground markers: no coordinates.
            return;
        };
        let rt = me.rot.transpose();
        let fb = rt * w.fixed_rows::<3>(0);
        let mb = rt * w.fixed_rows::<3>(3);
        let kth = -(skew(&me.arm) * skew(&fb) + skew(&mb));
        super::dense::add_block3(k, bo + 3, bo + 3, &kth, 1.0);
        if let Some((wo, r)) = me.iface {
            let sf = skew(&fb);
            super::dense::add_block3(k, bo + 3, wo, &sf, 1.0);
            super::dense::add_block3(k, wo, bo + 3, &sf, -1.0);
            let jl = left_jacobian(&r);
            let krt = -(jl.transpose() * skew(&mb));
            super::dense::add_block3(k, wo + 3, bo + 3, &krt, 1.0);
            // −∂(J_l(r)ᵀ m_b)/∂r by central differences.
            let h = 1e-7;
            for c in 0..3 {
                let mut e = Vector3::zeros();
                e[c] = h;
                let d = (left_jacobian(&(r + e)).transpose() * mb
                    - left_jacobian(&(r - e)).transpose() * mb)
                    / (2.0 * h);
                for rr in 0..3 {
                    k[(wo + 3 + rr, wo + 3 + c)] -= d[rr];
                }
            }
        }
    }

    /// Adds Jᵀ K_m J of a pair (or single) of markers: `km` is (6n × 6n) over the markers'
    /// [δp, δφ] (or velocities for damping).
    fn scatter_matrix(&self, mes: &[&MarkerEval], km: &DMatrix<f64>, out: &mut Mat<f64>) {
        for (a, ma) in mes.iter().enumerate() {
            for (b, mb) in mes.iter().enumerate() {
                let blk = km.fixed_view::<6, 6>(6 * a, 6 * b).into_owned();
                if blk.iter().all(|v| *v == 0.0) {
                    continue;
                }
                for (oa, ja) in &ma.blocks {
                    let left = ja.transpose() * blk;
                    for (ob, jb) in &mb.blocks {
                        let p = left * jb;
                        for r in 0..6 {
                            for c in 0..6 {
                                out[(oa + r, ob + c)] += p[(r, c)];
                            }
                        }
                    }
                }
            }
        }
    }

    /// An element written on the relative coordinates of two markers: generalised force
    /// Jᵀ f_s with f_s(s, ṡ), tangents from ∂f_s/∂s and ∂f_s/∂ṡ.
    #[allow(clippy::too_many_arguments)]
    fn relative_element(
        &self,
        ea: &MarkerEval,
        eb: &MarkerEval,
        rel: &Relative,
        fs: &SVector<f64, 6>,
        dfs: &SMatrix<f64, 6, 6>,
        dfv: &SMatrix<f64, 6, 6>,
        geometric: bool,
        ev: &mut Eval,
    ) {
        let w = rel.j.transpose() * fs;
        let wa = w.fixed_rows::<6>(0).into_owned();
        let wb = w.fixed_rows::<6>(6).into_owned();
        self.scatter_wrench(ea, &wa, &mut ev.q, ev.k.as_mut());
        self.scatter_wrench(eb, &wb, &mut ev.q, ev.k.as_mut());
        if let Some(k) = ev.k.as_mut() {
            let mut km = -(rel.j.transpose() * dfs * rel.j);
            if geometric {
                km -= kinematics::relative_hessian(&ea.frame, &eb.frame, fs);
            }
            let km = DMatrix::from_column_slice(12, 12, km.as_slice());
            self.scatter_matrix(&[ea, eb], &km, k);
        }
        if let Some(c) = ev.c.as_mut()
            && dfv.iter().any(|v| *v != 0.0)
        {
            let cm = -(rel.j.transpose() * dfv * rel.j);
            let cm = DMatrix::from_column_slice(12, 12, cm.as_slice());
            self.scatter_matrix(&[ea, eb], &cm, c);
        }
    }

    /// Generalised forces (and tangents) of all elements, gravity and, if given, the
    /// constraint forces −Gᵀλ. Inertia is not included.
    pub(crate) fn evaluate(&self, st: &State, lambda: Option<&[f64]>, mode: EvalMode) -> Eval {
        let n = self.n_x;
        let mut ev = Eval {
            q: vec![0.0; n],
            k: mode.tangent.then(|| Mat::zeros(n, n)),
            c: mode.tangent.then(|| Mat::zeros(n, n)),
        };
        // Gravity at the centres of mass.
        for (b, off) in self.body_off.iter().enumerate() {
            if let Some(o) = *off {
                let (m, _) = self.bodies[b].mass_inertia();
                for i in 0..3 {
                    ev.q[o + i] += m * self.gravity[i];
                }
            }
        }
        // Joints: springs and constraint forces.
        let z6 = SMatrix::<f64, 6, 6>::zeros();
        for (ji, j) in self.joints.iter().enumerate() {
            let mut fs = SVector::<f64, 6>::zeros();
            let mut dfs = SMatrix::<f64, 6, 6>::zeros();
            let mut dfv = SMatrix::<f64, 6, 6>::zeros();
            let has_lambda = lambda.is_some() && self.rows.iter().any(|r| r.0 == ji);
            if j.springs.is_empty() && !has_lambda {
                continue;
            }
            let ea = self.marker_eval(st, j.i);
            let eb = self.marker_eval(st, j.j);
            let rel = kinematics::relative(&ea.frame, &eb.frame);
            let sdot = kinematics::relative_rate(&rel, &ea.vel, &eb.vel);
            for s in &j.springs {
                let a = s.axis.index();
                fs[a] -= s.stiffness * (rel.s[a] - s.neutral) + s.damping * sdot[a];
                dfs[(a, a)] -= s.stiffness;
                dfv[(a, a)] -= s.damping;
            }
            if let Some(l) = lambda {
                for (r, &(jr, a)) in self.rows.iter().enumerate() {
                    if jr == ji {
                        fs[a] -= l[r];
                    }
                }
            }
            self.relative_element(&ea, &eb, &rel, &fs, &dfs, &dfv, mode.geometric, &mut ev);
        }
        for (fi, f) in self.forces.iter().enumerate() {
            match f {
                ForceElement::Bushing(b) => {
                    let ea = self.marker_eval(st, b.i);
                    let eb = self.marker_eval(st, b.j);
                    let rel = kinematics::relative(&ea.frame, &eb.frame);
                    let sdot = kinematics::relative_rate(&rel, &ea.vel, &eb.vel);
                    let fs = -(b.stiffness * (rel.s - self.bushing_neutral[fi])) - b.damping * sdot;
                    self.relative_element(
                        &ea,
                        &eb,
                        &rel,
                        &fs,
                        &(-b.stiffness),
                        &(-b.damping),
                        mode.geometric,
                        &mut ev,
                    );
                }
                ForceElement::SpringDamper(s) => {
                    let ea = self.marker_eval(st, s.i);
                    let eb = self.marker_eval(st, s.j);
                    let d = eb.frame.p - ea.frame.p;
                    let l = d.norm();
                    let e = d / l;
                    let ldot = e.dot(&(eb.vel.fixed_rows::<3>(0) - ea.vel.fixed_rows::<3>(0)));
                    let ten = s.stiffness * (l - self.spring_lengths[fi]) + s.damping * ldot;
                    let mut wa = SVector::<f64, 6>::zeros();
                    wa.fixed_rows_mut::<3>(0).copy_from(&(ten * e));
                    let wb = -wa;
                    self.scatter_wrench(&ea, &wa, &mut ev.q, ev.k.as_mut());
                    self.scatter_wrench(&eb, &wb, &mut ev.q, ev.k.as_mut());
                    if mode.tangent {
                        let eet = e * e.transpose();
                        let kt = s.stiffness * eet + ten / l * (Matrix3::identity() - eet);
                        let ct = s.damping * eet;
                        for (mat, blk) in
                            [(ev.k.as_mut().unwrap(), kt), (ev.c.as_mut().unwrap(), ct)]
                        {
                            let mut km = DMatrix::zeros(12, 12);
                            for r in 0..3 {
                                for c in 0..3 {
                                    km[(r, c)] = blk[(r, c)];
                                    km[(6 + r, 6 + c)] = blk[(r, c)];
                                    km[(r, 6 + c)] = -blk[(r, c)];
                                    km[(6 + r, c)] = -blk[(r, c)];
                                }
                            }
                            self.scatter_matrix(&[&ea, &eb], &km, mat);
                        }
                    }
                }
                ForceElement::Load(l) => {
                    let s = if mode.statics {
                        l.signal.static_value()
                    } else {
                        l.signal.value(st.t)
                    };
                    if s == 0.0 {
                        continue;
                    }
                    let me = self.marker_eval(st, l.marker);
                    let dir = match l.frame {
                        LoadFrame::World => l.direction,
                        LoadFrame::Marker => me.frame.r * l.direction,
                    };
                    let v = dir * s;
                    let mut w = SVector::<f64, 6>::zeros();
                    let o = if l.torque { 3 } else { 0 };
                    w.fixed_rows_mut::<3>(o).copy_from(&v);
                    self.scatter_wrench(&me, &w, &mut ev.q, ev.k.as_mut());
                    if mode.tangent && l.frame == LoadFrame::Marker {
                        // w = R_m d s: ∂w/∂δφ = −[w]×, so K_m = +[w]× on (o, φ).
                        let mut km = DMatrix::zeros(6, 6);
                        let sk = skew(&v);
                        for r in 0..3 {
                            for c in 0..3 {
                                km[(o + r, 3 + c)] = sk[(r, c)];
                            }
                        }
                        self.scatter_matrix(&[&me], &km, ev.k.as_mut().unwrap());
                    }
                }
            }
        }
        for c in &self.contacts {
            let ea = self.marker_eval(st, c.handle);
            let eb = self.marker_eval(st, c.other);
            let (w, cs) = c.wrenches(&ea.frame, &eb.frame, &ea.vel, &eb.vel);
            let wa = w.fixed_rows::<6>(0).into_owned();
            let wb = w.fixed_rows::<6>(6).into_owned();
            self.scatter_wrench(&ea, &wa, &mut ev.q, ev.k.as_mut());
            self.scatter_wrench(&eb, &wb, &mut ev.q, ev.k.as_mut());
            if mode.tangent && cs.penetration > -1e-3 * c.law.penetration_depth {
                let (km, cm) = contact_jacobians(c, &ea, &eb);
                self.scatter_matrix(&[&ea, &eb], &km, ev.k.as_mut().unwrap());
                self.scatter_matrix(&[&ea, &eb], &cm, ev.c.as_mut().unwrap());
            }
        }
        let _ = z6;
        ev
    }

    /// Potential energy (J): gravity, springs, joint springs, bushings, contacts and elastic
    /// strain energy ½Σλξ². Damping and time-dependent loads are not potentials.
    pub fn potential_energy(&self, st: &State) -> f64 {
        let mut e = 0.0;
        for (b, body) in self.bodies.iter().enumerate() {
            let (m, _) = body.mass_inertia();
            e -= m * self.gravity.dot(&st.x[b]);
            // A flexible body's first moment S = I2 + Σ I3_j ξ_j about its frame origin
            // (zero to rounding for cb's mean-axis modes).
            if let Some(f) = self.flex_slot(b)
                && let Some(fi) = self.slot_ffr(f)
            {
                let n = f.data.n_modes();
                let mut sm = fi.s0;
                for k in 0..n {
                    sm += fi.i3[k] * st.xi[f.xi_off + k];
                }
                e -= self.gravity.dot(&(st.q[b] * sm));
            }
        }
        for (ji, j) in self.joints.iter().enumerate() {
            if j.springs.is_empty() {
                continue;
            }
            let rel = self.joint_relative(st, ji);
            for s in &j.springs {
                e += 0.5 * s.stiffness * (rel.s[s.axis.index()] - s.neutral).powi(2);
            }
        }
        for (fi, f) in self.forces.iter().enumerate() {
            match f {
                ForceElement::Bushing(b) => {
                    let rel = kinematics::relative(
                        &self.marker_frame(st, b.i),
                        &self.marker_frame(st, b.j),
                    );
                    let d = rel.s - self.bushing_neutral[fi];
                    e += 0.5 * (d.transpose() * b.stiffness * d)[0];
                }
                ForceElement::SpringDamper(s) => {
                    let l = (self.marker_frame(st, s.j).p - self.marker_frame(st, s.i).p).norm();
                    e += 0.5 * s.stiffness * (l - self.spring_lengths[fi]).powi(2);
                }
                ForceElement::Load(_) => {}
            }
        }
        for c in &self.contacts {
            let z = SVector::<f64, 6>::zeros();
            let cs = c.evaluate(
                &self.marker_frame(st, c.handle),
                &self.marker_frame(st, c.other),
                &z,
                &z,
            );
            if cs.penetration > 0.0 {
                e += c.law.stiffness * cs.penetration.powf(c.law.exponent + 1.0)
                    / (c.law.exponent + 1.0);
            }
        }
        for f in &self.flex {
            for (j, l) in f.data.lambda.iter().enumerate() {
                e += 0.5 * l * st.xi[f.xi_off + j].powi(2);
            }
        }
        e
    }

    /// The full floating-frame inertia of a flexible slot, if its body has invariants.
    fn slot_ffr<'a>(&self, f: &'a FlexSlot) -> Option<&'a super::ffr::FfrInertia> {
        f.data.ffr_inertia().ok()
    }

    /// Kinetic energy (J): ½mv² + ½ωᵀJω of rigid bodies; for flexible bodies the full
    /// floating-frame kinetic energy ([`super::ffr`]) when they have invariants (computed
    /// on first use), else the partial-coupling one (rigid motion + ½Σξ̇²).
    pub fn kinetic_energy(&self, st: &State) -> f64 {
        let mut e = 0.0;
        for (b, body) in self.bodies.iter().enumerate() {
            if let Some(f) = self.flex_slot(b)
                && let Some(fi) = self.slot_ffr(f)
            {
                let n = f.data.n_modes();
                let xd = &st.xi_dot[f.xi_off..f.xi_off + n];
                let t = fi.terms(&st.xi[f.xi_off..f.xi_off + n], xd);
                let a = st.q[b].to_rotation_matrix().into_inner();
                e += fi.kinetic_energy(&t, &a, &st.v[b], &st.w[b], xd);
                continue;
            }
            let (m, j) = body.mass_inertia();
            e += 0.5 * m * st.v[b].norm_squared() + 0.5 * st.w[b].dot(&(j * st.w[b]));
            if let Some(f) = self.flex_slot(b) {
                let n = f.data.n_modes();
                e += 0.5
                    * st.xi_dot[f.xi_off..f.xi_off + n]
                        .iter()
                        .map(|v| v * v)
                        .sum::<f64>();
            }
        }
        e
    }

    /// Linear momentum (N·s) and angular momentum about the world origin (N·m·s) of the
    /// system, world axes; flexible bodies as in [`System::kinetic_energy`].
    pub fn momenta(&self, st: &State) -> (Vector3<f64>, Vector3<f64>) {
        let (mut p, mut h) = (Vector3::zeros(), Vector3::zeros());
        for (b, body) in self.bodies.iter().enumerate() {
            let a = st.q[b].to_rotation_matrix().into_inner();
            if let Some(f) = self.flex_slot(b)
                && let Some(fi) = self.slot_ffr(f)
            {
                let n = f.data.n_modes();
                let xd = &st.xi_dot[f.xi_off..f.xi_off + n];
                let t = fi.terms(&st.xi[f.xi_off..f.xi_off + n], xd);
                let (pb, hb) = fi.momenta(&t, &st.x[b], &a, &st.v[b], &st.w[b], xd);
                p += pb;
                h += hb;
                continue;
            }
            let (m, j) = body.mass_inertia();
            let pb = m * st.v[b];
            p += pb;
            h += st.x[b].cross(&pb) + a * (j * st.w[b]);
        }
        (p, h)
    }

    /// Mass matrix on x (n_x × n_x): diag(m I, J_c) per body; interface rows are zero (their
    /// inertia lives in the unit modal mass of ξ).
    pub(crate) fn mass_matrix(&self) -> Mat<f64> {
        let mut m = Mat::zeros(self.n_x, self.n_x);
        for (b, off) in self.body_off.iter().enumerate() {
            if let Some(o) = *off {
                let (mass, j) = self.bodies[b].mass_inertia();
                for i in 0..3 {
                    m[(o + i, o + i)] = mass;
                }
                super::dense::add_block3(&mut m, o + 3, o + 3, &j, 1.0);
            }
        }
        m
    }

    /// Contact state (penetration, force) of every contact, for reports.
    pub fn contact_states(&self, st: &State) -> Vec<super::contact::ContactState> {
        self.contacts
            .iter()
            .map(|c| {
                let ea = self.marker_eval(st, c.handle);
                let eb = self.marker_eval(st, c.other);
                c.evaluate(&ea.frame, &eb.frame, &ea.vel, &eb.vel)
            })
            .collect()
    }

    /// Describes coordinate `i` of x, e.g. "body `m2` translation along x".
    pub fn describe_coordinate(&self, i: usize) -> String {
        for (b, off) in self.body_off.iter().enumerate() {
            if let Some(o) = *off
                && i >= o
                && i < o + 6
            {
                let k = i - o;
                let ax = ["x", "y", "z"][k % 3];
                return if k < 3 {
                    format!("body `{}` translation along {ax}", self.bodies[b].name)
                } else {
                    format!(
                        "body `{}` rotation about its {ax} axis",
                        self.bodies[b].name
                    )
                };
            }
        }
        for (b, offs) in self.iface_off.iter().enumerate() {
            for (k, o) in offs.iter().enumerate() {
                if i >= *o && i < o + 6 {
                    let name = match &self.bodies[b].kind {
                        BodyKind::Flexible(f) => f.interface_names[k].clone(),
                        _ => k.to_string(),
                    };
                    return format!(
                        "flexible body `{}` interface `{name}` deformation {}",
                        self.bodies[b].name,
                        ["x", "y", "z", "rx", "ry", "rz"][i - o]
                    );
                }
            }
        }
        format!("coordinate {i}")
    }
}

/// Marker-level stiffness and damping of a contact (12 × 12 over [δp, δφ] of handle and other
/// marker), by central differences of the exact wrench (steps 1e-8 m / rad / (m/s)).
fn contact_jacobians(
    c: &Contact,
    ea: &MarkerEval,
    eb: &MarkerEval,
) -> (DMatrix<f64>, DMatrix<f64>) {
    let h = 1e-8;
    let mut km = DMatrix::zeros(12, 12);
    let mut cm = DMatrix::zeros(12, 12);
    for k in 0..12 {
        let (ap, bp) = kinematics::perturb_pair(&ea.frame, &eb.frame, k, h);
        let (am, bm) = kinematics::perturb_pair(&ea.frame, &eb.frame, k, -h);
        let wp = c.wrenches(&ap, &bp, &ea.vel, &eb.vel).0;
        let wm = c.wrenches(&am, &bm, &ea.vel, &eb.vel).0;
        let col = -(wp - wm) / (2.0 * h);
        km.set_column(k, &col);
        let (mut vap, mut vbp, mut vam, mut vbm) = (ea.vel, eb.vel, ea.vel, eb.vel);
        if k < 6 {
            vap[k] += h;
            vam[k] -= h;
        } else {
            vbp[k - 6] += h;
            vbm[k - 6] -= h;
        }
        let wp = c.wrenches(&ea.frame, &eb.frame, &vap, &vbp).0;
        let wm = c.wrenches(&ea.frame, &eb.frame, &vam, &vbm).0;
        cm.set_column(k, &(-(wp - wm) / (2.0 * h)));
    }
    (km, cm)
}
