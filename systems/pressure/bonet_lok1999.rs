//! The pressure force with the kernel-gradient correction of Bonet & Lok (1999), Comput.
//! Methods Appl. Mech. Engrg. 180, 97 (their eq. 40-45), in the pairwise antisymmetric form
//! that keeps the linear momentum:
//!
//! `m_i du_i/dt = sum_j F(r_ij) (p_i V_i^2 B_i + p_j V_j^2 B_j) r_ij` (N),
//! `B_i = M_i^-1`, `M_i = sum_j V_j F(r_ij) r_ij (x) r_ij` (dimensionless),
//!
//! with `grad_i W_ij = -F(r_ij) r_ij` (Colagrossi et al. 2017, II.14), so that `M_i = -sum_j V_j
//! r_ji (x) grad_i W_ij` is the matrix whose inverse makes the corrected gradient
//! `B_i grad_i W_ij` exact for every linear field on any arrangement of the neighbours.
//! With `B_i = I` this is II.19. On a regular lattice `M_i` is the identity up to the
//! kernel's quadrature error; on a disordered arrangement it carries the anisotropy of the
//! neighbourhood, which the correction removes from the pressure gradient.
//!
//! What it gives up: the pair force is no longer central (no angular momentum conservation)
//! and no longer the gradient of the internal energy, so the total energy of II.7-II.11 is
//! not an invariant (the plugin says so through
//! [`SphPlugin::conserves_energy`]). Walls enter with their volume in `M_i` and with
//! `B_j = I`; a particle whose neighbourhood does not span every direction (`det M_i` below
//! `1e-6 (tr M_i / n)^n`, e.g. isolated at a free surface) keeps `B_i = I`.
//!
//! In a distributed run the force on an owned particle reads `B_j` of its neighbours, `B_j`
//! their volumes, the volumes their neighbours' positions: three supports, the depth the
//! plain force already reaches through the walls' extrapolated pressure, inside the default
//! halo. Measured on the Taylor-Green vortex it is less accurate than the plain II.19
//! (VALIDATION.md), so no scheme uses it by default.

use super::{PressureParticles, add_to_forces};
use crate::components::{DenseIndex, Fluid, Pressure, Volume, Wall};
use crate::dim::{Dim, Vector};
use crate::error::SphResult;
use crate::kernel::{Kernel, KernelEval, SmoothingKernel};
use crate::neighbours::NeighbourList;
use crate::output::RunMetadata;
use crate::plugin::{Family, PairLists, Scene, SphPlugin};
use crate::schedule::SphSystems;
use crate::simulation::Simulation;
use crate::systems::gather;
use crate::with_kernel;
use bevy_ecs::prelude::*;
use glam::{DMat3, DVec3};

/// The pressure force with Bonet & Lok's (1999) kernel-gradient correction:
/// [`corrected_pressure_force`] in the Pressure set, in place of
/// [`PressureForce`](super::PressureForce) (same family).
///
/// ```
/// use ecsph::prelude::*;
///
/// let sim = Simulation::<D2>::builder()
///     .kernel(KernelKind::WendlandC2, 0.026)
///     .eos(WeaklyCompressible::linear(1.0, 10.0))
///     .add_plugin(BonetLok1999)
///     .build()
///     .unwrap();
/// assert!(sim.has_system(corrected_pressure_force::<D2>));
/// assert!(!sim.has_system(pressure_force::<D2>));
/// assert!(sim.world().resource::<RunMetadata>().get("pressure_force").unwrap().contains("Bonet"));
/// ```
#[derive(Copy, Clone, Debug, Default)]
pub struct BonetLok1999;

