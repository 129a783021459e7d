//! Reading snapshots back: restart a run from a `particles/` file.

use super::META_PREFIX;
use crate::clock::{Clock, DtLimit};
use crate::components::{Fluid, FluidParticle, Wall, WallParticle};
use crate::dim::{Dim, Vector};
use crate::error::{SphError, SphResult};
use crate::state::ParticleState;
use crate::systems::timestep::PluginStepLimits;
use arrow_array::{Array, Float64Array, RecordBatch, StringArray, UInt64Array};
use arrow_schema::DataType;
use bevy_ecs::prelude::*;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use std::collections::HashMap;
use std::path::Path;

mod parts;
pub use parts::{
    RegionRead, RowGroup, read_snapshot_parts, read_snapshot_positions, read_snapshot_region,
    read_snapshot_share, snapshot_parts, snapshot_row_groups,
};

/// A snapshot read into memory: its rows and its `ecsph.` metadata (prefix removed).
#[derive(Debug, Clone)]
pub struct Snapshot {
    /// All rows.
    pub batch: RecordBatch,
    /// Run metadata.
    pub metadata: HashMap<String, String>,
}

/// Reads a Parquet file from any `ChunkReader` (a file, or `bytes::Bytes` in memory).
///
/// A damaged file is a [`SphError::Parquet`] naming it: the footer's byte ranges are checked
/// against the file's length before any page is read, batches are decoded 8192 rows at a time
/// (memory follows the rows actually present, not a count the footer declares), the decoded
/// rows must equal the declared ones, and a panic of the decoder on data it does not expect
/// is caught and reported as the corruption it is.
pub fn read_snapshot_from<R: parquet::file::reader::ChunkReader + 'static>(
    reader: R,
    path: &Path,
) -> SphResult<Snapshot> {
    read_rows_from(reader, path, None, None)
}

/// [`read_snapshot_from`] of the row groups `groups` (`None`: all) and of the columns
/// `columns` (`None`: all; a name the file lacks is left out).
fn read_rows_from<R: parquet::file::reader::ChunkReader + 'static>(
    reader: R,
    path: &Path,
    groups: Option<Vec<usize>>,
    columns: Option<&[&str]>,
) -> SphResult<Snapshot> {
    guarded(path, || decode(reader, path, groups, columns, None)).map(|(s, _)| s)
}

/// Which rows of a decoded batch to keep.
type RowFilter<'a> = &'a dyn Fn(&RecordBatch) -> SphResult<arrow_array::BooleanArray>;

/// [`read_rows_from`] of every column, keeping of each decoded batch the rows `keep` selects,
/// so that the rows dropped never accumulate; also returns the rows decoded.
fn read_rows_kept<R: parquet::file::reader::ChunkReader + 'static>(
    reader: R,
    path: &Path,
    groups: Vec<usize>,
    keep: RowFilter,
) -> SphResult<(Snapshot, usize)> {
    guarded(path, || {
        decode(reader, path, Some(groups), None, Some(keep))
    })
}

/// The number of row groups of the Parquet file at `path` (its footer only).
fn row_group_count(path: &Path) -> SphResult<usize> {
    let file = std::fs::File::open(path).map_err(|e| SphError::io("opening", path, e))?;
    guarded(path, || {
        ParquetRecordBatchReaderBuilder::try_new(file)
            .map(|b| b.metadata().num_row_groups())
            .map_err(|e| SphError::parquet(path, e))
    })
}

/// `read`, with a panic of the Parquet decoder on data it does not expect reported as the
/// corruption it is.
fn guarded<T>(path: &Path, read: impl FnOnce() -> SphResult<T>) -> SphResult<T> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(read)).unwrap_or_else(|panic| {
        let what = panic
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| panic.downcast_ref::<String>().cloned())
            .unwrap_or_default();
        Err(SphError::parquet(
            path,
            format!("the file is corrupt (the Parquet decoder stopped: {what})"),
        ))
    })
}

