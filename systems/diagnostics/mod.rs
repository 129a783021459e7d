//! Whole-system diagnostics each step: energies (II.7), momenta, dissipation rate (A.2),
//! extremes. Sums run over fixed chunks of particles in query order (in parallel); inside a
//! chunk, particle `k` goes to lane `k % 4` of four independent sums (one vector register,
//! the same on every vector unit), the lanes are added in lane order and the chunks in chunk
//! order, so the sums do not depend on the thread count or the machine.

mod columns;
mod log;
mod work;
pub use columns::{ColumnType, DiagnosticsColumn, DiagnosticsColumns, Reduce};
pub use log::{Diagnostics, DiagnosticsLog};
pub use work::ExternalWork;

mod sums;
use sums::{CHUNK, Partial, chunk_sums};

use crate::clock::Clock;
use crate::components::{Density, Entropy, Fluid, Ghost, Mass, Position, Velocity, ViscousHeating};
use crate::dim::{Dim, Vector};
use crate::distributed::{Ranks, ranks_of};
use crate::systems::body_force::BodyForce;
use crate::systems::eos::{Eos, EquationOfState};
use bevy_ecs::prelude::*;
use glam::DVec3;
use rayon::prelude::*;

/// What the diagnostics read of every owned fluid particle.
pub type DiagnosticsData<D> = (
    &'static Mass,
    &'static Position<D>,
    &'static Velocity<D>,
    &'static Density,
    &'static Entropy,
    &'static ViscousHeating,
);

