//! The web view in headless Chromium (issue 17), bounded: every check of
//! `racecars_integration::browser` and a 20 s loop-impact run. Ignored by default (it needs
//! Debian's chromium and chromium-driver, which `scripts/test` does not install);
//! `scripts/browser --ci` (which `.ci/run` calls) installs them and runs it. A missing browser
//! fails it: it is never skipped silently.

#[test]
#[ignore = "needs chromium and chromium-driver: run by scripts/browser --ci"]
fn the_web_view_works_in_a_real_browser() {
    let out = racecars_integration::repo_root().join("out");
    let r = racecars_integration::browser::run(20.0, &out);
    let failed: Vec<String> = r
        .checks
        .iter()
        .filter(|c| !c.ok)
        .map(|c| format!("{}: {}", c.name, c.detail))
        .collect();
    assert!(r.ok(), "failed checks: {failed:#?}");
    assert!(r.fps >= 30.0, "{} frames/s", r.fps);
    let l = r.loop_impact.expect("the loop-impact run");
    // 20 s runs on a shared 2-core machine with Chromium closed: the ratio is noisy at this
    // length. The goal (within 5 %) is measured by `scripts/browser --loop-s 300`; here a
    // viewer that slowed the loop for real (a blocking send, a lock held across a step)
    // would show as a p99 several times higher, which this bound catches.
    assert!(
        l.ratio <= 1.5,
        "step p99 with two viewers x{:.3}: {l:?}",
        l.ratio
    );
}
