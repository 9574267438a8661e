//! Run-time choice of the instruction set the hot DEM kernels (the pair loop, the Gear
//! predictor and corrector) are compiled for, so that one portable binary runs them with the
//! best this CPU has.
//!
//! Each kernel is compiled three times: baseline x86-64 (SSE2), x86-64-v3 (AVX2, FMA, BMI) and
//! x86-64-v4 (v3 plus AVX-512, whose 32 vector registers spill less). At baseline it runs its
//! scalar body; at v3 and v4 an explicit AVX2 body (`super::forces`: four pairs per register;
//! `super::gear`: two discs), which does the scalar operations lane for lane. Rust never
//! contracts a multiply and an add into an FMA, and no sum is reordered, so every level gives the
//! same bits (`tests/pinned.rs` compares them end to end; the tests of `super::forces` and
//! `super::gear`, kernel to kernel). `FEMXDEM_ISA=baseline|v3|v4` forces a level (capped at what
//! the CPU has), for those comparisons.

use std::sync::OnceLock;

/// An instruction-set level of the hot kernels.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Isa {
    Baseline,
    V3,
    V4,
}

impl Isa {
    /// The name `FEMXDEM_ISA` takes.
    pub fn name(self) -> &'static str {
        match self {
            Isa::Baseline => "baseline",
            Isa::V3 => "v3",
            Isa::V4 => "v4",
        }
    }
}

/// The best level this CPU runs.
fn detected() -> Isa {
    #[cfg(target_arch = "x86_64")]
    {
        let v3 = std::is_x86_feature_detected!("avx2")
            && std::is_x86_feature_detected!("fma")
            && std::is_x86_feature_detected!("bmi1")
            && std::is_x86_feature_detected!("bmi2")
            && std::is_x86_feature_detected!("lzcnt");
        let v4 = v3
            && std::is_x86_feature_detected!("avx512f")
            && std::is_x86_feature_detected!("avx512vl")
            && std::is_x86_feature_detected!("avx512bw")
            && std::is_x86_feature_detected!("avx512dq");
        if v4 {
            return Isa::V4;
        }
        if v3 {
            return Isa::V3;
        }
    }
    Isa::Baseline
}

static ISA: OnceLock<Isa> = OnceLock::new();

/// The level in use: the detected one, or the lower one a [`limit`] asked for before the first
/// kernel ran (the kernels give the same bits at every level; the limit is for tests and
/// benchmarks).
pub fn isa() -> Isa {
    *ISA.get_or_init(detected)
}

/// Caps the level for the whole process at `asked` (`min(asked, detected)`), if no kernel has
/// run yet; returns the level in use. The application reads the cap from `FEMXDEM_ISA`
/// (`app::environment`).
pub fn limit(asked: Isa) -> Isa {
    *ISA.get_or_init(|| asked.min(detected()))
}

/// The level named `baseline`, `v3` or `v4`.
pub fn parse(name: &str) -> Option<Isa> {
    match name {
        "baseline" => Some(Isa::Baseline),
        "v3" => Some(Isa::V3),
        "v4" => Some(Isa::V4),
        _ => None,
    }
}

/// Defines `fn $name` dispatching on [`isa`] to three compilations of the
/// `#[inline(always)]` body `$body` (same generics and arguments). With `, avx2 $simd`, the v3
/// and v4 compilations run the `#[inline(always)] unsafe` body `$simd` instead, which may use
/// AVX2 intrinsics (and must give `$body`'s bits).
macro_rules! multiversion {
    (
        $(#[$meta:meta])*
        $vis:vis fn $name:ident < $(const $c:ident : $ct:ty),* > ( $($a:ident : $at:ty),* $(,)? ) -> $ret:ty => $body:ident
    ) => {
        $crate::dem::isa::multiversion! {
            $(#[$meta])*
            $vis fn $name<$(const $c: $ct),*>($($a: $at),*) -> $ret => $body, wide $body
        }
    };
    (
        $(#[$meta:meta])*
        $vis:vis fn $name:ident < $(const $c:ident : $ct:ty),* > ( $($a:ident : $at:ty),* $(,)? ) -> $ret:ty => $body:ident, avx2 $simd:ident
    ) => {
        $crate::dem::isa::multiversion! {
            $(#[$meta])*
            $vis fn $name<$(const $c: $ct),*>($($a: $at),*) -> $ret => $body, wide unsafe $simd
        }
    };
    (
        $(#[$meta:meta])*
        $vis:vis fn $name:ident < $(const $c:ident : $ct:ty),* > ( $($a:ident : $at:ty),* $(,)? ) -> $ret:ty => $body:ident, wide $($wide:tt)+
    ) => {
        $(#[$meta])*
        #[allow(clippy::too_many_arguments)]
        $vis fn $name<$(const $c: $ct),*>($($a: $at),*) -> $ret {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx,avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
                #[allow(clippy::too_many_arguments, unused_unsafe)]
                unsafe fn v3<$(const $c: $ct),*>($($a: $at),*) -> $ret {
                    $crate::dem::isa::multiversion!(@call $($wide)+ ; $($c),* ; $($a),*)
                }
                #[target_feature(
                    enable = "avx,avx2,fma,bmi1,bmi2,lzcnt,popcnt,avx512f,avx512vl,avx512bw,avx512dq"
                )]
                #[allow(clippy::too_many_arguments, unused_unsafe)]
                unsafe fn v4<$(const $c: $ct),*>($($a: $at),*) -> $ret {
                    $crate::dem::isa::multiversion!(@call $($wide)+ ; $($c),* ; $($a),*)
                }
                match $crate::dem::isa::isa() {
                    // SAFETY: `isa()` reports a level only if the CPU has its features.
                    $crate::dem::isa::Isa::V4 => return unsafe { v4::<$($c),*>($($a),*) },
                    $crate::dem::isa::Isa::V3 => return unsafe { v3::<$($c),*>($($a),*) },
                    $crate::dem::isa::Isa::Baseline => {}
                }
            }
            $body::<$($c),*>($($a),*)
        }
    };
    (@call unsafe $f:ident ; $($c:ident),* ; $($a:ident),*) => {
        // SAFETY: called from a v3/v4 compilation, which runs only where `isa()` found AVX2.
        unsafe { $f::<$($c),*>($($a),*) }
    };
    (@call $f:ident ; $($c:ident),* ; $($a:ident),*) => {
        $f::<$($c),*>($($a),*)
    };
}
pub(crate) use multiversion;

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn the_level_in_use_is_one_the_cpu_has() {
        assert!(isa() <= detected());
    }
}
