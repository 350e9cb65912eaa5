//! A TOML file that does not parse: where, and what the parser said.

use thiserror::Error;

/// A file that is not valid TOML or not the expected schema, located by line; the offending
/// line is quoted, so the key is named.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("{file}{}: {message}{}", line.map(|l| format!(":{l}")).unwrap_or_default(),
    if at.is_empty() { String::new() } else { format!(" (at `{at}`)") })]
pub struct ParseError {
    /// File name.
    pub file: String,
    /// 1-based line, when the parser gave a span.
    pub line: Option<usize>,
    /// The parser's message.
    pub message: String,
    /// The offending line as written, trimmed, up to 80 characters.
    pub at: String,
}

impl ParseError {
    /// Locates `e` in `text` (byte offsets: never splits a character); `file` names it.
    pub fn new(file: &str, text: &str, e: &toml::de::Error) -> Self {
        let start = e.span().map(|s| s.start.min(text.len()));
        let bytes = text.as_bytes();
        ParseError {
            file: file.to_owned(),
            line: start.map(|st| 1 + bytes[..st].iter().filter(|&&b| b == b'\n').count()),
            message: e.message().trim_end().to_owned(),
            at: start
                .map(|st| {
                    bytes[..st]
                        .iter()
                        .rposition(|&b| b == b'\n')
                        .map_or(0, |i| i + 1)
                })
                .and_then(|ls| text.get(ls..))
                .and_then(|rest| rest.lines().next())
                .map(|l| l.trim().chars().take(80).collect())
                .unwrap_or_default(),
        }
    }
}
