//! Parquet output end to end: tables and metadata, restart bit for bit, SIGKILL safety,
//! and restart mismatches as typed errors.

mod common;

use arrow_array::{Array, Float64Array, UInt64Array};
use common::*;
use ecsph::output::restart::read_snapshot;
use ecsph::output::table_files;
use ecsph::prelude::*;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ecsph-it-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

const N: usize = 16;

/// The scene's physics without particles: what a restart loads into.
fn empty_scene(dir: Option<&Path>, every: u64) -> Simulation<D2> {
    empty_scene_with(dir.map(|d| OutputConfig::new(d).every_steps(every)))
}

/// [`empty_scene`] with any output configuration.
fn empty_scene_with(output: Option<OutputConfig>) -> Simulation<D2> {
    let dx = 1.0 / N as f64;
    let mut b = Simulation::<D2>::builder()
        .name("parquet_test")
        .domain(Domain::periodic(DVec2::ZERO, DVec2::ONE))
        .kernel(KernelKind::WendlandC2, 1.3 * dx)
        .eos(WeaklyCompressible::linear(1.0, 10.0))
        .dissipation(MonaghanClearyGingold::new(1e-2))
        .entropy(EntropyForm::PairwiseSplit);
    if let Some(o) = output {
        b = b.output(o);
    }
    b.build().unwrap()
}

fn scene(dir: Option<&Path>, every: u64) -> Simulation<D2> {
    let (n, dx) = (N, 1.0 / N as f64);
    let mut sim = empty_scene(dir, every);
    let mut pts = ecsph::testing::lattice::<D2>([n, n, 1], dx);
    ecsph::testing::perturb(&mut pts, 0.1 * dx, 4);
    sim.spawn_fluid(&pts, dx, |_| DVec2::ZERO);
    set_velocities(&mut sim, 0.3, 5, |_| DVec2::ZERO);
    sim
}

