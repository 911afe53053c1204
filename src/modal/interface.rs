//! Interface nodes of a Craig–Bampton body: a 6-DOF master point tied to a node set by a
//! spider, and the node sets themselves (mesh sets or geometric selectors).
//!
//! - **Rigid spider (RBE2)**: every slave node s moves with the master,
//!   u_s = u_m + θ_m × (x_s − x_m), i.e. u_s = G_s [u_m; θ_m] with G_s = [I₃, −skew(x_s − x_m)].
//!   The slave DOFs are eliminated (the spider adds the rigidity of the patch).
//! - **Distributing spider (RBE3)**: the master is the weighted least-squares rigid motion of
//!   the slaves, [u_m; θ_m] = (BᵀWB)⁻¹BᵀW u_S with B the stacked G_s and W the nodal weights
//!   (tributary surface area or equal). It adds no stiffness: it is six linear constraints
//!   on the slave DOFs (see [`super::craig_bampton`] for how they are applied exactly).
//!
//! The master point defaults to the centroid of the slave nodes (for a tube's `bore` set:
//! a point on the bone axis). DOF order of an interface: x, y, z (m), rx, ry, rz (rad, small
//! rotations about the body axes through the master point).
//!
//! Node-set selectors (the `--patch NAME=SELECTOR` of the CLI):
//! - `box:X0,X1,Y0,Y1,Z0,Z1`: every node inside the closed box (m);
//! - `sector:THETA0,THETA1,Z0,Z1`: the nodes of the `outer` set with polar angle θ in
//!   [THETA0, THETA1] (degrees from +x towards +y about z; −180 ≤ THETA0 < THETA1 ≤ 360,
//!   at most one turn) and z in [Z0, Z1] (m): an interaction-dummy patch on a tube.
//!
//! Both bounds are closed with a tolerance of 1e-9 of the mesh's bounding-box diagonal (box,
//! z) and 1e-9 degree (angle), so nodes placed exactly on a bound are selected whatever the
//! rounding of their coordinates.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Errors of interface and node-set definitions. Each names the interface, set or selector.
#[derive(Debug, thiserror::Error)]
pub enum InterfaceError {
    /// A selector string could not be parsed.
    #[error("selector `{selector}`: {reason}")]
    BadSelector {
        /// The selector as given.
        selector: String,
        /// What is wrong.
        reason: String,
    },
    /// A selector matched no node.
    #[error("selector `{selector}` (patch `{patch}`) matches no node of the mesh")]
    EmptySelector {
        /// Patch name.
        patch: String,
        /// The selector as given.
        selector: String,
    },
    /// A `sector:` selector needs the `outer` node set, which the mesh lacks.
    #[error(
        "selector `{selector}` (patch `{patch}`) needs the node set `outer` (the outer surface), which the mesh does not have; sets: {available}"
    )]
    NoOuterSet {
        /// Patch name.
        patch: String,
        /// The selector as given.
        selector: String,
        /// Sets the mesh has.
        available: String,
    },
    /// A patch name equals a set of the mesh.
    #[error("patch `{0}` has the name of a node set of the mesh; choose another name")]
    PatchShadowsSet(String),
    /// Two patches or two interfaces share a name.
    #[error("{kind} `{name}` is defined twice")]
    DuplicateName {
        /// "patch" or "interface".
        kind: &'static str,
        /// The name.
        name: String,
    },
    /// An interface names a set that neither the mesh nor a patch defines.
    #[error("interface `{interface}`: unknown node set `{set}`; sets: {available}")]
    UnknownSet {
        /// Interface name.
        interface: String,
        /// Set requested.
        set: String,
        /// Sets available (mesh sets and patches).
        available: String,
    },
    /// Two interfaces share a slave node.
    #[error(
        "interfaces `{first}` and `{second}` share node {node} (at {position:?} m): an interface node set may not overlap another"
    )]
    SharedNode {
        /// First interface.
        first: String,
        /// Second interface.
        second: String,
        /// A shared node (zero-based).
        node: usize,
        /// Its coordinates (m).
        position: [f64; 3],
    },
    /// An interface has fewer than 3 non-collinear (weighted) nodes: it cannot carry a moment.
    #[error(
        "interface `{interface}` (set `{set}`): {reason}; an interface needs at least 3 non-collinear nodes to carry a moment"
    )]
    Degenerate {
        /// Interface name.
        interface: String,
        /// Its set.
        set: String,
        /// What was found.
        reason: String,
    },
    /// A node index of a set is out of range.
    #[error("node set `{set}`: node {node} does not exist (the model has {n_nodes} nodes)")]
    NodeOutOfRange {
        /// Set name.
        set: String,
        /// Offending index.
        node: usize,
        /// Number of nodes.
        n_nodes: usize,
    },
    /// An interface position or name is invalid.
    #[error("interface `{interface}`: {reason}")]
    Invalid {
        /// Interface name.
        interface: String,
        /// What is wrong.
        reason: String,
    },
}

