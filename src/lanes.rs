//! Four `f32` lanes, so that a leaf's triangles are tested together and a
//! walk's per-axis state is stepped at once: SSE on x86-64 (every x86-64
//! CPU has it), an array elsewhere. On x86-64 also eight (AVX, [`F8`]),
//! for code compiled for CPUs that have it; [`Lanes`] is what code generic
//! over the width computes with. Every arithmetic operation is the IEEE
//! operation of each lane, so a lane computes bit for bit what the same
//! expression computes on scalars; [`F4::min`] is defined by its compare
//! (unlike `f32::min` where a lane is NaN or both are zeros).

use std::ops::{Add, BitAnd, BitOr, Div, Mul, Sub};

/// The lanes of [`F4`].
pub const LANES: usize = 4;

#[cfg(target_arch = "x86_64")]
mod imp {
    use std::arch::x86_64::*;

    /// Calls SSE intrinsics: SSE is part of every x86-64 CPU, the one
    /// requirement that makes them unsafe.
    macro_rules! sse {
        ($e:expr) => {
            // SAFETY: see above.
            unsafe { $e }
        };
    }

    macro_rules! cmp {
        ($($f:ident $intr:ident),*) => {$(
            #[inline(always)]
            pub fn $f(self, o: F4) -> M4 {
                M4(sse!($intr(self.0, o.0)))
            }
        )*};
    }

    #[derive(Clone, Copy)]
    pub struct F4(pub(super) __m128);

    /// A lane mask: all bits of a lane set or clear.
    #[derive(Clone, Copy)]
    pub struct M4(pub(super) __m128);

    impl F4 {
        #[inline(always)]
        pub fn new(a: [f32; 4]) -> F4 {
            // Lane by lane (`insertps`): the values usually come straight from
            // scattered loads, and a wide load of them from the stack would
            // wait for the narrow stores.
            F4(sse!(_mm_set_ps(a[3], a[2], a[1], a[0])))
        }

        #[inline(always)]
        pub fn splat(x: f32) -> F4 {
            F4(sse!(_mm_set1_ps(x)))
        }

        /// Four consecutive floats, in one (unaligned) load.
        #[inline(always)]
        pub fn load(a: &[f32; 4]) -> F4 {
            // SAFETY: `a` is four readable floats; `loadu` takes any alignment.
            F4(unsafe { _mm_loadu_ps(a.as_ptr()) })
        }

        /// The four rows' columns: lane `j` of column `c` is lane `c` of row `j`.
        #[inline(always)]
        pub fn transpose(r: [F4; 4]) -> [F4; 4] {
            let lo01 = sse!(_mm_unpacklo_ps(r[0].0, r[1].0));
            let lo23 = sse!(_mm_unpacklo_ps(r[2].0, r[3].0));
            let hi01 = sse!(_mm_unpackhi_ps(r[0].0, r[1].0));
            let hi23 = sse!(_mm_unpackhi_ps(r[2].0, r[3].0));
            [
                F4(sse!(_mm_movelh_ps(lo01, lo23))),
                F4(sse!(_mm_movehl_ps(lo23, lo01))),
                F4(sse!(_mm_movelh_ps(hi01, hi23))),
                F4(sse!(_mm_movehl_ps(hi23, hi01))),
            ]
        }

        #[inline(always)]
        pub fn to_array(self) -> [f32; 4] {
            // SAFETY: `__m128` is 16 bytes holding four `f32`s, lane 0 first.
            unsafe { std::mem::transmute::<__m128, [f32; 4]>(self.0) }
        }

        // As on scalars: the ordered compares are false where either lane
        // is NaN, and `ne` (unordered) is true there.
        cmp!(lt _mm_cmplt_ps, gt _mm_cmpgt_ps, le _mm_cmple_ps, ge _mm_cmpge_ps,
            eq _mm_cmpeq_ps, ne _mm_cmpneq_ps);

        /// Per lane `if self < o { self } else { o }` (`minps`).
        #[inline(always)]
        pub fn min(self, o: F4) -> F4 {
            F4(sse!(_mm_min_ps(self.0, o.0)))
        }

