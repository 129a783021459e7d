//! Helpers the validation examples share: a points table written as Parquet, and a line or
//! scatter chart rendered to PNG with the embedded font (no system font libraries).

#![allow(dead_code)] // each example uses part of it

pub mod channel;

use arrow_array::{ArrayRef, Float64Array, RecordBatch, StringArray, UInt64Array};
use std::path::Path;
use std::sync::Arc;

/// Installs the examples' log subscriber: ecsph's `tracing` events on stderr, filtered by
/// `RUST_LOG` (targets and levels, e.g. `ecsph=debug,warn`; default `warn`; `RUST_LOG=ecsph=info` shows snapshots and time-step limits,
/// `RUST_LOG=ecsph=debug` every step and system set).
pub fn init_logging() {
    use tracing_subscriber::prelude::*;
    let spec = std::env::var("RUST_LOG").unwrap_or_default();
    let filter: tracing_subscriber::filter::Targets = match spec.parse() {
        Ok(f) if !spec.is_empty() => f,
        Ok(_) => "warn".parse().expect("a valid filter"),
        Err(e) => {
            eprintln!("RUST_LOG={spec:?} is not a filter ({e}); using `warn`");
            "warn".parse().expect("a valid filter")
        }
    };
    let layer = tracing_subscriber::fmt::layer()
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()));
    let _ = tracing_subscriber::registry()
        .with(layer.with_filter(filter))
        .try_init();
}

/// Makes glibc's allocator return every freed block above 128 KiB to the system (a fixed
/// mmap threshold, what `MALLOC_MMAP_THRESHOLD_=131072` sets), for a process whose peak
/// resident memory matters: a rank of a distributed run allocates and frees its exchange
/// messages (megabytes, a slightly different size each step) every step, and under glibc's
/// default dynamic threshold the freed blocks stay in the heap, fragmented, so that the
/// rank's resident memory grows by several times the messages' size (BENCHMARKS.md
/// "Distributed runs"). The price: those messages get fresh pages every step (page faults),
/// which costs speed. Does nothing on other C libraries.
pub fn return_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        unsafe extern "C" {
            fn mallopt(
                param: std::os::raw::c_int,
                value: std::os::raw::c_int,
            ) -> std::os::raw::c_int;
        }
        // M_MMAP_THRESHOLD (glibc's malloc.h); setting it also stops its dynamic growth.
        const M_MMAP_THRESHOLD: std::os::raw::c_int = -3;
        // SAFETY: mallopt only sets an allocator parameter; called before any thread starts.
        unsafe {
            mallopt(M_MMAP_THRESHOLD, 128 * 1024);
        }
    }
}

/// Draws a `size` (pixels) chart with `draw` and saves it as a PNG at `path`: plotters
/// renders into memory and the `png` crate encodes it (no `image` crate to build).
pub fn png_chart(
    path: &Path,
    size: (u32, u32),
    draw: impl FnOnce(
        &plotters::drawing::DrawingArea<
            plotters::prelude::BitMapBackend<'_>,
            plotters::coord::Shift,
        >,
    ) -> Result<(), Box<dyn std::error::Error>>,
) -> Result<(), Box<dyn std::error::Error>> {
    use plotters::prelude::*;
    let mut pixels = vec![0u8; 3 * size.0 as usize * size.1 as usize];
    {
        let root = BitMapBackend::with_buffer(&mut pixels, size).into_drawing_area();
        draw(&root)?;
        root.present()?;
    }
    let file = std::io::BufWriter::new(std::fs::File::create(path)?);
    let mut png = png::Encoder::new(file, size.0, size.1);
    png.set_color(png::ColorType::Rgb);
    png.set_depth(png::BitDepth::Eight);
    // Charts are flat colours: the adaptive filter and the best deflate make them about a
    // tenth of the default encoding's size (the committed figures under docs/figures).
    png.set_compression(png::Compression::Best);
    png.set_adaptive_filter(png::AdaptiveFilterType::Adaptive);
    png.write_header()?.write_image_data(&pixels)?;
    Ok(())
}