/// How an interface node is tied to its node set.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Spider {
    /// RBE2: the slave nodes move rigidly with the master.
    Rigid,
    /// RBE3: the master is the weighted mean motion of the slaves; adds no stiffness.
    Distributed,
}

impl Spider {
    /// The CLI spelling: `rigid` or `distributed`.
    pub fn as_str(self) -> &'static str {
        match self {
            Spider::Rigid => "rigid",
            Spider::Distributed => "distributed",
        }
    }
}

/// Nodal weights of a distributing spider.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Weighting {
    /// Tributary surface area of each slave node on the boundary faces whose nodes all belong
    /// to the set (Tri6 faces split into 4 flat sub-triangles, a third of each to its nodes,
    /// so no corner gets the zero weight of the consistent Tri6 load). Falls back to equal
    /// weights when the set carries no boundary face (e.g. a bundle without faces).
    #[default]
    Area,
    /// Every slave node weighs the same.
    Equal,
}

/// A node-set selector (see the module docs).
#[derive(Clone, Debug, PartialEq)]
pub enum Selector {
    /// Every node in the closed box `[min, max]` (m).
    Box {
        /// Lower corner (m).
        min: [f64; 3],
        /// Upper corner (m).
        max: [f64; 3],
    },
    /// `outer` nodes with polar angle in `[theta0_deg, theta1_deg]` and z in `[z0, z1]`.
    Sector {
        /// Start angle (degrees from +x towards +y).
        theta0_deg: f64,
        /// End angle (degrees).
        theta1_deg: f64,
        /// Lower z (m).
        z0: f64,
        /// Upper z (m).
        z1: f64,
    },
}

impl Selector {
    /// Parses `box:X0,X1,Y0,Y1,Z0,Z1` or `sector:THETA0,THETA1,Z0,Z1`.
    pub fn parse(text: &str) -> Result<Self, InterfaceError> {
        let bad = |reason: String| InterfaceError::BadSelector {
            selector: text.to_string(),
            reason,
        };
        let (kind, rest) = text.split_once(':').ok_or_else(|| {
            bad("expected `box:X0,X1,Y0,Y1,Z0,Z1` or `sector:THETA0,THETA1,Z0,Z1`".into())
        })?;
        let values: Vec<f64> = rest
            .split(',')
            .map(|t| {
                t.trim()
                    .parse::<f64>()
                    .map_err(|e| bad(format!("`{}` is not a number: {e}", t.trim())))
            })
            .collect::<Result<_, _>>()?;
        if let Some(v) = values.iter().find(|v| !v.is_finite()) {
            return Err(bad(format!("{v} is not finite")));
        }
        match kind.trim() {
            "box" => {
                if values.len() != 6 {
                    return Err(bad(format!(
                        "a box needs 6 numbers X0,X1,Y0,Y1,Z0,Z1 (m), got {}",
                        values.len()
                    )));
                }
                for (axis, pair) in ["x", "y", "z"].iter().zip(values.chunks(2)) {
                    if pair[0] > pair[1] {
                        return Err(bad(format!(
                            "{axis} range [{}, {}] is empty (lower bound above upper)",
                            pair[0], pair[1]
                        )));
                    }
                }
                Ok(Selector::Box {
                    min: [values[0], values[2], values[4]],
                    max: [values[1], values[3], values[5]],
                })
            }
            "sector" => {
                if values.len() != 4 {
                    return Err(bad(format!(
                        "a sector needs 4 numbers THETA0,THETA1 (degrees),Z0,Z1 (m), got {}",
                        values.len()
                    )));
                }
                let (t0, t1, z0, z1) = (values[0], values[1], values[2], values[3]);
                if !(-180.0..=360.0).contains(&t0) || !(-180.0..=360.0).contains(&t1) {
                    return Err(bad(format!(
                        "angles must lie in -180...360 degrees, got {t0} and {t1}"
                    )));
                }
                if t0 >= t1 {
                    return Err(bad(format!("THETA0 = {t0} must be below THETA1 = {t1}")));
                }
                if t1 - t0 > 360.0 {
                    return Err(bad(format!(
                        "the sector spans {} degrees, more than one turn",
                        t1 - t0
                    )));
                }
                if z0 > z1 {
                    return Err(bad(format!("z range [{z0}, {z1}] is empty")));
                }
                Ok(Selector::Sector {
                    theta0_deg: t0,
                    theta1_deg: t1,
                    z0,
                    z1,
                })
            }
            other => Err(bad(format!(
                "unknown selector kind `{other}` (expected `box` or `sector`)"
            ))),
        }
    }

