//! The `diagnostics/` table: its schema (each column with its SI unit) and one batch of rows.

use crate::dim::Dim;
use crate::systems::diagnostics::{ColumnType, Diagnostics, DiagnosticsColumn, ExternalWork};
use arrow_array::{ArrayRef, Float64Array, RecordBatch, StringArray, UInt64Array};
use arrow_schema::{DataType, Field, Schema, SchemaRef};
use bevy_ecs::prelude::*;
use std::sync::Arc;

/// A field with its SI unit in the field metadata under `unit` (as the particle columns).
pub fn field_with_unit(name: &str, data_type: DataType, nullable: bool, unit: &str) -> Field {
    let f = Field::new(name, data_type, nullable);
    if unit.is_empty() {
        f
    } else {
        f.with_metadata(std::collections::HashMap::from([(
            "unit".to_string(),
            unit.to_string(),
        )]))
    }
}

/// The built-in columns of the `diagnostics/` table (3D names included), which a plugin's
/// [`DiagnosticsColumn`] may not take.
pub const BUILT_IN_DIAGNOSTICS: &[&str] = &[
    "step",
    "time",
    "dt",
    "dt_limit",
    "kinetic",
    "internal",
    "potential",
    "total",
    "px",
    "py",
    "pz",
    "lx",
    "ly",
    "lz",
    "dissipation",
    "max_speed",
    "rho_min",
    "rho_max",
    "particles",
    "wall_work",
];

/// The schema of the `diagnostics/` table for dimension `D` of a scene without plugin
/// columns, each field with its unit (energies relative to the EOS reference state, see
/// [`Diagnostics::internal`]).
pub fn diagnostics_schema<D: Dim>() -> SchemaRef {
    diagnostics_schema_with::<D>(&[], &[])
}

/// [`diagnostics_schema`] followed by a `work_<name>` column (J) for each of the plugins'
/// work terms ([`ExternalWork`](crate::systems::diagnostics::ExternalWork)), then each
/// plugin's registered column
/// ([`DiagnosticsColumns`](crate::systems::diagnostics::DiagnosticsColumns)).
pub fn diagnostics_schema_with<D: Dim>(
    work_terms: &[&str],
    columns: &[DiagnosticsColumn],
) -> SchemaRef {
    let f64 = |name: &str, unit: &str| field_with_unit(name, DataType::Float64, false, unit);
    let density = if D::N == 2 { "kg/m^2" } else { "kg/m^3" };
    let mut fields = vec![
        Field::new("step", DataType::UInt64, false),
        f64("time", "s"),
        f64("dt", "s"),
        Field::new("dt_limit", DataType::Utf8, false),
        f64("kinetic", "J"),
        f64("internal", "J"),
        f64("potential", "J"),
        f64("total", "J"),
    ];
    for (k, c) in momentum_names::<D>().into_iter().enumerate() {
        let unit = if k < D::N { "kg m/s" } else { "kg m^2/s" };
        fields.push(f64(c, unit));
    }
    fields.push(f64("dissipation", "W"));
    fields.push(f64("max_speed", "m/s"));
    fields.push(f64("rho_min", density));
    fields.push(f64("rho_max", density));
    fields.push(Field::new("particles", DataType::UInt64, false));
    fields.push(f64("wall_work", "J"));
    for name in work_terms {
        fields.push(f64(&ExternalWork::column(name), "J"));
    }
    for c in columns {
        let ty = match c.ty {
            ColumnType::F64 => DataType::Float64,
            ColumnType::U64 => DataType::UInt64,
        };
        fields.push(field_with_unit(c.name, ty, false, c.unit));
    }
    Arc::new(Schema::new(fields))
}

/// Linear then angular momentum column names: `px, py, lz` in 2D, six columns in 3D.
fn momentum_names<D: Dim>() -> Vec<&'static str> {
    if D::N == 2 {
        vec!["px", "py", "lz"]
    } else {
        vec!["px", "py", "pz", "lx", "ly", "lz"]
    }
}

pub(super) fn diagnostics_batch<D: Dim>(
    rows: &[Diagnostics],
    work_terms: &[&str],
    columns: &[DiagnosticsColumn],
) -> Result<RecordBatch, arrow_schema::ArrowError> {
    let f = |g: &dyn Fn(&Diagnostics) -> f64| -> ArrayRef {
        Arc::new(rows.iter().map(g).collect::<Float64Array>())
    };
    let mut cols: Vec<ArrayRef> = vec![
        Arc::new(rows.iter().map(|d| d.step).collect::<UInt64Array>()),
        f(&|d| d.time),
        f(&|d| d.dt),
        Arc::new(
            rows.iter()
                .map(|d| Some(d.dt_limit.name()))
                .collect::<StringArray>(),
        ),
        f(&|d| d.kinetic),
        f(&|d| d.internal),
        f(&|d| d.potential),
        f(&|d| d.total),
    ];
    if D::N == 2 {
        cols.push(f(&|d| d.momentum.x));
        cols.push(f(&|d| d.momentum.y));
        cols.push(f(&|d| d.angular_momentum.z));
    } else {
        for k in 0..3 {
            cols.push(f(&|d| d.momentum[k]));
        }
        for k in 0..3 {
            cols.push(f(&|d| d.angular_momentum[k]));
        }
    }
    cols.push(f(&|d| d.dissipation));
    cols.push(f(&|d| d.max_speed));
    cols.push(f(&|d| d.min_density));
    cols.push(f(&|d| d.max_density));
    cols.push(Arc::new(
        rows.iter().map(|d| d.particles).collect::<UInt64Array>(),
    ));
    cols.push(f(&|d| d.wall_work));
    for k in 0..work_terms.len() {
        cols.push(f(&|d| d.work.get(k).copied().unwrap_or(0.0)));
    }
    for (k, c) in columns.iter().enumerate() {
        let value = |d: &Diagnostics| d.columns.get(k).copied().unwrap_or(0.0);
        cols.push(match c.ty {
            ColumnType::F64 => f(&value),
            // A count, whole and >= 0 by `DiagnosticsColumns::set`.
            ColumnType::U64 => Arc::new(
                rows.iter()
                    .map(|d| value(d) as u64)
                    .collect::<UInt64Array>(),
            ),
        });
    }
    RecordBatch::try_new(diagnostics_schema_with::<D>(work_terms, columns), cols)
}