fn decode<R: parquet::file::reader::ChunkReader + 'static>(
    reader: R,
    path: &Path,
    groups: Option<Vec<usize>>,
    columns: Option<&[&str]>,
    keep: Option<RowFilter>,
) -> SphResult<(Snapshot, usize)> {
    let length = reader.len();
    let builder =
        ParquetRecordBatchReaderBuilder::try_new(reader).map_err(|e| SphError::parquet(path, e))?;
    for (g, group) in builder.metadata().row_groups().iter().enumerate() {
        for (c, column) in group.columns().iter().enumerate() {
            let start = column
                .dictionary_page_offset()
                .unwrap_or(column.data_page_offset());
            let size = column.compressed_size();
            let inside = start >= 0
                && size >= 0
                && (start as u64)
                    .checked_add(size as u64)
                    .is_some_and(|end| end <= length);
            if !inside {
                return Err(SphError::parquet(
                    path,
                    format!(
                        "the file is corrupt: column chunk {c} of row group {g} claims bytes \
                     {start}..{start}+{size} of a {length}-byte file"
                    ),
                ));
            }
        }
    }
    let metadata: HashMap<String, String> = builder
        .metadata()
        .file_metadata()
        .key_value_metadata()
        .map(|kv| {
            kv.iter()
                .filter_map(|k| {
                    Some((
                        k.key.strip_prefix(META_PREFIX)?.to_string(),
                        k.value.clone()?,
                    ))
                })
                .collect()
        })
        .unwrap_or_default();
    let declared = match &groups {
        None => builder.metadata().file_metadata().num_rows(),
        Some(groups) => {
            let all = builder.metadata().row_groups();
            if let Some(g) = groups.iter().find(|&&g| g >= all.len()) {
                return Err(SphError::parquet(
                    path,
                    format!("row group {g} asked of a file of {}", all.len()),
                ));
            }
            groups.iter().map(|&g| all[g].num_rows()).sum()
        }
    };
    let mut builder = builder.with_batch_size(8192);
    if let Some(groups) = groups {
        builder = builder.with_row_groups(groups);
    }
    if let Some(columns) = columns {
        let mask = parquet::arrow::ProjectionMask::columns(
            builder.parquet_schema(),
            columns.iter().copied(),
        );
        builder = builder.with_projection(mask);
    }
    let reader = builder.build().map_err(|e| SphError::parquet(path, e))?;
    let schema = arrow_array::RecordBatchReader::schema(&reader);
    let mut decoded = 0;
    let mut batches = Vec::new();
    for batch in reader {
        let batch = batch.map_err(|e| SphError::parquet(path, e))?;
        decoded += batch.num_rows();
        batches.push(match keep {
            Some(keep) => arrow_select::filter::filter_record_batch(&batch, &keep(&batch)?)
                .map_err(|e| SphError::parquet(path, e))?,
            None => batch,
        });
    }
    let batch = arrow_select::concat::concat_batches(&schema, &batches)
        .map_err(|e| SphError::parquet(path, e))?;
    if i64::try_from(decoded) != Ok(declared) {
        return Err(SphError::parquet(
            path,
            format!(
                "the footer declares {declared} rows, the row groups hold {decoded}: the file \
                 is corrupt"
            ),
        ));
    }
    Ok((Snapshot { batch, metadata }, decoded))
}

/// `"0.5"` or `"[0.0, 1.5]"` as numbers; `None` for anything else.
fn numbers(text: &str) -> Option<Vec<f64>> {
    let inner = text.trim().trim_start_matches('[').trim_end_matches(']');
    inner
        .split(',')
        .map(|t| t.trim().parse::<f64>().ok())
        .collect()
}

/// Reads a snapshot file.
pub fn read_snapshot(path: &Path) -> SphResult<Snapshot> {
    let file = std::fs::File::open(path).map_err(|e| SphError::io("opening", path, e))?;
    read_snapshot_from(file, path)
}

/// An Arrow array type a restart reads, with the data type it names in errors.
trait Column: Array + 'static {
    const TYPE: DataType;
}

impl Column for Float64Array {
    const TYPE: DataType = DataType::Float64;
}

impl Column for UInt64Array {
    const TYPE: DataType = DataType::UInt64;
}

impl Column for StringArray {
    const TYPE: DataType = DataType::Utf8;
}

impl Snapshot {
    /// Column `name` as array type `A`, complete (no missing values).
    fn column<A: Column>(&self, name: &str, path: &Path) -> SphResult<&A> {
        self.column_except::<A>(name, path, &[])
    }