    /// The nodes (sorted, zero-based) the selector picks. `outer` is the `outer` node set
    /// (required by `sector:`; `None` gives an empty result, which callers report).
    pub fn select(&self, nodes: &[[f64; 3]], outer: Option<&[usize]>) -> Vec<usize> {
        let tol = 1e-9 * bbox_diagonal(nodes);
        match *self {
            Selector::Box { min, max } => (0..nodes.len())
                .filter(|&n| {
                    (0..3).all(|i| nodes[n][i] >= min[i] - tol && nodes[n][i] <= max[i] + tol)
                })
                .collect(),
            Selector::Sector {
                theta0_deg,
                theta1_deg,
                z0,
                z1,
            } => {
                let Some(outer) = outer else {
                    return Vec::new();
                };
                let atol = 1e-9;
                let mut out: Vec<usize> = outer
                    .iter()
                    .copied()
                    .filter(|&n| {
                        let [x, y, z] = nodes[n];
                        if z < z0 - tol || z > z1 + tol {
                            return false;
                        }
                        let th = y.atan2(x).to_degrees(); // (−180, 180]
                        [th - 360.0, th, th + 360.0]
                            .iter()
                            .any(|&t| t >= theta0_deg - atol && t <= theta1_deg + atol)
                    })
                    .collect();
                out.sort_unstable();
                out.dedup();
                out
            }
        }
    }
}

fn bbox_diagonal(nodes: &[[f64; 3]]) -> f64 {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in nodes {
        for i in 0..3 {
            lo[i] = lo[i].min(p[i]);
            hi[i] = hi[i].max(p[i]);
        }
    }
    if nodes.is_empty() {
        return 0.0;
    }
    (0..3).map(|i| (hi[i] - lo[i]).powi(2)).sum::<f64>().sqrt()
}

/// What a user asks for: an interface node `name` on node set `set` (a mesh set or a patch).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InterfaceSpec {
    /// Interface name (used in `.mfb` files and on the `frf` command line).
    pub name: String,
    /// Node set (mesh set or patch name).
    pub set: String,
    /// Spider type (default rigid).
    #[serde(default = "default_spider")]
    pub spider: Spider,
    /// Weights of a distributing spider (default tributary area; ignored for rigid ones).
    #[serde(default)]
    pub weighting: Weighting,
    /// Master point (m); default: the centroid of the set's nodes.
    #[serde(default)]
    pub position: Option<[f64; 3]>,
}

fn default_spider() -> Spider {
    Spider::Rigid
}

