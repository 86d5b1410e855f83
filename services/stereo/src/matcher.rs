//! The thesis's SAD block matcher (algorithms.md section 1), with the refinements that make
//! the map safe to steer by.
//!
//! Left pixel `(x, y)` matches right pixel `(x - d, y)`. The cost is the sum of absolute
//! differences over the `M x M` window, over R, G and B plus `luma_weight` times the
//! luminance ([`CostMode::Color`]) or over the luminance ([`CostMode::Grey`]), after an
//! optional prefilter, saturated at `u16::MAX` (reachable only when `M * M` times the largest
//! pixel cost exceeds 65535, i.e. M = 21 in colour; such windows are hopeless matches
//! anyway). `d*` is the winner-take-all minimum over
//! `d in [min_disparity, min_disparity + num_disparities)`, ties to the smaller d.
//!
//! Definitions shared by the fast path ([`StereoMatcher`]) and the plain reference
//! ([`reference_match`]), which the tests hold equal:
//!
//! - **Window at the image border.** Window rows and cost columns outside the image are
//!   replicated from the nearest one: the cost column at `x'` is `|L(x') - R(x' - d)|` with
//!   `x' = clamp(x + i, 0, W - 1)`, and rows are clamped the same way.
//! - **Left border.** `d` is searched only while the whole window lies inside the right
//!   image, `d <= x - m`; with [`BorderMode::Baseline`] pixels within `m` of any border get
//!   no estimate (the numpy-SAD9 rule of the baseline).
//! - **Left-right check.** The right view's `d_R(x_r)` is the winner-take-all minimum over
//!   `d` of the same costs `C(x_r + d, d)`; a pixel is dropped when
//!   `|d* - d_R(x - d*)| > lr_max_diff` (integer disparities).
//! - **Uniqueness.** Kept only if `C(d*) < (1 - uniqueness_ratio) * min_{|d - d*| > 1} C(d)`.
//! - **Texture.** `g(x, y) = sum_c |I_c(x + 1, y) - I_c(x - 1, y)|` on the unfiltered
//!   channels; dropped when the window mean of `g / channels` is below `texture_threshold`.
//! - **Subpixel.** Parabola through `C(d* - 1), C(d*), C(d* + 1)` where both neighbours are in
//!   the searched range; otherwise the integer `d*`.
//! - **Speckle.** 4-connected regions whose neighbouring disparities differ by at most
//!   `speckle_range_px` and which have fewer than `speckle_window_px` pixels are removed;
//!   with the weak-texture rule, so are regions of fewer than `speckle_weak_window_px`
//!   whose mean `g / channels` over their pixels is below `speckle_weak_texture` (camera
//!   noise on a plain surface forms islands of one disparity about twice the window in
//!   size; off by default, on in the run config).
//!
//! The fast path vectorises over `d` for a fixed `x` (column sums stored `[x][d]`, the right
//! image stored reversed so `R(x - d)` is contiguous in `d`), keeps costs in `u16` whenever
//! the largest window cost fits (else `u32`), runs row bands on its own rayon pool and picks
//! an AVX-512 / AVX2 compiled kernel at run time, with a portable fallback.

mod kernel;
mod preprocess;
mod reference;
mod speckle;

#[cfg(test)]
mod accuracy;
#[cfg(test)]
mod tests;

use rayon::prelude::*;
use serde::Deserialize;

pub use reference::reference_match;

/// Fractional bits of the u16 fixed-point disparity (equals `ipc_types::DISPARITY_FRACTION_BITS`).
pub const FRACTION_BITS: u32 = 4;
/// The u16 fixed-point value of a pixel without an estimate (equals `ipc_types::DISPARITY_INVALID`).
pub const INVALID_U16: u16 = u16::MAX;
/// Largest supported `num_disparities`.
pub const MAX_NUM_DISPARITIES: u32 = 256;
/// Largest supported `min_disparity`.
pub const MAX_MIN_DISPARITY: u32 = 1024;
/// Largest supported image side, pixels.
pub const MAX_SIDE_PX: u32 = 8192;
/// Window side of the mean-normalised prefilter (OpenCV's default `preFilterSize`).
pub const MEAN_PREFILTER_SIZE: usize = 9;

