//! Particle shifting (opt-in): moves particles down the gradient of the particle
//! concentration, which keeps the distribution uniform where the plain model lets it pair
//! up or cluster (e.g. Taylor-Green without background pressure).
//!
//! Fickian shifting (Lind et al. 2012, J. Comput. Phys. 231) with the diffusion coefficient of
//! Skillen et al. (2013) and the anti-clumping term of Sun et al. (2017, delta+-SPH):
//! `delta r_i = D sum_j [1 + R (W_ij / W(dx_i))^4] F(r_ij) r_ij V_j` (m), i.e.
//! `-D grad C_i` with `grad_i W_ij = -r_ij F(r_ij)`, `D = A h |u|max dt` (m^2), `dx_i = V_i^(1/n)`,
//! and `|delta r_i|` capped at a fraction of `h`. Applied once per step after the closing kick;
//! the velocity is not corrected, so the shift is a small non-conservative diffusion of the
//! particle positions: it breaks the exact momentum and energy conservation of the model,
//! which is why it is opt-in.

use crate::clock::Clock;
use crate::components::{DenseIndex, Fluid, Mass, Position, Pressure, Velocity, Volume, Wall};
use crate::dim::{Dim, Vector};
use crate::distributed::{Ranks, ranks_of};
use crate::domain::Domain;
use crate::kernel::{Kernel, KernelEval, SmoothingKernel};
use crate::neighbours::NeighbourList;
use crate::schedule::RunStatus;
use crate::systems::density::DensityForm;
use crate::systems::gather;
use crate::with_kernel;
use bevy_ecs::prelude::*;
use rayon::prelude::*;

/// Shifting parameters.
#[derive(Resource, Copy, Clone, Debug, PartialEq)]
pub struct ParticleShifting {
    /// `A` in `D = A h |u|max dt` (Skillen et al. use 1-6).
    pub coefficient: f64,
    /// `R`, the weight of the anti-clumping term (0.2 in Sun et al.).
    pub tensile: f64,
    /// Cap on `|delta r|` as a fraction of `h`.
    pub max_fraction: f64,
    /// Carry the velocity to the shifted position with its first-order Taylor expansion,
    /// `u_i += (delta r_i . grad) u_i` (Xu, Stansby & Laurence 2009; Lind et al. 2012). Off
    /// by default: on Taylor-Green it lowers the error at nx 50, t 0.5 (L1 0.028 -> 0.022) but
    /// raises it at nx 25 and at t 2 (VALIDATION.md).
    pub correct_velocity: bool,
}

impl Default for ParticleShifting {
    fn default() -> Self {
        Self {
            coefficient: 2.0,
            tensile: 0.2,
            max_fraction: 0.05,
            correct_velocity: false,
        }
    }
}

/// The energy the shift has put into the fluid since the start (J): shifting moves particles
/// without a force, so the model's energy balance (II.7-II.12) is
/// `E(t) - E(0) = kinetic + mechanical` of this resource, not zero.
///
/// - `kinetic`: `sum_i m_i (u_i . du_i + |du_i|^2 / 2)` of the velocity correction, exact;
/// - `mechanical`: with summation density (II.13), the change of the compression energy,
///   `sum_i m_i (p_i / rho_i^2) d rho_i` with `d rho_i = m_i sum_j grad_i W_ij . (dr_i - dr_j)`,
///   to first order in the shift; with the continuity form the shift leaves `rho_i` and so the
///   compression energy unchanged.
#[derive(Resource, Copy, Clone, Debug, Default, PartialEq)]
pub struct ShiftingWork {
    /// Kinetic energy added by the velocity correction (J).
    pub kinetic: f64,
    /// Compression energy added by moving the particles (J).
    pub mechanical: f64,
}

impl ShiftingWork {
    /// Both parts (J).
    pub fn total(&self) -> f64 {
        self.kinetic + self.mechanical
    }
}

/// Scratch of the shifting system.
#[derive(Default)]
pub struct ShiftScratch<D: Dim> {
    vol: Vec<f64>,
    w_ref: Vec<f64>,
    delta: Vec<D::Vector>,
    vel: Vec<D::Vector>,
    du: Vec<D::Vector>,
    pv2: Vec<f64>,
    work: Vec<f64>,
}

