use super::restart::read_snapshot_from;
use super::*;
use crate::components::{Density, Fluid};
use crate::dim::{D2, D3};
use crate::neighbours::find_neighbours;
use crate::systems::core::register_particle_columns;
use crate::systems::density::summation_density;
use crate::testing::LatticeWorld;
use bevy_ecs::system::RunSystemOnce;
use std::io::Write;
use std::path::Path;

/// A user component exported through the registry.
#[derive(Component)]
struct Probe(f64);

fn world_with_columns() -> World {
    let mut world = LatticeWorld::<D2>::new([6, 5], 0.1, 1.3)
        .perturbed(0.2, 3)
        .build();
    world.run_system_once(find_neighbours::<D2>).unwrap();
    world.run_system_once(summation_density::<D2>).unwrap();
    let mut cols = ParticleColumns::default();
    register_particle_columns::<D2>(&mut cols);
    cols.add_f64::<Probe>("probe", "Pa", |p| p.0);
    world.insert_resource(cols);
    // Half of the particles carry the probe.
    let ents: Vec<Entity> = world
        .query_filtered::<Entity, With<Fluid>>()
        .iter(&world)
        .collect();
    for (k, e) in ents.iter().enumerate() {
        if k % 2 == 0 {
            world.entity_mut(*e).insert(Probe(k as f64));
        }
    }
    world.insert_resource(RunMetadata(vec![("dimension".into(), "2d".into())]));
    world
}

fn batch_of(world: &mut World) -> RecordBatch {
    let ids = world.resource::<NeighbourList<D2>>().ids.clone();
    let mut cols = world.remove_resource::<ParticleColumns>().unwrap();
    let arrays = cols.extract(world, &ids);
    let mut fields = vec![Field::new("id", DataType::UInt64, false)];
    fields.extend(cols.fields());
    let mut all: Vec<ArrayRef> = vec![Arc::new(UInt64Array::from(ids))];
    all.extend(arrays);
    world.insert_resource(cols);
    RecordBatch::try_new(Arc::new(Schema::new(fields)), all).unwrap()
}

#[test]
fn particle_table_round_trips_in_memory() {
    let mut world = world_with_columns();
    let batch = batch_of(&mut world);
    let props = WriterProperties::builder()
        .set_key_value_metadata(Some(vec![KeyValue::new(
            "ecsph.dimension".into(),
            "2d".to_string(),
        )]))
        .build();
    let bytes = encode(Vec::new(), &batch, props, Path::new("memory")).unwrap();
    let back = read_snapshot_from(bytes::Bytes::from(bytes), Path::new("memory")).unwrap();
    assert_eq!(back.batch.num_rows(), 30);
    assert_eq!(
        back.metadata.get("dimension").map(String::as_str),
        Some("2d")
    );
    // Every value, and the nulls of the partial column, survive.
    for (k, field) in batch.schema().fields().iter().enumerate() {
        let got = back.batch.column_by_name(field.name()).unwrap();
        assert_eq!(
            got.as_ref(),
            batch.column(k).as_ref(),
            "column {}",
            field.name()
        );
    }
    let probe = back.batch.column_by_name("probe").unwrap();
    assert_eq!(probe.null_count(), 15);
    let unit = back
        .batch
        .schema()
        .field_with_name("rho")
        .unwrap()
        .metadata()
        .get("unit")
        .cloned();
    assert_eq!(unit.as_deref(), Some("kg/m^2"));
    // Rows are in Z order; the values are those of the entities with those ids.
    let rho = back
        .batch
        .column_by_name("rho")
        .unwrap()
        .as_any()
        .downcast_ref::<Float64Array>()
        .unwrap()
        .clone();
    let ids = back
        .batch
        .column_by_name("id")
        .unwrap()
        .as_any()
        .downcast_ref::<UInt64Array>()
        .unwrap()
        .clone();
    for (id, r) in world
        .query::<(&crate::components::ParticleId, &Density)>()
        .iter(&world)
    {
        let row = ids.iter().position(|x| x == Some(id.0)).unwrap();
        assert_eq!(rho.value(row), r.0);
    }
}