/// What the SAD sums over.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CostMode {
    /// the thesis's colour intensity function: sum over R, G and B
    Color,
    /// luminance only (OpenCV's BGR2GRAY weights), about twice as fast
    Grey,
}

/// Prefilter applied to every channel before matching.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PrefilterKind {
    /// raw 8-bit values
    None,
    /// OpenCV's XSOBEL: 3x3 x-Sobel clipped to `[-cap, cap]` and shifted by `cap`
    XSobel,
    /// value minus its 9x9 mean, clipped to `[-cap, cap]` and shifted by `cap`
    MeanNormalised,
}

/// What happens near the image border.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BorderMode {
    /// near the left border search only `d <= x - m` (what lies inside the right image);
    /// windows reaching over the other borders are replicated
    CutRange,
    /// the numpy-SAD9 rule of the baseline: range cut to `d <= x - m`, and pixels within `m`
    /// px of any image border get no estimate
    Baseline,
}

/// Matcher configuration (`[stereo.matcher]`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MatcherConfig {
    /// colour (thesis) or grey SAD
    pub mode: CostMode,
    /// colour mode only: weight of the (prefiltered) luminance's SAD added to the R, G, B
    /// terms, 0..=3 (0 = the thesis's pure colour function). The luminance averages the
    /// channels' noise down, which steadies the cost on weakly textured colour planes.
    pub luma_weight: u32,
    /// prefilter of every channel
    pub prefilter: PrefilterKind,
    /// clip of the prefilter output, 1..=63 (OpenCV's `preFilterCap`)
    pub prefilter_cap: u8,
    /// mask side M, odd, 3..=21
    pub block_size: u32,
    /// smallest disparity searched, px
    pub min_disparity: u32,
    /// number of disparities searched, 1..=256
    pub num_disparities: u32,
    /// left-right consistency check on/off
    pub lr_check: bool,
    /// largest accepted |d_L - d_R|, px
    pub lr_max_diff: f32,
    /// uniqueness check on/off
    pub uniqueness: bool,
    /// u in "best cost below (1 - u) x the best cost at |d - d*| > 1", in [0, 1)
    pub uniqueness_ratio: f32,
    /// texture check on/off
    pub texture: bool,
    /// smallest accepted window mean of |I(x+1) - I(x-1)| per channel, grey levels
    pub texture_threshold: f32,
    /// parabola subpixel refinement on/off
    pub subpixel: bool,
    /// speckle filter on/off
    pub speckle: bool,
    /// regions with fewer pixels than this are removed
    pub speckle_window_px: u32,
    /// largest disparity step inside one region, px
    pub speckle_range_px: f32,
    /// weak-texture speckle: a region with fewer pixels than this (and at least
    /// `speckle_window_px`) is removed too when the mean of |I(x+1) - I(x-1)| per channel
    /// over its pixels is below `speckle_weak_texture`; 0 (or not above
    /// `speckle_window_px`) = off. On plain surfaces camera noise forms islands of
    /// consistent disparity about twice the window in size, which pass every other check
    pub speckle_weak_window_px: u32,
    /// the texture below which a region is weakly textured, grey levels per channel
    pub speckle_weak_texture: f32,
    /// border rule
    pub border: BorderMode,
    /// worker threads of the matcher's own pool; 0 = all cores
    pub threads: usize,
}

impl Default for MatcherConfig {
    /// Colour SAD with the luminance at weight 3 (as much as the three colour planes
    /// together), 9x9, 64 disparities, x-Sobel prefilter, every refinement on. The
    /// thresholds were chosen once over all five shared Middlebury pairs (no per-pair
    /// tuning): uniqueness ratio 0 (drop only exact ties with a far disparity; 0.10 dropped
    /// 5-8 % good pixels on teddy and venus), texture 0.5 grey levels, speckle 100 px / 1 px.
    fn default() -> Self {
        Self {
            mode: CostMode::Color,
            luma_weight: 3,
            prefilter: PrefilterKind::XSobel,
            prefilter_cap: 31,
            block_size: 9,
            min_disparity: 0,
            num_disparities: 64,
            lr_check: true,
            lr_max_diff: 1.0,
            uniqueness: true,
            uniqueness_ratio: 0.0,
            texture: true,
            texture_threshold: 0.5,
            subpixel: true,
            speckle: true,
            speckle_window_px: 100,
            speckle_range_px: 1.0,
            speckle_weak_window_px: 0,
            speckle_weak_texture: 0.0,
            border: BorderMode::CutRange,
            threads: 0,
        }
    }
}

