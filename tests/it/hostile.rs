//! Hostile input files: a restart from a truncated, corrupted, mistyped or foreign snapshot is
//! a typed error naming the file and the problem, never a panic, a hang or an allocation the
//! file's bytes do not justify. Named cases, then mutated bytes of a valid snapshot
//! (proptest).

use arrow_array::{ArrayRef, Float64Array, RecordBatch, StringArray, UInt64Array};
use ecsph::output::restart::{Snapshot, read_snapshot};
use ecsph::prelude::*;
use parquet::arrow::ArrowWriter;
use parquet::file::metadata::{
    FileMetaData, KeyValue, ParquetMetaData, ParquetMetaDataReader, ParquetMetaDataWriter,
};
use parquet::file::properties::WriterProperties;
use proptest::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::{Arc, OnceLock};

const N: usize = 12;

/// The scene a snapshot belongs to, with no particles: what a restart loads into.
fn empty(h_over_dx: f64) -> Simulation<D2> {
    let dx = 1.0 / N as f64;
    Simulation::<D2>::builder()
        .name("hostile")
        .domain(Domain::periodic(DVec2::ZERO, DVec2::ONE))
        .kernel(KernelKind::WendlandC2, h_over_dx * dx)
        .eos(WeaklyCompressible::linear(1.0, 10.0))
        .dissipation(MonaghanClearyGingold::new(1e-2))
        .entropy(EntropyForm::PairwiseSplit)
        .build()
        .unwrap()
}

/// A directory of valid snapshots of the scene (made once), and the bytes of one of them.
fn valid() -> &'static (PathBuf, Vec<u8>) {
    static VALID: OnceLock<(PathBuf, Vec<u8>)> = OnceLock::new();
    VALID.get_or_init(|| {
        let dir = crate::common::scratch_dir("hostile");
        let dx = 1.0 / N as f64;
        let mut b = Simulation::<D2>::builder();
        b = b
            .name("hostile")
            .domain(Domain::periodic(DVec2::ZERO, DVec2::ONE))
            .kernel(KernelKind::WendlandC2, 1.3 * dx)
            .eos(WeaklyCompressible::linear(1.0, 10.0))
            .dissipation(MonaghanClearyGingold::new(1e-2))
            .entropy(EntropyForm::PairwiseSplit)
            .output(OutputConfig::new(&dir).every_steps(2));
        let mut sim = b.build().unwrap();
        let pts = ecsph::testing::lattice::<D2>([N, N, 1], dx);
        sim.spawn_fluid(&pts, dx, |r| {
            DVec2::new((2.0 * std::f64::consts::PI * r.y).sin(), 0.0) * 0.1
        });
        sim.run_steps(2).unwrap();
        sim.finish().unwrap();
        let file = dir.join("particles/step-000000000002.r0000.parquet");
        let bytes = std::fs::read(&file).unwrap();
        (dir, bytes)
    })
}

/// Writes `bytes` as `name` in the valid run's directory and restarts from it.
fn restart_bytes(name: &str, bytes: &[u8]) -> (PathBuf, SphResult<()>) {
    let path = valid().0.join(name);
    std::fs::write(&path, bytes).unwrap();
    let result = empty(1.3).restart_from(&path);
    (path, result)
}

/// The valid snapshot with its columns changed by `edit` and its metadata by `meta`,
/// re-encoded.
fn rewritten(
    edit: impl FnOnce(&mut Vec<(String, ArrayRef)>),
    meta: impl FnOnce(&mut Vec<(String, String)>),
) -> Vec<u8> {
    let snap: Snapshot =
        read_snapshot(&valid().0.join("particles/step-000000000002.r0000.parquet")).unwrap();
    let schema = snap.batch.schema();
    let mut columns: Vec<(String, ArrayRef)> = schema
        .fields()
        .iter()
        .zip(snap.batch.columns())
        .map(|(f, c)| (f.name().clone(), c.clone()))
        .collect();
    edit(&mut columns);
    let mut kv: Vec<(String, String)> = snap
        .metadata
        .iter()
        .map(|(k, v)| (format!("ecsph.{k}"), v.clone()))
        .collect();
    meta(&mut kv);
    let batch = RecordBatch::try_from_iter(columns).unwrap();
    let props = WriterProperties::builder()
        .set_key_value_metadata(Some(
            kv.into_iter().map(|(k, v)| KeyValue::new(k, v)).collect(),
        ))
        .build();
    let mut out = Vec::new();
    let mut w = ArrowWriter::try_new(&mut out, batch.schema(), Some(props)).unwrap();
    w.write(&batch).unwrap();
    w.close().unwrap();
    out
}