    /// Column `name` as array type `A`, missing values allowed only in rows `optional[row]`
    /// (wall rows, for the columns of fluid-only components).
    fn column_except<A: Column>(
        &self,
        name: &str,
        path: &Path,
        optional: &[bool],
    ) -> SphResult<&A> {
        let restart = |reason: String| SphError::Restart {
            path: path.display().to_string(),
            reason,
        };
        let col = self
            .batch
            .column_by_name(name)
            .ok_or_else(|| restart(format!("column `{name}` is missing")))?;
        let arr = col.as_any().downcast_ref::<A>().ok_or_else(|| {
            restart(format!(
                "column `{name}` has type {}, expected {}",
                col.data_type(),
                A::TYPE
            ))
        })?;
        let missing = (0..arr.len())
            .filter(|&row| arr.is_null(row) && !optional.get(row).copied().unwrap_or(false))
            .count();
        if missing > 0 {
            return Err(restart(format!(
                "column `{name}` has {missing} missing values"
            )));
        }
        Ok(arr)
    }

    fn f64_column(&self, name: &str, path: &Path) -> SphResult<&Float64Array> {
        self.column::<Float64Array>(name, path)
    }

    fn meta_f64(&self, key: &str, path: &Path) -> SphResult<f64> {
        self.metadata
            .get(key)
            .and_then(|v| v.parse().ok())
            .ok_or_else(|| SphError::Restart {
                path: path.display().to_string(),
                reason: format!("metadata `{META_PREFIX}{key}` is missing or not a number"),
            })
    }

    /// The snapshot's kernel, smoothing length and box against the simulation's run metadata:
    /// a snapshot of another scene (another resolution or box) is refused, since its
    /// neighbour sums and integrator state would not continue the run.
    fn check_scene(&self, world: &World, path: &Path) -> SphResult<()> {
        let Some(ours) = world.get_resource::<crate::output::RunMetadata>() else {
            return Ok(());
        };
        for key in ["kernel", "h", "domain_lower", "domain_upper", "periodic"] {
            let (Some(theirs), Some(mine)) = (self.metadata.get(key), ours.get(key)) else {
                continue;
            };
            // Numbers (and lists of them) compare as numbers to round-off, so that an h
            // computed as 1.5 * 0.05 continues a run set up with 1.5 / 20; the rest as text.
            let same = match (numbers(theirs), numbers(mine)) {
                (Some(a), Some(b)) => {
                    a.len() == b.len()
                        && a.iter()
                            .zip(&b)
                            .all(|(x, y)| (x - y).abs() <= 1e-12 * x.abs().max(y.abs()))
                }
                _ => theirs == mine,
            };
            if !same {
                return Err(SphError::Restart {
                    path: path.display().to_string(),
                    reason: format!(
                        "the snapshot is of another scene: its `{key}` is {theirs}, the \
                         simulation's is {mine}"
                    ),
                });
            }
        }
        Ok(())
    }

