//! Four `f64` lanes for the pair loops, with one result on every machine.
//!
//! A pair loop is written once over a [`Lanes`] type and runs four neighbours at a time: on
//! x86-64 with AVX2 (detected at run time) in one 256-bit register per quantity, elsewhere in
//! [`Portable`] arrays. Every lane operation is one correctly rounded IEEE operation (add,
//! sub, mul, div, sqrt, compare), never a fused multiply-add, and both types group the
//! neighbours into lanes the same way, so the two paths give the same results bit for bit:
//! a run does not depend on the machine's vector unit, nor on the number of threads.
//!
//! [`NeighbourList::par_compute_lanes`](crate::neighbours::NeighbourList::par_compute_lanes)
//! runs a [`ParticleLoop`] over every particle on the widest path the machine has;
//! [`set_portable`] forces the portable path (benchmarks compare the two in one process).

use std::ops::{Add, Div, Mul, Sub};
use std::sync::atomic::{AtomicU8, Ordering};

/// Four `f64` lanes: what a pair loop computes four neighbours at a time.
///
/// Implemented by [`Portable`] and, on x86-64, by the AVX2 type the dispatch of
/// [`NeighbourList::par_compute_lanes`](crate::neighbours::NeighbourList::par_compute_lanes)
/// selects; a loop is generic over it and never names either.
pub trait Lanes:
    Copy
    + Send
    + Sync
    + 'static
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
{
    /// Every lane `x`.
    fn splat(x: f64) -> Self;
    /// Lane `k` is `a[k]`.
    fn from_array(a: [f64; 4]) -> Self;
    /// The lanes as an array.
    fn to_array(self) -> [f64; 4];
    /// The first four values of `s` (panics if it has fewer).
    fn load(s: &[f64]) -> Self;
    /// Bit `k` set where lane `k` of `self` is `< bound` (ordered: false for NaN).
    fn lt_mask(self, bound: Self) -> u32;
    /// Lane-wise square root.
    fn sqrt(self) -> Self;
    /// Lane-wise `if self < bound { a } else { b }`.
    fn lt_select(self, bound: Self, a: Self, b: Self) -> Self;
    /// The lanes added as `(l0 + l1) + (l2 + l3)`: the one order every path uses.
    #[inline(always)]
    fn sum(self) -> f64 {
        let l = self.to_array();
        (l[0] + l[1]) + (l[2] + l[3])
    }
}

/// `[f(a[0]), f(a[1]), f(a[2]), f(a[3])]`, always inlined (`array::map` may not be, which
/// would put a call in the middle of a lanes loop).
#[inline(always)]
pub fn map4<T: Copy, U>(a: [T; 4], mut f: impl FnMut(T) -> U) -> [U; 4] {
    [f(a[0]), f(a[1]), f(a[2]), f(a[3])]
}

/// Four lanes as a plain array: the path of every machine without AVX2.
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct Portable(pub [f64; 4]);

macro_rules! portable_op {
    ($tr:ident, $f:ident, $op:tt) => {
        impl $tr for Portable {
            type Output = Self;
            #[inline(always)]
            fn $f(self, o: Self) -> Self {
                let (a, b) = (self.0, o.0);
                Portable([a[0] $op b[0], a[1] $op b[1], a[2] $op b[2], a[3] $op b[3]])
            }
        }
    };
}
portable_op!(Add, add, +);
portable_op!(Sub, sub, -);
portable_op!(Mul, mul, *);
portable_op!(Div, div, /);

impl Lanes for Portable {
    #[inline(always)]
    fn splat(x: f64) -> Self {
        Portable([x; 4])
    }
    #[inline(always)]
    fn from_array(a: [f64; 4]) -> Self {
        Portable(a)
    }
    #[inline(always)]
    fn to_array(self) -> [f64; 4] {
        self.0
    }
    #[inline(always)]
    fn load(s: &[f64]) -> Self {
        Portable([s[0], s[1], s[2], s[3]])
    }
    #[inline(always)]
    fn lt_mask(self, bound: Self) -> u32 {
        let mut m = 0;
        for k in 0..4 {
            m |= ((self.0[k] < bound.0[k]) as u32) << k;
        }
        m
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        Portable(map4(self.0, f64::sqrt))
    }
    #[inline(always)]
    fn lt_select(self, bound: Self, a: Self, b: Self) -> Self {
        Portable(map4([0, 1, 2, 3], |k| {
            if self.0[k] < bound.0[k] {
                a.0[k]
            } else {
                b.0[k]
            }
        }))
    }
}

