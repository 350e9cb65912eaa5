//! `racecars-faults [--long] [--case NAME]... [--json]`: the fault suite of
//! `racecars_integration::faults`, with the "faults tried" table (Markdown) or `--json` on
//! stdout. Exits 1 when a case fails. Needs the workspace's binaries built in the same profile
//! (`scripts/faults` builds them).

use racecars_integration::faults::{self, CASES, Scale};

fn main() {
    let mut long = false;
    let mut json = false;
    let mut only = Vec::new();
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--long" => long = true,
            "--json" => json = true,
            "--case" => match args.next() {
                Some(c) if CASES.contains(&c.as_str()) => only.push(c),
                other => {
                    eprintln!(
                        "racecars-faults: --case takes one of {}, not {other:?}",
                        CASES.join(", ")
                    );
                    std::process::exit(2);
                }
            },
            "-h" | "--help" => {
                println!(
                    "racecars-faults [--long] [--case NAME]... [--json]\ncases: {}",
                    CASES.join(", ")
                );
                return;
            }
            other => {
                eprintln!("racecars-faults: unknown argument {other:?} (try --help)");
                std::process::exit(2);
            }
        }
    }
    let scale = if long { Scale::LONG } else { Scale::SHORT };
    let results = faults::run(scale, &only);
    for r in &results {
        eprintln!(
            "racecars-faults: {} {} ({:.0} s)",
            r.name,
            if r.passed() { "passed" } else { "FAILED" },
            r.seconds
        );
    }
    if json {
        let v = serde_json::json!({ "long": long, "cases": results });
        println!("{}", serde_json::to_string_pretty(&v).expect("JSON"));
    } else {
        print!("{}", faults::table(&results));
    }
    if results.iter().any(|r| !r.passed()) {
        std::process::exit(1);
    }
}