/// One named column of a points table.
pub enum Column {
    /// Numbers.
    F64(&'static str, Vec<f64>),
    /// Counts and ids.
    U64(&'static str, Vec<u64>),
    /// Labels.
    Str(&'static str, Vec<String>),
}

/// Writes the columns as one Parquet file (zstd, the library's default properties).
pub fn write_table(path: &Path, columns: Vec<Column>) -> Result<(), Box<dyn std::error::Error>> {
    let cols: Vec<(&str, ArrayRef)> = columns
        .into_iter()
        .map(|c| match c {
            Column::F64(n, v) => (n, Arc::new(Float64Array::from(v)) as ArrayRef),
            Column::U64(n, v) => (n, Arc::new(UInt64Array::from(v)) as ArrayRef),
            Column::Str(n, v) => (n, Arc::new(StringArray::from(v)) as ArrayRef),
        })
        .collect();
    let batch = RecordBatch::try_from_iter(cols)?;
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    ecsph::output::encode(
        std::fs::File::create(path)?,
        &batch,
        Default::default(),
        path,
    )?;
    Ok(())
}

/// Registers the embedded DejaVu Sans as plotters' "sans-serif" (no system font needed).
pub fn register_font() -> Result<(), Box<dyn std::error::Error>> {
    use plotters::style::FontStyle;
    // A second registration (several charts in one run) is refused harmlessly: ignore it
    // once the font is known to work.
    static DONE: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let ok = *DONE.get_or_init(|| {
        plotters::style::register_font("sans-serif", FontStyle::Normal, dejavu::sans::regular())
            .is_ok()
    });
    if ok {
        Ok(())
    } else {
        Err("cannot load the embedded font".into())
    }
}

/// Sets rayon's global pool to `threads` threads (0: rayon's default).
pub fn set_threads(threads: usize) -> Result<(), Box<dyn std::error::Error>> {
    if threads > 0 {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build_global()?;
    }
    Ok(())
}

/// What an example's `main` does: logging on (`RUST_LOG`), the arguments parsed, rayon's
/// pool sized to `threads(&args)` (0: rayon's default), then `run(args)`, whose error is
/// printed and whose exit status is returned ([`exit`]).
pub fn main<A: clap::Parser>(
    threads: impl Fn(&A) -> usize,
    run: impl FnOnce(A) -> Result<(), Box<dyn std::error::Error>>,
) -> std::process::ExitCode {
    init_logging();
    let args = A::parse();
    exit(set_threads(threads(&args)).and_then(|()| run(args)))
}

/// How a series is drawn.
#[derive(Clone, Copy, PartialEq, Eq)]
pub enum Style {
    /// A line.
    Line,
    /// Markers.
    Points,
}

/// One series of a chart.
pub struct Series {
    /// Legend label.
    pub label: String,
    /// `(x, y)` points.
    pub points: Vec<(f64, f64)>,
    /// Line or markers.
    pub style: Style,
    /// Palette index.
    pub color: usize,
}

impl Series {
    /// A series drawn as a line in palette colour `color`.
    pub fn line(label: impl Into<String>, points: Vec<(f64, f64)>, color: usize) -> Self {
        let label = label.into();
        Self {
            label,
            points,
            style: Style::Line,
            color,
        }
    }

    /// A series drawn as markers in palette colour `color`.
    pub fn points(label: impl Into<String>, points: Vec<(f64, f64)>, color: usize) -> Self {
        let label = label.into();
        Self {
            label,
            points,
            style: Style::Points,
            color,
        }
    }
}

/// A chart of `series` with axis labels (linear axes, ranges from the data).
pub fn chart(
    path: &Path,
    title: &str,
    x_desc: &str,
    y_desc: &str,
    series: &[Series],
) -> Result<(), Box<dyn std::error::Error>> {
    use plotters::prelude::*;
    let _ =
        plotters::style::register_font("sans-serif", FontStyle::Normal, dejavu::sans::regular());
    let all = series.iter().flat_map(|s| s.points.iter());
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for &(x, y) in all {
        if x.is_finite() && y.is_finite() {
            (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
        }
    }
    if !(x1 > x0) {
        x1 = x0 + 1.0;
    }
    if !(y1 > y0) {
        y1 = y0 + 1.0;
    }
    let pad = 0.05 * (y1 - y0);
    png_chart(path, (900, 600), |root| {
        root.fill(&WHITE)?;
        let mut c = ChartBuilder::on(root)
            .caption(title, ("sans-serif", 22))
            .margin(16)
            .x_label_area_size(48)
            .y_label_area_size(80)
            .build_cartesian_2d(x0..x1, (y0 - pad)..(y1 + pad))?;
        c.configure_mesh()
            .x_desc(x_desc)
            .y_desc(y_desc)
            .label_style(("sans-serif", 15))
            .draw()?;
        for s in series {
            let color = Palette99::pick(s.color).to_rgba();
            match s.style {
                Style::Line => c
                    .draw_series(LineSeries::new(s.points.clone(), color.stroke_width(2)))?
                    .label(s.label.clone())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color)),
                Style::Points => c
                    .draw_series(s.points.iter().map(|&p| Circle::new(p, 3, color.filled())))?
                    .label(s.label.clone())
                    .legend(move |(x, y)| Circle::new((x + 10, y), 4, color.filled())),
            };
        }
        c.configure_series_labels()
            .legend_area_size(30)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 14))
            .draw()?;
        Ok(())
    })
}

/// `mcg`, `morris` or `lambda0` (the general form with `lambda = 0`).
pub fn parse_model(name: &str) -> Result<ecsph::prelude::PaperDissipation, String> {
    use ecsph::prelude::PaperDissipation;
    match name {
        "mcg" => Ok(PaperDissipation::MonaghanClearyGingold),
        "morris" => Ok(PaperDissipation::Morris),
        "lambda0" => Ok(PaperDissipation::Newtonian { lambda: 0.0 }),
        other => Err(format!("unknown model `{other}` (mcg, morris, lambda0)")),
    }
}

/// The process exit for an example's result: the error's message (its `Display`, not its
/// `Debug`) on stderr, and the status it calls for: 128 + the signal for a run stopped by
/// SIGINT / SIGTERM (`SphError::Interrupted`), 1 for any other error.
pub fn exit(result: Result<(), Box<dyn std::error::Error>>) -> std::process::ExitCode {
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            match e.downcast_ref::<ecsph::error::SphError>() {
                Some(ecsph::error::SphError::Interrupted { exit_status, .. }) => {
                    std::process::ExitCode::from(*exit_status)
                }
                _ => std::process::ExitCode::FAILURE,
            }
        }
    }
}

/// A memory figure of this process from `/proc/self/status` (bytes): `field` is `"VmHWM:"`
/// (the peak resident set) or `"VmRSS:"` (the current one); `None` where there is no such file.
pub fn proc_status_bytes(field: &str) -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with(field))?;
    line.split_whitespace()
        .nth(1)?
        .parse::<u64>()
        .ok()
        .map(|kb| kb * 1024)
}
