//! The generalised wall boundary condition of Adami, Hu & Adams, J. Comput. Phys. 231
//! (2012) 7057, for wall particles.
//!
//! For each wall particle `w`, with sums over its fluid neighbours `f` only:
//! - pressure (eq. 27): `p_w = [sum_f p_f W_wf + (g - a_w) . sum_f rho_f r_wf W_wf] / sum_f W_wf`
//!   (Pa), `r_wf = r_w - r_f`, `g` the body force per unit mass (m/s^2), `a_w` the wall's
//!   [`WallAcceleration`] (m/s^2; zero without one);
//! - no-slip velocity (eq. 22-23): `u~_w = sum_f u_f W_wf / sum_f W_wf` and the velocity the
//!   wall shows the dissipation term `2 u_w - u~_w` (m/s), so that the interpolated velocity at
//!   the wall surface is the wall's own; `u_w` is the wall's [`Velocity`] plus its
//!   [`SurfaceVelocity`] where it has one (a belt or sliding lid that stays in place).
//!
//! A wall particle with no fluid neighbour keeps `p_w = 0` and shows its own velocity.

use crate::clock::Clock;
use crate::components::{
    DenseIndex, Density, Fluid, Ghost, Position, Pressure, SurfaceVelocity, Velocity, Wall,
    WallAcceleration, WallBody, WallSlipVelocity,
};
use crate::dim::{Dim, Vector};
use crate::domain::Domain;
use crate::kernel::{Kernel, KernelEval, SmoothingKernel};
use crate::neighbours::NeighbourList;
use crate::systems::body_force::BodyForce;
use crate::systems::gather;
use crate::with_kernel;
use bevy_ecs::prelude::*;

/// Scratch of the wall system.
#[derive(Default)]
pub struct WallScratch<D: Dim> {
    fluid: Vec<(f64, f64, D::Vector)>,
    out: Vec<Option<WallAverages<D::Vector>>>,
}

/// The kernel averages at every wall particle of `list` that has fluid neighbours (`None`
/// otherwise, and at fluid slots): `(sum_f p_f W_wf, sum_f rho_f r_wf W_wf, sum_f u_f W_wf)`
/// over `sum_f W_wf`, so that eq. 27 is `p_w = p_avg + (g - a_w) . r_avg` and eq. 22
/// `u~_w = u_avg`; `fluid[j] = (p_j, rho_j, u_j)` in cell order.
pub fn wall_sums<D: Dim, K: Kernel>(
    list: &NeighbourList<D>,
    h: f64,
    fluid: &[(f64, f64, D::Vector)],
    out: &mut Vec<Option<WallAverages<D::Vector>>>,
) {
    let kern = KernelEval::<D, K>::new(h);
    list.par_compute(out, |w| {
        if !list.is_wall(w) {
            return None;
        }
        let (mut sw, mut sp, mut sr, mut su) = (0.0, 0.0, D::Vector::ZERO, D::Vector::ZERO);
        list.for_each_neighbour(w, |f, rwf| {
            if list.is_wall(f) {
                return;
            }
            let wk = kern.w(rwf.length());
            let (p, rho, u) = fluid[f];
            sw += wk;
            sp += p * wk;
            sr += rwf * (rho * wk);
            su += u * wk;
        });
        (sw > 0.0).then(|| WallAverages {
            pressure: sp / sw,
            moment: sr / sw,
            velocity: su / sw,
        })
    });
}

/// Kernel averages of the fluid around one wall particle (see [`wall_sums`]).
#[derive(Copy, Clone, Debug, Default, PartialEq)]
pub struct WallAverages<V> {
    /// `sum_f p_f W_wf / sum_f W_wf` (Pa).
    pub pressure: f64,
    /// `sum_f rho_f r_wf W_wf / sum_f W_wf` (kg m^(1-n)).
    pub moment: V,
    /// `sum_f u_f W_wf / sum_f W_wf` (m/s), `u~_w`.
    pub velocity: V,
}

