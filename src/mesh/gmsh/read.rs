//! The MSH section parsers (4.1 and 2.x) and the assembly of the mesh from what they read.

use super::ReadReport;
use super::sets;
use super::tokens::{Tokens, parse_error, truncate};
use crate::mesh::{ElementOrder, MeshError, TetMesh};
use std::collections::{BTreeMap, HashMap};

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Version {
    V2,
    V41,
}

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Kind {
    Point,
    Tri3,
    Tri6,
    Tet4,
    Tet10,
}

impl Kind {
    fn from_type(t: i32) -> Option<Kind> {
        match t {
            15 => Some(Kind::Point),
            2 => Some(Kind::Tri3),
            9 => Some(Kind::Tri6),
            4 => Some(Kind::Tet4),
            11 => Some(Kind::Tet10),
            _ => None,
        }
    }
    fn n_nodes(self) -> usize {
        match self {
            Kind::Point => 1,
            Kind::Tri3 => 3,
            Kind::Tri6 => 6,
            Kind::Tet4 => 4,
            Kind::Tet10 => 10,
        }
    }
    fn dim(self) -> i32 {
        match self {
            Kind::Point => 0,
            Kind::Tri3 | Kind::Tri6 => 2,
            Kind::Tet4 | Kind::Tet10 => 3,
        }
    }
    fn gmsh_type(self) -> i32 {
        match self {
            Kind::Point => 15,
            Kind::Tri3 => 2,
            Kind::Tri6 => 9,
            Kind::Tet4 => 4,
            Kind::Tet10 => 11,
        }
    }
}

/// An element of a kind we use, before node tags are resolved.
struct RawElement {
    tag: u64,
    kind: Kind,
    /// Physical tags (2.x), or empty when `entity` gives them (4.1).
    phys: Vec<i64>,
    entity: Option<i64>,
    /// Start of the node tags in `Parser::elem_nodes`.
    start: usize,
    line: usize,
}

/// The state of one read: the lines, what the sections held so far.
pub(super) struct Parser<'a> {
    file: &'a str,
    lines: Vec<&'a str>,
    pos: usize,
    version: Option<Version>,
    version_text: String,
    names: HashMap<(i32, i64), String>,
    /// Physical tags of 4.1 entities by (dim, entity tag).
    entity_phys: HashMap<(i32, i64), Vec<i64>>,
    node_tags: Vec<u64>,
    node_coords: Vec<[f64; 3]>,
    node_lines: Vec<usize>,
    elements: Vec<RawElement>,
    elem_nodes: Vec<u64>,
    skipped: BTreeMap<i32, usize>,
    seen_nodes: Option<usize>,
    seen_elements: Option<usize>,
}

/// Bookkeeping of a blocked MSH 4.1 section: what its header announced and what its blocks
/// have held so far.
struct Blocks {
    item: &'static str,
    line: usize,
    n_blocks: usize,
    n_items: usize,
    total: usize,
}

/// Elements of one kind with their physical tags.
type Tagged<'e> = Vec<(&'e RawElement, Vec<i64>)>;

/// The elements a mesh is made of, by kind (see [`Parser::used_elements`]).
struct UsedElements<'e> {
    tets: Tagged<'e>,
    tris: Tagged<'e>,
    points: Tagged<'e>,
}

impl<'a> Parser<'a> {
    pub(super) fn new(text: &'a str, file: &'a str) -> Self {
        Parser {
            file,
            lines: text.lines().collect(),
            pos: 0,
            version: None,
            version_text: String::new(),
            names: HashMap::new(),
            entity_phys: HashMap::new(),
            node_tags: Vec::new(),
            node_coords: Vec::new(),
            node_lines: Vec::new(),
            elements: Vec::new(),
            elem_nodes: Vec::new(),
            skipped: BTreeMap::new(),
            seen_nodes: None,
            seen_elements: None,
        }
    }

    fn err(&self, line: usize, message: impl Into<String>) -> MeshError {
        parse_error(self.file, line, message)
    }

    /// The next non-blank line and its 1-based number, or a "file ends" error naming the last
    /// line and what was being read.
    fn line(&mut self, what: &str) -> Result<(usize, &'a str), MeshError> {
        while self.pos < self.lines.len() {
            let l = self.lines[self.pos].trim();
            self.pos += 1;
            if !l.is_empty() {
                return Ok((self.pos, l));
            }
        }
        Err(self.err(
            self.lines.len(),
            format!("file ends while reading {what} (truncated file?)"),
        ))
    }

