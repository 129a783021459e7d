//! The integrator state of a fluid particle, named once: what a step boundary must carry for a
//! run to continue bit for bit (kick-drift-kick reads the forces and entropy rates of the end
//! of the previous step; the continuity form integrates the density).
//!
//! The one list below generates everything that depends on it:
//! - [`ParticleState`], the values of one particle;
//! - [`StateQuery`], the query that reads or writes them in a World (the last good copy a
//!   failed step restores);
//! - [`register_state_columns`], the particle table's columns (what a restart reads back);
//! - [`ParticleState::from_columns`] and [`ParticleState::write_bundle`], a restart's row into
//!   a new particle;
//! - [`StateArrays`], the same state as structure-of-arrays, moved into cell order with the
//!   particles (the plain-array reference step of the benchmark).
//!
//! Adding a state variable is one line here (and the component it names).

use crate::columns::ParticleColumns;
use crate::components::{Density, Entropy, EntropyRate, FluidParticle, Force, Position, Velocity};
use crate::dim::{Dim, Vector};
use bevy_ecs::query::QueryData;

/// A value of the state: a scalar or a vector, read and written per component.
pub trait StateValue: Copy + Default + Send + Sync + 'static {
    /// Components (1 for a scalar, `n` for a vector).
    const COMPONENTS: usize;
    /// Component `k`.
    fn component(self, k: usize) -> f64;
    /// Sets component `k`.
    fn set_component(&mut self, k: usize, value: f64);
}

impl StateValue for f64 {
    const COMPONENTS: usize = 1;
    fn component(self, _k: usize) -> f64 {
        self
    }
    fn set_component(&mut self, _k: usize, value: f64) {
        *self = value;
    }
}

impl<V: Vector + Default> StateValue for V {
    const COMPONENTS: usize = V::DIM;
    fn component(self, k: usize) -> f64 {
        self.get(k)
    }
    fn set_component(&mut self, k: usize, value: f64) {
        self.set(k, value);
    }
}

