//! Walls in prescribed rigid motion: a tank shaken along an axis, a paddle rotating about a
//! hinge, any motion a user writes as a [`WallMotion`].
//!
//! A wall body is the set of wall particles with the same [`WallBody::body`]; its motion maps
//! each particle's reference position `r0` to
//!
//! `r(t) = c + d(t) + R(theta(t)) (r0 - c)`,
//!
//! a rotation by `theta` about the axis `k` through the centre `c`, then a translation `d`.
//! With `rho = r - c - d` the particle's velocity and acceleration are those of a rigid body,
//!
//! `u = d' + theta' k x rho`, `a = d'' + theta'' k x rho - theta'^2 (rho - (k . rho) k)`,
//!
//! written to [`Position`], [`Velocity`] and [`WallAcceleration`] (the `a_w` of Adami, Hu &
//! Adams 2012, eq. 27) in the Kinematics set, from the motion's closed form at the time the
//! drifted fluid positions belong to: no integration error accumulates in the wall's path.
//! The work the moving walls do on the fluid is in [`WallWork`](super::work::WallWork).
//!
//! ```
//! use ecsph::prelude::*;
//! use ecsph::scene::{CLOSED, fluid_block, wall_layers};
//!
//! // A closed box of water shaken along x: 1 cm at 5 rad/s, from rest.
//! let dx = 0.05;
//! let mut sim = Simulation::<D2>::builder()
//!     .domain(Domain::bounded(DVec2::splat(-0.3), DVec2::splat(1.3)))
//!     .kernel(KernelKind::WendlandC2, 1.3 * dx)
//!     .eos(WeaklyCompressible::linear(1000.0, 20.0).with_background_pressure(1e3))
//!     .dissipation(MonaghanClearyGingold::new(1.0))
//!     .walls(WallBoundary::default())
//!     .add_plugin(PrescribedMotion::<D2>::new(
//!         0,
//!         HarmonicTranslation::<D2> { amplitude: DVec2::new(0.01, 0.0), omega: 5.0 },
//!     ))
//!     .build()?;
//! let (lo, hi) = (DVec2::ZERO, DVec2::ONE);
//! sim.spawn_fluid(&fluid_block::<D2>(lo, hi, dx), dx, |_| DVec2::ZERO);
//! sim.spawn_wall_body(&wall_layers::<D2>(lo, hi, dx, 3, CLOSED), dx, 0);
//! sim.run_steps(50)?;
//! // The walls moved with the motion and did work on the water.
//! assert!(sim.world().resource::<WallWork>().work.abs() > 0.0);
//! assert_eq!(sim.diagnostics().wall_work, sim.world().resource::<WallWork>().work);
//! # Ok::<(), SphError>(())
//! ```

use crate::clock::Clock;
use crate::components::{Fluid, Position, Velocity, Wall, WallAcceleration, WallBody};
use crate::dim::{Dim, Vector};
use crate::domain::Domain;
use crate::error::{SphError, SphResult};
use crate::output::{ParticleColumns, RunMetadata};
use crate::plugin::{Scene, SphPlugin};
use crate::schedule::SphSystems;
use crate::simulation::Simulation;
use crate::systems::walls::WallBoundary;
use bevy_ecs::prelude::*;
use glam::{DQuat, DVec3};
use std::sync::Arc;

/// The state of a rigid motion at one time: translation `d` (m) with its first and second
/// time derivatives, rotation angle `theta` (rad) about the motion's axis with its
/// derivatives.
#[derive(Copy, Clone, Debug, Default, PartialEq)]
pub struct RigidState<V> {
    /// `d(t)` (m).
    pub displacement: V,
    /// `d'(t)` (m/s).
    pub velocity: V,
    /// `d''(t)` (m/s^2).
    pub acceleration: V,
    /// `theta(t)` (rad).
    pub angle: f64,
    /// `theta'(t)` (rad/s).
    pub angular_velocity: f64,
    /// `theta''(t)` (rad/s^2).
    pub angular_acceleration: f64,
}

/// A prescribed rigid motion, in closed form. Implement it in any crate for a motion of one's
/// own (a measured wave-maker signal, a ramped start); [`HarmonicTranslation`] and
/// [`HarmonicRotation`] are built in.
pub trait WallMotion<D: Dim>: Send + Sync + std::fmt::Debug + 'static {
    /// The state at time `t` (s); zero displacement and angle at the reference placement.
    fn state(&self, t: f64) -> RigidState<D::Vector>;
    /// The centre `c` of the rotation in the reference placement (m); the origin by default.
    fn centre(&self) -> D::Vector {
        D::Vector::ZERO
    }
    /// The unit axis `k` of the rotation; `z` by default (the only one in 2D).
    fn axis(&self) -> DVec3 {
        DVec3::Z
    }
}

