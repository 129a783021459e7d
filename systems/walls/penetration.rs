//! Fluid particles inside walls: found every step, counted in the diagnostics, and either a
//! typed error (the default) or put back on the wall surface and counted
//! ([`WallPenetration::PushOut`]); never lost silently.
//!
//! A wall particle `w` stands for the cube of side `a_w = V_w^(1/n)` (m) centred on it: the
//! lattice cell it fills in a wall built by [`wall_layers`](crate::scene::wall_layers). The
//! solid is the union of those cubes, so every face of it has its normal, the top and the
//! ends of a tank wall included, and a moving wall carries its cubes along. A fluid particle
//! `i` is inside the wall when `max_k |(r_i - r_w)_k| < a_w / 2` for one of its wall
//! neighbours (the cube test is exact for axis-aligned wall lattices; the support radius
//! exceeds `a_w` so every cube that could hold `i` is a neighbour).
//!
//! The push-out moves `i` through the face of its cube nearest to it whose far side is not
//! solid (so a particle in the top layer of a wall leaves through the top), to just outside
//! the surface, and removes the component of its velocity relative to the wall that points
//! into the wall. It runs after the neighbour search, so the moved particle's neighbours are
//! those of its position before the correction for the rest of the step (it moved less than
//! one wall spacing).

use crate::components::{
    DenseIndex, Fluid, HalfStep, ParticleId, Position, Velocity, Volume, Wall,
};
use crate::dim::{Dim, Vector};
use crate::error::SphError;
use crate::neighbours::NeighbourList;
use crate::resources::{Clock, Domain, RunStatus};
use crate::systems::gather;
use bevy_ecs::prelude::*;

/// What a run does with a fluid particle found inside a wall.
#[derive(Copy, Clone, Debug, Default, PartialEq, Eq)]
pub enum WallPenetration {
    /// Stop with [`SphError::WallPenetration`] naming the particle and the wall. The default:
    /// a particle in a wall means the boundary failed, and the run says so.
    #[default]
    Error,
    /// Put the particle back on the wall surface, remove its velocity into the wall, and
    /// count it in the diagnostics' `wall_corrections`.
    PushOut,
}

/// Fluid particles found inside walls in the current step, and how many were pushed out.
#[derive(Resource, Copy, Clone, Debug, Default, PartialEq, Eq)]
pub struct WallPenetrationCount {
    /// Found inside a wall this step.
    pub inside: u64,
    /// Put back on the surface this step ([`WallPenetration::PushOut`]).
    pub corrected: u64,
}

/// Scratch of [`wall_penetration`].
#[derive(Default)]
pub struct PenetrationScratch<D: Dim> {
    /// `(a_w / 2, u_w)` per slot (walls only).
    walls: Vec<(f64, D::Vector)>,
    /// `u^(n+1/2)` per slot (fluid only).
    mid: Vec<D::Vector>,
    /// Per fluid slot: `(wall slot, exit displacement, face normal)` for a particle inside.
    out: Vec<Option<(u32, D::Vector, D::Vector)>>,
}

/// Whether `rij = r_i - r_w` lies strictly inside the cube of half side `half`.
#[inline]
fn in_cube<V: Vector>(rij: V, half: f64) -> bool {
    (0..V::DIM).all(|k| rij.get(k).abs() < half)
}

/// For a fluid slot `i` inside some wall cube: the wall slot, the displacement that takes it
/// back out of the solid, and the outward normal of the face it leaves through.
///
/// The way out is back along the particle's drift relative to the wall, `-(u_i^(n+1/2) -
/// u_w)` (`mid[i]`; the way it came in), through as many cubes as lie on that ray; a particle
/// at rest relative to the wall leaves towards its fluid neighbours.
pub fn find_exit<D: Dim>(
    list: &NeighbourList<D>,
    walls: &[(f64, D::Vector)],
    mid: &[D::Vector],
    i: usize,
) -> Option<(u32, D::Vector, D::Vector)> {
    // The cube holding the point `r_i + off`: (wall slot, point relative to its centre).
    let host = |off: D::Vector| {
        let mut found = None;
        list.for_each_neighbour(i, |w, riw| {
            if found.is_none() && list.is_wall(w) && in_cube(riw + off, walls[w].0) {
                found = Some((w, riw + off));
            }
        });
        found
    };
    let (first, _) = host(D::Vector::ZERO)?;
    let mut d = -(mid[i] - walls[first].1);
    if !(d.length_squared() > 0.0) {
        d = D::Vector::ZERO;
        list.for_each_neighbour(i, |f, rif| {
            if !list.is_wall(f) {
                d = d - rif;
            }
        });
    }
    if !(d.length_squared() > 0.0) {
        d.set(D::N - 1, 1.0);
    }
    let d = d / d.length();
    let (mut off, mut normal) = (D::Vector::ZERO, D::Vector::ZERO);
    // Each pass leaves one cube; the support holds a few cubes along any ray.
    for _ in 0..64 {
        let Some((w, local)) = host(off) else {
            break;
        };
        let half = walls[w].0;
        let (mut s, mut axis) = (f64::INFINITY, 0);
        for k in 0..D::N {
            let dk = d.get(k);
            if dk != 0.0 {
                let sk = (half.copysign(dk) - local.get(k)) / dk;
                if sk < s {
                    (s, axis) = (sk, k);
                }
            }
        }
        off = off + d * (s + 1e-3 * half);
        normal = D::Vector::ZERO;
        normal.set(axis, 1.0f64.copysign(d.get(axis)));
    }
    Some((first as u32, off, normal))
}

