//! Gmsh MSH files: reader for ASCII MSH 4.1 and 2.x (2.0–2.2), writers for 4.1 and 2.2.
//!
//! Reading: linear (type 4) or quadratic (type 11) tetrahedra become the elements (one order
//! per mesh). Physical groups become named sets: a volume group gives an element set and the
//! node set of its elements' nodes; a surface group gives a face set (from its triangles, type 2
//! or 9) and the node set of its faces; a point group (type 15 elements) gives exactly that node
//! set, replacing one derived from a surface or volume group of the same name. Unnamed groups
//! are called `point_<tag>`, `surface_<tag>`, `volume_<tag>`. If any tetrahedron is in a
//! physical volume, tetrahedra outside every physical volume are dropped (Gmsh's own
//! convention); otherwise all are read. Everything else (lines, quads, ...) is skipped and
//! counted in [`ReadReport`]. Node tags are mapped to dense zero-based indices in increasing
//! tag order, elements are ordered by tag, and nodes used by no tetrahedron are dropped.
//!
//! Writing: all nodes, tetrahedra in mesh order, one surface per face set, one volume per
//! distinct combination of element sets, and a point group for each node set that is not
//! exactly the node set derived from the face/element set of the same name. Coordinates are
//! printed in shortest round-trip form, so write → read reproduces the mesh bit for bit.

use super::{ElementOrder, MeshError, TetMesh};
use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::fmt;
use std::io::Write;
use std::path::Path;

/// What [`parse_msh`] read and what it left out.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ReadReport {
    /// Format version as written in the file (e.g. "4.1", "2.2").
    pub version: String,
    /// Elements not used, counted by Gmsh element type number (e.g. 1 = 2-node line,
    /// 15 = point, 2/9 = triangles that are in no physical surface).
    pub skipped: BTreeMap<i32, usize>,
    /// Nodes that no tetrahedron uses (dropped).
    pub unused_nodes: usize,
    /// Tetrahedra dropped because they are in no physical volume while others are.
    pub tets_outside_physical_volumes: usize,
    /// Triangles of physical surfaces dropped because a node of theirs belongs to no
    /// tetrahedron that was read.
    pub dropped_faces: usize,
    /// Boundary triangles whose node order was reversed so that their normal points out of
    /// the body (Gmsh orients triangles by the surface's parametrisation, not outwards).
    pub flipped_faces: usize,
}

impl fmt::Display for ReadReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "MSH {}", self.version)?;
        if !self.skipped.is_empty() {
            let s: Vec<String> = self
                .skipped
                .iter()
                .map(|(t, n)| format!("{n} of type {t}"))
                .collect();
            write!(f, "; skipped elements: {}", s.join(", "))?;
        }
        if self.unused_nodes > 0 {
            write!(f, "; {} unused nodes dropped", self.unused_nodes)?;
        }
        if self.tets_outside_physical_volumes > 0 {
            write!(
                f,
                "; {} tetrahedra outside physical volumes dropped",
                self.tets_outside_physical_volumes
            )?;
        }
        if self.flipped_faces > 0 {
            write!(f, "; {} faces turned outward", self.flipped_faces)?;
        }
        if self.dropped_faces > 0 {
            write!(
                f,
                "; {} faces on no read tetrahedron dropped",
                self.dropped_faces
            )?;
        }
        Ok(())
    }
}

/// Reads an ASCII MSH 4.1 or 2.x file (see the module docs for what becomes what) and checks
/// that every element is positively oriented.
pub fn read_msh(path: &Path) -> Result<TetMesh, MeshError> {
    let bytes = std::fs::read(path).map_err(|source| MeshError::Io {
        file: path.display().to_string(),
        source,
    })?;
    // Binary files are not UTF-8 past their header; the lossy text still has the header, so
    // the reader reports "binary" rather than a garbled number.
    let text = String::from_utf8_lossy(&bytes);
    parse_msh(&text, &path.display().to_string()).map(|(m, _)| m)
}

/// Parses the text of an ASCII MSH 4.1 or 2.x file; `file_name` is used in error messages.
/// Returns the mesh and a report of what was skipped.
pub fn parse_msh(text: &str, file_name: &str) -> Result<(TetMesh, ReadReport), MeshError> {
    Parser::new(text, file_name).parse()
}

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