macro_rules! integrator_state {
    ($(
        $(#[doc = $doc:literal])*
        $field:ident: $comp:ident $(<$g:ident>)?, $value:ty, [$($col:literal),+], $unit2:literal, $unit3:literal;
    )*) => {
        /// One fluid particle's integrator state (see the [module docs](self)).
        #[derive(Copy, Clone, Debug, Default, PartialEq)]
        pub struct ParticleState<D: Dim> {
            $( $(#[doc = $doc])* pub $field: $value, )*
        }

        /// The query over a fluid particle's integrator state.
        #[derive(QueryData)]
        #[query_data(mutable)]
        pub struct StateQuery<D: Dim> {
            $( $(#[doc = $doc])* pub $field: &'static mut $comp$(<$g>)?, )*
        }

        impl<D: Dim> ParticleState<D> {
            /// The state of a queried particle.
            pub fn read(item: &StateQueryReadOnlyItem<'_, '_, D>) -> Self {
                Self { $( $field: item.$field.0, )* }
            }

            /// Writes the state into a queried particle.
            pub fn write(&self, item: &mut StateQueryItem<'_, '_, D>) {
                $( item.$field.0 = self.$field; )*
            }

            /// Writes the state into a particle about to be spawned.
            pub fn write_bundle(&self, bundle: &mut FluidParticle<D>) {
                $( bundle.$field = $comp(self.$field); )*
            }

            /// Appends the state's values to `out`, in [`columns`](Self::columns) order (what a
            /// distributed run sends when a particle changes rank or becomes a ghost).
            pub fn push_values(&self, out: &mut Vec<f64>) {
                $(
                    for k in 0..<$value as StateValue>::COMPONENTS {
                        out.push(self.$field.component(k));
                    }
                )*
            }

            /// Number of values [`push_values`](Self::push_values) appends.
            pub fn value_count() -> usize {
                0 $( + <$value as StateValue>::COMPONENTS )*
            }

            /// The state from values in [`columns`](Self::columns) order.
            pub fn from_values(values: &mut impl Iterator<Item = f64>) -> Self {
                let mut s = Self::default();
                $(
                    for k in 0..<$value as StateValue>::COMPONENTS {
                        s.$field.set_component(k, values.next().unwrap_or(f64::NAN));
                    }
                )*
                s
            }

            /// The particle-table column names of the state, for dimension `D`, in order.
            pub fn columns() -> Vec<&'static str> {
                let mut names = Vec::new();
                $( names.extend([$($col),+].iter().take(<$value as StateValue>::COMPONENTS)); )*
                names
            }

            /// The state from its columns' values, `value(column)` giving each
            /// ([`columns`](Self::columns) lists the names asked for).
            pub fn from_columns(mut value: impl FnMut(&'static str) -> f64) -> Self {
                let mut s = Self::default();
                $(
                    for (k, name) in [$($col),+].iter().take(<$value as StateValue>::COMPONENTS).enumerate() {
                        s.$field.set_component(k, value(name));
                    }
                )*
                s
            }
        }

        /// Registers the state's columns in the particle table, with their units.
        pub fn register_state_columns<D: Dim>(cols: &mut ParticleColumns) {
            $(
                let unit = if D::N == 2 { $unit2 } else { $unit3 };
                for (k, name) in [$($col),+].iter().take(<$value as StateValue>::COMPONENTS).enumerate() {
                    cols.add_f64::<$comp$(<$g>)?>(*name, unit, move |c| c.0.component(k));
                }
            )*
        }

        /// The integrator state of many particles as structure-of-arrays.
        #[derive(Clone, Debug, Default)]
        pub struct StateArrays<D: Dim> {
            $( $(#[doc = $doc])* pub $field: Vec<$value>, )*
        }

        impl<D: Dim> StateArrays<D> {
            /// Number of particles.
            pub fn len(&self) -> usize {
                self.position.len()
            }

            /// Whether there are none.
            pub fn is_empty(&self) -> bool {
                self.position.is_empty()
            }

            /// Appends one particle's state.
            pub fn push(&mut self, s: ParticleState<D>) {
                $( self.$field.push(s.$field); )*
            }

            /// Particle `i`'s state.
            pub fn get(&self, i: usize) -> ParticleState<D> {
                ParticleState { $( $field: self.$field[i], )* }
            }

            /// Moves element `k` of every array to slot `dense[k]`, through the arrays of
            /// `spare` (swapped in: no allocation once both have grown to size).
            pub fn scatter(&mut self, dense: &[u32], spare: &mut Self) {
                $(
                    spare.$field.clear();
                    spare.$field.resize(self.$field.len(), Default::default());
                    for (k, &d) in dense.iter().enumerate() {
                        spare.$field[d as usize] = self.$field[k];
                    }
                    std::mem::swap(&mut self.$field, &mut spare.$field);
                )*
            }
        }
    };
}

integrator_state! {
    /// `r` (m).
    position: Position<D>, D::Vector, ["x", "y", "z"], "m", "m";
    /// `u` (m/s).
    velocity: Velocity<D>, D::Vector, ["vx", "vy", "vz"], "m/s", "m/s";
    /// `s` (J/(kg K)).
    entropy: Entropy, f64, ["s"], "J/(kg K)", "J/(kg K)";
    /// Total force at the end of the last step (N), the first half kick's.
    force: Force<D>, D::Vector, ["fx", "fy", "fz"], "N", "N";
    /// `ds/dt` at the end of the last step (J/(kg K s)).
    entropy_rate: EntropyRate, f64, ["ds_dt"], "J/(kg K s)", "J/(kg K s)";
    /// `rho` (kg/m^n): derived under summation density, integrated under the continuity form.
    density: Density, f64, ["rho"], "kg/m^2", "kg/m^3";
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dim::{D2, D3};
    use glam::{DVec2, DVec3};

    #[test]
    fn columns_follow_the_dimension_and_round_trip() {
        assert_eq!(
            ParticleState::<D2>::columns(),
            ["x", "y", "vx", "vy", "s", "fx", "fy", "ds_dt", "rho"]
        );
        assert_eq!(ParticleState::<D3>::columns().len(), 12);
        let s = ParticleState::<D3> {
            position: DVec3::new(1.0, 2.0, 3.0),
            velocity: DVec3::new(-1.0, 0.5, 0.25),
            entropy: 7.0,
            force: DVec3::new(0.1, 0.2, 0.3),
            entropy_rate: -2.0,
            density: 1000.5,
        };
        let names = ParticleState::<D3>::columns();
        let mut values = Vec::new();
        let mut cols = ParticleColumns::default();
        register_state_columns::<D3>(&mut cols);
        assert_eq!(cols.names(), names);
        // Values in column order, then read back by name.
        for name in &names {
            let v = match *name {
                "x" => s.position.x,
                "y" => s.position.y,
                "z" => s.position.z,
                "vx" => s.velocity.x,
                "vy" => s.velocity.y,
                "vz" => s.velocity.z,
                "s" => s.entropy,
                "fx" => s.force.x,
                "fy" => s.force.y,
                "fz" => s.force.z,
                "ds_dt" => s.entropy_rate,
                "rho" => s.density,
                other => panic!("unexpected column {other}"),
            };
            values.push((*name, v));
        }
        let back = ParticleState::<D3>::from_columns(|name| {
            values.iter().find(|(n, _)| *n == name).unwrap().1
        });
        assert_eq!(back, s);
        let mut flat = Vec::new();
        s.push_values(&mut flat);
        assert_eq!(flat.len(), ParticleState::<D3>::value_count());
        assert_eq!(ParticleState::<D3>::from_values(&mut flat.into_iter()), s);
        let mut arrays = StateArrays::<D2>::default();
        for k in 0..3 {
            arrays.push(ParticleState {
                position: DVec2::splat(k as f64),
                ..Default::default()
            });
        }
        arrays.scatter(&[2, 0, 1], &mut StateArrays::default());
        assert_eq!(arrays.get(2).position, DVec2::splat(0.0));
        assert_eq!(arrays.get(0).position, DVec2::splat(1.0));
        assert_eq!(arrays.get(1).position, DVec2::splat(2.0));
    }
}
