//! Sloshing in a rectangular tank under harmonic horizontal excitation: water `h` deep in a
//! closed tank `L` wide, the tank (one wall body) displaced by `X(t) = A (1 - cos(omega t))`
//! from rest.
//!
//! Linear theory (potential flow in the tank's frame, Faltinsen & Timokha, *Sloshing*, 2009,
//! ch. 5): with `x` from the left wall, the elevation is `eta(x, t) = sum_n beta_n(t) cos(k_n x)`,
//! `k_n = n pi / L`, `omega_n^2 = g k_n tanh(k_n h)`, and only odd modes are forced:
//!
//! `beta_n'' + 2 gamma_n beta_n' + omega_n^2 beta_n = 4 L omega_n^2 / (n^2 pi^2 g) X''(t)`,
//!
//! from the tank's inertial force `-X''` projected on the mode (`x = L/2 - sum_(n odd)
//! 4 L / (n pi)^2 cos(k_n x)`). `gamma_n = 2 nu k_n^2` is the viscous damping of a free-slip
//! mode (Lamb 1932, §348), with the scene's kinematic viscosity `nu`. Started from rest with a
//! flat surface, each mode is the damped oscillator's closed-form response (transient and
//! steady); its quasi-static limit is the tilted surface `eta(0) = X'' L / (2 g)`.
//!
//! Measured in the tank's frame, from the fluid's mass (so that no surface has to be
//! reconstructed): the first mode's amplitude `beta_1 = (2 / (L rho0)) sum_i m_i cos(k_1 xi_i)`
//! less its initial value, and the elevation at the left wall smoothed by a Wendland window of
//! radius `R` touching the wall, `eta_R = (1 / rho0) sum_i m_i w(xi_i - R)` less its initial
//! value, against the same window applied to the series.

use super::SceneBuild;
use crate::builder::SimulationBuilder;
use crate::components::{Fluid, Mass, Position};
use crate::dim::D2;
use crate::domain::Domain;
use crate::error::SphResult;
use crate::kernel::{KernelKind, SmoothingKernel};
use crate::output::OutputConfig;
use crate::scene::{CLOSED, Tank, spawn_tank, wall_layers_for};
use crate::simulation::Simulation;
use crate::systems::density::antuono2010::Antuono2010;
use crate::systems::eos::WeaklyCompressible;
use crate::systems::walls::motion::{HarmonicTranslation, PrescribedMotion, WallMotion};
use crate::systems::walls::penetration::WallPenetration;
use crate::systems::walls::{WallBoundary, WallSlip};
use crate::validation::hydrostatic::hydrostatic_start;
use bevy_ecs::prelude::With;
use glam::DVec2;
use std::f64::consts::PI;

/// A sloshing-tank scene.
#[derive(Clone, Debug, PartialEq)]
pub struct SloshingTank {
    /// Tank width `L` (m).
    pub width: f64,
    /// Water depth `h` (m).
    pub depth: f64,
    /// Tank height (m): closed by a lid there.
    pub height: f64,
    /// Particles across the width.
    pub n: usize,
    /// `h_kernel / dx`.
    pub h_over_dx: f64,
    /// Excitation amplitude `A` (m).
    pub amplitude: f64,
    /// Excitation frequency over the first mode's, `omega / omega_1`.
    pub frequency_ratio: f64,
    /// Gravity (m/s^2).
    pub g: f64,
    /// Density (kg/m^2).
    pub rho0: f64,
    /// Sound speed over `sqrt(g h)`.
    pub mach_factor: f64,
    /// Artificial-viscosity coefficient `alpha`: `nu = alpha h_kernel c0 / 8` through MCG.
    pub alpha: f64,
    /// Density-diffusion coefficient `delta` (Antuono et al. 2010).
    pub delta: f64,
    /// Fluid particles found inside a wall: put back and counted by default (impacts on the
    /// lid at large amplitude).
    pub penetration: WallPenetration,
}

