//! Time-step control (the explicit limits of weakly-compressible SPH; the viscous one on the
//! longitudinal viscosity):
//! `dt = min(C_cfl h / (c_max + |u|max), C_nu rho_min h^2 / mu_L, C_f sqrt(h / |a|max), dt_max)`
//! with `mu_L = max(2 mu + lambda, mu)` (Pa s): a compression wave diffuses with the
//! longitudinal viscosity `2 mu + lambda` (`3 mu` for MCG), faster than a shear wave, so the
//! shear viscosity alone would under-estimate the limit by a factor 3 for MCG.
//! Also the run's check for non-finite velocities and forces.

mod limits;
pub use limits::{PluginStepLimits, StepLimits, StepReport, TimeStepping, likely_cause};

use crate::clock::Clock;
use crate::components::{
    Density, Fluid, Force, Ghost, Mass, ParticleId, Position, Pressure, Velocity,
};
use crate::dim::{Dim, Vector};
use crate::distributed::{Ranks, ranks_of};
use crate::error::SphError;
use crate::kernel::SmoothingKernel;
use crate::schedule::RunStatus;
use crate::simd::Lanes;
use crate::systems::PARTICLE_CHUNK as CHUNK;
use crate::systems::checks::StabilityChecks;
use crate::systems::dissipation::Viscosity;
use crate::systems::eos::Eos;
use crate::systems::eos::EosSummary;
use bevy_ecs::prelude::*;
use rayon::prelude::*;

/// What the time step reads from the particles: the largest `|u|^2` (m^2/s^2) and `|a|^2`
/// (m^2/s^4), the smallest density (kg/m^n), over the particles that pass the checks, and the
/// first that does not: (id, position, quantity, value, rho/rho0, p).
struct Extremes<D: Dim> {
    u2_max: f64,
    a2_max: f64,
    rho_min: f64,
    bad: Option<(u64, D::Vector, &'static str, f64, f64, f64)>,
}

impl<D: Dim> Default for Extremes<D> {
    fn default() -> Self {
        Self {
            u2_max: 0.0,
            a2_max: 0.0,
            rho_min: f64::INFINITY,
            bad: None,
        }
    }
}

impl<D: Dim> Extremes<D> {
    /// These extremes followed by `later`'s (particles later in query order).
    fn then(self, later: Self) -> Self {
        Self {
            u2_max: self.u2_max.max(later.u2_max),
            a2_max: self.a2_max.max(later.a2_max),
            rho_min: self.rho_min.min(later.rho_min),
            bad: self.bad.or(later.bad),
        }
    }
}

/// What the time step reads of a fluid particle.
type StepData<D> = (
    &'static ParticleId,
    &'static Position<D>,
    &'static Velocity<D>,
    &'static Force<D>,
    &'static Mass,
    &'static Density,
    &'static Pressure,
);

/// One particle's contribution to the extremes (`band`: the allowed `rho/rho0`), or it is the
/// first offender: a non-finite velocity or acceleration, or a density outside the band.
#[inline(always)]
fn check_one<D: Dim>(
    e: &mut Extremes<D>,
    band: (f64, f64),
    rho0: f64,
    (id, r, u, f, m, rho, p): bevy_ecs::query::QueryItem<'_, '_, StepData<D>>,
) {
    let (u2, a2) = (u.0.length_squared(), (f.0 / m.0).length_squared());
    let ratio = rho.0 / rho0;
    let quantity = if !u2.is_finite() {
        Some(("velocity", u2.sqrt()))
    } else if !a2.is_finite() {
        Some(("force", a2.sqrt()))
    } else if !ratio.is_finite() || ratio < band.0 || ratio > band.1 {
        Some(("rho/rho0", ratio))
    } else {
        None
    };
    match quantity {
        // Offenders are left out of the limits, which then describe the rest.
        Some((q, v)) => {
            if e.bad.is_none() {
                e.bad = Some((id.0, r.0, q, v, ratio, p.0));
            }
        }
        None => {
            e.u2_max = e.u2_max.max(u2);
            e.a2_max = e.a2_max.max(a2);
            e.rho_min = e.rho_min.min(rho.0);
        }
    }
}

/// `[v(k), v(k + 1), v(k + 2), v(k + 3)]` as lanes.
#[inline(always)]
fn lanes<L: Lanes>(k: usize, v: impl Fn(usize) -> f64) -> L {
    L::from_array(crate::simd::map4([0, 1, 2, 3], |l| v(k + l)))
}

/// One chunk of the particles' columns.
struct Chunk<'a, D: Dim> {
    id: &'a [ParticleId],
    r: &'a [Position<D>],
    u: &'a [Velocity<D>],
    f: &'a [Force<D>],
    m: &'a [Mass],
    rho: &'a [Density],
    p: &'a [Pressure],
}

