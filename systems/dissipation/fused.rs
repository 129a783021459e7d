//! The pressure force (II.19) and a dissipation model (II.43, II.46, III.55) in one pair pass.
//!
//! Both sums run over the same pairs and both need `|r_ij|` and `F(r_ij)`, whose square root
//! (and the kernel's polynomial) dominate a pair's cost. [`pressure_and_dissipation::<D, M>`]
//! computes them once per pair and writes exactly what [`pressure_force`] followed by
//! [`dissipation::<D, M>`](super::dissipation) write, bit for bit: each sum keeps its own lane
//! accumulators in list order, and [`Force`] receives the pressure force first and `Q_i^V`
//! second, as in the separate passes (a test checks it).
//!
//! The fusion is an implementation, not a model: a scene with [`PressureForce`](crate::systems::pressure::PressureForce) and a
//! [`DissipationPlugin`](super::DissipationPlugin) (or [`FourthMomentCorrected`](super::FourthMomentCorrected))
//! gets it when its plugins are finished, and the run metadata says so (`fused_pair_loops`).
//! Replacing or removing either system (`Simulation::replace_system(pressure_force::<D>, ..)`)
//! puts the separate passes back first, so user code never needs to know. The one visible
//! difference: the pressure force enters [`Force`] in the Dissipation set instead of the
//! Pressure set, so a user system placed between the two that reads [`Force`] should ask for
//! the separate passes with [`SeparatePairLoops`].

use super::{
    DissipationAcc, DissipationModel, DissipationSums, FourthMomentCorrection, PairWeights,
    ViscousForceQuery, WallPairs, WallQuery, dissipation, gather_velocities, record_friction,
    wall_pairs, write_viscous_force,
};
use crate::components::{
    DenseIndex, Fluid, Force, Pressure, Velocity, ViscousHeating, Volume, Wall,
};
use crate::dim::{Dim, Vector};
use crate::error::SphResult;
use crate::kernel::{Kernel, KernelEval, SmoothingKernel};
use crate::neighbours::{NeighbourList, Scatter};
use crate::output::RunMetadata;
use crate::plugin::{PairLists, Scene, SphPlugin};
use crate::schedule::Slot;
use crate::simd::{Lanes, ParticleLoop, ScatterLoop, map4};
use crate::simulation::Simulation;
use crate::systems::gather;
use crate::systems::pressure::pressure_force;
use crate::systems::walls::WallBoundary;
use crate::systems::walls::work::WallWork;
use crate::with_kernel;
use bevy_ecs::prelude::*;

/// The run-metadata key that names the fused passes (`"no"` once they are separated again).
pub const METADATA_KEY: &str = "fused_pair_loops";

/// Opt-out of the fusion: the scene keeps [`pressure_force`] and the dissipation system as
/// two pair passes (the same results, about 15% slower per step: `examples/bench/`).
#[derive(Resource, Copy, Clone, Debug, Default)]
pub struct SeparatePairLoops;

impl<D: Dim> SphPlugin<D> for SeparatePairLoops {
    fn name(&self) -> &'static str {
        "separate_pair_loops"
    }
    fn pair_lists(&self, _scene: &Scene<'_, D>) -> PairLists {
        PairLists::FULL.because("the separate pressure and dissipation passes read full lists")
    }
    fn describe(&self, m: &mut RunMetadata) {
        m.set(METADATA_KEY, "no");
    }
    fn build(&self, sim: &mut Simulation<D>) -> SphResult<()> {
        sim.world_mut().insert_resource(SeparatePairLoops);
        Ok(())
    }
}

/// Fuses [`pressure_force`] and [`dissipation::<D, M>`](dissipation) into
/// [`pressure_and_dissipation::<D, M>`] when both are in the step and the scene did not ask for
/// [`SeparatePairLoops`]; the dissipation plugins call it from their
/// [`finish`](SphPlugin::finish).
pub fn fuse_pressure<D: Dim, M: DissipationModel>(sim: &mut Simulation<D>) -> SphResult<()> {
    if sim.world().contains_resource::<SeparatePairLoops>()
        || !sim.has_system(pressure_force::<D>)
        || !sim.has_system(dissipation::<D, M>)
    {
        return Ok(());
    }
    let model = sim.world().resource::<M>().name();
    fn restore<D: Dim, M: DissipationModel>(sim: &mut Simulation<D>, slots: &[Slot]) {
        sim.place(slots[0], pressure_force::<D>);
        sim.place(slots[1], dissipation::<D, M>);
    }
    let parts = [
        pressure_force::<D>.into_system_set().intern(),
        dissipation::<D, M>.into_system_set().intern(),
    ];
    sim.fuse_systems(
        &parts,
        pressure_and_dissipation::<D, M>,
        METADATA_KEY,
        &format!("pressure_force+{model}"),
        restore::<D, M>,
    )
}

