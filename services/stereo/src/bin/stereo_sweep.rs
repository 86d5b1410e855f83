//! `stereo-sweep`: the thesis's mask-size and disparity-range sweep (figures 3.19 and 3.20)
//! on a public pair with ground truth.
//!
//! For every mask size M of `--masks` and every `num_disparities` D of `--disparities` (the
//! pair's own `ndisp` is always added) it runs the default colour configuration
//! (`MatcherConfig::default()`) with that M and D, times the median of `--repeat`
//! `compute_into` calls after `--warmup` calls on `--threads` threads, and scores the map
//! with [`stereo::eval::metrics`].
//!
//! Outputs:
//! - stdout: one JSON line per cell as it finishes, then a Markdown table;
//! - `--png FILE`: a contact sheet, rows = M, columns = D, each tile the Turbo-coloured
//!   disparity map (one colour scale for all tiles, black = no estimate) labelled
//!   "M=9 D=64" and its bad2 with missing estimates counted as bad ("bad2+inv"); a first row shows the
//!   left image and the ground truth on the same scale. Tiles are downscaled by
//!   `--tile-scale` to keep the file small;
//! - `--write-benchmarks FILE`: the table, the machine, the date and the command between
//!   `<!-- stereo-sweep:begin -->` and `<!-- stereo-sweep:end -->` in FILE.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::Parser;
use image::imageops::FilterType;
use image::{Rgb, RgbImage};
use mapping::pictures::font;
use stereo::colormap::disparity_to_rgb;
use stereo::eval::{self, Manifest, Metrics, StereoPair};
use stereo::matcher::{MatcherConfig, StereoMatcher};

/// The thesis's mask-size / disparity-range sweep (figs 3.19-3.20) on a pair with ground truth.
#[derive(Debug, Parser)]
#[command(name = "stereo-sweep", version)]
struct Args {
    /// Data folder with manifest.json [default: tests/data/stereo, else this checkout's]
    #[arg(long)]
    data: Option<PathBuf>,
    /// The pair of the manifest to sweep
    #[arg(long, default_value = "teddy")]
    pair: String,
    /// Comma-separated mask sizes M (odd, 3..=21)
    #[arg(long, value_delimiter = ',', default_value = "3,5,7,9,11,15,21")]
    masks: Vec<u32>,
    /// Comma-separated disparity ranges D (1..=256); the pair's ndisp is always added
    #[arg(long, value_delimiter = ',', default_value = "32,48,64,80")]
    disparities: Vec<u32>,
    /// Matcher threads
    #[arg(long, default_value_t = 2)]
    threads: usize,
    /// Timed compute calls per cell; the median is reported
    #[arg(long, default_value_t = 5)]
    repeat: usize,
    /// Untimed calls before the timed ones
    #[arg(long, default_value_t = 1)]
    warmup: usize,
    /// Contact sheet PNG to write
    #[arg(long)]
    png: Option<PathBuf>,
    /// Tile size relative to the pair, in (0, 1]
    #[arg(long, default_value_t = 0.5)]
    tile_scale: f32,
    /// Markdown file whose stereo-sweep section (between the markers) is replaced by the results
    #[arg(long)]
    write_benchmarks: Option<PathBuf>,
}

/// One (M, D) cell of the sweep.
#[derive(Debug, Clone)]
struct Cell {
    mask: u32,
    ndisp: u32,
    /// median ms of one `compute_into`
    ms: Option<f64>,
    metrics: Metrics,
    disparity_px: Vec<f32>,
}

