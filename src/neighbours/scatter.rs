use super::*;
use crate::dim::{Dim, Vector};
use crate::simd::SyncPtr;
use rayon::prelude::*;

/// A closure as a scalar [`ScatterLoop`](crate::simd::ScatterLoop) ([`NeighbourList::par_scatter`]).
pub(super) struct ScalarScatter<F, T>(F, std::marker::PhantomData<fn() -> T>);

impl<T: Send + Copy + Default, F: Fn(usize, &mut Scatter<'_, T>) + Sync> crate::simd::ScatterLoop
    for ScalarScatter<F, T>
{
    type Out = T;
    const WIDE: bool = false;
    #[inline(always)]
    fn particle<L: crate::simd::Lanes>(&self, i: usize, out: &mut Scatter<'_, T>) {
        (self.0)(i, out)
    }
}

impl<D: Dim> NeighbourList<D> {
    /// `out[i] = f(i)` for every particle `i` in cell order, in parallel; the one shape of
    /// every pair loop. Each value depends on `i` alone, so the result is the same for any
    /// number of threads; `out`'s allocation is reused.
    #[inline]
    pub fn par_compute<T: Send + Copy + Default>(
        &self,
        out: &mut Vec<T>,
        f: impl Fn(usize) -> T + Sync,
    ) {
        self.full_list_only();
        out.clear();
        out.resize(self.len(), T::default());
        out.par_iter_mut()
            .enumerate()
            .with_min_len(256)
            .for_each(|(i, o)| *o = f(i));
    }

    /// `out[i] = p.particle(i)` for every particle `i` in cell order, in parallel, on the
    /// widest [`Lanes`](crate::simd::Lanes) this machine has (AVX2 or the portable arrays,
    /// the same values bit for bit). Fixed blocks of particles, each value depending on `i`
    /// alone: the result is the same for any number of threads.
    pub fn par_compute_lanes<P: crate::simd::ParticleLoop>(&self, out: &mut Vec<P::Out>, p: &P) {
        self.full_list_only();
        out.clear();
        out.resize(self.len(), P::Out::default());
        let wide = P::WIDE && crate::simd::avx2();
        out.par_chunks_mut(256).enumerate().for_each(|(b, chunk)| {
            #[cfg(target_arch = "x86_64")]
            if wide {
                // SAFETY: `avx2()` detected AVX2 on this CPU.
                unsafe { crate::simd::avx2_block(p, b * 256, chunk) };
                return;
            }
            let _ = wide;
            crate::simd::portable_block(p, b * 256, chunk);
        });
    }

    /// A pass that gathers over each particle's neighbours needs them all.
    #[inline]
    fn full_list_only(&self) {
        assert!(
            !self.half,
            "this pair pass reads full neighbour lists, and the list stores each pair once \
             (HalfPairLoops): write it as a ScatterLoop (par_scatter_lanes) or leave HalfPairLoops out"
        );
    }

    /// The fixed chunks of dense indices [`par_scatter_lanes`](Self::par_scatter_lanes) runs:
    /// `K = N / max(reach, 256)` (at least 1) of nearly equal length, each at least the
    /// half list's reach long, so that a pair of a particle of chunk `k` lands in chunk `k`
    /// or `k + 1` (mod `K`); from 4 up, `K` is rounded down to a multiple of 4 (longer
    /// chunks), so that each of the two phases has an even number of chunks (two threads
    /// share them evenly: with 6 chunks, 3 per phase, one thread did two and the other one)
    /// and no chunk is left to run alone after them. They depend on the list alone, never
    /// on the thread count.
    pub fn scatter_chunks(&self) -> usize {
        let k = self.len() / self.reach.max(SCATTER_CHUNK);
        if k >= 4 { k - k % 4 } else { k.max(1) }
    }

    /// Runs `p.particle(i, out)` for every particle `i` of a half list
    /// ([`rebuild_half`](Self::rebuild_half)), where the call adds the terms of `i`'s stored
    /// pairs to both particles through `out`; `out` starts at `T::default()` per particle.
    ///
    /// Each pair stored once, and yet the same result for any number of threads: the
    /// particles are cut into the fixed [`scatter_chunks`](Self::scatter_chunks); chunk `k`
    /// writes only to chunks `k` and `k + 1` (mod `K`), so the even chunks run in parallel,
    /// then the odd ones (then the last, when `K` is odd), and every element receives its
    /// terms in one order fixed by the list: by chunk phase, then by `i`. The sums differ
    /// from a full list's in round-off only (another summation order).
    ///
    /// # Panics
    /// If the list is not a half list, or `p` writes to a particle outside its chunk's
    /// window (a particle that is neither `i` nor one of `i`'s stored neighbours can be).
    pub fn par_scatter_lanes<P: crate::simd::ScatterLoop>(&self, out: &mut Vec<P::Out>, p: &P) {
        assert!(
            self.half || self.pair_count() == 0,
            "par_scatter_lanes needs a half list (NeighbourList::rebuild_half)"
        );
        let n = self.len();
        out.clear();
        out.resize(n, P::Out::default());
        let k = self.scatter_chunks();
        let bound = |c: usize| c * n / k;
        let base = SyncPtr(out.as_mut_ptr());
        let wide = P::WIDE && crate::simd::avx2();
        let run = |c: usize| {
            let (start, end) = (bound(c), bound(c + 1));
            let next = (c + 1) % k;
            let span = if k == 1 {
                n
            } else {
                (end - start) + (bound(next + 1) - bound(next))
            };
            let mut s = Scatter {
                ptr: base,
                n,
                start,
                span,
                _out: std::marker::PhantomData,
            };
            #[cfg(target_arch = "x86_64")]
            if wide {
                // SAFETY: `avx2()` detected AVX2 on this CPU.
                unsafe { crate::simd::avx2_scatter(p, start..end, &mut s) };
                return;
            }
            let _ = wide;
            crate::simd::portable_scatter(p, start..end, &mut s);
        };
        if k == 1 {
            run(0);
            return;
        }
        // Chunks of one phase have disjoint windows (`k` and `k + 1`): the even chunks
        // (without the last when `K` is odd, whose window wraps to chunk 0), the odd ones,
        // then that last one.
        (0..k / 2).into_par_iter().for_each(|m| run(2 * m));
        (0..k / 2).into_par_iter().for_each(|m| run(2 * m + 1));
        if !k.is_multiple_of(2) {
            run(k - 1);
        }
    }

    /// [`par_scatter_lanes`](Self::par_scatter_lanes) for a scalar pair loop written as a
    /// closure: `f(i, out)` adds the terms of `i`'s stored pairs to `i` and to each neighbour
    /// `j` through `out` ([`Scatter::update`]). The same chunks and phases, so the same
    /// result for any number of threads.
    ///
    /// # Panics
    /// As [`par_scatter_lanes`](Self::par_scatter_lanes).
    pub fn par_scatter<T: Send + Copy + Default>(
        &self,
        out: &mut Vec<T>,
        f: impl Fn(usize, &mut Scatter<'_, T>) + Sync,
    ) {
        self.par_scatter_lanes(out, &ScalarScatter(f, std::marker::PhantomData));
    }

    /// Calls `f(acc, j, r_ij, r_ij^2)` for the neighbours of `i` four at a time, in list
    /// order: lane `k` of a call holds neighbour `4c + k`, `r_ij = r_i - r_j` its
    /// minimum-image separation (m) and `r_ij^2` (m^2) in lanes. The last call of a
    /// particle whose count is not a multiple of 4 is padded with `j = i`, `r_ij = 0` and
    /// `r_ij^2 = pad`: a caller passes a `pad` beyond the kernel's support (any `r^2 >= R^2`),
    /// where its kernel lanes are zero and the padded lanes add nothing.
    #[inline(always)]
    pub fn for_each_neighbour_x4<L: crate::simd::Lanes, A>(
        &self,
        i: usize,
        pad: f64,
        acc: &mut A,
        mut f: impl FnMut(&mut A, [usize; 4], [D::Vector; 4], L),
    ) {
        let pi = self.positions[i];
        let neighbours = self.of(i);
        let interior = self.interior[i];
        let sep = |j: usize| {
            if interior {
                pi - self.positions[j]
            } else {
                self.domain.separation(pi, self.positions[j])
            }
        };
        // One call site of `f`, so that it is inlined into the lanes' code.
        for c in neighbours.chunks(4) {
            let mut j = [i; 4];
            let mut rij = [D::Vector::ZERO; 4];
            let mut r2 = [pad; 4];
            if let [a, b, c, d] = *c {
                j = [a as usize, b as usize, c as usize, d as usize];
                rij = [sep(j[0]), sep(j[1]), sep(j[2]), sep(j[3])];
                r2 = [
                    rij[0].length_squared(),
                    rij[1].length_squared(),
                    rij[2].length_squared(),
                    rij[3].length_squared(),
                ];
            } else {
                for (k, &n) in c.iter().enumerate() {
                    j[k] = n as usize;
                    rij[k] = sep(j[k]);
                    r2[k] = rij[k].length_squared();
                }
            }
            f(acc, j, rij, L::from_array(r2));
        }
    }

    /// Minimum-image separation `r_i - r_j` of dense indices `i`, `j` (m).
    #[inline(always)]
    pub fn separation(&self, i: usize, j: usize) -> D::Vector {
        self.domain.separation(self.positions[i], self.positions[j])
    }

    /// Calls `f(j, r_ij)` for every neighbour `j` of `i` in list order, with the
    /// minimum-image separation `r_ij = r_i - r_j` (m): the loop of every pair system. A
    /// particle away from the periodic faces skips the minimum-image test (same values).
    #[inline(always)]
    pub fn for_each_neighbour(&self, i: usize, mut f: impl FnMut(usize, D::Vector)) {
        let pi = self.positions[i];
        let neighbours = self.of(i);
        if self.interior[i] {
            for &j in neighbours {
                let j = j as usize;
                f(j, pi - self.positions[j]);
            }
        } else {
            for &j in neighbours {
                let j = j as usize;
                f(j, self.domain.separation(pi, self.positions[j]));
            }
        }
    }

    /// [`for_each_neighbour`](Self::for_each_neighbour) two neighbours at a time:
    /// `two(acc, j, r_ij, |r_ij|^2)` for consecutive pairs of the list, `one(acc, j, r_ij,
    /// |r_ij|^2)` for the last one of an odd count and for every neighbour of a particle near
    /// a periodic face; both add to the caller's accumulator `acc`. The squared
    /// distances of a pair are computed lane by lane with exactly the operations of
    /// `length_squared`, so the compiler can put the two in one vector register (and the
    /// callers their `sqrt` and kernel), while each value stays the same bit for bit; callers
    /// add the two lanes in list order, so sums are unchanged too.
    #[inline(always)]
    pub fn for_each_neighbour_pair<A>(
        &self,
        i: usize,
        acc: &mut A,
        mut two: impl FnMut(&mut A, [usize; 2], [D::Vector; 2], [f64; 2]),
        mut one: impl FnMut(&mut A, usize, D::Vector, f64),
    ) {
        let pi = self.positions[i];
        let neighbours = self.of(i);
        if !self.interior[i] {
            for &j in neighbours {
                let j = j as usize;
                let rij = self.domain.separation(pi, self.positions[j]);
                one(acc, j, rij, rij.length_squared());
            }
            return;
        }
        let pairs = neighbours.chunks_exact(2);
        let rest = pairs.remainder();
        for c in pairs {
            let j = [c[0] as usize, c[1] as usize];
            let rij = [pi - self.positions[j[0]], pi - self.positions[j[1]]];
            let mut r2 = [0.0f64; 2];
            for k in 0..D::N {
                let d = [rij[0].get(k), rij[1].get(k)];
                r2 = [r2[0] + d[0] * d[0], r2[1] + d[1] * d[1]];
            }
            two(acc, j, rij, r2);
        }
        if let [j] = rest {
            let j = *j as usize;
            let rij = pi - self.positions[j];
            one(acc, j, rij, rij.length_squared());
        }
    }
}