/// The pair loop of the fused pass: the pressure sum of II.19 beside a dissipation sum.
struct PressureDissipationSums<'a, D: Dim, K: Kernel, M, W, const WALLS: u8> {
    dissipation: DissipationSums<'a, D, K, M, W, WALLS>,
    /// `p_j V_j^2` by dense index.
    pv2: &'a [f64],
}

impl<D: Dim, K: Kernel, M: DissipationModel, W: PairWeights<D>, const WALLS: u8> ParticleLoop
    for PressureDissipationSums<'_, D, K, M, W, WALLS>
{
    /// (pressure force, (`Q_i^V`, heating share)).
    type Out = (D::Vector, (D::Vector, f64));
    // AVX2 lanes where the CPU has them, in 2D too: on the AMD EPYC of BENCHMARKS.md's
    // round seven the 2D pass runs 1.2-1.4x faster on them (the division and square root
    // per pair no longer cost four times as much on four lanes as on one).
    const WIDE: bool = true;
    #[inline(always)]
    fn particle<L: Lanes>(&self, i: usize) -> Self::Out {
        let d = &self.dissipation;
        let (list, kern, pv2) = (d.list, d.kern, self.pv2);
        // A wall particle's forces are not used.
        if WALLS != 0 && list.wall[i] {
            return Default::default();
        }
        let (ui, vi) = d.vel[i];
        let pi = L::splat(pv2[i]);
        let zero = L::splat(0.0);
        let mut acc: ([L; 3], DissipationAcc<L>) = ([zero; 3], ([zero; 3], zero, zero));
        list.for_each_neighbour_x4(i, kern.radius_sq(), &mut acc, |acc, j, rij, r2: L| {
            let f = kern.f4(r2.sqrt());
            // II.19, as `pressure_force` sums it.
            let s = (L::from_array(map4(j, |j| pv2[j])) + pi) * f;
            for (k, a) in acc.0.iter_mut().enumerate().take(D::N) {
                *a = *a + L::from_array(map4(rij, |r| r.get(k))) * s;
            }
            d.add4(i, ui, &mut acc.1, j, rij, r2, f);
        });
        let mut p = D::Vector::ZERO;
        for (k, a) in acc.0.iter().enumerate().take(D::N) {
            p.set(k, a.sum());
        }
        (p, DissipationSums::<D, K, M, W, WALLS>::total(&acc.1, vi))
    }
}

/// The pressure force (N) and `(Q_i^V` (N), heating share (W)) of every particle in cell order,
/// in one pass: `pv2[j] = p_j V_j^2`, the rest as in
/// [`weighted_dissipation_sums`](super::weighted_dissipation_sums). Equal bit for bit to
/// [`pressure_sums`](crate::systems::pressure::pressure_sums) and the dissipation sums.
#[allow(clippy::too_many_arguments)]
pub fn pressure_dissipation_sums<D: Dim, K: Kernel, M: DissipationModel, W: PairWeights<D>>(
    list: &NeighbourList<D>,
    h: f64,
    model: M,
    weights: &W,
    pv2: &[f64],
    vel: &[(D::Vector, f64)],
    walls: WallPairs,
    wall_u: &[D::Vector],
    out: &mut Vec<(D::Vector, (D::Vector, f64))>,
) {
    fn run<D: Dim, K: Kernel, M: DissipationModel, W: PairWeights<D>, const WALLS: u8>(
        list: &NeighbourList<D>,
        dissipation: DissipationSums<'_, D, K, M, W, WALLS>,
        pv2: &[f64],
        out: &mut Vec<(D::Vector, (D::Vector, f64))>,
    ) {
        list.par_compute_lanes(out, &PressureDissipationSums { dissipation, pv2 });
    }
    macro_rules! sums {
        ($walls:literal) => {
            run::<D, K, M, W, $walls>(
                list,
                DissipationSums {
                    list,
                    kern: KernelEval::new(h),
                    model,
                    weights,
                    vel,
                    wall_u,
                },
                pv2,
                out,
            )
        };
    }
    match walls {
        WallPairs::None => sums!(0),
        WallPairs::NoSlip => sums!(1),
        WallPairs::FreeSlip => sums!(2),
    }
}