fn main() -> ExitCode {
    let args = Args::parse();
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("stereo-sweep: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(args: &Args) -> Result<()> {
    if args.threads == 0 {
        bail!("--threads 0: need at least 1");
    }
    if args.repeat == 0 {
        bail!("--repeat must be at least 1");
    }
    if !(args.tile_scale > 0.0 && args.tile_scale <= 1.0) {
        bail!("--tile-scale {} must lie in (0, 1]", args.tile_scale);
    }
    if args.masks.is_empty() || args.disparities.is_empty() {
        bail!("--masks and --disparities need at least one value each");
    }
    if cfg!(debug_assertions) {
        eprintln!(
            "stereo-sweep: warning: debug build; timings are not representative (use --release)"
        );
    }
    let data = match &args.data {
        Some(p) => p.clone(),
        None if Path::new(eval::DATA_DIR_FROM_REPO_ROOT).exists() => {
            PathBuf::from(eval::DATA_DIR_FROM_REPO_ROOT)
        }
        None => eval::checkout_data_dir(),
    };
    let manifest = Manifest::load(&data)?;
    let entry = manifest.pair(&args.pair, &data.join("manifest.json"))?;
    let pair = eval::load_pair(&data, entry)?;
    let masks = sorted_unique(&args.masks);
    let disparities = disparity_columns(&args.disparities, pair.ndisp);
    // every problem of every cell before any work
    let mut problems = Vec::new();
    for &m in &masks {
        for &d in &disparities {
            problems.extend(cell_config(m, d, args.threads).validate());
        }
    }
    problems.dedup();
    if !problems.is_empty() {
        bail!("invalid sweep: {}", problems.join("; "));
    }
    eprintln!(
        "{} {}x{} (ndisp {}, {} region px): M {:?} x D {:?}, {} thread(s)",
        pair.name,
        pair.width,
        pair.height,
        pair.ndisp,
        pair.eval_px(),
        masks,
        disparities,
        args.threads
    );

    let mut cells = Vec::with_capacity(masks.len() * disparities.len());
    let mut kernel = "";
    for &m in &masks {
        for &d in &disparities {
            let (cell, k) = run_cell(&pair, m, d, args)?;
            kernel = k;
            eprintln!(
                "  M={m:<2} D={d:<3} {} ms  bad2 {:6.2} %  inv=bad {:6.2} %  density {:5.1} %",
                fmt_num(cell.ms, 2),
                cell.metrics.bad2_pct,
                cell.metrics.bad2_inv_bad_pct,
                100.0 - cell.metrics.invalid_pct
            );
            emit(&pair, &cell)?;
            cells.push(cell);
        }
    }

    let table = markdown_table(&cells);
    println!("{table}");
    if let Some(path) = &args.png {
        let max_disp_px = disparities.iter().copied().max().unwrap_or(1).max(2) as f32 - 1.0;
        let sheet = contact_sheet(&pair, &cells, &masks, &disparities, max_disp_px, args)?;
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        }
        save_png(&sheet, path)?;
        eprintln!(
            "stereo-sweep: wrote {} ({}x{})",
            path.display(),
            sheet.width(),
            sheet.height()
        );
    }
    if let Some(path) = &args.write_benchmarks {
        let section = benchmark_section(&table, args, &pair, kernel);
        let doc = match std::fs::read_to_string(path) {
            Ok(s) => s,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => String::new(),
            Err(e) => return Err(e).with_context(|| format!("reading {}", path.display())),
        };
        let updated = eval::replace_section_between(
            &doc,
            eval::SWEEP_SECTION_BEGIN,
            eval::SWEEP_SECTION_END,
            &section,
        )
        .with_context(|| format!("updating the stereo-sweep section of {}", path.display()))?;
        std::fs::write(path, updated).with_context(|| format!("writing {}", path.display()))?;
        eprintln!(
            "stereo-sweep: wrote the sweep section of {}",
            path.display()
        );
    }
    Ok(())
}

fn sorted_unique(values: &[u32]) -> Vec<u32> {
    let mut v = values.to_vec();
    v.sort_unstable();
    v.dedup();
    v
}

/// The D columns: the requested ranges plus the pair's `ndisp`, sorted, without repeats.
fn disparity_columns(requested: &[u32], pair_ndisp: u32) -> Vec<u32> {
    let mut v = requested.to_vec();
    v.push(pair_ndisp);
    sorted_unique(&v)
}

/// The default colour configuration with mask `m`, `d` disparities and `threads` threads.
fn cell_config(m: u32, d: u32, threads: usize) -> MatcherConfig {
    MatcherConfig {
        block_size: m,
        num_disparities: d,
        threads,
        ..MatcherConfig::default()
    }
}

fn run_cell(pair: &StereoPair, m: u32, d: u32, args: &Args) -> Result<(Cell, &'static str)> {
    let (w, h) = (
        u32::try_from(pair.width).context("image width")?,
        u32::try_from(pair.height).context("image height")?,
    );
    let mut matcher = StereoMatcher::new(cell_config(m, d, args.threads), w, h)
        .with_context(|| format!("matcher M={m} D={d} for {}", pair.name))?;
    let mut out = vec![f32::INFINITY; pair.width * pair.height];
    let mut compute = |out: &mut [f32]| {
        matcher
            .compute_into(&pair.left_rgb, &pair.right_rgb, out)
            .with_context(|| format!("M={m} D={d} on {}", pair.name))
    };
    for _ in 0..args.warmup {
        compute(&mut out)?;
    }
    let mut times = Vec::with_capacity(args.repeat);
    for _ in 0..args.repeat {
        let t0 = Instant::now();
        compute(&mut out)?;
        times.push(t0.elapsed().as_secs_f64() * 1e3);
    }
    let metrics = eval::metrics(&out, pair)?;
    let cell = Cell {
        mask: m,
        ndisp: d,
        ms: eval::median(&times),
        metrics,
        disparity_px: out,
    };
    Ok((cell, matcher.kernel_name()))
}

