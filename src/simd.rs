//! [`simd_dispatch!`], which compiles a kernel three times — for the baseline x86-64 target,
//! for AVX2 + FMA and for AVX-512 — and picks the widest the CPU has at run time ([`level`]).
//! All versions run the same operations in the same order (the kernels are elementwise across
//! lanes, and no fused multiply-add is introduced implicitly), so results do not depend on the
//! CPU. [`with_level`] forces one variant, so that a test can compare every variant the
//! machine has with the scalar one (`tests/simd_variants.rs`).

use crate::error::{Error, Result};
use std::sync::atomic::{AtomicU8, Ordering};
use std::sync::{Mutex, OnceLock};

/// A variant of the kernels.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Level {
    /// The baseline target (x86-64: SSE2).
    Scalar,
    /// AVX2 + FMA.
    Avx2,
    /// AVX-512 (F, BW, DQ, VL).
    Avx512,
}

/// The variant [`with_level`] forces (`Level as u8 + 1`), or 0.
static FORCED: AtomicU8 = AtomicU8::new(0);
/// Serialises [`with_level`] calls.
static FORCING: Mutex<()> = Mutex::new(());

/// The widest variant this CPU can run.
fn widest() -> Level {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            return if has_avx512() { Level::Avx512 } else { Level::Avx2 };
        }
    }
    Level::Scalar
}

/// The variants this CPU can run, narrowest first.
pub fn available() -> Vec<Level> {
    let widest = widest();
    [Level::Scalar, Level::Avx2, Level::Avx512].into_iter().filter(|&l| l <= widest).collect()
}

/// [`widest`], detected once: kernels dispatch per row of a map, too often to ask the CPU's
/// feature flags each time.
static DETECTED: OnceLock<Level> = OnceLock::new();

/// The variant the kernels run: the one [`with_level`] forces, else the widest available.
pub fn level() -> Level {
    match FORCED.load(Ordering::Relaxed) {
        1 => Level::Scalar,
        2 => Level::Avx2,
        3 => Level::Avx512,
        _ => *DETECTED.get_or_init(widest),
    }
}

/// Runs `f` with every kernel — on every thread, rayon's workers included — forced to `level`,
/// for tests and benchmarks; calls are serialised. An error when the CPU lacks `level`.
pub fn with_level<R>(level: Level, f: impl FnOnce() -> R) -> Result<R> {
    if !available().contains(&level) {
        return Err(Error::invalid("SIMD level", format!("this CPU cannot run the {level:?} kernels")));
    }
    /// Restores the default even when `f` panics.
    struct Reset;
    impl Drop for Reset {
        fn drop(&mut self) {
            FORCED.store(0, Ordering::Relaxed);
        }
    }
    let _serial = FORCING.lock().unwrap_or_else(|e| e.into_inner());
    FORCED.store(level as u8 + 1, Ordering::Relaxed);
    let _reset = Reset;
    Ok(f())
}

/// Defines `fn name(args) -> ret { body }` with AVX2 + FMA and AVX-512 variants chosen at run
/// time. A generic kernel is written `fn name[<generic parameters>][<their names>](args)`.
macro_rules! simd_dispatch {
    ($(#[$meta:meta])* $vis:vis fn $name:ident($($arg:ident : $ty:ty),* $(,)?) -> $ret:ty $body:block) => {
        $crate::simd::simd_dispatch! { $(#[$meta])* $vis fn $name[][]($($arg: $ty),*) -> $ret $body }
    };
    ($(#[$meta:meta])* $vis:vis fn $name:ident[$($gdef:tt)*][$($guse:tt)*]($($arg:ident : $ty:ty),* $(,)?) -> $ret:ty $body:block) => {
        $(#[$meta])*
        $vis fn $name<$($gdef)*>($($arg: $ty),*) -> $ret {
            #[inline(always)]
            fn imp<$($gdef)*>($($arg: $ty),*) -> $ret $body
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,avx2,fma")]
                fn avx512<$($gdef)*>($($arg: $ty),*) -> $ret {
                    imp::<$($guse)*>($($arg),*)
                }
                #[target_feature(enable = "avx2,fma")]
                fn avx2<$($gdef)*>($($arg: $ty),*) -> $ret {
                    imp::<$($guse)*>($($arg),*)
                }
                match $crate::simd::level() {
                    // SAFETY: `level` returns only variants the CPU supports (`available`).
                    $crate::simd::Level::Avx512 => return unsafe { avx512::<$($guse)*>($($arg),*) },
                    // SAFETY: as above.
                    $crate::simd::Level::Avx2 => return unsafe { avx2::<$($guse)*>($($arg),*) },
                    $crate::simd::Level::Scalar => {}
                }
            }
            imp::<$($guse)*>($($arg),*)
        }
    };
}
pub(crate) use simd_dispatch;

/// Whether the CPU has the AVX-512 subsets the widest kernels are compiled for.
#[cfg(target_arch = "x86_64")]
fn has_avx512() -> bool {
    std::is_x86_feature_detected!("avx512f")
        && std::is_x86_feature_detected!("avx512bw")
        && std::is_x86_feature_detected!("avx512dq")
        && std::is_x86_feature_detected!("avx512vl")
        && std::is_x86_feature_detected!("fma")
}