/// `sum_j [1 + R (W_ij / W(dx_i))^4] F_ij r_ij V_j` per particle (m^-1; times `D` in m^2
/// it is the shift in m), with `dx_i = V_i^(1/n)`. `w_ref` is scratch: it receives
/// `W(dx_i)` per particle. On a half list ([`NeighbourList::rebuild_half`]) each pair is
/// visited once and its terms go to both particles.
pub fn shift_sums<D: Dim, K: Kernel>(
    list: &NeighbourList<D>,
    h: f64,
    tensile: f64,
    vol: &[f64],
    w_ref: &mut Vec<f64>,
    out: &mut Vec<D::Vector>,
) {
    let kern = KernelEval::<D, K>::new(h);
    vol.par_iter()
        .with_min_len(256)
        .map(|v| kern.w(v.powf(1.0 / D::N as f64)))
        .collect_into_vec(w_ref);
    let w_ref = &**w_ref;
    let weight = |w: f64, w_ref: f64| {
        let ratio = w / w_ref;
        let r2 = ratio * ratio;
        1.0 + tensile * r2 * r2
    };
    if list.is_half() {
        list.par_scatter(out, |i, out| {
            let mut acc = D::Vector::ZERO;
            list.for_each_neighbour(i, |j, rij| {
                let r = rij.length();
                let (w, f) = (kern.w(r), kern.f(r));
                acc += rij * (weight(w, w_ref[i]) * f * vol[j]);
                out.update(j, |o| *o -= rij * (weight(w, w_ref[j]) * f * vol[i]));
            });
            out.update(i, |o| *o += acc);
        });
        return;
    }
    list.par_compute(out, |i| {
        let mut acc = D::Vector::ZERO;
        list.for_each_neighbour(i, |j, rij| {
            let r = rij.length();
            acc += rij * (weight(kern.w(r), w_ref[i]) * kern.f(r) * vol[j]);
        });
        acc
    });
}

/// `(delta r_i . grad) u_i = sum_j V_j (delta r_i . grad_i W_ij)(u_j - u_i)
/// = sum_j V_j F_ij (delta r_i . r_ij)(u_i - u_j)` (m/s): the first-order change of the velocity
/// field over the shift. Full or half list.
pub fn velocity_corrections<D: Dim, K: Kernel>(
    list: &NeighbourList<D>,
    h: f64,
    vol: &[f64],
    vel: &[D::Vector],
    delta: &[D::Vector],
    out: &mut Vec<D::Vector>,
) {
    let kern = KernelEval::<D, K>::new(h);
    if list.is_half() {
        // The pair's term for `j`, with `r_ji = -r_ij` and `u_j - u_i = -(u_i - u_j)`:
        // `(u_i - u_j) F_ij V_i (delta r_j . r_ij)`.
        list.par_scatter(out, |i, out| {
            let (di, ui) = (delta[i], vel[i]);
            let mut acc = D::Vector::ZERO;
            list.for_each_neighbour(i, |j, rij| {
                let (du, f) = (ui - vel[j], kern.f(rij.length()));
                acc += du * (f * vol[j] * di.dot(rij));
                out.update(j, |o| *o += du * (f * vol[i] * delta[j].dot(rij)));
            });
            out.update(i, |o| *o += acc);
        });
        return;
    }
    list.par_compute(out, |i| {
        let (di, ui) = (delta[i], vel[i]);
        let mut acc = D::Vector::ZERO;
        if di == D::Vector::ZERO {
            return acc;
        }
        list.for_each_neighbour(i, |j, rij| {
            acc += (ui - vel[j]) * (kern.f(rij.length()) * vol[j] * di.dot(rij));
        });
        acc
    });
}

