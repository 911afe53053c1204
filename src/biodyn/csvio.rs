//! CSV files of frequency responses and of time signals.
//!
//! Response files start with an optional comment line naming the kind, then a header row whose
//! column names carry their units in brackets, then one row per frequency:
//!
//! ```text
//! # modalflex frequency response: kind=apparent_mass
//! freq_hz [Hz],re [kg],im [kg]
//! 5,0.0712,-0.0031
//! ```
//!
//! or `freq_hz [Hz],mag [kg],phase_deg [deg]` (magnitude in the unit of the kind, phase in
//! degrees). On reading, the layout is detected from the column names (in any order, case
//! insensitive, units optional: a plain `freq_hz,re,im` is accepted). Units, when present,
//! are checked: `Hz` for `freq_hz`, `deg` for `phase_deg`, and the value unit (`kg`, `N*s/m`,
//! `N/m`) selects the kind and must agree with a `kind=` comment. Extra columns (e.g.
//! `coherence`) are allowed and ignored.

use super::response::{FrequencyResponse, ResponseKind};
use super::{BiodynError, Result, c64};
use std::path::{Path, PathBuf};

/// Column layout of a response CSV file.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CsvLayout {
    /// `freq_hz,re,im`.
    ReIm,
    /// `freq_hz,mag,phase_deg`.
    MagPhase,
}

fn parse_err(path: &Path, line: usize, column: usize, message: impl Into<String>) -> BiodynError {
    BiodynError::Parse {
        path: path.to_path_buf(),
        line,
        column,
        message: message.into(),
    }
}

