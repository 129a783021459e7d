//! The particle-table column registry: every column of `particles/` is registered here,
//! the built-in ones by the module that owns the component, a user's own by the user, and
//! the writer knows none of them by name.

use crate::components::{DenseIndex, ParticleId};
use arrow_array::{ArrayRef, Float64Array, StringArray, UInt64Array};
use arrow_schema::{DataType, Field};
use bevy_ecs::component::Component;
use bevy_ecs::prelude::*;
use std::collections::HashMap;
use std::sync::Arc;

/// Fills one column for the rows of a snapshot. `ids[row]` is the particle id the row must
/// hold (in the cell order of the step's neighbour list; the table's rows are put in Z order
/// after extraction); the extractor returns an
/// array of `ids.len()` values, null where a particle lacks the component.
pub type Extract = Box<dyn FnMut(&mut World, &[u64]) -> ArrayRef + Send + Sync>;

/// One registered column.
pub struct ParticleColumn {
    /// Column name.
    pub name: String,
    /// Arrow type.
    pub data_type: DataType,
    /// SI unit, stored in the field metadata under `unit` (empty: dimensionless or none).
    pub unit: &'static str,
    extract: Extract,
}

impl std::fmt::Debug for ParticleColumn {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ParticleColumn")
            .field("name", &self.name)
            .field("data_type", &self.data_type)
            .finish()
    }
}

/// The registry of particle columns (a resource).
#[derive(Resource, Default, Debug)]
pub struct ParticleColumns {
    columns: Vec<ParticleColumn>,
}

/// Writes `value(c)` at the row of every entity with a [`DenseIndex`] whose id matches that
/// row, for a component `C`; rows without `C` stay `None`.
fn scatter<C: Component, T: Copy>(
    world: &mut World,
    ids: &[u64],
    value: &impl Fn(&C) -> T,
) -> Vec<Option<T>> {
    let mut out = vec![None; ids.len()];
    let mut q = world.query::<(&DenseIndex, &ParticleId, &C)>();
    for (d, id, c) in q.iter(world) {
        let row = d.0 as usize;
        // An entity spawned since the neighbour pass has a stale index: skip it.
        if ids.get(row) == Some(&id.0) {
            out[row] = Some(value(c));
        }
    }
    out
}

impl ParticleColumns {
    /// Registers a column; replaces one of the same name.
    pub fn add(
        &mut self,
        name: impl Into<String>,
        data_type: DataType,
        unit: &'static str,
        extract: Extract,
    ) -> &mut Self {
        let name = name.into();
        self.columns.retain(|c| c.name != name);
        self.columns.push(ParticleColumn {
            name,
            data_type,
            unit,
            extract,
        });
        self
    }

    /// Registers an `f64` column computed from component `C` (unit `unit`).
    pub fn add_f64<C: Component>(
        &mut self,
        name: impl Into<String>,
        unit: &'static str,
        value: impl Fn(&C) -> f64 + Send + Sync + 'static,
    ) -> &mut Self {
        self.add(
            name,
            DataType::Float64,
            unit,
            Box::new(move |world, ids| {
                Arc::new(
                    scatter::<C, f64>(world, ids, &value)
                        .into_iter()
                        .collect::<Float64Array>(),
                )
            }),
        )
    }

    /// Registers a `u64` column computed from component `C`.
    pub fn add_u64<C: Component>(
        &mut self,
        name: impl Into<String>,
        unit: &'static str,
        value: impl Fn(&C) -> u64 + Send + Sync + 'static,
    ) -> &mut Self {
        self.add(
            name,
            DataType::UInt64,
            unit,
            Box::new(move |world, ids| {
                Arc::new(
                    scatter::<C, u64>(world, ids, &value)
                        .into_iter()
                        .collect::<UInt64Array>(),
                )
            }),
        )
    }

    /// Registers a string column computed from component `C` (e.g. a marker's kind name).
    pub fn add_str<C: Component>(
        &mut self,
        name: impl Into<String>,
        value: impl Fn(&C) -> &'static str + Send + Sync + 'static,
    ) -> &mut Self {
        self.add(
            name,
            DataType::Utf8,
            "",
            Box::new(move |world, ids| {
                Arc::new(
                    scatter::<C, &'static str>(world, ids, &value)
                        .into_iter()
                        .collect::<StringArray>(),
                )
            }),
        )
    }

    /// The `kind` column: `fluid` or `wall`.
    pub fn add_kind(&mut self) -> &mut Self {
        self.add(
            "kind",
            DataType::Utf8,
            "",
            Box::new(|world, ids| {
                let mut out: Vec<Option<&'static str>> = vec![None; ids.len()];
                let mut q = world.query::<(
                    &DenseIndex,
                    &ParticleId,
                    Has<crate::components::Fluid>,
                    Has<crate::components::Wall>,
                )>();
                for (d, id, fluid, wall) in q.iter(world) {
                    let row = d.0 as usize;
                    if ids.get(row) == Some(&id.0) {
                        out[row] = if fluid {
                            Some("fluid")
                        } else if wall {
                            Some("wall")
                        } else {
                            None
                        };
                    }
                }
                Arc::new(out.into_iter().collect::<StringArray>())
            }),
        )
    }

    /// The registered column names, in table order.
    pub fn names(&self) -> Vec<&str> {
        self.columns.iter().map(|c| c.name.as_str()).collect()
    }

    /// Whether a column of that name is registered.
    pub fn contains(&self, name: &str) -> bool {
        self.columns.iter().any(|c| c.name == name)
    }

    /// Arrow fields of the registered columns (nullable, with the unit in the metadata).
    pub fn fields(&self) -> Vec<Field> {
        self.columns
            .iter()
            .map(|c| {
                let f = Field::new(&c.name, c.data_type.clone(), true);
                if c.unit.is_empty() {
                    f
                } else {
                    f.with_metadata(HashMap::from([("unit".to_string(), c.unit.to_string())]))
                }
            })
            .collect()
    }

    /// Extracts every column for the rows `ids`.
    pub fn extract(&mut self, world: &mut World, ids: &[u64]) -> Vec<ArrayRef> {
        self.columns
            .iter_mut()
            .map(|c| (c.extract)(world, ids))
            .collect()
    }
}
