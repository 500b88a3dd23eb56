//! Tells the tests what this machine's CPU can run, when the build is native:
//!
//! - `cfg(pouch_batches)`: batches of runs (`F4` needs AVX2 on x86-64; elsewhere it is
//!   portable). Tests that compare a batch with the runs alone are `#[ignore]`d without it, with
//!   the reason, since a batch then runs alone and the comparison would set a run against itself;
//!   with it, they also check at run time that the CPU running them has AVX2 (and fail, saying
//!   so, if not). `POUCH_PRETEND_NO_AVX2=1 cargo test -p pouch-sim` shows what a machine without
//!   AVX2 reports.
//! - `cfg(pouch_avx512)`: the AVX-512 build of runs alone (`Lanes::vectorized` of `f64`). The
//!   tests that hold it to the baseline build's bits are ignored without it, in the same way.
fn main() {
    println!("cargo::rustc-check-cfg=cfg(pouch_batches)");
    println!("cargo::rustc-check-cfg=cfg(pouch_avx512)");
    println!("cargo::rerun-if-changed=build.rs");
    println!("cargo::rerun-if-env-changed=POUCH_PRETEND_NO_AVX2");
    let native = std::env::var("TARGET").ok() == std::env::var("HOST").ok();
    #[cfg(target_arch = "x86_64")]
    let (batches, avx512) = (
        std::arch::is_x86_feature_detected!("avx2"),
        std::arch::is_x86_feature_detected!("avx512f")
            && std::arch::is_x86_feature_detected!("avx512vl"),
    );
    #[cfg(not(target_arch = "x86_64"))]
    let (batches, avx512) = (true, false);
    if native && batches && std::env::var_os("POUCH_PRETEND_NO_AVX2").is_none() {
        println!("cargo::rustc-cfg=pouch_batches");
    }
    if native && avx512 {
        println!("cargo::rustc-cfg=pouch_avx512");
    }
}