        /// Per lane `if m { a } else { b }`.
        #[inline(always)]
        pub fn select(m: M4, a: F4, b: F4) -> F4 {
            F4(sse!(_mm_or_ps(
                _mm_and_ps(m.0, a.0),
                _mm_andnot_ps(m.0, b.0)
            )))
        }

        /// Per lane rounded towards zero, for lanes below 2^31 in magnitude.
        #[inline(always)]
        pub fn trunc_small(self) -> F4 {
            F4(sse!(_mm_cvtepi32_ps(_mm_cvttps_epi32(self.0))))
        }

        /// [`Self::trunc_small`] as integers (`as i32` would add a range
        /// check per lane).
        #[inline(always)]
        pub fn to_i32_small(self) -> [i32; 4] {
            // SAFETY: `__m128i` is 16 bytes holding four `i32`s, lane 0 first.
            unsafe { std::mem::transmute::<__m128i, [i32; 4]>(_mm_cvttps_epi32(self.0)) }
        }
    }

    impl M4 {
        /// Lane `j` set is bit `j`.
        #[inline(always)]
        pub fn bits(self) -> u32 {
            sse!(_mm_movemask_ps(self.0)) as u32
        }

        /// Only lane `j` (< 4) set.
        #[inline(always)]
        pub fn lane(j: usize) -> M4 {
            const ONE: [[u32; 4]; 4] = [[!0, 0, 0, 0], [0, !0, 0, 0], [0, 0, !0, 0], [0, 0, 0, !0]];
            // SAFETY: `__m128` is 16 bytes, as is `[u32; 4]`, and any bits are valid.
            M4(unsafe { std::mem::transmute::<[u32; 4], __m128>(ONE[j]) })
        }

        /// `self & !o`.
        #[inline(always)]
        pub fn and_not(self, o: M4) -> M4 {
            M4(sse!(_mm_andnot_ps(o.0, self.0)))
        }
    }

    macro_rules! op {
        ($ty:ident, $tr:ident, $f:ident, $intr:ident) => {
            impl std::ops::$tr for $ty {
                type Output = $ty;
                #[inline(always)]
                fn $f(self, o: $ty) -> $ty {
                    $ty(sse!($intr(self.0, o.0)))
                }
            }
        };
    }
    op!(F4, Add, add, _mm_add_ps);
    op!(F4, Sub, sub, _mm_sub_ps);
    op!(F4, Mul, mul, _mm_mul_ps);
    op!(F4, Div, div, _mm_div_ps);

    impl std::ops::Neg for F4 {
        type Output = F4;
        /// Flips the sign bits (as scalar negation does).
        #[inline(always)]
        fn neg(self) -> F4 {
            F4(sse!(_mm_xor_ps(self.0, _mm_set1_ps(-0.0))))
        }
    }
    op!(M4, BitAnd, bitand, _mm_and_ps);
    op!(M4, BitOr, bitor, _mm_or_ps);

    /// Eight lanes (AVX). A value exists only where the CPU runs AVX2: its
    /// constructors are unsafe and every other operation starts from one.
    #[derive(Clone, Copy)]
    pub struct F8(__m256);

    /// A lane mask of [`F8`].
    #[derive(Clone, Copy)]
    pub struct M8(__m256);

    /// An AVX intrinsic inside [`F8::transposed`], whose caller vouches for
    /// AVX.
    macro_rules! unsafe_avx {
        ($e:expr) => {
            // SAFETY: see `F8::transposed`.
            unsafe { $e }
        };
    }

    /// Calls AVX intrinsics on values that prove the CPU has them.
    macro_rules! avx {
        ($e:expr) => {
            // SAFETY: an `F8` or `M8` exists only where the CPU runs AVX2.
            unsafe { $e }
        };
    }

    macro_rules! cmp8 {
        ($($f:ident $pred:ident),*) => {$(
            #[inline(always)]
            pub fn $f(self, o: F8) -> M8 {
                M8(avx!(_mm256_cmp_ps::<$pred>(self.0, o.0)))
            }
        )*};
    }