/// Reads a whole file, mapping the I/O error to [`BiodynError::Io`] with the path.
pub fn read_text(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|source| BiodynError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Header token without a bracketed unit suffix, trimmed and lower-cased.
fn column_name(tok: &str) -> String {
    let t = tok.trim();
    let t = match t.find('[') {
        Some(i) => &t[..i],
        None => t,
    };
    t.trim().to_ascii_lowercase()
}

/// The bracketed unit of a header token (`re [kg]` → `kg`), if any, trimmed.
fn column_unit(tok: &str) -> Option<String> {
    let t = tok.trim();
    let open = t.find('[')?;
    let close = t[open..].find(']')? + open;
    Some(t[open + 1..close].trim().to_string())
}

/// Normalised spelling of a unit for comparison: lower case, without spaces and the product
/// signs `*`, `·`, `.` (so `N*s/m`, `N·s/m`, `N s/m` and `Ns/m` all compare equal).
fn normalise_unit(u: &str) -> String {
    u.chars()
        .filter(|c| !matches!(c, ' ' | '*' | '\u{b7}' | '.'))
        .collect::<String>()
        .to_ascii_lowercase()
}

/// The response kind whose SI unit is `unit` (`kg`, `N*s/m`, `N/m`), in any spelling accepted
/// by [`normalise_unit`].
fn kind_of_unit(unit: &str) -> Option<ResponseKind> {
    let u = normalise_unit(unit);
    [
        ResponseKind::ApparentMass,
        ResponseKind::Impedance,
        ResponseKind::ApparentStiffness,
    ]
    .into_iter()
    .find(|k| normalise_unit(k.unit()) == u)
}

/// Parsed rows of a CSV table with a header: names and columns, plus the line number of each
/// row (1-based) for messages.
struct Table {
    names: Vec<String>,
    units: Vec<Option<String>>,
    header_line: usize,
    columns: Vec<Vec<f64>>,
    row_lines: Vec<usize>,
    comments: Vec<String>,
}

fn parse_table(text: &str, path: &Path) -> Result<Table> {
    let mut names: Option<Vec<String>> = None;
    let mut units = Vec::new();
    let mut header_line = 0;
    let mut columns: Vec<Vec<f64>> = Vec::new();
    let mut row_lines = Vec::new();
    let mut comments = Vec::new();
    for (idx, raw) in text.lines().enumerate() {
        let line_no = idx + 1;
        let line = raw.trim();
        if line.is_empty() {
            continue;
        }
        if let Some(c) = line.strip_prefix('#') {
            comments.push(c.trim().to_string());
            continue;
        }
        let fields: Vec<&str> = line.split(',').collect();
        match &names {
            None => {
                let n: Vec<String> = fields.iter().map(|t| column_name(t)).collect();
                for (j, name) in n.iter().enumerate() {
                    if name.is_empty() {
                        return Err(parse_err(
                            path,
                            line_no,
                            j + 1,
                            "empty column name in header",
                        ));
                    }
                    if n[..j].contains(name) {
                        return Err(parse_err(
                            path,
                            line_no,
                            j + 1,
                            format!("duplicate column `{name}` in header"),
                        ));
                    }
                    if name.parse::<f64>().is_ok() {
                        return Err(parse_err(
                            path,
                            line_no,
                            j + 1,
                            "expected a header row naming the columns, found a number",
                        ));
                    }
                }
                columns = vec![Vec::new(); n.len()];
                units = fields.iter().map(|t| column_unit(t)).collect();
                names = Some(n);
                header_line = line_no;
            }
            Some(n) => {
                if fields.len() != n.len() {
                    return Err(parse_err(
                        path,
                        line_no,
                        fields.len().min(n.len()) + 1,
                        format!("expected {} fields, found {}", n.len(), fields.len()),
                    ));
                }
                for (j, tok) in fields.iter().enumerate() {
                    let v: f64 = tok.trim().parse().map_err(|_| {
                        parse_err(
                            path,
                            line_no,
                            j + 1,
                            format!("`{}` in column `{}` is not a number", tok.trim(), n[j]),
                        )
                    })?;
                    if !v.is_finite() {
                        return Err(parse_err(
                            path,
                            line_no,
                            j + 1,
                            format!("non-finite value `{}` in column `{}`", tok.trim(), n[j]),
                        ));
                    }
                    columns[j].push(v);
                }
                row_lines.push(line_no);
            }
        }
    }
    let names = names.ok_or_else(|| parse_err(path, 1, 1, "no header row found"))?;
    if row_lines.is_empty() {
        return Err(parse_err(
            path,
            header_line,
            1,
            "no data rows after the header",
        ));
    }
    Ok(Table {
        names,
        units,
        header_line,
        columns,
        row_lines,
        comments,
    })
}

/// Parses a response CSV from text; `path` is only used in messages. The kind comes from a
/// `kind=...` comment if present, else `default_kind`.
pub fn parse_response_csv(
    text: &str,
    path: &Path,
    default_kind: ResponseKind,
) -> Result<FrequencyResponse> {
    let t = parse_table(text, path)?;
    let col = |name: &str| t.names.iter().position(|n| n == name);
    let f = col("freq_hz")
        .ok_or_else(|| parse_err(path, t.header_line, 1, "header has no `freq_hz` column"))?;
    let layout = match (col("re"), col("im"), col("mag"), col("phase_deg")) {
        (Some(r), Some(i), _, _) => (CsvLayout::ReIm, r, i),
        (_, _, Some(m), Some(p)) => (CsvLayout::MagPhase, m, p),
        _ => {
            return Err(parse_err(
                path,
                t.header_line,
                1,
                "header needs columns `re,im` or `mag,phase_deg`",
            ));
        }
    };
    // Kind: a `kind=` comment, then the unit of the value columns, else the default.
    let mut comment_kind = None;
    for c in &t.comments {
        if let Some(rest) = c.split("kind=").nth(1) {
            let name: String = rest
                .chars()
                .take_while(|ch| ch.is_ascii_alphanumeric() || *ch == '_')
                .collect();
            comment_kind =
                Some(ResponseKind::from_name(&name).ok_or_else(|| {
                    parse_err(path, 1, 1, format!("unknown response kind `{name}`"))
                })?);
        }
    }
    let unit_err = |col: usize, msg: String| parse_err(path, t.header_line, col + 1, msg);
    if let Some(u) = &t.units[f]
        && normalise_unit(u) != "hz"
    {
        return Err(unit_err(
            f,
            format!("`freq_hz` must be in [Hz], found [{u}]"),
        ));
    }
    let value_cols: Vec<usize> = match layout.0 {
        CsvLayout::ReIm => vec![layout.1, layout.2],
        CsvLayout::MagPhase => {
            if let Some(u) = &t.units[layout.2]
                && normalise_unit(u) != "deg"
            {
                return Err(unit_err(
                    layout.2,
                    format!("`phase_deg` must be in [deg], found [{u}]"),
                ));
            }
            vec![layout.1]
        }
    };
    let mut unit_kind: Option<(ResponseKind, usize)> = None;
    for &c in &value_cols {
        let Some(u) = &t.units[c] else { continue };
        let k = kind_of_unit(u).ok_or_else(|| {
            unit_err(
                c,
                format!(
                    "unknown unit [{u}] of `{}` (expected kg, N*s/m or N/m)",
                    t.names[c]
                ),
            )
        })?;
        if let Some((k0, c0)) = unit_kind
            && k0 != k
        {
            return Err(unit_err(
                c,
                format!(
                    "unit [{u}] of `{}` disagrees with [{}] of `{}`",
                    t.names[c],
                    k0.unit(),
                    t.names[c0]
                ),
            ));
        }
        unit_kind = Some((k, c));
    }
    let kind = match (comment_kind, unit_kind) {
        (Some(a), Some((b, c))) if a != b => {
            return Err(unit_err(
                c,
                format!(
                    "unit [{}] of `{}` contradicts the comment kind={} (unit {})",
                    b.unit(),
                    t.names[c],
                    a.name(),
                    a.unit()
                ),
            ));
        }
        (Some(a), _) => a,
        (None, Some((b, _))) => b,
        (None, None) => default_kind,
    };
    let freqs = &t.columns[f];
    for i in 0..freqs.len() {
        if freqs[i] < 0.0 {
            return Err(parse_err(path, t.row_lines[i], f + 1, "negative frequency"));
        }
        if i > 0 && freqs[i] <= freqs[i - 1] {
            let what = if freqs[i] == freqs[i - 1] {
                format!(
                    "duplicate frequency {} Hz (also on line {})",
                    freqs[i],
                    t.row_lines[i - 1]
                )
            } else {
                format!(
                    "frequencies must increase: {} Hz after {} Hz on line {}",
                    freqs[i],
                    freqs[i - 1],
                    t.row_lines[i - 1]
                )
            };
            return Err(parse_err(path, t.row_lines[i], f + 1, what));
        }
    }
    let (a, b) = (&t.columns[layout.1], &t.columns[layout.2]);
    let values: Vec<c64> = match layout.0 {
        CsvLayout::ReIm => a.iter().zip(b).map(|(r, i)| c64::new(*r, *i)).collect(),
        CsvLayout::MagPhase => a
            .iter()
            .zip(b)
            .map(|(m, p)| c64::from_polar(*m, p.to_radians()))
            .collect(),
    };
    FrequencyResponse::new(kind, freqs.clone(), values)
}

/// Reads a response CSV file (see the module docs for the format).
pub fn read_response_csv(path: &Path, default_kind: ResponseKind) -> Result<FrequencyResponse> {
    parse_response_csv(&read_text(path)?, path, default_kind)
}

/// Formats a response as CSV text in the given layout, with optional extra columns (name,
/// values; one value per frequency).
pub fn format_response_csv(
    resp: &FrequencyResponse,
    layout: CsvLayout,
    extra: &[(&str, &[f64])],
) -> Result<String> {
    for (name, v) in extra {
        if v.len() != resp.len() {
            return Err(BiodynError::InvalidInput(format!(
                "extra column `{name}` has {} values for {} frequencies",
                v.len(),
                resp.len()
            )));
        }
    }
    let unit = resp.kind().unit();
    let header = match layout {
        CsvLayout::ReIm => format!("freq_hz [Hz],re [{unit}],im [{unit}]"),
        CsvLayout::MagPhase => format!("freq_hz [Hz],mag [{unit}],phase_deg [deg]"),
    };
    let mut s = format!(
        "# modalflex frequency response: kind={}\n{header}",
        resp.kind().name()
    );
    for (name, _) in extra {
        s.push(',');
        s.push_str(name);
    }
    s.push('\n');
    let (mag, ph) = (resp.magnitude(), resp.phase_deg());
    for i in 0..resp.len() {
        let f = resp.freqs_hz()[i];
        let v = resp.values()[i];
        // `{:e}`-free shortest round-trip formatting keeps files exact (Rust prints f64 so that
        // parsing returns the same bits).
        match layout {
            CsvLayout::ReIm => s.push_str(&format!("{f},{},{}", v.re, v.im)),
            CsvLayout::MagPhase => s.push_str(&format!("{f},{},{}", mag[i], ph[i])),
        }
        for (_, col) in extra {
            s.push_str(&format!(",{}", col[i]));
        }
        s.push('\n');
    }
    Ok(s)
}

/// Writes a response CSV atomically (via [`crate::io::write_string_atomic`]).
pub fn write_response_csv(
    path: &Path,
    resp: &FrequencyResponse,
    layout: CsvLayout,
    extra: &[(&str, &[f64])],
) -> Result<()> {
    let text = format_response_csv(resp, layout, extra)?;
    crate::io::write_string_atomic(path, &text)?;
    Ok(())
}

/// Time signals read from a CSV file with a header row naming the columns.
#[derive(Clone, Debug)]
pub struct Signals {
    /// File the signals came from (for messages).
    pub path: PathBuf,
    /// Column names (lower-case, units stripped).
    pub names: Vec<String>,
    /// Column data, one vector per name.
    pub columns: Vec<Vec<f64>>,
}

impl Signals {
    /// The column called `name` (case-insensitive), or an error listing the available columns.
    pub fn column(&self, name: &str) -> Result<&[f64]> {
        let key = column_name(name);
        self.names
            .iter()
            .position(|n| *n == key)
            .map(|i| self.columns[i].as_slice())
            .ok_or_else(|| {
                BiodynError::InvalidInput(format!(
                    "{}: no column `{}` (columns: {})",
                    self.path.display(),
                    name,
                    self.names.join(", ")
                ))
            })
    }

    /// Sample rate (Hz) from a time column `t` or `time_s`, which must be uniformly spaced
    /// (relative tolerance 1e-6); `None` if there is no time column.
    pub fn sample_rate_hz(&self) -> Result<Option<f64>> {
        let Some(i) = self.names.iter().position(|n| n == "t" || n == "time_s") else {
            return Ok(None);
        };
        let t = &self.columns[i];
        if t.len() < 2 {
            return Err(BiodynError::InvalidInput(format!(
                "{}: time column `{}` needs at least two samples",
                self.path.display(),
                self.names[i]
            )));
        }
        let dt = (t[t.len() - 1] - t[0]) / (t.len() - 1) as f64;
        if dt <= 0.0 {
            return Err(BiodynError::InvalidInput(format!(
                "{}: time column `{}` does not increase",
                self.path.display(),
                self.names[i]
            )));
        }
        for k in 1..t.len() {
            if ((t[k] - t[k - 1]) - dt).abs() > 1e-6 * dt + 1e-12 {
                return Err(BiodynError::InvalidInput(format!(
                    "{}: time column `{}` is not uniformly sampled at data row {} (t = {} s)",
                    self.path.display(),
                    self.names[i],
                    k + 1,
                    t[k]
                )));
            }
        }
        Ok(Some(1.0 / dt))
    }
}

/// Parses signals CSV text (header row of column names, then numeric rows).
pub fn parse_signals_csv(text: &str, path: &Path) -> Result<Signals> {
    let t = parse_table(text, path)?;
    Ok(Signals {
        path: path.to_path_buf(),
        names: t.names,
        columns: t.columns,
    })
}

/// Reads a signals CSV file (see [`parse_signals_csv`]).
pub fn read_signals_csv(path: &Path) -> Result<Signals> {
    parse_signals_csv(&read_text(path)?, path)
}

/// Writes signals as CSV atomically: a header of `names`, then one row per sample.
pub fn write_signals_csv(path: &Path, names: &[&str], columns: &[&[f64]]) -> Result<()> {
    let n = columns.first().map_or(0, |c| c.len());
    if names.len() != columns.len() || columns.iter().any(|c| c.len() != n) {
        return Err(BiodynError::InvalidInput(
            "signal columns must match the names and have equal lengths".into(),
        ));
    }
    crate::io::write_atomic(path, |w| {
        writeln!(w, "{}", names.join(","))?;
        for i in 0..n {
            let row: Vec<String> = columns.iter().map(|c| format!("{}", c[i])).collect();
            writeln!(w, "{}", row.join(","))?;
        }
        Ok(())
    })?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_both_layouts() {
        let f: Vec<f64> = (5..=40).map(|i| i as f64 * 1.5).collect();
        let v: Vec<c64> = f
            .iter()
            .map(|x| c64::new((x * 0.37).sin() * 0.01, (x * 0.11).cos() / 3.0))
            .collect();
        let r = FrequencyResponse::new(ResponseKind::Impedance, f, v).unwrap();
        let p = Path::new("mem.csv");
        let txt = format_response_csv(&r, CsvLayout::ReIm, &[]).unwrap();
        let back = parse_response_csv(&txt, p, ResponseKind::ApparentMass).unwrap();
        // Exact: shortest round-trip float formatting.
        assert_eq!(back, r);
        let txt = format_response_csv(&r, CsvLayout::MagPhase, &[]).unwrap();
        assert!(txt.contains("freq_hz [Hz],mag [N*s/m],phase_deg [deg]"));
        let back = parse_response_csv(&txt, p, ResponseKind::ApparentMass).unwrap();
        assert_eq!(back.kind(), ResponseKind::Impedance);
        for (a, b) in back.values().iter().zip(r.values()) {
            assert!((a - b).norm() <= 1e-15 * b.norm().max(1e-300) * 4.0);
        }
    }

    #[test]
    fn bad_files_name_line_and_column() {
        let p = Path::new("m.csv");
        let e = parse_response_csv(
            "freq_hz,re,im\n1,0,0\n3,0,0\n2,0,0\n",
            p,
            ResponseKind::ApparentMass,
        )
        .unwrap_err()
        .to_string();
        assert!(e.starts_with("m.csv:4:1:"), "{e}");
        let e = parse_response_csv(
            "freq_hz,re,im\n1,0,0\n1,0,0\n",
            p,
            ResponseKind::ApparentMass,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("m.csv:3:1:") && e.contains("duplicate"), "{e}");
        let e = parse_response_csv("freq_hz,re,im\n1,0,NaN\n", p, ResponseKind::ApparentMass)
            .unwrap_err()
            .to_string();
        assert!(e.contains("m.csv:2:3:") && e.contains("non-finite"), "{e}");
        let e = parse_response_csv("freq_hz,re,im\n1,0,x\n", p, ResponseKind::ApparentMass)
            .unwrap_err()
            .to_string();
        assert!(e.contains("m.csv:2:3:"), "{e}");
        let e = parse_response_csv("f,re,im\n1,0,0\n", p, ResponseKind::ApparentMass)
            .unwrap_err()
            .to_string();
        assert!(e.contains("freq_hz"), "{e}");
    }
}