/// Per particle `p_i V_i^2 sum_j grad_i W_ij . (dr_i - dr_j)` (J), with
/// `grad_i W_ij = -F_ij r_ij`: the first-order change of its compression energy when every
/// particle moves by `dr` (summation density). Full or half list: the pair's sum
/// `-F_ij r_ij . (dr_i - dr_j)` is the same from both sides.
pub fn compression_work<D: Dim, K: Kernel>(
    list: &NeighbourList<D>,
    h: f64,
    pv2: &[f64],
    delta: &[D::Vector],
    out: &mut Vec<f64>,
) {
    let kern = KernelEval::<D, K>::new(h);
    if list.is_half() {
        list.par_scatter(out, |i, out| {
            let mut acc = 0.0;
            list.for_each_neighbour(i, |j, rij| {
                let s = kern.f(rij.length()) * rij.dot(delta[i] - delta[j]);
                acc -= s;
                out.update(j, |o| *o -= s);
            });
            out.update(i, |o| *o += acc);
        });
        out.par_iter_mut()
            .zip(pv2)
            .with_min_len(256)
            .for_each(|(o, &p)| *o = if p == 0.0 { 0.0 } else { p * *o });
        return;
    }
    list.par_compute(out, |i| {
        if pv2[i] == 0.0 {
            return 0.0;
        }
        let mut acc = 0.0;
        list.for_each_neighbour(i, |j, rij| {
            acc -= kern.f(rij.length()) * rij.dot(delta[i] - delta[j]);
        });
        pv2[i] * acc
    });
}

/// Shifts the fluid particles (after the closing kick of the step) and, with
/// [`ParticleShifting::correct_velocity`], carries their velocity along.
pub fn shift_particles<D: Dim>(
    shifting: Res<ParticleShifting>,
    list: Res<NeighbourList<D>>,
    kernel: Res<SmoothingKernel>,
    clock: Res<Clock>,
    domain: Res<Domain<D>>,
    density_form: Option<Res<DensityForm>>,
    mut work_done: ResMut<ShiftingWork>,
    ranks: Option<Res<Ranks>>,
    mut status: ResMut<RunStatus>,
    mut particles: Query<
        (
            &DenseIndex,
            &Volume,
            &Mass,
            &Pressure,
            &mut Velocity<D>,
            &mut Position<D>,
        ),
        With<Fluid>,
    >,
    walls: Query<(&DenseIndex, &Volume, &Velocity<D>), (With<Wall>, Without<Fluid>)>,
    mut scratch: Local<ShiftScratch<D>>,
) {
    let ShiftScratch {
        vol,
        w_ref,
        delta,
        vel,
        du,
        pv2,
        work,
    } = &mut *scratch;
    // Walls count in the particle concentration, so the fluid is not drawn into them.
    gather(
        vol,
        list.len(),
        particles
            .iter()
            .map(|(d, v, ..)| (d.0, v.0))
            .chain(walls.iter().map(|(d, v, _)| (d.0, v.0))),
    );
    let u_max = match max_speed(
        &list,
        particles.iter().map(|(d, _, _, _, u, _)| (d.0, u.0)),
        ranks.as_deref(),
    ) {
        Ok(u) => u,
        Err(e) => {
            status.fail(e);
            return;
        }
    };
    let diffusion = shifting.coefficient * kernel.h * u_max * clock.dt;
    if diffusion == 0.0 {
        return;
    }
    with_kernel!(kernel.kind, K => shift_sums::<D, K>(&list, kernel.h, shifting.tensile, vol, w_ref, delta));
    let cap = shifting.max_fraction * kernel.h;
    for (i, dr) in delta.iter_mut().enumerate() {
        if list.is_wall(i) {
            *dr = D::Vector::ZERO;
            continue;
        }
        *dr *= diffusion;
        let len = dr.length();
        if len > cap {
            *dr *= cap / len;
        }
    }
    if shifting.correct_velocity {
        gather(
            vel,
            list.len(),
            particles
                .iter()
                .map(|(d, _, _, _, u, _)| (d.0, u.0))
                .chain(walls.iter().map(|(d, _, u)| (d.0, u.0))),
        );
        with_kernel!(kernel.kind, K => velocity_corrections::<D, K>(&list, kernel.h, vol, vel, delta, du));
    }
    if matches!(density_form.as_deref(), None | Some(DensityForm::Summation)) {
        gather(
            pv2,
            list.len(),
            particles
                .iter()
                .map(|(d, v, _, p, ..)| (d.0, p.0 * v.0 * v.0)),
        );
        with_kernel!(kernel.kind, K => compression_work::<D, K>(&list, kernel.h, pv2, delta, work));
        // Summed in index order: independent of the thread count. Ghosts are another
        // rank's to count.
        work_done.mechanical += owned_sum(&list, work);
    }
    // The kinetic energy of the correction per particle, in `work`'s slots.
    work.clear();
    work.resize(list.len(), 0.0);
    for (d, _, m, _, mut u, mut r) in &mut particles {
        let i = d.0 as usize;
        r.0 = domain.wrap(r.0 + delta[i]);
        if shifting.correct_velocity {
            work[i] = m.0 * (u.0.dot(du[i]) + 0.5 * du[i].length_squared());
            u.0 += du[i];
        }
    }
    work_done.kinetic += owned_sum(&list, work);
}