impl MatcherConfig {
    /// The oracle configuration: grey, M = 9, no prefilter, no refinements, winner-take-all
    /// with ties to the smaller d, the baseline's border rule. It reproduces numpy-SAD9.
    pub fn plain() -> Self {
        Self {
            mode: CostMode::Grey,
            prefilter: PrefilterKind::None,
            lr_check: false,
            uniqueness: false,
            texture: false,
            subpixel: false,
            speckle: false,
            border: BorderMode::Baseline,
            ..Self::default()
        }
    }

    /// Every problem of the configuration, each naming its field and value; empty when valid.
    pub fn validate(&self) -> Vec<String> {
        let mut problems = Vec::new();
        if self.block_size.is_multiple_of(2) || !(3..=21).contains(&self.block_size) {
            problems.push(format!(
                "block_size = {} must be odd and in 3..=21",
                self.block_size
            ));
        }
        if self.luma_weight > 3 {
            problems.push(format!(
                "luma_weight = {} must be in 0..=3",
                self.luma_weight
            ));
        }
        if !(1..=MAX_NUM_DISPARITIES).contains(&self.num_disparities) {
            problems.push(format!(
                "num_disparities = {} must be in 1..={MAX_NUM_DISPARITIES}",
                self.num_disparities
            ));
        }
        if self.min_disparity > MAX_MIN_DISPARITY {
            problems.push(format!(
                "min_disparity = {} must be at most {MAX_MIN_DISPARITY}",
                self.min_disparity
            ));
        }
        if self.prefilter != PrefilterKind::None && !(1..=63).contains(&self.prefilter_cap) {
            problems.push(format!(
                "prefilter_cap = {} must be in 1..=63",
                self.prefilter_cap
            ));
        }
        if !(self.lr_max_diff.is_finite() && self.lr_max_diff >= 0.0) {
            problems.push(format!(
                "lr_max_diff = {} must be a finite number >= 0",
                self.lr_max_diff
            ));
        }
        if !(self.uniqueness_ratio.is_finite() && (0.0..1.0).contains(&self.uniqueness_ratio)) {
            problems.push(format!(
                "uniqueness_ratio = {} must be in [0, 1)",
                self.uniqueness_ratio
            ));
        }
        if !(self.texture_threshold.is_finite() && self.texture_threshold >= 0.0) {
            problems.push(format!(
                "texture_threshold = {} must be a finite number >= 0",
                self.texture_threshold
            ));
        }
        if !(self.speckle_range_px.is_finite() && self.speckle_range_px >= 0.0) {
            problems.push(format!(
                "speckle_range_px = {} must be a finite number >= 0",
                self.speckle_range_px
            ));
        }
        if !(self.speckle_weak_texture.is_finite() && self.speckle_weak_texture >= 0.0) {
            problems.push(format!(
                "speckle_weak_texture = {} must be a finite number >= 0",
                self.speckle_weak_texture
            ));
        }
        if self.speckle_weak_window_px > 1_000_000 {
            problems.push(format!(
                "speckle_weak_window_px = {} must be at most 1000000 (0 = off)",
                self.speckle_weak_window_px
            ));
        }
        if self.threads > 1024 {
            problems.push(format!(
                "threads = {} must be at most 1024 (0 = all cores)",
                self.threads
            ));
        }
        problems
    }

