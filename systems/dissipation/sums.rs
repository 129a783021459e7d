//! The pair sums of a dissipation model (`Q_i^V` and the heating of each particle), in vector lanes, with or without walls and with optional per-pair weights.

use super::*;
use crate::dim::{Dim, Vector};
use crate::kernel::{Kernel, KernelEval};
use crate::neighbours::NeighbourList;
use crate::simd::{Lanes, ParticleLoop, map4};

/// Scratch of the dissipation systems.
#[derive(Default)]
pub struct DissipationScratch<D: Dim> {
    pub(super) vel: Vec<(D::Vector, f64)>,
    pub(super) wall_u: Vec<D::Vector>,
    pub(super) out: Vec<(D::Vector, f64)>,
}

/// How the pair sums treat wall neighbours.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum WallPairs {
    /// The scene has no walls.
    None,
    /// Walls show `vel[j]` (their no-slip velocity); `wall_u[j]` is their own velocity.
    NoSlip,
    /// Wall neighbours are skipped.
    FreeSlip,
}

/// A weight `w_ij` on each pair of a dissipation sum: `1` for the plain models, the
/// [`FourthMomentCorrection`] when present. Must be symmetric (`w_ij = w_ji`) and `>= 0` so
/// that momentum is conserved and every pair dissipates.
pub trait PairWeights<D: Dim>: Sync {
    /// The weight of pair `(i, j)` at separation `r_ij` (m), `r2 = |r_ij|^2`; `wall` when `j`
    /// is a wall particle.
    fn weight(&self, i: usize, j: usize, wall: bool, rij: D::Vector, r2: f64) -> f64;

    /// [`weight`](Self::weight) of four pairs `(i, j[k])` in lanes (default: lane by lane).
    #[inline(always)]
    fn weight4<L: Lanes>(
        &self,
        i: usize,
        j: [usize; 4],
        wall: [bool; 4],
        rij: [D::Vector; 4],
        r2: L,
    ) -> L {
        let r2 = r2.to_array();
        L::from_array(map4([0, 1, 2, 3], |k| {
            self.weight(i, j[k], wall[k], rij[k], r2[k])
        }))
    }
}

/// Every pair weighs 1 (the models as the paper writes them).
#[derive(Copy, Clone, Debug, Default)]
pub struct Unweighted;

impl<D: Dim> PairWeights<D> for Unweighted {
    #[inline(always)]
    fn weight(&self, _: usize, _: usize, _: bool, _: D::Vector, _: f64) -> f64 {
        1.0
    }
    #[inline(always)]
    fn weight4<L: Lanes>(
        &self,
        _: usize,
        _: [usize; 4],
        _: [bool; 4],
        _: [D::Vector; 4],
        _: L,
    ) -> L {
        L::splat(1.0)
    }
}

impl<D: Dim, const NQ: usize> PairWeights<D> for fourth_moment::CorrectionRows<'_, NQ> {
    #[inline(always)]
    fn weight(&self, i: usize, j: usize, wall: bool, rij: D::Vector, r2: f64) -> f64 {
        fourth_moment::CorrectionRows::weight(self, i, (!wall).then_some(j), rij, r2)
    }
}

/// `Q_i^V` (N) and the heating share (W) of every particle in cell order. `vel[j] = (u_j,
/// V_j)`; with walls, `vel` holds a wall's no-slip velocity and `wall_u` its own velocity.
pub fn dissipation_sums<D: Dim, K: Kernel, M: DissipationModel>(
    list: &NeighbourList<D>,
    h: f64,
    model: M,
    vel: &[(D::Vector, f64)],
    walls: WallPairs,
    wall_u: &[D::Vector],
    out: &mut Vec<(D::Vector, f64)>,
) {
    weighted_dissipation_sums::<D, K, M, _>(list, h, model, &Unweighted, vel, walls, wall_u, out)
}

/// [`dissipation_sums`] with every pair weighted by `weights`.
#[allow(clippy::too_many_arguments)]
pub fn weighted_dissipation_sums<D: Dim, K: Kernel, M: DissipationModel, W: PairWeights<D>>(
    list: &NeighbourList<D>,
    h: f64,
    model: M,
    weights: &W,
    vel: &[(D::Vector, f64)],
    walls: WallPairs,
    wall_u: &[D::Vector],
    out: &mut Vec<(D::Vector, f64)>,
) {
    // One monomorphised loop per case, so a scene without walls pays nothing for them.
    match walls {
        WallPairs::None => sums::<D, K, M, W, 0>(list, h, model, weights, vel, wall_u, out),
        WallPairs::NoSlip => sums::<D, K, M, W, 1>(list, h, model, weights, vel, wall_u, out),
        WallPairs::FreeSlip => sums::<D, K, M, W, 2>(list, h, model, weights, vel, wall_u, out),
    }
}

pub(super) fn sums<D: Dim, K: Kernel, M: DissipationModel, W: PairWeights<D>, const WALLS: u8>(
    list: &NeighbourList<D>,
    h: f64,
    model: M,
    weights: &W,
    vel: &[(D::Vector, f64)],
    wall_u: &[D::Vector],
    out: &mut Vec<(D::Vector, f64)>,
) {
    list.par_compute_lanes(
        out,
        &DissipationSums::<D, K, M, W, WALLS> {
            list,
            kern: KernelEval::new(h),
            model,
            weights,
            vel,
            wall_u,
        },
    );
}