impl Default for SloshingTank {
    fn default() -> Self {
        Self {
            width: 1.0,
            depth: 0.5,
            height: 1.0,
            n: 40,
            h_over_dx: 2.0,
            amplitude: 0.002,
            frequency_ratio: 0.9,
            g: 9.81,
            rho0: 1000.0,
            mach_factor: 10.0,
            alpha: 0.01,
            delta: 0.1,
            penetration: WallPenetration::PushOut,
        }
    }
}

impl SloshingTank {
    /// Particle spacing (m).
    pub fn dx(&self) -> f64 {
        self.width / self.n as f64
    }

    /// Sound speed (m/s).
    pub fn c0(&self) -> f64 {
        self.mach_factor * (self.g * self.depth).sqrt()
    }

    /// The kinematic viscosity the scene runs with (m^2/s).
    pub fn nu(&self) -> f64 {
        self.alpha * self.h_over_dx * self.dx() * self.c0() / 8.0
    }

    /// `k_n` (1/m).
    pub fn k(&self, n: usize) -> f64 {
        n as f64 * PI / self.width
    }

    /// `omega_n` (rad/s).
    pub fn omega_n(&self, n: usize) -> f64 {
        let k = self.k(n);
        (self.g * k * (k * self.depth).tanh()).sqrt()
    }

    /// The excitation frequency `omega` (rad/s).
    pub fn omega(&self) -> f64 {
        self.frequency_ratio * self.omega_n(1)
    }

    /// The tank's motion.
    pub fn motion(&self) -> HarmonicTranslation<D2> {
        HarmonicTranslation {
            amplitude: DVec2::new(self.amplitude, 0.0),
            omega: self.omega(),
        }
    }

    /// The linear theory's `beta_n(t)` (m) for odd `n` (0 for even `n`).
    pub fn beta(&self, n: usize, t: f64) -> f64 {
        if n.is_multiple_of(2) {
            return 0.0;
        }
        let (wn, w) = (self.omega_n(n), self.omega());
        let gamma = 2.0 * self.nu() * self.k(n).powi(2);
        // Forcing F cos(w t), F = 4 L wn^2 A w^2 / (n^2 pi^2 g).
        let f = 4.0 * self.width * wn * wn * self.amplitude * w * w
            / ((n * n) as f64 * PI * PI * self.g);
        // Steady part Re[F e^(i w t) / (wn^2 - w^2 + 2 i gamma w)] = a cos + b sin.
        let (re, im) = (wn * wn - w * w, 2.0 * gamma * w);
        let d = re * re + im * im;
        let (a, b) = (f * re / d, f * im / d);
        let steady = a * (w * t).cos() + b * (w * t).sin();
        // Homogeneous part from rest, beta(0) = 0 and beta'(0) = 0: under-damped for the low
        // modes, over-damped (gamma > omega_n) for the short ones.
        let c1 = -a;
        let disc = wn * wn - gamma * gamma;
        let wd = disc.abs().sqrt();
        let c2 = (-b * w + gamma * c1) / wd;
        let homogeneous = if disc > 0.0 {
            (-gamma * t).exp() * (c1 * (wd * t).cos() + c2 * (wd * t).sin())
        } else {
            // e^(-gamma t) cosh / sinh, without overflow (wd < gamma).
            let (slow, fast) = (((wd - gamma) * t).exp(), (-(wd + gamma) * t).exp());
            0.5 * (c1 * (slow + fast) + c2 * (slow - fast))
        };
        steady + homogeneous
    }

    /// The radius of the wall probe's window (m): four spacings.
    pub fn probe_radius(&self) -> f64 {
        4.0 * self.dx()
    }

