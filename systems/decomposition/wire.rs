//! What travels of a particle in the exchange: the wire rows of the two classes of
//! particles it moves and copies as ghosts, the fluid and the walls.

use super::{Carrier, wire_width};
use crate::components::{
    Density, Fluid, FluidParticle, Ghost, HalfStep, Mass, ParticleId, Position, Pressure, Velocity,
    Volume, Wall, WallParticle, WallSlipVelocity,
};
use crate::dim::{Dim, Vector};
use crate::state::{ParticleState, StateQuery};
use bevy_ecs::component::ComponentId;
use bevy_ecs::prelude::*;

/// A class of particles the exchange moves and copies as ghosts: the fluid ([`FluidClass`])
/// or the walls ([`WallClass`]), each with what travels of one particle.
pub(super) trait Class<D: Dim> {
    /// The class's marker, and the filter of its owned particles.
    type Marker: Component;
    /// What travels of one particle, before the carried components.
    type Wire;
    /// Values per particle on the wire, before the carried components.
    fn width() -> usize;
    fn decode(values: &[f64]) -> Self::Wire;
    fn position(w: &Self::Wire) -> D::Vector;
    /// The owned particles `entities`' wire rows, with their carried components, as one
    /// message (little-endian `f64`s, written straight as bytes: the message is the only
    /// copy).
    fn encode(world: &mut World, entities: &[Entity], carried: &[Carrier]) -> Vec<u8>;
    /// Spawns owned particles from their wire rows.
    fn spawn(world: &mut World, arrived: &[Self::Wire]) -> Vec<Entity>;
    /// The ghost entities' components (for which ghosts may be reused).
    fn ghost_components(world: &mut World) -> Vec<ComponentId>;
    /// Overwrites the ghosts `pool` with the first `pool.len()` arrivals.
    fn overwrite(world: &mut World, pool: &[Entity], arrived: &[Self::Wire]);
    /// Spawns ghosts of `arrived`.
    fn spawn_ghosts(world: &mut World, arrived: &[Self::Wire]) -> Vec<Entity>;
}

/// Fluid particles: id (its bits), mass, volume, the [`ParticleState`] values, then the
/// half-step velocity and entropy. The volume travels because the continuity form's
/// prediction reads it in the drift, before the step's density sets it (after a restart,
/// whose first exchange moves every particle).
pub(super) struct FluidClass;

/// What travels of a fluid particle.
pub(super) struct Wire<D: Dim> {
    id: u64,
    mass: f64,
    volume: f64,
    state: ParticleState<D>,
    half: HalfStep<D>,
}

impl<D: Dim> Wire<D> {
    fn bundle(&self) -> FluidParticle<D> {
        let mut p = FluidParticle::<D>::new(
            self.id,
            self.state.position,
            self.state.velocity,
            self.mass,
            0.0,
        );
        self.state.write_bundle(&mut p);
        p.half_step = self.half;
        p.volume = Volume(self.volume);
        p
    }
}

impl<D: Dim> Class<D> for FluidClass {
    type Marker = Fluid;
    type Wire = Wire<D>;

    fn width() -> usize {
        3 + ParticleState::<D>::value_count() + D::N + 1
    }

    fn decode(values: &[f64]) -> Wire<D> {
        let mut it = values.iter().copied();
        let id = it.next().unwrap_or_default().to_bits();
        let mass = it.next().unwrap_or_default();
        let volume = it.next().unwrap_or_default();
        let state = ParticleState::<D>::from_values(&mut it);
        let velocity = vector::<D>(&mut it);
        let entropy = it.next().unwrap_or(f64::NAN);
        Wire {
            id,
            mass,
            volume,
            state,
            half: HalfStep { velocity, entropy },
        }
    }

    fn position(w: &Wire<D>) -> D::Vector {
        w.state.position
    }

    fn encode(world: &mut World, entities: &[Entity], carried: &[Carrier]) -> Vec<u8> {
        let mut q = world.query_filtered::<
            (&ParticleId, &Mass, &Volume, &HalfStep<D>, StateQuery<D>),
            (With<Fluid>, Without<Ghost>),
        >();
        let width = <Self as Class<D>>::width() + wire_width(carried);
        let mut out = Vec::with_capacity(8 * width * entities.len());
        let mut row = Vec::with_capacity(width);
        for &e in entities {
            if let Ok((id, m, v, half, s)) = q.get(world, e) {
                row.clear();
                row.extend([f64::from_bits(id.0), m.0, v.0]);
                ParticleState::read(&s).push_values(&mut row);
                push_vector::<D>(&mut row, half.velocity);
                row.push(half.entropy);
                for c in carried {
                    (c.encode)(world, e, &mut row);
                }
                out.extend(row.iter().flat_map(|v| v.to_le_bytes()));
            }
        }
        out
    }

    fn spawn(world: &mut World, arrived: &[Wire<D>]) -> Vec<Entity> {
        world
            .spawn_batch(arrived.iter().map(Wire::bundle).collect::<Vec<_>>())
            .collect()
    }

    fn ghost_components(world: &mut World) -> Vec<ComponentId> {
        world
            .register_bundle::<(FluidParticle<D>, Ghost)>()
            .contributed_components()
            .to_vec()
    }

