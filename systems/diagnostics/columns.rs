//! Diagnostics columns a plugin registers: one value per step, reduced over the ranks, a
//! column of the `diagnostics/` table with its unit (ecsph's extension point, beside the
//! work terms of [`ExternalWork`](super::ExternalWork)).

use crate::distributed::Ranks;
use crate::error::{SphError, SphResult};
use bevy_ecs::prelude::*;

/// How the ranks' values of a column combine into the run's.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum Reduce {
    /// Summed over the ranks (counts, totals).
    Sum,
    /// The largest over the ranks (a deepest penetration, a peak).
    Max,
}

/// The Arrow type of a column in the `diagnostics/` table.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum ColumnType {
    /// `Float64`.
    F64,
    /// `UInt64`: a count (the value is carried as `f64`, exact below 2^53).
    U64,
}

/// One registered column: its name, SI unit (empty for a count), type and reduction.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub struct DiagnosticsColumn {
    /// The column's name in the `diagnostics/` table.
    pub name: &'static str,
    /// Its SI unit (the field's `unit` metadata; empty for none).
    pub unit: &'static str,
    /// Its Arrow type.
    pub ty: ColumnType,
    /// How the ranks' values combine.
    pub reduce: Reduce,
}

impl DiagnosticsColumn {
    /// A `Float64` column summed over the ranks.
    pub const fn sum(name: &'static str, unit: &'static str) -> Self {
        Self {
            name,
            unit,
            ty: ColumnType::F64,
            reduce: Reduce::Sum,
        }
    }

    /// A `Float64` column, the largest of the ranks' values.
    pub const fn max(name: &'static str, unit: &'static str) -> Self {
        Self {
            name,
            unit,
            ty: ColumnType::F64,
            reduce: Reduce::Max,
        }
    }

    /// A `UInt64` count summed over the ranks.
    pub const fn count(name: &'static str) -> Self {
        Self {
            name,
            unit: "",
            ty: ColumnType::U64,
            reduce: Reduce::Sum,
        }
    }
}

/// The diagnostics columns the plugins registered
/// ([`SphPlugin::diagnostics_columns`](crate::plugin::SphPlugin::diagnostics_columns)) and
/// this rank's value of each in the current step. A plugin's system [`set`](Self::set)s its
/// value every step before the Diagnostics set; the diagnostics reduce each over the ranks
/// into [`Diagnostics::columns`](super::Diagnostics::columns), and the `diagnostics/` table
/// has a column for each, after the built-in ones. A value not set in a step keeps the last
/// one.
///
/// ```
/// use ecsph::prelude::*;
/// use ecsph::systems::diagnostics::{DiagnosticsColumn, DiagnosticsColumns};
///
/// let mut columns = DiagnosticsColumns::default();
/// columns.register(DiagnosticsColumn::max("max_pressure", "Pa"))?;
/// columns.set("max_pressure", 2.5e4)?;
/// assert_eq!(columns.values(), &[2.5e4]);
/// assert!(columns.set("min_pressure", 0.0).is_err());
/// # Ok::<(), SphError>(())
/// ```
#[derive(Resource, Clone, Debug, Default, PartialEq)]
pub struct DiagnosticsColumns {
    columns: Vec<DiagnosticsColumn>,
    values: Vec<f64>,
}

impl DiagnosticsColumns {
    /// Registers `column` (done by the builder for each plugin's
    /// [`diagnostics_columns`](crate::plugin::SphPlugin::diagnostics_columns)), its value 0.
    ///
    /// # Errors
    /// [`SphError::InvalidParameter`] if the name is empty, is a built-in column's or another
    /// plugin registered it.
    pub fn register(&mut self, column: DiagnosticsColumn) -> SphResult<()> {
        let name = column.name;
        let taken = self.columns.iter().any(|c| c.name == name)
            || crate::output::BUILT_IN_DIAGNOSTICS.contains(&name)
            || name.starts_with("work_");
        if name.is_empty() || taken {
            return Err(SphError::InvalidParameter {
                name: "diagnostics_columns",
                value: f64::NAN,
                reason: "a diagnostics column's name must be non-empty, not a built-in column's \
                         nor start with work_, and differ from every other plugin's",
            });
        }
        self.columns.push(column);
        self.values.push(0.0);
        Ok(())
    }

    /// Sets this rank's value of the column `name` for the current step.
    ///
    /// # Errors
    /// [`SphError::InvalidParameter`] if no plugin registered `name`, or `value` is not
    /// finite (or, for a count, negative or fractional).
    pub fn set(&mut self, name: &str, value: f64) -> SphResult<()> {
        let Some(k) = self.columns.iter().position(|c| c.name == name) else {
            return Err(SphError::InvalidParameter {
                name: "DiagnosticsColumns::set",
                value,
                reason: "no plugin registered a diagnostics column of this name \
                         (SphPlugin::diagnostics_columns)",
            });
        };
        let count = self.columns[k].ty == ColumnType::U64;
        if !value.is_finite() || (count && (value < 0.0 || value.fract() != 0.0)) {
            return Err(SphError::InvalidParameter {
                name: "DiagnosticsColumns::set",
                value,
                reason: "a diagnostics value must be finite, and a count a whole number >= 0",
            });
        }
        self.values[k] = value;
        Ok(())
    }

    /// The registered columns, in registration order.
    pub fn columns(&self) -> &[DiagnosticsColumn] {
        &self.columns
    }

    /// This rank's values, in registration order.
    pub fn values(&self) -> &[f64] {
        &self.values
    }

    /// The values combined over the ranks, each by its [`Reduce`] (two collectives at most,
    /// none on one rank or without columns).
    pub(crate) fn reduced(&self, ranks: Option<&Ranks>) -> SphResult<Vec<f64>> {
        let mut values = self.values.clone();
        let Some(ranks) = ranks else {
            return Ok(values);
        };
        for reduce in [Reduce::Sum, Reduce::Max] {
            let of: Vec<usize> = (0..self.columns.len())
                .filter(|&k| self.columns[k].reduce == reduce)
                .collect();
            if of.is_empty() {
                continue;
            }
            let mut these: Vec<f64> = of.iter().map(|&k| values[k]).collect();
            match reduce {
                Reduce::Sum => ranks.sum(&mut these)?,
                Reduce::Max => ranks.max(&mut these)?,
            }
            for (&k, v) in of.iter().zip(these) {
                values[k] = v;
            }
        }
        Ok(values)
    }
}
