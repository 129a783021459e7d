//! Parquet output: tidy tables for polars, pandas and DuckDB.
//!
//! A run directory holds two tables, each a directory of Parquet files that readers scan as
//! one dataset (`pl.scan_parquet("out/run/particles/")`,
//! `duckdb.read_parquet('out/run/particles/*.parquet')`):
//!
//! - `particles/`: one row per particle per snapshot, one file per snapshot and rank, row
//!   groups of `OutputConfig::row_group_rows` rows (`step-<step>.r<rank>.parquet`), columns `step, time, id` and then every
//!   registered column ([`ParticleColumns`]). Rows are in Z order of the positions (each
//!   row group a compact box of space, which a reader filtering on `x`, `y`, `z` prunes by).
//! - `diagnostics/`: one row per step (or every M steps), written at each snapshot and at the
//!   end (`steps-<first>-<last>.r<rank>.parquet`).
//!
//! Every file carries the run metadata (crate version, dimension, kernel, h, spacing, mu,
//! lambda, EOS, models, integrator, scene, units) in its key-value metadata, under keys
//! prefixed `ecsph.`.
//!
//! Crash safety: a file is encoded under `.staging/` and renamed into its table only once its
//! footer is written, so a reader never sees a partial file, even after `SIGKILL`.
//! File names carry the rank, so runs split over processes write one dataset.
//!
//! Each field carries its SI unit in its Arrow metadata (`unit`), and every file the table
//! schema version ([`SCHEMA_VERSION`]) as `ecsph.schema_version`. With
//! [`OutputConfig::vtk`], each snapshot also goes out as VTK for ParaView ([`vtk`]).
//!
//! Reading a run back, in Rust (Python readers need nothing but the directory):
//!
//! ```
//! use ecsph::output::{restart::read_snapshot, table_files};
//! use ecsph::prelude::*;
//! use ecsph::arrow_array::Float64Array; // re-exported: no arrow dependency of your own
//!
//! let dir = std::env::temp_dir().join(format!("ecsph-doc-read-{}", std::process::id()));
//! let dx = 1.0 / 16.0;
//! let mut sim = Simulation::<D2>::builder()
//!     .domain(Domain::periodic(DVec2::ZERO, DVec2::ONE))
//!     .kernel(KernelKind::WendlandC2, 2.0 * dx)
//!     .scheme(Colagrossi2017::new(WeaklyCompressible::linear(1.0, 10.0), 0.01))
//!     .output(OutputConfig::new(&dir).every_steps(5).on_existing(OnExisting::Overwrite))
//!     .build()?;
//! let tau = 2.0 * std::f64::consts::PI;
//! let points = ecsph::scene::lattice::<D2>([16, 16, 1], dx);
//! sim.spawn_fluid(&points, dx, |r| DVec2::new(0.0, 0.1 * (tau * r.x).sin()));
//! sim.run_steps(10)?;
//! sim.finish()?;
//!
//! let files = table_files(&dir, "particles")?; // step 0, 5 and 10
//! assert_eq!(files.len(), 3);
//! let last = read_snapshot(&files[2])?;
//! assert_eq!(last.metadata["step"], "10");
//! assert_eq!(last.metadata["dissipation"], "mcg");
//! let vy = last.batch.column_by_name("vy").unwrap();
//! let vy = vy.as_any().downcast_ref::<Float64Array>().unwrap();
//! let peak = vy.values().iter().fold(0.0f64, |a, &v| a.max(v.abs()));
//! // A shear wave decaying as exp(-nu k^2 t) (nu = 0.01 m^2/s, k = 2 pi / m) from the
//! // lattice's largest speed: within a tenth of the decay is nu_eff within 10% of nu.
//! let t: f64 = last.metadata["time"].parse().unwrap();
//! let start = points.iter().map(|r| 0.1 * (tau * r.x).sin()).fold(0.0, f64::max);
//! let expected = start * (-0.01 * tau * tau * t).exp();
//! assert!((peak / expected - 1.0).abs() < 0.1 * (1.0 - expected / start), "{peak}");
//! let unit = last.batch.schema().field_with_name("vy").unwrap().metadata()["unit"].clone();
//! assert_eq!(unit, "m/s");
//! # std::fs::remove_dir_all(&dir).unwrap();
//! # Ok::<(), SphError>(())
//! ```

