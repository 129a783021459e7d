//! The 3D Taylor-Green vortex at Re = 1600 (Taylor & Green 1937; Brachet et al. 1983; case C3.5
//! of the International Workshops on High-Order CFD Methods, DeBonis 2013): the standard case of
//! transition from a laminar vortex to decaying turbulence.
//!
//! In the periodic box `[0, 2 pi L)^3`, `L = 1 m`, `U = 1 m/s`, `rho0 = 1 kg/m^3`:
//! `u = U sin(x/L) cos(y/L) cos(z/L)`, `v = -U cos(x/L) sin(y/L) cos(z/L)`, `w = 0`,
//! `p = p0 + (rho0 U^2 / 16)(cos(2x/L) + cos(2y/L))(cos(2z/L) + 2)`, `nu = U L / Re`.
//! The kinetic energy per unit mass `E = 0.125 U^2` at `t = 0`; its dissipation rate
//! `-dE/dt` rises as the vortex sheets roll up and break down, and peaks near `t = 9 L/U` at
//! about `0.0127 U^3/L` in the 512^3 spectral DNS of the workshop (van Rees et al. 2011,
//! DeBonis 2013).
//!
//! Weakly compressible at Mach `U / c0 = 0.1` (the workshop's Mach number); the start sets the
//! masses so that summation density reproduces the exact pressure through the EOS, as in the
//! 2D scene ([`crate::validation::taylor_green`]). [`TaylorGreen3d::default`] is the paper's
//! whole model: summation density, MCG, the entropy equation (II.12) so that the dissipated
//! kinetic energy reappears as heat, on a packed start. Without particle shifting: the weak
//! shift that helps the 2D vortex at Re = 100 acts here as a second, unphysical dissipation
//! (measured at 32^3: by t = 20 its work removes 57% of the initial kinetic energy, and
//! `-dE/dt` peaks 15% above the DNS while the viscous part peaks at 38% of it; VALIDATION.md).

use super::SceneBuild;
use crate::builder::SimulationBuilder;
use crate::components::Mass;
use crate::dim::D3;
use crate::domain::Domain;
use crate::error::SphResult;
use crate::kernel::KernelKind;
use crate::output::OutputConfig;
use crate::simulation::Simulation;
use crate::systems::dissipation::PaperDissipation;
use crate::systems::entropy::EntropyForm;
use crate::systems::eos::WeaklyCompressible;
use crate::systems::shifting::ParticleShifting;
use crate::validation::taylor_green::PackedStart;
use glam::DVec3;
use std::f64::consts::PI;

/// The peak of the dissipation rate `-dE/dt` of the 512^3 spectral DNS at Re = 1600: `(t U / L,
/// -dE/dt L / U^3)`, as reported by van Rees et al. (2011, J. Comput. Phys. 230, 2794) and the
/// workshop summary (DeBonis 2013, AIAA 2013-0382).
pub const SPECTRAL_PEAK: (f64, f64) = (9.0, 0.0127);

/// A 3D Taylor-Green scene.
#[derive(Clone, Debug, PartialEq)]
pub struct TaylorGreen3d {
    /// Particles per side of the box.
    pub n: usize,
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
    /// Particle shifting, if any.
    pub shifting: Option<ParticleShifting>,
    /// The entropy equation (II.12), if any.
    pub entropy: Option<EntropyForm>,
    /// Specific heat `c_v` (J/(kg K)); the temperature at the start is 1 K.
    pub cv: f64,
    /// Random displacement of the starting lattice, as a fraction of `dx`.
    pub perturbation: f64,
    /// Packing iterations ([`crate::scene::relax`]) before the start; 0 keeps the lattice.
    pub relax_iterations: usize,
}

impl Default for TaylorGreen3d {
    fn default() -> Self {
        Self {
            n: 32,
            re: 1600.0,
            c0: 10.0,
            h_over_dx: 1.5,
            kernel: KernelKind::WendlandC2,
            model: PaperDissipation::MonaghanClearyGingold,
            shifting: None,
            entropy: Some(EntropyForm::PairwiseSplit),
            cv: 1.0,
            perturbation: 0.5,
            relax_iterations: 300,
        }
    }
}

impl TaylorGreen3d {
    /// The box side `2 pi L` (m).
    pub fn side(&self) -> f64 {
        2.0 * PI
    }

    /// Particle spacing (m).
    pub fn dx(&self) -> f64 {
        self.side() / self.n as f64
    }

    /// The box volume (m^3).
    pub fn volume(&self) -> f64 {
        self.side().powi(3)
    }

    /// The initial velocity at `r` (m/s).
    pub fn velocity(&self, r: DVec3) -> DVec3 {
        let (sx, cx) = r.x.sin_cos();
        let (sy, cy) = r.y.sin_cos();
        let cz = r.z.cos();
        DVec3::new(sx * cy * cz, -cx * sy * cz, 0.0)
    }

    /// The initial pressure at `r` less `p0` (Pa).
    pub fn pressure(&self, r: DVec3) -> f64 {
        ((2.0 * r.x).cos() + (2.0 * r.y).cos()) * ((2.0 * r.z).cos() + 2.0) / 16.0
    }
}

