//! Particle components: small newtypes, SI units.
//!
//! A fluid particle carries the four quantities the model rests on, [`Position`],
//! [`Velocity`], [`Entropy`] and [`Volume`], plus what the systems derive from them.
//! Vector components are generic over the dimension `D` (see [`crate::dim`]).

use crate::dim::{Dim, Vector};
use bevy_ecs::prelude::*;

/// Position `r_i` (m).
#[derive(Component, Copy, Clone, Debug, Default, PartialEq)]
#[repr(transparent)]
pub struct Position<D: Dim>(pub D::Vector);

impl<D: Dim> Position<D> {
    /// A column of positions (e.g. a table's, from `Query::contiguous_iter`) as the vectors
    /// it holds, without a copy.
    pub fn as_vectors(column: &[Self]) -> &[D::Vector] {
        // SAFETY: `Position<D>` is `repr(transparent)` over `D::Vector`: the same size,
        // alignment and layout, so the slice of one is a valid slice of the other.
        unsafe { std::slice::from_raw_parts(column.as_ptr().cast(), column.len()) }
    }
}

/// Velocity `u_i` (m/s). Between the drift and the closing kick of a step it holds the
/// predicted end-of-step velocity that the dissipative force is evaluated with.
#[derive(Component, Copy, Clone, Debug, Default, PartialEq)]
pub struct Velocity<D: Dim>(pub D::Vector);

/// Total force on the particle, `m_i du_i/dt` (N): the pressure system (II.19) opens it each
/// step, the dissipation and body-force systems add to it.
#[derive(Component, Copy, Clone, Debug, Default, PartialEq)]
pub struct Force<D: Dim>(pub D::Vector);

/// The dissipative force `Q_i^V` alone (N). Optional: the dissipation systems write it on
/// the fluid particles that have it, which are those of a scene whose plugins ask for it
/// (the paper's entropy form `h_i = -u_i . Q_i^V`, [`EntropyForm::Paper`](crate::systems::entropy::EntropyForm),
/// or [`RecordViscousForce`](crate::systems::dissipation::RecordViscousForce) for analysis),
/// so that the default model does not store it (16 B per particle in 2D, 24 B in 3D, plus
/// the ECS's change ticks).
#[derive(Component, Copy, Clone, Debug, Default, PartialEq)]
pub struct ViscousForce<D: Dim>(pub D::Vector);

/// This particle's share of the dissipation rate (W): half of `-u_ij . Q_ij` summed over its
/// pairs, so that `sum_i ViscousHeating_i = Phi_D = -sum_i u_i . Q_i^V` (A.2). It is the
/// frame-independent heating of the pairwise entropy form.
#[derive(Component, Copy, Clone, Debug, Default, PartialEq)]
pub struct ViscousHeating(pub f64);

/// Specific entropy `s_i` (J/(kg K)).
#[derive(Component, Copy, Clone, Debug, Default, PartialEq)]
pub struct Entropy(pub f64);

/// `ds_i/dt` (J/(kg K s)), from II.12.
#[derive(Component, Copy, Clone, Debug, Default, PartialEq)]
pub struct EntropyRate(pub f64);

/// Thermodynamic volume `V_i = 1 / sum_j W_ij` (m^n), II.16.
#[derive(Component, Copy, Clone, Debug, Default, PartialEq)]
pub struct Volume(pub f64);

/// Mass `m_i` (kg), constant.
#[derive(Component, Copy, Clone, Debug, Default, PartialEq)]
pub struct Mass(pub f64);

/// Density `rho_i = m_i / V_i` (kg/m^n), II.13.
#[derive(Component, Copy, Clone, Debug, Default, PartialEq)]
pub struct Density(pub f64);

/// Pressure `p_i = rho^2 de/drho |_s` (Pa), II.3.
#[derive(Component, Copy, Clone, Debug, Default, PartialEq)]
pub struct Pressure(pub f64);

/// Temperature `T_i = de/ds |_rho` (K), II.4.
#[derive(Component, Copy, Clone, Debug, Default, PartialEq)]
pub struct Temperature(pub f64);

/// A stable particle id, global across a run (and, later, across processes).
#[derive(Component, Copy, Clone, Debug, Default, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(transparent)]
pub struct ParticleId(pub u64);