    /// Planes the cost sums over: R, G, B (and the luminance with `luma_weight > 0`), or
    /// the luminance.
    pub(crate) fn channels(&self) -> usize {
        match self.mode {
            CostMode::Color if self.luma_weight > 0 => 4,
            CostMode::Color => 3,
            CostMode::Grey => 1,
        }
    }

    /// Planes the texture gradient sums over: R, G, B, or the luminance.
    pub(crate) fn texture_channels(&self) -> usize {
        match self.mode {
            CostMode::Color => 3,
            CostMode::Grey => 1,
        }
    }

    /// Largest value a (prefiltered) channel can take.
    pub(crate) fn channel_max(&self) -> u32 {
        match self.prefilter {
            PrefilterKind::None => 255,
            PrefilterKind::XSobel | PrefilterKind::MeanNormalised => {
                2 * u32::from(self.prefilter_cap)
            }
        }
    }

    /// Weight of plane `c` in the pixel cost: 1, or `luma_weight` for the luminance plane
    /// of colour mode.
    pub(crate) fn plane_weight(&self, c: usize) -> u32 {
        if c == 3 {
            self.luma_weight
        } else {
            1
        }
    }

    /// Largest possible pixel cost (sum over the planes of weight x channel maximum).
    pub(crate) fn max_pixel_cost(&self) -> u64 {
        let w: u32 = (0..self.channels()).map(|c| self.plane_weight(c)).sum();
        u64::from(w) * u64::from(self.channel_max())
    }

    /// Largest possible window cost (before the saturation at `u16::MAX`).
    pub(crate) fn max_window_cost(&self) -> u64 {
        let m2 = u64::from(self.block_size) * u64::from(self.block_size);
        m2 * self.max_pixel_cost()
    }

    /// The weak-texture rule of the speckle filter on `grad`, when it is on.
    pub(crate) fn speckle_weak<'a>(&self, grad: &'a [u16]) -> Option<speckle::WeakTexture<'a>> {
        let window_px = self.speckle_weak_window_px as usize;
        (self.speckle && window_px > self.speckle_window_px as usize).then(|| {
            speckle::WeakTexture {
                grad,
                window_px,
                min_mean_sum: f64::from(self.speckle_weak_texture) * self.texture_channels() as f64,
            }
        })
    }

    /// The texture limit on the window sum of g: `threshold * M^2 * channels`.
    pub(crate) fn texture_limit(&self) -> f32 {
        let n = (self.block_size * self.block_size) as f32 * self.texture_channels() as f32;
        self.texture_threshold * n
    }
}

/// Errors of the matcher.
#[derive(Debug, thiserror::Error)]
pub enum MatchError {
    /// The configuration is invalid; every problem is listed.
    #[error("invalid matcher config: {}", problems.join("; "))]
    InvalidConfig {
        /// one line per problem, naming field and value
        problems: Vec<String>,
    },
    /// A caller buffer has the wrong length.
    #[error("buffer {buffer} has {found} elements, expected {expected}")]
    BufferSize {
        /// which buffer ("left_rgb", "right_rgb", "out_disparity_px", "out_q4")
        buffer: &'static str,
        /// the length it must have
        expected: usize,
        /// the length it has
        found: usize,
    },
    /// The image is too small for the block and disparity range, or larger than supported.
    #[error("image {width}x{height} does not fit the block size and disparity range (or exceeds {MAX_SIDE_PX} px)")]
    Size {
        /// width, px
        width: u32,
        /// height, px
        height: u32,
    },
    /// The worker pool could not be built.
    #[error("matcher thread pool: {0}")]
    ThreadPool(String),
    /// [`StereoMatcher::with_kernel`] was asked for a kernel this CPU does not run.
    #[error("stereo kernel {name:?} is not one this CPU runs ({})", available.join(", "))]
    Kernel {
        /// the name asked for
        name: String,
        /// the kernels this CPU runs
        available: Vec<&'static str>,
    },
}

/// What one frame produced.
#[derive(Debug, Clone, Copy, Default)]
pub struct MatchStats {
    /// pixels with an estimate
    pub valid_px: usize,
    /// all pixels
    pub total_px: usize,
}

