//! The workspace's `Cargo.lock` stays small and holds no HTTP/TLS stack (issue 17; README,
//! "Build profile").
//!
//! polars is the dependency that decides it, and this crate is the one that brings polars in:
//! through its `polars` facade, whose features name the lazy engine with Cargo's weak syntax,
//! the lock held 448 packages, among them reqwest, hyper, rustls, ring and object_store, none
//! ever built. Depending on `polars-core` and `polars-io` directly, it holds 310. A dependency
//! or feature that brings them back fails here, naming what came in.

use std::collections::BTreeSet;

/// At most this many `[[package]]` entries in `Cargo.lock` (the workspace's four crates
/// included).
const PACKAGE_BUDGET: usize = 330;

/// Crates of an HTTP client or server, TLS or a cloud store: exact names.
const NETWORK_CRATES: &[&str] = &[
    "reqwest",
    "hyper",
    "h2",
    "http",
    "ring",
    "object_store",
    "tokio-rustls",
    "native-tls",
    "aws-lc-rs",
];

/// ...and families, by the prefix of their names (`hyper-util`, `rustls-webpki`, `quinn-proto`).
const NETWORK_PREFIXES: &[&str] = &[
    "hyper-",
    "rustls",
    "http-body",
    "quinn",
    "openssl",
    "webpki",
];

/// What is wrong with a lock file's text, one line per finding; empty when it is within the
/// budget and holds no network crate.
fn lock_findings(lock: &str) -> Result<Vec<String>, toml::de::Error> {
    #[derive(serde::Deserialize)]
    struct Lock {
        #[serde(default)]
        package: Vec<Package>,
    }
    #[derive(serde::Deserialize)]
    struct Package {
        name: String,
        version: String,
    }
    let lock: Lock = toml::from_str(lock)?;
    let mut findings = Vec::new();
    if lock.package.len() > PACKAGE_BUDGET {
        findings.push(format!(
            "{} packages, more than the budget of {PACKAGE_BUDGET}",
            lock.package.len()
        ));
    }
    let network: BTreeSet<String> = lock
        .package
        .iter()
        .filter(|p| {
            NETWORK_CRATES.contains(&p.name.as_str())
                || NETWORK_PREFIXES.iter().any(|pre| p.name.starts_with(pre))
        })
        .map(|p| format!("{} {}", p.name, p.version))
        .collect();
    if !network.is_empty() {
        findings.push(format!(
            "HTTP/TLS/cloud crates in the lock: {}",
            network.into_iter().collect::<Vec<_>>().join(", ")
        ));
    }
    Ok(findings)
}

/// A minimal lock with the given `(name, version)` packages.
fn lock_of(packages: &[(&str, &str)]) -> String {
    let mut s = String::from("version = 4\n");
    for (name, version) in packages {
        s.push_str(&format!(
            "\n[[package]]\nname = \"{name}\"\nversion = \"{version}\"\n"
        ));
    }
    s
}

#[test]
fn the_workspace_lock_is_within_budget_and_has_no_http_or_tls_crate() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../Cargo.lock");
    let lock = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{path}: {e}"));
    let findings = lock_findings(&lock).unwrap_or_else(|e| panic!("{path}: {e}"));
    assert!(findings.is_empty(), "{path}:\n{}", findings.join("\n"));
    // The lock was read whole: it lists the workspace's own crates and polars.
    for name in ["pouch-sim", "pouch-parquet", "polars-core", "polars-io"] {
        assert!(
            lock.contains(&format!("name = \"{name}\"")),
            "{path} does not list {name}"
        );
    }
}

#[test]
fn a_network_crate_is_named_with_its_version() {
    let lock = lock_of(&[
        ("pouch-sim", "0.1.0"),
        ("hyper-util", "0.1.10"),
        ("reqwest", "0.12.15"),
        ("rustls-webpki", "0.103.1"),
        ("polars-core", "0.55.2"),
        ("mio", "1.0.3"),
    ]);
    let findings = lock_findings(&lock).unwrap();
    assert_eq!(
        findings,
        [
            "HTTP/TLS/cloud crates in the lock: hyper-util 0.1.10, reqwest 0.12.15, rustls-webpki 0.103.1"
        ]
    );
}

#[test]
fn a_lock_over_budget_says_how_many_and_one_at_the_budget_passes() {
    let names: Vec<String> = (0..=PACKAGE_BUDGET).map(|i| format!("crate-{i}")).collect();
    let over: Vec<(&str, &str)> = names.iter().map(|n| (n.as_str(), "1.0.0")).collect();
    let findings = lock_findings(&lock_of(&over)).unwrap();
    assert_eq!(
        findings,
        [format!(
            "{} packages, more than the budget of {PACKAGE_BUDGET}",
            PACKAGE_BUDGET + 1
        )]
    );
    assert!(
        lock_findings(&lock_of(&over[..PACKAGE_BUDGET]))
            .unwrap()
            .is_empty()
    );
}