impl ParticleId {
    /// A column of ids as the `u64`s it holds, without a copy.
    pub fn as_u64s(column: &[Self]) -> &[u64] {
        // SAFETY: `ParticleId` is `repr(transparent)` over `u64`.
        unsafe { std::slice::from_raw_parts(column.as_ptr().cast(), column.len()) }
    }
}

/// Marks a fluid particle: the systems of this crate act on entities with this marker.
#[derive(Component, Copy, Clone, Debug, Default, PartialEq, Eq)]
pub struct Fluid;

/// Marks a fluid particle of a distributed run that another rank owns: a copy of its state,
/// written by the halo exchange at the start of the step
/// ([`systems::decomposition`](crate::systems::decomposition)) so that the owned particles
/// near the cuts see complete neighbourhoods, and kept equal to its owner through the step by
/// the halo refreshes. A ghost appears in its neighbours' pair sums but has no neighbour list
/// of its own; the entity is kept for the next step's ghosts. Whole-system reductions (time
/// step, diagnostics, output) skip ghosts (`Without<Ghost>`), and so should a user system
/// that sums over the particles.
#[derive(Component, Copy, Clone, Debug, Default, PartialEq, Eq)]
pub struct Ghost;

/// Where the particle sits in this step's cell-ordered arrays (written by the neighbour
/// system). Pair systems gather into and scatter from those arrays through it.
#[derive(Component, Copy, Clone, Debug, Default, PartialEq, Eq)]
pub struct DenseIndex(pub u32);

/// The half-step state of the kick-drift-kick integrator: `u_(n+1/2)` (m/s) and
/// `s_(n+1/2)` (J/(kg K)).
#[derive(Component, Copy, Clone, Debug, Default, PartialEq)]
pub struct HalfStep<D: Dim> {
    /// `u_(n+1/2)` (m/s).
    pub velocity: D::Vector,
    /// `s_(n+1/2)` (J/(kg K)).
    pub entropy: f64,
}

/// Marker of a wall particle: fixed or moving with a prescribed [`Velocity`], never pushed by
/// the fluid. Its [`Pressure`] and [`WallSlipVelocity`] are extrapolated from the fluid each
/// step (see `systems::walls`), so that the fluid near a wall sees a complete kernel support.
#[derive(Component, Copy, Clone, Debug, Default, PartialEq, Eq)]
pub struct Wall;

/// The velocity a wall particle shows the fluid's dissipation term (m/s): for no-slip
/// `2 u_w - u~_w`, the prescribed wall velocity mirrored about the fluid's smoothed velocity
/// `u~_w` (Adami, Hu & Adams 2012, eq. 23).
#[derive(Component, Copy, Clone, Debug, Default, PartialEq)]
pub struct WallSlipVelocity<D: Dim>(pub D::Vector);

/// The velocity of a wall's surface in its own plane while the wall particles stay where
/// they are (m/s): a belt, a sliding lid, a rotating cylinder's skin. Optional, on wall
/// particles; the no-slip condition and the friction heating take the wall's velocity as
/// [`Velocity`] + this, while the wall is moved (and the continuity density sees it moving)
/// with [`Velocity`] alone. So a lid-driven cavity needs no periodic belt of wall particles.
#[derive(Component, Copy, Clone, Debug, Default, PartialEq)]
pub struct SurfaceVelocity<D: Dim>(pub D::Vector);

/// The acceleration of a wall particle (m/s^2), for walls in prescribed accelerated motion
/// (a shaken tank): optional, on wall particles. The extrapolated wall pressure (Adami, Hu &
/// Adams 2012, eq. 27) uses `g - a_w`, so that the fluid at an accelerating wall feels the
/// wall's inertia. Whatever prescribes the motion keeps it and the wall's [`Velocity`]
/// consistent.
#[derive(Component, Copy, Clone, Debug, Default, PartialEq)]
pub struct WallAcceleration<D: Dim>(pub D::Vector);

/// Membership of a wall particle in a rigid wall body in prescribed motion (a shaken or
/// rotating tank): `body` names the motion (a
/// [`PrescribedMotion`](crate::systems::walls::motion::PrescribedMotion) plugin), `reference`
/// is the particle's position in the body's reference placement (m), where the motion's
/// displacement and rotation are zero. The motion system sets [`Position`], [`Velocity`] and
/// [`WallAcceleration`] from it each step, exactly (not integrated).
#[derive(Component, Copy, Clone, Debug, Default, PartialEq)]
#[require(WallAcceleration<D>)]
pub struct WallBody<D: Dim> {
    /// The body's number.
    pub body: u32,
    /// Position in the reference placement (m).
    pub reference: D::Vector,
}

