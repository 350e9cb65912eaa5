//! The one error type and loader of the project's TOML files (car, planner, preset, simulator,
//! avoidance settings): a rejected file always names itself, and the line (and column) and
//! dotted key where the parser or a range check found the fault.
//!
//! A crate's `from_file` reads with [`read`], parses with [`parse`] (or toml's spanned values
//! and [`line_col`] for checks of its own), and reports a value out of range with
//! [`ConfigError::invalid`].

#![warn(missing_docs)]

use std::path::Path;

/// Why a settings file was rejected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("{file}: cannot read: {message}")]
    Io {
        /// The path as given.
        file: String,
        /// The operating system's message.
        message: String,
    },
    /// TOML syntax, a wrong type, an unknown key (a typo) or a missing key.
    #[error("{file}{}: {message}", at(*line, *column))]
    Parse {
        /// The file.
        file: String,
        /// 1-based line of the offending text, when the parser located it.
        line: Option<usize>,
        /// 1-based column, when the parser located it.
        column: Option<usize>,
        /// The parser's message (it names the key).
        message: String,
    },
    /// A value that parses but is not acceptable.
    #[error("{file}{}: key `{key}`: {problem}", at(*line, None))]
    Invalid {
        /// The file.
        file: String,
        /// 1-based line of the value, when known.
        line: Option<usize>,
        /// Dotted key, e.g. `weights.Q`.
        key: String,
        /// What is wrong, with the value found.
        problem: String,
    },
}

fn at(line: Option<usize>, column: Option<usize>) -> String {
    match (line, column) {
        (Some(l), Some(c)) => format!(":{l}:{c}"),
        (Some(l), None) => format!(":{l}"),
        _ => String::new(),
    }
}

impl ConfigError {
    /// A value of `file` out of range: `key`, what is wrong with it, and its line when known.
    pub fn invalid(file: &str, line: Option<usize>, key: &str, problem: impl Into<String>) -> Self {
        ConfigError::Invalid {
            file: file.to_string(),
            line,
            key: key.to_string(),
            problem: problem.into(),
        }
    }

    /// The dotted key of an `Invalid` error.
    pub fn key(&self) -> Option<&str> {
        match self {
            ConfigError::Invalid { key, .. } => Some(key),
            _ => None,
        }
    }
}

/// The file's text and its name as errors give it.
pub fn read(path: &Path) -> Result<(String, String), ConfigError> {
    let file = path.display().to_string();
    match std::fs::read_to_string(path) {
        Ok(text) => Ok((text, file)),
        Err(e) => Err(ConfigError::Io {
            file,
            message: e.to_string(),
        }),
    }
}

/// 1-based line and column (in characters) of a byte offset of `text`.
pub fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let before = text.get(..offset.min(text.len())).unwrap_or(text);
    let line = before.matches('\n').count() + 1;
    let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, column)
}

/// `text` (the contents of `file`) as `T`; a syntax error, a wrong type or an unknown key is
/// a [`ConfigError::Parse`] with its line and column.
pub fn parse<T: serde::de::DeserializeOwned>(text: &str, file: &str) -> Result<T, ConfigError> {
    toml::from_str(text).map_err(|e| {
        let (line, column) = e
            .span()
            .map(|s| line_col(text, s.start))
            .map_or((None, None), |(l, c)| (Some(l), Some(c)));
        ConfigError::Parse {
            file: file.to_string(),
            line,
            column,
            message: e.message().trim().to_string(),
        }
    })
}

/// Read and parse `path` as `T`.
pub fn load<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, ConfigError> {
    let (text, file) = read(path)?;
    parse(&text, &file)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct S {
        a: f64,
    }

    #[test]
    fn a_parse_error_names_the_file_line_column_and_key() {
        let e = parse::<S>("a = 1.0\nb = 2\n", "x.toml").unwrap_err();
        let text = e.to_string();
        assert!(text.starts_with("x.toml:2:1: "), "{text}");
        assert!(text.contains('b'), "{text}");
    }

    #[test]
    fn an_invalid_value_names_the_key_and_line() {
        let e = ConfigError::invalid("x.toml", Some(3), "speed.v_max", "must be > 0, got -1");
        assert_eq!(
            e.to_string(),
            "x.toml:3: key `speed.v_max`: must be > 0, got -1"
        );
        assert_eq!(e.key(), Some("speed.v_max"));
    }

    #[test]
    fn a_missing_file_is_named() {
        let e = load::<S>(Path::new("/nonexistent/racecars.toml")).unwrap_err();
        assert!(
            e.to_string()
                .starts_with("/nonexistent/racecars.toml: cannot read: ")
        );
    }

    #[test]
    fn line_and_column_count_from_one() {
        assert_eq!(line_col("ab\ncd", 0), (1, 1));
        assert_eq!(line_col("ab\ncd", 4), (2, 2));
    }
}
