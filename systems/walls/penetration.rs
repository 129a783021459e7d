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
//! The push-out moves `i` along the axis that leaves the solid soonest on the side of its
//! fluid neighbours (so a particle in the top layer of a wall leaves through the top, and no
//! particle is ever pushed through a wall to its far side), to just outside the surface, and removes the component of its velocity relative to the wall that points
//! into the wall (of both the predicted velocity and the half-step velocity the closing kick
//! starts from). It runs after the neighbour search, so the moved particle's neighbours are
//! those of its position before the correction for the rest of the step (it moved less than
//! one wall spacing).

use crate::clock::Clock;
use crate::components::{
    DenseIndex, Fluid, HalfStep, ParticleId, Position, Velocity, Volume, Wall,
};
use crate::dim::{Dim, Vector};
use crate::domain::Domain;
use crate::error::SphError;
use crate::neighbours::NeighbourList;
use crate::schedule::RunStatus;
use crate::systems::diagnostics::{DiagnosticsColumn, DiagnosticsColumns};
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

/// Fluid particles found inside walls in the current step, how many were pushed out, and
/// the same summed over the steps this process ran (the diagnostics table holds the
/// per-step values across restarts).
#[derive(Resource, Copy, Clone, Debug, Default, PartialEq)]
pub struct WallPenetrationCount {
    /// Found inside a wall this step.
    pub inside: u64,
    /// Put back on the surface this step ([`WallPenetration::PushOut`]).
    pub corrected: u64,
    /// The longest way out of the solid among them (m): how deep the deepest one was, along
    /// the way it came in (0 when none).
    pub deepest: f64,
    /// `inside` summed over the steps run.
    pub total_inside: u64,
    /// `corrected` summed over the steps run.
    pub total_corrected: u64,
    /// The largest `deepest` of the steps run (m).
    pub deepest_ever: f64,
}

/// The diagnostics columns of the walls' penetration check, registered by
/// [`WallBoundary`](crate::systems::walls::WallBoundary): `inside_walls` (fluid particles found
/// in a wall this step), `wall_corrections` (of those, put back on the surface) and
/// `wall_depth_max` (m, the deepest).
pub const PENETRATION_COLUMNS: [DiagnosticsColumn; 3] = [
    DiagnosticsColumn::count("inside_walls"),
    DiagnosticsColumn::count("wall_corrections"),
    DiagnosticsColumn::max("wall_depth_max", "m"),
];

/// Reports this step's [`WallPenetrationCount`] into the diagnostics' registered columns
/// ([`PENETRATION_COLUMNS`]); in the Kick set, after the penetration check of the step.
pub fn report_penetration(
    count: Res<WallPenetrationCount>,
    mut columns: ResMut<DiagnosticsColumns>,
    mut status: ResMut<RunStatus>,
) {
    let [inside, corrected, deepest] = PENETRATION_COLUMNS.map(|c| c.name);
    for (name, value) in [
        (inside, count.inside as f64),
        (corrected, count.corrected as f64),
        (deepest, count.deepest),
    ] {
        if let Err(e) = columns.set(name, value) {
            status.fail(e);
        }
    }
}

/// Scratch of [`wall_penetration`].
#[derive(Default)]
pub struct PenetrationScratch<D: Dim> {
    /// `(a_w / 2, u_w)` per slot (walls only).
    walls: Vec<(f64, D::Vector)>,
    /// `u^(n+1/2)` per slot (fluid only).
    mid: Vec<D::Vector>,
    /// Whether the fluid particle in a slot lies inside a wall cube.
    flags: Vec<bool>,
    /// Per fluid slot, for a particle inside: the wall slot holding it and its way out
    /// (`None`: no way out within reach).
    out: Vec<Option<(u32, Option<Exit<D::Vector>>)>>,
}