mod order;
pub mod restart;
mod system;
pub mod vtk;

pub use crate::columns::{Extract, ParticleColumn, ParticleColumns};
pub use system::write_output;
pub use vtk::VtkFormat;

mod diagnostics;
use diagnostics::diagnostics_batch;
mod metadata;
pub use diagnostics::{
    BUILT_IN_DIAGNOSTICS, diagnostics_schema, diagnostics_schema_with, field_with_unit,
};
pub use metadata::{META_PREFIX, RunMetadata, SCHEMA_VERSION};

mod encode;
pub use encode::encode;

use crate::clock::Clock;
use crate::dim::Dim;
use crate::error::{SphError, SphResult};
use crate::neighbours::NeighbourList;
use crate::systems::diagnostics::{Diagnostics, DiagnosticsLog};
use arrow_array::{ArrayRef, Float64Array, RecordBatch, UInt64Array};
use arrow_schema::{DataType, Field, Schema};
use bevy_ecs::prelude::*;
use parquet::basic::{Compression, ZstdLevel};
use parquet::file::metadata::KeyValue;
use parquet::file::properties::WriterProperties;
use std::fs;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// When to write a particle snapshot.
#[derive(Copy, Clone, Debug, PartialEq)]
pub enum Every {
    /// Every `n` steps (and at step 0).
    Steps(u64),
    /// Every `dt` seconds of simulated time (and at t = 0); steps are shortened to land on
    /// the output times.
    Time(f64),
}

/// What to do when the output directory already holds tables.
#[derive(Copy, Clone, Debug, Default, PartialEq, Eq)]
pub enum OnExisting {
    /// Refuse ([`SphError::OutputExists`]). The default: nothing is overwritten silently.
    #[default]
    Error,
    /// Delete the existing `particles/` and `diagnostics/` files first.
    Overwrite,
    /// Keep them and add files (a restarted run continuing in place); a file that would
    /// replace an existing one is an error.
    Append,
}

/// Compression codec of the Parquet pages.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum Codec {
    /// zstd at the given level (default level 1; see BENCHMARKS.md).
    Zstd(i32),
    /// Snappy.
    Snappy,
    /// No compression.
    None,
}

impl Default for Codec {
    fn default() -> Self {
        Codec::Zstd(1)
    }
}

impl Codec {
    fn compression(self) -> SphResult<Compression> {
        Ok(match self {
            Codec::Zstd(level) => Compression::ZSTD(ZstdLevel::try_new(level).map_err(|_| {
                SphError::InvalidParameter {
                    name: "zstd level",
                    value: level as f64,
                    reason: "must be in 1..=22",
                }
            })?),
            Codec::Snappy => Compression::SNAPPY,
            Codec::None => Compression::UNCOMPRESSED,
        })
    }

    /// Name for metadata.
    pub fn name(self) -> String {
        match self {
            Codec::Zstd(l) => format!("zstd({l})"),
            Codec::Snappy => "snappy".into(),
            Codec::None => "none".into(),
        }
    }
}

/// Where and when to write.
#[derive(Clone, Debug, PartialEq)]
pub struct OutputConfig {
    /// The run directory (holds `particles/` and `diagnostics/`).
    pub dir: PathBuf,
    /// Snapshot cadence.
    pub every: Every,
    /// A diagnostics row every this many steps.
    pub diagnostics_every: u64,
    /// Page compression.
    pub codec: Codec,
    /// Policy for an existing directory.
    pub on_existing: OnExisting,
    /// This process's rank (0 for a single process).
    pub rank: u32,
    /// Each snapshot also as VTK for ParaView (`vtk/*.vtu` and `particles.pvd`, see
    /// [`vtk`]); `None` (the default) for Parquet only.
    pub vtk: Option<VtkFormat>,
    /// Rows per Parquet row group ([`ROW_GROUP_ROWS`] by default). Each row group carries
    /// the minimum and maximum of every column (x, y, z included), so that a reader skips
    /// the groups a query's filter excludes, and a restart on several ranks divides a
    /// snapshot by row groups, not by files.
    pub row_group_rows: usize,
}

/// The default rows per row group: 65 536 (512 KiB per `f64` column before compression).
pub const ROW_GROUP_ROWS: usize = 1 << 16;

