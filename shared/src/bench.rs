//! What the benchmark binaries (`cargo xtask bench …`, each a `harness = false` bench of its
//! crate) share: their `--key VALUE` arguments, among them the `--json FILE` the table is also
//! written to.

/// The value after `key` among this process's arguments (`--json target/bench/x.json`).
pub fn arg(key: &str) -> Option<String> {
    let args: Vec<String> = std::env::args().collect();
    args.iter()
        .position(|a| a == key)
        .and_then(|i| args.get(i + 1).cloned())
}

/// The `--json FILE` argument.
pub fn json_path() -> Option<String> {
    arg("--json")
}