/// The way out of the solid for one particle (see [`find_exit`]).
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct Exit<V> {
    /// The displacement to just outside the solid (m).
    pub shift: V,
    /// The outward normals of the faces crossed, `crossed` of them.
    pub normals: [V; 3],
    /// How many faces the path crosses (1 to 3).
    pub crossed: usize,
}

/// Whether `rij = r_i - r_w` lies strictly inside the cube of half side `half`.
#[inline]
fn in_cube<V: Vector>(rij: V, half: f64) -> bool {
    (0..V::DIM).all(|k| rij.get(k).abs() < half)
}

/// `None` for a fluid slot `i` outside every wall cube; for one inside, the wall slot whose
/// cube holds it and its way out: the displacement that takes it out of the solid and the
/// outward normals of the faces it leaves through (up to three; a concave corner takes two).
///
/// The candidates are the paths of up to three axis moves, each leaving the cube it is in
/// through one face, that end outside every cube; only those whose end lies within reach of
/// the particle's neighbour list count (beyond it a cube could go unseen). The way out is the
/// shortest path that leads towards the particle's fluid neighbours outside the walls
/// (`inside[j]` false: towards the fluid, never through a wall to its far side), or, with
/// none, back against its drift relative to the wall (`mid[i] = u_i^(n+1/2)`), or away from
/// the wall mass around it; no way out within reach is `Some((w, None))`.
pub fn find_exit<D: Dim>(
    list: &NeighbourList<D>,
    walls: &[(f64, D::Vector)],
    mid: &[D::Vector],
    inside: &[bool],
    i: usize,
) -> Option<(u32, Option<Exit<D::Vector>>)> {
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
    // Which side is out: towards its fluid neighbours that are outside the walls, else back
    // against its drift, else away from the wall mass around it.
    let (mut away, mut towards) = (D::Vector::ZERO, D::Vector::ZERO);
    list.for_each_neighbour(i, |j, rij| {
        if list.is_wall(j) {
            away += rij;
        } else if !inside[j] {
            towards -= rij;
        }
    });
    let out_side = [towards, -(mid[i] - walls[first].1), away]
        .into_iter()
        .find(|v| v.length_squared() > 0.0)
        .unwrap_or(D::Vector::ZERO);
    // A cube holding a point within `reach` of `r_i` has its centre within the support.
    let reach = list.radius - walls[first].0 * (D::N as f64).sqrt();
    let mut frontier: Vec<(D::Vector, Vec<D::Vector>)> = vec![(D::Vector::ZERO, Vec::new())];
    let mut candidates: Vec<(D::Vector, Vec<D::Vector>)> = Vec::new();
    for _ in 0..3 {
        let mut next = Vec::new();
        for (off, normals) in frontier {
            let Some((w, local)) = host(off) else {
                candidates.push((off, normals));
                continue;
            };
            let half = walls[w].0;
            for k in 0..D::N {
                for sign in [1.0, -1.0] {
                    let mut n = D::Vector::ZERO;
                    n.set(k, sign);
                    if normals.last().is_some_and(|&p| p == -n) {
                        continue;
                    }
                    // Past the face by a margin that grows with the travel, so that two
                    // particles in one corner cell never land on one point.
                    let travel = half - sign * local.get(k);
                    let moved = off + n * (travel * 1.01 + 1e-3 * half);
                    if moved.length() < reach {
                        let mut path = normals.clone();
                        path.push(n);
                        next.push((moved, path));
                    }
                }
            }
        }
        frontier = next;
    }
    candidates.extend(frontier.into_iter().filter(|(off, _)| host(*off).is_none()));
    let shortest = |c: &mut dyn Iterator<Item = &(D::Vector, Vec<D::Vector>)>| {
        c.min_by(|a, b| a.0.length_squared().total_cmp(&b.0.length_squared()))
            .cloned()
    };
    let exit = shortest(&mut candidates.iter().filter(|c| c.0.dot(out_side) > 0.0))
        .or_else(|| shortest(&mut candidates.iter()))
        .map(|(shift, path)| {
            let mut normals = [D::Vector::ZERO; 3];
            normals[..path.len()].copy_from_slice(&path);
            Exit {
                shift,
                normals,
                crossed: path.len(),
            }
        });
    Some((first as u32, exit))
}