impl OutputConfig {
    /// Output into `dir`, a snapshot every 100 steps, diagnostics every step, zstd-1.
    pub fn new(dir: impl Into<PathBuf>) -> Self {
        Self {
            dir: dir.into(),
            every: Every::Steps(100),
            diagnostics_every: 1,
            codec: Codec::default(),
            on_existing: OnExisting::Error,
            rank: 0,
            vtk: None,
            row_group_rows: ROW_GROUP_ROWS,
        }
    }
    /// A snapshot every `n` steps.
    pub fn every_steps(mut self, n: u64) -> Self {
        self.every = Every::Steps(n);
        self
    }
    /// A snapshot every `dt` seconds of simulated time.
    pub fn every_time(mut self, dt: f64) -> Self {
        self.every = Every::Time(dt);
        self
    }
    /// A diagnostics row every `m` steps.
    pub fn diagnostics_every(mut self, m: u64) -> Self {
        self.diagnostics_every = m;
        self
    }
    /// The codec.
    pub fn codec(mut self, codec: Codec) -> Self {
        self.codec = codec;
        self
    }
    /// The policy for an existing directory.
    pub fn on_existing(mut self, policy: OnExisting) -> Self {
        self.on_existing = policy;
        self
    }
    /// Each snapshot also as a VTK unstructured grid for ParaView, indexed by
    /// `particles.pvd` in the run directory (see [`vtk`]).
    pub fn vtk(mut self, format: VtkFormat) -> Self {
        self.vtk = Some(format);
        self
    }

    /// Rows per Parquet row group (see [`row_group_rows`](Self::row_group_rows)).
    pub fn row_group_rows(mut self, rows: usize) -> Self {
        self.row_group_rows = rows;
        self
    }

    fn validate(&self) -> SphResult<()> {
        if self.row_group_rows == 0 {
            return Err(SphError::InvalidParameter {
                name: "row_group_rows",
                value: 0.0,
                reason: "must be >= 1",
            });
        }
        match self.every {
            Every::Steps(0) => Err(SphError::InvalidParameter {
                name: "output every steps",
                value: 0.0,
                reason: "must be >= 1",
            }),
            Every::Time(dt) if !(dt.is_finite() && dt > 0.0) => Err(SphError::InvalidParameter {
                name: "output every time",
                value: dt,
                reason: "must be finite and positive",
            }),
            _ if self.diagnostics_every == 0 => Err(SphError::InvalidParameter {
                name: "diagnostics_every",
                value: 0.0,
                reason: "must be >= 1",
            }),
            _ => self.codec.compression().map(|_| ()),
        }
    }
}

/// The state of a run's Parquet output (a resource).
#[derive(Resource, Debug)]
pub struct ParquetOutput {
    config: OutputConfig,
    props: WriterProperties,
    next_time: f64,
    last_snapshot: Option<u64>,
    last_snapshot_path: Option<PathBuf>,
    /// The last step whose diagnostics row has been written.
    diagnostics_flushed: Option<u64>,
    /// The VTK series, when [`OutputConfig::vtk`] asks for one.
    vtk: Option<vtk::VtkSeries>,
    /// Files written so far, in order.
    pub files: Vec<PathBuf>,
}

fn is_parquet(p: &Path) -> bool {
    p.extension().is_some_and(|e| e == "parquet")
}

fn parquet_files(dir: &Path) -> SphResult<Vec<PathBuf>> {
    if !dir.exists() {
        return Ok(Vec::new());
    }
    let mut out = Vec::new();
    for e in fs::read_dir(dir).map_err(|e| SphError::io("reading", dir, e))? {
        let p = e.map_err(|e| SphError::io("reading", dir, e))?.path();
        if is_parquet(&p) {
            out.push(p);
        }
    }
    out.sort();
    Ok(out)
}

/// The files of one table of a run directory, sorted by name.
pub fn table_files(run_dir: &Path, table: &str) -> SphResult<Vec<PathBuf>> {
    parquet_files(&run_dir.join(table))
}