/// Finds the fluid particles inside walls (see the [module](self)); with
/// [`WallPenetration::Error`] the first one, by particle id, fails the step, with
/// [`WallPenetration::PushOut`] each is put back on the surface. In the Neighbours set,
/// after the neighbour search.
pub fn wall_penetration<D: Dim>(
    clock: Res<Clock>,
    boundary: Res<crate::resources::WallBoundary>,
    domain: Res<Domain<D>>,
    mut list: ResMut<NeighbourList<D>>,
    mut count: ResMut<WallPenetrationCount>,
    mut status: ResMut<RunStatus>,
    walls: Query<(&DenseIndex, &ParticleId, &Volume, &Velocity<D>), (With<Wall>, Without<Fluid>)>,
    mut fluid: Query<
        (
            &DenseIndex,
            &ParticleId,
            &mut Position<D>,
            &mut Velocity<D>,
            &HalfStep<D>,
        ),
        (With<Fluid>, Without<Wall>),
    >,
    mut scratch: Local<PenetrationScratch<D>>,
) {
    *count = WallPenetrationCount::default();
    if list.walls == 0 {
        return;
    }
    let PenetrationScratch { walls: w, mid, out } = &mut *scratch;
    gather(
        mid,
        list.len(),
        fluid.iter().map(|(d, _, _, _, h)| (d.0, h.velocity)),
    );
    gather(
        w,
        list.len(),
        walls
            .iter()
            .map(|(d, _, v, u)| (d.0, (0.5 * v.0.powf(1.0 / D::N as f64), u.0))),
    );
    let (walls_ref, mid) = (&*w, &*mid);
    let l = &*list;
    l.par_compute(out, |i| {
        if l.is_wall(i) {
            None
        } else {
            find_exit(l, walls_ref, mid, i)
        }
    });
    let inside = out.iter().filter(|o| o.is_some()).count() as u64;
    count.inside = inside;
    if inside == 0 {
        return;
    }
    match boundary.penetration {
        WallPenetration::Error => {
            let (id, r, wall_slot) = fluid
                .iter()
                .filter_map(|(d, id, r, _, _)| out[d.0 as usize].map(|(w, _, _)| (id.0, r.0, w)))
                .min_by_key(|&(id, _, _)| id)
                .expect("a particle inside");
            let (wall_id, wall_position) = walls
                .iter()
                .find(|(d, ..)| d.0 == wall_slot)
                .map(|(d, wid, ..)| (wid.0, l.positions[d.0 as usize]))
                .expect("the wall slot holds a wall");
            status.fail(SphError::WallPenetration {
                step: clock.step,
                time: clock.time,
                count: inside,
                id,
                position: (0..D::N).map(|k| r.get(k)).collect(),
                wall_id,
                wall_position: (0..D::N).map(|k| wall_position.get(k)).collect(),
            });
        }
        WallPenetration::PushOut => {
            for (d, _, mut r, mut u, _) in &mut fluid {
                let Some((w, shift, n)) = out[d.0 as usize] else {
                    continue;
                };
                r.0 = domain.wrap(r.0 + shift);
                list.positions[d.0 as usize] = r.0;
                let into = (u.0 - walls_ref[w as usize].1).dot(n);
                if into < 0.0 {
                    u.0 -= n * into;
                }
                count.corrected += 1;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::components::{FluidParticle, WallParticle};
    use crate::dim::D2;
    use crate::kernel::{KernelKind, SmoothingKernel};
    use crate::resources::WallBoundary;
    use crate::scene::wall_layers;
    use crate::systems::neighbours::find_neighbours;
    use crate::testing::insert_default_resources;
    use bevy_ecs::system::RunSystemOnce;
    use glam::DVec2;

    /// A floor and a wall block `[0, 1] x [-0.3, 0]` of three layers (dx = 0.1); fluid
    /// particles placed: in the fluid, in the top layer of the floor, deep in the floor, and
    /// in the upper face of a free-standing block's top, each pushed out through the face a
    /// reader would expect.
    fn world(policy: WallPenetration, fluid: &[(DVec2, DVec2)]) -> World {
        let dx = 0.1;
        let mut world = World::new();
        insert_default_resources::<D2>(
            &mut world,
            SmoothingKernel::new(KernelKind::WendlandC2, 1.3 * dx),
            Domain::unbounded(),
        );
        world.insert_resource(WallBoundary {
            penetration: policy,
            ..Default::default()
        });
        world.insert_resource(WallPenetrationCount::default());
        let mut id = 0;
        for &(r, u) in fluid {
            let mut p = FluidParticle::<D2>::new(id, r, u, dx * dx, 0.0);
            // The drift that brought it there.
            p.half_step.velocity = u;
            world.spawn(p);
            id += 1;
        }
        // The floor: three layers below y = 0, x in [0, 1], no side walls.
        for r in wall_layers::<D2>(
            DVec2::ZERO,
            DVec2::new(1.0, 1.0),
            dx,
            3,
            [[false, false], [true, false], [false; 2]],
        ) {
            world.spawn(WallParticle::<D2>::new(id, r, DVec2::ZERO, dx * dx, 1.0));
            id += 1;
        }
        world
    }

    fn run(world: &mut World) -> Vec<(DVec2, DVec2)> {
        world.run_system_once(find_neighbours::<D2>).unwrap();
        world.run_system_once(wall_penetration::<D2>).unwrap();
        let mut q =
            world.query_filtered::<(&ParticleId, &Position<D2>, &Velocity<D2>), With<Fluid>>();
        let mut v: Vec<_> = q.iter(world).map(|(id, r, u)| (id.0, r.0, u.0)).collect();
        v.sort_by_key(|p| p.0);
        v.into_iter().map(|(_, r, u)| (r, u)).collect()
    }

    #[test]
    fn particles_inside_are_pushed_out_through_the_open_face() {
        let fluid = [
            // Above the floor: untouched.
            (DVec2::new(0.45, 0.05), DVec2::new(0.0, -1.0)),
            // In the top layer, moving down and along: out through the top, down removed.
            (DVec2::new(0.55, -0.02), DVec2::new(0.3, -1.0)),
            // Two layers deep: through the top all the same (the faces below are solid).
            (DVec2::new(0.25, -0.17), DVec2::new(0.0, -2.0)),
        ];
        let mut w = world(WallPenetration::PushOut, &fluid);
        let after = run(&mut w);
        assert_eq!(
            *w.resource::<WallPenetrationCount>(),
            WallPenetrationCount {
                inside: 2,
                corrected: 2
            }
        );
        assert_eq!(after[0], fluid[0]);
        for k in 1..3 {
            let (r, u) = after[k];
            assert!(r.y > 0.0 && r.y < 1e-3, "{r}");
            // Back along the way it came: x moves by -u_x / u_y of the rise.
            let rise = r.y - fluid[k].0.y;
            let expect_x = fluid[k].0.x + fluid[k].1.x / fluid[k].1.y * rise;
            assert!((r.x - expect_x).abs() < 1e-12, "{r} vs {expect_x}");
            assert_eq!(u, DVec2::new(fluid[k].1.x, 0.0));
        }
        assert!(w.resource::<RunStatus>().error.is_none());
    }

    #[test]
    fn the_end_of_a_wall_is_a_face_too() {
        // Just inside the floor's right end (x = 1), near its top: the right face is
        // nearer than the top, and open.
        let fluid = [(DVec2::new(0.99, -0.06), DVec2::new(-1.0, 0.0))];
        let mut w = world(WallPenetration::PushOut, &fluid);
        let (r, u) = run(&mut w)[0];
        assert!(r.x > 1.0 && r.x < 1.001, "{r}");
        assert_eq!(u, DVec2::ZERO);
    }

    #[test]
    fn by_default_a_particle_inside_is_an_error_naming_it_and_the_wall() {
        let fluid = [
            (DVec2::new(0.45, 0.05), DVec2::ZERO),
            (DVec2::new(0.55, -0.02), DVec2::ZERO),
        ];
        let mut w = world(WallPenetration::Error, &fluid);
        let after = run(&mut w);
        assert_eq!(after[1].0, fluid[1].0, "not moved");
        let err = w.resource::<RunStatus>().error.clone().unwrap();
        let SphError::WallPenetration {
            count,
            id,
            wall_position,
            ..
        } = &err
        else {
            panic!("{err}")
        };
        assert_eq!((*count, *id), (1, 1));
        assert!((wall_position[0] - 0.55).abs() < 1e-12 && (wall_position[1] + 0.05).abs() < 1e-12);
        assert!(
            err.to_string().contains("WallPenetration::PushOut"),
            "{err}"
        );
    }
}