    /// The linear theory's elevation at the left wall through the probe's window (m), odd
    /// modes up to `n = 99`.
    pub fn wall_elevation_theory(&self, t: f64) -> f64 {
        let r = self.probe_radius();
        (1..100)
            .step_by(2)
            .map(|n| {
                let k = self.k(n);
                self.beta(n, t) * (k * r).cos() * window_transform(k, r)
            })
            .sum()
    }

    /// `(beta_1, eta_R)` now (m), before subtracting their initial values: the first mode's
    /// mass moment and the left-wall window's column height, in the tank's frame.
    pub fn raw_measures(&self, sim: &mut Simulation<D2>) -> (f64, f64) {
        let t = sim.clock().time;
        let shift = WallMotion::<D2>::state(&self.motion(), t).displacement.x;
        let (k1, r, rho0, width) = (self.k(1), self.probe_radius(), self.rho0, self.width);
        let world = sim.world_mut();
        let (mut beta, mut column) = (0.0, 0.0);
        for (p, m) in world
            .query_filtered::<(&Position<D2>, &Mass), With<Fluid>>()
            .iter(world)
        {
            let xi = p.0.x - shift;
            beta += m.0 * (k1 * xi).cos();
            column += m.0 * window(xi - r, r);
        }
        (2.0 * beta / (width * rho0), column / rho0)
    }
}

impl SceneBuild<D2> for SloshingTank {
    fn build_with(
        &self,
        output: Option<OutputConfig>,
        extra: impl FnOnce(SimulationBuilder<D2>) -> SimulationBuilder<D2>,
    ) -> SphResult<Simulation<D2>> {
        let dx = self.dx();
        let h = self.h_over_dx * dx;
        let layers = wall_layers_for(&SmoothingKernel::new(KernelKind::WendlandC2, h), dx);
        let pad = (layers as f64 + 1.0) * dx;
        let reach = 2.0 * self.amplitude.abs();
        let nu = self.nu();
        let b = super::water_tank(
            "sloshing_tank",
            Domain::bounded(
                DVec2::new(-pad - reach, -pad),
                DVec2::new(self.width + pad + reach, self.height + pad),
            ),
            h,
            WeaklyCompressible::linear(self.rho0, self.c0()),
            self.rho0 * nu,
            self.g,
            WallBoundary {
                slip: WallSlip::FreeSlip,
                penetration: self.penetration,
            },
        )
        .add_plugin(PrescribedMotion::<D2>::new(0, self.motion()))
        .add_plugin(Antuono2010 { delta: self.delta });
        let mut sim = super::finish(b, output, extra)?;
        // Each rank of a distributed run spawns only its share of the fluid and of the tank
        // (one wall body); the first exchange sends each particle to its owner.
        spawn_tank(
            &mut sim,
            &Tank {
                fluid: (DVec2::ZERO, DVec2::new(self.width, self.depth)),
                walls: (DVec2::ZERO, DVec2::new(self.width, self.height), CLOSED),
                dx,
                layers,
                body: Some(0),
            },
        );
        hydrostatic_start(&mut sim, self.rho0, self.c0(), self.g, self.depth, dx);
        sim.initialize()?;
        Ok(sim)
    }
}

/// One sampled time of a sloshing run (m).
#[derive(Copy, Clone, Debug, Default, PartialEq)]
pub struct SloshSample {
    /// Time (s).
    pub time: f64,
    /// Measured first-mode amplitude `beta_1` (m).
    pub beta: f64,
    /// The linear theory's `beta_1` (m).
    pub beta_theory: f64,
    /// Measured windowed elevation at the left wall (m).
    pub wall: f64,
    /// The linear theory's windowed elevation at the left wall (m).
    pub wall_theory: f64,
}