/// [`pressure_dissipation_sums`] over a half list ([`NeighbourList::rebuild_half`]) for a
/// scene without walls and with the paper's unweighted pairs: each pair's `|r_ij|`, `F(r_ij)`
/// and model term computed once and added to both particles with the signs of the pair
/// (`-` for the antisymmetric forces, `+` for the shared heating) by
/// [`NeighbourList::par_scatter_lanes`]. The same sums to round-off (another summation
/// order), the same bits for any thread count; the pair forces are antisymmetric to the
/// last bit, so the total momentum they add is zero to the round-off of the sum alone.
pub fn half_pressure_dissipation_sums<D: Dim, K: Kernel, M: DissipationModel>(
    list: &NeighbourList<D>,
    h: f64,
    model: M,
    pv2: &[f64],
    vel: &[(D::Vector, f64)],
    out: &mut Vec<(D::Vector, (D::Vector, f64))>,
) {
    list.par_scatter_lanes(
        out,
        &HalfPressureDissipation::<D, K, M> {
            list,
            kern: KernelEval::new(h),
            model,
            pv2,
            vel,
        },
    );
}

struct HalfPressureDissipation<'a, D: Dim, K: Kernel, M> {
    list: &'a NeighbourList<D>,
    kern: KernelEval<D, K>,
    model: M,
    pv2: &'a [f64],
    vel: &'a [(D::Vector, f64)],
}

impl<D: Dim, K: Kernel, M: DissipationModel> ScatterLoop for HalfPressureDissipation<'_, D, K, M> {
    type Out = (D::Vector, (D::Vector, f64));
    // As the full-list pass: 1.2-1.4x faster on AVX2 lanes in 2D (BENCHMARKS.md, round seven).
    const WIDE: bool = true;
    #[inline(always)]
    fn particle<L: Lanes>(&self, i: usize, out: &mut Scatter<'_, Self::Out>) {
        let Self {
            list,
            kern,
            model,
            pv2,
            vel,
        } = *self;
        let (ui, vi) = vel[i];
        let (pi, vi_l) = (L::splat(pv2[i]), L::splat(vi));
        let zero = L::splat(0.0);
        // (pressure, Q^V) by axis and the heating, in lanes, for `i`'s side.
        let mut acc = ([zero; 3], [zero; 3], zero);
        let lanes = |v: [D::Vector; 4]| {
            let c = |k: usize| L::from_array(map4(v, |v| if k < D::N { v.get(k) } else { 0.0 }));
            [c(0), c(1), c(2)]
        };
        list.for_each_neighbour_x4(i, kern.radius_sq(), &mut acc, |acc, j, rij, r2: L| {
            let f = kern.f4(r2.sqrt());
            let s = (L::from_array(map4(j, |j| pv2[j])) + pi) * f;
            let r = lanes(rij);
            let uij = lanes(map4(j, |j| ui - vel[j].0));
            let q = model.pair4::<D::Vector, L>(uij, r, r2);
            let a = f * vi_l * L::from_array(map4(j, |j| vel[j].1));
            let (mut p, mut qv, mut heat) = ([[0.0; 4]; 3], [[0.0; 4]; 3], zero);
            for k in 0..D::N {
                let pk = r[k] * s;
                let qk = q[k] * a;
                acc.0[k] = acc.0[k] + pk;
                acc.1[k] = acc.1[k] + qk;
                heat = heat + uij[k] * qk;
                p[k] = pk.to_array();
                qv[k] = qk.to_array();
            }
            // Each particle's share of the pair's dissipated power (II.12, split evenly).
            let heat = L::splat(-0.5) * heat;
            acc.2 = acc.2 + heat;
            let heat = heat.to_array();
            // Padded lanes carry `j = i` and `F = 0`.
            for l in 0..4 {
                if j[l] != i {
                    out.update(j[l], |o| {
                        for k in 0..D::N {
                            o.0.set(k, o.0.get(k) - p[k][l]);
                            o.1.0.set(k, o.1.0.get(k) - qv[k][l]);
                        }
                        o.1.1 += heat[l];
                    });
                }
            }
        });
        let (mut p, mut q) = (D::Vector::ZERO, D::Vector::ZERO);
        for k in 0..D::N {
            p.set(k, acc.0[k].sum());
            q.set(k, acc.1[k].sum());
        }
        let heat = acc.2.sum();
        out.update(i, |o| {
            o.0 += p;
            o.1.0 += q;
            o.1.1 += heat;
        });
    }
}

