//! `vcu export --csv`: one CSV file per channel, a row per message, a column per scalar field.
//!
//! Nested fields are joined with dots (`command.steering`, `phases_ms.step`), array elements by
//! their index (`reference.3.0` is the x of the reference's fourth stage). The first column is
//! `log_time_s`. Columns are the union over the channel's messages in first-seen order; a field
//! a message lacks is an empty cell, `null` is an empty cell, booleans are 0/1. Channels of
//! Foxglove's `SceneUpdate` only redraw data that `/vcu/step` holds and are left out unless
//! asked for (`all`).

use crate::{Error, reader::Recording};
use serde_json::Value;
use std::collections::HashMap;
use std::io::Write;
use std::path::{Path, PathBuf};

fn flatten(prefix: &mut String, v: &Value, out: &mut Vec<(String, String)>) {
    match v {
        Value::Object(m) => {
            for (k, v) in m {
                let n = prefix.len();
                if n > 0 {
                    prefix.push('.');
                }
                prefix.push_str(k);
                flatten(prefix, v, out);
                prefix.truncate(n);
            }
        }
        Value::Array(a) => {
            for (i, v) in a.iter().enumerate() {
                let n = prefix.len();
                if n > 0 {
                    prefix.push('.');
                }
                prefix.push_str(&i.to_string());
                flatten(prefix, v, out);
                prefix.truncate(n);
            }
        }
        Value::Null => out.push((prefix.clone(), String::new())),
        Value::Bool(b) => out.push((prefix.clone(), u8::from(*b).to_string())),
        Value::Number(x) => out.push((prefix.clone(), x.to_string())),
        Value::String(s) => {
            let q = if s.contains([',', '"', '\n']) {
                format!("\"{}\"", s.replace('"', "\"\""))
            } else {
                s.clone()
            };
            out.push((prefix.clone(), q))
        }
    }
}

/// The file name for a topic: `/vcu/step` -> `vcu_step.csv`.
pub fn file_name(topic: &str) -> String {
    let t: String = topic
        .trim_start_matches('/')
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect();
    format!("{t}.csv")
}

/// Write one CSV per channel into `dir`; the files written with their row counts.
pub fn export(rec: &Recording, dir: &Path, all: bool) -> Result<Vec<(PathBuf, usize)>, Error> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let mut written = Vec::new();
    for ch in &rec.channels {
        if !all && ch.schema == "foxglove.SceneUpdate" {
            continue;
        }
        let mut columns: Vec<String> = vec!["log_time_s".into()];
        let mut index: HashMap<String, usize> = HashMap::new();
        let mut rows: Vec<Vec<(usize, String)>> = Vec::new();
        for (i, m) in rec.topic(&ch.topic).enumerate() {
            let v: Value = serde_json::from_slice(&m.data).map_err(|e| Error::Format {
                path: String::new(),
                message: format!("{} message {i}: {e}", ch.topic),
            })?;
            let mut cells = Vec::new();
            flatten(&mut String::new(), &v, &mut cells);
            let mut row = vec![(0, format!("{}", m.log_time as f64 * 1e-9))];
            for (k, c) in cells {
                let j = *index.entry(k.clone()).or_insert_with(|| {
                    columns.push(k);
                    columns.len() - 1
                });
                row.push((j, c));
            }
            rows.push(row);
        }
        let path = dir.join(file_name(&ch.topic));
        let f = std::fs::File::create(&path).map_err(|e| Error::io(&path, e))?;
        let mut w = std::io::BufWriter::new(f);
        let io = |e| Error::io(&path, e);
        writeln!(w, "{}", columns.join(",")).map_err(io)?;
        let mut line = vec![String::new(); columns.len()];
        for row in &rows {
            line.iter_mut().for_each(String::clear);
            for (j, c) in row {
                line[*j].push_str(c);
            }
            writeln!(w, "{}", line.join(",")).map_err(io)?;
        }
        w.flush().map_err(io)?;
        written.push((path, rows.len()));
    }
    Ok(written)
}