    /// Spawns the snapshot's fluid particles into `world` with the integrator state (force,
    /// entropy rate, next `dt`) and sets the [`Clock`], so that stepping on continues exactly
    /// as the original run did.
    pub fn restore<D: Dim>(&self, world: &mut World, path: &Path) -> SphResult<()> {
        let restart = |reason: String| SphError::Restart {
            path: path.display().to_string(),
            reason,
        };
        // Files written before the key existed are version 0, whose particle table is the
        // current one.
        let version = match self.metadata.get("schema_version") {
            None => 0,
            Some(v) => v.parse::<u32>().map_err(|_| {
                restart(format!(
                    "metadata `{META_PREFIX}schema_version` = {v:?} is not a version number"
                ))
            })?,
        };
        if version > crate::output::SCHEMA_VERSION {
            return Err(restart(format!(
                "the file has table schema version {version}, from a newer ecsph; this build \
                 ({}) reads versions 0 to {}",
                env!("CARGO_PKG_VERSION"),
                crate::output::SCHEMA_VERSION
            )));
        }
        match self.metadata.get("dimension").map(String::as_str) {
            Some(dim) if dim == D::NAME => {}
            Some(dim) => {
                return Err(restart(format!(
                    "the snapshot's dimension is `{dim}`, this simulation's `{}`: a run \
                     continues in its own dimension only",
                    D::NAME
                )));
            }
            None => {
                return Err(restart(format!(
                    "the file carries no `{META_PREFIX}dimension` metadata, so it is not a \
                     particles table ecsph wrote (expected a snapshot of a {} run, as \
                     `particles/` holds)",
                    D::NAME
                )));
            }
        }
        if world
            .query_filtered::<(), With<Fluid>>()
            .iter(world)
            .next()
            .is_some()
        {
            return Err(restart(
                "the simulation already holds fluid particles (Simulation::despawn_fluid \
                 removes a scene's initial state)"
                    .into(),
            ));
        }
        let axes = ["x", "y", "z"];
        let vel = ["vx", "vy", "vz"];
        let pos: Vec<&Float64Array> = (0..D::N)
            .map(|k| self.f64_column(axes[k], path))
            .collect::<SphResult<_>>()?;
        let u: Vec<&Float64Array> = (0..D::N)
            .map(|k| self.f64_column(vel[k], path))
            .collect::<SphResult<_>>()?;
        // Tables written before walls existed have no wall rows; a missing kind means fluid.
        let kind = self.column::<StringArray>("kind", path).ok();
        let wall: Vec<bool> = (0..self.batch.num_rows())
            .map(|row| kind.is_some_and(|k| k.is_valid(row) && k.value(row) == "wall"))
            .collect();
        let fluid_only = |name: &str| self.column_except::<Float64Array>(name, path, &wall);
        // The fluid's integrator state, by the names the state itself declares.
        let state_columns: Vec<(&'static str, &Float64Array)> = ParticleState::<D>::columns()
            .into_iter()
            .map(|name| Ok((name, fluid_only(name)?)))
            .collect::<SphResult<_>>()?;
        let m = self.f64_column("m", path)?;
        let ids = self.column::<UInt64Array>("id", path)?;
        let step = self.meta_f64("step", path)? as u64;
        let time = self.meta_f64("time", path)?;
        let dt = self.meta_f64("dt_next", path)?;
        let limit = self
            .metadata
            .get("dt_limit")
            .and_then(|n| match world.get_resource::<PluginStepLimits>() {
                Some(plugins) => plugins.limit(n),
                None => DtLimit::from_name(n),
            })
            .unwrap_or_default();
        let vec = |cols: &[&Float64Array], row: usize| {
            let mut v = D::Vector::ZERO;
            for (k, c) in cols.iter().enumerate() {
                v.set(k, c.value(row));
            }
            v
        };
        let (volume, rho) = (self.f64_column("V", path)?, self.f64_column("rho", path)?);
        // Values: finite everywhere they are present, mass, volume and density positive.
        let bad = |name: &str, row: usize, value: f64, must: &str| {
            restart(format!(
                "column `{name}` holds {value} at row {row} (particle id {}): {must}",
                ids.value(row)
            ))
        };
        let finite = pos
            .iter()
            .zip(axes)
            .chain(u.iter().zip(vel))
            .map(|(c, n)| (n, *c))
            .chain(state_columns.iter().copied());
        for (name, col) in finite {
            for row in 0..col.len() {
                if col.is_valid(row) && !col.value(row).is_finite() {
                    return Err(bad(name, row, col.value(row), "every value must be finite"));
                }
            }
        }
        for (name, col) in [("m", m), ("V", volume), ("rho", rho)] {
            for row in 0..col.len() {
                let v = col.value(row);
                if !(v.is_finite() && v > 0.0) {
                    return Err(bad(name, row, v, "must be finite and positive"));
                }
            }
        }
        let mut seen = std::collections::HashMap::with_capacity(ids.len());
        for (row, &id) in ids.values().iter().enumerate() {
            if let Some(first) = seen.insert(id, row) {
                return Err(restart(format!(
                    "particle id {id} appears twice (rows {first} and {row}): ids must be unique"
                )));
            }
        }
        self.check_scene(world, path)?;
        // Wall bodies in prescribed motion: their number and reference position.
        let body = match self.batch.column_by_name("body") {
            None => None,
            Some(c) => Some(c.as_any().downcast_ref::<UInt64Array>().ok_or_else(|| {
                restart(format!(
                    "column `body` has type {}, expected {}",
                    c.data_type(),
                    UInt64Array::TYPE
                ))
            })?),
        };
        // Null where a row is not in a body (fluid, fixed walls).
        let no_body: Vec<bool> = (0..self.batch.num_rows())
            .map(|row| body.is_none_or(|b| b.is_null(row) || !wall[row]))
            .collect();
        let reference: Vec<&Float64Array> = match body {
            Some(_) => ["x0", "y0", "z0"][..D::N]
                .iter()
                .map(|n| self.column_except::<Float64Array>(n, path, &no_body))
                .collect::<SphResult<_>>()?,
            None => Vec::new(),
        };
        // Sliding walls: their surface velocity, where the table has it (null elsewhere).
        let surface: Option<Vec<&Float64Array>> = ["surface_vx", "surface_vy", "surface_vz"]
            [..D::N]
            .iter()
            .map(|n| {
                self.batch
                    .column_by_name(n)
                    .and_then(|c| c.as_any().downcast_ref::<Float64Array>())
            })
            .collect();
        let sliding = |row: usize| {
            let cols = surface.as_ref()?;
            cols.iter()
                .all(|c| c.is_valid(row))
                .then(|| crate::components::SurfaceVelocity::<D>(vec(cols, row)))
        };
        let mut fluid = Vec::with_capacity(self.batch.num_rows());
        let mut walls = Vec::new();
        let mut bodies = Vec::new();
        let mut sliders = Vec::new();
        for (row, &is_wall) in wall.iter().enumerate() {
            if is_wall {
                let mut w = WallParticle::<D>::new(
                    ids.value(row),
                    vec(&pos, row),
                    vec(&u, row),
                    volume.value(row),
                    rho.value(row),
                );
                w.mass = crate::components::Mass(m.value(row));
                match body.filter(|_| !no_body[row]) {
                    Some(b) => {
                        let body = u32::try_from(b.value(row)).map_err(|_| {
                            restart(format!(
                                "column `body` holds {} at row {row}: not a body number",
                                b.value(row)
                            ))
                        })?;
                        let r0 = vec(&reference, row);
                        if !r0.is_finite() {
                            return Err(restart(format!(
                                "wall body particle at row {row} (id {}) has no finite reference \
                                 position (`x0`..)",
                                ids.value(row)
                            )));
                        }
                        bodies.push((
                            w,
                            crate::components::WallBody::<D> {
                                body,
                                reference: r0,
                            },
                        ));
                    }
                    None => match sliding(row) {
                        Some(s) if s.0.is_finite() => sliders.push((w, s)),
                        Some(_) => {
                            return Err(bad(
                                "surface_vx",
                                row,
                                f64::NAN,
                                "every value must be finite",
                            ));
                        }
                        None => walls.push(w),
                    },
                }
                continue;
            }
            let state = ParticleState::<D>::from_columns(|name| {
                state_columns
                    .iter()
                    .find(|(n, _)| *n == name)
                    .map_or(f64::NAN, |(_, c)| c.value(row))
            });
            let mut p = FluidParticle::<D>::new(
                ids.value(row),
                state.position,
                state.velocity,
                m.value(row),
                state.entropy,
            );
            state.write_bundle(&mut p);
            // The volume as the step left it: the continuity form's first drift reads it.
            p.volume = crate::components::Volume(volume.value(row));
            fluid.push(p);
        }
        if !(walls.is_empty() && bodies.is_empty() && sliders.is_empty())
            && world
                .query_filtered::<(), With<Wall>>()
                .iter(world)
                .next()
                .is_some()
        {
            return Err(restart(
                "the simulation already holds wall particles".into(),
            ));
        }
        world.spawn_batch(fluid);
        world.spawn_batch(walls);
        world.spawn_batch(bodies);
        world.spawn_batch(sliders);
        if let Some(mut w) = world.get_resource_mut::<crate::systems::walls::work::WallWork>() {
            // Snapshots before version 3 have no balance: it restarts from zero.
            let get = |k: &str| self.metadata.get(k).and_then(|v| v.parse::<f64>().ok());
            *w = crate::systems::walls::work::WallWork::restored(
                get("wall_work").unwrap_or(0.0),
                get("wall_power").unwrap_or(0.0),
            );
        }
        // The plugins' work terms continue from the snapshot's totals, held by rank 0 (the
        // diagnostics sum the ranks' shares).
        let first_rank = world
            .get_resource::<crate::distributed::Ranks>()
            .is_none_or(|r| r.rank() == 0);
        if let Some(mut w) = world.get_resource_mut::<crate::systems::diagnostics::ExternalWork>() {
            use crate::systems::diagnostics::ExternalWork;
            let read = |key: String| match self.metadata.get(&key).and_then(|v| v.parse().ok()) {
                Some(v) if first_rank => v,
                _ => 0.0,
            };
            let names = w.names().to_vec();
            let values: Vec<f64> = names
                .iter()
                .map(|n| read(ExternalWork::column(n)))
                .collect();
            let powers: Vec<f64> = names
                .iter()
                .map(|n| read(ExternalWork::power_key(n)))
                .collect();
            w.restore(&values, &powers);
        }
        *world.resource_mut::<Clock>() = Clock {
            time,
            step,
            dt,
            limit,
            ready: true,
            // The original run's first step is not stored; the restored step is the
            // reference of the dt floor from here on.
            first_dt: dt,
        };
        Ok(())
    }
}