/// Prints one JSON line for a cell.
fn emit(pair: &StereoPair, c: &Cell) -> Result<()> {
    let line = serde_json::json!({
        "pair": pair.name,
        "width": pair.width,
        "height": pair.height,
        "block_size": c.mask,
        "num_disparities": c.ndisp,
        "ms": c.ms,
        "metrics": c.metrics,
        "density_pct": 100.0 - c.metrics.invalid_pct,
    });
    println!("{}", serde_json::to_string(&line)?);
    Ok(())
}

fn fmt_num(v: Option<f64>, decimals: usize) -> String {
    match v {
        Some(v) if v.is_finite() => format!("{v:.decimals$}"),
        _ => "n/a".to_string(),
    }
}

fn markdown_table(cells: &[Cell]) -> String {
    let mut s = String::from(
        "| M | D | bad2 % | bad2, inv=bad % | density % | MAE px | ms (median) |\n|---|---|---|---|---|---|---|\n",
    );
    let mut last_mask = 0;
    for c in cells {
        let m = &c.metrics;
        let mask = if c.mask == last_mask {
            String::new()
        } else {
            c.mask.to_string()
        };
        last_mask = c.mask;
        let _ = writeln!(
            s,
            "| {mask} | {} | {} | {} | {} | {} | {} |",
            c.ndisp,
            fmt_num(Some(m.bad2_pct), 2),
            fmt_num(Some(m.bad2_inv_bad_pct), 2),
            fmt_num(Some(100.0 - m.invalid_pct), 1),
            fmt_num(Some(m.mae_px), 2),
            fmt_num(c.ms, 2),
        );
    }
    s
}

const PAPER: Rgb<u8> = Rgb([255, 255, 255]);
const INK: Rgb<u8> = Rgb([0, 0, 0]);
/// Space around and between tiles, px.
const GAP_PX: u32 = 8;
/// Font scale of the labels and the title.
const TEXT_SCALE: u32 = 2;

/// Height of one line of text at [`TEXT_SCALE`], px.
fn line_px() -> u32 {
    font::LINE_HEIGHT_PX * TEXT_SCALE
}

/// An RGB8 buffer of `w x h` as an image, downscaled to `tile_w x tile_h`.
fn tile(rgb: Vec<u8>, w: u32, h: u32, tile_w: u32, tile_h: u32) -> Result<RgbImage> {
    let img = RgbImage::from_raw(w, h, rgb).context("a tile buffer of the wrong size")?;
    Ok(if (tile_w, tile_h) == (w, h) {
        img
    } else {
        image::imageops::resize(&img, tile_w, tile_h, FilterType::Triangle)
    })
}

/// The tile of a disparity map: Turbo over `[0, max_disp_px]`, black where invalid.
fn disparity_tile(
    disp_px: &[f32],
    (w, h): (u32, u32),
    (tile_w, tile_h): (u32, u32),
    max_disp_px: f32,
) -> Result<RgbImage> {
    let mut rgb = vec![0u8; disp_px.len() * 3];
    disparity_to_rgb(disp_px, max_disp_px, &mut rgb);
    tile(rgb, w, h, tile_w, tile_h)
}