pub(super) struct DissipationSums<'a, D: Dim, K: Kernel, M, W, const WALLS: u8> {
    pub(super) list: &'a NeighbourList<D>,
    pub(super) kern: KernelEval<D, K>,
    pub(super) model: M,
    pub(super) weights: &'a W,
    pub(super) vel: &'a [(D::Vector, f64)],
    pub(super) wall_u: &'a [D::Vector],
}

/// The lane accumulators of one particle's dissipation sum: `Q` by axis, the heating, the
/// wall-frame heating.
pub(super) type DissipationAcc<L> = ([L; 3], L, L);

impl<D: Dim, K: Kernel, M: DissipationModel, W: PairWeights<D>, const WALLS: u8>
    DissipationSums<'_, D, K, M, W, WALLS>
{
    /// Adds four pairs `(i, j[k])` to `acc`, given `F(r_ij)` in `f` (the caller computed it,
    /// so that a fused pass computes it once for all its terms).
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    pub(super) fn add4<L: Lanes>(
        &self,
        i: usize,
        ui: D::Vector,
        acc: &mut DissipationAcc<L>,
        j: [usize; 4],
        rij: [D::Vector; 4],
        r2: L,
        f: L,
    ) {
        let Self {
            list,
            model,
            weights,
            vel,
            wall_u,
            ..
        } = *self;
        let lanes = |v: [D::Vector; 4]| {
            let c = |k: usize| L::from_array(map4(v, |v| if k < D::N { v.get(k) } else { 0.0 }));
            [c(0), c(1), c(2)]
        };
        let ones = |m: [bool; 4]| L::from_array(map4(m, |m| if m { 1.0 } else { 0.0 }));
        let zero = L::splat(0.0);
        let wall = map4(j, |j| WALLS != 0 && list.wall[j]);
        let mut f = f;
        if WALLS == 2 {
            // Free slip: wall pairs add nothing.
            f = f * ones(map4(wall, |w| !w));
        }
        // `x * 1` folds away for the paper's unweighted pairs.
        let f = f * weights.weight4(i, j, wall, rij, r2);
        let vj = L::from_array(map4(j, |j| vel[j].1));
        let uij = lanes(map4(j, |j| ui - vel[j].0));
        let q = model.pair4::<D::Vector, L>(uij, lanes(rij), r2);
        let s = f * vj;
        let mut heat = zero;
        let mut wall_heat = zero;
        let uw = if WALLS == 1 {
            lanes(map4(j, |j| ui - wall_u[j]))
        } else {
            [zero; 3]
        };
        for k in 0..D::N {
            let qk = q[k] * s;
            acc.0[k] = acc.0[k] + qk;
            heat = heat + uij[k] * qk;
            if WALLS == 1 {
                wall_heat = wall_heat + uw[k] * qk;
            }
        }
        if WALLS == 1 {
            // The whole pair's dissipation, in the wall's frame, heats the fluid.
            acc.1 = acc.1 - heat * ones(map4(wall, |w| !w));
            acc.2 = acc.2 - wall_heat * ones(wall);
        } else {
            acc.1 = acc.1 - heat;
        }
    }

    /// `(Q_i^V, heating share)` from the accumulators of particle `i` of volume `vi`.
    #[inline(always)]
    pub(super) fn total<L: Lanes>(acc: &DissipationAcc<L>, vi: f64) -> (D::Vector, f64) {
        let mut q = D::Vector::ZERO;
        for k in 0..D::N {
            q.set(k, acc.0[k].sum());
        }
        (q * vi, (0.5 * acc.1.sum() + acc.2.sum()) * vi)
    }
}

impl<D: Dim, K: Kernel, M: DissipationModel, W: PairWeights<D>, const WALLS: u8> ParticleLoop
    for DissipationSums<'_, D, K, M, W, WALLS>
{
    type Out = (D::Vector, f64);
    // In 2D, filling the lanes (two components, a division and a square root per pair) costs
    // more than they save: the portable lanes are 15-20% faster there (`bench --neighbours`),
    // the AVX2 ones 30% faster in 3D.
    const WIDE: bool = D::N == 3;
    #[inline(always)]
    fn particle<L: Lanes>(&self, i: usize) -> (D::Vector, f64) {
        let (list, kern) = (self.list, self.kern);
        if WALLS != 0 && list.wall[i] {
            return (D::Vector::ZERO, 0.0);
        }
        let (ui, vi) = self.vel[i];
        let zero = L::splat(0.0);
        // (Q, heat, wall heat) in lanes, four pairs at a time in list order.
        let mut acc = ([zero; 3], zero, zero);
        list.for_each_neighbour_x4(i, kern.radius_sq(), &mut acc, |acc, j, rij, r2: L| {
            self.add4(i, ui, acc, j, rij, r2, kern.f4(r2.sqrt()));
        });
        Self::total(&acc, vi)
    }
}
