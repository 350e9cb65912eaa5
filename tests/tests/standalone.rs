//! The repository stands alone: `scripts/check_standalone` (which `scripts/test` runs first)
//! passes on the repository, and fails, naming the file and line, on a tree that names the
//! folder beside the developers' clone.

use racecars_integration::repo_file;
use std::process::Command;

fn check(dir: Option<&std::path::Path>) -> std::process::Output {
    let mut c = Command::new(repo_file("scripts/check_standalone"));
    if let Some(d) = dir {
        c.arg(d);
    }
    c.output().expect("scripts/check_standalone runs")
}

#[test]
fn the_repository_names_no_folder_outside_it() {
    let out = check(None);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn a_file_naming_the_sibling_folder_fails_the_check() {
    let dir = std::env::temp_dir().join(format!("racecars-standalone-{}", std::process::id()));
    std::fs::create_dir_all(dir.join("sub")).expect("temp dir");
    // The offending text is assembled here so that this file itself stays clean.
    let bad = format!(
        "track = \"{}/anchors/x.csv\"\n",
        [".."; 1].join("") + "/shared"
    );
    std::fs::write(dir.join("sub/a.toml"), format!("# fine\n{bad}")).expect("write");
    std::fs::write(dir.join("b.txt"), "nothing here\n").expect("write");
    let out = check(Some(&dir));
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    let _ = std::fs::remove_dir_all(&dir);
    assert!(!out.status.success(), "{err}");
    assert!(
        err.contains("sub/a.toml:2:"),
        "names the file and line: {err}"
    );
    assert!(!err.contains("b.txt"), "{err}");
}
