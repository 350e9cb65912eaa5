//! Helpers for the integration tests: finding the binaries that `cargo test --workspace` built.