    impl F8 {
        /// The columns of eight rows of four floats: lane `j` of column `c`
        /// is element `c` of `rows[j]` (as [`F4::transpose`] for four).
        ///
        /// # Safety
        /// The CPU must run AVX2.
        #[inline(always)]
        pub unsafe fn transposed(rows: [&[f32; 4]; 8]) -> [F8; 4] {
            // SAFETY (this and the unsafe blocks below): each row is four
            // readable floats, `loadu` takes any alignment, and the caller
            // vouches for AVX. Register `j` holds rows `j` and `j + 4`.
            let r = unsafe {
                [
                    _mm256_loadu2_m128(rows[4].as_ptr(), rows[0].as_ptr()),
                    _mm256_loadu2_m128(rows[5].as_ptr(), rows[1].as_ptr()),
                    _mm256_loadu2_m128(rows[6].as_ptr(), rows[2].as_ptr()),
                    _mm256_loadu2_m128(rows[7].as_ptr(), rows[3].as_ptr()),
                ]
            };
            // Within each 128-bit half, as `F4::transpose` (`movelh` and
            // `movehl` as shuffles).
            let lo01 = unsafe_avx!(_mm256_unpacklo_ps(r[0], r[1]));
            let lo23 = unsafe_avx!(_mm256_unpacklo_ps(r[2], r[3]));
            let hi01 = unsafe_avx!(_mm256_unpackhi_ps(r[0], r[1]));
            let hi23 = unsafe_avx!(_mm256_unpackhi_ps(r[2], r[3]));
            [
                F8(unsafe_avx!(_mm256_shuffle_ps::<0x44>(lo01, lo23))),
                F8(unsafe_avx!(_mm256_shuffle_ps::<0xEE>(lo01, lo23))),
                F8(unsafe_avx!(_mm256_shuffle_ps::<0x44>(hi01, hi23))),
                F8(unsafe_avx!(_mm256_shuffle_ps::<0xEE>(hi01, hi23))),
            ]
        }

        /// Every lane `x`.
        ///
        /// # Safety
        /// The CPU must run AVX2.
        #[inline(always)]
        pub unsafe fn splat(x: f32) -> F8 {
            // SAFETY: the caller vouches for AVX2.
            F8(unsafe { _mm256_set1_ps(x) })
        }

        /// Every lane `x` (`self` only vouches for AVX).
        #[inline(always)]
        pub fn splat_as(self, x: f32) -> F8 {
            F8(avx!(_mm256_set1_ps(x)))
        }

        /// The lanes `a` (`self` only vouches for AVX).
        #[inline(always)]
        pub fn new_as(self, a: [f32; 8]) -> F8 {
            // SAFETY: `a` is eight readable floats; `loadu` takes any alignment.
            F8(avx!(_mm256_loadu_ps(a.as_ptr())))
        }

        #[inline(always)]
        pub fn to_array(self) -> [f32; 8] {
            // SAFETY: `__m256` is 32 bytes holding eight `f32`s, lane 0 first.
            unsafe { std::mem::transmute::<__m256, [f32; 8]>(self.0) }
        }

        /// Lane-wise minimum and maximum (`minps`, `maxps`: the second
        /// operand where either is NaN).
        #[inline(always)]
        pub fn min(self, o: F8) -> F8 {
            F8(avx!(_mm256_min_ps(self.0, o.0)))
        }

        #[inline(always)]
        pub fn max(self, o: F8) -> F8 {
            F8(avx!(_mm256_max_ps(self.0, o.0)))
        }

        #[inline(always)]
        pub fn floor(self) -> F8 {
            F8(avx!(_mm256_floor_ps(self.0)))
        }

        /// `a` where `m` is set, else `b`.
        #[inline(always)]
        pub fn select(m: M8, a: F8, b: F8) -> F8 {
            F8(avx!(_mm256_blendv_ps(b.0, a.0, m.0)))
        }

        /// The smallest lane (`minps`'s NaN rule).
        #[inline(always)]
        pub fn min_lane(self) -> f32 {
            self.reduce(|a, b| avx!(_mm_min_ps(a, b)))
        }

        /// The largest lane (`maxps`'s NaN rule).
        #[inline(always)]
        pub fn max_lane(self) -> f32 {
            self.reduce(|a, b| avx!(_mm_max_ps(a, b)))
        }

