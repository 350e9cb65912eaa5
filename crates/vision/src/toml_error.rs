//! Where a TOML parse error is: its line and the line's text, for errors that name the key.

/// A parse error's place in the text.
pub(crate) struct TomlErrorAt {
    /// 1-based line, when the parser gave a span.
    pub line: Option<usize>,
    /// The parser's message.
    pub message: String,
    /// The offending line as written (it names the key), trimmed, up to 80 characters.
    pub at: String,
}

/// Locates `e` in `text` (byte offsets: never splits a character).
pub(crate) fn locate(text: &str, e: &toml::de::Error) -> TomlErrorAt {
    let start = e.span().map(|s| s.start.min(text.len()));
    let bytes = text.as_bytes();
    TomlErrorAt {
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