fn set_f64(columns: &mut [(String, ArrayRef)], name: &str, row: usize, value: f64) {
    let (_, col) = columns.iter_mut().find(|(n, _)| n == name).unwrap();
    let mut v = col
        .as_any()
        .downcast_ref::<Float64Array>()
        .unwrap()
        .iter()
        .collect::<Vec<_>>();
    v[row] = Some(value);
    *col = Arc::new(Float64Array::from(v));
}

/// The reason of a `Restart` error for `path`, or the error itself when it is another one.
fn restart_reason(path: &Path, r: SphResult<()>) -> String {
    match r {
        Err(SphError::Restart { path: p, reason }) => {
            assert_eq!(p, path.display().to_string(), "the error names the file");
            reason
        }
        other => panic!(
            "expected a restart error for {}, got {other:?}",
            path.display()
        ),
    }
}

/// Files that are not a snapshot of this scene, read as a user would meet them: each error
/// names the file and says what was expected.
#[test]
fn restart_errors_name_the_file_and_what_was_expected() {
    let no_rows = rewritten(
        |c| c.iter_mut().for_each(|(_, col)| *col = col.slice(0, 0)),
        |_| {},
    );
    let (path, r) = restart_bytes("no_rows.parquet", &no_rows);
    let m = restart_reason(&path, r);
    assert!(m.contains("the snapshot holds no fluid particles"), "{m}");
    let foreign = rewritten(|_| {}, |kv| kv.clear());
    let (path, r) = restart_bytes("no_metadata.parquet", &foreign);
    let m = restart_reason(&path, r);
    assert!(
        m.contains("no `ecsph.dimension` metadata") && m.contains("snapshot of a 2d run"),
        "{m}"
    );
    let three_d = rewritten(
        |_| {},
        |kv| {
            for (k, v) in kv.iter_mut() {
                if k == "ecsph.dimension" {
                    *v = "3d".into();
                }
            }
        },
    );
    let (path, r) = restart_bytes("three_d.parquet", &three_d);
    let m = restart_reason(&path, r);
    assert!(
        m.contains("dimension is `3d`, this simulation's `2d`"),
        "{m}"
    );
    // Each message, as a user reads it, starts with the file.
    let shown = SphError::Restart {
        path: path.display().to_string(),
        reason: m,
    }
    .to_string();
    assert!(
        shown.starts_with(&format!("cannot restart from {}", path.display())),
        "{shown}"
    );
}

#[test]
fn the_valid_snapshot_restarts() {
    let (_, bytes) = valid();
    let (_, r) = restart_bytes("valid.parquet", bytes);
    r.unwrap();
}