/// `d(t) = A (1 - cos(omega t))` along `A`: a harmonic shake that starts from rest at the
/// reference placement, with acceleration `A omega^2 cos(omega t)` (a jump to `A omega^2` at
/// `t = 0`, a finite force; the velocity is continuous).
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct HarmonicTranslation<D: Dim> {
    /// Amplitude vector `A` (m).
    pub amplitude: D::Vector,
    /// Angular frequency `omega` (rad/s).
    pub omega: f64,
}

impl<D: Dim> WallMotion<D> for HarmonicTranslation<D> {
    fn state(&self, t: f64) -> RigidState<D::Vector> {
        let (s, c) = (self.omega * t).sin_cos();
        let w = self.omega;
        RigidState {
            displacement: self.amplitude * (1.0 - c),
            velocity: self.amplitude * (w * s),
            acceleration: self.amplitude * (w * w * c),
            ..Default::default()
        }
    }
}

/// `theta(t) = Theta (1 - cos(omega t))` about `axis` through `centre`: a tank pitching
/// about a hinge (or, with `omega` small and `Theta omega` fixed, turning steadily), starting
/// from rest.
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct HarmonicRotation<D: Dim> {
    /// Angular amplitude `Theta` (rad).
    pub amplitude: f64,
    /// Angular frequency `omega` (rad/s).
    pub omega: f64,
    /// Centre of rotation (m).
    pub centre: D::Vector,
    /// Unit axis (`DVec3::Z` in 2D).
    pub axis: DVec3,
}

impl<D: Dim> WallMotion<D> for HarmonicRotation<D> {
    fn state(&self, t: f64) -> RigidState<D::Vector> {
        let (s, c) = (self.omega * t).sin_cos();
        let (a, w) = (self.amplitude, self.omega);
        RigidState {
            angle: a * (1.0 - c),
            angular_velocity: a * w * s,
            angular_acceleration: a * w * w * c,
            ..Default::default()
        }
    }
    fn centre(&self) -> D::Vector {
        self.centre
    }
    fn axis(&self) -> DVec3 {
        self.axis
    }
}

/// A rotation at constant rate `omega` about `axis` through `centre` (a mixer blade, a
/// rotating drum), from `theta = 0` at `t = 0`.
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct SteadyRotation<D: Dim> {
    /// Angular velocity (rad/s).
    pub omega: f64,
    /// Centre of rotation (m).
    pub centre: D::Vector,
    /// Unit axis (`DVec3::Z` in 2D).
    pub axis: DVec3,
}

impl<D: Dim> WallMotion<D> for SteadyRotation<D> {
    fn state(&self, t: f64) -> RigidState<D::Vector> {
        RigidState {
            angle: self.omega * t,
            angular_velocity: self.omega,
            ..Default::default()
        }
    }
    fn centre(&self) -> D::Vector {
        self.centre
    }
    fn axis(&self) -> DVec3 {
        self.axis
    }
}

/// A rigid motion evaluated at one time: what every point of the body needs, computed once
/// per body and step ([`WallMotion::state`] may be costly: a user's signal, trigonometry).
#[derive(Copy, Clone, Debug)]
pub struct Placement<D: Dim> {
    state: RigidState<D::Vector>,
    centre: D::Vector,
    axis: DVec3,
    rotation: Option<DQuat>,
}

impl<D: Dim> Placement<D> {
    /// `motion` at time `t` (s).
    pub fn new(motion: &dyn WallMotion<D>, t: f64) -> Self {
        let state = motion.state(t);
        let still = state.angle == 0.0
            && state.angular_velocity == 0.0
            && state.angular_acceleration == 0.0;
        let axis = motion.axis();
        Self {
            state,
            centre: motion.centre(),
            axis,
            rotation: (!still).then(|| DQuat::from_axis_angle(axis, state.angle)),
        }
    }

    /// Position (m), velocity (m/s) and acceleration (m/s^2) of the point whose reference
    /// position is `r0` (m).
    pub fn apply(&self, r0: D::Vector) -> (D::Vector, D::Vector, D::Vector) {
        let s = &self.state;
        let Some(q) = self.rotation else {
            return (r0 + s.displacement, s.velocity, s.acceleration);
        };
        let to_v = |v: DVec3| D::Vector::from_slice(&v.to_array()[..D::N]);
        let k = self.axis;
        let rho = q * (r0 - self.centre).to_3d();
        let k_rho = k.cross(rho);
        let (w, alpha) = (s.angular_velocity, s.angular_acceleration);
        let centripetal = (rho - k * k.dot(rho)) * (-w * w);
        (
            self.centre + s.displacement + to_v(rho),
            s.velocity + to_v(k_rho * w),
            s.acceleration + to_v(k_rho * alpha + centripetal),
        )
    }
}