/// Everything a fluid particle needs, with derived quantities zeroed until the first
/// evaluation.
#[derive(Bundle, Clone, Debug)]
pub struct FluidParticle<D: Dim> {
    /// Stable id.
    pub id: ParticleId,
    /// Fluid marker.
    pub fluid: Fluid,
    /// `r` (m).
    pub position: Position<D>,
    /// `u` (m/s).
    pub velocity: Velocity<D>,
    /// `m` (kg).
    pub mass: Mass,
    /// `s` (J/(kg K)).
    pub entropy: Entropy,
    /// `V` (m^n).
    pub volume: Volume,
    /// `rho` (kg/m^n).
    pub density: Density,
    /// `p` (Pa).
    pub pressure: Pressure,
    /// `T` (K).
    pub temperature: Temperature,
    /// Total force (N).
    pub force: Force<D>,
    /// Share of the dissipation (W).
    pub heating: ViscousHeating,
    /// `ds/dt`.
    pub entropy_rate: EntropyRate,
    /// Slot in the cell-ordered arrays.
    pub dense: DenseIndex,
    /// Integrator state.
    pub half_step: HalfStep<D>,
}

impl<D: Dim> FluidParticle<D> {
    /// A fluid particle with id `id` at `position` (m), velocity `velocity` (m/s), mass `mass`
    /// (kg) and specific entropy `entropy` (J/(kg K)).
    pub fn new(id: u64, position: D::Vector, velocity: D::Vector, mass: f64, entropy: f64) -> Self {
        Self {
            id: ParticleId(id),
            fluid: Fluid,
            position: Position(position),
            velocity: Velocity(velocity),
            mass: Mass(mass),
            entropy: Entropy(entropy),
            volume: Volume(0.0),
            density: Density(0.0),
            pressure: Pressure(0.0),
            temperature: Temperature(0.0),
            force: Force(D::Vector::ZERO),
            heating: ViscousHeating(0.0),
            entropy_rate: EntropyRate(0.0),
            dense: DenseIndex(0),
            half_step: HalfStep { velocity, entropy },
        }
    }
}

/// Everything a wall particle needs: the same kinematic and thermodynamic components as a
/// fluid particle where the fluid's pair sums read them, and no integrator state.
#[derive(Bundle, Clone, Debug)]
pub struct WallParticle<D: Dim> {
    /// Stable id (shared id space with the fluid).
    pub id: ParticleId,
    /// Wall marker.
    pub wall: Wall,
    /// `r` (m).
    pub position: Position<D>,
    /// Prescribed wall velocity (m/s); the wall moves with it.
    pub velocity: Velocity<D>,
    /// `m` (kg), `rho0 V`: for output and mass-weighted analysis only.
    pub mass: Mass,
    /// `V` (m^n): the wall lattice's cell volume, constant.
    pub volume: Volume,
    /// `rho0` (kg/m^n), for output.
    pub density: Density,
    /// Extrapolated pressure (Pa).
    pub pressure: Pressure,
    /// Velocity shown to the dissipation term (m/s).
    pub slip: WallSlipVelocity<D>,
    /// Slot in the cell-ordered arrays.
    pub dense: DenseIndex,
}

impl<D: Dim> WallParticle<D> {
    /// A wall particle with id `id` at `position` (m) moving with `velocity` (m/s), of volume
    /// `volume` (m^n, the wall lattice's `dx^n`) and reference density `rho0` (kg/m^n).
    pub fn new(id: u64, position: D::Vector, velocity: D::Vector, volume: f64, rho0: f64) -> Self {
        Self {
            id: ParticleId(id),
            wall: Wall,
            position: Position(position),
            velocity: Velocity(velocity),
            mass: Mass(rho0 * volume),
            volume: Volume(volume),
            density: Density(rho0),
            pressure: Pressure(0.0),
            slip: WallSlipVelocity(velocity),
            dense: DenseIndex(0),
        }
    }
}