        /// The lanes folded by `f` in pairs: halves, then quarters, then
        /// the last two.
        #[inline(always)]
        fn reduce(self, f: impl Fn(__m128, __m128) -> __m128) -> f32 {
            let (lo, hi) = (
                avx!(_mm256_castps256_ps128(self.0)),
                avx!(_mm256_extractf128_ps::<1>(self.0)),
            );
            let x = f(lo, hi);
            let y = f(x, avx!(_mm_movehl_ps(x, x)));
            avx!(_mm_cvtss_f32(f(y, _mm_shuffle_ps::<1>(y, y))))
        }

        // The predicates of the SSE compares: ordered, and `ne` unordered
        // (quiet where SSE's `lt`, `le` signal: the same masks; only the
        // masked invalid-operation flag differs).
        cmp8!(lt _CMP_LT_OQ, gt _CMP_GT_OQ, le _CMP_LE_OQ, ge _CMP_GE_OQ,
            eq _CMP_EQ_OQ, ne _CMP_NEQ_UQ);
    }

    impl M8 {
        /// The lanes of bits `bits` (bit `j`: lane `j`).
        #[inline(always)]
        pub fn from_bits(like: F8, bits: u32) -> M8 {
            let _ = like;
            let powers = avx!(_mm256_setr_epi32(1, 2, 4, 8, 16, 32, 64, 128));
            let set = avx!(_mm256_and_si256(_mm256_set1_epi32(bits as i32), powers));
            M8(avx!(_mm256_castsi256_ps(_mm256_cmpeq_epi32(set, powers))))
        }

        /// Lane `j` set is bit `j`.
        #[inline(always)]
        pub fn bits(self) -> u32 {
            avx!(_mm256_movemask_ps(self.0)) as u32
        }

        /// `self & !o`.
        #[inline(always)]
        pub fn and_not(self, o: M8) -> M8 {
            M8(avx!(_mm256_andnot_ps(o.0, self.0)))
        }
    }

    macro_rules! op8 {
        ($ty:ident, $tr:ident, $f:ident, $intr:ident) => {
            impl std::ops::$tr for $ty {
                type Output = $ty;
                #[inline(always)]
                fn $f(self, o: $ty) -> $ty {
                    $ty(avx!($intr(self.0, o.0)))
                }
            }
        };
    }
    op8!(F8, Add, add, _mm256_add_ps);
    op8!(F8, Sub, sub, _mm256_sub_ps);
    op8!(F8, Mul, mul, _mm256_mul_ps);
    op8!(F8, Div, div, _mm256_div_ps);
    op8!(M8, BitAnd, bitand, _mm256_and_ps);
    op8!(M8, BitOr, bitor, _mm256_or_ps);
}

#[cfg(not(target_arch = "x86_64"))]
mod imp {
    #[derive(Clone, Copy)]
    pub struct F4(pub(super) [f32; 4]);

    /// A lane mask.
    #[derive(Clone, Copy)]
    pub struct M4(pub(super) [bool; 4]);

    macro_rules! cmp {
        ($($f:ident $op:tt),*) => {$(
            #[inline(always)]
            pub fn $f(self, o: F4) -> M4 {
                M4(std::array::from_fn(|j| self.0[j] $op o.0[j]))
            }
        )*};
    }

    impl F4 {
        #[inline(always)]
        pub fn new(a: [f32; 4]) -> F4 {
            F4(a)
        }

        #[inline(always)]
        pub fn splat(x: f32) -> F4 {
            F4([x; 4])
        }

        #[inline(always)]
        pub fn load(a: &[f32; 4]) -> F4 {
            F4(*a)
        }

        #[inline(always)]
        pub fn transpose(r: [F4; 4]) -> [F4; 4] {
            std::array::from_fn(|c| F4(std::array::from_fn(|j| r[j].0[c])))
        }

        #[inline(always)]
        pub fn to_array(self) -> [f32; 4] {
            self.0
        }

        cmp!(lt <, gt >, le <=, ge >=, eq ==, ne !=);