/// `|u|max` (m/s) over the fluid particles this rank owns (`(dense index, velocity)`), then
/// over the ranks (exact: a maximum), so that every rank shifts with the same strength.
pub(crate) fn max_speed<D: Dim>(
    list: &NeighbourList<D>,
    fluid: impl Iterator<Item = (u32, D::Vector)>,
    ranks: Option<&Ranks>,
) -> crate::error::SphResult<f64> {
    let mut u2_max = [fluid
        .filter(|(d, _)| !list.is_ghost(*d as usize))
        .map(|(_, u)| u.length_squared())
        .fold(0.0, f64::max)];
    if let Some(ranks) = ranks_of(ranks) {
        ranks.max(&mut u2_max)?;
    }
    Ok(u2_max[0].sqrt())
}

/// `sum_i values[i]` over the particles this rank owns, in index order.
pub(crate) fn owned_sum<D: Dim>(list: &NeighbourList<D>, values: &[f64]) -> f64 {
    if list.ghost.is_empty() {
        values.iter().sum()
    } else {
        values
            .iter()
            .zip(&list.ghost)
            .filter(|(_, g)| !**g)
            .map(|(v, _)| v)
            .sum()
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::components::Density;
    use crate::dim::D2;
    use crate::neighbours::find_neighbours;
    use crate::systems::density::summation_density;
    use crate::testing::LatticeWorld;
    use bevy_ecs::system::RunSystemOnce;
    use glam::DVec2;

    /// The relative spread of summation density, after a neighbour search: how disordered
    /// the particles are (0 on a periodic lattice).
    pub(crate) fn density_spread(world: &mut World) -> f64 {
        world.run_system_once(find_neighbours::<D2>).unwrap();
        world.run_system_once(summation_density::<D2>).unwrap();
        let rho: Vec<f64> = world.query::<&Density>().iter(world).map(|r| r.0).collect();
        let mean = rho.iter().sum::<f64>() / rho.len() as f64;
        (rho.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / rho.len() as f64).sqrt() / mean
    }

    fn shifted(world: &mut World, steps: usize) {
        world.insert_resource(ParticleShifting {
            max_fraction: 0.2,
            ..Default::default()
        });
        world.init_resource::<ShiftingWork>();
        world.resource_mut::<Clock>().dt = 0.05;
        for _ in 0..steps {
            density_spread(world);
            world.run_system_once(shift_particles::<D2>).unwrap();
        }
    }

    /// A perfect periodic lattice is a fixed point: the concentration gradient vanishes.
    #[test]
    fn lattice_is_not_moved() {
        let mut world = LatticeWorld::<D2>::new([12, 12], 0.1, 1.5)
            .velocity(|_| DVec2::X)
            .build();
        let before: Vec<DVec2> = world
            .query::<&Position<D2>>()
            .iter(&world)
            .map(|p| p.0)
            .collect();
        shifted(&mut world, 3);
        for (p, q) in world.query::<&Position<D2>>().iter(&world).zip(before) {
            assert!((p.0 - q).length() < 1e-12, "{} moved from {q}", p.0);
        }
    }

    /// On a disordered arrangement shifting makes the particle distribution more uniform: the
    /// spread of summation density falls.
    #[test]
    fn disorder_is_reduced() {
        let mut world = LatticeWorld::<D2>::new([16, 16], 0.1, 1.5)
            .perturbed(0.35, 7)
            .velocity(|_| DVec2::X)
            .build();
        let before = density_spread(&mut world);
        shifted(&mut world, 20);
        let after = density_spread(&mut world);
        assert!(
            after < 0.5 * before,
            "density spread {before:.3e} -> {after:.3e}"
        );
    }

    /// `sum_i m_i (|u_i|^2 / 2 + e(rho_i))` after summation density (J).
    fn energy(world: &mut World) -> f64 {
        use crate::components::{Density, Entropy, Mass};
        use crate::systems::eos::Eos;
        world.run_system_once(find_neighbours::<D2>).unwrap();
        world.run_system_once(summation_density::<D2>).unwrap();
        world
            .run_system_once(crate::systems::eos::equation_of_state::<Eos>)
            .unwrap();
        let rows: Vec<(f64, f64, f64, f64)> = world
            .query::<(&Mass, &Density, &Entropy, &Velocity<D2>)>()
            .iter(world)
            .map(|(m, rho, s, u)| (m.0, rho.0, s.0, u.0.length_squared()))
            .collect();
        let eos = world.resource::<Eos>();
        rows.iter()
            .map(|&(m, rho, s, u2)| m * (0.5 * u2 + eos.energy(rho, s)))
            .sum()
    }

    /// [`ShiftingWork`] is the energy the shift adds: the kinetic part exactly, the
    /// compression part to first order, so the residual of one shift falls 4x when the shift
    /// is halved (second order in `dr`) while the energy change itself halves.
    #[test]
    fn recorded_work_is_the_energy_change() {
        let residual = |dt: f64| {
            let mut world = LatticeWorld::<D2>::new([12, 12], 0.1, 1.5)
                .perturbed(0.2, 3)
                .velocity(|r| DVec2::new((6.0 * r.y).sin(), (5.0 * r.x).cos()))
                .build();
            world.insert_resource(ParticleShifting {
                max_fraction: 1.0,
                correct_velocity: true,
                ..Default::default()
            });
            world.init_resource::<ShiftingWork>();
            world.resource_mut::<Clock>().dt = dt;
            let before = energy(&mut world);
            world.run_system_once(shift_particles::<D2>).unwrap();
            let work = *world.resource::<ShiftingWork>();
            let after = energy(&mut world);
            assert!(work.kinetic != 0.0 && work.mechanical != 0.0, "{work:?}");
            (
                ((after - before) - work.total()).abs(),
                (after - before).abs(),
            )
        };
        let ((coarse, de_coarse), (fine, de_fine)) = (residual(4e-3), residual(2e-3));
        eprintln!(
            "energy change {de_coarse:.3e} -> {de_fine:.3e}, residual {coarse:.3e} -> {fine:.3e}"
        );
        assert!(coarse < 0.15 * de_coarse, "{coarse} of {de_coarse}");
        let order = (coarse / fine).log2();
        assert!((order - 2.0).abs() < 0.25, "residual order {order}");
    }

    /// The velocity correction carries a linear field along: after the shift each interior
    /// particle's velocity is the field at its new position, to the consistency of
    /// `sum_j V_j F_ij r_ij (x) r_ij = I` (II.49), where the uncorrected shift leaves an error
    /// `|A dr|`.
    #[test]
    fn velocity_follows_a_linear_field() {
        let field = |r: DVec2| DVec2::new(0.5 * r.y + 0.2 * r.x, 0.3 * r.x);
        let error = |correct: bool| {
            let mut world = LatticeWorld::<D2>::new([16, 16], 0.1, 2.0)
                .perturbed(0.2, 5)
                .open()
                .velocity(|r| DVec2::new(0.5 * r.y + 0.2 * r.x, 0.3 * r.x))
                .build();
            world.insert_resource(ParticleShifting {
                max_fraction: 1.0,
                correct_velocity: correct,
                ..Default::default()
            });
            world.init_resource::<ShiftingWork>();
            world.resource_mut::<Clock>().dt = 0.02;
            world.run_system_once(find_neighbours::<D2>).unwrap();
            world.run_system_once(summation_density::<D2>).unwrap();
            world.run_system_once(shift_particles::<D2>).unwrap();
            // Interior: a full kernel support (2h = 0.4 m) inside the block.
            world
                .query::<(&Position<D2>, &Velocity<D2>)>()
                .iter(&world)
                .filter(|(r, _)| r.0.min_element() > 0.45 && r.0.max_element() < 1.1)
                .map(|(r, u)| (u.0 - field(r.0)).length())
                .fold(0.0, f64::max)
        };
        let (plain, corrected) = (error(false), error(true));
        eprintln!("max velocity error after the shift: {plain:.3e} -> {corrected:.3e}");
        assert!(plain > 0.0);
        assert!(corrected < 0.05 * plain, "{plain} -> {corrected}");
    }

    /// The half-list forms of the three pair sums give the full lists' values to round-off
    /// (another summation order; 1e-13 of each sum's scale, about 1e-16 per term times the
    /// neighbour count and the terms' cancellation), in 2D and 3D, periodic and open, and the
    /// same bits on 1 and 3 threads.
    #[test]
    fn half_lists_give_the_full_sums() {
        half_against_full::<D2>([23, 19, 1], true);
        half_against_full::<D2>([16, 16, 1], false);
        half_against_full::<crate::dim::D3>([9, 8, 7], true);
    }

    fn half_against_full<D: Dim>(n: [usize; 3], periodic: bool) {
        use crate::dim::Vector as _;
        use crate::kernel::WendlandC2;
        use crate::testing::{SplitMix64, lattice, perturb};
        let dx = 0.1;
        let h = 1.4 * dx;
        let mut pts = lattice::<D>(n, dx);
        perturb(&mut pts, 0.3 * dx, 11);
        let upper = D::Vector::from_slice(&n.map(|k| k as f64 * dx)[..D::N]);
        let domain = if periodic {
            Domain::periodic(D::Vector::ZERO, upper)
        } else {
            Domain::unbounded()
        };
        let ids: Vec<u64> = (0..pts.len() as u64).collect();
        let radius = 2.0 * h;
        let mut full = NeighbourList::<D>::default();
        full.rebuild(&pts, &ids, &domain, radius);
        let mut half = NeighbourList::<D>::default();
        half.rebuild_half(&pts, &ids, &domain, radius);
        let mut rng = SplitMix64::new(3);
        let len = full.len();
        let mut sums = Vec::new();
        crate::systems::density::kernel_sums::<D, WendlandC2>(&full, h, &mut sums);
        let vol: Vec<f64> = sums.iter().map(|s| 1.0 / s).collect();
        let random = |rng: &mut SplitMix64, s: f64| rng.vector::<D::Vector>() * s;
        let vel: Vec<D::Vector> = (0..len).map(|_| random(&mut rng, 1.0)).collect();
        let delta: Vec<D::Vector> = (0..len).map(|_| random(&mut rng, 0.01 * dx)).collect();
        let pv2: Vec<f64> = (0..len).map(|_| rng.uniform()).collect();
        let sums_of = |list: &NeighbourList<D>| {
            let (mut w_ref, mut shift, mut du, mut work) =
                (Vec::new(), Vec::new(), Vec::new(), Vec::new());
            shift_sums::<D, WendlandC2>(list, h, 0.2, &vol, &mut w_ref, &mut shift);
            velocity_corrections::<D, WendlandC2>(list, h, &vol, &vel, &delta, &mut du);
            compression_work::<D, WendlandC2>(list, h, &pv2, &delta, &mut work);
            (shift, du, work)
        };
        let (fs, fu, fw) = sums_of(&full);
        let (hs, hu, hw) = crate::testing::on_threads(1, false, || sums_of(&half));
        let threads3 = crate::testing::on_threads(3, false, || sums_of(&half));
        assert_eq!((&hs, &hu, &hw), (&threads3.0, &threads3.1, &threads3.2));
        // Scales: |F r| V ~ 1 / h per neighbour; |du| ~ F V |dr| r |u|; |work| ~ F r |dr|.
        let max = |v: &[D::Vector]| v.iter().map(|x| x.length()).fold(0.0, f64::max);
        let (s_scale, u_scale) = (max(&fs), max(&fu));
        let w_scale = fw.iter().map(|x| x.abs()).fold(0.0, f64::max);
        assert!(s_scale > 0.0 && u_scale > 0.0 && w_scale > 0.0);
        for i in 0..len {
            assert!(
                (fs[i] - hs[i]).length() <= 1e-13 * s_scale,
                "{i}: {:?} vs {:?}",
                fs[i],
                hs[i]
            );
            assert!(
                (fu[i] - hu[i]).length() <= 1e-13 * u_scale,
                "{i}: {:?} vs {:?}",
                fu[i],
                hu[i]
            );
            assert!(
                (fw[i] - hw[i]).abs() <= 1e-13 * w_scale,
                "{i}: {} vs {}",
                fw[i],
                hw[i]
            );
        }
    }
}
