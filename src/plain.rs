//! The step of the full model written over plain arrays, without the ECS: the speed limit
//! the ECS step is measured against (`examples/bench/`, `ecs_over_plain`).
//!
//! Same algorithm and the same pair loops as the systems (neighbour list, summation density,
//! EOS, pressure II.19, MCG II.43 with pairwise-split heating II.12, kick-drift-kick with the
//! predicted velocity, energy and momentum sums), with the state kept as structure-of-arrays
//! permuted into the neighbour list's cell order after each rebuild, so the pair loops read
//! it directly and nothing is gathered or scattered. With a fixed `dt` it reproduces the
//! ECS [`Simulation`](crate::simulation::Simulation) of the same scene bit for bit (tested),
//! which makes the timing comparison one of overhead alone.

use crate::dim::{Dim, Vector};
use crate::domain::Domain;
use crate::kernel::SmoothingKernel;
use crate::neighbours::NeighbourList;
use crate::state::StateArrays;
use crate::systems::density::{half_kernel_sums, kernel_sums};
use crate::systems::dissipation::MonaghanClearyGingold;
use crate::systems::dissipation::fused::{
    half_pressure_dissipation_sums, pressure_dissipation_sums,
};
use crate::systems::dissipation::{Unweighted, WallPairs};
use crate::systems::eos::Eos;
use crate::with_kernel;

/// A periodic or open fluid scene as plain arrays.
pub struct PlainStep<D: Dim> {
    /// The integrator state (positions, velocities, entropies, forces, entropy rates,
    /// densities), in the storage order (the cell order of the last rebuild).
    pub state: StateArrays<D>,
    /// Masses (kg).
    pub mass: Vec<f64>,
    /// Ids.
    pub id: Vec<u64>,
    /// Volumes (m^n).
    pub volume: Vec<f64>,
    /// Pressures (Pa).
    pub pressure: Vec<f64>,
    /// Kinetic energy after the last step (J).
    pub kinetic: f64,
    /// Internal energy after the last step (J).
    pub internal: f64,
    /// Linear momentum after the last step (kg m/s).
    pub momentum: D::Vector,
    /// Largest speed after the last step (m/s).
    pub max_speed: f64,
    /// Time (s).
    pub time: f64,
    list: NeighbourList<D>,
    domain: Domain<D>,
    kernel: SmoothingKernel,
    eos: Eos,
    model: MonaghanClearyGingold,
    half_velocity: Vec<D::Vector>,
    half_entropy: Vec<f64>,
    temperature: Vec<f64>,
    // Scratch, reused every step.
    sums: Vec<f64>,
    pv2: Vec<f64>,
    vel: Vec<(D::Vector, f64)>,
    forces: Vec<(D::Vector, (D::Vector, f64))>,
    spare: StateArrays<D>,
    perm_v: Vec<D::Vector>,
    perm_f: Vec<f64>,
    perm_u: Vec<u64>,
    ready: bool,
    half: bool,
}

impl<D: Dim> PlainStep<D> {
    /// A scene of particles at `position` (m) with velocities (m/s), masses (kg) and zero
    /// entropy; MCG with shear viscosity `mu` (Pa s).
    pub fn new(
        position: Vec<D::Vector>,
        velocity: Vec<D::Vector>,
        mass: Vec<f64>,
        domain: Domain<D>,
        kernel: SmoothingKernel,
        eos: Eos,
        mu: f64,
    ) -> Self {
        let n = position.len();
        Self {
            id: (0..n as u64).collect(),
            half_velocity: velocity.clone(),
            state: StateArrays {
                position,
                velocity,
                entropy: vec![0.0; n],
                force: vec![D::Vector::ZERO; n],
                entropy_rate: vec![0.0; n],
                density: vec![0.0; n],
            },
            half_entropy: vec![0.0; n],
            mass,
            volume: vec![0.0; n],
            pressure: vec![0.0; n],
            temperature: vec![0.0; n],
            kinetic: 0.0,
            internal: 0.0,
            momentum: D::Vector::ZERO,
            max_speed: 0.0,
            time: 0.0,
            list: NeighbourList::default(),
            domain,
            kernel,
            eos,
            model: MonaghanClearyGingold::new(mu),
            sums: Vec::new(),
            pv2: Vec::new(),
            vel: Vec::new(),
            forces: Vec::new(),
            spare: StateArrays::default(),
            perm_v: Vec::new(),
            perm_f: Vec::new(),
            perm_u: Vec::new(),
            ready: false,
            half: false,
        }
    }

    /// Each pair once: a half neighbour list
    /// ([`NeighbourList::rebuild_half`]) and the density and force passes that add each
    /// pair's terms to both particles (`half_kernel_sums`, `half_pressure_dissipation_sums`).
    /// The same step to round-off (another summation order), for any thread count the same
    /// bits.
    pub fn with_half_list(mut self, half: bool) -> Self {
        self.half = half;
        self
    }

    /// Number of particles.
    pub fn len(&self) -> usize {
        self.state.position.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.state.position.is_empty()
    }