/// Composes the sheet: a title, a colour bar, a row with the left image and the ground
/// truth, then one row per mask size and one column per disparity range.
fn contact_sheet(
    pair: &StereoPair,
    cells: &[Cell],
    masks: &[u32],
    disparities: &[u32],
    max_disp_px: f32,
    args: &Args,
) -> Result<RgbImage> {
    let (w, h) = (
        u32::try_from(pair.width).context("image width")?,
        u32::try_from(pair.height).context("image height")?,
    );
    let tile_w = ((w as f32 * args.tile_scale).round() as u32).max(1);
    let tile_h = ((h as f32 * args.tile_scale).round() as u32).max(1);
    let cols = u32::try_from(disparities.len().max(2)).context("columns")?;
    let rows = u32::try_from(masks.len()).context("rows")? + 1;
    let label_h = 2 * line_px() + 2;
    let cell_w = tile_w + GAP_PX;
    let cell_h = label_h + tile_h + GAP_PX;
    let header_h = GAP_PX + 3 * line_px() + GAP_PX;
    let width = GAP_PX + cols * cell_w;
    let height = header_h + rows * cell_h;
    let mut sheet = RgbImage::from_pixel(width, height, PAPER);

    let title = format!(
        "{} {}x{}: colour default, rows M, columns D",
        pair.name, pair.width, pair.height
    );
    let legend = "bad2+inv: % of region off by > 2 px or without estimate. black: none";
    text(&mut sheet, GAP_PX, GAP_PX, &title);
    text(&mut sheet, GAP_PX, GAP_PX + line_px(), legend);
    colour_bar(
        &mut sheet,
        GAP_PX,
        GAP_PX + 2 * line_px(),
        width,
        max_disp_px,
    );

    let origin = |col: u32, row: u32| (GAP_PX + col * cell_w, header_h + row * cell_h);
    // row 0: the inputs
    let (x, y) = origin(0, 0);
    text(&mut sheet, x, y, "left image");
    let left = tile(pair.left_rgb.clone(), w, h, tile_w, tile_h)?;
    image::imageops::replace(&mut sheet, &left, i64::from(x), i64::from(y + label_h));
    let (x, y) = origin(1, 0);
    text(&mut sheet, x, y, "ground truth");
    let gt = disparity_tile(&pair.gt_px, (w, h), (tile_w, tile_h), max_disp_px)?;
    image::imageops::replace(&mut sheet, &gt, i64::from(x), i64::from(y + label_h));

    for cell in cells {
        let (Some(row), Some(col)) = (
            masks.iter().position(|&m| m == cell.mask),
            disparities.iter().position(|&d| d == cell.ndisp),
        ) else {
            bail!("cell M={} D={} is not on the sheet", cell.mask, cell.ndisp);
        };
        let (x, y) = origin(u32::try_from(col)?, u32::try_from(row)? + 1);
        let mark = if cell.ndisp == pair.ndisp { " *" } else { "" };
        text(
            &mut sheet,
            x,
            y,
            &format!("M={} D={}{mark}", cell.mask, cell.ndisp),
        );
        text(
            &mut sheet,
            x,
            y + line_px(),
            &format!("bad2+inv {:.1}%", cell.metrics.bad2_inv_bad_pct),
        );
        let t = disparity_tile(&cell.disparity_px, (w, h), (tile_w, tile_h), max_disp_px)?;
        image::imageops::replace(&mut sheet, &t, i64::from(x), i64::from(y + label_h));
    }
    Ok(sheet)
}

/// Writes `img` as a PNG with the strongest compression (the sheet goes into the repo).
fn save_png(img: &RgbImage, path: &Path) -> Result<()> {
    use image::codecs::png::{CompressionType, FilterType as PngFilter, PngEncoder};
    let file =
        std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let encoder = PngEncoder::new_with_quality(
        std::io::BufWriter::new(file),
        CompressionType::Best,
        PngFilter::Adaptive,
    );
    img.write_with_encoder(encoder)
        .with_context(|| format!("writing {}", path.display()))
}

fn text(img: &mut RgbImage, x: u32, y: u32, s: &str) {
    font::draw_text(img, i64::from(x), i64::from(y), s, TEXT_SCALE, INK);
}

/// A horizontal Turbo bar from 0 to `max_disp_px`, labelled at both ends, one text line high.
fn colour_bar(img: &mut RgbImage, x: u32, y: u32, sheet_w: u32, max_disp_px: f32) {
    let lo = "0 px";
    let hi = format!("{max_disp_px:.0} px (near)");
    let (lo_w, _) = font::text_size_px(lo, TEXT_SCALE);
    let (hi_w, _) = font::text_size_px(&hi, TEXT_SCALE);
    text(img, x, y, lo);
    let bar_x = x + lo_w + GAP_PX;
    let bar_w = sheet_w.saturating_sub(bar_x + hi_w + 2 * GAP_PX).min(400);
    let bar_h = font::GLYPH_HEIGHT_PX * TEXT_SCALE - 4;
    for i in 0..bar_w {
        let c = stereo::colormap::turbo(i as f32 / bar_w.max(2).saturating_sub(1) as f32);
        for j in 0..bar_h {
            if bar_x + i < img.width() && y + j < img.height() {
                img.put_pixel(bar_x + i, y + j, Rgb(c));
            }
        }
    }
    text(img, bar_x + bar_w + GAP_PX, y, &hi);
}

