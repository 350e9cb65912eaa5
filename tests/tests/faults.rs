//! Issue 13's fault suite, short version (about a minute): every case of
//! `racecars_integration::faults` must pass; the table is printed (run with `--nocapture` to
//! see it). `scripts/faults --long` runs the long version.

#[test]
fn the_short_fault_suite_passes() {
    let results =
        racecars_integration::faults::run(racecars_integration::faults::Scale::SHORT, &[]);
    let table = racecars_integration::faults::table(&results);
    println!("{table}");
    assert_eq!(results.len(), racecars_integration::faults::CASES.len());
    let failed: Vec<_> = results.iter().filter(|r| !r.passed()).collect();
    assert!(failed.is_empty(), "failed cases:\n{table}");
}