        #[inline(always)]
        pub fn min(self, o: F4) -> F4 {
            F4(std::array::from_fn(|j| {
                if self.0[j] < o.0[j] {
                    self.0[j]
                } else {
                    o.0[j]
                }
            }))
        }

        #[inline(always)]
        pub fn select(m: M4, a: F4, b: F4) -> F4 {
            F4(std::array::from_fn(
                |j| if m.0[j] { a.0[j] } else { b.0[j] },
            ))
        }

        /// As on x86-64, for lanes below 2^31 in magnitude.
        #[inline(always)]
        pub fn trunc_small(self) -> F4 {
            F4(self.0.map(|x| x as i32 as f32))
        }

        #[inline(always)]
        pub fn to_i32_small(self) -> [i32; 4] {
            self.0.map(|x| x as i32)
        }
    }

    impl M4 {
        /// Lane `j` set is bit `j`.
        #[inline(always)]
        pub fn bits(self) -> u32 {
            (0..4).map(|j| (self.0[j] as u32) << j).sum()
        }

        /// `self & !o`.
        #[inline(always)]
        pub fn and_not(self, o: M4) -> M4 {
            M4(std::array::from_fn(|j| self.0[j] & !o.0[j]))
        }

        /// Only lane `j` (< 4) set.
        #[inline(always)]
        pub fn lane(j: usize) -> M4 {
            assert!(j < 4, "one of four lanes");
            M4(std::array::from_fn(|k| k == j))
        }
    }

    macro_rules! op {
        ($ty:ident, $tr:ident, $f:ident, $op:tt) => {
            impl std::ops::$tr for $ty {
                type Output = $ty;
                #[inline(always)]
                fn $f(self, o: $ty) -> $ty {
                    $ty(std::array::from_fn(|j| self.0[j] $op o.0[j]))
                }
            }
        };
    }
    op!(F4, Add, add, +);
    op!(F4, Sub, sub, -);
    op!(F4, Mul, mul, *);
    op!(F4, Div, div, /);

    impl std::ops::Neg for F4 {
        type Output = F4;
        #[inline(always)]
        fn neg(self) -> F4 {
            F4(self.0.map(|x| -x))
        }
    }
    op!(M4, BitAnd, bitand, &);
    op!(M4, BitOr, bitor, |);
}

pub use imp::{F4, M4};
#[cfg(target_arch = "x86_64")]
pub use imp::{F8, M8};

/// Lets `F4 op f32` read as it does on scalars.
macro_rules! scalar_op {
    ($tr:ident, $f:ident) => {
        impl $tr<f32> for F4 {
            type Output = F4;
            #[inline(always)]
            fn $f(self, o: f32) -> F4 {
                self.$f(F4::splat(o))
            }
        }
        impl $tr<F4> for f32 {
            type Output = F4;
            #[inline(always)]
            fn $f(self, o: F4) -> F4 {
                F4::splat(self).$f(o)
            }
        }
    };
}
scalar_op!(Add, add);
scalar_op!(Sub, sub);
scalar_op!(Mul, mul);
scalar_op!(Div, div);

/// Lanes that code generic over the width computes with ([`F4`], and
/// [`F8`] where AVX2 runs). Constructors take a value of the same kind,
/// which vouches for its instructions.
pub trait Lanes:
    Copy + Add<Output = Self> + Sub<Output = Self> + Mul<Output = Self> + Div<Output = Self>
{
    type Mask: Mask;
    /// The lanes as floats, lane 0 first.
    type Array: Copy + std::ops::Index<usize, Output = f32> + std::ops::IndexMut<usize>;
    fn splat_as(self, x: f32) -> Self;
    fn new_as(self, a: Self::Array) -> Self;
    fn to_array(self) -> Self::Array;
    fn lt(self, o: Self) -> Self::Mask;
    fn gt(self, o: Self) -> Self::Mask;
    fn le(self, o: Self) -> Self::Mask;
    fn ge(self, o: Self) -> Self::Mask;
    fn eq(self, o: Self) -> Self::Mask;
    fn ne(self, o: Self) -> Self::Mask;
}

/// A lane mask of [`Lanes`].
pub trait Mask: Copy + BitAnd<Output = Self> + BitOr<Output = Self> {
    /// Lane `j` set is bit `j`.
    fn bits(self) -> u32;
    /// `self & !o`.
    fn and_not(self, o: Self) -> Self;
}