#[cfg(target_arch = "x86_64")]
pub(crate) mod x86 {
    //! The AVX2 lanes. A value of [`Avx`] exists only inside the functions that
    //! [`super::avx2`] allowed, so its intrinsics never run on a machine without AVX.
    use super::Lanes;
    use std::arch::x86_64::*;
    use std::ops::{Add, Div, Mul, Sub};

    /// Four lanes in one AVX register.
    #[derive(Copy, Clone, Debug)]
    pub struct Avx(__m256d);

    macro_rules! avx_op {
        ($tr:ident, $f:ident, $intr:ident) => {
            impl $tr for Avx {
                type Output = Self;
                #[inline(always)]
                fn $f(self, o: Self) -> Self {
                    // SAFETY: `Avx` values are made only on the AVX2 path (module docs).
                    Avx(unsafe { $intr(self.0, o.0) })
                }
            }
        };
    }
    avx_op!(Add, add, _mm256_add_pd);
    avx_op!(Sub, sub, _mm256_sub_pd);
    avx_op!(Mul, mul, _mm256_mul_pd);
    avx_op!(Div, div, _mm256_div_pd);

    impl Lanes for Avx {
        #[inline(always)]
        fn splat(x: f64) -> Self {
            // SAFETY: as above.
            Avx(unsafe { _mm256_set1_pd(x) })
        }
        #[inline(always)]
        fn from_array(a: [f64; 4]) -> Self {
            // SAFETY: as above. Built from registers (not stored and reloaded, which would
            // stall on store forwarding).
            Avx(unsafe { _mm256_setr_pd(a[0], a[1], a[2], a[3]) })
        }
        #[inline(always)]
        fn to_array(self) -> [f64; 4] {
            let mut a = [0.0; 4];
            // SAFETY: as above; the store writes the four values of `a`.
            unsafe { _mm256_storeu_pd(a.as_mut_ptr(), self.0) };
            a
        }
        #[inline(always)]
        fn load(s: &[f64]) -> Self {
            assert!(s.len() >= 4);
            // SAFETY: as above; `s` holds at least four values.
            Avx(unsafe { _mm256_loadu_pd(s.as_ptr()) })
        }
        #[inline(always)]
        fn lt_mask(self, bound: Self) -> u32 {
            // SAFETY: as above.
            unsafe { _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_LT_OQ>(self.0, bound.0)) as u32 }
        }
        #[inline(always)]
        fn sqrt(self) -> Self {
            // SAFETY: as above.
            Avx(unsafe { _mm256_sqrt_pd(self.0) })
        }
        #[inline(always)]
        fn lt_select(self, bound: Self, a: Self, b: Self) -> Self {
            // SAFETY: as above. Ordered, non-signalling `<`: false for NaN, as `f64 <`.
            unsafe {
                let m = _mm256_cmp_pd::<_CMP_LT_OQ>(self.0, bound.0);
                Avx(_mm256_blendv_pd(b.0, a.0, m))
            }
        }
    }
}

/// A computation per particle over the neighbour list, written once for any [`Lanes`]:
/// [`NeighbourList::par_compute_lanes`](crate::neighbours::NeighbourList::par_compute_lanes)
/// calls `particle::<L>(i)` for every particle on the path the machine has. Mark the
/// implementation `#[inline(always)]` so that it is compiled for that path.
pub trait ParticleLoop: Sync {
    /// The value per particle.
    type Out: Send + Copy + Default;
    /// Whether the AVX2 lanes pay for this loop (default `true`); a loop whose lanes cost
    /// more to fill than they save sets it `false` and runs on the portable lanes, with the
    /// same result.
    const WIDE: bool = true;
    /// The value of the particle at dense index `i`.
    fn particle<L: Lanes>(&self, i: usize) -> Self::Out;
}

/// A pair pass over a half list ([`NeighbourList::rebuild_half`](crate::neighbours::NeighbourList::rebuild_half)),
/// written once for any [`Lanes`]:
/// [`NeighbourList::par_scatter_lanes`](crate::neighbours::NeighbourList::par_scatter_lanes)
/// calls `particle::<L>(i, out)` for every particle, which adds each stored pair's term to
/// `i` and to `j` through `out`. Mark the implementation `#[inline(always)]`.
pub trait ScatterLoop: Sync {
    /// The value per particle, summed over its pairs (starts at `Out::default()`).
    type Out: Send + Copy + Default;
    /// As [`ParticleLoop::WIDE`].
    const WIDE: bool = true;
    /// Adds the terms of `i`'s stored pairs to `i` and to its neighbours.
    fn particle<L: Lanes>(&self, i: usize, out: &mut Scatter<'_, Self::Out>);
}

/// `p.particle(i, out)` for `i` in `range`, on the portable lanes.
#[inline(never)]
pub(crate) fn portable_scatter<P: ScatterLoop>(
    p: &P,
    range: std::ops::Range<usize>,
    out: &mut Scatter<'_, P::Out>,
) {
    for i in range {
        p.particle::<Portable>(i, out);
    }
}

/// `p.particle(i, out)` for `i` in `range`, on the AVX2 lanes.
///
/// # Safety
/// The CPU must support AVX2 ([`avx2`] returned `true`).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn avx2_scatter<P: ScatterLoop>(
    p: &P,
    range: std::ops::Range<usize>,
    out: &mut Scatter<'_, P::Out>,
) {
    for i in range {
        p.particle::<x86::Avx>(i, out);
    }
}