impl ParquetOutput {
    /// Prepares the run directory under the [`OnExisting`] policy: creates `particles/`,
    /// `diagnostics/` and `.staging/`, refuses or clears existing tables.
    pub fn open(config: OutputConfig) -> SphResult<Self> {
        config.validate()?;
        let dir = &config.dir;
        let existing: Vec<PathBuf> = [
            parquet_files(&dir.join("particles"))?,
            parquet_files(&dir.join("diagnostics"))?,
            vtk::vtu_files(dir)?,
        ]
        .concat();
        if !existing.is_empty() {
            match config.on_existing {
                OnExisting::Error => {
                    return Err(SphError::OutputExists {
                        path: dir.display().to_string(),
                    });
                }
                OnExisting::Overwrite => {
                    for f in &existing {
                        fs::remove_file(f).map_err(|e| SphError::io("removing", f, e))?;
                    }
                    let pvd = dir.join(vtk::PVD_NAME);
                    if pvd.exists() {
                        fs::remove_file(&pvd).map_err(|e| SphError::io("removing", &pvd, e))?;
                    }
                }
                OnExisting::Append => {}
            }
        }
        for sub in ["particles", "diagnostics", ".staging"] {
            let d = dir.join(sub);
            fs::create_dir_all(&d).map_err(|e| SphError::io("creating directory", &d, e))?;
        }
        // Leftovers of a killed run are never part of a table; clear them.
        let staging = dir.join(".staging");
        for e in fs::read_dir(&staging).map_err(|e| SphError::io("reading", &staging, e))? {
            let _ = e.map(|e| fs::remove_file(e.path()));
        }
        let vtk = match config.vtk {
            Some(format) => Some(vtk::VtkSeries::open(
                dir,
                format,
                config.rank,
                config.on_existing == OnExisting::Append,
            )?),
            None => None,
        };
        let props = WriterProperties::builder()
            .set_compression(config.codec.compression()?)
            .set_max_row_group_row_count(Some(config.row_group_rows))
            .build();
        Ok(Self {
            config,
            props,
            next_time: 0.0,
            last_snapshot: None,
            last_snapshot_path: None,
            diagnostics_flushed: None,
            vtk,
            files: Vec::new(),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &OutputConfig {
        &self.config
    }

    /// The next output time (s), for [`Every::Time`].
    pub fn next_time(&self) -> Option<f64> {
        match self.config.every {
            Every::Time(_) => Some(self.next_time),
            Every::Steps(_) => None,
        }
    }

    /// The step of the last snapshot written.
    pub fn last_snapshot(&self) -> Option<u64> {
        self.last_snapshot
    }

    /// The file of the last snapshot written (by this process).
    pub fn last_snapshot_path(&self) -> Option<&Path> {
        self.last_snapshot_path.as_deref()
    }

    /// Whether a snapshot is due at this step and time.
    pub fn due(&self, step: u64, time: f64) -> bool {
        if self.last_snapshot == Some(step) {
            return false;
        }
        match self.config.every {
            Every::Steps(n) => step.is_multiple_of(n),
            Every::Time(dt) => time >= self.next_time - 1e-9 * dt,
        }
    }

    fn props_with(&self, metadata: &RunMetadata, extra: &[(&str, String)]) -> WriterProperties {
        let mut kv: Vec<KeyValue> = metadata
            .0
            .iter()
            .map(|(k, v)| KeyValue::new(format!("{META_PREFIX}{k}"), v.clone()))
            .collect();
        kv.extend(
            extra
                .iter()
                .map(|(k, v)| KeyValue::new(format!("{META_PREFIX}{k}"), v.clone())),
        );
        let mut p = self.props.clone();
        let mut b = p.into_builder();
        b = b.set_key_value_metadata(Some(kv));
        p = b.build();
        p
    }

    /// Encodes `batch` under `.staging/` and renames it to `table/name` once complete.
    fn commit(
        &mut self,
        table: &str,
        name: &str,
        batch: &RecordBatch,
        props: WriterProperties,
    ) -> SphResult<PathBuf> {
        let target = self.config.dir.join(table).join(name);
        if target.exists() {
            return Err(SphError::OutputFileExists {
                path: target.display().to_string(),
            });
        }
        let staging = self.config.dir.join(".staging").join(name);
        let file = fs::File::create(&staging).map_err(|e| SphError::io("creating", &staging, e))?;
        let result = encode(std::io::BufWriter::new(file), batch, props, &staging)
            .and_then(|w| {
                w.into_inner()
                    .map_err(|e| SphError::io("writing", &staging, e.into_error()))
            })
            .and_then(|f| {
                f.sync_all()
                    .map_err(|e| SphError::io("syncing", &staging, e))
            });
        if let Err(e) = result {
            let _ = fs::remove_file(&staging);
            return Err(e);
        }
        fs::rename(&staging, &target).map_err(|e| SphError::io("renaming", &staging, e))?;
        self.files.push(target.clone());
        Ok(target)
    }

    /// Writes a particle snapshot of `world` now, stamped with its [`Clock`].
    pub fn write_snapshot<D: Dim>(&mut self, world: &mut World) -> SphResult<PathBuf> {
        let (written, batch) = self.write_state::<D>(world, "particles", None)?;
        let (step, time) = {
            let c = world.resource::<Clock>();
            (c.step, c.time)
        };
        tracing::info!(path = %written.display(), step, time, rows = batch.num_rows(), "snapshot written");
        if let Some(v) = &mut self.vtk {
            let path = v.write(&batch, step, time)?;
            tracing::debug!(path = %path.display(), "VTK snapshot written");
            self.files.push(path);
        }
        self.last_snapshot = Some(step);
        self.last_snapshot_path = Some(written.clone());
        if let Every::Time(dt) = self.config.every {
            while self.next_time <= time + 1e-9 * dt {
                self.next_time += dt;
            }
        }
        Ok(written)
    }

    /// Writes the state a run failed in to `failure/step-<step>.r<rank>.parquet` (outside the
    /// `particles/` dataset), with the error message under `ecsph.error`.
    pub fn write_failure<D: Dim>(
        &mut self,
        world: &mut World,
        error: &SphError,
    ) -> SphResult<PathBuf> {
        let dir = self.config.dir.join("failure");
        fs::create_dir_all(&dir).map_err(|e| SphError::io("creating directory", &dir, e))?;
        let path = self
            .write_state::<D>(world, "failure", Some(error.to_string()))
            .map(|(path, _)| path)?;
        tracing::warn!(path = %path.display(), "the failing state was written");
        Ok(path)
    }

    fn write_state<D: Dim>(
        &mut self,
        world: &mut World,
        table: &str,
        error: Option<String>,
    ) -> SphResult<(PathBuf, RecordBatch)> {
        let Clock {
            step,
            time,
            dt: dt_next,
            limit,
            ..
        } = world.resource::<Clock>().clone();
        let ids = std::mem::take(&mut world.resource_mut::<NeighbourList<D>>().ids);
        let batch = {
            let mut cols = world
                .remove_resource::<ParticleColumns>()
                .unwrap_or_default();
            let arrays = cols.extract(world, &ids);
            let mut fields = vec![
                Field::new("step", DataType::UInt64, false),
                field_with_unit("time", DataType::Float64, false, "s"),
                Field::new("id", DataType::UInt64, false),
            ];
            fields.extend(cols.fields());
            world.insert_resource(cols);
            let n = ids.len();
            let mut all: Vec<ArrayRef> = vec![
                Arc::new(UInt64Array::from(vec![step; n])),
                Arc::new(Float64Array::from(vec![time; n])),
                Arc::new(UInt64Array::from(ids.clone())),
            ];
            all.extend(arrays);
            RecordBatch::try_new(Arc::new(Schema::new(fields)), all)
        };
        let path = self.config.dir.join(table);
        let batch = batch.map_err(|e| SphError::parquet(&path, e))?;
        // A distributed run: this rank's own fluid and wall particles, not its ghosts.
        let batch = {
            let list = world.resource::<NeighbourList<D>>();
            if list.ghost.is_empty() {
                batch
            } else {
                let keep: arrow_array::BooleanArray =
                    (0..ids.len()).map(|d| Some(!list.is_ghost(d))).collect();
                arrow_select::filter::filter_record_batch(&batch, &keep)
                    .map_err(|e| SphError::parquet(&path, e))?
            }
        };
        world.resource_mut::<NeighbourList<D>>().ids = ids;
        let batch = order::z_ordered(batch).map_err(|e| SphError::parquet(&path, e))?;
        let metadata = world
            .get_resource::<RunMetadata>()
            .cloned()
            .unwrap_or_default();
        let mut extra = vec![
            ("step", step.to_string()),
            ("time", format!("{time:e}")),
            ("dt_next", format!("{dt_next:e}")),
            ("dt_limit", limit.name().to_string()),
        ];
        // The walls' work so far and the power of the last evaluation: a restart continues
        // the balance's trapezoidal sum.
        if let Some(w) = world.get_resource::<crate::systems::walls::work::WallWork>() {
            extra.push(("wall_work", format!("{:e}", w.work)));
            extra.push(("wall_power", format!("{:e}", w.power())));
        }
        // The plugins' work terms so far (over every rank, from the latest diagnostics): a
        // restart continues them.
        let mut work_keys = Vec::new();
        if let (Some(w), Some(d)) = (
            world.get_resource::<crate::systems::diagnostics::ExternalWork>(),
            world.get_resource::<crate::systems::diagnostics::Diagnostics>(),
        ) {
            for ((name, value), power) in w.names().iter().zip(&d.work).zip(&d.work_power) {
                work_keys.push((
                    crate::systems::diagnostics::ExternalWork::column(name),
                    format!("{value:e}"),
                ));
                work_keys.push((
                    crate::systems::diagnostics::ExternalWork::power_key(name),
                    format!("{power:e}"),
                ));
            }
        }
        for (k, v) in &work_keys {
            extra.push((k.as_str(), v.clone()));
        }
        if let Some(e) = error {
            extra.push(("error", e));
        }
        let props = self.props_with(&metadata, &extra);
        let name = format!("step-{step:012}.r{:04}.parquet", self.config.rank);
        let path = self.commit(table, &name, &batch, props)?;
        Ok((path, batch))
    }

    /// Writes the diagnostics rows logged since the last flush, if any.
    pub fn flush_diagnostics<D: Dim>(&mut self, world: &mut World) -> SphResult<Option<PathBuf>> {
        let every = self.config.diagnostics_every;
        let flushed = self.diagnostics_flushed;
        let (rows, logged): (Vec<Diagnostics>, Option<u64>) = {
            let log = world.resource::<DiagnosticsLog>();
            let fresh = log
                .rows()
                .iter()
                .filter(|d| flushed.is_none_or(|s| d.step > s));
            (
                fresh
                    .clone()
                    .filter(|d| d.step.is_multiple_of(every))
                    .cloned()
                    .collect(),
                log.last().map(|d| d.step).or(flushed),
            )
        };
        // A distributed run's diagnostics are reduced over the ranks: rank 0 writes them.
        let reduced_elsewhere = self.config.rank != 0
            && world
                .get_resource::<crate::distributed::Ranks>()
                .is_some_and(|r| r.size() > 1);
        if rows.is_empty() || reduced_elsewhere {
            self.diagnostics_flushed = logged;
            return Ok(None);
        }
        let work_terms: Vec<&str> = world
            .get_resource::<crate::systems::diagnostics::ExternalWork>()
            .map(|w| w.names().to_vec())
            .unwrap_or_default();
        let columns: Vec<crate::systems::diagnostics::DiagnosticsColumn> = world
            .get_resource::<crate::systems::diagnostics::DiagnosticsColumns>()
            .map(|c| c.columns().to_vec())
            .unwrap_or_default();
        let batch = diagnostics_batch::<D>(&rows, &work_terms, &columns)
            .map_err(|e| SphError::parquet(&self.config.dir.join("diagnostics"), e))?;
        let metadata = world
            .get_resource::<RunMetadata>()
            .cloned()
            .unwrap_or_default();
        let props = self.props_with(&metadata, &[]);
        let name = format!(
            "steps-{:012}-{:012}.r{:04}.parquet",
            rows[0].step,
            rows.last().expect("not empty").step,
            self.config.rank
        );
        let path = self.commit("diagnostics", &name, &batch, props)?;
        tracing::debug!(path = %path.display(), rows = rows.len(), "diagnostics written");
        self.diagnostics_flushed = logged;
        Ok(Some(path))
    }
}

/// The output family (a scene holds at most one plugin of it): the marker of
/// [`Family::of`](crate::plugin::Family::of).
pub enum OutputFamily {}

#[cfg(test)]
mod tests;