/// Implements [`Lanes`] and [`Mask`] by the types' own methods.
macro_rules! lanes {
    ($f:ident, $m:ident, $n:literal) => {
        impl Lanes for $f {
            type Mask = $m;
            type Array = [f32; $n];
            #[inline(always)]
            fn splat_as(self, x: f32) -> $f {
                $f::splat_as(self, x)
            }
            #[inline(always)]
            fn new_as(self, a: [f32; $n]) -> $f {
                $f::new_as(self, a)
            }
            #[inline(always)]
            fn to_array(self) -> [f32; $n] {
                $f::to_array(self)
            }
            lanes!(@cmp $f, $m; lt gt le ge eq ne);
        }
        impl Mask for $m {
            #[inline(always)]
            fn bits(self) -> u32 {
                $m::bits(self)
            }
            #[inline(always)]
            fn and_not(self, o: $m) -> $m {
                $m::and_not(self, o)
            }
        }
    };
    (@cmp $f:ident, $m:ident; $($c:ident)*) => {$(
        #[inline(always)]
        fn $c(self, o: $f) -> $m {
            $f::$c(self, o)
        }
    )*};
}
lanes!(F4, M4, 4);
#[cfg(target_arch = "x86_64")]
lanes!(F8, M8, 8);

impl F4 {
    /// [`F4::splat`], as [`Lanes`] spells it.
    #[inline(always)]
    pub fn splat_as(self, x: f32) -> F4 {
        F4::splat(x)
    }

