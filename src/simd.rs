//! [`simd_dispatch!`], which compiles a kernel three times — for the baseline x86-64 target,
//! for AVX2 + FMA and for AVX-512 — and picks the widest the CPU has at run time. All versions
//! run the same operations in the same order (the kernels are elementwise across lanes, and no
//! fused multiply-add is introduced implicitly), so results do not depend on the CPU.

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
                if $crate::simd::has_avx512() {
                    // SAFETY: the CPU supports the features `avx512` is compiled for.
                    return unsafe { avx512::<$($guse)*>($($arg),*) };
                }
                if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
                    // SAFETY: the CPU supports the features `avx2` is compiled for.
                    return unsafe { avx2::<$($guse)*>($($arg),*) };
                }
            }
            imp::<$($guse)*>($($arg),*)
        }
    };
}
pub(crate) use simd_dispatch;

/// Whether the CPU has the AVX-512 subsets the widest kernels are compiled for.
#[cfg(target_arch = "x86_64")]
pub fn has_avx512() -> bool {
    std::is_x86_feature_detected!("avx512f")
        && std::is_x86_feature_detected!("avx512bw")
        && std::is_x86_feature_detected!("avx512dq")
        && std::is_x86_feature_detected!("avx512vl")
        && std::is_x86_feature_detected!("fma")
}