impl<D: Dim> Chunk<'_, D> {
    /// [`check_one`] over the chunk in order, four particles at a time on the widest lanes
    /// the machine has: the same operations per particle (so the same `|u|^2`, `|a|^2` and
    /// `rho/rho0`), and maxima and minima, which are exact in any order; a group of four
    /// with an offender goes through [`check_one`] particle by particle, so the first
    /// offender is the same.
    fn extremes(&self, e: &mut Extremes<D>, band: (f64, f64), rho0: f64) {
        #[cfg(target_arch = "x86_64")]
        if crate::simd::avx2() {
            // SAFETY: the CPU supports AVX2 (`avx2()` detected it).
            return unsafe { self.extremes_avx2(e, band, rho0) };
        }
        self.extremes_portable(e, band, rho0)
    }

    #[inline(never)]
    fn extremes_portable(&self, e: &mut Extremes<D>, band: (f64, f64), rho0: f64) {
        self.extremes_lanes::<crate::simd::Portable>(e, band, rho0)
    }

    /// # Safety
    /// The CPU must support AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn extremes_avx2(&self, e: &mut Extremes<D>, band: (f64, f64), rho0: f64) {
        self.extremes_lanes::<crate::simd::x86::Avx>(e, band, rho0)
    }

    #[inline(always)]
    fn extremes_lanes<L: Lanes>(&self, e: &mut Extremes<D>, band: (f64, f64), rho0: f64) {
        let n = self.id.len();
        let groups = n / 4 * 4;
        let (inf, neg_inf) = (L::splat(f64::INFINITY), L::splat(f64::NEG_INFINITY));
        let (lo, hi, rho0_l) = (L::splat(band.0), L::splat(band.1), L::splat(rho0));
        let (mut u2_max, mut a2_max) = (L::splat(e.u2_max), L::splat(e.a2_max));
        let mut rho_min = L::splat(e.rho_min);
        let one = |k: usize, e: &mut Extremes<D>| {
            let s = self;
            let at = (
                &s.id[k], &s.r[k], &s.u[k], &s.f[k], &s.m[k], &s.rho[k], &s.p[k],
            );
            check_one(e, band, rho0, at);
        };
        for k in (0..groups).step_by(4) {
            let m = lanes::<L>(k, |i| self.m[i].0);
            let (u, f) = (
                |i: usize| self.u[i].0.to_3d(),
                |i: usize| self.f[i].0.to_3d(),
            );
            let (ux, uy) = (lanes::<L>(k, |i| u(i).x), lanes::<L>(k, |i| u(i).y));
            let ax = lanes::<L>(k, |i| f(i).x) / m;
            let ay = lanes::<L>(k, |i| f(i).y) / m;
            let (mut u2, mut a2) = (ux * ux + uy * uy, ax * ax + ay * ay);
            if D::N == 3 {
                let (uz, az) = (lanes::<L>(k, |i| u(i).z), lanes::<L>(k, |i| f(i).z) / m);
                (u2, a2) = (u2 + uz * uz, a2 + az * az);
            }
            let rho = lanes::<L>(k, |i| self.rho[i].0);
            let ratio = rho / rho0_l;
            // Finite, inside the band (NaN compares false, so it fails every test).
            let good = u2.lt_mask(inf)
                & a2.lt_mask(inf)
                & ratio.lt_mask(inf)
                & neg_inf.lt_mask(ratio)
                & !ratio.lt_mask(lo)
                & !hi.lt_mask(ratio);
            if good & 0b1111 == 0b1111 {
                u2_max = u2_max.lt_select(u2, u2, u2_max);
                a2_max = a2_max.lt_select(a2, a2, a2_max);
                rho_min = rho.lt_select(rho_min, rho, rho_min);
            } else {
                let max = |l: L| l.to_array().into_iter().fold(f64::NEG_INFINITY, f64::max);
                let min = |l: L| l.to_array().into_iter().fold(f64::INFINITY, f64::min);
                (e.u2_max, e.a2_max, e.rho_min) = (max(u2_max), max(a2_max), min(rho_min));
                for i in k..k + 4 {
                    one(i, e);
                }
                (u2_max, a2_max, rho_min) =
                    (L::splat(e.u2_max), L::splat(e.a2_max), L::splat(e.rho_min));
            }
        }
        let max = |l: L| l.to_array().into_iter().fold(f64::NEG_INFINITY, f64::max);
        let min = |l: L| l.to_array().into_iter().fold(f64::INFINITY, f64::min);
        (e.u2_max, e.a2_max, e.rho_min) = (max(u2_max), max(a2_max), min(rho_min));
        for i in groups..n {
            one(i, e);
        }
    }
}