impl SloshingTank {
    /// Runs `sim` (built by [`build`](Self::build), at rest) to `t_end`, sampling every
    /// `every` seconds (s).
    pub fn run(
        &self,
        sim: &mut Simulation<D2>,
        t_end: f64,
        every: f64,
    ) -> SphResult<Vec<SloshSample>> {
        let (b0, e0) = self.raw_measures(sim);
        let mut out = Vec::new();
        let mut k = 0;
        while sim.clock().time < t_end - 1e-9 {
            k += 1;
            sim.run_until((k as f64 * every).min(t_end))?;
            let (b, e) = self.raw_measures(sim);
            let time = sim.clock().time;
            out.push(SloshSample {
                time,
                beta: b - b0,
                beta_theory: self.beta(1, time),
                wall: e - e0,
                wall_theory: self.wall_elevation_theory(time),
            });
        }
        Ok(out)
    }
}

/// `max |measured - theory| / max |theory|` of `beta_1` and of the wall elevation over the
/// samples.
pub fn errors(samples: &[SloshSample]) -> (f64, f64) {
    let rel = |m: &dyn Fn(&SloshSample) -> (f64, f64)| {
        let (mut d, mut scale) = (0.0f64, 0.0f64);
        for s in samples {
            let (a, b) = m(s);
            d = d.max((a - b).abs());
            scale = scale.max(b.abs());
        }
        d / scale
    };
    (
        rel(&|s| (s.beta, s.beta_theory)),
        rel(&|s| (s.wall, s.wall_theory)),
    )
}

/// The 1D Wendland C2 window of radius `r` (1/m): `5 / (4 r) (1 - q)^3 (1 + 3 q)`, `q = |x| / r`.
pub fn window(x: f64, r: f64) -> f64 {
    let q = x.abs() / r;
    if q >= 1.0 {
        return 0.0;
    }
    1.25 / r * (1.0 - q).powi(3) * (1.0 + 3.0 * q)
}

/// `int w(x) cos(k x) dx` of [`window`] (Simpson's rule, 400 intervals).
pub fn window_transform(k: f64, r: f64) -> f64 {
    let n = 400;
    let step = 2.0 * r / n as f64;
    (0..=n)
        .map(|i| {
            let x = -r + i as f64 * step;
            let weight = if i == 0 || i == n {
                1.0
            } else if i % 2 == 1 {
                4.0
            } else {
                2.0
            };
            weight * window(x, r) * (k * x).cos()
        })
        .sum::<f64>()
        * step
        / 3.0
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The series solves the modal equation: starts at rest, and a slow excitation gives the
    /// quasi-static tilt `eta(0) = X'' L / (2 g)` (the modes' sum, `sum 1/n^2` over odd `n` =
    /// `pi^2 / 8`).
    #[test]
    fn the_series_starts_at_rest_and_tilts_quasi_statically() {
        let tank = SloshingTank::default();
        assert!(tank.beta(1, 0.0).abs() < 1e-15);
        let e = 1e-5;
        assert!((tank.beta(1, e) - tank.beta(1, 0.0)).abs() < 1e-9);
        let slow = SloshingTank {
            frequency_ratio: 1e-3,
            alpha: 0.0,
            ..SloshingTank::default()
        };
        // Undamped from rest, each mode is `a_n (cos w t - cos w_n t)`: `beta` at
        // `t = pi / w_n` gives its steady amplitude `a_n` (the denominator is ~2). The modes'
        // amplitudes add up to the quasi-static tilt at the forcing's peak, X'' = A omega^2.
        let w = slow.omega();
        let steady: f64 = (1..4000)
            .step_by(2)
            .map(|n| {
                let t = PI / slow.omega_n(n);
                slow.beta(n, t) / ((w * t).cos() + 1.0)
            })
            .sum();
        let tilt = slow.amplitude * w * w * slow.width / (2.0 * slow.g);
        assert!((steady / tilt - 1.0).abs() < 1e-3, "{steady} vs {tilt}");
        // The window integrates to 1 and passes long waves.
        assert!((window_transform(0.0, 0.1) - 1.0).abs() < 1e-9);
        assert!(window_transform(PI, 0.1) > 0.99);
    }
}
