//! The 2D Taylor-Green vortex in the periodic unit box (Taylor & Green 1937; the weakly-compressible set-up of SPHERIC test 22).
//!
//! `u = -U e^{bt} cos(2 pi x) sin(2 pi y)`, `v = U e^{bt} sin(2 pi x) cos(2 pi y)`,
//! `p = -(U^2 e^{2bt} / 4)(cos 4 pi x + cos 4 pi y)`, `b = -8 pi^2 / Re`, with `U = 1 m/s`,
//! `rho0 = 1 kg/m^2`, `L = 1 m`. The start is weakly-compressible-consistent: masses are set
//! so that summation density reproduces the exact pressure through the EOS.
//!
//! [`TaylorGreen::default`] is the most accurate configuration measured (the paper's model
//! with the entropy equation, plus particle shifting);
//! [`TaylorGreen::plain`] is the paper's model as it stands, without shifting.

use super::SceneBuild;
use crate::builder::SimulationBuilder;
use crate::components::{Mass, Position, Velocity};
use crate::dim::{D2, Dim};
use crate::domain::Domain;
use crate::error::SphResult;
use crate::kernel::KernelKind;
use crate::output::OutputConfig;
use crate::simulation::Simulation;
use crate::systems::checks::StabilityChecks;
use crate::systems::dissipation::PaperDissipation;
use crate::systems::entropy::EntropyForm;
use crate::systems::eos::WeaklyCompressible;
use crate::systems::shifting::{ConsistentShifting, ParticleShifting, TransportVelocity};
use glam::DVec2;
use std::f64::consts::PI;

/// A Taylor-Green scene.
#[derive(Clone, Debug, PartialEq)]
pub struct TaylorGreen {
    /// Particles per side.
    pub nx: usize,
    /// Reynolds number `U L / nu`.
    pub re: f64,
    /// Sound speed (m/s).
    pub c0: f64,
    /// `h / dx`.
    pub h_over_dx: f64,
    /// Kernel.
    pub kernel: KernelKind,
    /// Dissipation model.
    pub model: PaperDissipation,
    /// Weight the dissipation's pairs with the fourth-moment correction
    /// ([`FourthMomentCorrected`](crate::systems::dissipation::FourthMomentCorrected)).
    pub fourth_moment: bool,
    /// Background pressure (Pa).
    pub background_pressure: f64,
    /// The pressure force with Bonet & Lok's (1999) kernel-gradient correction
    /// ([`BonetLok1999`](crate::systems::pressure::BonetLok1999)) instead of II.19 as written.
    pub kernel_correction: bool,
    /// Particle shifting, if any.
    pub shifting: Option<ParticleShifting>,
    /// The transport-velocity formulation (Adami et al. 2013), if any: another shifting
    /// method, which takes the place of [`shifting`](Self::shifting).
    pub transport: Option<TransportVelocity>,
    /// Consistent shifting (Sun et al. 2019), if any: another shifting method, which takes
    /// the place of [`shifting`](Self::shifting).
    pub consistent: Option<ConsistentShifting>,
    /// The entropy equation (II.12), if any: with it the kinetic energy the dissipation
    /// removes reappears as internal energy.
    pub entropy: Option<EntropyForm>,
    /// Specific heat `c_v` (J/(kg K)); the temperature at the start is 1 K, so the internal
    /// energy's change is of the order of the kinetic energy.
    pub cv: f64,
    /// Stability checks.
    pub checks: StabilityChecks,
    /// Random displacement of the starting lattice, as a fraction of `dx`.
    pub perturbation: f64,
    /// Packing iterations ([`crate::scene::relax`]) applied to the (perturbed) lattice before
    /// the start; 0 keeps it as it is.
    pub relax_iterations: usize,
}