/// Scratch of the fused pass.
#[derive(Default)]
pub struct FusedScratch<D: Dim> {
    pv2: Vec<f64>,
    vel: Vec<(D::Vector, f64)>,
    wall_u: Vec<D::Vector>,
    out: Vec<(D::Vector, (D::Vector, f64))>,
}

/// The fluid particles as the fused pass reads and writes them.
pub type FusedQuery<'w, 's, D> = Query<
    'w,
    's,
    (
        &'static DenseIndex,
        &'static Velocity<D>,
        &'static Volume,
        &'static Pressure,
        &'static mut Force<D>,
        &'static mut ViscousHeating,
    ),
    With<Fluid>,
>;

/// II.19 and the dissipation of model `M` in one pair pass: adds the pressure force and then
/// `Q_i^V` to [`Force`], writes [`ViscousHeating`] (and [`ViscousForce`](crate::components::ViscousForce) where kept; see the
/// module doc).
#[allow(clippy::too_many_arguments)]
pub fn pressure_and_dissipation<D: Dim, M: DissipationModel>(
    list: Res<NeighbourList<D>>,
    kernel: Res<SmoothingKernel>,
    model: Res<M>,
    mut particles: FusedQuery<D>,
    mut viscous: ViscousForceQuery<D>,
    walls: WallQuery<D>,
    wall_pressure: Query<(&DenseIndex, &Pressure, &Volume), (With<Wall>, Without<Fluid>)>,
    boundary: Option<Res<WallBoundary>>,
    work: Option<ResMut<WallWork>>,
    correction: Option<Res<FourthMomentCorrection<D>>>,
    mut scratch: Local<FusedScratch<D>>,
) {
    let model = *model;
    let FusedScratch {
        pv2,
        vel,
        wall_u,
        out,
    } = &mut *scratch;
    gather(
        pv2,
        list.len(),
        particles
            .iter()
            .map(|(d, _, v, p, ..)| (d.0, p.0 * v.0 * v.0))
            .chain(wall_pressure.iter().map(|(d, p, v)| (d.0, p.0 * v.0 * v.0))),
    );
    let pairs = wall_pairs(&list, boundary.as_deref());
    let velocities = particles.iter().map(|(d, u, v, ..)| (d.0, (u.0, v.0)));
    gather_velocities(&list, pairs, velocities, &walls, vel, wall_u);
    let correction = correction.filter(|c| c.len() == list.len());
    let h = kernel.h;
    match correction.as_deref() {
        // Each pair once (`HalfPairLoops`, which refuses walls and the correction).
        None if list.is_half() => {
            assert!(
                pairs == WallPairs::None,
                "HalfPairLoops: the half-list pass has no wall pairs"
            );
            with_kernel!(kernel.kind, K => half_pressure_dissipation_sums::<D, K, M>(&list, h, model, pv2, vel, out));
        }
        correction => with_weights!(D, correction, w => with_kernel!(kernel.kind, K =>
            pressure_dissipation_sums::<D, K, M, _>(&list, h, model, w, pv2, vel, pairs, wall_u, out))),
    }
    let c = correction.as_deref();
    record_friction(work, pairs, &list, &kernel, model, c, vel, wall_u);
    let out = &*out;
    let one = |d: &DenseIndex, f: &mut Force<D>, heat: &mut ViscousHeating| {
        let (p, (qi, hi)) = out[d.0 as usize];
        // In the separate passes' order: the pressure force, then Q.
        f.0 += p;
        f.0 += qi;
        heat.0 = hi;
    };
    crate::for_each_particle!(particles, |d, _, _, _, mut f, mut heat| one(d, f, heat));
    write_viscous_force(&mut viscous, out, |o| o.1.0);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dim::{D2, D3};
    use crate::domain::Domain;
    use crate::kernel::WendlandC2;
    use crate::systems::dissipation::{MonaghanClearyGingold, Unweighted};
    use crate::testing::{SplitMix64, lattice, perturb};

    type Sums<D> = Vec<(<D as Dim>::Vector, (<D as Dim>::Vector, f64))>;

    /// The fused pass over a half list against the same pass over the full list, on a
    /// perturbed periodic lattice with random velocities and pressures: every sum equal to
    /// round-off of its terms, the same bits on 1 and 2 threads and on either vector unit,
    /// and the pair forces antisymmetric (their total is zero to the round-off of the sum).
    fn half_equals_full<D: Dim>(nx: usize, h_over_dx: f64) {
        let dx = 1.0 / nx as f64;
        let mut pts = lattice::<D>([nx; 3], dx);
        perturb(&mut pts, 0.2 * dx, 5);
        let ids: Vec<u64> = (0..pts.len() as u64).collect();
        let domain = Domain::<D>::periodic(D::Vector::ZERO, D::Vector::splat(1.0));
        let h = h_over_dx * dx;
        let r = h * WendlandC2::SUPPORT;
        let (mut full, mut half) = (NeighbourList::<D>::default(), NeighbourList::<D>::default());
        full.rebuild(&pts, &ids, &domain, r);
        half.rebuild_half(&pts, &ids, &domain, r);
        let mut rng = SplitMix64::new(8);
        let mut by_id = |_: u64| {
            let u = rng.vector::<D::Vector>();
            (
                u,
                dx.powi(D::N as i32) * (1.0 + 0.1 * rng.uniform()),
                1e3 * rng.uniform(),
            )
        };
        let fields: Vec<_> = ids.iter().map(|&k| by_id(k)).collect();
        let order = |list: &NeighbourList<D>| -> (Vec<f64>, Vec<(D::Vector, f64)>) {
            let f = |d: usize| fields[list.ids[d] as usize];
            (
                (0..list.len()).map(|d| f(d).2 * f(d).1 * f(d).1).collect(),
                (0..list.len()).map(|d| (f(d).0, f(d).1)).collect(),
            )
        };
        let model = MonaghanClearyGingold::new(1e-2);
        let (pv2, vel) = order(&full);
        let mut want: Sums<D> = Vec::new();
        pressure_dissipation_sums::<D, WendlandC2, _, _>(
            &full,
            h,
            model,
            &Unweighted,
            &pv2,
            &vel,
            WallPairs::None,
            &[],
            &mut want,
        );
        let (pv2h, velh) = order(&half);
        let run = |threads: usize, portable: bool| {
            crate::testing::on_threads(threads, portable, || {
                let mut out: Sums<D> = Vec::new();
                half_pressure_dissipation_sums::<D, WendlandC2, _>(
                    &half, h, model, &pv2h, &velh, &mut out,
                );
                out
            })
        };
        let got = run(1, false);
        // Both lists have the same cell order.
        assert_eq!(full.ids, half.ids);
        let scale = |f: &dyn Fn(&(D::Vector, (D::Vector, f64))) -> f64| {
            want.iter().map(f).fold(0.0, f64::max)
        };
        let (sp, sq, sh) = (
            scale(&|w| w.0.length()),
            scale(&|w| w.1.0.length()),
            scale(&|w| w.1.1.abs()),
        );
        for (g, w) in got.iter().zip(&want) {
            assert!((g.0 - w.0).length() <= 1e-12 * sp, "{:?} vs {:?}", g.0, w.0);
            assert!(
                (g.1.0 - w.1.0).length() <= 1e-12 * sq,
                "{:?} vs {:?}",
                g.1.0,
                w.1.0
            );
            assert!(
                (g.1.1 - w.1.1).abs() <= 1e-12 * sh,
                "{} vs {}",
                g.1.1,
                w.1.1
            );
        }
        let bits = |v: &Sums<D>| format!("{v:?}");
        assert_eq!(bits(&got), bits(&run(2, false)));
        assert_eq!(bits(&got), bits(&run(2, true)));
        let total = got.iter().fold(D::Vector::ZERO, |t, g| t + g.0);
        assert!(total.length() <= 1e-12 * sp * got.len() as f64, "{total:?}");
    }

    #[test]
    fn half_list_pass_equals_the_full_pass_2d() {
        half_equals_full::<D2>(80, 1.3);
    }

    #[test]
    fn half_list_pass_equals_the_full_pass_3d() {
        half_equals_full::<D3>(16, 1.2);
    }
}