#[test]
fn columns_follow_the_dimension() {
    let mut c2 = ParticleColumns::default();
    register_particle_columns::<D2>(&mut c2);
    let mut c3 = ParticleColumns::default();
    register_particle_columns::<D3>(&mut c3);
    assert_eq!(
        c2.names(),
        [
            "x", "y", "vx", "vy", "s", "fx", "fy", "ds_dt", "rho", "m", "V", "p", "T", "kind"
        ]
    );
    assert!(c3.contains("z") && c3.contains("vz") && c3.contains("fz"));
    let d2: Vec<String> = diagnostics_schema::<D2>()
        .fields()
        .iter()
        .map(|f| f.name().clone())
        .collect();
    assert!(d2.contains(&"lz".to_string()) && !d2.contains(&"pz".to_string()));
    assert_eq!(diagnostics_schema::<D3>().fields().len(), d2.len() + 3);
}

/// A sink that fails like a full disk after `room` bytes.
#[derive(Debug)]
struct FullDisk {
    room: usize,
}

impl Write for FullDisk {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        if buf.len() > self.room {
            return Err(std::io::Error::from_raw_os_error(28)); // ENOSPC
        }
        self.room -= buf.len();
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

#[test]
fn disk_full_is_an_io_error() {
    let mut world = world_with_columns();
    let batch = batch_of(&mut world);
    let err = encode(
        FullDisk { room: 100 },
        &batch,
        WriterProperties::builder().build(),
        Path::new("full.parquet"),
    )
    .unwrap_err();
    assert!(matches!(&err, SphError::Io { .. }), "{err:?}");
    assert!(err.to_string().contains("space"), "{err}");
}

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ecsph-output-{}-{name}", std::process::id()));
    let _ = fs::remove_dir_all(&d);
    d
}

#[test]
fn existing_tables_are_never_replaced_silently() {
    let dir = temp_dir("existing");
    fs::create_dir_all(dir.join("particles")).unwrap();
    fs::write(
        dir.join("particles/step-000000000000.r0000.parquet"),
        b"another run",
    )
    .unwrap();
    let err = ParquetOutput::open(OutputConfig::new(&dir)).unwrap_err();
    assert!(matches!(err, SphError::OutputExists { .. }), "{err}");
    ParquetOutput::open(OutputConfig::new(&dir).on_existing(OnExisting::Append)).unwrap();
    assert!(
        dir.join("particles/step-000000000000.r0000.parquet")
            .exists()
    );
    ParquetOutput::open(OutputConfig::new(&dir).on_existing(OnExisting::Overwrite)).unwrap();
    assert!(
        !dir.join("particles/step-000000000000.r0000.parquet")
            .exists()
    );
    fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn unwritable_path_and_bad_config_are_typed_errors() {
    let dir = temp_dir("unwritable");
    fs::create_dir_all(&dir).unwrap();
    let file = dir.join("a-file");
    fs::write(&file, b"x").unwrap();
    // A directory cannot be created inside a regular file, even as root.
    let err = ParquetOutput::open(OutputConfig::new(file.join("run"))).unwrap_err();
    assert!(
        matches!(
            err,
            SphError::Io {
                operation: "creating directory",
                ..
            }
        ),
        "{err}"
    );
    let err = ParquetOutput::open(OutputConfig::new(dir.join("r")).every_time(0.0)).unwrap_err();
    assert!(matches!(err, SphError::InvalidParameter { .. }), "{err}");
    let err =
        ParquetOutput::open(OutputConfig::new(dir.join("r")).codec(Codec::Zstd(99))).unwrap_err();
    assert!(
        matches!(
            err,
            SphError::InvalidParameter {
                name: "zstd level",
                ..
            }
        ),
        "{err}"
    );
    fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn cadence_by_steps_and_by_time() {
    let dir = temp_dir("cadence");
    let by_steps = ParquetOutput::open(OutputConfig::new(&dir).every_steps(5)).unwrap();
    assert!(by_steps.due(0, 0.0) && by_steps.due(10, 1.0) && !by_steps.due(7, 0.7));
    let by_time = ParquetOutput::open(
        OutputConfig::new(&dir)
            .every_time(0.1)
            .on_existing(OnExisting::Append),
    )
    .unwrap();
    assert_eq!(by_time.next_time(), Some(0.0));
    assert!(by_time.due(3, 0.0));
    fs::remove_dir_all(&dir).unwrap();
}