#[test]
fn tables_hold_every_snapshot_and_step_with_metadata() {
    let dir = temp_dir("tables");
    let mut sim = scene(Some(&dir), 5);
    sim.run_steps(12).unwrap();
    sim.finish().unwrap();
    let files = table_files(&dir, "particles").unwrap();
    let names: Vec<String> = files
        .iter()
        .map(|f| f.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    assert_eq!(
        names,
        [
            "step-000000000000.r0000.parquet",
            "step-000000000005.r0000.parquet",
            "step-000000000010.r0000.parquet",
            "step-000000000012.r0000.parquet"
        ]
    );
    for (f, step) in files.iter().zip([0u64, 5, 10, 12]) {
        let snap = read_snapshot(f).unwrap();
        assert_eq!(snap.batch.num_rows(), 256);
        let steps = snap
            .batch
            .column_by_name("step")
            .unwrap()
            .as_any()
            .downcast_ref::<UInt64Array>()
            .unwrap();
        assert!(steps.iter().all(|s| s == Some(step)));
        for key in [
            "version",
            "dimension",
            "kernel",
            "h",
            "particle_spacing",
            "mu",
            "lambda",
            "eos",
            "dissipation",
            "entropy",
            "integrator",
            "scene",
            "units",
        ] {
            assert!(
                snap.metadata.contains_key(key),
                "metadata `{key}` missing in {}",
                f.display()
            );
        }
        assert_eq!(snap.metadata["lambda"], "0.01");
        assert_eq!(snap.metadata["scene"], "parquet_test");
    }
    // Diagnostics: one row per step 0..=12 across the files, in order, matching the log.
    let mut steps = Vec::new();
    let mut kinetic = Vec::new();
    for f in table_files(&dir, "diagnostics").unwrap() {
        let snap = read_snapshot(&f).unwrap();
        let s = snap
            .batch
            .column_by_name("step")
            .unwrap()
            .as_any()
            .downcast_ref::<UInt64Array>()
            .unwrap()
            .clone();
        let k = snap
            .batch
            .column_by_name("kinetic")
            .unwrap()
            .as_any()
            .downcast_ref::<Float64Array>()
            .unwrap()
            .clone();
        steps.extend(s.iter().flatten());
        kinetic.extend(k.iter().flatten());
    }
    assert_eq!(steps, (0..=12).collect::<Vec<u64>>());
    let log: Vec<f64> = sim.diagnostics_log().iter().map(|d| d.kinetic).collect();
    assert_eq!(kinetic, log);
    // No staging leftovers in the tables.
    assert!(
        std::fs::read_dir(dir.join("particles")).unwrap().all(|e| e
            .unwrap()
            .path()
            .extension()
            .unwrap()
            == "parquet")
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn restart_continues_bit_for_bit() {
    let dir = temp_dir("restart");
    let mut full = scene(Some(&dir), 10);
    full.run_steps(20).unwrap();
    full.finish().unwrap();
    let reference = state(&mut full);

    let mut resumed = scene(None, 10);
    // A fresh simulation with the same parameters but no particles.
    let mut fresh = empty_scene(None, 10);
    fresh
        .restart_from(dir.join("particles/step-000000000010.r0000.parquet"))
        .unwrap();
    assert_eq!(fresh.clock().step, 10);
    fresh.run_steps(10).unwrap();
    assert_eq!(fresh.clock().step, 20);
    assert_eq!(fresh.clock().time, full.clock().time);
    assert_eq!(
        state(&mut fresh),
        reference,
        "restart must reproduce the continuous run exactly"
    );
    // Restarting into a simulation that already has particles is refused.
    let err = resumed
        .restart_from(dir.join("particles/step-000000000010.r0000.parquet"))
        .unwrap_err();
    assert!(matches!(err, SphError::Restart { .. }), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn restart_mismatches_are_typed_errors() {
    let dir = temp_dir("mismatch");
    let mut sim = scene(Some(&dir), 5);
    sim.run_steps(1).unwrap();
    sim.finish().unwrap();
    let file = dir.join("particles/step-000000000000.r0000.parquet");
    // Wrong dimension.
    let mut sim3 = Simulation::<D3>::builder()
        .kernel(KernelKind::WendlandC2, 0.1)
        .eos(WeaklyCompressible::linear(1.0, 10.0))
        .build()
        .unwrap();
    let err = sim3.restart_from(&file).unwrap_err();
    assert!(
        err.to_string()
            .contains("the snapshot is 2d, the simulation is 3d"),
        "{err}"
    );
    // Not a Parquet file; a missing file.
    let bogus = dir.join("bogus.parquet");
    std::fs::write(&bogus, b"not parquet").unwrap();
    let mut empty = Simulation::<D2>::builder()
        .kernel(KernelKind::WendlandC2, 0.05)
        .eos(WeaklyCompressible::linear(1.0, 10.0))
        .build()
        .unwrap();
    assert!(matches!(
        empty.restart_from(&bogus).unwrap_err(),
        SphError::Parquet { .. }
    ));
    assert!(matches!(
        empty.restart_from(dir.join("nope.parquet")).unwrap_err(),
        SphError::Io { .. }
    ));
    // A table without the columns a restart needs (the diagnostics table).
    let diag = table_files(&dir, "diagnostics").unwrap().remove(0);
    let err = empty.restart_from(&diag).unwrap_err();
    assert!(err.to_string().contains("column `x` is missing"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The child of `killed_run_leaves_only_complete_files`: a run that writes a snapshot every
/// step until it is killed. Does nothing unless started by that test.
#[test]
#[ignore = "started as a child process by killed_run_leaves_only_complete_files"]
fn child_run_until_killed() {
    let Ok(dir) = std::env::var("ECSPH_CHILD_DIR") else {
        return;
    };
    let mut sim = scene(Some(Path::new(&dir)), 1);
    sim.run_steps(1_000_000).unwrap();
}

#[test]
fn killed_run_leaves_only_complete_files() {
    let dir = temp_dir("killed");
    let mut child = std::process::Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "child_run_until_killed",
            "--ignored",
            "--test-threads=1",
        ])
        .env("ECSPH_CHILD_DIR", &dir)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while table_files(&dir, "particles").map(|f| f.len()).unwrap_or(0) < 20 {
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "the child run wrote too little"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    let files = table_files(&dir, "particles").unwrap();
    assert!(files.len() >= 20);
    for f in &files {
        let snap = read_snapshot(f).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
        assert_eq!(snap.batch.num_rows(), 256);
        let x = snap.batch.column_by_name("x").unwrap();
        assert_eq!(x.null_count(), 0);
    }
    for f in table_files(&dir, "diagnostics").unwrap() {
        read_snapshot(&f).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
    }
    for table in ["particles", "diagnostics"] {
        for e in std::fs::read_dir(dir.join(table)).unwrap() {
            let p = e.unwrap().path();
            assert_eq!(
                p.extension().unwrap(),
                "parquet",
                "stray file {}",
                p.display()
            );
        }
    }
    // The last complete snapshot restarts.
    let mut fresh = empty_scene(None, 10);
    fresh.restart_from(files.last().unwrap()).unwrap();
    fresh.run_steps(3).unwrap();
    eprintln!(
        "killed after {} complete snapshots; restarted from {}",
        files.len(),
        files.last().unwrap().display()
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The diagnostics log keeps a bounded window; a run with output writes every row before the
/// window drops it: with a window of 4 rows, 60 steps and a snapshot every 25 steps, the
/// diagnostics table holds each of the 61 steps exactly once, and the log never holds more
/// than 8 rows.
#[test]
fn a_bounded_diagnostics_log_loses_no_row() {
    let dir = temp_dir("bounded_log");
    let mut sim = scene(Some(&dir), 25);
    sim.world_mut()
        .insert_resource(DiagnosticsLog::with_capacity(4));
    for _ in 0..60 {
        sim.step().unwrap();
        assert!(sim.diagnostics_log().len() <= 8);
    }
    sim.finish().unwrap();
    let mut steps: Vec<u64> = Vec::new();
    for f in table_files(&dir, "diagnostics").unwrap() {
        let snap = read_snapshot(&f).unwrap();
        let col = snap
            .batch
            .column_by_name("step")
            .unwrap()
            .as_any()
            .downcast_ref::<UInt64Array>()
            .unwrap()
            .clone();
        steps.extend(col.values().iter().copied());
    }
    steps.sort_unstable();
    assert_eq!(steps, (0..=60).collect::<Vec<u64>>());
    let log = sim.world().resource::<DiagnosticsLog>();
    assert_eq!(log.first().unwrap().step, 0);
    assert!(log.dropped() >= 52, "{}", log.dropped());
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `OnExisting::Append` never overwrites: a fresh run (from step 0) appended into a directory
/// that holds a run from step 0 fails at its first snapshot with an error that names the
/// file and says what Append is for, and the old file is untouched.
#[test]
fn appending_a_fresh_run_names_the_existing_file() {
    let dir = temp_dir("append_fresh");
    let mut first = scene(Some(&dir), 5);
    first.run_steps(5).unwrap();
    first.finish().unwrap();
    let step0 = dir.join("particles/step-000000000000.r0000.parquet");
    let before = std::fs::read(&step0).unwrap();
    let (n, dx) = (N, 1.0 / N as f64);
    let mut again = empty_scene_with(Some(
        OutputConfig::new(&dir)
            .every_steps(5)
            .on_existing(OnExisting::Append),
    ));
    again.spawn_fluid(&ecsph::scene::lattice::<D2>([n, n, 1], dx), dx, |_| {
        DVec2::ZERO
    });
    let err = again.initialize().unwrap_err();
    let SphError::OutputFileExists { path } = &err else {
        panic!("expected OutputFileExists, got {err}")
    };
    assert!(path.ends_with("step-000000000000.r0000.parquet"), "{path}");
    let msg = err.to_string();
    assert!(
        msg.contains("never overwrites") && msg.contains("restart_from"),
        "{msg}"
    );
    assert!(!msg.contains("already holds"), "{msg}");
    assert_eq!(std::fs::read(&step0).unwrap(), before);
    std::fs::remove_dir_all(&dir).unwrap();
}