/// CPU model name and logical CPU count from /proc/cpuinfo.
fn machine() -> String {
    let info = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let model = info
        .lines()
        .find(|l| l.starts_with("model name"))
        .and_then(|l| l.split_once(':'))
        .map(|(_, v)| v.trim().to_string())
        .unwrap_or_else(|| "unknown CPU".to_string());
    let cpus = info.lines().filter(|l| l.starts_with("processor")).count();
    format!("{model}, {cpus} logical CPUs")
}

/// The 1-minute load average from /proc/loadavg, if readable.
fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next().map(str::to_string))
        .unwrap_or_else(|| "unknown".to_string())
}

fn shell_quote(arg: &str) -> String {
    let plain = !arg.is_empty()
        && arg
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_./,=:+@%".contains(c));
    if plain {
        arg.to_string()
    } else {
        format!("'{}'", arg.replace('\'', r"'\''"))
    }
}

fn benchmark_section(table: &str, args: &Args, pair: &StereoPair, kernel: &str) -> String {
    let now_s = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let command = std::env::args()
        .map(|a| shell_quote(&a))
        .collect::<Vec<_>>()
        .join(" ");
    let build = if cfg!(debug_assertions) {
        "debug build (timings not representative)"
    } else {
        "release build"
    };
    let sheet = match &args.png {
        Some(p) => format!("\n![contact sheet: rows M, columns D]({})\n", p.display()),
        None => String::new(),
    };
    format!(
        "## Stereo: mask size and disparity range sweep (thesis figs 3.19-3.20)

Written by `stereo-sweep` (`services/stereo/src/bin/stereo_sweep.rs`); rerun it to refresh
this section rather than editing it. The thesis showed the disparity maps of one scene for
M = 3, 5, 9, 11, 13, 21 at d_max = 64 (fig. 3.19) and for d_max = 21 ... 194 at M = 11
(fig. 3.20); here the same sweep runs as a grid on {name} ({w}×{h}, ground truth up to
its ndisp = {ndisp}, marked * on the sheet) with every refinement of the default colour
configuration on.

* **Date:** {date} (UTC); load average (1 min) at the end of the run: {load}
* **Machine:** {machine}; matcher kernel `{kernel}`; {build}
* **Command:** `{command}`
* **Configuration:** `MatcherConfig::default()` with `block_size` = M and
  `num_disparities` = D, {threads} thread(s). M = 21 in colour saturates window costs at
  65535 (see `matcher.rs`).
* **Timing:** median of {repeat} `compute_into` calls after {warmup} warm-up call(s); the
  machine is shared, so compare cells of one run only.
* **Metrics** (`stereo::eval`, over the region `{region}`): bad2 = |d − gt| > 2 px among
  estimated pixels; inv=bad counts missing estimates as bad; density = share of the region
  with an estimate; MAE over estimated pixels.
{sheet}
{table}",
        name = pair.name,
        w = pair.width,
        h = pair.height,
        ndisp = pair.ndisp,
        region = pair.region,
        date = eval::utc_date(now_s),
        load = load_average(),
        machine = machine(),
        threads = args.threads,
        repeat = args.repeat,
        warmup = args.warmup,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn metrics(bad2: f64) -> Metrics {
        Metrics {
            bad1_pct: bad2,
            bad2_pct: bad2,
            invalid_pct: 10.0,
            bad2_inv_bad_pct: bad2 + 10.0,
            mae_px: 0.5,
            eval_px: 4,
            est_px: 3,
        }
    }

    fn pair(w: usize, h: usize) -> StereoPair {
        StereoPair {
            name: "tiny".into(),
            width: w,
            height: h,
            left_rgb: vec![90; w * h * 3],
            right_rgb: vec![90; w * h * 3],
            gt_px: vec![8.0; w * h],
            mask: vec![true; w * h],
            ndisp: 16,
            region: "test".into(),
        }
    }

    fn args() -> Args {
        Args::parse_from(["stereo-sweep", "--tile-scale", "1"])
    }

    #[test]
    fn the_pairs_ndisp_is_always_a_column() {
        assert_eq!(disparity_columns(&[48, 32, 80], 64), vec![32, 48, 64, 80]);
        assert_eq!(disparity_columns(&[64, 32, 64], 64), vec![32, 64]);
        assert_eq!(disparity_columns(&[32], 100), vec![32, 100]);
    }

    #[test]
    fn the_default_grid_is_a_valid_configuration_everywhere() {
        let a = Args::parse_from(["stereo-sweep"]);
        for &m in &a.masks {
            for d in disparity_columns(&a.disparities, 64) {
                let c = cell_config(m, d, 2);
                assert!(c.validate().is_empty(), "M={m} D={d}: {:?}", c.validate());
                assert_eq!(
                    c,
                    MatcherConfig {
                        block_size: m,
                        num_disparities: d,
                        threads: 2,
                        ..MatcherConfig::default()
                    }
                );
            }
        }
    }

    #[test]
    fn the_table_has_one_row_per_cell_and_names_each_mask_once() {
        let cells: Vec<Cell> = [(3, 32), (3, 64), (9, 32), (9, 64)]
            .iter()
            .map(|&(m, d)| Cell {
                mask: m,
                ndisp: d,
                ms: Some(1.5),
                metrics: metrics(2.0),
                disparity_px: Vec::new(),
            })
            .collect();
        let t = markdown_table(&cells);
        let lines: Vec<&str> = t.lines().collect();
        assert_eq!(lines.len(), 2 + 4);
        assert_eq!(lines[2], "| 3 | 32 | 2.00 | 12.00 | 90.0 | 0.50 | 1.50 |");
        assert_eq!(lines[3], "|  | 64 | 2.00 | 12.00 | 90.0 | 0.50 | 1.50 |");
        assert!(lines[4].starts_with("| 9 | 32 |"));
    }

    #[test]
    fn each_cell_lands_in_its_row_and_column() {
        let (w, h) = (40usize, 30usize);
        let p = pair(w, h);
        let (masks, disps) = (vec![3, 5], vec![16, 32]);
        // a constant map per cell: invalid for (5, 32), else 4 * (row + col) px
        let mut cells = Vec::new();
        for (r, &m) in masks.iter().enumerate() {
            for (c, &d) in disps.iter().enumerate() {
                let v = if (m, d) == (5, 32) {
                    f32::INFINITY
                } else {
                    4.0 * (r + c) as f32
                };
                cells.push(Cell {
                    mask: m,
                    ndisp: d,
                    ms: None,
                    metrics: metrics(1.0),
                    disparity_px: vec![v; w * h],
                });
            }
        }
        let sheet = contact_sheet(&p, &cells, &masks, &disps, 31.0, &args()).unwrap();
        let label_h = 2 * line_px() + 2;
        let header_h = GAP_PX + 3 * line_px() + GAP_PX;
        let cell_w = w as u32 + GAP_PX;
        let cell_h = label_h + h as u32 + GAP_PX;
        assert_eq!(sheet.width(), GAP_PX + 2 * cell_w);
        assert_eq!(sheet.height(), header_h + 3 * cell_h);
        // the centre of each tile holds its map's colour
        let centre = |col: u32, row: u32| {
            *sheet.get_pixel(
                GAP_PX + col * cell_w + w as u32 / 2,
                header_h + row * cell_h + label_h + h as u32 / 2,
            )
        };
        for (r, row) in [[0.0f32, 4.0], [4.0, f32::INFINITY]].iter().enumerate() {
            for (c, &v) in row.iter().enumerate() {
                let mut rgb = [0u8; 3];
                disparity_to_rgb(&[v], 31.0, &mut rgb);
                assert_eq!(centre(c as u32, r as u32 + 1), Rgb(rgb), "row {r} col {c}");
            }
        }
        // row 0: the left image (grey 90) and the ground truth (8 px)
        assert_eq!(centre(0, 0), Rgb([90, 90, 90]));
        let mut gt = [0u8; 3];
        disparity_to_rgb(&[8.0], 31.0, &mut gt);
        assert_eq!(centre(1, 0), Rgb(gt));
        // a label is drawn above the first tile
        let ink = (0..label_h)
            .flat_map(|y| (0..cell_w).map(move |x| (x + GAP_PX, y + header_h + cell_h)))
            .filter(|&(x, y)| *sheet.get_pixel(x, y) == INK)
            .count();
        assert!(ink > 20, "{ink} ink px in the first label");
    }

    #[test]
    fn a_cell_outside_the_grid_is_refused() {
        let p = pair(8, 8);
        let cell = Cell {
            mask: 7,
            ndisp: 16,
            ms: None,
            metrics: metrics(1.0),
            disparity_px: vec![1.0; 64],
        };
        let e = contact_sheet(&p, &[cell], &[3], &[16], 15.0, &args()).unwrap_err();
        assert!(e.to_string().contains("M=7 D=16"), "{e}");
    }
}