impl Default for TaylorGreen {
    fn default() -> Self {
        Self {
            nx: 50,
            re: 100.0,
            c0: 10.0,
            h_over_dx: 2.0,
            kernel: KernelKind::WendlandC2,
            model: PaperDissipation::MonaghanClearyGingold,
            fourth_moment: false,
            background_pressure: 0.0,
            kernel_correction: false,
            shifting: Some(ParticleShifting {
                coefficient: 0.25,
                ..Default::default()
            }),
            transport: None,
            consistent: None,
            entropy: Some(EntropyForm::PairwiseSplit),
            cv: 1.0,
            checks: StabilityChecks::default(),
            perturbation: 0.5,
            relax_iterations: 1000,
        }
    }
}

impl TaylorGreen {
    /// The paper's model alone (no shifting) on the packed start.
    pub fn packed() -> Self {
        Self {
            shifting: None,
            ..Self::default()
        }
    }

    /// The paper's model alone started on the regular lattice (no perturbation, no packing).
    pub fn lattice() -> Self {
        Self {
            perturbation: 0.0,
            relax_iterations: 0,
            ..Self::packed()
        }
    }

    /// The regular-lattice start with particle shifting (A = 12), the best configuration
    /// measured before the packed start.
    pub fn shifting() -> Self {
        Self {
            shifting: Some(ParticleShifting {
                coefficient: 12.0,
                ..Default::default()
            }),
            ..Self::lattice()
        }
    }

    /// `b = -8 pi^2 / Re` (1/s): velocities decay as `e^{bt}`, kinetic energy as `e^{2bt}`.
    pub fn decay_rate(&self) -> f64 {
        -8.0 * PI * PI / self.re
    }

    /// The exact velocity at `r` and time `t` (m/s).
    pub fn velocity(&self, r: DVec2, t: f64) -> DVec2 {
        let (x, y) = (2.0 * PI * r.x, 2.0 * PI * r.y);
        DVec2::new(-x.cos() * y.sin(), x.sin() * y.cos()) * (self.decay_rate() * t).exp()
    }

    /// The exact pressure at `r`, `t = 0` (Pa).
    pub fn pressure(&self, r: DVec2) -> f64 {
        -0.25 * ((4.0 * PI * r.x).cos() + (4.0 * PI * r.y).cos())
    }

    /// `L1 = mean | |u_i| - |u_exact(r_i, t)| | / mean |u_exact|` at the simulation's time.
    pub fn l1_error(&self, sim: &mut Simulation<D2>) -> f64 {
        let t = sim.clock().time;
        let world = sim.world_mut();
        let (mut num, mut den) = (0.0, 0.0);
        for (r, u) in world.query::<(&Position<D2>, &Velocity<D2>)>().iter(world) {
            let ue = self.velocity(r.0, t).length();
            num += (u.0.length() - ue).abs();
            den += ue;
        }
        num / den
    }
}

impl SceneBuild<D2> for TaylorGreen {
    fn build_with(
        &self,
        output: Option<OutputConfig>,
        extra: impl FnOnce(SimulationBuilder<D2>) -> SimulationBuilder<D2>,
    ) -> SphResult<Simulation<D2>> {
        let dx = 1.0 / self.nx as f64;
        let mut b = Simulation::<D2>::builder()
            .name("taylor_green")
            .domain(Domain::periodic(DVec2::ZERO, DVec2::ONE))
            .kernel(self.kernel, self.h_over_dx * dx)
            .eos(
                WeaklyCompressible::linear(1.0, self.c0)
                    .with_background_pressure(self.background_pressure)
                    .with_thermal(self.cv, 1.0, 0.0),
            )
            .stability(self.checks);
        b = if self.fourth_moment {
            b.add_boxed_plugin(self.model.corrected_plugin(1.0 / self.re))
        } else {
            b.paper_dissipation(self.model, 1.0 / self.re)
        };
        if self.kernel_correction {
            b = b.add_plugin(crate::systems::pressure::BonetLok1999);
        }
        if let Some(s) = self.shifting {
            b = b.particle_shifting(s);
        }
        if let Some(t) = self.transport {
            b = b.add_plugin(t);
        }
        if let Some(c) = self.consistent {
            b = b.add_plugin(c);
        }
        if let Some(e) = self.entropy {
            b = b.entropy(e);
        }
        let mut sim = super::finish(b, output, extra)?;
        let domain = Domain::<D2>::periodic(DVec2::ZERO, DVec2::ONE);
        let start = PackedStart {
            counts: [self.nx, self.nx, 1],
            dx,
            kernel: self.kernel,
            h_over_dx: self.h_over_dx,
            perturbation: self.perturbation,
            relax_iterations: self.relax_iterations,
        };
        start.spawn(
            &mut sim,
            &domain,
            self.c0,
            |r| self.velocity(r, 0.0),
            |r| self.pressure(r),
        )?;
        sim.initialize()?;
        Ok(sim)
    }
}