    fn overwrite(world: &mut World, pool: &[Entity], arrived: &[Wire<D>]) {
        let mut q = world.query_filtered::<(
            &mut ParticleId,
            &mut Mass,
            &mut Volume,
            &mut HalfStep<D>,
            StateQuery<D>,
        ), (With<Fluid>, With<Ghost>)>();
        for (&e, w) in pool.iter().zip(arrived) {
            if let Ok((mut id, mut m, mut v, mut half, mut s)) = q.get_mut(world, e) {
                id.0 = w.id;
                m.0 = w.mass;
                v.0 = w.volume;
                *half = w.half;
                w.state.write(&mut s);
            }
        }
    }

    fn spawn_ghosts(world: &mut World, arrived: &[Wire<D>]) -> Vec<Entity> {
        world
            .spawn_batch(
                arrived
                    .iter()
                    .map(|w| (w.bundle(), Ghost))
                    .collect::<Vec<_>>(),
            )
            .collect()
    }
}

/// Wall particles: id, mass, volume, density, the extrapolated pressure, position, velocity
/// and no-slip velocity; their optional components ([`SurfaceVelocity`], [`WallBody`],
/// [`WallAcceleration`]) travel as carried ones ([`wall_carriers`]).
pub(super) struct WallClass;

impl<D: Dim> Class<D> for WallClass {
    type Marker = Wall;
    type Wire = WallParticle<D>;

    fn width() -> usize {
        5 + 3 * D::N
    }

    fn decode(values: &[f64]) -> WallParticle<D> {
        let mut it = values.iter().copied();
        let mut next = || it.next().unwrap_or(f64::NAN);
        let (id, mass, volume, density, pressure) =
            (next().to_bits(), next(), next(), next(), next());
        let position = vector::<D>(&mut it);
        let velocity = vector::<D>(&mut it);
        let slip = vector::<D>(&mut it);
        let mut w = WallParticle::<D>::new(id, position, velocity, volume, density);
        w.mass = Mass(mass);
        w.pressure = Pressure(pressure);
        w.slip = WallSlipVelocity(slip);
        w
    }

    fn position(w: &WallParticle<D>) -> D::Vector {
        w.position.0
    }

    fn encode(world: &mut World, entities: &[Entity], carried: &[Carrier]) -> Vec<u8> {
        let mut q = world.query_filtered::<WallRow<D>, (With<Wall>, Without<Ghost>)>();
        let width = <Self as Class<D>>::width() + wire_width(carried);
        let mut out = Vec::with_capacity(8 * width * entities.len());
        let mut row = Vec::with_capacity(width);
        for &e in entities {
            if let Ok((id, m, v, rho, p, r, u, slip)) = q.get(world, e) {
                row.clear();
                row.extend([f64::from_bits(id.0), m.0, v.0, rho.0, p.0]);
                push_vector::<D>(&mut row, r.0);
                push_vector::<D>(&mut row, u.0);
                push_vector::<D>(&mut row, slip.0);
                for c in carried {
                    (c.encode)(world, e, &mut row);
                }
                out.extend(row.iter().flat_map(|v| v.to_le_bytes()));
            }
        }
        out
    }

    fn spawn(world: &mut World, arrived: &[WallParticle<D>]) -> Vec<Entity> {
        world.spawn_batch(arrived.to_vec()).collect()
    }

    fn ghost_components(world: &mut World) -> Vec<ComponentId> {
        world
            .register_bundle::<(WallParticle<D>, Ghost)>()
            .contributed_components()
            .to_vec()
    }

    fn overwrite(world: &mut World, pool: &[Entity], arrived: &[WallParticle<D>]) {
        let mut q = world.query_filtered::<(
            &mut ParticleId,
            &mut Mass,
            &mut Volume,
            &mut Density,
            &mut Pressure,
            &mut Position<D>,
            &mut Velocity<D>,
            &mut WallSlipVelocity<D>,
        ), (With<Wall>, With<Ghost>)>();
        for (&e, w) in pool.iter().zip(arrived) {
            if let Ok((mut id, mut m, mut v, mut rho, mut p, mut r, mut u, mut slip)) =
                q.get_mut(world, e)
            {
                (*id, *m, *v, *rho, *p) = (w.id, w.mass, w.volume, w.density, w.pressure);
                (*r, *u, *slip) = (w.position, w.velocity, w.slip);
            }
        }
    }

    fn spawn_ghosts(world: &mut World, arrived: &[WallParticle<D>]) -> Vec<Entity> {
        world
            .spawn_batch(
                arrived
                    .iter()
                    .map(|w| (w.clone(), Ghost))
                    .collect::<Vec<_>>(),
            )
            .collect()
    }
}

/// What [`WallClass::encode`] reads of an owned wall particle.
type WallRow<D> = (
    &'static ParticleId,
    &'static Mass,
    &'static Volume,
    &'static Density,
    &'static Pressure,
    &'static Position<D>,
    &'static Velocity<D>,
    &'static WallSlipVelocity<D>,
);

/// The next `D::N` values as a vector (`NaN` past the end).
fn vector<D: Dim>(it: &mut impl Iterator<Item = f64>) -> D::Vector {
    let mut v = D::Vector::ZERO;
    for k in 0..D::N {
        v.set(k, it.next().unwrap_or(f64::NAN));
    }
    v
}

fn push_vector<D: Dim>(out: &mut Vec<f64>, v: D::Vector) {
    out.extend((0..D::N).map(|k| v.get(k)));
}

pub(super) fn coords<D: Dim>(r: D::Vector) -> [f64; 3] {
    let mut x = [0.0; 3];
    for (k, x) in x.iter_mut().enumerate().take(D::N) {
        *x = r.get(k);
    }
    x
}