const UNKNOWN: u8 = 0;
const WIDE: u8 = 1;
const NARROW: u8 = 2;
static PATH: AtomicU8 = AtomicU8::new(UNKNOWN);

/// Held by whoever changes [`PATH`] for a while ([`with_path`]), so that two callers (two
/// tests of one binary) cannot switch it under each other's runs.
static PATH_OWNER: std::sync::Mutex<()> = std::sync::Mutex::new(());

thread_local! {
    /// Whether this thread holds [`PATH_OWNER`] (a nested call does not wait for itself).
    static OWNS_PATH: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Waits for [`PATH_OWNER`] unless this thread holds it already.
fn own_path() -> Option<std::sync::MutexGuard<'static, ()>> {
    (!OWNS_PATH.get()).then(|| {
        PATH_OWNER
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    })
}

/// Forces the portable path (`true`) or goes back to the widest the machine has (`false`).
/// Results are the same either way; benchmarks use it to time both in one process. The
/// environment variable `ECSPH_SIMD=portable` does the same for a whole run. It waits while
/// a [`with_path`] elsewhere holds the path.
pub fn set_portable(portable: bool) {
    let _owner = own_path();
    PATH.store(if portable { NARROW } else { detect() }, Ordering::Relaxed);
}

/// `f()` on the portable lanes (`portable`) or on the widest the machine has, the previous
/// path restored afterwards (also when `f` panics). One caller at a time holds the path: a
/// second `with_path` (or [`set_portable`]) on another thread waits until `f` returns, so
/// that a test comparing the two paths compares what it says. A nested call on the same
/// thread does not wait; `f` must not call either from another thread (a rayon worker of
/// its own would wait for `f`).
///
/// ```
/// let (narrow, wide) = (
///     ecsph::simd::with_path(true, ecsph::simd::avx2),
///     ecsph::simd::with_path(false, ecsph::simd::avx2),
/// );
/// assert!(!narrow);
/// assert_eq!(wide, ecsph::simd::avx2_available());
/// ```
pub fn with_path<R>(portable: bool, f: impl FnOnce() -> R) -> R {
    struct Restore {
        path: u8,
        owned: bool,
    }
    impl Drop for Restore {
        fn drop(&mut self) {
            PATH.store(self.path, Ordering::Relaxed);
            OWNS_PATH.set(self.owned);
        }
    }
    let _owner = own_path();
    let _restore = Restore {
        path: PATH.load(Ordering::Relaxed),
        owned: OWNS_PATH.get(),
    };
    OWNS_PATH.set(true);
    PATH.store(if portable { NARROW } else { detect() }, Ordering::Relaxed);
    f()
}

/// Whether the widest path of this machine is AVX2 (`ECSPH_SIMD=portable` aside): where it
/// is not, the two paths of [`with_path`] are the same and a comparison of them is empty.
pub fn avx2_available() -> bool {
    detect() == WIDE
}

fn detect() -> u8 {
    if std::env::var("ECSPH_SIMD").is_ok_and(|v| v == "portable") {
        return NARROW;
    }
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        return WIDE;
    }
    NARROW
}

/// Whether the pair loops run on AVX2 lanes (else on [`Portable`] ones).
#[inline]
pub fn avx2() -> bool {
    match PATH.load(Ordering::Relaxed) {
        UNKNOWN => {
            let p = detect();
            PATH.store(p, Ordering::Relaxed);
            p == WIDE
        }
        p => p == WIDE,
    }
}

/// `out[k] = p.particle(start + k)` on the portable lanes.
#[inline(never)]
pub(crate) fn portable_block<P: ParticleLoop>(p: &P, start: usize, out: &mut [P::Out]) {
    for (k, o) in out.iter_mut().enumerate() {
        *o = p.particle::<Portable>(start + k);
    }
}

