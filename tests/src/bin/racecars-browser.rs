//! `racecars-browser [--loop-s S] [--out DIR] [--json]`: the web view's checks in headless
//! Chromium (`racecars_integration::browser`), a table of them (or `--json`), exit 1 when one
//! fails. `--loop-s S` adds the loop-impact measurement: `vcu run` for S s without the web
//! view, then S s with it and two viewers (the goal: step p99 within 5 %). Needs chromium and
//! chromium-driver (`scripts/browser` installs them) and the workspace's binaries built in the
//! same profile.

fn main() {
    let mut loop_s = 0.0;
    let mut json = false;
    let mut out = std::path::PathBuf::from("out");
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--json" => json = true,
            "--loop-s" => match args.next().and_then(|v| v.parse::<f64>().ok()) {
                Some(v) if v.is_finite() && v >= 0.0 => loop_s = v,
                other => {
                    eprintln!("racecars-browser: --loop-s takes seconds, not {other:?}");
                    std::process::exit(2);
                }
            },
            "--out" => match args.next() {
                Some(d) => out = d.into(),
                None => {
                    eprintln!("racecars-browser: --out takes a folder");
                    std::process::exit(2);
                }
            },
            "-h" | "--help" => {
                println!("racecars-browser [--loop-s S] [--out DIR] [--json]");
                return;
            }
            other => {
                eprintln!("racecars-browser: unknown argument {other:?} (try --help)");
                std::process::exit(2);
            }
        }
    }
    let out = racecars_integration::repo_root().join(out);
    let r = racecars_integration::browser::run(loop_s, &out);
    if json {
        println!("{}", serde_json::to_string_pretty(&r).unwrap_or_default());
    } else {
        println!("| check | result | figures |\n| --- | --- | --- |");
        for c in &r.checks {
            println!(
                "| {} | {} | {} |",
                c.name,
                if c.ok { "ok" } else { "FAILED" },
                c.detail
            );
        }
        println!("\npage frame rate {:.1} frames/s", r.fps);
        if let Some(l) = r.estop_latency_ms {
            println!("click -> D = 0 in the simulator's log {l:.1} ms");
        }
        if let Some(l) = r.vcu_estop_latency_ms {
            println!("e-stop request -> stop command in the VCU {l:.2} ms");
        }
        if let Some(l) = &r.loop_impact {
            println!(
                "step p99 {:.3} ms without the view, {:.3} ms with two viewers: x{:.3} ({} s each)",
                l.plain_p99_ms, l.viewers_p99_ms, l.ratio, l.seconds
            );
        }
        if let Some(s) = &r.screenshot {
            println!("screenshot {s}");
        }
    }
    if !r.ok() {
        std::process::exit(1);
    }
}