    fn tokens(&mut self, what: &str) -> Result<Tokens<'a>, MeshError> {
        let (n, l) = self.line(what)?;
        Ok(Tokens::new(l, n, self.file))
    }

    fn expect_end(&mut self, section: &str, hint: &str) -> Result<(), MeshError> {
        let (n, l) = self.line(&format!("$End{section}"))?;
        if l == format!("$End{section}") {
            Ok(())
        } else {
            Err(self.err(
                n,
                format!("expected $End{section}, found `{}`{hint}", truncate(l)),
            ))
        }
    }

    /// Reads every section, then builds the mesh.
    pub(super) fn parse(mut self) -> Result<(TetMesh, ReadReport), MeshError> {
        let mut first = true;
        while let Some((n, l)) = self.next_nonblank() {
            if first && l != "$MeshFormat" {
                return Err(self.err(
                    n,
                    format!(
                        "not a Gmsh MSH file: expected $MeshFormat, found `{}`",
                        truncate(l)
                    ),
                ));
            }
            first = false;
            match l {
                "$MeshFormat" => self.mesh_format()?,
                "$PhysicalNames" => self.physical_names()?,
                "$Entities" => match self.need_version(n)? {
                    // MSH 2.x has no $Entities; skip it if present anyway.
                    Version::V2 => self.skip_section(n, "Entities")?,
                    Version::V41 => self.entities()?,
                },
                "$Nodes" => {
                    if self.need_version(n)? == Version::V41 {
                        self.nodes41(n)?
                    } else {
                        self.nodes2(n)?
                    }
                }
                "$Elements" => {
                    if self.need_version(n)? == Version::V41 {
                        self.elements41(n)?
                    } else {
                        self.elements2(n)?
                    }
                }
                s if s.starts_with("$End") => {
                    return Err(self.err(n, format!("`{s}` without a matching section start")));
                }
                s if s.starts_with('$') => self.skip_section(n, &s[1..])?,
                s => {
                    return Err(self.err(
                        n,
                        format!("expected a section start `$...`, found `{}`", truncate(s)),
                    ));
                }
            }
        }
        if first {
            return Err(self.err(0, "empty file, not a Gmsh MSH file"));
        }
        self.finish()
    }

    fn next_nonblank(&mut self) -> Option<(usize, &'a str)> {
        while self.pos < self.lines.len() {
            let l = self.lines[self.pos].trim();
            self.pos += 1;
            if !l.is_empty() {
                return Some((self.pos, l));
            }
        }
        None
    }

    fn need_version(&self, line: usize) -> Result<Version, MeshError> {
        self.version
            .ok_or_else(|| self.err(line, "section before $MeshFormat"))
    }

    fn skip_section(&mut self, start: usize, name: &str) -> Result<(), MeshError> {
        let end = format!("$End{name}");
        loop {
            match self.next_nonblank() {
                Some((_, l)) if l == end => return Ok(()),
                Some(_) => {}
                None => {
                    return Err(self.err(
                        self.lines.len(),
                        format!("file ends inside ${name} (started at line {start}) without {end}"),
                    ));
                }
            }
        }
    }

    fn mesh_format(&mut self) -> Result<(), MeshError> {
        let mut t = self.tokens("the format line of $MeshFormat")?;
        let line = t.line;
        let v: String = t.next("version")?;
        let file_type: i64 = t.next("file type (0 = ASCII)")?;
        let _data_size: i64 = t.next("data size")?;
        if file_type != 0 {
            return Err(self.err(
                line,
                "binary MSH files are not supported; save as ASCII (Gmsh option Mesh.Binary = 0)",
            ));
        }
        let version = match v.as_str() {
            "4.1" => Version::V41,
            "2" | "2.0" | "2.1" | "2.2" => Version::V2,
            other => {
                return Err(self.err(
                    line,
                    format!(
                        "unsupported MSH version {other}; supported are 4.1 and 2.2 \
                         (Gmsh option Mesh.MshFileVersion)"
                    ),
                ));
            }
        };
        self.version = Some(version);
        self.version_text = v;
        self.expect_end("MeshFormat", "")
    }

    fn physical_names(&mut self) -> Result<(), MeshError> {
        let mut t = self.tokens("the number of physical names")?;
        let count: usize = t.next("number of physical names")?;
        t.end("the number of physical names")?;
        for _ in 0..count {
            let (n, l) = self.line("a physical name")?;
            let mut t = Tokens::new(l, n, self.file);
            let dim: i32 = t.next("physical dimension")?;
            let tag: i64 = t.next("physical tag")?;
            // The name is the quoted rest of the line and may contain spaces.
            let rest = l.split_whitespace().skip(2).collect::<Vec<_>>().join(" ");
            let name = rest
                .strip_prefix('"')
                .and_then(|r| r.strip_suffix('"'))
                .ok_or_else(|| self.err(n, format!("expected a quoted name, found `{rest}`")))?;
            self.names.insert((dim, tag), name.to_string());
        }
        self.expect_end("PhysicalNames", " (wrong number of physical names?)")
    }

    fn entities(&mut self) -> Result<(), MeshError> {
        let mut t = self.tokens("the entity counts")?;
        let counts: [usize; 4] = [
            t.next("number of points")?,
            t.next("number of curves")?,
            t.next("number of surfaces")?,
            t.next("number of volumes")?,
        ];
        for (dim, &count) in counts.iter().enumerate() {
            for _ in 0..count {
                let mut t = self.tokens("an entity")?;
                let tag: i64 = t.next("entity tag")?;
                let n_coords = if dim == 0 { 3 } else { 6 };
                for _ in 0..n_coords {
                    let _: f64 = t.next("entity bounding box")?;
                }
                let n_phys: usize = t.next("number of physical tags")?;
                let mut phys = Vec::with_capacity(n_phys.min(64));
                for _ in 0..n_phys {
                    phys.push(t.next::<i64>("physical tag")?);
                }
                // The bounding entities that follow are not needed.
                self.entity_phys.insert((dim as i32, tag), phys);
            }
        }
        self.expect_end("Entities", " (wrong entity counts?)")
    }

    fn push_node(&mut self, tag: u64, p: [f64; 3], line: usize) {
        self.node_tags.push(tag);
        self.node_coords.push(p);
        self.node_lines.push(line);
    }

    /// Reads the header of a blocked MSH 4.1 section (`$Nodes`, `$Elements`): number of
    /// blocks, number of items, minimum and maximum tag. `item` is "node" or "element".
    fn block_header(&mut self, item: &'static str, section: &str) -> Result<Blocks, MeshError> {
        let mut t = self.tokens(&format!("the {section} header"))?;
        let line = t.line;
        let n_blocks: usize = t.next(&format!("number of {item} blocks"))?;
        let n_items: usize = t.next(&format!("number of {item}s"))?;
        let _: u64 = t.next(&format!("minimum {item} tag"))?;
        let _: u64 = t.next(&format!("maximum {item} tag"))?;
        Ok(Blocks {
            item,
            line,
            n_blocks,
            n_items,
            total: 0,
        })
    }

    /// Counts a block of `count` items, refusing more items than the section header announced
    /// (before any of them is read, so a corrupt count cannot make us allocate or read on).
    fn add_block(&self, b: &mut Blocks, count: usize, line: usize) -> Result<(), MeshError> {
        b.total = b.total.saturating_add(count);
        if b.total > b.n_items {
            let (item, n) = (b.item, b.n_items);
            return Err(self.err(
                line,
                format!("{item} blocks hold more {item}s than the {n} in the header"),
            ));
        }
        Ok(())
    }

    /// After the last block: the blocks must hold exactly the announced number of items.
    fn check_blocks(&self, b: &Blocks) -> Result<(), MeshError> {
        if b.total != b.n_items {
            let (item, n, total) = (b.item, b.n_items, b.total);
            return Err(self.err(
                b.line,
                format!("header says {n} {item}s, the blocks hold {total}"),
            ));
        }
        Ok(())
    }

    fn nodes41(&mut self, start: usize) -> Result<(), MeshError> {
        if self.seen_nodes.replace(start).is_some() {
            return Err(self.err(start, "second $Nodes section"));
        }
        let mut blocks = self.block_header("node", "$Nodes")?;
        for b in 0..blocks.n_blocks {
            let mut t = self.tokens("a node block header")?;
            let bline = t.line;
            let dim: usize = t.next("entity dimension")?;
            let _: i64 = t.next("entity tag")?;
            let parametric: u8 = t.next("parametric flag")?;
            let count: usize = t.next("number of nodes in block")?;
            t.end("the node block header")?;
            if dim > 3 || parametric > 1 {
                return Err(self.err(
                    bline,
                    format!("bad node block {b}: dimension {dim}, parametric {parametric}"),
                ));
            }
            self.add_block(&mut blocks, count, bline)?;
            let first = self.node_tags.len();
            for _ in 0..count {
                let mut t = self.tokens("a node tag")?;
                let tag: u64 = t.next("node tag")?;
                let line = t.line;
                t.end("the node tag")?;
                self.push_node(tag, [0.0; 3], line);
            }
            let n_param = if parametric == 1 { dim } else { 0 };
            for i in 0..count {
                let mut t = self.tokens("node coordinates")?;
                let p = [t.coord("x")?, t.coord("y")?, t.coord("z")?];
                for _ in 0..n_param {
                    let _: f64 = t.next("parametric coordinate")?;
                }
                let line = t.line;
                t.end("the node coordinates")?;
                self.node_coords[first + i] = p;
                self.node_lines[first + i] = line;
            }
        }
        self.check_blocks(&blocks)?;
        self.expect_end("Nodes", " (wrong node count?)")
    }

    fn nodes2(&mut self, start: usize) -> Result<(), MeshError> {
        if self.seen_nodes.replace(start).is_some() {
            return Err(self.err(start, "second $Nodes section"));
        }
        let mut t = self.tokens("the number of nodes")?;
        let n: usize = t.next("number of nodes")?;
        t.end("the number of nodes")?;
        for _ in 0..n {
            let mut t = self.tokens("a node")?;
            let tag: u64 = t.next("node tag")?;
            let p = [t.coord("x")?, t.coord("y")?, t.coord("z")?];
            let line = t.line;
            t.end("the node coordinates")?;
            self.push_node(tag, p, line);
        }
        self.expect_end("Nodes", " (wrong node count?)")
    }

    fn skip_element(&mut self, gtype: i32) {
        *self.skipped.entry(gtype).or_default() += 1;
    }

    fn elements41(&mut self, start: usize) -> Result<(), MeshError> {
        if self.seen_elements.replace(start).is_some() {
            return Err(self.err(start, "second $Elements section"));
        }
        let mut blocks = self.block_header("element", "$Elements")?;
        for _ in 0..blocks.n_blocks {
            let mut t = self.tokens("an element block header")?;
            let bline = t.line;
            let dim: i32 = t.next("entity dimension")?;
            let entity: i64 = t.next("entity tag")?;
            let gtype: i32 = t.next("element type")?;
            let count: usize = t.next("number of elements in block")?;
            t.end("the element block header")?;
            self.add_block(&mut blocks, count, bline)?;
            let kind = Kind::from_type(gtype);
            if let Some(k) = kind
                && k.dim() != dim
            {
                return Err(self.err(
                    bline,
                    format!("element type {gtype} in a block of dimension {dim}"),
                ));
            }
            for _ in 0..count {
                let mut t = self.tokens("an element")?;
                let line = t.line;
                let tag: u64 = t.next("element tag")?;
                let Some(kind) = kind else {
                    t.count();
                    self.skip_element(gtype);
                    continue;
                };
                let start = self.elem_nodes.len();
                for _ in 0..kind.n_nodes() {
                    let nt: u64 = t.next("node tag")?;
                    self.elem_nodes.push(nt);
                }
                t.end(&format!(
                    "the {} nodes of element type {gtype}",
                    kind.n_nodes()
                ))?;
                self.elements.push(RawElement {
                    tag,
                    kind,
                    phys: Vec::new(),
                    entity: Some(entity),
                    start,
                    line,
                });
            }
        }
        self.check_blocks(&blocks)?;
        self.expect_end("Elements", " (wrong element count?)")
    }

    fn elements2(&mut self, start: usize) -> Result<(), MeshError> {
        if self.seen_elements.replace(start).is_some() {
            return Err(self.err(start, "second $Elements section"));
        }
        let mut t = self.tokens("the number of elements")?;
        let n: usize = t.next("number of elements")?;
        t.end("the number of elements")?;
        for _ in 0..n {
            let mut t = self.tokens("an element")?;
            let line = t.line;
            let tag: u64 = t.next("element tag")?;
            let gtype: i32 = t.next("element type")?;
            let n_tags: usize = t.next("number of tags")?;
            let mut tags = Vec::with_capacity(n_tags.min(16));
            for _ in 0..n_tags {
                tags.push(t.next::<i64>("element tag list entry")?);
            }
            let Some(kind) = Kind::from_type(gtype) else {
                t.count();
                self.skip_element(gtype);
                continue;
            };
            let start = self.elem_nodes.len();
            for _ in 0..kind.n_nodes() {
                let nt: u64 = t.next("node tag")?;
                self.elem_nodes.push(nt);
            }
            t.end(&format!(
                "the {} nodes of element type {gtype}",
                kind.n_nodes()
            ))?;
            // The first tag is the physical group (0 = none), the second the elementary entity.
            let phys = match tags.first() {
                Some(&p) if p != 0 => vec![p],
                _ => Vec::new(),
            };
            self.elements.push(RawElement {
                tag,
                kind,
                phys,
                entity: None,
                start,
                line,
            });
        }
        self.expect_end("Elements", " (wrong element count?)")
    }

    fn phys_of(&self, e: &RawElement) -> Vec<i64> {
        match e.entity {
            Some(ent) => self
                .entity_phys
                .get(&(e.kind.dim(), ent))
                .cloned()
                .unwrap_or_default(),
            None => e.phys.clone(),
        }
    }

    fn group_name(&self, dim: i32, tag: i64) -> String {
        self.names.get(&(dim, tag)).cloned().unwrap_or_else(|| {
            let d = ["point", "curve", "surface", "volume"];
            format!("{}_{tag}", d.get(dim as usize).unwrap_or(&"group"))
        })
    }

    /// Builds the mesh from what the sections held, stage by stage: the element order, the
    /// elements that count (by kind, with their physical groups), the node numbering and the
    /// mesh, the orientation check, then the named sets.
    fn finish(self) -> Result<(TetMesh, ReadReport), MeshError> {
        let Some(_) = self.seen_nodes else {
            return Err(self.err(self.lines.len(), "no $Nodes section"));
        };
        let Some(elements_line) = self.seen_elements else {
            return Err(self.err(self.lines.len(), "no $Elements section"));
        };
        let mut report = ReadReport {
            version: self.version_text.clone(),
            skipped: self.skipped.clone(),
            ..Default::default()
        };
        let tag_pos = self.node_positions()?;
        let (order, tet_kind, tri_kind) = self.element_order(elements_line)?;
        let used = self.used_elements(tet_kind, tri_kind, &mut report)?;
        let (mut mesh, index) = self.build_mesh(order, &used.tets, &tag_pos, &mut report)?;
        self.check_orientation(&mesh, &used.tets)?;
        let groups = self.membership(order, used, &tag_pos, &index, &mut report)?;
        report.flipped_faces =
            sets::attach(&mut mesh, groups, |dim, tag| self.group_name(dim, tag));
        Ok((mesh, report))
    }

    /// Node tag → position in the file; a repeated tag is an error naming both lines.
    fn node_positions(&self) -> Result<HashMap<u64, usize>, MeshError> {
        let mut tag_pos: HashMap<u64, usize> = HashMap::with_capacity(self.node_tags.len());
        for (i, &t) in self.node_tags.iter().enumerate() {
            if let Some(prev) = tag_pos.insert(t, i) {
                return Err(self.err(
                    self.node_lines[i],
                    format!(
                        "duplicate node tag {t} (first at line {})",
                        self.node_lines[prev]
                    ),
                ));
            }
        }
        Ok(tag_pos)
    }

    /// The file position of node tag `nt` of element `e`, or an error naming the element.
    fn node_pos(
        &self,
        tag_pos: &HashMap<u64, usize>,
        e: &RawElement,
        nt: u64,
    ) -> Result<usize, MeshError> {
        tag_pos.get(&nt).copied().ok_or_else(|| {
            self.err(
                e.line,
                format!("element {} references unknown node tag {nt}", e.tag),
            )
        })
    }

    /// The element order, fixed by the first tetrahedron (any other order is an error), with
    /// the kinds of its tetrahedra and of its boundary triangles.
    fn element_order(&self, elements_line: usize) -> Result<(ElementOrder, Kind, Kind), MeshError> {
        let first_tet = self
            .elements
            .iter()
            .find(|e| matches!(e.kind, Kind::Tet4 | Kind::Tet10))
            .ok_or_else(|| {
                self.err(
                    elements_line,
                    "no tetrahedra (Gmsh element type 4 or 11) in $Elements",
                )
            })?;
        let tet_kind = first_tet.kind;
        let (order, tri_kind) = if tet_kind == Kind::Tet4 {
            (ElementOrder::Tet4, Kind::Tri3)
        } else {
            (ElementOrder::Tet10, Kind::Tri6)
        };
        if let Some(bad) = self
            .elements
            .iter()
            .find(|e| matches!(e.kind, Kind::Tet4 | Kind::Tet10) && e.kind != tet_kind)
        {
            return Err(self.err(
                bad.line,
                format!(
                    "mixed element orders: element {} is type {} but element {} (line {}) is \
                     type {}; a mesh must be all Tet4 or all Tet10",
                    bad.tag,
                    bad.kind.gmsh_type(),
                    first_tet.tag,
                    first_tet.line,
                    tet_kind.gmsh_type()
                ),
            ));
        }
        Ok((order, tet_kind, tri_kind))
    }

    /// The elements that make the mesh, by kind, each with its resolved physical tags, sorted
    /// by tag with repeats merged: the tetrahedra (only those in a physical volume when any
    /// is), and the triangles and points of physical groups (those in none are counted as
    /// skipped).
    fn used_elements(
        &self,
        tet_kind: Kind,
        tri_kind: Kind,
        report: &mut ReadReport,
    ) -> Result<UsedElements<'_>, MeshError> {
        let mut tets: Tagged<'_> = Vec::new();
        let mut tris: Tagged<'_> = Vec::new();
        let mut points: Tagged<'_> = Vec::new();
        for e in &self.elements {
            let phys = self.phys_of(e);
            match e.kind {
                Kind::Tet4 | Kind::Tet10 => tets.push((e, phys)),
                k @ (Kind::Tri3 | Kind::Tri6) => {
                    if phys.is_empty() {
                        *report.skipped.entry(k.gmsh_type()).or_default() += 1;
                    } else if k != tri_kind {
                        return Err(self.err(
                            e.line,
                            format!(
                                "triangle {} is Gmsh type {} but the tetrahedra are type {}",
                                e.tag,
                                k.gmsh_type(),
                                tet_kind.gmsh_type()
                            ),
                        ));
                    } else {
                        tris.push((e, phys));
                    }
                }
                Kind::Point => {
                    if phys.is_empty() {
                        *report.skipped.entry(15).or_default() += 1;
                    } else {
                        points.push((e, phys));
                    }
                }
            }
        }
        let any_physical_volume = tets.iter().any(|(_, p)| !p.is_empty());
        if any_physical_volume {
            let before = tets.len();
            tets.retain(|(_, p)| !p.is_empty());
            report.tets_outside_physical_volumes = before - tets.len();
        }
        Ok(UsedElements {
            tets: self.merge_duplicates(tets)?,
            tris: self.merge_duplicates(tris)?,
            points: self.merge_duplicates(points)?,
        })
    }

    /// Resolves the tetrahedra's node tags, numbers the used nodes by increasing tag and
    /// builds the mesh. Returns it with the map file position → mesh node (`usize::MAX` for a
    /// node no tetrahedron uses).
    fn build_mesh(
        &self,
        order: ElementOrder,
        tets: &Tagged<'_>,
        tag_pos: &HashMap<u64, usize>,
        report: &mut ReadReport,
    ) -> Result<(TetMesh, Vec<usize>), MeshError> {
        let npe = order.nodes_per_element();
        let mut used = vec![false; self.node_tags.len()];
        let mut conn_pos: Vec<usize> = Vec::with_capacity(tets.len() * npe);
        for (e, _) in tets {
            for &nt in &self.elem_nodes[e.start..e.start + npe] {
                let p = self.node_pos(tag_pos, e, nt)?;
                used[p] = true;
                conn_pos.push(p);
            }
        }
        let mut order_by_tag: Vec<usize> = (0..self.node_tags.len()).filter(|&i| used[i]).collect();
        order_by_tag.sort_unstable_by_key(|&i| self.node_tags[i]);
        report.unused_nodes = self.node_tags.len() - order_by_tag.len();
        let mut index = vec![usize::MAX; self.node_tags.len()];
        for (k, &i) in order_by_tag.iter().enumerate() {
            index[i] = k;
        }
        let nodes: Vec<[f64; 3]> = order_by_tag.iter().map(|&i| self.node_coords[i]).collect();
        let elements: Vec<usize> = conn_pos.iter().map(|&p| index[p]).collect();
        Ok((TetMesh::new(nodes, order, elements)?, index))
    }

    /// Every element must be positively oriented; the error names the Gmsh element and line.
    fn check_orientation(&self, mesh: &TetMesh, tets: &Tagged<'_>) -> Result<(), MeshError> {
        for (e, (raw, _)) in tets.iter().enumerate() {
            if let Err(MeshError::InvertedElement { detail, .. }) =
                crate::mesh::quality::check_element_orientation(mesh, e)
            {
                return Err(MeshError::InvertedElement {
                    element: e,
                    detail: format!(
                        "Gmsh element {} ({}:{}): {detail}",
                        raw.tag, self.file, raw.line
                    ),
                });
            }
        }
        Ok(())
    }

    /// The physical-group membership of the used elements in mesh numbering: the declared
    /// groups (empty ones too), the volumes of each element, the faces whose nodes are all in
    /// the mesh (the others are counted as dropped) and the nodes of the point elements.
    fn membership(
        &self,
        order: ElementOrder,
        used: UsedElements<'_>,
        tag_pos: &HashMap<u64, usize>,
        index: &[usize],
        report: &mut ReadReport,
    ) -> Result<sets::Membership, MeshError> {
        let mut declared: Vec<(i32, i64)> = self.names.keys().copied().collect();
        for ((d, _), ps) in &self.entity_phys {
            declared.extend(ps.iter().map(|&p| (*d, p)));
        }
        let npf = order.nodes_per_face();
        let mut faces = Vec::with_capacity(used.tris.len());
        'faces: for (raw, phys) in used.tris {
            let mut face = Vec::with_capacity(npf);
            for &nt in &self.elem_nodes[raw.start..raw.start + npf] {
                let p = self.node_pos(tag_pos, raw, nt)?;
                if index[p] == usize::MAX {
                    report.dropped_faces += 1;
                    continue 'faces;
                }
                face.push(index[p]);
            }
            faces.push((face, phys));
        }
        let mut points = Vec::with_capacity(used.points.len());
        for (raw, phys) in used.points {
            let p = self.node_pos(tag_pos, raw, self.elem_nodes[raw.start])?;
            points.push(((index[p] != usize::MAX).then_some(index[p]), phys));
        }
        Ok(sets::Membership {
            declared,
            volumes: used.tets.into_iter().map(|(_, phys)| phys).collect(),
            faces,
            points,
        })
    }

    /// Sorts elements by tag and merges repeated tags (MSH 2.x repeats an element once per
    /// physical group): the node lists must agree, the physical tags are united.
    fn merge_duplicates<'e>(
        &self,
        mut v: Vec<(&'e RawElement, Vec<i64>)>,
    ) -> Result<Vec<(&'e RawElement, Vec<i64>)>, MeshError> {
        v.sort_by_key(|(e, _)| e.tag);
        let mut out: Vec<(&RawElement, Vec<i64>)> = Vec::with_capacity(v.len());
        for (e, phys) in v {
            if let Some((last, lphys)) = out.last_mut()
                && last.tag == e.tag
            {
                let n = e.kind.n_nodes();
                if last.kind != e.kind
                    || self.elem_nodes[last.start..last.start + n]
                        != self.elem_nodes[e.start..e.start + n]
                {
                    return Err(self.err(
                        e.line,
                        format!(
                            "element tag {} repeated with different nodes (first at line {})",
                            e.tag, last.line
                        ),
                    ));
                }
                for p in phys {
                    if !lphys.contains(&p) {
                        lphys.push(p);
                    }
                }
                continue;
            }
            out.push((e, phys));
        }
        Ok(out)
    }
}