impl InterfaceSpec {
    /// Parses the CLI form `NAME=SET[:rigid|:distributed]`.
    pub fn parse(text: &str) -> Result<Self, InterfaceError> {
        let bad = |reason: &str| InterfaceError::Invalid {
            interface: text.to_string(),
            reason: format!("{reason}; expected NAME=SET[:rigid|:distributed]"),
        };
        let (name, rest) = text.split_once('=').ok_or_else(|| bad("no `=`"))?;
        let (set, spider) = match rest.rsplit_once(':') {
            Some((s, "rigid")) => (s, Spider::Rigid),
            Some((s, "distributed")) => (s, Spider::Distributed),
            Some((_, other)) => {
                return Err(bad(&format!(
                    "unknown spider `{other}` (rigid or distributed)"
                )));
            }
            None => (rest, Spider::Rigid),
        };
        let (name, set) = (name.trim(), set.trim());
        if name.is_empty() || set.is_empty() {
            return Err(bad("empty name or set"));
        }
        Ok(InterfaceSpec {
            name: name.to_string(),
            set: set.to_string(),
            spider,
            weighting: Weighting::Area,
            position: None,
        })
    }
}

/// A resolved interface: master point, spider, slave nodes and (for RBE3) weights.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct InterfaceInfo {
    /// Interface name.
    pub name: String,
    /// The node set it was defined on.
    pub set: String,
    /// Master point (m, mesh/body frame).
    pub position: [f64; 3],
    /// Spider type.
    pub spider: Spider,
    /// Slave nodes (sorted, zero-based mesh node indices).
    pub slave_nodes: Vec<usize>,
    /// Nodal weights of a distributing spider (one per slave node, summing to 1); empty for a
    /// rigid spider.
    pub weights: Vec<f64>,
    /// How the weights were made (`area` or `equal`); `None` for a rigid spider.
    pub weighting: Option<Weighting>,
}

impl InterfaceInfo {
    /// The 3 × 6 rigid-motion matrix G_s of slave node at `x`: u_s = G_s [u_m; θ_m].
    pub fn rigid_map(&self, x: [f64; 3]) -> [[f64; 6]; 3] {
        let r = [
            x[0] - self.position[0],
            x[1] - self.position[1],
            x[2] - self.position[2],
        ];
        // θ × r: x: θy rz − θz ry; y: θz rx − θx rz; z: θx ry − θy rx.
        [
            [1.0, 0.0, 0.0, 0.0, r[2], -r[1]],
            [0.0, 1.0, 0.0, -r[2], 0.0, r[0]],
            [0.0, 0.0, 1.0, r[1], -r[0], 0.0],
        ]
    }
}

/// Named node sets plus optional boundary faces (node lists, Tri3 or Tri6 in Gmsh order) for
/// tributary-area weights: what interfaces are resolved against.
pub struct SetSource<'a> {
    /// Node coordinates (m).
    pub nodes: &'a [[f64; 3]],
    /// Named node sets (sorted, unique indices).
    pub sets: &'a BTreeMap<String, Vec<usize>>,
    /// Boundary faces (each a Tri3 or Tri6 node list); empty when unknown.
    pub faces: Vec<Vec<usize>>,
}

impl<'a> SetSource<'a> {
    /// The node sets and boundary faces of a mesh.
    pub fn from_mesh(mesh: &'a crate::mesh::TetMesh) -> Self {
        let faces = mesh
            .boundary_faces()
            .into_iter()
            .map(|(e, f)| mesh.face_nodes(e, f))
            .collect();
        SetSource {
            nodes: mesh.nodes(),
            sets: mesh.node_sets(),
            faces,
        }
    }
}

