//! Four `f32` lanes, so that a leaf's triangles are tested together and a
//! walk's per-axis state is stepped at once: SSE on x86-64 (every x86-64
//! CPU has it), an array elsewhere. Every arithmetic operation is the IEEE
//! operation of each lane, so a lane computes bit for bit what the same
//! expression computes on scalars; [`F4::min`] is defined by its compare
//! (unlike `f32::min` where a lane is NaN or both are zeros).

use std::ops::{Add, Div, Mul, Sub};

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
}
