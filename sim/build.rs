//! Tells the tests whether this machine can run batches of runs (`F4` needs AVX2 on x86-64;
//! elsewhere it is portable): `cfg(pouch_batches)` when it can and the build is native. Tests
//! that compare a batch with the runs alone are `#[ignore]`d without it, with the reason, since
//! a batch then runs alone and the comparison would set a run against itself; with it, they
//! also check at run time that the CPU running them has AVX2 (and fail, saying so, if not).
//! `POUCH_PRETEND_NO_AVX2=1 cargo test -p pouch-sim` shows what a machine without AVX2 reports.
fn main() {
    println!("cargo::rustc-check-cfg=cfg(pouch_batches)");
    println!("cargo::rerun-if-changed=build.rs");
    println!("cargo::rerun-if-env-changed=POUCH_PRETEND_NO_AVX2");
    let native = std::env::var("TARGET").ok() == std::env::var("HOST").ok();
    #[cfg(target_arch = "x86_64")]
    let batches = std::arch::is_x86_feature_detected!("avx2");
    #[cfg(not(target_arch = "x86_64"))]
    let batches = true;
    if native && batches && std::env::var_os("POUCH_PRETEND_NO_AVX2").is_none() {
        println!("cargo::rustc-cfg=pouch_batches");
    }
}
