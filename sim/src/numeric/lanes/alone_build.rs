//! The build a run alone takes on x86-64 ([`Lanes::vectorized`](super::Lanes::vectorized) of
//! `f64`): its driver's loop is compiled three times, for AVX-512F+VL, for AVX2 and for the
//! SSE2 baseline, and runs in the widest the CPU has. In this crate's tests [`alone_in`] picks
//! one, so that a test can hold each build to the baseline's bits
//! (`run::closed_loop::tests::runs_alone_are_the_same_in_the_vector_and_baseline_builds`).

/// `f` compiled for the widest build this CPU has ([`alone_build`]). A run alone is one
/// dependency chain; the VEX and EVEX forms' three operands, and AVX-512's 32 vector registers,
/// spill less of it (measured, a 22 s digital run alone: AVX2 −8 to −15 % on an AVX2 host,
/// AVX-512 −14 to −19 % on an AVX-512 one; README, Performance). The same IEEE operations
/// element by element in every build (LLVM packs some of them into vectors), so the same bits:
/// tested, since a few results are the lowering's choice, not IEEE's (the sign of
/// `f64::max`/`min` of ±0, NaN payloads, which the test does not compare).
#[inline(always)]
pub(crate) fn run_widest<R>(f: impl FnOnce() -> R) -> R {
    match alone_build() {
        AloneBuild::Avx512 => {
            /// `f` compiled for AVX-512 (a closure called once is inlined into its caller).
            #[target_feature(enable = "avx512f,avx512vl")]
            fn avx512<R>(f: impl FnOnce() -> R) -> R {
                f()
            }
            // SAFETY: `alone_build` found AVX-512F, VL, FMA and F16C on this CPU.
            unsafe { avx512(f) }
        }
        AloneBuild::Avx2 => {
            /// `f` compiled for AVX2.
            #[target_feature(enable = "avx2")]
            fn avx2<R>(f: impl FnOnce() -> R) -> R {
                f()
            }
            // SAFETY: `alone_build` found AVX2 on this CPU.
            unsafe { avx2(f) }
        }
        AloneBuild::Baseline => f(),
    }
}

/// The instruction set a run alone is compiled for ([`Lanes::vectorized`](super::Lanes::vectorized)
/// of `f64`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum AloneBuild {
    /// AVX-512F and VL.
    Avx512,
    /// AVX2.
    Avx2,
    /// The x86-64 baseline (SSE2).
    Baseline,
}

impl AloneBuild {
    /// Whether this CPU can run this build.
    pub(crate) fn supported(self) -> bool {
        match self {
            // `avx512f` also enables `fma` and `f16c` at compile time.
            AloneBuild::Avx512 => {
                std::arch::is_x86_feature_detected!("avx512f")
                    && std::arch::is_x86_feature_detected!("avx512vl")
                    && std::arch::is_x86_feature_detected!("fma")
                    && std::arch::is_x86_feature_detected!("f16c")
            }
            AloneBuild::Avx2 => std::arch::is_x86_feature_detected!("avx2"),
            AloneBuild::Baseline => true,
        }
    }
}

/// The build a run alone takes: the widest this CPU supports, or (in this crate's tests) the one
/// [`alone_in`] asks for.
#[inline(always)]
pub(crate) fn alone_build() -> AloneBuild {
    #[cfg(test)]
    if let Some(forced) = FORCED_ALONE.get() {
        return forced;
    }
    [AloneBuild::Avx512, AloneBuild::Avx2]
        .into_iter()
        .find(|b| b.supported())
        .unwrap_or(AloneBuild::Baseline)
}

#[cfg(test)]
thread_local! {
    static FORCED_ALONE: std::cell::Cell<Option<AloneBuild>> = const { std::cell::Cell::new(None) };
}

/// `f` with this thread's runs alone in `build` (which this CPU must support), for the tests
/// that hold the builds to the same bits.
#[cfg(test)]
pub(crate) fn alone_in<R>(build: AloneBuild, f: impl FnOnce() -> R) -> R {
    /// Restores the thread's earlier choice however `f` ends.
    struct Restore(Option<AloneBuild>);
    impl Drop for Restore {
        fn drop(&mut self) {
            FORCED_ALONE.set(self.0);
        }
    }
    assert!(build.supported(), "this CPU cannot run the {build:?} build");
    let _restore = Restore(FORCED_ALONE.replace(Some(build)));
    f()
}
