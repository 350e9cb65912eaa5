//! One module per subcommand.

pub mod bench;
pub mod calibrate;
pub mod eval;
pub mod run;
pub mod teach;

/// `value` as pretty JSON and a newline on stdout: what `--json` prints (JSON alone there).
pub fn print_json(value: &impl serde::Serialize) -> anyhow::Result<()> {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    serde_json::to_writer_pretty(&mut out, value)?;
    writeln!(out)?;
    Ok(())
}