struct Parser<'a> {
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

/// Tokens of one line, with errors that name the line.
struct Tokens<'a> {
    it: std::str::SplitWhitespace<'a>,
    line: usize,
    file: &'a str,
}

fn parse_error(file: &str, line: usize, message: impl Into<String>) -> MeshError {
    MeshError::Parse {
        file: file.to_string(),
        line,
        message: message.into(),
    }
}

impl<'a> Tokens<'a> {
    fn next<T: std::str::FromStr>(&mut self, what: &str) -> Result<T, MeshError> {
        match self.it.next() {
            None => Err(parse_error(
                self.file,
                self.line,
                format!("line ends before {what}"),
            )),
            Some(t) => t
                .parse::<T>()
                .map_err(|_| parse_error(self.file, self.line, format!("malformed {what} `{t}`"))),
        }
    }
    fn coord(&mut self, what: &str) -> Result<f64, MeshError> {
        let v: f64 = self.next(what)?;
        if v.is_finite() {
            Ok(v)
        } else {
            Err(parse_error(
                self.file,
                self.line,
                format!("non-finite {what} `{v}`"),
            ))
        }
    }
    fn count(&mut self) -> usize {
        self.it.by_ref().count()
    }
    fn end(&mut self, what: &str) -> Result<(), MeshError> {
        match self.it.next() {
            None => Ok(()),
            Some(t) => Err(parse_error(
                self.file,
                self.line,
                format!("unexpected `{t}` after {what}"),
            )),
        }
    }
}