/// Writes every wall particle's [`Pressure`] and [`WallSlipVelocity`] from the fluid around
/// it (eq. 22, 23, 27 of Adami et al. 2012).
pub fn extrapolate_walls<D: Dim>(
    list: Res<NeighbourList<D>>,
    kernel: Res<SmoothingKernel>,
    body_force: Option<Res<BodyForce<D>>>,
    fluid: Query<(&DenseIndex, &Pressure, &Density, &Velocity<D>), (With<Fluid>, Without<Wall>)>,
    mut walls: Query<
        (
            &DenseIndex,
            &Velocity<D>,
            Option<&SurfaceVelocity<D>>,
            Option<&WallAcceleration<D>>,
            &mut Pressure,
            &mut WallSlipVelocity<D>,
        ),
        // A wall ghost (distributed runs) takes its owner's values from the halo refresh.
        (With<Wall>, Without<Fluid>, Without<Ghost>),
    >,
    mut scratch: Local<WallScratch<D>>,
) {
    if list.walls == 0 {
        return;
    }
    let WallScratch {
        fluid: gathered,
        out,
    } = &mut *scratch;
    gather(
        gathered,
        list.len(),
        fluid.iter().map(|(d, p, rho, u)| (d.0, (p.0, rho.0, u.0))),
    );
    let g = body_force.map_or(D::Vector::ZERO, |f| f.0);
    with_kernel!(kernel.kind, K => wall_sums::<D, K>(&list, kernel.h, gathered, out));
    for (d, u, surface, accel, mut p, mut slip) in &mut walls {
        // The velocity no-slip holds the fluid to: the wall's, plus its surface's own.
        let u_wall = u.0 + surface.map_or(D::Vector::ZERO, |s| s.0);
        let a_w = accel.map_or(D::Vector::ZERO, |a| a.0);
        (p.0, slip.0) = match out[d.0 as usize] {
            Some(avg) => (
                avg.pressure + (g - a_w).dot(avg.moment),
                u_wall * 2.0 - avg.velocity,
            ),
            // No fluid around: no pressure, and the wall's own velocity.
            None => (0.0, u_wall),
        };
    }
}

