//! The density pass taken apart: gathers, scatter and arithmetic, per data layout.

use super::*;

/// The MCG pair pass weighted by `correction`'s rows of `NQ`, timed by `best_of` (ns per particle).
pub(crate) fn weighted_pass<D: Dim, const NQ: usize>(
    list: &NeighbourList<D>,
    h: f64,
    correction: &FourthMomentCorrection<D>,
    vel: &[(D::Vector, f64)],
    out: &mut Vec<(D::Vector, f64)>,
    best_of: &dyn Fn(&mut dyn FnMut()) -> f64,
) -> f64 {
    use ecsph::kernel::WendlandC2;
    use ecsph::systems::dissipation::{WallPairs, weighted_dissipation_sums};
    let rows = correction.rows::<NQ>();
    let model = MonaghanClearyGingold::new(MU);
    best_of(&mut || {
        weighted_dissipation_sums::<D, WendlandC2, MonaghanClearyGingold, _>(
            list,
            h,
            model,
            &rows,
            vel,
            WallPairs::None,
            &[],
            out,
        )
    })
}

/// Where the density pass's time per pair goes, the smallest pair pass of the step
/// (`--layout`, on `threads` threads, the machine's widest lanes, best of 40, ns per particle). On the
/// full list: the pass as it is (`j`'s position loaded through the list's index, a gather),
/// the same sums over `j`'s positions copied beforehand into one array in list order
/// (contiguous loads: what a layout with `j`'s data packed per pair would give), and over the
/// squared distances copied the same way (the square root, the kernel and the sum alone). On
/// the half list the same three, each with and without the scatter of the pair's term to `j`.
/// Also the copy itself (a gather of every stored pair's position), which a packed layout
/// would pay once per step, since the positions change every step.
pub(crate) fn pair_layout<D: Dim>(n: usize, h_over_dx: f64, threads: usize) {
    use ecsph::kernel::WendlandC2;
    use ecsph::simd::{Lanes, ParticleLoop, ScatterLoop};
    use ecsph::systems::density::{half_kernel_sums, kernel_sums};
    let (pts, _) = particles::<D>(n);
    let ids: Vec<u64> = (0..pts.len() as u64).collect();
    let domain = Domain::<D>::periodic(D::Vector::ZERO, D::Vector::splat(1.0));
    let radius = 2.0 * h_over_dx / n as f64;
    let h = h_over_dx / n as f64;
    let count = pts.len() as f64;
    let best_of = |f: &mut dyn FnMut()| best_of_40(count, f);
    let kern = KernelEval::<D, WendlandC2>::new(h);

    /// `j`'s position as `i` sees it (minimum image applied) and `r_ij^2`, per stored pair in
    /// list order; `gathered`: `positions[j]` per stored pair (the copy a packed layout makes).
    fn pack<D: Dim>(list: &NeighbourList<D>, pj: &mut Vec<D::Vector>, r2: &mut Vec<f64>) {
        pj.clear();
        r2.clear();
        for i in 0..list.len() {
            let pi = list.positions[i];
            for &j in list.of(i) {
                let rij = list.separation(i, j as usize);
                pj.push(pi - rij);
                r2.push(rij.length_squared());
            }
        }
    }
    fn gather<D: Dim>(list: &NeighbourList<D>, out: &mut Vec<D::Vector>) {
        out.clear();
        for i in 0..list.len() {
            out.extend(list.of(i).iter().map(|&j| list.positions[j as usize]));
        }
    }

    /// Sums over packed positions (`R2 = false`) or packed squared distances (`R2 = true`).
    struct Packed<'a, D: Dim, const R2: bool> {
        list: &'a NeighbourList<D>,
        pj: &'a [D::Vector],
        r2: &'a [f64],
        kern: KernelEval<D, WendlandC2>,
    }
    impl<D: Dim, const R2: bool> Clone for Packed<'_, D, R2> {
        fn clone(&self) -> Self {
            *self
        }
    }
    impl<D: Dim, const R2: bool> Copy for Packed<'_, D, R2> {}
    impl<D: Dim, const R2: bool> Packed<'_, D, R2> {
        /// `f(j, r_ij^2)` four pairs at a time over `i`'s stored pairs, read contiguously
        /// (padded as `NeighbourList::for_each_neighbour_x4` pads).
        #[inline(always)]
        fn lanes<L: Lanes>(&self, i: usize, mut f: impl FnMut([usize; 4], L)) {
            let s = self.list.offsets[i] as usize;
            let pi = self.list.positions[i];
            let r2_of = |p: usize| {
                if R2 {
                    self.r2[p]
                } else {
                    (pi - self.pj[p]).length_squared()
                }
            };
            for (c, js) in self.list.of(i).chunks(4).enumerate() {
                let p = s + 4 * c;
                let mut j = [i; 4];
                let mut r2 = [self.kern.radius_sq(); 4];
                if let [a, b, c, d] = *js {
                    j = [a as usize, b as usize, c as usize, d as usize];
                    r2 = [r2_of(p), r2_of(p + 1), r2_of(p + 2), r2_of(p + 3)];
                } else {
                    for (k, &n) in js.iter().enumerate() {
                        j[k] = n as usize;
                        r2[k] = r2_of(p + k);
                    }
                }
                f(j, L::from_array(r2));
            }
        }
    }
    impl<D: Dim, const R2: bool> ParticleLoop for Packed<'_, D, R2> {
        type Out = f64;
        #[inline(always)]
        fn particle<L: Lanes>(&self, i: usize) -> f64 {
            let mut sum = L::splat(0.0);
            self.lanes::<L>(i, |_, r2| sum = sum + self.kern.w4(r2.sqrt()));
            self.kern.w0() + sum.sum()
        }
    }
    /// The half list's pass over packed data, `scatter`: with the term added to `j` too.
    struct HalfPacked<'a, D: Dim, const R2: bool> {
        packed: Packed<'a, D, R2>,
        scatter: bool,
    }
    impl<D: Dim, const R2: bool> ScatterLoop for HalfPacked<'_, D, R2> {
        type Out = f64;
        #[inline(always)]
        fn particle<L: Lanes>(&self, i: usize, out: &mut ecsph::neighbours::Scatter<'_, f64>) {
            let kern = self.packed.kern;
            let mut sum = L::splat(0.0);
            self.packed.lanes::<L>(i, |j, r2| {
                let w = kern.w4(r2.sqrt());
                sum = sum + w;
                if self.scatter {
                    let w = w.to_array();
                    for k in 0..4 {
                        if j[k] != i {
                            out.update(j[k], |o| *o += w[k]);
                        }
                    }
                }
            });
            out.update(i, |o| *o += kern.w0() + sum.sum());
        }
    }
    /// The half list's pass as it is, without the scatter to `j`.
    struct HalfGather<'a, D: Dim> {
        list: &'a NeighbourList<D>,
        kern: KernelEval<D, WendlandC2>,
    }
    impl<D: Dim> ScatterLoop for HalfGather<'_, D> {
        type Out = f64;
        #[inline(always)]
        fn particle<L: Lanes>(&self, i: usize, out: &mut ecsph::neighbours::Scatter<'_, f64>) {
            let kern = self.kern;
            let mut sum = L::splat(0.0);
            self.list
                .for_each_neighbour_x4(i, kern.radius_sq(), &mut sum, |sum, _, _, r2: L| {
                    *sum = *sum + kern.w4(r2.sqrt());
                });
            out.update(i, |o| *o += kern.w0() + sum.sum());
        }
    }

    /// Four pairs' inputs to the fused pass, lane by lane as its vector registers take them:
    /// `r_ij` and `u_ij` by axis, `r_ij^2`, `p_j V_j^2`, `V_j`.
    #[derive(Clone, Copy, Default)]
    struct PairQuad {
        r: [[f64; 4]; 3],
        u: [[f64; 4]; 3],
        r2: [f64; 4],
        pv2: [f64; 4],
        v: [f64; 4],
    }
    /// Quads of pairs kept: 1024 x 4 pairs x 72 B = 288 KiB, in this core's L2 cache.
    const QUADS: usize = 1024;
    /// The fused pass's arithmetic alone (full list): every term of
    /// `pressure_dissipation_sums` (the kernel gradient, II.19's pressure term, MCG's `Q_ij`,
    /// the heating, the sums) over `i`'s pair count in groups of four as there, each group's
    /// inputs loaded straight into lanes from [`PairQuad`]s cycled through the cache, so that
    /// nothing is gathered or transposed.
    struct FusedArithmetic<'a, D: Dim> {
        list: &'a NeighbourList<D>,
        kern: KernelEval<D, WendlandC2>,
        model: MonaghanClearyGingold,
        quads: &'a [PairQuad],
        pv2: &'a [f64],
        volume: &'a [f64],
    }
    impl<D: Dim> ParticleLoop for FusedArithmetic<'_, D> {
        type Out = (D::Vector, (D::Vector, f64));
        #[inline(always)]
        fn particle<L: Lanes>(&self, i: usize) -> Self::Out {
            let (s, e) = (
                self.list.offsets[i] as usize,
                self.list.offsets[i + 1] as usize,
            );
            let (kern, zero) = (self.kern, L::splat(0.0));
            let (pi, vi) = (L::splat(self.pv2[i]), self.volume[i]);
            let (mut acc_p, mut acc_q, mut heat) = ([zero; 3], [zero; 3], zero);
            for (g, _) in (s..e).step_by(4).enumerate() {
                let quad = &self.quads[(i + g) % QUADS];
                let r = [
                    L::load(&quad.r[0]),
                    L::load(&quad.r[1]),
                    L::load(&quad.r[2]),
                ];
                let u = [
                    L::load(&quad.u[0]),
                    L::load(&quad.u[1]),
                    L::load(&quad.u[2]),
                ];
                let r2 = L::load(&quad.r2);
                let f = kern.f4(r2.sqrt());
                let sp = (L::load(&quad.pv2) + pi) * f;
                let q = self.model.pair4::<D::Vector, L>(u, r, r2);
                let sq = f * L::load(&quad.v);
                let mut h = zero;
                for k in 0..D::N {
                    acc_p[k] = acc_p[k] + r[k] * sp;
                    let qk = q[k] * sq;
                    acc_q[k] = acc_q[k] + qk;
                    h = h + u[k] * qk;
                }
                heat = heat - h;
            }
            let (mut p, mut q) = (D::Vector::ZERO, D::Vector::ZERO);
            for k in 0..D::N {
                p.set(k, acc_p[k].sum());
                q.set(k, acc_q[k].sum());
            }
            (p, (q * vi, 0.5 * heat.sum() * vi))
        }
    }

    let mut sums = Vec::new();
    let (mut pj, mut r2, mut copy) = (Vec::new(), Vec::new(), Vec::new());
    let mut full = NeighbourList::<D>::default();
    full.rebuild(&pts, &ids, &domain, radius);
    let mut half = NeighbourList::<D>::default();
    half.rebuild_half(&pts, &ids, &domain, radius);
    let mut rows = Vec::new();
    for (name, list) in [("full", &full), ("half", &half)] {
        let pairs = list.pair_count() as f64 / count;
        pack(list, &mut pj, &mut r2);
        let copy_ns = best_of(&mut || gather(list, &mut copy));
        // The fused pass and its arithmetic alone (full list only).
        let (mut fused, mut fused_arithmetic) = (f64::NAN, f64::NAN);
        let positions = Packed::<D, false> {
            list,
            pj: &pj,
            r2: &[],
            kern,
        };
        let distances = Packed::<D, true> {
            list,
            pj: &[],
            r2: &r2,
            kern,
        };
        let (as_is, no_scatter, positions, positions_no_scatter, distances, distances_no_scatter) =
            if list.is_half() {
                let as_is = best_of(&mut || half_kernel_sums::<D, WendlandC2>(list, h, &mut sums));
                let g = HalfGather { list, kern };
                let no_scatter = best_of(&mut || list.par_scatter_lanes(&mut sums, &g));
                let mut half_pass = |packed, scatter| {
                    let p = HalfPacked { packed, scatter };
                    best_of(&mut || list.par_scatter_lanes(&mut sums, &p))
                };
                let (a, b) = (half_pass(positions, true), half_pass(positions, false));
                let mut half_pass = |packed, scatter| {
                    let p = HalfPacked { packed, scatter };
                    best_of(&mut || list.par_scatter_lanes(&mut sums, &p))
                };
                let (c, d) = (half_pass(distances, true), half_pass(distances, false));
                (as_is, no_scatter, a, b, c, d)
            } else {
                let as_is = best_of(&mut || kernel_sums::<D, WendlandC2>(list, h, &mut sums));
                let a = best_of(&mut || list.par_compute_lanes(&mut sums, &positions));
                let c = best_of(&mut || list.par_compute_lanes(&mut sums, &distances));
                // The fused pass as it is and its arithmetic alone, on this list.
                let (_, vel) = particles::<D>(n);
                let volume: Vec<f64> = sums.iter().map(|s| 1.0 / s).collect();
                let pv2: Vec<f64> = sums.iter().map(|s| 1e3 / (s * s)).collect();
                let vel: Vec<(D::Vector, f64)> = (0..list.len())
                    .map(|d| (vel[list.ids[d] as usize], volume[d]))
                    .collect();
                let model = MonaghanClearyGingold::new(MU);
                let mut both = Vec::new();
                fused = best_of(&mut || {
                    ecsph::systems::dissipation::fused::pressure_dissipation_sums::<
                        D,
                        WendlandC2,
                        MonaghanClearyGingold,
                        _,
                    >(
                        list,
                        h,
                        model,
                        &ecsph::systems::dissipation::Unweighted,
                        &pv2,
                        &vel,
                        ecsph::systems::dissipation::WallPairs::None,
                        &[],
                        &mut both,
                    )
                });
                // The list's first pairs, four by four (the tail of each particle's
                // neighbours padded with `r^2 = R^2`, where the kernel is zero, as there).
                let mut quads = Vec::with_capacity(QUADS);
                'fill: for i in 0..list.len() {
                    let js = list.of(i);
                    for group in js.chunks(4) {
                        let mut quad = PairQuad {
                            r2: [kern.radius_sq(); 4],
                            ..PairQuad::default()
                        };
                        for (k, &j) in group.iter().enumerate() {
                            let j = j as usize;
                            let (rij, uij) = (list.separation(i, j), vel[i].0 - vel[j].0);
                            quad.r2[k] = rij.length_squared();
                            quad.pv2[k] = pv2[j];
                            quad.v[k] = volume[j];
                            for a in 0..D::N {
                                quad.r[a][k] = rij.get(a);
                                quad.u[a][k] = uij.get(a);
                            }
                        }
                        quads.push(quad);
                        if quads.len() == QUADS {
                            break 'fill;
                        }
                    }
                }
                assert_eq!(
                    quads.len(),
                    QUADS,
                    "a list of at least {QUADS} groups of pairs"
                );
                let arithmetic = FusedArithmetic {
                    list,
                    kern,
                    model,
                    quads: &quads,
                    pv2: &pv2,
                    volume: &volume,
                };
                fused_arithmetic = best_of(&mut || list.par_compute_lanes(&mut both, &arithmetic));
                (as_is, as_is, a, a, c, c)
            };
        let per_pair = |t: f64| t / pairs;
        // Particles at least `R` from every periodic face (no minimum image for their pairs).
        let interior = list.interior.iter().filter(|&&b| b).count() as f64 / count;
        println!(
            "{}D {} {name} list {threads} thread(s), {pairs:.1} stored pairs per particle, density pass ns per pair: as it is {:.2} (no scatter {:.2}); j's positions packed {:.2} (no scatter {:.2}); r^2 packed {:.2} (no scatter {:.2}); the packing copy {:.2}",
            D::N,
            pts.len(),
            per_pair(as_is),
            per_pair(no_scatter),
            per_pair(positions),
            per_pair(positions_no_scatter),
            per_pair(distances),
            per_pair(distances_no_scatter),
            per_pair(copy_ns),
        );
        // The fused pass and its arithmetic alone are measured on the full list.
        if !list.is_half() {
            println!(
                "{}D {} full list {threads} thread(s): the fused pressure + dissipation pass {:.2} ns per pair, its arithmetic alone {:.2}",
                D::N,
                pts.len(),
                per_pair(fused),
                per_pair(fused_arithmetic),
            );
        }
        rows.push(format!(
            "RESULT case=pair_layout dim={} n={} threads={threads} list={name} interior={interior:.3} pairs={pairs:.2} as_is_ns={as_is:.1} no_scatter_ns={no_scatter:.1} packed_positions_ns={positions:.1} packed_positions_no_scatter_ns={positions_no_scatter:.1} packed_r2_ns={distances:.1} packed_r2_no_scatter_ns={distances_no_scatter:.1} copy_ns={copy_ns:.1} fused_ns={fused:.1} fused_arithmetic_ns={fused_arithmetic:.1} simd={}",
            D::N,
            pts.len(),
            if ecsph::simd::avx2() { "avx2" } else { "portable" },
        ));
    }
    for r in rows {
        println!("{r}");
    }
}