    /// Stored neighbour pairs of the last rebuild.
    pub fn pair_count(&self) -> usize {
        self.list.pair_count()
    }

    /// One step of `dt` (s); the first call evaluates the initial forces first.
    pub fn step(&mut self, dt: f64) {
        if !self.ready {
            self.evaluate();
            self.ready = true;
        }
        let half = 0.5 * dt;
        for i in 0..self.len() {
            let du = self.state.force[i] * (half / self.mass[i]);
            let ds = half * self.state.entropy_rate[i];
            self.half_velocity[i] = self.state.velocity[i] + du;
            self.half_entropy[i] = self.state.entropy[i] + ds;
            self.state.position[i] = self
                .domain
                .wrap(self.state.position[i] + self.half_velocity[i] * dt);
            self.state.velocity[i] = self.half_velocity[i] + du;
            self.state.entropy[i] = self.half_entropy[i] + ds;
        }
        self.evaluate();
        for i in 0..self.len() {
            self.state.velocity[i] =
                self.half_velocity[i] + self.state.force[i] * (half / self.mass[i]);
            self.state.entropy[i] = self.half_entropy[i] + half * self.state.entropy_rate[i];
        }
        self.time += dt;
        self.sums_of_state();
    }

    /// Neighbours, density, EOS, forces and entropy rates at the current state.
    fn evaluate(&mut self) {
        let (points, ids, radius) = (&self.state.position, &self.id, self.kernel.radius());
        if self.half {
            self.list.rebuild_half(points, ids, &self.domain, radius);
        } else {
            self.list.rebuild(points, ids, &self.domain, radius);
        }
        self.permute();
        let (list, h, half) = (&self.list, self.kernel.h, self.half);
        if half {
            with_kernel!(self.kernel.kind, K => half_kernel_sums::<D, K>(list, h, &mut self.sums));
        } else {
            with_kernel!(self.kernel.kind, K => kernel_sums::<D, K>(list, h, &mut self.sums));
        }
        for i in 0..self.len() {
            let s = self.sums[i];
            self.volume[i] = 1.0 / s;
            self.state.density[i] = self.mass[i] * s;
            let st = self.eos.state(self.state.density[i], self.state.entropy[i]);
            self.pressure[i] = st.pressure;
            self.temperature[i] = st.temperature;
        }
        self.pv2.clear();
        self.pv2.extend(
            self.pressure
                .iter()
                .zip(&self.volume)
                .map(|(p, v)| p * v * v),
        );
        self.vel.clear();
        self.vel.extend(
            self.state
                .velocity
                .iter()
                .zip(&self.volume)
                .map(|(u, v)| (*u, *v)),
        );
        let model = self.model;
        // Pressure (II.19) and MCG (II.43) in one pass, as the systems run them by default.
        if half {
            with_kernel!(self.kernel.kind, K => half_pressure_dissipation_sums::<D, K, MonaghanClearyGingold>(
                list, h, model, &self.pv2, &self.vel, &mut self.forces));
        } else {
            with_kernel!(self.kernel.kind, K => pressure_dissipation_sums::<D, K, MonaghanClearyGingold, _>(
                list, h, model, &Unweighted, &self.pv2, &self.vel, WallPairs::None, &[], &mut self.forces));
        }
        for i in 0..self.len() {
            let (p, (q, heat)) = self.forces[i];
            self.state.force[i] = p + q;
            self.state.entropy_rate[i] = heat / (self.mass[i] * self.temperature[i]);
        }
    }

    /// Puts every state array into the new cell order (slot `dense[k]` gets element `k`).
    fn permute(&mut self) {
        let dense = &self.list.dense;
        fn apply<T: Copy + Default>(v: &mut Vec<T>, dense: &[u32], tmp: &mut Vec<T>) {
            tmp.clear();
            tmp.resize(v.len(), T::default());
            for (k, &d) in dense.iter().enumerate() {
                tmp[d as usize] = v[k];
            }
            std::mem::swap(v, tmp);
        }
        self.state.scatter(dense, &mut self.spare);
        apply(&mut self.half_velocity, dense, &mut self.perm_v);
        for v in [&mut self.half_entropy, &mut self.mass] {
            apply(v, dense, &mut self.perm_f);
        }
        apply(&mut self.id, dense, &mut self.perm_u);
    }