    /// [`F4::new`], as [`Lanes`] spells it.
    #[inline(always)]
    pub fn new_as(self, a: [f32; 4]) -> F4 {
        F4::new(a)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lanes_are_scalar_operations() {
        let x = [1.5f32, -0.0, f32::NAN, 3.0e-39, 0.1, -7.25, f32::INFINITY];
        let y = [0.1f32, 0.0, 1.0, -7.25, 0.1, 1.5, f32::NAN];
        let bits = |x: [f32; 4]| x.map(f32::to_bits);
        // Every window of four, so that each pair of values meets in each lane.
        for (i, k) in (0..x.len()).flat_map(|i| (0..y.len()).map(move |k| (i, k))) {
            let a: [f32; 4] = std::array::from_fn(|j| x[(i + j) % x.len()]);
            let b: [f32; 4] = std::array::from_fn(|j| y[(k + 3 * j) % y.len()]);
            let (fa, fb) = (F4::new(a), F4::new(b));
            for (got, want) in [
                ((fa + fb).to_array(), std::array::from_fn(|j| a[j] + b[j])),
                ((fa - fb).to_array(), std::array::from_fn(|j| a[j] - b[j])),
                ((fa * fb).to_array(), std::array::from_fn(|j| a[j] * b[j])),
                ((fa / fb).to_array(), std::array::from_fn(|j| a[j] / b[j])),
                ((fa * 2.5).to_array(), std::array::from_fn(|j| a[j] * 2.5)),
                ((2.5 - fa).to_array(), std::array::from_fn(|j| 2.5 - a[j])),
                ((-fa).to_array(), a.map(|x| -x)),
                (
                    fa.min(fb).to_array(),
                    std::array::from_fn(|j| if a[j] < b[j] { a[j] } else { b[j] }),
                ),
                (
                    F4::select(fa.lt(fb), fa, fb).to_array(),
                    std::array::from_fn(|j| if a[j] < b[j] { a[j] } else { b[j] }),
                ),
            ] {
                assert_eq!(bits(got), bits(want), "{a:?} {b:?}");
            }
            let mask =
                |f: fn(f32, f32) -> bool| (0..4).map(|j| (f(a[j], b[j]) as u32) << j).sum::<u32>();
            assert_eq!(fa.lt(fb).bits(), mask(|x, y| x < y));
            assert_eq!(fa.gt(fb).bits(), mask(|x, y| x > y));
            assert_eq!(fa.le(fb).bits(), mask(|x, y| x <= y));
            assert_eq!(fa.ge(fb).bits(), mask(|x, y| x >= y));
            assert_eq!(fa.eq(fb).bits(), mask(|x, y| x == y));
            assert_eq!(fa.ne(fb).bits(), mask(|x, y| x != y));
            assert_eq!((fa.lt(fb) | fa.eq(fb)).bits(), mask(|x, y| x <= y));
            assert_eq!((fa.le(fb) & fa.ge(fb)).bits(), mask(|x, y| x == y));
            assert_eq!(
                fa.ne(fb).and_not(fa.lt(fb)).bits(),
                mask(|x, y| x != y && !(x < y))
            );
            assert_eq!(M4::lane(i % 4).bits(), 1 << (i % 4));
        }
    }

    #[test]
    fn truncation_is_towards_zero() {
        let x = [2.75f32, -2.75, 15.0, 0.49];
        assert_eq!(F4::new(x).trunc_small().to_array(), [2.0, -2.0, 15.0, 0.0]);
        assert_eq!(F4::new(x).to_i32_small(), [2, -2, 15, 0]);
    }

    #[test]
    fn loads_and_transposes() {
        let a: [f32; 16] = std::array::from_fn(|i| i as f32);
        let rows: [F4; 4] =
            std::array::from_fn(|j| F4::load(a[4 * j..4 * j + 4].try_into().unwrap()));
        for (c, col) in F4::transpose(rows).into_iter().enumerate() {
            assert_eq!(col.to_array(), std::array::from_fn(|j| a[4 * j + c]));
        }
    }

    /// Whether the eight-lane tests can run here (else says they are skipped).
    #[cfg(target_arch = "x86_64")]
    fn avx2_here() -> bool {
        let yes = std::arch::is_x86_feature_detected!("avx2");
        if !yes {
            crate::test_skipped("eight-lane tests: no AVX2 here");
        }
        yes
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn eight_lanes_load_and_transpose() {
        if !avx2_here() {
            return;
        }
        let a: [f32; 32] = std::array::from_fn(|i| i as f32);
        let rows = std::array::from_fn(|j| a[4 * j..4 * j + 4].try_into().unwrap());
        // SAFETY: the CPU runs AVX2.
        let cols = unsafe { F8::transposed(rows) };
        for (c, col) in cols.into_iter().enumerate() {
            assert_eq!(col.to_array(), std::array::from_fn(|j| a[4 * j + c]));
            let m = col.lt(col.splat_as(16.0)).bits();
            assert_eq!(
                m,
                (0..8)
                    .map(|j| ((a[4 * j + c] < 16.0) as u32) << j)
                    .sum::<u32>()
            );
        }
    }

    /// The packet walk's eight-lane operations against scalar code.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn eight_lanes_reduce_select_and_round() {
        if !avx2_here() {
            return;
        }
        // SAFETY: the CPU runs AVX2.
        let z = unsafe { F8::splat(0.0) };
        let x = [2.5f32, -0.5, 7.0, -3.25, 0.0, 15.99, -16.0, 1.0];
        let y = [1.0f32, -1.0, 8.0, -3.0, -0.0, 16.0, -15.5, 0.5];
        let (fx, fy) = (z.new_as(x), z.new_as(y));
        let each = |f: fn(f32, f32) -> f32| -> [f32; 8] { std::array::from_fn(|j| f(x[j], y[j])) };
        assert_eq!(
            fx.min(fy).to_array(),
            each(|a, b| if a < b { a } else { b })
        );
        assert_eq!(
            fx.max(fy).to_array(),
            each(|a, b| if a > b { a } else { b })
        );
        assert_eq!(fx.floor().to_array(), x.map(f32::floor));
        assert_eq!(fx.min_lane(), -16.0);
        assert_eq!(fx.max_lane(), 15.99);
        for bits in [0u32, 1, 0x80, 0x5a, 0xff] {
            assert_eq!(M8::from_bits(z, bits).bits(), bits);
            let picked: [f32; 8] =
                std::array::from_fn(|j| if bits >> j & 1 != 0 { x[j] } else { y[j] });
            assert_eq!(
                F8::select(M8::from_bits(z, bits), fx, fy).to_array(),
                picked
            );
        }
    }
}