impl<D: Dim> SphPlugin<D> for BonetLok1999 {
    fn name(&self) -> &'static str {
        "pressure_force_bonet_lok1999"
    }
    fn pair_lists(&self, _scene: &Scene<'_, D>) -> PairLists {
        PairLists::FULL.because("the corrected gradient has a full-list pass only")
    }
    fn family(&self) -> Option<Family> {
        Some(Family::of::<crate::systems::pressure::PressureFamily>())
    }
    fn conserves_energy(&self) -> bool {
        false
    }
    fn describe(&self, m: &mut RunMetadata) {
        m.set(
            "pressure_force",
            "II.19 with the kernel-gradient correction (Bonet & Lok 1999)",
        );
    }
    fn build(&self, sim: &mut Simulation<D>) -> SphResult<()> {
        sim.add_system(SphSystems::Pressure, corrected_pressure_force::<D>);
        Ok(())
    }
}

/// Scratch of [`corrected_pressure_force`].
#[derive(Default)]
pub struct CorrectedPressureScratch<D: Dim> {
    /// `(p_j V_j^2, V_j)` by dense index.
    pv: Vec<(f64, f64)>,
    correction: Vec<DMat3>,
    force: Vec<D::Vector>,
}

/// `B_i = M_i^-1` of every particle (identity for walls and for particles whose
/// neighbourhood does not span every direction), from `volume[j] = V_j` (m^n); in 2D the
/// third row and column are those of the identity.
pub fn correction_matrices<D: Dim, K: Kernel>(
    list: &NeighbourList<D>,
    h: f64,
    volume: impl Fn(usize) -> f64 + Sync,
    out: &mut Vec<DMat3>,
) {
    let kern = KernelEval::<D, K>::new(h);
    let r2max = kern.radius_sq();
    list.par_compute(out, |i| {
        if list.is_wall(i) {
            return DMat3::IDENTITY;
        }
        let mut m = DMat3::ZERO;
        list.for_each_neighbour(i, |j, rij| {
            let r2 = rij.length_squared();
            if r2 >= r2max {
                return;
            }
            let r = rij.to_3d();
            let w = kern.f(r2.sqrt()) * volume(j);
            m += DMat3::from_cols(r * (r.x * w), r * (r.y * w), r * (r.z * w));
        });
        if D::N == 2 {
            m.z_axis = DVec3::Z;
        }
        let scale =
            (m.x_axis.x + m.y_axis.y + if D::N == 3 { m.z_axis.z } else { 0.0 }) / D::N as f64;
        let det = m.determinant();
        if !(det > 1e-6 * scale.powi(D::N as i32)) {
            return DMat3::IDENTITY;
        }
        m.inverse()
    });
}

/// The corrected pair sum `sum_j F(r_ij) (a_i B_i + a_j B_j) r_ij` for `a_j = p_j V_j^2`
/// (N), into `out`; zero for walls.
pub fn corrected_pressure_sums<D: Dim, K: Kernel>(
    list: &NeighbourList<D>,
    h: f64,
    pv2: impl Fn(usize) -> f64 + Sync,
    correction: &[DMat3],
    out: &mut Vec<D::Vector>,
) {
    let kern = KernelEval::<D, K>::new(h);
    let r2max = kern.radius_sq();
    list.par_compute(out, |i| {
        if list.is_wall(i) {
            return D::Vector::ZERO;
        }
        let ai = correction[i] * pv2(i);
        let mut acc = DVec3::ZERO;
        list.for_each_neighbour(i, |j, rij| {
            let r2 = rij.length_squared();
            if r2 >= r2max {
                return;
            }
            let f = kern.f(r2.sqrt());
            let r = rij.to_3d();
            acc += (ai * r + correction[j] * (r * pv2(j))) * f;
        });
        D::Vector::from_slice(&acc.to_array()[..D::N])
    });
}

