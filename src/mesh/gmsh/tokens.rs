//! Tokens of one line of an MSH file, with errors that name the file and the line.

use super::MeshError;

/// Tokens of one line, with errors that name the line.
pub(super) struct Tokens<'a> {
    it: std::str::SplitWhitespace<'a>,
    /// 1-based line number.
    pub(super) line: usize,
    file: &'a str,
}

/// A parse error at `line` (1-based) of `file`.
pub(super) fn parse_error(file: &str, line: usize, message: impl Into<String>) -> MeshError {
    MeshError::Parse {
        file: file.to_string(),
        line,
        message: message.into(),
    }
}

impl<'a> Tokens<'a> {
    /// The tokens of `text`, line `line` (1-based) of `file`.
    pub(super) fn new(text: &'a str, line: usize, file: &'a str) -> Self {
        Tokens {
            it: text.split_whitespace(),
            line,
            file,
        }
    }
    /// The next token parsed as `T`; `what` names it in the error.
    pub(super) fn next<T: std::str::FromStr>(&mut self, what: &str) -> Result<T, MeshError> {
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
    /// The next token as a finite coordinate.
    pub(super) fn coord(&mut self, what: &str) -> Result<f64, MeshError> {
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
    /// Consumes the rest of the line, returning how many tokens it held.
    pub(super) fn count(&mut self) -> usize {
        self.it.by_ref().count()
    }
    /// The line must end here (`what` names what was just read).
    pub(super) fn end(&mut self, what: &str) -> Result<(), MeshError> {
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

/// `s` cut to 40 characters (for quoting a bad line in an error).
pub(super) fn truncate(s: &str) -> String {
    if s.chars().count() > 40 {
        format!("{}...", s.chars().take(40).collect::<String>())
    } else {
        s.to_string()
    }
}