impl MatchStats {
    /// Share of pixels with an estimate, 0..=1.
    pub fn density(&self) -> f64 {
        if self.total_px == 0 {
            0.0
        } else {
            self.valid_px as f64 / self.total_px as f64
        }
    }
}

/// Checks the configuration and the image size against it.
pub(crate) fn check_setup(
    cfg: &MatcherConfig,
    width_px: u32,
    height_px: u32,
) -> Result<(), MatchError> {
    let problems = cfg.validate();
    if !problems.is_empty() {
        return Err(MatchError::InvalidConfig { problems });
    }
    let too_small = width_px < cfg.block_size + cfg.min_disparity + 1 || height_px < cfg.block_size;
    if too_small || width_px > MAX_SIDE_PX || height_px > MAX_SIDE_PX {
        return Err(MatchError::Size {
            width: width_px,
            height: height_px,
        });
    }
    Ok(())
}

/// Checks one buffer length.
pub(crate) fn check_len(
    buffer: &'static str,
    expected: usize,
    found: usize,
) -> Result<(), MatchError> {
    if expected == found {
        Ok(())
    } else {
        Err(MatchError::BufferSize {
            buffer,
            expected,
            found,
        })
    }
}

/// The fast matcher: every buffer is allocated in [`StereoMatcher::new`]; a frame allocates
/// nothing.
#[derive(Debug)]
pub struct StereoMatcher {
    cfg: MatcherConfig,
    pool: rayon::ThreadPool,
    work: kernel::Workspace,
    /// f32 result for [`StereoMatcher::compute_u16_into`]
    disp_scratch: Vec<f32>,
    speckle: speckle::SpeckleBuffers,
}

impl StereoMatcher {
    /// Validates `cfg` against the image size and allocates every buffer and the pool.
    pub fn new(cfg: MatcherConfig, width_px: u32, height_px: u32) -> Result<Self, MatchError> {
        Self::with_isa(cfg, width_px, height_px, kernel::Isa::detect())
    }

    /// As [`StereoMatcher::new`] with the kernel named `kernel` (one of
    /// [`StereoMatcher::available_kernels`]), for benches that compare the kernels in one
    /// run. An unknown name, or one this CPU cannot run, is refused with the names it can.
    pub fn with_kernel(
        cfg: MatcherConfig,
        width_px: u32,
        height_px: u32,
        kernel: &str,
    ) -> Result<Self, MatchError> {
        let available = kernel::Isa::available();
        let Some(&isa) = available.iter().find(|i| i.name() == kernel) else {
            return Err(MatchError::Kernel {
                name: kernel.to_string(),
                available: available.iter().map(|i| i.name()).collect(),
            });
        };
        Self::with_isa(cfg, width_px, height_px, isa)
    }