/// Each named hostile file and the error it gets; printed with `--nocapture` for the record.
#[test]
fn named_hostile_files_are_typed_errors() {
    let bytes = &valid().1;
    let mut report = Vec::new();
    let mut expect = |name: &str, file: Vec<u8>, check: &dyn Fn(&Path, SphResult<()>) -> String| {
        let (path, r) = restart_bytes(&format!("{name}.parquet"), &file);
        let msg = check(&path, r);
        report.push(format!("{name}: {msg}"));
    };
    let parquet_error = |path: &Path, r: SphResult<()>| match r {
        Err(SphError::Parquet { path: p, message }) => {
            assert_eq!(p, path.display().to_string());
            message
        }
        other => panic!(
            "{}: expected a Parquet error, got {other:?}",
            path.display()
        ),
    };
    // Truncated: half the file, the footer only, nothing.
    expect(
        "truncated_half",
        bytes[..bytes.len() / 2].to_vec(),
        &parquet_error,
    );
    expect(
        "footer_only",
        bytes[bytes.len() - 8..].to_vec(),
        &parquet_error,
    );
    expect("empty", Vec::new(), &parquet_error);
    // A corrupted footer length.
    let mut footer = bytes.clone();
    let n = footer.len();
    footer[n - 8..n - 4].copy_from_slice(&u32::MAX.to_le_bytes());
    expect("footer_length", footer, &parquet_error);
    // The data pages overwritten (the footer intact).
    let mut pages = bytes.clone();
    for b in &mut pages[8..bytes.len() / 2] {
        *b = 0xA5;
    }
    expect("pages_overwritten", pages, &|p, r| match r {
        Err(SphError::Parquet { message, .. }) => message,
        Err(SphError::Restart { reason, .. }) => reason,
        other => panic!("{}: {other:?}", p.display()),
    });
    // Schema mismatch: a position column of text.
    let text = rewritten(
        |c| {
            let k = c.iter().position(|(n, _)| n == "x").unwrap();
            c[k].1 = Arc::new(StringArray::from(vec!["0.5"; N * N]));
        },
        |_| {},
    );
    expect("x_as_text", text, &|p, r| {
        let m = restart_reason(p, r);
        assert!(
            m.contains("column `x` has type Utf8, expected Float64"),
            "{m}"
        );
        m
    });
    // NaN and infinite values.
    for (name, column, value) in [
        ("nan_velocity", "vx", f64::NAN),
        ("infinite_position", "y", f64::INFINITY),
        ("nan_entropy", "s", f64::NAN),
        ("negative_mass", "m", -1.0),
        ("zero_volume", "V", 0.0),
    ] {
        let file = rewritten(|c| set_f64(c, column, 17, value), |_| {});
        expect(name, file, &|p, r| {
            let m = restart_reason(p, r);
            assert!(
                m.contains(&format!("column `{column}` holds {value} at row 17")),
                "{m}"
            );
            m
        });
    }
    // Duplicate and missing particle ids.
    let dup = rewritten(
        |c| {
            let k = c.iter().position(|(n, _)| n == "id").unwrap();
            let mut ids: Vec<u64> = (0..(N * N) as u64).collect();
            ids[40] = 7;
            c[k].1 = Arc::new(UInt64Array::from(ids));
        },
        |_| {},
    );
    expect("duplicate_id", dup, &|p, r| {
        let m = restart_reason(p, r);
        assert!(
            m.contains("particle id 7 appears twice (rows 7 and 40)"),
            "{m}"
        );
        m
    });
    let missing = rewritten(
        |c| {
            let k = c.iter().position(|(n, _)| n == "id").unwrap();
            let ids: Vec<Option<u64>> =
                (0..(N * N) as u64).map(|i| (i != 5).then_some(i)).collect();
            c[k].1 = Arc::new(UInt64Array::from(ids));
        },
        |_| {},
    );
    expect("missing_id", missing, &|p, r| {
        let m = restart_reason(p, r);
        assert!(m.contains("column `id` has 1 missing values"), "{m}");
        m
    });
    // Another dimension, another scene (resolution, box), a newer schema.
    let meta = |key: &'static str, value: &'static str| {
        rewritten(
            |_| {},
            move |kv| {
                for (k, v) in kv.iter_mut() {
                    if k == &format!("ecsph.{key}") {
                        *v = value.into();
                    }
                }
            },
        )
    };
    for (name, key, value, says) in [
        (
            "three_d",
            "dimension",
            "3d",
            "the snapshot's dimension is `3d`, this simulation's `2d`",
        ),
        ("other_h", "h", "0.2", "its `h` is 0.2"),
        (
            "other_box",
            "domain_upper",
            "[2.0, 1.0]",
            "its `domain_upper` is [2.0, 1.0]",
        ),
        (
            "other_kernel",
            "kernel",
            "cubic_spline",
            "its `kernel` is cubic_spline",
        ),
        ("newer_schema", "schema_version", "99", "schema version 99"),
        (
            "bad_step",
            "step",
            "many",
            "`ecsph.step` is missing or not a number",
        ),
    ] {
        expect(name, meta(key, value), &|p, r| {
            let m = restart_reason(p, r);
            assert!(m.contains(says), "{m}");
            m
        });
    }
    // An enormous declared row count: the footer says 2^40 rows over the same pages. Memory
    // follows the decoded rows, and the mismatch is the error.
    expect(
        "enormous_row_count",
        with_declared_rows(bytes, 1 << 40),
        &|p, r| {
            let m = parquet_error(p, r);
            assert!(m.contains("1099511627776"), "{m}");
            m
        },
    );
    for line in &report {
        eprintln!("{line}");
    }
    assert_eq!(report.len(), 20);
}