    fn sums_of_state(&mut self) {
        let (mut k, mut e, mut p, mut umax) = (0.0, 0.0, D::Vector::ZERO, 0.0f64);
        let e_ref = self.eos.reference_energy();
        for i in 0..self.len() {
            let (m, u) = (self.mass[i], self.state.velocity[i]);
            let u2 = u.length_squared();
            k += 0.5 * m * u2;
            e += m
                * (self
                    .eos
                    .energy(self.state.density[i], self.state.entropy[i])
                    - e_ref);
            p += u * m;
            umax = umax.max(u2);
        }
        self.kinetic = k;
        self.internal = e;
        self.momentum = p;
        self.max_speed = umax.sqrt();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::components::{ParticleId, Position, Velocity};
    use crate::dim::D2;
    use crate::kernel::KernelKind;
    use crate::simulation::Simulation;
    use crate::systems::entropy::EntropyForm;
    use crate::systems::eos::WeaklyCompressible;
    use crate::systems::timestep::TimeStepping;
    use crate::testing::{SplitMix64, lattice, perturb};
    use glam::DVec2;

    /// With a fixed dt, the plain step and the ECS simulation of the same scene agree bit for
    /// bit: same pair loops, same order, so the benchmark's ratio measures overhead only.
    #[test]
    fn plain_step_reproduces_the_ecs_step_bit_for_bit() {
        let (n, dx, dt) = (20, 0.05, 1e-3);
        let kernel = SmoothingKernel::new(KernelKind::WendlandC2, 1.3 * dx);
        let domain = Domain::<D2>::periodic(DVec2::ZERO, DVec2::ONE);
        let eos = WeaklyCompressible::linear(1.0, 10.0);
        let mut pts = lattice::<D2>([n, n, 1], dx);
        perturb(&mut pts, 0.1 * dx, 3);
        let mut rng = SplitMix64::new(4);
        let vel: Vec<DVec2> = pts.iter().map(|_| rng.vector::<DVec2>() * 0.5).collect();
        let mu = 1e-2;
        let mut sim = Simulation::<D2>::builder()
            .domain(domain.clone())
            .kernel(kernel.kind, kernel.h)
            .eos(eos)
            .dissipation(MonaghanClearyGingold::new(mu))
            .entropy(EntropyForm::PairwiseSplit)
            .time_stepping(TimeStepping {
                fixed: Some(dt),
                ..Default::default()
            })
            .build()
            .unwrap();
        let v2 = vel.clone();
        sim.spawn_fluid(&pts, dx, |_| DVec2::ZERO);
        let world = sim.world_mut();
        for (id, mut u) in world
            .query::<(&ParticleId, &mut Velocity<D2>)>()
            .iter_mut(world)
        {
            u.0 = v2[id.0 as usize];
        }
        let mass = vec![dx * dx; pts.len()];
        let (pts0, vel0) = (pts.clone(), vel.clone());
        let mut plain = PlainStep::<D2>::new(pts, vel, mass, domain, kernel, Eos::new(eos), mu);
        for _ in 0..10 {
            sim.step().unwrap();
            plain.step(dt);
        }
        let world = sim.world_mut();
        let mut ecs: Vec<(u64, DVec2, DVec2)> = world
            .query::<(&ParticleId, &Position<D2>, &Velocity<D2>)>()
            .iter(world)
            .map(|(id, r, u)| (id.0, r.0, u.0))
            .collect();
        ecs.sort_by_key(|p| p.0);
        let mut lean: Vec<(u64, DVec2, DVec2)> = (0..plain.len())
            .map(|i| {
                (
                    plain.id[i],
                    plain.state.position[i],
                    plain.state.velocity[i],
                )
            })
            .collect();
        lean.sort_by_key(|p| p.0);
        assert_eq!(ecs, lean);
        // Each pair once: the same step to round-off, and the same bits on 1 and 2 threads.
        let half = |threads: usize| {
            let mass = vec![dx * dx; pts0.len()];
            let mut p = PlainStep::<D2>::new(
                pts0.clone(),
                vel0.clone(),
                mass,
                Domain::<D2>::periodic(DVec2::ZERO, DVec2::ONE),
                kernel,
                Eos::new(eos),
                mu,
            )
            .with_half_list(true);
            crate::testing::on_threads(threads, false, || (0..10).for_each(|_| p.step(dt)));
            let mut s: Vec<(u64, DVec2, DVec2)> = (0..p.len())
                .map(|i| (p.id[i], p.state.position[i], p.state.velocity[i]))
                .collect();
            s.sort_by_key(|p| p.0);
            (s, p.momentum)
        };
        let (one, momentum) = half(1);
        assert_eq!(one, half(2).0);
        let umax = lean.iter().map(|p| p.2.length()).fold(0.0, f64::max);
        for (a, b) in one.iter().zip(&lean) {
            assert!((a.1 - b.1).length() < 1e-12, "{:?} vs {:?}", a.1, b.1);
            assert!(
                (a.2 - b.2).length() < 1e-10 * umax,
                "{:?} vs {:?}",
                a.2,
                b.2
            );
        }
        // Pairwise antisymmetric forces: momentum stays at its initial value.
        let p0 = vel0.iter().fold(DVec2::ZERO, |t, u| t + *u * (dx * dx));
        assert!((momentum - p0).length() < 1e-14 * umax * dx * dx * n as f64);
        // The diagnostics use compensated sums in another order: equal to round-off.
        let k = sim.diagnostics().kinetic;
        assert!(
            (k - plain.kinetic).abs() < 1e-14 * k,
            "{k} vs {}",
            plain.kinetic
        );
    }
}