/// Resolves patches (name → selector text) and interface specs into interfaces, checking
/// every rule of the module docs: unknown sets, empty selectors, duplicate names, shared
/// nodes, degenerate (collinear) sets.
pub fn resolve(
    source: &SetSource<'_>,
    patches: &[(String, String)],
    specs: &[InterfaceSpec],
) -> Result<Vec<InterfaceInfo>, InterfaceError> {
    let n_nodes = source.nodes.len();
    for (name, nodes) in source.sets {
        if let Some(&bad) = nodes.iter().find(|&&n| n >= n_nodes) {
            return Err(InterfaceError::NodeOutOfRange {
                set: name.clone(),
                node: bad,
                n_nodes,
            });
        }
    }
    let mut patch_sets: BTreeMap<String, Vec<usize>> = BTreeMap::new();
    for (name, text) in patches {
        if source.sets.contains_key(name) {
            return Err(InterfaceError::PatchShadowsSet(name.clone()));
        }
        if patch_sets.contains_key(name) {
            return Err(InterfaceError::DuplicateName {
                kind: "patch",
                name: name.clone(),
            });
        }
        let sel = Selector::parse(text)?;
        let outer = source.sets.get("outer").map(Vec::as_slice);
        if matches!(sel, Selector::Sector { .. }) && outer.is_none() {
            return Err(InterfaceError::NoOuterSet {
                patch: name.clone(),
                selector: text.clone(),
                available: names(source.sets, &patch_sets),
            });
        }
        let nodes = sel.select(source.nodes, outer);
        if nodes.is_empty() {
            return Err(InterfaceError::EmptySelector {
                patch: name.clone(),
                selector: text.clone(),
            });
        }
        patch_sets.insert(name.clone(), nodes);
    }
    let mut out: Vec<InterfaceInfo> = Vec::with_capacity(specs.len());
    for spec in specs {
        if out.iter().any(|i| i.name == spec.name) {
            return Err(InterfaceError::DuplicateName {
                kind: "interface",
                name: spec.name.clone(),
            });
        }
        if spec.name.is_empty() || spec.name.contains([',', ':', '=']) {
            return Err(InterfaceError::Invalid {
                interface: spec.name.clone(),
                reason: "a name must be non-empty and contain none of `,` `:` `=`".into(),
            });
        }
        let nodes = patch_sets
            .get(&spec.set)
            .or_else(|| source.sets.get(&spec.set))
            .ok_or_else(|| InterfaceError::UnknownSet {
                interface: spec.name.clone(),
                set: spec.set.clone(),
                available: names(source.sets, &patch_sets),
            })?
            .clone();
        let degenerate = |reason: String| InterfaceError::Degenerate {
            interface: spec.name.clone(),
            set: spec.set.clone(),
            reason,
        };
        let (weights, weighting) = match spec.spider {
            Spider::Rigid => (Vec::new(), None),
            Spider::Distributed => {
                let (w, how) = weights(source, &nodes, spec.weighting);
                (w, Some(how))
            }
        };
        let active: Vec<usize> = if weights.is_empty() {
            nodes.clone()
        } else {
            nodes
                .iter()
                .zip(&weights)
                .filter(|(_, w)| **w > 0.0)
                .map(|(&n, _)| n)
                .collect()
        };
        if active.len() < 3 {
            return Err(degenerate(format!("it has {} node(s)", active.len())));
        }
        if let Some(reason) = collinear(source.nodes, &active) {
            return Err(degenerate(reason));
        }
        let position = match spec.position {
            Some(p) if p.iter().all(|c| c.is_finite()) => p,
            Some(p) => {
                return Err(InterfaceError::Invalid {
                    interface: spec.name.clone(),
                    reason: format!("position {p:?} is not finite"),
                });
            }
            None => centroid(source.nodes, &nodes),
        };
        out.push(InterfaceInfo {
            name: spec.name.clone(),
            set: spec.set.clone(),
            position,
            spider: spec.spider,
            slave_nodes: nodes,
            weights,
            weighting,
        });
    }
    // Overlaps: first shared node of the first overlapping pair.
    let mut owner = vec![usize::MAX; n_nodes];
    for (k, itf) in out.iter().enumerate() {
        for &n in &itf.slave_nodes {
            if owner[n] != usize::MAX {
                return Err(InterfaceError::SharedNode {
                    first: out[owner[n]].name.clone(),
                    second: itf.name.clone(),
                    node: n,
                    position: source.nodes[n],
                });
            }
            owner[n] = k;
        }
    }
    Ok(out)
}

fn names(sets: &BTreeMap<String, Vec<usize>>, patches: &BTreeMap<String, Vec<usize>>) -> String {
    let v: Vec<&str> = sets
        .keys()
        .chain(patches.keys())
        .map(String::as_str)
        .collect();
    if v.is_empty() {
        "(none)".into()
    } else {
        v.join(", ")
    }
}