/// Position (m), velocity (m/s) and acceleration (m/s^2) at time `t` of the point of `motion`
/// whose reference position is `r0`.
pub fn rigid_kinematics<D: Dim>(
    motion: &dyn WallMotion<D>,
    r0: D::Vector,
    t: f64,
) -> (D::Vector, D::Vector, D::Vector) {
    Placement::new(motion, t).apply(r0)
}

/// The motions of the scene's wall bodies, by body number (a resource).
#[derive(Resource, Clone, Debug, Default)]
pub struct WallMotions<D: Dim>(pub Vec<(u32, Arc<dyn WallMotion<D>>)>);

impl<D: Dim> WallMotions<D> {
    /// The motion of `body`.
    pub fn get(&self, body: u32) -> Option<&dyn WallMotion<D>> {
        self.0
            .iter()
            .find(|(b, _)| *b == body)
            .map(|(_, m)| m.as_ref())
    }
}

/// The plugin of one wall body in prescribed motion: the wall particles with
/// [`WallBody::body`] `== body` follow `motion` (spawn them with
/// [`Simulation::spawn_wall_body`]). One plugin per body; the first adds
/// [`prescribe_wall_motion`] to the Kinematics set. Needs the [`WallBoundary`] plugin.
#[derive(Clone, Debug)]
pub struct PrescribedMotion<D: Dim> {
    /// The body's number.
    pub body: u32,
    /// Its motion.
    pub motion: Arc<dyn WallMotion<D>>,
}

impl<D: Dim> PrescribedMotion<D> {
    /// Body `body` following `motion`.
    pub fn new(body: u32, motion: impl WallMotion<D>) -> Self {
        Self {
            body,
            motion: Arc::new(motion),
        }
    }
}

impl<D: Dim> SphPlugin<D> for PrescribedMotion<D> {
    fn name(&self) -> &'static str {
        "prescribed_wall_motion"
    }
    fn validate(&self, scene: &Scene<'_, D>) -> SphResult<()> {
        let invalid = |reason| SphError::InvalidParameter {
            name: "wall_motion.body",
            value: self.body as f64,
            reason,
        };
        if scene.plugin::<WallBoundary>().is_none() {
            return Err(invalid(
                "a moving wall body needs the wall boundary (`.walls(WallBoundary { .. })`)",
            ));
        }
        let same = scene
            .plugins
            .iter()
            .filter_map(|p| (p.as_ref() as &dyn std::any::Any).downcast_ref::<Self>())
            .filter(|p| p.body == self.body)
            .count();
        if same > 1 {
            return Err(invalid("two motions for the same body"));
        }
        let axis = self.motion.axis();
        if !((axis.length() - 1.0).abs() < 1e-12 && (D::N == 3 || axis == DVec3::Z)) {
            return Err(invalid(
                "the rotation axis must be a unit vector (and z in 2D)",
            ));
        }
        Ok(())
    }
    fn describe(&self, m: &mut RunMetadata) {
        m.set(
            &format!("wall_motion.{}", self.body),
            format!("{:?}", self.motion),
        );
    }
    fn columns(&self, columns: &mut ParticleColumns) {
        // One set of columns for every body.
        if columns.contains("body") {
            return;
        }
        columns.add_u64::<WallBody<D>>("body", "", |b| b.body as u64);
        for (k, name) in ["x0", "y0", "z0"].into_iter().take(D::N).enumerate() {
            columns.add_f64::<WallBody<D>>(name, "m", move |b| b.reference.get(k));
        }
    }
    fn build(&self, sim: &mut Simulation<D>) -> SphResult<()> {
        let world = sim.world_mut();
        let first = !world.contains_resource::<WallMotions<D>>();
        world
            .get_resource_or_insert_with(WallMotions::<D>::default)
            .0
            .push((self.body, self.motion.clone()));
        if first {
            sim.add_system(SphSystems::Kinematics, prescribe_wall_motion::<D>);
        }
        Ok(())
    }
}