/// Computes [`Diagnostics`] and appends them to the [`DiagnosticsLog`].
pub fn diagnostics<D: Dim>(
    clock: Res<Clock>,
    eos: Res<Eos>,
    body: Option<Res<BodyForce<D>>>,
    wall_work: Option<Res<crate::systems::walls::work::WallWork>>,
    external: Option<Res<ExternalWork>>,
    columns: Option<Res<DiagnosticsColumns>>,
    mut diag: ResMut<Diagnostics>,
    mut log: ResMut<DiagnosticsLog>,
    ranks: Option<Res<Ranks>>,
    mut status: ResMut<crate::schedule::RunStatus>,
    particles: Query<DiagnosticsData<D>, (With<Fluid>, Without<Ghost>)>,
) {
    let g = body.map(|b| b.0.to_3d());
    let mut d = Diagnostics {
        step: clock.step,
        time: clock.time,
        dt: clock.dt,
        dt_limit: clock.limit,
        ..Default::default()
    };
    // The internal energy includes a large constant (c_v T0 per kilogram of a liquid) next to
    // changes of the order of the kinetic energy: the reported value is relative to the EOS's
    // reference state, and compensated sums keep the total meaningful.
    let eos = &*eos;
    let e_ref = eos.reference_energy();
    let mut total = Partial::default();
    match particles.contiguous_iter() {
        Ok(tables) => {
            for (m, r, u, rho, s, heat) in tables {
                let chunks: Vec<Partial> = (
                    m.par_chunks(CHUNK),
                    r.par_chunks(CHUNK),
                    u.par_chunks(CHUNK),
                    rho.par_chunks(CHUNK),
                    s.par_chunks(CHUNK),
                    heat.par_chunks(CHUNK),
                )
                    .into_par_iter()
                    .map(|(m, r, u, rho, s, heat)| {
                        let particles = m.iter().zip(r).zip(u).zip(rho).zip(s).zip(heat);
                        let particles = particles
                            .map(|(((((m, r), u), rho), s), heat)| (m, r, u, rho, s, heat));
                        chunk_sums(particles, eos, e_ref, g)
                    })
                    .collect();
                for p in &chunks {
                    total.merge(p);
                }
            }
        }
        Err(_) => {
            // Not contiguous (a user's sparse component in the query): the same chunks, in
            // the same order.
            let mut particles = particles.iter().peekable();
            while particles.peek().is_some() {
                total.merge(&chunk_sums(particles.by_ref().take(CHUNK), eos, e_ref, g));
            }
        }
    }
    // The plugins' work terms: each rank's share, summed over the ranks (in rank order).
    // The work so far and the last powers, in one collective.
    let mut work = external.map_or_else(Vec::new, |w| [w.values(), w.powers()].concat());
    if let Some(ranks) = ranks_of(ranks.as_deref()) {
        if let Err(e) = total.reduce(ranks) {
            status.fail(e);
            return;
        }
        if !work.is_empty()
            && let Err(e) = ranks.sum(&mut work)
        {
            status.fail(e);
            return;
        }
    }
    d.work_power = work.split_off(work.len() / 2);
    d.work = work;
    if let Some(columns) = columns {
        match columns.reduced(ranks_of(ranks.as_deref())) {
            Ok(values) => d.columns = values,
            Err(e) => {
                status.fail(e);
                return;
            }
        }
    }
    let Partial {
        kinetic,
        internal,
        potential,
        magnitude,
        momentum,
        angular_momentum,
        dissipation,
        u2_max,
        min_density,
        max_density,
        particles,
    } = total;
    (d.kinetic, d.momentum, d.angular_momentum, d.dissipation) =
        (kinetic, momentum, angular_momentum, dissipation);
    (d.min_density, d.max_density, d.particles) = (min_density, max_density, particles);
    d.max_speed = u2_max.sqrt();
    d.internal = internal.value();
    d.potential = potential.value();
    let mut total = internal;
    total.add(d.kinetic);
    total.add(d.potential);
    d.total = total.value();
    if d.particles == 0 {
        d.min_density = 0.0;
        d.max_density = 0.0;
        d.angular_momentum = DVec3::ZERO;
    }
    d.energy_magnitude = magnitude;
    d.wall_work = wall_work.map_or(0.0, |w| w.work);
    // An energy that overflows (a particle's state far outside the equation of state's
    // range) would leave every later balance NaN, which no comparison catches: the run stops.
    if !d.total.is_finite() {
        status.fail(crate::error::SphError::Unstable {
            step: d.step,
            time: d.time,
            stage: "Diagnostics",
            id: None,
            position: Vec::new(),
            quantity: "total energy",
            value: d.total,
            cause: format!(
                "the internal energy is {}: a particle's entropy or density is outside the \
                 range its equation of state can evaluate",
                d.internal
            ),
        });
    }
    log.push(d.clone());
    *diag = d;
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dim::D2;
    use crate::testing::LatticeWorld;
    use bevy_ecs::system::RunSystemOnce;
    use glam::DVec2;

    #[test]
    fn sums_match_hand_computation() {
        let mut world = LatticeWorld::<D2>::new([2, 1], 1.0, 0.5).rho0(2.0).build();
        world.insert_resource(BodyForce::<D2>(DVec2::new(0.0, -10.0)));
        for (mut u, mut rho) in world
            .query::<(&mut Velocity<D2>, &mut Density)>()
            .iter_mut(&mut world)
        {
            u.0 = DVec2::new(0.0, 1.0);
            rho.0 = 1000.0;
        }
        world.run_system_once(diagnostics::<D2>).unwrap();
        let d = world.resource::<Diagnostics>().clone();
        // Two particles of mass 2 at (0.5, 0.5) and (1.5, 0.5), both with u = (0, 1).
        assert_eq!(d.particles, 2);
        assert_eq!(d.kinetic, 2.0);
        assert_eq!(d.potential, 2.0 * 2.0 * 10.0 * 0.5);
        assert_eq!(d.momentum, DVec3::new(0.0, 4.0, 0.0));
        assert_eq!(d.angular_momentum, DVec3::new(0.0, 0.0, 2.0 * (0.5 + 1.5)));
        // Linear liquid at rho0 = 1000, s = 0: e = c_v T0, the reference state, so the
        // reported internal energy is 0; its scale is 4 kg x c_v T0.
        assert_eq!(d.internal, 0.0);
        assert!((d.energy_magnitude - 4.0 * 4182.0 * 293.15).abs() < 1e-6);
        assert_eq!(d.total, d.kinetic + d.internal + d.potential);
        assert_eq!(world.resource::<DiagnosticsLog>().rows().len(), 1);
    }

    /// Random per-particle data over a perturbed lattice, with gravity: masses 0.5-1.5 kg,
    /// velocities in [-1, 1)^n m/s, densities 990-1010 kg/m^n, entropies in [-1, 1) J/(kg K),
    /// heating in [-1, 1) W.
    fn scrambled<D: Dim>(counts: impl Into<crate::testing::Counts>, seed: u64) -> World {
        let mut world = LatticeWorld::<D>::new(counts, 0.01, 1.3)
            .perturbed(0.3, seed)
            .build();
        let mut rng = crate::testing::SplitMix64::new(seed);
        world.insert_resource(BodyForce::<D>(rng.vector::<D::Vector>() * 10.0));
        for (mut m, mut u, mut rho, mut s, mut q) in world
            .query::<(
                &mut Mass,
                &mut Velocity<D>,
                &mut Density,
                &mut Entropy,
                &mut ViscousHeating,
            )>()
            .iter_mut(&mut world)
        {
            m.0 = 0.5 + rng.uniform();
            u.0 = rng.vector();
            rho.0 = 990.0 + 20.0 * rng.uniform();
            s.0 = 2.0 * rng.uniform() - 1.0;
            q.0 = 2.0 * rng.uniform() - 1.0;
        }
        world
    }

    /// Each reported sum against one plain sum over the particles in query order: both
    /// are sums of the same terms (computed by the same operations) in different orders,
    /// so each differs from the exact sum by at most `gamma_{n-1} sum |term|` (Higham 2002,
    /// eq. 4.4, which holds for any order of the additions, lanes and chunks included), and
    /// from each other by twice that. Counts, extremes and the largest speed are exact.
    fn matches_plain_sums<D: Dim>(counts: impl Into<crate::testing::Counts>, seed: u64) {
        let mut world = scrambled::<D>(counts, seed);
        world.run_system_once(diagnostics::<D>).unwrap();
        let d = world.resource::<Diagnostics>().clone();
        let g = world.resource::<BodyForce<D>>().0;
        let mut query = world.query_filtered::<DiagnosticsData<D>, (With<Fluid>, Without<Ghost>)>();
        let eos = world.resource::<Eos>();
        let e_ref = eos.reference_energy();
        // (sum, sum of |term|) per quantity.
        let mut sums = [[0.0f64; 2]; 11];
        let (mut u2_max, mut rho_min, mut rho_max, mut n) = (0.0f64, f64::MAX, f64::MIN, 0u64);
        for (m, r, u, rho, s, q) in query.iter(&world) {
            let (m, r, u) = (m.0, r.0, u.0);
            let e = eos.energy(rho.0, s.0);
            let mom = u.to_3d() * m;
            let ang = r.cross3(u) * m;
            let terms = [
                0.5 * m * u.length_squared(),
                m * (e - e_ref),
                -m * g.dot(r),
                (m * e).abs(),
                mom.x,
                mom.y,
                mom.z,
                ang.x,
                ang.y,
                ang.z,
                q.0,
            ];
            for (s, t) in sums.iter_mut().zip(terms) {
                (s[0], s[1]) = (s[0] + t, s[1] + t.abs());
            }
            u2_max = u2_max.max(u.length_squared());
            (rho_min, rho_max) = (rho_min.min(rho.0), rho_max.max(rho.0));
            n += 1;
        }
        let got = [
            d.kinetic,
            d.internal,
            d.potential,
            d.energy_magnitude,
            d.momentum.x,
            d.momentum.y,
            d.momentum.z,
            d.angular_momentum.x,
            d.angular_momentum.y,
            d.angular_momentum.z,
            d.dissipation,
        ];
        let u = f64::EPSILON / 2.0;
        let gamma = (n as f64 * u) / (1.0 - n as f64 * u);
        for (k, (got, [sum, abs])) in got.into_iter().zip(sums).enumerate() {
            assert!(
                (got - sum).abs() <= 2.0 * gamma * abs,
                "quantity {k}: {got} against {sum} (n = {n}, sum |term| = {abs})"
            );
        }
        assert_eq!(d.particles, n);
        assert_eq!(d.max_speed, u2_max.sqrt());
        assert_eq!((d.min_density, d.max_density), (rho_min, rho_max));
        // The 2D diagnostics have no out-of-plane momentum, nor in-plane angular momentum.
        if D::N == 2 {
            assert_eq!(d.momentum.z, 0.0);
            assert_eq!((d.angular_momentum.x, d.angular_momentum.y), (0.0, 0.0));
        }
    }

    /// One particle, a few (one lane group, partly filled), a block and a bit, and more
    /// than a chunk with a partial last block (4355 = 4096 + 2 x 128 + 3), in 2D and 3D.
    #[test]
    fn sums_match_plain_sums_to_round_off() {
        for (k, counts) in [[1, 1], [3, 1], [11, 12], [67, 65]].into_iter().enumerate() {
            matches_plain_sums::<D2>(counts, 7 + k as u64);
        }
        matches_plain_sums::<crate::dim::D3>([17, 16, 15], 3);
        matches_plain_sums::<crate::dim::D3>([3, 2, 1], 4);
    }

    /// The same bits on 1 and 3 threads, on the AVX2 and the portable lanes.
    #[test]
    fn sums_do_not_depend_on_threads_or_vector_unit() {
        let run = |threads, portable| {
            crate::testing::on_threads(threads, portable, || {
                let mut world = scrambled::<D2>([67, 130], 5);
                world.run_system_once(diagnostics::<D2>).unwrap();
                format!("{:?}", world.resource::<Diagnostics>())
            })
        };
        let one = run(1, false);
        assert_eq!(one, run(3, false));
        assert_eq!(one, run(1, true));
    }
}