/// Mean coordinates of `nodes` (m).
pub fn centroid(coords: &[[f64; 3]], nodes: &[usize]) -> [f64; 3] {
    let mut c = [0.0; 3];
    for &n in nodes {
        for i in 0..3 {
            c[i] += coords[n][i];
        }
    }
    c.map(|v| v / nodes.len().max(1) as f64)
}

/// `Some(reason)` when the nodes lie on one line (relative tolerance 1e-6 of their extent).
fn collinear(coords: &[[f64; 3]], nodes: &[usize]) -> Option<String> {
    let dist = |a: [f64; 3], b: [f64; 3]| {
        ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
    };
    let p0 = coords[nodes[0]];
    let a = *nodes
        .iter()
        .max_by(|&&i, &&j| dist(coords[i], p0).total_cmp(&dist(coords[j], p0)))
        .unwrap_or(&nodes[0]);
    let pa = coords[a];
    let b = *nodes
        .iter()
        .max_by(|&&i, &&j| dist(coords[i], pa).total_cmp(&dist(coords[j], pa)))
        .unwrap_or(&nodes[0]);
    let pb = coords[b];
    let len = dist(pa, pb);
    if len == 0.0 {
        return Some(format!("its {} nodes coincide", nodes.len()));
    }
    let d = [pb[0] - pa[0], pb[1] - pa[1], pb[2] - pa[2]].map(|v| v / len);
    let off_line = nodes
        .iter()
        .map(|&n| {
            let r = [
                coords[n][0] - pa[0],
                coords[n][1] - pa[1],
                coords[n][2] - pa[2],
            ];
            let t = r[0] * d[0] + r[1] * d[1] + r[2] * d[2];
            ((r[0] - t * d[0]).powi(2) + (r[1] - t * d[1]).powi(2) + (r[2] - t * d[2]).powi(2))
                .sqrt()
        })
        .fold(0.0, f64::max);
    (off_line <= 1e-6 * len).then(|| format!("its {} nodes are collinear", nodes.len()))
}

/// Normalised weights (sum 1) of the slave nodes and the weighting actually used.
fn weights(source: &SetSource<'_>, nodes: &[usize], how: Weighting) -> (Vec<f64>, Weighting) {
    let equal = || {
        (
            vec![1.0 / nodes.len() as f64; nodes.len()],
            Weighting::Equal,
        )
    };
    if how == Weighting::Equal || source.faces.is_empty() {
        return equal();
    }
    let mut pos = vec![usize::MAX; source.nodes.len()];
    for (k, &n) in nodes.iter().enumerate() {
        pos[n] = k;
    }
    let mut w = vec![0.0; nodes.len()];
    let area = |a: usize, b: usize, c: usize| {
        let (pa, pb, pc) = (source.nodes[a], source.nodes[b], source.nodes[c]);
        let u = [pb[0] - pa[0], pb[1] - pa[1], pb[2] - pa[2]];
        let v = [pc[0] - pa[0], pc[1] - pa[1], pc[2] - pa[2]];
        let x = [
            u[1] * v[2] - u[2] * v[1],
            u[2] * v[0] - u[0] * v[2],
            u[0] * v[1] - u[1] * v[0],
        ];
        0.5 * (x[0] * x[0] + x[1] * x[1] + x[2] * x[2]).sqrt()
    };
    for f in &source.faces {
        if !f.iter().all(|&n| n < pos.len() && pos[n] != usize::MAX) {
            continue;
        }
        let subs: Vec<[usize; 3]> = if f.len() == 6 {
            vec![
                [f[0], f[3], f[5]],
                [f[1], f[4], f[3]],
                [f[2], f[5], f[4]],
                [f[3], f[4], f[5]],
            ]
        } else {
            vec![[f[0], f[1], f[2]]]
        };
        for t in subs {
            let a = area(t[0], t[1], t[2]) / 3.0;
            for n in t {
                w[pos[n]] += a;
            }
        }
    }
    let total: f64 = w.iter().sum();
    if !(total > 0.0) {
        return equal();
    }
    (w.into_iter().map(|x| x / total).collect(), Weighting::Area)
}