/// The start shared by the Taylor-Green scenes: a lattice perturbed by `perturbation * dx`
/// (seeded), packed by `relax_iterations` of [`crate::scene::relax`], spawned with the given
/// velocity, masses calibrated to `rho0 = 1` and then scaled by `1 + p / c0^2`, so that
/// summation density reproduces the exact pressure through the linear EOS.
pub(crate) struct PackedStart {
    pub counts: [usize; 3],
    pub dx: f64,
    pub kernel: KernelKind,
    pub h_over_dx: f64,
    pub perturbation: f64,
    pub relax_iterations: usize,
}

/// The seed of the start's perturbation.
const SEED: u64 = 12345;

impl PackedStart {
    pub fn spawn<D: Dim>(
        &self,
        sim: &mut Simulation<D>,
        domain: &Domain<D>,
        c0: f64,
        velocity: impl Fn(D::Vector) -> D::Vector,
        pressure: impl Fn(D::Vector) -> f64,
    ) -> SphResult<()> {
        let dx = self.dx;
        let total = crate::scene::lattice_len::<D>(self.counts);
        sim.check_memory_budget(total, dx)?;
        // Only this rank's share of the lattice, with the displacements the whole lattice's
        // points get, packed with the other ranks' (each rank holds its part and a halo).
        let range = sim.share().range(total);
        let mut points = crate::scene::lattice_range::<D>(self.counts, dx, range.clone());
        crate::testing::perturb_from(&mut points, self.perturbation * dx, SEED, range.start);
        for p in &mut points {
            *p = domain.wrap(*p);
        }
        if self.relax_iterations > 0 {
            let kernel = crate::kernel::SmoothingKernel::new(self.kernel, self.h_over_dx * dx);
            crate::scene::relax_share::<D>(
                &mut points,
                range.start as u64,
                domain,
                &kernel,
                dx,
                self.relax_iterations,
                sim.ranks(),
            )?;
        }
        let first = range.start;
        sim.spawn_fluid_from(first as u64, &points, dx, velocity);
        drop(points);
        sim.calibrate_masses(1.0)?;
        let c2 = c0 * c0;
        let world = sim.world_mut();
        for (r, mut m) in world.query::<(&Position<D>, &mut Mass)>().iter_mut(world) {
            m.0 *= 1.0 + pressure(r.0) / c2;
        }
        Ok(())
    }
}

/// Least-squares slope of `ln y` against `t` over the samples (1/s).
pub fn log_slope(samples: &[(f64, f64)]) -> f64 {
    let n = samples.len() as f64;
    let tm = samples.iter().map(|s| s.0).sum::<f64>() / n;
    let lm = samples.iter().map(|s| s.1.ln()).sum::<f64>() / n;
    samples
        .iter()
        .map(|s| (s.0 - tm) * (s.1.ln() - lm))
        .sum::<f64>()
        / samples.iter().map(|s| (s.0 - tm).powi(2)).sum::<f64>()
}