/// Moves the wall particles with their prescribed [`Velocity`] over the step (in the Drift
/// set, alongside the fluid's drift); the particles of a [`WallBody`] follow its motion
/// instead ([`prescribe_wall_motion`](super::motion::prescribe_wall_motion)).
pub fn move_walls<D: Dim>(
    clock: Res<Clock>,
    domain: Res<Domain<D>>,
    mut walls: Query<
        (&mut Position<D>, &Velocity<D>),
        (With<Wall>, Without<Fluid>, Without<WallBody<D>>),
    >,
) {
    let dt = clock.dt;
    for (mut r, u) in &mut walls {
        if u.0 != D::Vector::ZERO {
            r.0 = domain.wrap(r.0 + u.0 * dt);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::components::{FluidParticle, WallParticle};
    use crate::dim::D2;
    use crate::kernel::KernelKind;
    use crate::neighbours::find_neighbours;
    use crate::testing::insert_default_resources;
    use bevy_ecs::system::RunSystemOnce;
    use glam::DVec2;

    /// The strip of the 2D tests: fluid `[0, 4] x [0, 2]` (dx = 0.1) at rest density with
    /// `p = rho0 g_p (H - y)` and `u = (S y, 0)`, over a floor of three layers accelerating at
    /// `(0, a)`, gravity `g`; neighbours found and the walls extrapolated.
    fn strip(g: f64, g_p: f64, shear: f64, a: f64) -> World {
        use crate::components::WallAcceleration;
        let (dx, rho0, height) = (0.1, 1000.0, 2.0);
        let mut world = World::new();
        insert_default_resources::<D2>(
            &mut world,
            SmoothingKernel::new(KernelKind::WendlandC2, 1.3 * dx),
            Domain::unbounded(),
        );
        world.insert_resource(BodyForce::<D2>(DVec2::new(0.0, -g)));
        let mut id = 0;
        for i in 0..40 {
            for j in 0..20 {
                let r = DVec2::new((i as f64 + 0.5) * dx, (j as f64 + 0.5) * dx);
                let mut p = FluidParticle::<D2>::new(
                    id,
                    r,
                    DVec2::new(shear * r.y, 0.0),
                    rho0 * dx * dx,
                    0.0,
                );
                p.density = Density(rho0);
                p.pressure = Pressure(rho0 * g_p * (height - r.y));
                world.spawn(p);
                id += 1;
            }
            for j in 0..3 {
                let r = DVec2::new((i as f64 + 0.5) * dx, -(j as f64 + 0.5) * dx);
                world.spawn((
                    WallParticle::<D2>::new(id, r, DVec2::ZERO, dx * dx, rho0),
                    WallAcceleration::<D2>(DVec2::new(0.0, a)),
                ));
                id += 1;
            }
        }
        world.run_system_once(find_neighbours::<D2>).unwrap();
        world.run_system_once(extrapolate_walls::<D2>).unwrap();
        world
    }

    /// Asserts that the wall pressure continues the hydrostatic profile `p_w = rho_g (H - y_w)`
    /// (`rho_g` in Pa/m, `H = height` in m) to 1e-3 of its value at every wall particle
    /// `keep` selects; returns how many it checked.
    fn check_wall_profile<D: Dim>(
        world: &mut World,
        rho_g: f64,
        height: f64,
        keep: impl Fn(D::Vector) -> bool,
    ) -> usize {
        let mut checked = 0;
        for (r, p) in world
            .query_filtered::<(&Position<D>, &Pressure), With<Wall>>()
            .iter(world)
        {
            if keep(r.0) {
                let expect = rho_g * (height - r.0.get(1));
                let at = r.0;
                assert!(
                    (p.0 - expect).abs() < 1e-3 * expect,
                    "p_w {} vs {expect} at {at:?}",
                    p.0
                );
                checked += 1;
            }
        }
        checked
    }

    /// Fluid above y = 0 in hydrostatic balance `p = rho0 g (H - y)`, walls below: the
    /// extrapolated wall pressure continues the hydrostatic profile into the wall,
    /// `p_w = rho0 g (H - y_w)`, exactly for a linear profile up to the kernel's lattice
    /// quadrature (the kernel sums of the fluid are symmetric along x); a shear flow
    /// `u = (S y, 0)` over a fixed wall shows the mirrored velocity `2 u_w - u~_w = -u~_w`.
    #[test]
    fn hydrostatic_pressure_and_no_slip_mirror() {
        let dx = 0.1;
        let (h, rho0, g, height) = (1.3 * dx, 1000.0, 9.81, 2.0);
        let mut world = strip(g, g, 3.0, 0.0);
        // Away from the open ends of the strip, and within reach of the fluid.
        let inner = |r: DVec2| r.x >= 0.6 && r.x <= 3.4 && r.y >= 0.5 * dx - 2.0 * h;
        assert!(check_wall_profile::<D2>(&mut world, rho0 * g, height, inner) > 20);
        for (r, slip) in world
            .query_filtered::<(&Position<D2>, &WallSlipVelocity<D2>), With<Wall>>()
            .iter(&world)
        {
            // u~_w is the fluid's velocity averaged over the kernel: positive; the mirror is
            // its negative, and vanishes nowhere (the wall is not the fluid).
            if inner(r.0) {
                assert!(slip.0.x < 0.0 && slip.0.y.abs() < 1e-12, "{}", slip.0);
            }
        }
    }

    /// A floor accelerating upwards at `a` (eq. 27's `a_w`) under a fluid in the matching
    /// state, `p = rho0 (g + a) (H - y)`: the wall pressure continues that profile, which
    /// without `a_w` would be `rho0 g` steep below the surface (the test fails by `a / (g + a)`).
    #[test]
    fn an_accelerating_floor_carries_the_fluid_s_inertia() {
        let dx = 0.1;
        let (h, rho0, g, a, height) = (1.3 * dx, 1000.0, 9.81, 4.0, 2.0);
        let mut world = strip(g, g + a, 0.0, a);
        let inner = |r: DVec2| r.x >= 0.6 && r.x <= 3.4 && r.y >= 0.5 * dx - 2.0 * h;
        assert!(check_wall_profile::<D2>(&mut world, rho0 * (g + a), height, inner) > 20);
    }

    /// The same in 3D, with the scene helpers: a fluid slab over a floor of three layers,
    /// periodic along x and z; the floor's pressure continues the hydrostatic profile.
    #[test]
    fn hydrostatic_wall_pressure_in_3d() {
        use crate::dim::D3;
        use crate::scene::{fluid_block, wall_layers};
        use glam::DVec3;
        let dx = 0.1;
        let (h, rho0, g, height) = (1.3 * dx, 1000.0, 9.81, 0.8);
        let mut world = World::new();
        let mut domain =
            Domain::<D3>::bounded(DVec3::new(0.0, -0.5, 0.0), DVec3::new(1.0, 1.0, 1.0));
        domain.periodic = [true, false, true];
        insert_default_resources::<D3>(
            &mut world,
            SmoothingKernel::new(KernelKind::WendlandC2, h),
            domain,
        );
        world.insert_resource(BodyForce::<D3>(DVec3::new(0.0, -g, 0.0)));
        let (lo, hi) = (DVec3::ZERO, DVec3::new(1.0, height, 1.0));
        let mut id = 0;
        for r in fluid_block::<D3>(lo, hi, dx) {
            let mut p = FluidParticle::<D3>::new(id, r, DVec3::ZERO, rho0 * dx.powi(3), 0.0);
            p.density = Density(rho0);
            p.pressure = Pressure(rho0 * g * (height - r.y));
            world.spawn(p);
            id += 1;
        }
        let floor = wall_layers::<D3>(lo, hi, dx, 3, [[false; 2], [true, false], [false; 2]]);
        assert_eq!(floor.len(), 3 * 10 * 10);
        for r in floor {
            world.spawn(crate::components::WallParticle::<D3>::new(
                id,
                r,
                DVec3::ZERO,
                dx.powi(3),
                rho0,
            ));
            id += 1;
        }
        world.run_system_once(find_neighbours::<D3>).unwrap();
        world.run_system_once(extrapolate_walls::<D3>).unwrap();
        let reached = |r: DVec3| r.y >= 0.5 * dx - 2.0 * h;
        let checked = check_wall_profile::<D3>(&mut world, rho0 * g, height, reached);
        assert_eq!(
            checked,
            2 * 10 * 10,
            "the two layers within reach of the fluid"
        );
    }
}