impl SceneBuild<D3> for TaylorGreen3d {
    fn build_with(
        &self,
        output: Option<OutputConfig>,
        extra: impl FnOnce(SimulationBuilder<D3>) -> SimulationBuilder<D3>,
    ) -> SphResult<Simulation<D3>> {
        let (dx, side) = (self.dx(), self.side());
        let domain = Domain::<D3>::periodic(DVec3::ZERO, DVec3::splat(side));
        let mut b = Simulation::<D3>::builder()
            .name("taylor_green_3d")
            .domain(domain.clone())
            .kernel(self.kernel, self.h_over_dx * dx)
            .eos(WeaklyCompressible::linear(1.0, self.c0).with_thermal(self.cv, 1.0, 0.0))
            .paper_dissipation(self.model, 1.0 / self.re);
        if let Some(s) = self.shifting {
            b = b.particle_shifting(s);
        }
        if let Some(e) = self.entropy {
            b = b.entropy(e);
        }
        let mut sim = super::finish(b, output, extra)?;
        let start = PackedStart {
            counts: [self.n; 3],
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
            |r| self.velocity(r),
            |r| self.pressure(r),
        )?;
        sim.initialize()?;
        Ok(sim)
    }
}

/// The fluid's total mass (kg): the kinetic energy per unit mass `E = kinetic / mass` is the
/// reference's `E` (per unit volume at `rho0 = 1`), independent of how the start's masses were
/// calibrated.
pub fn total_mass(sim: &mut Simulation<D3>) -> f64 {
    let world = sim.world_mut();
    world.query::<&Mass>().iter(world).map(|m| m.0).sum()
}

/// `-dE/dt` from samples `(t, E)` by central differences (one-sided at the ends), as
/// `(t, rate)`.
pub fn dissipation_rate(samples: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let n = samples.len();
    (0..n)
        .filter_map(|i| {
            let (a, b) = (i.saturating_sub(1), (i + 1).min(n - 1));
            (b > a).then(|| {
                let (ta, ea) = samples[a];
                let (tb, eb) = samples[b];
                (samples[i].0, -(eb - ea) / (tb - ta))
            })
        })
        .collect()
}

/// The largest value of `(t, y)` samples and its time, refined by the parabola through it and
/// its two neighbours.
pub fn peak(samples: &[(f64, f64)]) -> Option<(f64, f64)> {
    let (i, _) = samples
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.1.total_cmp(&b.1.1))?;
    if i == 0 || i + 1 == samples.len() {
        return Some(samples[i]);
    }
    let ((t0, y0), (t1, y1), (t2, y2)) = (samples[i - 1], samples[i], samples[i + 1]);
    // Vertex of the parabola through three points.
    let d = (t0 - t1) * (t0 - t2) * (t1 - t2);
    let a = (t2 * (y1 - y0) + t1 * (y0 - y2) + t0 * (y2 - y1)) / d;
    let b = (t2 * t2 * (y0 - y1) + t1 * t1 * (y2 - y0) + t0 * t0 * (y1 - y2)) / d;
    let c = (t1 * t2 * (t1 - t2) * y0 + t2 * t0 * (t2 - t0) * y1 + t0 * t1 * (t0 - t1) * y2) / d;
    if a >= 0.0 {
        return Some(samples[i]);
    }
    let tv = -b / (2.0 * a);
    Some((tv, c - b * b / (4.0 * a)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_peak_of_a_sampled_parabola_is_its_vertex() {
        let s: Vec<(f64, f64)> = (0..20)
            .map(|i| {
                let t = 0.5 * i as f64;
                (t, 3.0 - 0.2 * (t - 4.3).powi(2))
            })
            .collect();
        let (t, y) = peak(&s).unwrap();
        assert!(
            (t - 4.3).abs() < 1e-12 && (y - 3.0).abs() < 1e-12,
            "{t} {y}"
        );
    }

    #[test]
    fn the_rate_of_a_sampled_exponential_is_its_derivative_to_second_order() {
        let err = |dt: f64| {
            let s: Vec<(f64, f64)> = (0..=(2.0 / dt) as usize)
                .map(|i| (i as f64 * dt, (-(i as f64) * dt).exp()))
                .collect();
            let r = dissipation_rate(&s);
            let mid = &r[r.len() / 2];
            (mid.1 - (-mid.0).exp()).abs()
        };
        let order = (err(0.1) / err(0.05)).log2();
        assert!((order - 2.0).abs() < 0.05, "{order}");
    }

    #[test]
    fn the_start_has_the_reference_energy_and_no_net_momentum() {
        // A stiff EOS: the start's masses carry `1 + p / c0^2`, which at Mach 0.1 moves E(0) by
        // -3e-3 (pressure is low where the speed is high); here by 3e-7.
        let scene = TaylorGreen3d {
            n: 8,
            c0: 1000.0,
            relax_iterations: 0,
            perturbation: 0.0,
            shifting: None,
            ..Default::default()
        };
        let mut sim = scene.build(None).unwrap();
        let d = sim.diagnostics().clone();
        // The lattice quadrature of the mean of (u^2 + v^2) / 2 is exact for these modes.
        let e = d.kinetic / total_mass(&mut sim);
        assert!((e - 0.125).abs() < 1e-6 * 0.125, "E(0) = {e}");
        assert!(d.momentum.length() < 1e-12, "{:?}", d.momentum);
    }
}
