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
        // Two passes: the columns first (the union over the messages), then the rows, so a
        // long recording is never held as cells.
        let mut columns: Vec<String> = vec!["log_time_s".into()];
        let mut index: HashMap<String, usize> = HashMap::new();
        let mut cells = Vec::new();
        let parse = |i: usize, data: &[u8]| -> Result<Value, Error> {
            serde_json::from_slice(data).map_err(|e| Error::Format {
                path: String::new(),
                message: format!("{} message {i}: {e}", ch.topic),
            })
        };
        for (i, m) in rec.topic(&ch.topic).enumerate() {
            cells.clear();
            flatten(&mut String::new(), &parse(i, &m.data)?, &mut cells);
            for (k, _) in cells.drain(..) {
                if !index.contains_key(&k) {
                    index.insert(k.clone(), columns.len());
                    columns.push(k);
                }
            }
        }
        let path = dir.join(file_name(&ch.topic));
        let f = std::fs::File::create(&path).map_err(|e| Error::io(&path, e))?;
        let mut w = std::io::BufWriter::new(f);
        let io = |e| Error::io(&path, e);
        writeln!(w, "{}", columns.join(",")).map_err(io)?;
        let mut line = vec![String::new(); columns.len()];
        let mut rows = 0usize;
        for (i, m) in rec.topic(&ch.topic).enumerate() {
            line.iter_mut().for_each(String::clear);
            line[0] = format!("{}", m.log_time as f64 * 1e-9);
            cells.clear();
            flatten(&mut String::new(), &parse(i, &m.data)?, &mut cells);
            for (k, c) in cells.drain(..) {
                if let Some(&j) = index.get(&k) {
                    line[j] = c;
                }
            }
            writeln!(w, "{}", line.join(",")).map_err(io)?;
            rows += 1;
        }
        w.flush().map_err(io)?;
        written.push((path, rows));
    }
    Ok(written)
}