    /// The kernels this CPU runs, best first: some of "avx512", "avx2", "portable".
    pub fn available_kernels() -> Vec<&'static str> {
        kernel::Isa::available().iter().map(|i| i.name()).collect()
    }

    /// As [`StereoMatcher::new`] with the kernel of `isa` (one of [`kernel::Isa::available`]),
    /// so the tests check every kernel this CPU runs.
    fn with_isa(
        cfg: MatcherConfig,
        width_px: u32,
        height_px: u32,
        isa: kernel::Isa,
    ) -> Result<Self, MatchError> {
        check_setup(&cfg, width_px, height_px)?;
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(cfg.threads)
            .thread_name(|i| format!("stereo-match-{i}"))
            .build()
            .map_err(|e| MatchError::ThreadPool(e.to_string()))?;
        let threads = pool.current_num_threads();
        let work =
            kernel::Workspace::with_isa(&cfg, width_px as usize, height_px as usize, threads, isa);
        let n = width_px as usize * height_px as usize;
        Ok(Self {
            speckle: speckle::SpeckleBuffers::new(
                width_px as usize,
                height_px as usize,
                work.band_rows(),
            ),
            cfg,
            pool,
            work,
            disp_scratch: vec![f32::INFINITY; n],
        })
    }

    /// The configuration in use.
    pub fn config(&self) -> &MatcherConfig {
        &self.cfg
    }

    /// Image width, px.
    pub fn width_px(&self) -> u32 {
        self.work.width() as u32
    }

    /// Image height, px.
    pub fn height_px(&self) -> u32 {
        self.work.height() as u32
    }

    /// Which compiled kernel runs ("avx512", "avx2" or "portable").
    pub fn kernel_name(&self) -> &'static str {
        self.work.isa().name()
    }

    /// Matches one pair. `left_rgb` / `right_rgb`: RGB8 interleaved, `width * height * 3`
    /// bytes each; grey mode derives the luminance inside, into preallocated buffers.
    /// `out_disparity_px`: one f32 per pixel, +inf where there is no estimate (the
    /// Middlebury PFM convention). No allocation per call.
    pub fn compute_into(
        &mut self,
        left_rgb: &[u8],
        right_rgb: &[u8],
        out_disparity_px: &mut [f32],
    ) -> Result<MatchStats, MatchError> {
        let n = self.work.width() * self.work.height();
        check_len("left_rgb", n * 3, left_rgb.len())?;
        check_len("right_rgb", n * 3, right_rgb.len())?;
        check_len("out_disparity_px", n, out_disparity_px.len())?;
        let cfg = &self.cfg;
        let work = &mut self.work;
        let speckle = &mut self.speckle;
        let window = cfg.speckle_window_px as usize;
        let labelled = cfg.speckle
            && speckle.active(out_disparity_px.len(), window)
            && speckle.band_rows() == work.band_rows();
        let avx512 = work.isa() == kernel::Isa::Avx512;
        let valid_px = self.pool.install(|| {
            let labels = if labelled {
                Some(kernel::SpeckleLabels {
                    runs: speckle.label_buffers(),
                    avx512,
                    range_px: cfg.speckle_range_px,
                })
            } else {
                None
            };
            work.run(cfg, left_rgb, right_rgb, out_disparity_px, labels);
            let weak = cfg.speckle_weak(work.grad());
            let kept = if labelled {
                Some(speckle.merge_and_clear(out_disparity_px, window, cfg.speckle_range_px, weak))
            } else if cfg.speckle {
                speckle.filter(out_disparity_px, window, cfg.speckle_range_px, weak)
            } else {
                None
            };
            kept.unwrap_or_else(|| {
                out_disparity_px
                    .par_chunks(1 << 14)
                    .map(|c| c.iter().filter(|d| d.is_finite()).count())
                    .sum()
            })
        });
        Ok(MatchStats {
            valid_px,
            total_px: n,
        })
    }

    /// As [`StereoMatcher::compute_into`], encoded as u16 fixed point with [`FRACTION_BITS`]
    /// fractional bits (rounded to nearest) and [`INVALID_U16`] where there is no estimate.
    pub fn compute_u16_into(
        &mut self,
        left_rgb: &[u8],
        right_rgb: &[u8],
        out_q4: &mut [u16],
    ) -> Result<MatchStats, MatchError> {
        let n = self.work.width() * self.work.height();
        check_len("out_q4", n, out_q4.len())?;
        let mut disp = std::mem::take(&mut self.disp_scratch);
        let result = self.compute_into(left_rgb, right_rgb, &mut disp);
        if result.is_ok() {
            self.pool.install(|| {
                out_q4
                    .par_chunks_mut(1 << 14)
                    .zip(disp.par_chunks(1 << 14))
                    .for_each(|(o, d)| encode_q4(d, o));
            });
        }
        self.disp_scratch = disp;
        result
    }
}

/// Encodes f32 disparities as u16 fixed point (see [`StereoMatcher::compute_u16_into`]).
pub fn encode_q4(disp_px: &[f32], out_q4: &mut [u16]) {
    let scale = (1u32 << FRACTION_BITS) as f32;
    let top = f32::from(INVALID_U16 - 1);
    for (o, &d) in out_q4.iter_mut().zip(disp_px) {
        *o = if d.is_finite() && d >= 0.0 {
            // in range by the clamp, so the cast is exact
            (d * scale).round().min(top) as u16
        } else {
            INVALID_U16
        };
    }
}
