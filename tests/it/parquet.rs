//! Parquet output end to end: tables and metadata, restart bit for bit, SIGKILL safety,
//! and restart mismatches as typed errors.

use crate::common::*;
use arrow_array::{Array, Float64Array, UInt64Array};
use ecsph::output::restart::read_snapshot;
use ecsph::output::table_files;
use ecsph::prelude::*;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

fn temp_dir(name: &str) -> PathBuf {
    crate::common::scratch_dir(&format!("it-{name}"))
}

const N: usize = 16;

/// Column `name` of `batch` as array type `A` (panics with the name if absent or mistyped).
fn column<A: Array + Clone + 'static>(batch: &arrow_array::RecordBatch, name: &str) -> A {
    batch
        .column_by_name(name)
        .unwrap_or_else(|| panic!("no column {name}"))
        .as_any()
        .downcast_ref::<A>()
        .unwrap_or_else(|| panic!("column {name} has another type"))
        .clone()
}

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
    scene_with(dir.map(|d| OutputConfig::new(d).every_steps(every)))
}

/// [`scene`] with any output configuration.
fn scene_with(output: Option<OutputConfig>) -> Simulation<D2> {
    let (n, dx) = (N, 1.0 / N as f64);
    let mut sim = empty_scene_with(output);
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
        let steps = column::<UInt64Array>(&snap.batch, "step");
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
        let s = column::<UInt64Array>(&snap.batch, "step");
        let k = column::<Float64Array>(&snap.batch, "kinetic");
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

/// Snapshots by simulated time: the step is shortened to land on each multiple of the
/// interval, where a snapshot is written (fixed dt = 3 ms, interval 10 ms: t = 0, 0.01, 0.02,
/// 0.03, 0.04 at steps 0, 4, 8, 12, 16), and `finish` adds the last state (step 18).
#[test]
fn snapshots_every_time_land_on_the_interval() {
    let dir = temp_dir("every_time");
    let mut sim = scene_with(Some(OutputConfig::new(&dir).every_time(0.01)));
    sim.world_mut().insert_resource(TimeStepping {
        fixed: Some(3e-3),
        ..Default::default()
    });
    sim.run_steps(18).unwrap();
    sim.finish().unwrap();
    let written: Vec<(u64, f64)> = table_files(&dir, "particles")
        .unwrap()
        .iter()
        .map(|f| {
            let m = read_snapshot(f).unwrap().metadata;
            (m["step"].parse().unwrap(), m["time"].parse().unwrap())
        })
        .collect();
    let steps: Vec<u64> = written.iter().map(|w| w.0).collect();
    assert_eq!(steps, [0, 4, 8, 12, 16, 18], "{written:?}");
    for (k, &(_, t)) in written.iter().take(5).enumerate() {
        assert!((t - 0.01 * k as f64).abs() < 1e-15, "{written:?}");
    }
    assert!((written[5].1 - 0.046).abs() < 1e-15, "{written:?}");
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

/// Restart bit for bit where the state is more than positions and velocities: with the
/// continuity density (the integrated density comes from the snapshot) and with each pair
/// stored once (the half list rebuilt from the restored particles): every bit of
/// `r, u, s, rho` after 10 steps more equals the run that never stopped. With the Verlet
/// skin as well it does not: the restart builds the list at a step where the run that never
/// stopped reused an older one, whose pairs come in another order (the sums agree to
/// round-off, not bit for bit; see the next test).
#[test]
fn restart_continues_bit_for_bit_with_continuity_density_and_with_half_lists() {
    let continuity = |b: SimulationBuilder<D2>| b.density(DensityForm::Continuity { delta: 0.1 });
    let half = |b: SimulationBuilder<D2>| b.add_plugin(HalfPairLoops);
    let configurations: [(
        &str,
        &dyn Fn(SimulationBuilder<D2>) -> SimulationBuilder<D2>,
    ); 2] = [("continuity", &continuity), ("half", &half)];
    for (name, configure) in configurations {
        let dir = temp_dir(&format!("restart-{name}"));
        let build = |output: Option<OutputConfig>| {
            let dx = 1.0 / N as f64;
            let mut b = configure(
                Simulation::<D2>::builder()
                    .name("parquet_test")
                    .domain(Domain::periodic(DVec2::ZERO, DVec2::ONE))
                    .kernel(KernelKind::WendlandC2, 1.3 * dx)
                    .eos(WeaklyCompressible::linear(1.0, 10.0))
                    .dissipation(MonaghanClearyGingold::new(1e-2))
                    .entropy(EntropyForm::PairwiseSplit),
            );
            if let Some(o) = output {
                b = b.output(o);
            }
            b.build().unwrap()
        };
        let mut full = build(Some(OutputConfig::new(&dir).every_steps(10)));
        let dx = 1.0 / N as f64;
        let mut pts = ecsph::testing::lattice::<D2>([N, N, 1], dx);
        ecsph::testing::perturb(&mut pts, 0.1 * dx, 4);
        full.spawn_fluid(&pts, dx, |_| DVec2::ZERO);
        set_velocities(&mut full, 0.3, 5, |_| DVec2::ZERO);
        full.run_steps(20).unwrap();
        full.finish().unwrap();
        let reference = ecsph::testing::state_bits::<D2>(full.world_mut());
        let mut fresh = build(None);
        fresh
            .restart_from(dir.join("particles/step-000000000010.r0000.parquet"))
            .unwrap();
        fresh.run_steps(10).unwrap();
        assert_eq!(
            fresh.clock().time.to_bits(),
            full.clock().time.to_bits(),
            "{name}"
        );
        assert!(
            ecsph::testing::state_bits::<D2>(fresh.world_mut()) == reference,
            "{name}: the restarted run differs from the continuous one"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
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
            .contains("the snapshot's dimension is `2d`, this simulation's `3d`"),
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
    let mut sim = scene_with(Some(
        OutputConfig::new(&dir).every_steps(1).vtk(VtkFormat::Zlib),
    ));
    sim.run_steps(1_000_000).unwrap();
}

#[test]
fn killed_run_leaves_only_complete_files() {
    let dir = temp_dir("killed");
    let mut child = std::process::Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "parquet::child_run_until_killed",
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
    // Every VTK file is complete and every file the index names exists (the index may lag
    // the files by the one snapshot being written when the kill came).
    let vtu: Vec<_> = std::fs::read_dir(dir.join("vtk"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert!(vtu.len() >= 19, "{} VTK files", vtu.len());
    for f in &vtu {
        assert_eq!(f.extension().unwrap(), "vtu", "stray file {}", f.display());
        let bytes = std::fs::read(f).unwrap();
        assert!(
            bytes.starts_with(b"<?xml") && bytes.ends_with(b"</VTKFile>\n"),
            "{} is partial",
            f.display()
        );
    }
    let entries = pvd_entries(&dir);
    assert!(
        entries.len() + 1 >= vtu.len(),
        "{} entries, {} files",
        entries.len(),
        vtu.len()
    );
    for (_, file) in &entries {
        assert!(dir.join(file).is_file(), "{file}");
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

/// The child of `a_signal_stops_the_run_after_its_step_with_a_final_snapshot`: a run with
/// the signal handlers installed, a snapshot every 20 steps, until a signal stops it; it then
/// prints the error and exits with the status the error carries.
#[test]
#[ignore = "started as a child process by a_signal_stops_the_run_after_its_step_with_a_final_snapshot"]
fn child_run_until_signalled() {
    let Ok(dir) = std::env::var("ECSPH_CHILD_DIR") else {
        return;
    };
    let mut sim = scene_with(Some(OutputConfig::new(&dir).every_steps(20)));
    sim.world_mut()
        .insert_resource(StopRequest::on_signals().unwrap());
    match sim.run_steps(u64::MAX) {
        Err(e @ SphError::Interrupted { exit_status, .. }) => {
            eprintln!("error: {e}");
            std::process::exit(exit_status.into());
        }
        other => panic!("the run ended with {other:?}"),
    }
}

/// SIGTERM and SIGINT to a running child: it completes its step, writes a final snapshot and
/// every diagnostics row, and exits with 128 + the signal, naming the snapshot to restart
/// from; a reader scanning `particles/` meanwhile only ever sees complete files.
#[test]
fn a_signal_stops_the_run_after_its_step_with_a_final_snapshot() {
    for (signal, status) in [("TERM", 143), ("INT", 130)] {
        let dir = temp_dir(&format!("signal-{signal}"));
        let child = std::process::Command::new(std::env::current_exe().unwrap())
            .args([
                "--exact",
                "parquet::child_run_until_signalled",
                "--ignored",
                "--test-threads=1",
                "--nocapture",
            ])
            .env("ECSPH_CHILD_DIR", &dir)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        // The concurrent reader: every file the listing shows opens and holds every row.
        let start = Instant::now();
        let mut reads = 0;
        loop {
            let files = table_files(&dir, "particles").unwrap_or_default();
            for f in &files {
                let snap = read_snapshot(f).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
                assert_eq!(snap.batch.num_rows(), N * N, "{}", f.display());
                reads += 1;
            }
            for f in table_files(&dir, "diagnostics").unwrap_or_default() {
                read_snapshot(&f).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
            }
            if files.len() >= 5 {
                break;
            }
            assert!(
                start.elapsed() < Duration::from_secs(60),
                "the child run wrote too little"
            );
        }
        let sent = std::process::Command::new("kill")
            .args([format!("-{signal}"), child.id().to_string()])
            .status()
            .unwrap();
        assert!(sent.success());
        let out = child.wait_with_output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(status), "{stderr}");
        assert!(
            stderr.contains(&format!("stopped by SIG{signal} after step")),
            "{stderr}"
        );
        // The final snapshot is the last file, named in the message, at the last step of the
        // diagnostics, which hold every step once.
        let files = table_files(&dir, "particles").unwrap();
        let last = files.last().unwrap();
        assert!(stderr.contains(&last.display().to_string()), "{stderr}");
        let snap = read_snapshot(last).unwrap();
        let step: u64 = snap.metadata["step"].parse().unwrap();
        let mut steps: Vec<u64> = table_files(&dir, "diagnostics")
            .unwrap()
            .iter()
            .flat_map(|f| {
                column::<UInt64Array>(&read_snapshot(f).unwrap().batch, "step")
                    .values()
                    .to_vec()
            })
            .collect();
        steps.sort_unstable();
        assert_eq!(steps, (0..=step).collect::<Vec<_>>());
        // And the run continues from it.
        let mut fresh = empty_scene_with(Some(
            OutputConfig::new(&dir)
                .every_steps(20)
                .on_existing(OnExisting::Append),
        ));
        fresh.restart_from(last).unwrap();
        fresh.run_steps(3).unwrap();
        fresh.finish().unwrap();
        // Bit for bit the run that was never stopped.
        let mut straight = scene_with(None);
        straight.run_steps(step + 3).unwrap();
        assert!(
            ecsph::testing::state_bits::<D2>(fresh.world_mut())
                == ecsph::testing::state_bits::<D2>(straight.world_mut()),
            "SIG{signal}: the continued run differs from the uninterrupted one"
        );
        eprintln!(
            "SIG{signal}: stopped after step {step} with exit status {status}; {reads} complete \
             reads while the run wrote; restarted from {}",
            last.display()
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

#[test]
#[ignore = "started as a child process by a_second_signal_exits_at_once"]
fn child_waits_with_signals_handled() {
    if std::env::var("ECSPH_CHILD_WAIT").is_err() {
        return;
    }
    let stop = StopRequest::on_signals().unwrap();
    eprintln!("ready");
    // A step that takes long: the first signal only asks for the stop.
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(60) {
        std::thread::sleep(Duration::from_millis(5));
    }
    std::process::exit(if stop.pending().is_some() { 3 } else { 4 });
}

/// A second signal while the first stop is pending exits the process at once, with 128 + the
/// second signal, for a user who does not want to wait for the step.
#[test]
fn a_second_signal_exits_at_once() {
    use std::io::BufRead;
    let mut child = std::process::Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "parquet::child_waits_with_signals_handled",
            "--ignored",
            "--test-threads=1",
            "--nocapture",
        ])
        .env("ECSPH_CHILD_WAIT", "1")
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut stderr = std::io::BufReader::new(child.stderr.take().unwrap());
    let mut line = String::new();
    while !line.contains("ready") {
        line.clear();
        assert!(
            stderr.read_line(&mut line).unwrap() > 0,
            "the child ended before it was ready"
        );
    }
    let pid = child.id().to_string();
    let kill = |signal: &str| {
        let sent = std::process::Command::new("kill")
            .args([format!("-{signal}"), pid.clone()])
            .status()
            .unwrap();
        assert!(sent.success());
    };
    kill("INT");
    std::thread::sleep(Duration::from_millis(300));
    assert!(
        child.try_wait().unwrap().is_none(),
        "the first signal should only ask"
    );
    kill("TERM");
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(143), "{status:?}");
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
        let col = column::<UInt64Array>(&snap.batch, "step");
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

/// The `timestep` attributes and files of a run's `particles.pvd`.
fn pvd_entries(dir: &Path) -> Vec<(f64, String)> {
    let text = std::fs::read_to_string(dir.join("particles.pvd")).unwrap();
    let attr = |l: &str, k: &str| {
        l.split(&format!("{k}=\""))
            .nth(1)
            .unwrap()
            .split('"')
            .next()
            .unwrap()
            .to_string()
    };
    text.lines()
        .filter(|l| l.contains("<DataSet"))
        .map(|l| (attr(l, "timestep").parse().unwrap(), attr(l, "file")))
        .collect()
}

#[test]
fn vtk_series_follows_the_snapshots_across_a_restart() {
    let dir = temp_dir("vtk");
    let config = |policy| {
        OutputConfig::new(&dir)
            .every_steps(5)
            .on_existing(policy)
            .vtk(VtkFormat::Zlib)
    };
    let (n, dx) = (N, 1.0 / N as f64);
    let mut first = empty_scene_with(Some(config(OnExisting::Error)));
    first.spawn_fluid(&ecsph::scene::lattice::<D2>([n, n, 1], dx), dx, |r| {
        DVec2::new((2.0 * std::f64::consts::PI * r.y).sin(), 0.0)
    });
    first.run_steps(10).unwrap();
    first.finish().unwrap();
    let mut resumed = empty_scene_with(Some(config(OnExisting::Append)));
    resumed
        .restart_from(dir.join("particles/step-000000000010.r0000.parquet"))
        .unwrap();
    resumed.run_steps(10).unwrap();
    resumed.finish().unwrap();

    // One VTK file per Parquet snapshot, indexed with the snapshot's exact time.
    let parquet = table_files(&dir, "particles").unwrap();
    let entries = pvd_entries(&dir);
    assert_eq!(entries.len(), 5, "{entries:?}");
    assert_eq!(entries.len(), parquet.len());
    for ((t, file), p) in entries.iter().zip(&parquet) {
        let stem = p
            .file_name()
            .unwrap()
            .to_str()
            .unwrap()
            .replace(".parquet", ".vtu");
        assert_eq!(file, &format!("vtk/{stem}"));
        assert!(dir.join(file).is_file());
        let meta = read_snapshot(p).unwrap().metadata;
        let time: f64 = meta["time"].parse().unwrap();
        assert_eq!(*t, time, "{file}");
    }
    assert!(
        std::fs::read_dir(dir.join(".staging"))
            .unwrap()
            .next()
            .is_none()
    );

    // Overwriting the run removes its VTK files with its tables.
    let mut again = empty_scene_with(Some(config(OnExisting::Overwrite)));
    again.spawn_fluid(&ecsph::scene::lattice::<D2>([n, n, 1], dx), dx, |_| {
        DVec2::ZERO
    });
    again.run_steps(1).unwrap();
    again.finish().unwrap();
    let vtu = std::fs::read_dir(dir.join("vtk")).unwrap().count();
    assert_eq!((vtu, pvd_entries(&dir).len()), (2, 2));
    // A directory holding only another run's VTK files is refused like one with tables.
    for f in table_files(&dir, "particles")
        .unwrap()
        .into_iter()
        .chain(table_files(&dir, "diagnostics").unwrap())
    {
        std::fs::remove_file(f).unwrap();
    }
    let err = Simulation::<D2>::builder()
        .kernel(KernelKind::WendlandC2, 1.3 * dx)
        .eos(WeaklyCompressible::linear(1.0, 10.0))
        .output(config(OnExisting::Error))
        .build()
        .unwrap_err();
    assert!(matches!(err, SphError::OutputExists { .. }), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Rewrites the snapshot `from` to `to` with `ecsph.schema_version` set to `version`.
fn with_schema_version(from: &Path, to: &Path, version: &str) {
    use parquet::arrow::ArrowWriter;
    use parquet::file::metadata::KeyValue;
    use parquet::file::properties::WriterProperties;
    let snap = read_snapshot(from).unwrap();
    let mut kv: Vec<KeyValue> = snap
        .metadata
        .iter()
        .filter(|(k, _)| *k != "schema_version")
        .map(|(k, v)| KeyValue::new(format!("ecsph.{k}"), v.clone()))
        .collect();
    kv.push(KeyValue::new(
        "ecsph.schema_version".into(),
        version.to_string(),
    ));
    let props = WriterProperties::builder()
        .set_key_value_metadata(Some(kv))
        .build();
    let mut w = ArrowWriter::try_new(
        std::fs::File::create(to).unwrap(),
        snap.batch.schema(),
        Some(props),
    )
    .unwrap();
    w.write(&snap.batch).unwrap();
    w.close().unwrap();
}

/// The Taylor-Green scene the schema-0 fixture was written by (nx 12), without particles.
fn fixture_scene() -> Simulation<D2> {
    let dx = 1.0 / 12.0;
    Simulation::<D2>::builder()
        .domain(Domain::periodic(DVec2::ZERO, DVec2::ONE))
        .kernel(KernelKind::WendlandC2, 2.0 * dx)
        .eos(WeaklyCompressible::linear(1.0, 10.0).with_thermal(1.0, 1.0, 0.0))
        .dissipation(MonaghanClearyGingold::new(0.01))
        .entropy(EntropyForm::PairwiseSplit)
        .build()
        .unwrap()
}

#[test]
fn older_schema_versions_are_read_and_newer_ones_refused() {
    // Written by ecsph 0.1.0 before `ecsph.schema_version` existed (version 0).
    let v0 =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/schema0_taylor_green_nx12.parquet");
    let old = read_snapshot(&v0).unwrap();
    assert!(!old.metadata.contains_key("schema_version"));
    let mut sim = fixture_scene();
    sim.restart_from(&v0).unwrap();
    assert_eq!((sim.clock().step, sim.particle_count()), (6, 144));
    // What was restored is the file's rows, bit for bit.
    let ids = column::<UInt64Array>(&old.batch, "id");
    let cols = ["x", "y", "vx", "vy", "m"].map(|c| column::<Float64Array>(&old.batch, c));
    let row_of: std::collections::HashMap<u64, usize> =
        (0..ids.len()).map(|k| (ids.value(k), k)).collect();
    let world = sim.world_mut();
    for (id, r, u, m) in world
        .query::<(&ParticleId, &Position<D2>, &Velocity<D2>, &Mass)>()
        .iter(world)
    {
        let k = row_of[&id.0];
        let want = [r.0.x, r.0.y, u.0.x, u.0.y, m.0];
        for (c, w) in cols.iter().zip(want) {
            assert_eq!(c.value(k).to_bits(), w.to_bits(), "particle {}", id.0);
        }
    }
    // It continues as the paper's model does: over three steps (after the first) the dissipation turns kinetic
    // energy into heat and the total stays put, to within 1% of what was turned (a heating
    // lost on restart would leave all of it unaccounted).
    sim.step().unwrap();
    let start = sim.diagnostics().clone();
    sim.run_steps(3).unwrap();
    let end = sim.diagnostics();
    let turned = start.kinetic - end.kinetic;
    assert!(
        turned > 0.0,
        "no dissipation: {} -> {}",
        start.kinetic,
        end.kinetic
    );
    assert!(
        (end.total - start.total).abs() < 0.01 * turned,
        "total {} -> {} while {turned:e} J turned to heat",
        start.total,
        end.total
    );

    // What this build writes carries the current version.
    let dir = temp_dir("schema");
    let mut run = scene(Some(&dir), 5);
    run.run_steps(1).unwrap();
    run.finish().unwrap();
    let file = dir.join("particles/step-000000000000.r0000.parquet");
    let current = ecsph::output::SCHEMA_VERSION.to_string();
    assert_eq!(
        read_snapshot(&file).unwrap().metadata["schema_version"],
        current
    );
    for f in table_files(&dir, "diagnostics").unwrap() {
        assert_eq!(
            read_snapshot(&f).unwrap().metadata["schema_version"],
            current
        );
    }

    // A newer version, or a version that is not a number, is refused with the reason.
    let newer = dir.join("newer.parquet");
    with_schema_version(&file, &newer, "99");
    let err = empty_scene(None, 5).restart_from(&newer).unwrap_err();
    assert!(matches!(err, SphError::Restart { .. }), "{err}");
    let msg = err.to_string();
    assert!(
        msg.contains("schema version 99") && msg.contains(&format!("0 to {current}")),
        "{msg}"
    );
    let garbled = dir.join("garbled.parquet");
    with_schema_version(&file, &garbled, "one");
    let err = empty_scene(None, 5).restart_from(&garbled).unwrap_err();
    assert!(err.to_string().contains("not a version number"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn diagnostics_fields_carry_units_and_internal_energy_is_relative() {
    let dir = temp_dir("units");
    let mut run = scene(Some(&dir), 5);
    run.run_steps(5).unwrap();
    run.finish().unwrap();
    let diag = read_snapshot(&table_files(&dir, "diagnostics").unwrap()[0]).unwrap();
    let schema = diag.batch.schema();
    let unit = |name: &str| {
        schema
            .field_with_name(name)
            .unwrap()
            .metadata()
            .get("unit")
            .cloned()
    };
    for (name, want) in [
        ("time", "s"),
        ("dt", "s"),
        ("kinetic", "J"),
        ("internal", "J"),
        ("total", "J"),
        ("px", "kg m/s"),
        ("lz", "kg m^2/s"),
        ("dissipation", "W"),
        ("max_speed", "m/s"),
        ("rho_min", "kg/m^2"),
    ] {
        assert_eq!(unit(name).as_deref(), Some(want), "{name}");
    }
    let particles = read_snapshot(&table_files(&dir, "particles").unwrap()[0]).unwrap();
    let t = particles
        .batch
        .schema()
        .field_with_name("time")
        .unwrap()
        .metadata()
        .get("unit")
        .cloned();
    assert_eq!(t.as_deref(), Some("s"));
    // The reference state's energy is in the metadata, not in the column: the column holds
    // the compression energy and the heat MCG returns, of the order of the kinetic energy,
    // where the absolute internal energy is M c_v T0 = 1.2e6 J (unit mass).
    let e_ref = 4182.0 * 293.15;
    assert_eq!(
        diag.metadata["internal_energy_reference"],
        format!("{e_ref:e}")
    );
    let col = |name: &str| column::<Float64Array>(&diag.batch, name);
    let (k, e, total) = (col("kinetic"), col("internal"), col("total"));
    assert!(
        e.value(0).abs() < 10.0 * k.value(0),
        "internal {} beside kinetic {}",
        e.value(0),
        k.value(0)
    );
    for row in 0..k.len() {
        assert_eq!(total.value(row), k.value(row) + e.value(row));
        // Conserved to the time integration's error, now visible at the kinetic scale.
        assert!((total.value(row) - total.value(0)).abs() < 1e-3 * k.value(0));
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