/// `bytes` (a valid file) with its footer re-encoded to declare `rows` rows in the file and
/// in its one row group.
fn with_declared_rows(bytes: &[u8], rows: i64) -> Vec<u8> {
    let data = bytes::Bytes::copy_from_slice(bytes);
    let meta = ParquetMetaDataReader::new()
        .parse_and_finish(&data)
        .unwrap();
    let f = meta.file_metadata();
    let file = FileMetaData::new(
        f.version(),
        rows,
        f.created_by().map(str::to_string),
        f.key_value_metadata().cloned(),
        f.schema_descr_ptr(),
        f.column_orders().cloned(),
    );
    let groups = meta
        .row_groups()
        .iter()
        .map(|g| g.clone().into_builder().set_num_rows(rows).build().unwrap())
        .collect();
    let meta = ParquetMetaData::new(file, groups);
    let footer_len =
        u32::from_le_bytes(bytes[bytes.len() - 8..bytes.len() - 4].try_into().unwrap());
    let mut out = bytes[..bytes.len() - 8 - footer_len as usize].to_vec();
    ParquetMetaDataWriter::new(&mut out, &meta)
        .finish()
        .unwrap();
    out
}

/// How a valid file's bytes are damaged.
#[derive(Debug, Clone)]
enum Damage {
    /// Bytes set at positions (taken modulo the length).
    Set(Vec<(usize, u8)>),
    /// Single bits flipped.
    Flip(Vec<(usize, u8)>),
    /// The file cut at a fraction of its length.
    Truncate(f64),
    /// A run of random bytes written over the file at a position.
    Splice(usize, Vec<u8>),
}

fn damage() -> impl Strategy<Value = Damage> {
    prop_oneof![
        proptest::collection::vec((any::<usize>(), any::<u8>()), 1..6).prop_map(Damage::Set),
        proptest::collection::vec((any::<usize>(), 0..8u8), 1..6).prop_map(Damage::Flip),
        (0.0..1.0f64).prop_map(Damage::Truncate),
        (
            any::<usize>(),
            proptest::collection::vec(any::<u8>(), 1..64)
        )
            .prop_map(|(at, b)| Damage::Splice(at, b)),
    ]
}

fn apply(bytes: &[u8], d: &Damage) -> Vec<u8> {
    let mut out = bytes.to_vec();
    let n = out.len();
    match d {
        Damage::Set(v) => v.iter().for_each(|&(at, b)| out[at % n] = b),
        Damage::Flip(v) => v.iter().for_each(|&(at, bit)| out[at % n] ^= 1 << bit),
        Damage::Truncate(f) => out.truncate((f * n as f64) as usize),
        Damage::Splice(at, b) => {
            let at = at % n;
            for (k, &x) in b.iter().enumerate() {
                if at + k < n {
                    out[at + k] = x;
                }
            }
        }
    }
    out
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 500, ..ProptestConfig::default() })]

    /// A damaged snapshot either restarts (the damage hit bytes that do not matter, or gave
    /// other valid values) or is a `Parquet` / `Restart` error naming the file; never a panic.
    #[test]
    fn damaged_snapshots_restart_or_fail_with_a_typed_error(d in damage()) {
        let file = apply(&valid().1, &d);
        let path = valid().0.join("damaged.parquet");
        std::fs::write(&path, &file).unwrap();
        let mut sim = empty(1.3);
        match sim.restart_from(&path) {
            Ok(()) => {
                // What loaded is a state the checks accept: one step either advances the
                // clock to a finite state or stops with the run's own verdict on it.
                let step = sim.clock().step;
                match sim.step() {
                    Ok(()) => {
                        prop_assert_eq!(sim.clock().step, step + 1);
                        let d = sim.diagnostics();
                        prop_assert!(d.total.is_finite() && d.kinetic.is_finite(), "{:?}", d);
                    }
                    Err(e) => prop_assert!(
                        matches!(
                            e,
                            SphError::Unstable { .. }
                                | SphError::NonFinite { .. }
                                | SphError::InvalidParticle { .. }
                                | SphError::CoincidentParticles { .. }
                                | SphError::SupportTooLarge { .. }
                        ),
                        "{:?}: a step of the loaded state failed with {}",
                        d,
                        e
                    ),
                }
            }
            Err(SphError::Parquet { path: p, .. } | SphError::Restart { path: p, .. }) => {
                prop_assert_eq!(p, path.display().to_string());
            }
            Err(SphError::InvalidParticle { .. } | SphError::CoincidentParticles { .. }) => {}
            Err(other) => prop_assert!(false, "{:?}: unexpected error {}", d, other),
        }
    }
}