impl<'a> Parser<'a> {
    fn new(text: &'a str, file: &'a str) -> Self {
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
        Ok(Tokens {
            it: l.split_whitespace(),
            line: n,
            file: self.file,
        })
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

    fn parse(mut self) -> Result<(TetMesh, ReadReport), MeshError> {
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
            let mut t = Tokens {
                it: l.split_whitespace(),
                line: n,
                file: self.file,
            };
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

        // Node tag → position in the file.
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

        // The order is fixed by the first tetrahedron; any other order is an error.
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

        // Group elements by kind with resolved physical tags.
        let mut tets: Vec<(&RawElement, Vec<i64>)> = Vec::new();
        let mut tris: Vec<(&RawElement, Vec<i64>)> = Vec::new();
        let mut points: Vec<(&RawElement, Vec<i64>)> = Vec::new();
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
        let tets = self.merge_duplicates(tets)?;
        let tris = self.merge_duplicates(tris)?;
        let points = self.merge_duplicates(points)?;

        // Resolve node tags of the tetrahedra, then number the used nodes by increasing tag.
        let npe = order.nodes_per_element();
        let mut used = vec![false; self.node_tags.len()];
        let mut conn_pos: Vec<usize> = Vec::with_capacity(tets.len() * npe);
        for (e, _) in &tets {
            for &nt in &self.elem_nodes[e.start..e.start + npe] {
                let p = *tag_pos.get(&nt).ok_or_else(|| {
                    self.err(
                        e.line,
                        format!("element {} references unknown node tag {nt}", e.tag),
                    )
                })?;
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
        let mut mesh = TetMesh::new(nodes, order, elements)?;
        for (e, (raw, _)) in tets.iter().enumerate() {
            if let Err(MeshError::InvertedElement { detail, .. }) =
                super::quality::check_element_orientation(&mesh, e)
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

        // Named sets. Node sets from surfaces and volumes are unions; point groups replace.
        let mut node_sets: BTreeMap<String, BTreeSet<usize>> = BTreeMap::new();
        let mut face_sets: BTreeMap<String, Vec<usize>> = BTreeMap::new();
        let mut element_sets: BTreeMap<String, Vec<usize>> = BTreeMap::new();
        let mut point_sets: BTreeMap<String, BTreeSet<usize>> = BTreeMap::new();
        // Declared but empty groups still give (empty) sets.
        let mut declared: Vec<(i32, i64)> = self.names.keys().copied().collect();
        for ((d, _), ps) in &self.entity_phys {
            declared.extend(ps.iter().map(|&p| (*d, p)));
        }
        for (dim, tag) in declared {
            let name = self.group_name(dim, tag);
            match dim {
                0 => {
                    point_sets.entry(name).or_default();
                }
                2 => {
                    face_sets.entry(name.clone()).or_default();
                    node_sets.entry(name).or_default();
                }
                3 => {
                    element_sets.entry(name.clone()).or_default();
                    node_sets.entry(name).or_default();
                }
                _ => {}
            }
        }
        for (e, (_, phys)) in tets.iter().enumerate() {
            for &p in phys {
                let name = self.group_name(3, p);
                element_sets.entry(name.clone()).or_default().push(e);
                node_sets.entry(name).or_default().extend(mesh.element(e));
            }
        }
        let npf = order.nodes_per_face();
        'faces: for (raw, phys) in &tris {
            let mut face = Vec::with_capacity(npf);
            for &nt in &self.elem_nodes[raw.start..raw.start + npf] {
                let p = *tag_pos.get(&nt).ok_or_else(|| {
                    self.err(
                        raw.line,
                        format!("element {} references unknown node tag {nt}", raw.tag),
                    )
                })?;
                if index[p] == usize::MAX {
                    report.dropped_faces += 1;
                    continue 'faces;
                }
                face.push(index[p]);
            }
            for &p in phys {
                let name = self.group_name(2, p);
                node_sets.entry(name.clone()).or_default().extend(&face);
                face_sets.entry(name).or_default().extend(&face);
            }
        }
        for (raw, phys) in &points {
            let nt = self.elem_nodes[raw.start];
            let p = *tag_pos.get(&nt).ok_or_else(|| {
                self.err(
                    raw.line,
                    format!("element {} references unknown node tag {nt}", raw.tag),
                )
            })?;
            for &g in phys {
                let set = point_sets.entry(self.group_name(0, g)).or_default();
                if index[p] != usize::MAX {
                    set.insert(index[p]);
                }
            }
        }
        node_sets.extend(point_sets);
        for (name, s) in node_sets {
            mesh.node_sets.insert(name, s.into_iter().collect());
        }
        for v in element_sets.values_mut() {
            v.sort_unstable();
            v.dedup();
        }
        report.flipped_faces = orient_outward(&mesh, &mut face_sets);
        mesh.face_sets = face_sets;
        mesh.element_sets = element_sets;
        Ok((mesh, report))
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

/// Reverses the faces (of any set) that lie on the boundary but point into the body, and
/// returns how many it reversed. Interior faces (between two elements) are left as they are.
fn orient_outward(mesh: &TetMesh, face_sets: &mut BTreeMap<String, Vec<usize>>) -> usize {
    let mut outward: HashMap<[usize; 3], [usize; 3]> = HashMap::new();
    for (e, f) in mesh.boundary_faces() {
        let conn = mesh.element(e);
        let v = super::TET_FACES[f].map(|i| conn[i]);
        let mut key = v;
        key.sort_unstable();
        outward.insert(key, v);
    }
    let npf = mesh.order.nodes_per_face();
    let mut flipped = 0;
    for faces in face_sets.values_mut() {
        for f in faces.chunks_exact_mut(npf) {
            let mut key = [f[0], f[1], f[2]];
            key.sort_unstable();
            let Some(o) = outward.get(&key) else {
                continue;
            };
            let same = (0..3).any(|k| (0..3).all(|i| f[(i + k) % 3] == o[i]));
            if !same {
                // (0, 2, 1) with the midside nodes of edges 02, 21, 10.
                f.swap(1, 2);
                if npf == 6 {
                    f.swap(3, 5);
                }
                flipped += 1;
            }
        }
    }
    flipped
}

fn truncate(s: &str) -> String {
    if s.chars().count() > 40 {
        format!("{}...", s.chars().take(40).collect::<String>())
    } else {
        s.to_string()
    }
}

// ---------------------------------------------------------------------------------------
// Writers

/// A physical group to write: dimension, tag, name.
struct Group {
    dim: i32,
    tag: i64,
    name: String,
}

/// What both writers need: the groups and, per element, the volume groups it belongs to.
struct Plan {
    groups: Vec<Group>,
    /// (face set name, physical tag).
    surfaces: Vec<(String, i64)>,
    /// Distinct sorted lists of volume physical tags; entity tag = index + 1.
    volume_entities: Vec<Vec<i64>>,
    /// Volume entity (index into `volume_entities`) of each element.
    element_entity: Vec<usize>,
    /// (node set name, physical tag) of node sets written as point groups.
    points: Vec<(String, i64)>,
}

fn plan(mesh: &TetMesh) -> Result<Plan, MeshError> {
    let mut groups = Vec::new();
    let mut tag = 0i64;
    let mut surfaces = Vec::new();
    for name in mesh.face_sets.keys() {
        tag += 1;
        groups.push(Group {
            dim: 2,
            tag,
            name: name.clone(),
        });
        surfaces.push((name.clone(), tag));
    }
    let n_el = mesh.n_elements();
    let mut member: Vec<Vec<i64>> = vec![Vec::new(); n_el];
    for (name, els) in &mesh.element_sets {
        tag += 1;
        groups.push(Group {
            dim: 3,
            tag,
            name: name.clone(),
        });
        for &e in els {
            let slot = member
                .get_mut(e)
                .ok_or_else(|| MeshError::InvalidParameter {
                    name: format!("element set `{name}`"),
                    reason: format!("element {e} does not exist ({n_el} elements)"),
                })?;
            slot.push(tag);
        }
    }
    if !mesh.element_sets.is_empty()
        && let Some(e) = member.iter().position(|m| m.is_empty())
    {
        return Err(MeshError::InvalidParameter {
            name: "element_sets".into(),
            reason: format!(
                "element {e} is in no element set; Gmsh readers drop such elements when others \
                 are in physical volumes, so add it to a set (e.g. `volume`)"
            ),
        });
    }
    let mut entity_of: BTreeMap<Vec<i64>, usize> = BTreeMap::new();
    let mut volume_entities = Vec::new();
    let mut element_entity = Vec::with_capacity(n_el);
    for m in member {
        let next = volume_entities.len();
        let id = *entity_of.entry(m.clone()).or_insert(next);
        if id == next {
            volume_entities.push(m);
        }
        element_entity.push(id);
    }
    if volume_entities.is_empty() {
        volume_entities.push(Vec::new());
    }
    // A node set needs its own point group unless reading reproduces it from the surface and
    // volume groups of the same name.
    let mut points = Vec::new();
    for (name, set) in &mesh.node_sets {
        let has_face = mesh.face_sets.get(name);
        let has_el = mesh.element_sets.get(name);
        let derived = if has_face.is_none() && has_el.is_none() {
            None
        } else {
            let mut d: BTreeSet<usize> = BTreeSet::new();
            if let Some(f) = has_face {
                d.extend(f);
            }
            if let Some(els) = has_el {
                for &e in els {
                    d.extend(mesh.element(e));
                }
            }
            Some(d)
        };
        let same = derived.is_some_and(|d| d.len() == set.len() && d.iter().eq(set.iter()));
        if !same {
            if let Some(&bad) = set.iter().find(|&&n| n >= mesh.n_nodes()) {
                return Err(MeshError::InvalidParameter {
                    name: format!("node set `{name}`"),
                    reason: format!("node {bad} does not exist ({} nodes)", mesh.n_nodes()),
                });
            }
            tag += 1;
            groups.push(Group {
                dim: 0,
                tag,
                name: name.clone(),
            });
            points.push((name.clone(), tag));
        }
    }
    for (name, faces) in &mesh.face_sets {
        if let Some(&bad) = faces.iter().find(|&&n| n >= mesh.n_nodes()) {
            return Err(MeshError::InvalidParameter {
                name: format!("face set `{name}`"),
                reason: format!("node {bad} does not exist ({} nodes)", mesh.n_nodes()),
            });
        }
        if faces.len() % mesh.order.nodes_per_face() != 0 {
            return Err(MeshError::InvalidParameter {
                name: format!("face set `{name}`"),
                reason: format!(
                    "length {} is not a multiple of {}",
                    faces.len(),
                    mesh.order.nodes_per_face()
                ),
            });
        }
    }
    for g in &groups {
        if g.name.contains('"') || g.name.contains('\n') {
            return Err(MeshError::InvalidParameter {
                name: format!("set `{}`", g.name),
                reason: "a Gmsh physical name cannot contain `\"` or a line break".into(),
            });
        }
    }
    Ok(Plan {
        groups,
        surfaces,
        volume_entities,
        element_entity,
        points,
    })
}

fn write_header(w: &mut dyn Write, version: &str, groups: &[Group]) -> std::io::Result<()> {
    writeln!(w, "$MeshFormat\n{version} 0 8\n$EndMeshFormat")?;
    if !groups.is_empty() {
        writeln!(w, "$PhysicalNames\n{}", groups.len())?;
        for g in groups {
            writeln!(w, "{} {} \"{}\"", g.dim, g.tag, g.name)?;
        }
        writeln!(w, "$EndPhysicalNames")?;
    }
    Ok(())
}

fn bbox(mesh: &TetMesh) -> [f64; 6] {
    let mut b = [0.0; 6];
    if let Some(p0) = mesh.nodes.first() {
        b = [p0[0], p0[1], p0[2], p0[0], p0[1], p0[2]];
    }
    for p in &mesh.nodes {
        for a in 0..3 {
            b[a] = b[a].min(p[a]);
            b[a + 3] = b[a + 3].max(p[a]);
        }
    }
    b
}

fn write_nodes_of(w: &mut dyn Write, conn: &[usize]) -> std::io::Result<()> {
    for n in conn {
        write!(w, " {}", n + 1)?;
    }
    writeln!(w)
}

/// Writes `mesh` as ASCII MSH 4.1 (atomically, see [`crate::io::write_atomic`]): face sets as
/// physical surfaces, element sets as physical volumes, other node sets as physical points
/// (one point entity per set holding all its nodes, which Gmsh's GUI may not display but
/// which [`read_msh`] reads). Node and element tags are index + 1.
pub fn write_msh41(mesh: &TetMesh, path: &Path) -> Result<(), MeshError> {
    let plan = plan(mesh)?;
    let npf = mesh.order.nodes_per_face();
    let (tet_type, tri_type) = match mesh.order {
        ElementOrder::Tet4 => (4, 2),
        ElementOrder::Tet10 => (11, 9),
    };
    crate::io::write_atomic(path, |w| {
        write_header(w, "4.1", &plan.groups)?;
        let b = bbox(mesh);
        let bb = format!(
            "{:e} {:e} {:e} {:e} {:e} {:e}",
            b[0], b[1], b[2], b[3], b[4], b[5]
        );
        writeln!(
            w,
            "$Entities\n{} 0 {} {}",
            plan.points.len(),
            plan.surfaces.len(),
            plan.volume_entities.len()
        )?;
        for (i, (name, tag)) in plan.points.iter().enumerate() {
            let p = mesh.node_sets[name]
                .first()
                .map_or([0.0; 3], |&n| mesh.nodes[n]);
            writeln!(w, "{} {:e} {:e} {:e} 1 {tag}", i + 1, p[0], p[1], p[2])?;
        }
        for (i, (_, tag)) in plan.surfaces.iter().enumerate() {
            writeln!(w, "{} {bb} 1 {tag} 0", i + 1)?;
        }
        for (i, phys) in plan.volume_entities.iter().enumerate() {
            write!(w, "{} {bb} {}", i + 1, phys.len())?;
            for p in phys {
                write!(w, " {p}")?;
            }
            writeln!(w, " 0")?;
        }
        writeln!(w, "$EndEntities")?;

        // All nodes in one block on volume entity 1: only the element blocks carry groups.
        let n = mesh.n_nodes();
        writeln!(w, "$Nodes")?;
        if n == 0 {
            writeln!(w, "0 0 0 0")?;
        } else {
            writeln!(w, "1 {n} 1 {n}\n3 1 0 {n}")?;
            for i in 1..=n {
                writeln!(w, "{i}")?;
            }
            for p in &mesh.nodes {
                writeln!(w, "{:e} {:e} {:e}", p[0], p[1], p[2])?;
            }
        }
        writeln!(w, "$EndNodes")?;

        let n_el = mesh.n_elements();
        let mut by_entity: Vec<Vec<usize>> = vec![Vec::new(); plan.volume_entities.len()];
        for (e, &ent) in plan.element_entity.iter().enumerate() {
            by_entity[ent].push(e);
        }
        let face_blocks: Vec<(usize, &Vec<usize>)> = plan
            .surfaces
            .iter()
            .enumerate()
            .map(|(i, (name, _))| (i + 1, &mesh.face_sets[name]))
            .filter(|(_, f)| !f.is_empty())
            .collect();
        let point_blocks: Vec<(usize, &Vec<usize>)> = plan
            .points
            .iter()
            .enumerate()
            .map(|(i, (name, _))| (i + 1, &mesh.node_sets[name]))
            .filter(|(_, s)| !s.is_empty())
            .collect();
        let n_faces: usize = face_blocks.iter().map(|(_, f)| f.len() / npf).sum();
        let n_points: usize = point_blocks.iter().map(|(_, s)| s.len()).sum();
        let total = n_el + n_faces + n_points;
        let n_blocks = by_entity.iter().filter(|v| !v.is_empty()).count()
            + face_blocks.len()
            + point_blocks.len();
        writeln!(w, "$Elements\n{n_blocks} {total} {} {total}", total.min(1))?;
        for (i, els) in by_entity.iter().enumerate() {
            if els.is_empty() {
                continue;
            }
            writeln!(w, "3 {} {tet_type} {}", i + 1, els.len())?;
            for &e in els {
                write!(w, "{}", e + 1)?;
                write_nodes_of(w, mesh.element(e))?;
            }
        }
        let mut next = n_el + 1;
        for (ent, faces) in face_blocks {
            writeln!(w, "2 {ent} {tri_type} {}", faces.len() / npf)?;
            for f in faces.chunks_exact(npf) {
                write!(w, "{next}")?;
                write_nodes_of(w, f)?;
                next += 1;
            }
        }
        for (ent, set) in point_blocks {
            writeln!(w, "0 {ent} 15 {}", set.len())?;
            for &node in set {
                writeln!(w, "{next} {}", node + 1)?;
                next += 1;
            }
        }
        writeln!(w, "$EndElements")
    })?;
    Ok(())
}

/// Writes `mesh` as ASCII MSH 2.2 (atomically): the same groups as [`write_msh41`]; an
/// element in several element sets is repeated once per set with the same tag, as Gmsh does.
pub fn write_msh22(mesh: &TetMesh, path: &Path) -> Result<(), MeshError> {
    let plan = plan(mesh)?;
    let npf = mesh.order.nodes_per_face();
    let (tet_type, tri_type) = match mesh.order {
        ElementOrder::Tet4 => (4, 2),
        ElementOrder::Tet10 => (11, 9),
    };
    crate::io::write_atomic(path, |w| {
        write_header(w, "2.2", &plan.groups)?;
        writeln!(w, "$Nodes\n{}", mesh.n_nodes())?;
        for (i, p) in mesh.nodes.iter().enumerate() {
            writeln!(w, "{} {:e} {:e} {:e}", i + 1, p[0], p[1], p[2])?;
        }
        writeln!(w, "$EndNodes")?;
        let n_el = mesh.n_elements();
        let n_lines_tets: usize = plan
            .element_entity
            .iter()
            .map(|&ent| plan.volume_entities[ent].len().max(1))
            .sum();
        let n_faces: usize = plan
            .surfaces
            .iter()
            .map(|(name, _)| mesh.face_sets[name].len() / npf)
            .sum();
        let n_points: usize = plan
            .points
            .iter()
            .map(|(name, _)| mesh.node_sets[name].len())
            .sum();
        writeln!(w, "$Elements\n{}", n_lines_tets + n_faces + n_points)?;
        for e in 0..n_el {
            let phys = &plan.volume_entities[plan.element_entity[e]];
            if phys.is_empty() {
                write!(w, "{} {tet_type} 2 0 1", e + 1)?;
                write_nodes_of(w, mesh.element(e))?;
            }
            for p in phys {
                write!(w, "{} {tet_type} 2 {p} {p}", e + 1)?;
                write_nodes_of(w, mesh.element(e))?;
            }
        }
        let mut next = n_el + 1;
        for (name, p) in &plan.surfaces {
            for f in mesh.face_sets[name].chunks_exact(npf) {
                write!(w, "{next} {tri_type} 2 {p} {p}")?;
                write_nodes_of(w, f)?;
                next += 1;
            }
        }
        for (name, p) in &plan.points {
            for &node in &mesh.node_sets[name] {
                writeln!(w, "{next} 15 2 {p} {p} {}", node + 1)?;
                next += 1;
            }
        }
        writeln!(w, "$EndElements")
    })?;
    Ok(())
}