/// `out[k] = p.particle(start + k)` on the AVX2 lanes.
///
/// # Safety
/// The CPU must support AVX2 ([`avx2`] returned `true`).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn avx2_block<P: ParticleLoop>(p: &P, start: usize, out: &mut [P::Out]) {
    for (k, o) in out.iter_mut().enumerate() {
        *o = p.particle::<x86::Avx>(start + k);
    }
}

/// An output shared by parallel tasks that write disjoint elements of it: a scatter pass's
/// chunks (disjoint windows) or the build's permutations (each element once).
#[derive(Clone, Copy)]
pub(crate) struct SyncPtr<T>(pub(crate) *mut T);
// SAFETY: it is dereferenced only where the writers' elements are disjoint: inside the window
// of a chunk (`Scatter::update`, `par_scatter_lanes`), or at the distinct slots of a
// permutation (`rebuild_with_walls`).
unsafe impl<T: Send> Send for SyncPtr<T> {}
unsafe impl<T: Send> Sync for SyncPtr<T> {}

impl<T> SyncPtr<T> {
    /// The pointer to element `i` (taking `self` whole, so that closures capture the
    /// `Sync` wrapper and not the raw pointer).
    #[inline(always)]
    pub(crate) fn at(self, i: usize) -> *mut T {
        self.0.wrapping_add(i)
    }
}

/// Write access of one chunk of a scatter pass: the chunk's particles and those of the next
/// chunk (mod `K`), where its half-list pairs land.
pub struct Scatter<'a, T> {
    pub(crate) ptr: SyncPtr<T>,
    pub(crate) n: usize,
    pub(crate) start: usize,
    pub(crate) span: usize,
    pub(crate) _out: std::marker::PhantomData<&'a mut [T]>,
}

impl<T> Scatter<'_, T> {
    /// `f(&mut out[j])`.
    ///
    /// # Panics
    /// If `j` lies outside this chunk's window (see [`NeighbourList::par_scatter_lanes`](crate::neighbours::NeighbourList::par_scatter_lanes)).
    #[inline(always)]
    pub fn update(&mut self, j: usize, f: impl FnOnce(&mut T)) {
        let off = if j >= self.start {
            j - self.start
        } else {
            j + self.n - self.start
        };
        assert!(
            j < self.n && off < self.span,
            "scatter to {j} outside the chunk window"
        );
        // SAFETY: `j < n` is in bounds of the output, and inside this chunk's window, which no
        // chunk running at the same time shares; `&mut self` keeps the reference unique.
        f(unsafe { &mut *self.ptr.0.add(j) })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every lane operation of the AVX2 type equals the portable one bit for bit, on values
    /// that cover the rounding cases (subnormals, signed zeros, large ratios).
    #[test]
    #[cfg(target_arch = "x86_64")]
    fn avx_lanes_equal_portable_lanes() {
        if !std::arch::is_x86_feature_detected!("avx2") {
            return;
        }
        #[target_feature(enable = "avx2")]
        fn check(a: [f64; 4], b: [f64; 4]) {
            let (pa, pb) = (Portable(a), Portable(b));
            let (xa, xb) = (x86::Avx::from_array(a), x86::Avx::from_array(b));
            let bits = |v: [f64; 4]| v.map(f64::to_bits);
            assert_eq!(bits((pa + pb).0), bits((xa + xb).to_array()));
            assert_eq!(bits((pa - pb).0), bits((xa - xb).to_array()));
            assert_eq!(bits((pa * pb).0), bits((xa * xb).to_array()));
            assert_eq!(bits((pa / pb).0), bits((xa / xb).to_array()));
            assert_eq!(bits(pa.sqrt().0), bits(xa.sqrt().to_array()));
            assert_eq!(
                bits(pa.lt_select(pb, pa, pb).0),
                bits(xa.lt_select(xb, xa, xb).to_array())
            );
            assert_eq!(pa.sum().to_bits(), xa.sum().to_bits());
            assert_eq!(pa.lt_mask(pb), xa.lt_mask(xb));
            assert_eq!(
                bits(Portable::load(&a).0),
                bits(x86::Avx::load(&a).to_array())
            );
        }
        let mut rng = crate::testing::SplitMix64::new(7);
        for _ in 0..1000 {
            let mut v = || {
                let e = (rng.uniform() * 80.0 - 40.0).exp2();
                [1.0, -1.0, 1e-310, -0.0].map(|s| s * e * (1.0 + rng.uniform()))
            };
            let (a, b) = (v(), v());
            // SAFETY: AVX2 checked above.
            unsafe { check(a, b) };
        }
    }
}