/// Finds the fluid particles inside walls (see the [module](self)); with
/// [`WallPenetration::Error`] the first one, by particle id, fails the step, with
/// [`WallPenetration::PushOut`] each is put back on the surface. In the Neighbours set,
/// after the neighbour search.
pub fn wall_penetration<D: Dim>(
    clock: Res<Clock>,
    boundary: Res<crate::systems::walls::WallBoundary>,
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
            &mut HalfStep<D>,
        ),
        (With<Fluid>, Without<Wall>),
    >,
    mut scratch: Local<PenetrationScratch<D>>,
) {
    (count.inside, count.corrected, count.deepest) = (0, 0, 0.0);
    if list.walls == 0 {
        return;
    }
    let PenetrationScratch {
        walls: w,
        mid,
        flags,
        out,
    } = &mut *scratch;
    gather(
        w,
        list.len(),
        walls
            .iter()
            .map(|(d, _, v, u)| (d.0, (0.5 * v.0.powf(1.0 / D::N as f64), u.0))),
    );
    let walls_ref = &*w;
    let l = &*list;
    l.par_compute(flags, |i| {
        !l.is_wall(i) && {
            let mut hit = false;
            l.for_each_neighbour(i, |j, rij| {
                hit |= l.is_wall(j) && in_cube(rij, walls_ref[j].0);
            });
            hit
        }
    });
    let flags = &*flags;
    // The common case, every step of most runs: nothing inside, nothing more to do.
    if !flags.contains(&true) {
        return;
    }
    gather(
        mid,
        l.len(),
        fluid.iter().map(|(d, _, _, _, h)| (d.0, h.velocity)),
    );
    let mid = &*mid;
    l.par_compute(out, |i| {
        if flags[i] {
            find_exit(l, walls_ref, mid, flags, i)
        } else {
            None
        }
    });
    let inside = out.iter().filter(|o| o.is_some()).count() as u64;
    count.inside = inside;
    count.deepest = out
        .iter()
        .flatten()
        .filter_map(|(_, exit)| exit.map(|e| e.shift.length()))
        .fold(0.0, f64::max);
    count.total_inside += inside;
    count.deepest_ever = count.deepest_ever.max(count.deepest);
    if inside == 0 {
        return;
    }
    // With PushOut, a particle with no way out within reach is an error all the same.
    let stuck = |o: &Option<(u32, Option<Exit<D::Vector>>)>| match boundary.penetration {
        WallPenetration::Error => o.is_some(),
        WallPenetration::PushOut => matches!(o, Some((_, None))),
    };
    let failing = fluid
        .iter()
        .filter(|(d, ..)| stuck(&out[d.0 as usize]))
        .map(|(d, id, r, _, _)| (id.0, r.0, out[d.0 as usize].map_or(0, |(w, _)| w)))
        .min_by_key(|&(id, _, _)| id);
    if let Some((id, r, wall_slot)) = failing {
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
            no_way_out: boundary.penetration == WallPenetration::PushOut,
        });
        return;
    }
    if boundary.penetration == WallPenetration::PushOut {
        for (d, _, mut r, mut u, mut mid) in &mut fluid {
            let Some((w, Some(exit))) = out[d.0 as usize] else {
                continue;
            };
            r.0 = domain.wrap(r.0 + exit.shift);
            list.positions[d.0 as usize] = r.0;
            // Both the predicted velocity and the half-step one the closing kick starts from
            // lose their part into the wall, through every face crossed.
            let u_w = walls_ref[w as usize].1;
            for n in &exit.normals[..exit.crossed] {
                for v in [&mut u.0, &mut mid.velocity] {
                    let into = (*v - u_w).dot(*n);
                    if into < 0.0 {
                        *v -= *n * into;
                    }
                }
            }
            count.corrected += 1;
        }
        count.total_corrected += count.corrected;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::components::{FluidParticle, WallParticle};
    use crate::dim::D2;
    use crate::kernel::{KernelKind, SmoothingKernel};
    use crate::neighbours::find_neighbours;
    use crate::scene::wall_layers;
    use crate::systems::walls::WallBoundary;
    use crate::testing::insert_default_resources;
    use bevy_ecs::system::RunSystemOnce;
    use glam::DVec2;

    /// A floor and a wall block `[0, 1] x [-0.3, 0]` of three layers (dx = 0.1); fluid
    /// particles placed: in the fluid, in the top layer of the floor, deep in the floor, and
    /// in the upper face of a free-standing block's top, each pushed out through the face a
    /// reader would expect.
    fn world(policy: WallPenetration, fluid: &[(DVec2, DVec2)]) -> World {
        world_with(policy, fluid, [[false, false], [true, false], [false; 2]])
    }

    /// [`world`] with walls on the faces `walled` of the box `[0, 1]^2`.
    fn world_with(
        policy: WallPenetration,
        fluid: &[(DVec2, DVec2)],
        walled: crate::scene::Faces,
    ) -> World {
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
        for r in wall_layers::<D2>(DVec2::ZERO, DVec2::new(1.0, 1.0), dx, 3, walled) {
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
                corrected: 2,
                total_inside: 2,
                total_corrected: 2,
                ..*w.resource::<WallPenetrationCount>()
            }
        );
        // The deep one: from y = -0.17 straight up to the surface (plus the margin).
        let deepest = w.resource::<WallPenetrationCount>().deepest;
        assert!(deepest > 0.17 && deepest < 0.172, "{deepest}");
        assert_eq!(after[0], fluid[0]);
        for k in 1..3 {
            let (r, u) = after[k];
            // Past the surface by 1e-3 a/2 + 1% of the travel.
            assert!(r.y > 0.0 && r.y < 2e-3, "{r}");
            assert_eq!(r.x, fluid[k].0.x);
            assert_eq!(u, DVec2::new(fluid[k].1.x, 0.0));
        }
        assert!(w.resource::<RunStatus>().error.is_none());
    }

    /// A particle inside the floor already moving back up (its drift reversed): it still leaves towards the fluid, never through the floor.
    #[test]
    fn the_way_out_is_towards_the_fluid_whatever_the_velocity() {
        let fluid = [
            (DVec2::new(0.45, 0.05), DVec2::ZERO),
            (DVec2::new(0.45, -0.04), DVec2::new(0.0, 1.0)),
        ];
        let mut w = world(WallPenetration::PushOut, &fluid);
        let (r, u) = run(&mut w)[1];
        assert!(r.y > 0.0 && r.y < 1e-3 && r.x == 0.45, "{r}");
        assert_eq!(u, DVec2::new(0.0, 1.0), "moving out already: kept");
    }

    /// Two particles in the cell of a concave corner (floor and right wall): both leave
    /// towards the fluid, through two faces, and never onto one point.
    #[test]
    fn a_concave_corner_sends_two_particles_to_two_points() {
        let fluid = [
            (DVec2::new(0.8, 0.2), DVec2::ZERO),
            (DVec2::new(1.01, -0.02), DVec2::new(0.5, -0.5)),
            (DVec2::new(1.03, -0.01), DVec2::new(0.5, -0.5)),
        ];
        let mut w = world_with(
            WallPenetration::PushOut,
            &fluid,
            [[false, true], [true, false], [false; 2]],
        );
        let after = run(&mut w);
        assert_eq!(w.resource::<WallPenetrationCount>().corrected, 2);
        for &(r, u) in &after[1..] {
            assert!(r.x < 1.0 && r.x > 0.99 && r.y > 0.0 && r.y < 0.01, "{r}");
            assert_eq!(u, DVec2::ZERO, "both faces stop it");
        }
        assert_ne!(after[1].0, after[2].0);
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