/// Computes the next `dt` into the [`Clock`] and marks it ready; reports non-finite state,
/// densities outside the band and a `dt` below the floor ([`StabilityChecks`]).
pub fn time_step<D: Dim>(
    mut clock: ResMut<Clock>,
    stepping: Res<TimeStepping>,
    kernel: Res<SmoothingKernel>,
    eos_summary: Res<EosSummary>,
    eos: Res<Eos>,
    checks: Option<Res<StabilityChecks>>,
    dissipation: Option<Res<Viscosity>>,
    mut status: ResMut<RunStatus>,
    mut report: ResMut<StepReport>,
    ranks: Option<Res<Ranks>>,
    mut plugin_limits: Option<ResMut<PluginStepLimits>>,
    particles: Query<StepData<D>, (With<Fluid>, Without<Ghost>)>,
) {
    let band = checks
        .as_ref()
        .map_or((0.0, f64::INFINITY), |c| c.density_band);
    let rho0 = eos.reference_density();
    // The maxima are the same in any order, and the first offender is the first in query
    // order of the chunks' first offenders: the parallel chunks give the serial result.
    let mut all = Extremes::<D>::default();
    match particles.contiguous_iter() {
        Ok(tables) => {
            for (id, r, u, f, m, rho, p) in tables {
                let table = (
                    id.par_chunks(CHUNK),
                    r.par_chunks(CHUNK),
                    u.par_chunks(CHUNK),
                    f.par_chunks(CHUNK),
                    m.par_chunks(CHUNK),
                    rho.par_chunks(CHUNK),
                    p.par_chunks(CHUNK),
                )
                    .into_par_iter()
                    .map(|(id, r, u, f, m, rho, p)| {
                        let mut e = Extremes::default();
                        let chunk = Chunk {
                            id,
                            r,
                            u,
                            f,
                            m,
                            rho,
                            p,
                        };
                        chunk.extremes(&mut e, band, rho0);
                        e
                    })
                    .reduce(Extremes::default, Extremes::then);
                all = all.then(table);
            }
        }
        Err(_) => {
            for (id, r, u, f, m, rho, p) in &particles {
                check_one(&mut all, band, rho0, (id, r, u, f, m, rho, p));
            }
        }
    }
    let Extremes {
        mut u2_max,
        mut a2_max,
        mut rho_min,
        bad,
    } = all;
    let mut c_max = eos_summary.max_sound_speed;
    // A distributed run: the extremes of every rank (exact in any order), before the limits,
    // which are not monotone in all of them together. An offender here fails this rank alone,
    // and the others learn it at their next agreement.
    if let Some(ranks) = ranks_of(ranks.as_deref())
        && bad.is_none()
    {
        let mut e = vec![u2_max, a2_max, -rho_min, c_max];
        // The plugins' limits are minima: their negatives go up in the same reduction (the
        // same registration order on every rank).
        if let Some(p) = &plugin_limits {
            e.extend(p.proposed().iter().map(|&dt| -dt));
        }
        if let Err(err) = ranks.max(&mut e) {
            status.fail(err);
            return;
        }
        [u2_max, a2_max, rho_min, c_max] = [e[0], e[1], -e[2], e[3]];
        if let Some(p) = &mut plugin_limits {
            for (dt, &m) in p.proposed_mut().iter_mut().zip(&e[4..]) {
                *dt = -m;
            }
        }
    }
    let h = kernel.h;
    let mu_l = dissipation.map_or(0.0, |d| d.longitudinal().max(d.mu));
    let limits = StepLimits {
        acoustic: stepping.cfl * h / (c_max + u2_max.sqrt()),
        viscous: if mu_l > 0.0 {
            stepping.viscous * rho_min * h * h / mu_l
        } else {
            f64::INFINITY
        },
        force: if a2_max > 0.0 {
            stepping.force * (h / a2_max.sqrt()).sqrt()
        } else {
            f64::INFINITY
        },
    };
    *report = StepReport {
        dt_used: clock.dt,
        limits,
    };
    if let Some((id, r, quantity, value, ratio, p)) = bad {
        let position = (0..D::N).map(|k| r.get(k)).collect();
        let cause = if clock.ready {
            likely_cause(clock.dt, &limits, &stepping, ratio, p)
        } else {
            "the initial state already violates it: check the masses (rho0 dx^n, or \
             Simulation::calibrate_masses), the spacing and h/dx"
                .into()
        };
        let (step, time) = (clock.step, clock.time);
        status.fail(if value.is_finite() {
            SphError::Unstable {
                step,
                time,
                stage: "Timestep",
                id: Some(id),
                position,
                quantity,
                value,
                cause,
            }
        } else {
            SphError::NonFinite {
                step,
                time,
                id,
                position,
                quantity,
                stage: "Timestep",
                cause,
            }
        });
        return;
    }
    let (dt, limit) = match &mut plugin_limits {
        Some(p) => {
            let chosen = limits.choose_with(&stepping, p);
            p.clear();
            chosen
        }
        None => limits.choose(&stepping),
    };
    if clock.first_dt == 0.0 {
        clock.first_dt = dt;
    }
    if let Some(c) = checks
        && stepping.fixed.is_none()
        && dt < c.dt_floor * clock.first_dt
    {
        status.fail(SphError::Unstable {
            step: clock.step,
            time: clock.time,
            stage: "Timestep",
            id: None,
            position: Vec::new(),
            quantity: "dt",
            value: dt,
            cause: format!(
                "the {} limit collapsed to {:.3e} of the first step's dt (|a|max = {:.3e} m/s^2, |u|max = {:.3e} m/s)",
                limit.name(),
                dt / clock.first_dt,
                a2_max.sqrt(),
                u2_max.sqrt()
            ),
        });
        return;
    }
    clock.dt = dt;
    clock.limit = limit;
    clock.ready = true;
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::DtLimit;
    use crate::dim::D2;
    use crate::systems::dissipation::PaperDissipation;
    use crate::testing::LatticeWorld;
    use bevy_ecs::system::RunSystemOnce;

    fn run(world: &mut World) -> (f64, DtLimit) {
        world.run_system_once(time_step::<D2>).unwrap();
        let c = world.resource::<Clock>();
        (c.dt, c.limit)
    }

    fn scene(mu: f64, model: PaperDissipation) -> World {
        let mut world = LatticeWorld::<D2>::new([4, 4], 0.1, 2.0).build();
        world.insert_resource(EosSummary {
            max_sound_speed: 10.0,
        });
        world.insert_resource(model.viscosity(mu));
        for mut rho in world.query::<&mut Density>().iter_mut(&mut world) {
            rho.0 = 1000.0;
        }
        world
    }

    #[test]
    fn acoustic_limit_at_rest() {
        let mut world = scene(1e-3, PaperDissipation::MonaghanClearyGingold);
        let (dt, limit) = run(&mut world);
        assert_eq!(limit, DtLimit::Acoustic);
        assert!((dt - 0.25 * 0.2 / 10.0).abs() < 1e-15);
    }

    /// The viscous limit uses `mu_L = 2 mu + lambda`: `3 mu` for MCG, `mu` for Morris.
    #[test]
    fn viscous_limit_uses_longitudinal_viscosity() {
        let mu = 2000.0;
        let h2 = 0.2 * 0.2;
        let (dt, limit) = run(&mut scene(mu, PaperDissipation::MonaghanClearyGingold));
        assert_eq!(limit, DtLimit::Viscous);
        assert!((dt - 0.125 * 1000.0 * h2 / (3.0 * mu)).abs() < 1e-15);
        let (dt, _) = run(&mut scene(mu, PaperDissipation::Morris));
        assert!((dt - 0.125 * 1000.0 * h2 / mu).abs() < 1e-15);
        let (dt, _) = run(&mut scene(
            mu,
            PaperDissipation::Newtonian { lambda: 2.0 * mu },
        ));
        assert!((dt - 0.125 * 1000.0 * h2 / (4.0 * mu)).abs() < 1e-15);
    }

    #[test]
    fn force_limit_and_non_finite_force() {
        let mut world = scene(0.0, PaperDissipation::MonaghanClearyGingold);
        for (m, mut f) in world
            .query::<(&Mass, &mut Force<D2>)>()
            .iter_mut(&mut world)
        {
            f.0 = glam::DVec2::new(0.0, 1e6 * m.0);
        }
        let (dt, limit) = run(&mut world);
        assert_eq!(limit, DtLimit::Force);
        assert!((dt - 0.25 * (0.2f64 / 1e6).sqrt()).abs() < 1e-15);
        for mut f in world.query::<&mut Force<D2>>().iter_mut(&mut world).take(1) {
            f.0.x = f64::NAN;
        }
        run(&mut world);
        let err = world.resource::<RunStatus>().error.clone().unwrap();
        assert!(
            matches!(
                err,
                SphError::NonFinite {
                    quantity: "force",
                    ..
                }
            ),
            "{err}"
        );
    }

    /// The chunk's extremes on the lanes (AVX2 and portable) against [`check_one`] particle
    /// by particle: the same maxima and minimum bit for bit and the same first offender,
    /// whether the offenders sit in a group of four or in the tail, for 2D and 3D.
    fn lanes_match_one_by_one<D: Dim>() {
        let n = 103; // 25 groups of four and a tail of three
        let mut rng = crate::testing::SplitMix64::new(11);
        let id: Vec<ParticleId> = (0..n as u64).map(ParticleId).collect();
        let r: Vec<Position<D>> = (0..n).map(|_| Position(rng.vector())).collect();
        let u: Vec<Velocity<D>> = (0..n).map(|_| Velocity(rng.vector())).collect();
        let f: Vec<Force<D>> = (0..n)
            .map(|_| Force(rng.vector::<D::Vector>() * 1e3))
            .collect();
        let m: Vec<Mass> = (0..n).map(|_| Mass(0.5 + rng.uniform())).collect();
        let rho: Vec<Density> = (0..n)
            .map(|_| Density(980.0 + 40.0 * rng.uniform()))
            .collect();
        let p: Vec<Pressure> = (0..n).map(|_| Pressure(rng.uniform())).collect();
        let (band, rho0) = ((0.99, 1.01), 1000.0);
        // (index, what breaks there): nothing; a NaN velocity inside a group; a density
        // outside the band before an infinite force in the same group; a NaN density and
        // an infinite velocity in the tail; a density below the band at the start.
        let cases: [&[(usize, u8)]; 5] = [
            &[],
            &[(41, 0)],
            &[(22, 2), (23, 1)],
            &[(101, 3), (102, 0)],
            &[(0, 4)],
        ];
        for case in cases {
            let (mut u, mut f, mut rho) = (u.clone(), f.clone(), rho.clone());
            for &(i, what) in case {
                match what {
                    0 => u[i].0 = D::Vector::splat(f64::NAN),
                    1 => f[i].0 = D::Vector::splat(f64::INFINITY),
                    2 => rho[i].0 = 1020.0,
                    3 => rho[i].0 = f64::NAN,
                    _ => rho[i].0 = 900.0,
                }
            }
            let chunk = Chunk {
                id: &id,
                r: &r,
                u: &u,
                f: &f,
                m: &m,
                rho: &rho,
                p: &p,
            };
            let mut want = Extremes::<D>::default();
            for k in 0..n {
                let at = (&id[k], &r[k], &u[k], &f[k], &m[k], &rho[k], &p[k]);
                check_one(&mut want, band, rho0, at);
            }
            let show = |e: &Extremes<D>| {
                format!(
                    "{:?} {:?} {:?} {:?}",
                    e.u2_max.to_bits(),
                    e.a2_max.to_bits(),
                    e.rho_min.to_bits(),
                    e.bad
                )
            };
            let mut portable = Extremes::<D>::default();
            chunk.extremes_portable(&mut portable, band, rho0);
            assert_eq!(show(&portable), show(&want), "case {case:?}");
            let mut wide = Extremes::<D>::default();
            chunk.extremes(&mut wide, band, rho0);
            assert_eq!(show(&wide), show(&want), "case {case:?}");
        }
    }

    #[test]
    fn lane_extremes_are_the_particle_by_particle_ones() {
        lanes_match_one_by_one::<D2>();
        lanes_match_one_by_one::<crate::dim::D3>();
    }
}