/// Bonet & Lok's (1999) corrected II.19 (see the module doc): adds the pressure force to
/// [`Force`](crate::components::Force). Wall particles enter with their extrapolated pressure, their constant volume
/// and `B_j = I`.
pub fn corrected_pressure_force<D: Dim>(
    list: Res<NeighbourList<D>>,
    kernel: Res<SmoothingKernel>,
    mut particles: PressureParticles<D>,
    walls: Query<(&DenseIndex, &Pressure, &Volume), (With<Wall>, Without<Fluid>)>,
    halo: Option<Res<crate::systems::decomposition::Halo>>,
    mut status: ResMut<crate::schedule::RunStatus>,
    mut scratch: Local<CorrectedPressureScratch<D>>,
) {
    let CorrectedPressureScratch {
        pv,
        correction,
        force,
    } = &mut *scratch;
    gather(
        pv,
        list.len(),
        particles
            .iter()
            .map(|(d, p, v, _)| (d.0, (p.0 * v.0 * v.0, v.0)))
            .chain(walls.iter().map(|(d, p, v)| (d.0, (p.0 * v.0 * v.0, v.0)))),
    );
    let pv = &*pv;
    with_kernel!(kernel.kind, K => correction_matrices::<D, K>(&list, kernel.h, |j| pv[j].1, correction));
    // The force reads the neighbours' matrices: the ghosts' come from their owners.
    if let Some(halo) = halo.filter(|_| status.error.is_none())
        && let Err(e) = halo.refresh(correction)
    {
        status.fail(e);
        return;
    }
    with_kernel!(kernel.kind, K => corrected_pressure_sums::<D, K>(&list, kernel.h, |j| pv[j].0, correction, force));
    add_to_forces(&mut particles, force);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::components::{Force, Position};
    use crate::dim::D2;
    use crate::neighbours::find_neighbours;
    use crate::systems::density::summation_density;
    use crate::testing::LatticeWorld;
    use bevy_ecs::system::RunSystemOnce;
    use glam::DVec2;

    /// An open block of 30 x 30 particles (dx 0.05, h/dx 2) displaced by `perturbation` dx,
    /// with summation volumes, its neighbour list and `V_j` by dense index.
    fn block(perturbation: f64) -> (World, Vec<f64>) {
        let mut world = LatticeWorld::<D2>::new([30, 30], 0.05, 2.0)
            .perturbed(perturbation, 7)
            .open()
            .build();
        world.run_system_once(find_neighbours::<D2>).unwrap();
        world.run_system_once(summation_density::<D2>).unwrap();
        let mut volume = vec![0.0; world.resource::<NeighbourList<D2>>().len()];
        for (d, v) in world.query::<(&DenseIndex, &Volume)>().iter(&world) {
            volume[d.0 as usize] = v.0;
        }
        (world, volume)
    }

    fn interior(r: DVec2) -> bool {
        (r - DVec2::splat(0.75)).abs().max_element() < 0.3
    }

    /// What `B_i` is for: the corrected gradient `-sum_j (p_j - p_i) V_j F(r_ij) B_i r_ij`
    /// of a linear field is exact on any arrangement with a full support, here a block
    /// displaced by 0.3 dx (the plain operator errs by several percent there).
    #[test]
    fn corrected_gradients_of_linear_fields_are_exact_on_disordered_particles() {
        let (mut world, volume) = block(0.3);
        let mut position = vec![DVec2::ZERO; volume.len()];
        for (d, r) in world.query::<(&DenseIndex, &Position<D2>)>().iter(&world) {
            position[d.0 as usize] = r.0;
        }
        let list = world.resource::<NeighbourList<D2>>();
        let mut b = Vec::new();
        correction_matrices::<D2, crate::kernel::WendlandC2>(list, 0.1, |j| volume[j], &mut b);
        let kern = KernelEval::<D2, crate::kernel::WendlandC2>::new(0.1);
        let g = DVec2::new(1.0e3, -0.4e3);
        let (mut corrected, mut plain, mut checked): (f64, f64, usize) = (0.0, 0.0, 0);
        for i in 0..list.len() {
            if !interior(position[i]) {
                continue;
            }
            let (mut raw, mut fixed) = (DVec2::ZERO, DVec3::ZERO);
            list.for_each_neighbour(i, |j, rij| {
                // p_j - p_i = -G . r_ij; grad_i W_ij = -F r_ij.
                let w = kern.f(rij.length()) * volume[j] * g.dot(rij);
                raw += rij * w;
                fixed += b[i] * (rij.extend(0.0) * w);
            });
            plain = plain.max((raw - g).length() / g.length());
            corrected = corrected.max((fixed.truncate() - g).length() / g.length());
            checked += 1;
        }
        assert!(checked > 100);
        assert!(plain > 1e-2, "plain {plain}");
        assert!(corrected < 1e-12, "corrected {corrected}");
    }

    /// `-F_i / V_i` against `G` for `p = p0 + G . (x - c)`, the largest relative error over
    /// the interior, with and without the correction.
    fn force_error(corrected: bool, perturbation: f64, p0: f64) -> f64 {
        let (mut world, _) = block(perturbation);
        let g = DVec2::new(1.0e3, -0.4e3);
        for (r, mut p) in world
            .query::<(&Position<D2>, &mut Pressure)>()
            .iter_mut(&mut world)
        {
            p.0 = p0 + g.dot(r.0 - DVec2::splat(0.75));
        }
        if corrected {
            world
                .run_system_once(corrected_pressure_force::<D2>)
                .unwrap();
        } else {
            world
                .run_system_once(crate::systems::pressure::pressure_force::<D2>)
                .unwrap();
        }
        let mut worst: f64 = 0.0;
        for (r, v, f) in world
            .query::<(&Position<D2>, &Volume, &Force<D2>)>()
            .iter(&world)
        {
            if interior(r.0) {
                worst = worst.max((-f.0 / v.0 - g).length() / g.length());
            }
        }
        worst
    }

    /// On a regular lattice the corrected force is the exact gradient of a linear pressure
    /// (the correction absorbs the kernel's quadrature error, which the plain II.19 keeps).
    /// On a disordered block neither force is consistent: the pairwise antisymmetric form
    /// keeps the zeroth-order term `p_i sum_j F (V_i^2 B_i + V_j^2 B_j) r_ij`, which the
    /// correction does not remove. The disordered figures are printed, not asserted (they
    /// are the evidence for VALIDATION.md's Taylor-Green comparison).
    #[test]
    fn the_corrected_force_is_exact_on_a_lattice() {
        let lattice = force_error(true, 0.0, 1.0e3);
        let lattice_plain = force_error(false, 0.0, 1.0e3);
        eprintln!(
            "max |grad p error| / |G| on the lattice: plain {lattice_plain:.3e}, corrected {lattice:.3e}; displaced 0.15 dx: plain {:.3e}, corrected {:.3e}",
            force_error(false, 0.15, 0.0),
            force_error(true, 0.15, 0.0)
        );
        assert!(lattice < 1e-12, "{lattice}");
        assert!(lattice_plain > 1e-6, "{lattice_plain}");
    }

    #[test]
    fn linear_momentum_is_kept() {
        let mut world = LatticeWorld::<D2>::new([16, 16], 0.1, 1.5)
            .perturbed(0.3, 1)
            .open()
            .build();
        world.run_system_once(find_neighbours::<D2>).unwrap();
        world.run_system_once(summation_density::<D2>).unwrap();
        world
            .run_system_once(crate::systems::eos::equation_of_state::<crate::systems::eos::Eos>)
            .unwrap();
        world
            .run_system_once(corrected_pressure_force::<D2>)
            .unwrap();
        let (mut sum, mut scale) = (DVec2::ZERO, 0.0);
        for f in world.query::<&Force<D2>>().iter(&world) {
            sum += f.0;
            scale += f.0.length();
        }
        assert!(scale > 0.0);
        assert!(
            sum.length() < 1e-13 * scale,
            "net force {sum} vs scale {scale}"
        );
    }
}