/// Places every [`WallBody`] particle at the time of the fluid's positions (`t + dt` after
/// the drift, `t` before the first force evaluation), with the rigid body's velocity and
/// acceleration there ([`rigid_kinematics`]).
pub fn prescribe_wall_motion<D: Dim>(
    clock: Res<Clock>,
    domain: Res<Domain<D>>,
    motions: Res<WallMotions<D>>,
    mut walls: Query<
        (
            &WallBody<D>,
            &mut Position<D>,
            &mut Velocity<D>,
            &mut WallAcceleration<D>,
        ),
        (With<Wall>, Without<Fluid>),
    >,
    mut placements: Local<Vec<(u32, Placement<D>)>>,
) {
    let t = if clock.ready {
        clock.time + clock.dt
    } else {
        clock.time
    };
    // Each body's motion evaluated once.
    placements.clear();
    placements.extend(
        motions
            .0
            .iter()
            .map(|(b, m)| (*b, Placement::new(m.as_ref(), t))),
    );
    for (body, mut r, mut u, mut a) in &mut walls {
        // A particle of a body without a motion stays where it is.
        let Some((_, place)) = placements.iter().find(|(b, _)| *b == body.body) else {
            continue;
        };
        let (rt, ut, at) = place.apply(body.reference);
        r.0 = domain.wrap(rt);
        u.0 = ut;
        a.0 = at;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dim::{D2, D3};
    use glam::DVec2;

    /// The rigid kinematics are the time derivatives of the path: velocity and acceleration
    /// against central differences of the position (truncation `O(dt^2)`, here ~1e-9), for a
    /// shake, a pitching rotation about an off-origin centre, and both at once in 3D.
    #[test]
    fn velocity_and_acceleration_are_derivatives_of_the_path() {
        #[derive(Debug)]
        struct Both(HarmonicTranslation<D3>, HarmonicRotation<D3>);
        impl WallMotion<D3> for Both {
            fn state(&self, t: f64) -> RigidState<DVec3> {
                let (a, b) = (
                    WallMotion::<D3>::state(&self.0, t),
                    WallMotion::<D3>::state(&self.1, t),
                );
                RigidState {
                    displacement: a.displacement,
                    velocity: a.velocity,
                    acceleration: a.acceleration,
                    ..b
                }
            }
            fn centre(&self) -> DVec3 {
                self.1.centre
            }
            fn axis(&self) -> DVec3 {
                self.1.axis
            }
        }
        fn check<D: Dim>(m: &dyn WallMotion<D>, r0: D::Vector) {
            let e = 1e-4;
            for t in [0.0, 0.3, 1.7] {
                let (_, u, a) = rigid_kinematics(m, r0, t);
                let (rp, up, _) = rigid_kinematics(m, r0, t + e);
                let (rm, um, _) = rigid_kinematics(m, r0, t - e);
                let du = (rp - rm) * (0.5 / e) - u;
                let da = (up - um) * (0.5 / e) - a;
                assert!(du.length() < 1e-6 * (1.0 + u.length()), "u at {t}: {du:?}");
                assert!(da.length() < 1e-6 * (1.0 + a.length()), "a at {t}: {da:?}");
            }
        }
        let shake = HarmonicTranslation::<D2> {
            amplitude: DVec2::new(0.05, 0.01),
            omega: 4.0,
        };
        check::<D2>(&shake, DVec2::new(0.3, 0.2));
        let pitch = HarmonicRotation::<D2> {
            amplitude: 0.2,
            omega: 3.0,
            centre: DVec2::new(0.5, 0.1),
            axis: DVec3::Z,
        };
        check::<D2>(&pitch, DVec2::new(0.9, 0.7));
        let both = Both(
            HarmonicTranslation {
                amplitude: DVec3::new(0.02, 0.0, 0.03),
                omega: 5.0,
            },
            HarmonicRotation {
                amplitude: 0.3,
                omega: 2.0,
                centre: DVec3::new(0.1, 0.2, 0.3),
                axis: DVec3::new(1.0, 2.0, 2.0) / 3.0,
            },
        );
        check::<D3>(&both, DVec3::new(0.9, -0.4, 0.5));
    }

    /// A steady rotation keeps every point at its distance from the axis, with speed
    /// `omega r` and the centripetal acceleration `omega^2 r` towards the axis.
    #[test]
    fn steady_rotation_is_a_circle() {
        let m = SteadyRotation::<D2> {
            omega: 2.0,
            centre: DVec2::new(1.0, 1.0),
            axis: DVec3::Z,
        };
        let r0 = DVec2::new(1.5, 1.0);
        for t in [0.0, 0.4, 2.0] {
            let (r, u, a) = rigid_kinematics::<D2>(&m, r0, t);
            let rho = r - m.centre;
            assert!((rho.length() - 0.5).abs() < 1e-15);
            assert!((u.length() - 1.0).abs() < 1e-15 && u.dot(rho).abs() < 1e-15);
            assert!((a + rho * 4.0).length() < 1e-14);
        }
        let (r, ..) = rigid_kinematics::<D2>(&m, r0, std::f64::consts::FRAC_PI_4);
        assert!((r - DVec2::new(1.0, 1.5)).length() < 1e-15);
    }
}
