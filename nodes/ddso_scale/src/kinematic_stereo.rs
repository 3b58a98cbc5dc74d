//! Kinematic stereo: a frame's depth scale from the robot's motion and two images, without
//! the tracker.
//!
//! DDSO compares the kinematic translation with the *tracked* one, so every bias of the
//! tracked translation against the depth's unit (a wrong relief, a partly failed track)
//! lands in the scale. Here the tracker is not used at all. The kinematics give the
//! camera's motion from frame t to an earlier frame j in metres, rotation and
//! translation. A pixel p of frame t with relative depth d, at scale c, is the point
//! c·d·ray(p); moved by that motion it lands at a pixel of frame j that depends on c
//! alone, along p's epipolar line. For each textured pixel the scale whose landing patch
//! in frame j best matches p's patch in frame t (zero-mean normalised cross-correlation,
//! so that the tip light's change in brightness between the frames does not matter) is
//! that pixel's c = Z/d.
//!
//! The frame's scale is defined as median metric depth / median relative depth. Where the
//! relative depth's relief is right every pixel has that c. Where it is off by a power
//! law (Z ∝ dˢ, a network on an unfamiliar style) the pixels' c grow or shrink with d,
//! and the frame's scale is exactly their c *at the median d*. So the scale is read there,
//! from a robust line through log c against log d, and not as the matched pixels' own
//! median: the pixels that match are the textured, well-resolved ones, which need not
//! lie at the frame's median depth. Nor do they sample the image evenly, and the
//! network's error also varies across the image, so the shipped reading
//! ([`ScaleModel::Quadratic`], [`scale_over_frame`]) fits log c in log d *and* the
//! pixel's place, and reads the scale over every pixel of the frame (ADR 0022).
//!
//! This is plane-sweep stereo with the kinematics as the baseline. What it cannot
//! escape: an error of the kinematic translation along the parallax enters the scale in
//! proportion (zero-mean jitter to first order only, so a median over frames averages
//! it), and the time offset must be known (DDSO's offset search gives it). Measured
//! against DDSO in ADR 0016; the node runs it through [`crate::stereo_chain`]
//! (`scale_source: kinematic_stereo`, ADR 0017).

use metriscope_camera::Camera;
use nalgebra::{Isometry3, Point3, Vector3};

use crate::DdsoError;

/// A frame prepared for matching: grey levels and the specular highlights to leave out.
#[derive(Debug, Clone)]
pub struct StereoImage {
    width: usize,
    height: usize,
    grey: Vec<f32>,
    glare: Vec<bool>,
}

impl StereoImage {
    /// From an RGB8 image (row-major, 3 bytes a pixel). A pixel is glare when any channel
    /// is at or above `highlight_threshold`, and so is every pixel within `dilation` of it
    /// (a highlight's rim is saturated too, and it moves with the light, not the tissue).
    pub fn from_rgb8(
        rgb: &[u8],
        width: usize,
        height: usize,
        highlight_threshold: u16,
        dilation: usize,
    ) -> Result<Self, DdsoError> {
        if width < 8 || height < 8 || rgb.len() != width * height * 3 {
            return Err(DdsoError::Config(format!(
                "kinematic stereo: an RGB8 image of {width}×{height} needs {} bytes, got {}",
                width * height * 3,
                rgb.len()
            )));
        }
        let mut grey = Vec::with_capacity(width * height);
        let mut bright = vec![false; width * height];
        for (i, px) in rgb.chunks_exact(3).enumerate() {
            grey.push(
                0.299 * f32::from(px[0]) + 0.587 * f32::from(px[1]) + 0.114 * f32::from(px[2]),
            );
            bright[i] = px.iter().any(|&c| u16::from(c) >= highlight_threshold);
        }
        let mut glare = bright.clone();
        if dilation > 0 {
            for v in 0..height {
                for u in 0..width {
                    if !bright[v * width + u] {
                        continue;
                    }
                    for y in v.saturating_sub(dilation)..(v + dilation + 1).min(height) {
                        for x in u.saturating_sub(dilation)..(u + dilation + 1).min(width) {
                            glare[y * width + x] = true;
                        }
                    }
                }
            }
        }
        Ok(Self {
            width,
            height,
            grey,
            glare,
        })
    }

    pub fn width(&self) -> usize {
        self.width
    }

    pub fn height(&self) -> usize {
        self.height
    }

    /// Bilinear grey level at (x, y); the caller keeps (x, y) inside [0, w − 1) × [0, h − 1).
    #[inline]
    fn sample(&self, x: f64, y: f64) -> f32 {
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = ((x - x0) as f32, (y - y0) as f32);
        let i = y0 as usize * self.width + x0 as usize;
        let g = &self.grey;
        let top = g[i] + fx * (g[i + 1] - g[i]);
        let bottom = g[i + self.width] + fx * (g[i + self.width + 1] - g[i + self.width]);
        top + fy * (bottom - top)
    }
}

/// Kinematic stereo settings. The defaults were set on frames of tuning scene 71 (patch
/// size and correlation floor, with true motion and true depth) and are the ones ADR 0016
/// measured.
#[derive(Debug, Clone, PartialEq)]
pub struct StereoConfig {
    /// Every `stride`-th pixel in each direction is matched.
    pub stride: usize,
    /// The patch is (2r + 1)² pixels.
    pub patch_radius: usize,
    /// Least standard deviation of the patch's grey levels (0–255): flat patches match
    /// anywhere.
    pub min_texture: f64,
    /// Least correlation of the best match.
    pub min_zncc: f64,
    /// The best match must beat every hypothesis landing more than `guard_px` from it
    /// by this much (repeated texture matches in several places).
    pub min_margin: f64,
    pub guard_px: f64,
    /// The search: scales spaced by this ratio, over a factor `search_range` either side
    /// of the coarse estimate.
    pub step: f64,
    pub search_range: f64,
    /// The coarse pass, without a prior: the frame's median depth anywhere in this range
    /// (m), scales spaced by `coarse_step`, every `coarse_stride`-th pixel.
    pub depth_range_m: (f64, f64),
    pub coarse_step: f64,
    pub coarse_stride: usize,
    /// A pixel is used only where the scale is well constrained: its landing pixel moves
    /// at least this far (px) between 0.9 and 1.1 × its scale.
    pub min_parallax_px: f64,
    /// Least matched pixels for a frame's scale.
    pub min_pixels: usize,
    /// How the frame's scale is read from the matched pixels' scales ([`ScaleModel`]).
    pub scale_model: ScaleModel,
    /// [`scale_over_frame`]'s ridge on the image-position terms, per pixel (log units²
    /// per unit of position, the image spanning −1…1).
    pub position_ridge: f64,
}

/// The model of a pixel's scale c (metric / relative depth) that the matched pixels are
/// fitted with before the frame's scale, median metric / median relative depth, is read
/// from it ([`scale_over_frame`]). The network's relative depth is not the metric depth
/// times one number: its error varies with depth (a relief too flat or too steep) and
/// over the image (a wall's tilt misjudged), and the matched pixels, the textured ones,
/// do not sample the frame evenly, so their own median scale is not the frame's.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ScaleModel {
    /// log c linear in log relative depth: a power-law relief ([`scale_at_median`]).
    Line,
    /// ... plus linear in the image position x, y.
    Plane,
    /// ... plus x², xy and y².
    Quadratic,
}

impl ScaleModel {
    /// The model's terms: 1, log(d/m), x, y, x², xy, y², the first this many.
    fn terms(self) -> usize {
        match self {
            Self::Line => 2,
            Self::Plane => 4,
            Self::Quadratic => 7,
        }
    }
}

impl std::str::FromStr for ScaleModel {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "line" => Ok(Self::Line),
            "plane" => Ok(Self::Plane),
            "quadratic" => Ok(Self::Quadratic),
            other => Err(format!(
                "stereo_scale_model must be line, plane or quadratic, not {other:?}"
            )),
        }
    }
}

impl Default for StereoConfig {
    fn default() -> Self {
        Self {
            stride: 6,
            patch_radius: 5,
            min_texture: 2.0,
            min_zncc: 0.8,
            min_margin: 0.05,
            guard_px: 3.0,
            step: 1.01,
            search_range: 1.6,
            depth_range_m: (0.005, 0.5),
            coarse_step: 1.05,
            coarse_stride: 12,
            min_parallax_px: 2.0,
            min_pixels: 100,
            scale_model: ScaleModel::Quadratic,
            position_ridge: 0.01,
        }
    }
}

/// One frame's kinematic stereo scale.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StereoScale {
    /// The frame's scale, median metric depth / median relative depth, read from the
    /// matched pixels through `scale_model` ([`scale_over_frame`]; for the line, the
    /// line's level at the median relative depth, [`scale_at_median`]).
    pub scale: f64,
    /// The median over the matched pixels of their scale.
    pub median_ratio: f64,
    /// The line's slope: 0 where the relative depth's relief is right (every pixel has
    /// the same scale), 1 − s for a relief at log-log slope s.
    pub relief_slope: f64,
    /// Matched pixels.
    pub pixels: usize,
    /// Their scales' spread: (75th − 25th percentile) / median.
    pub spread: f64,
}

/// Why one pixel found no scale.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum PixelMiss {
    /// Its patch holds a specular highlight.
    Glare,
    /// Its patch is too flat (`min_texture`).
    Flat,
    /// No scale of the search lands its patch inside the reference image.
    OutOfView,
    /// The best match is below `min_zncc`.
    Weak,
    /// The best match is the search's first or last scale (the answer may lie beyond).
    AtSearchEdge,
    /// Another match elsewhere on the epipolar line is as good (`min_margin`).
    Ambiguous,
    /// The scale moves the landing pixel too little to be read (`min_parallax_px`).
    NoParallax,
}

/// What became of the pixels one sweep tried, by the first test each failed: where a
/// frame's stereo fails, which of the matching's tests left it too few pixels.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PixelTally {
    pub matched: usize,
    /// No valid relative depth.
    pub no_depth: usize,
    pub glare: usize,
    /// Below `min_texture`.
    pub flat: usize,
    /// No scale of the search lands the patch inside the reference image.
    pub out_of_view: usize,
    /// Best match below `min_zncc`.
    pub weak: usize,
    /// Best match at the first or last scale searched.
    pub at_search_edge: usize,
    /// A rival match elsewhere on the epipolar line (`min_margin`).
    pub ambiguous: usize,
    /// Too little parallax (`min_parallax_px`).
    pub no_parallax: usize,
}

impl PixelTally {
    fn count(&mut self, miss: PixelMiss) {
        *match miss {
            PixelMiss::Glare => &mut self.glare,
            PixelMiss::Flat => &mut self.flat,
            PixelMiss::OutOfView => &mut self.out_of_view,
            PixelMiss::Weak => &mut self.weak,
            PixelMiss::AtSearchEdge => &mut self.at_search_edge,
            PixelMiss::Ambiguous => &mut self.ambiguous,
            PixelMiss::NoParallax => &mut self.no_parallax,
        } += 1;
    }

    /// Every pixel tried.
    pub fn tried(&self) -> usize {
        self.matched
            + self.no_depth
            + self.glare
            + self.flat
            + self.out_of_view
            + self.weak
            + self.at_search_edge
            + self.ambiguous
            + self.no_parallax
    }

    /// The two tallies added (over frames).
    pub fn add(&mut self, other: &Self) {
        self.matched += other.matched;
        self.no_depth += other.no_depth;
        self.glare += other.glare;
        self.flat += other.flat;
        self.out_of_view += other.out_of_view;
        self.weak += other.weak;
        self.at_search_edge += other.at_search_edge;
        self.ambiguous += other.ambiguous;
        self.no_parallax += other.no_parallax;
    }
}

/// Why a frame's kinematic stereo gave no scale.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MatchMiss {
    /// The relative depth has no valid pixel.
    NoDepth,
    /// The coarse pass (no prior) matched fewer than 10 pixels; its tally.
    Coarse(PixelTally),
    /// The search matched fewer than `min_pixels`; its tally.
    TooFewPixels(PixelTally),
}

/// One frame pair to sweep.
struct Sweep<'a> {
    cam: &'a Camera,
    target: &'a StereoImage,
    depth: &'a [f32],
    reference: &'a StereoImage,
    /// Frame t's optical frame → frame j's.
    motion: &'a Isometry3<f64>,
    cfg: &'a StereoConfig,
}

/// Buffers reused from pixel to pixel.
#[derive(Default)]
struct Scratch {
    scores: Vec<f64>,
    patch: Vec<f32>,
}

impl Sweep<'_> {
    /// One pixel's match: its scale (refined between grid steps).
    fn match_pixel(
        &self,
        (u, v): (usize, usize),
        d: f64,
        grid: &[f64],
        scratch: &mut Scratch,
    ) -> Result<f64, PixelMiss> {
        let Self {
            cam,
            target,
            reference,
            motion,
            cfg,
            ..
        } = *self;
        let Scratch { scores, patch } = scratch;
        let r = cfg.patch_radius as isize;
        let w = target.width;
        patch.clear();
        for dy in -r..=r {
            for dx in -r..=r {
                let i = (v as isize + dy) as usize * w + (u as isize + dx) as usize;
                if target.glare[i] {
                    return Err(PixelMiss::Glare);
                }
                patch.push(target.grey[i]);
            }
        }
        let n = patch.len() as f32;
        let mean = patch.iter().sum::<f32>() / n;
        let mut norm = 0.0f32;
        for p in patch.iter_mut() {
            *p -= mean;
            norm += *p * *p;
        }
        if f64::from((norm / n).sqrt()) < cfg.min_texture {
            return Err(PixelMiss::Flat);
        }
        let norm = norm.sqrt();
        // The point at scale c lands at c·a + t in frame j.
        let a: Vector3<f64> = motion.rotation * cam.unproject(u as f64, v as f64, d).coords;
        let t = motion.translation.vector;
        let land = |c: f64| cam.project(&Point3::from(a * c + t));
        let (wmax, hmax) = (
            (reference.width - 1) as f64 - r as f64,
            (reference.height - 1) as f64 - r as f64,
        );
        scores.clear();
        for &c in grid {
            let score = match land(c) {
                Some((x, y)) if x >= r as f64 && y >= r as f64 && x < wmax && y < hmax => {
                    let (mut s, mut ss, mut sp) = (0.0f32, 0.0f32, 0.0f32);
                    let mut k = 0;
                    for dy in -r..=r {
                        for dx in -r..=r {
                            let g = reference.sample(x + dx as f64, y + dy as f64);
                            s += g;
                            ss += g * g;
                            sp += g * patch[k];
                            k += 1;
                        }
                    }
                    // Σ p̂·(g − ḡ) = Σ p̂·g, the patch being zero-mean.
                    let var = ss - s * s / n;
                    if var <= 1e-6 {
                        -1.0
                    } else {
                        f64::from(sp / (norm * var.sqrt()))
                    }
                }
                _ => -1.0,
            };
            scores.push(score);
        }
        let (best, &top) = scores
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .ok_or(PixelMiss::OutOfView)?;
        // −1 is what a scale whose patch leaves the reference image (or lands on a flat
        // one) scores; every scale scoring it is no overlap, not a weak match.
        if top <= -1.0 {
            return Err(PixelMiss::OutOfView);
        }
        if top < cfg.min_zncc {
            return Err(PixelMiss::Weak);
        }
        // Parallax before the search's edge: a pixel whose landing does not move with
        // the scale scores alike at every scale, and its best is then any of them.
        let c = grid[best];
        let (p0, p1) = (
            land(c / 1.1).ok_or(PixelMiss::OutOfView)?,
            land(c * 1.1).ok_or(PixelMiss::OutOfView)?,
        );
        if ((p1.0 - p0.0).powi(2) + (p1.1 - p0.1).powi(2)).sqrt() < cfg.min_parallax_px {
            return Err(PixelMiss::NoParallax);
        }
        if best == 0 || best + 1 == grid.len() {
            return Err(PixelMiss::AtSearchEdge);
        }
        let at = land(grid[best]).ok_or(PixelMiss::OutOfView)?;
        let rival = grid
            .iter()
            .zip(scores.iter())
            .filter(|(c, _)| {
                land(**c).is_none_or(|p| (p.0 - at.0).hypot(p.1 - at.1) > cfg.guard_px)
            })
            .map(|(_, s)| *s)
            .fold(-1.0f64, f64::max);
        if top - rival < cfg.min_margin {
            return Err(PixelMiss::Ambiguous);
        }
        // A parabola through the three scores about the best, in log scale.
        let (sm, sp) = (scores[best - 1], scores[best + 1]);
        let curvature = sm - 2.0 * top + sp;
        let shift = if curvature < 0.0 {
            (0.5 * (sm - sp) / curvature).clamp(-0.5, 0.5)
        } else {
            0.0
        };
        Ok(c * (grid[best + 1] / c).powf(shift))
    }

    /// The matched pixels on a grid of pixels and scales, and what became of every pixel
    /// tried.
    fn run(&self, grid: &[f64], stride: usize) -> (Vec<PixelMatch>, PixelTally) {
        let r = self.cfg.patch_radius;
        let (w, h) = (self.target.width, self.target.height);
        let mut scratch = Scratch::default();
        let mut out = Vec::new();
        let mut tally = PixelTally::default();
        for v in (r..h - r).step_by(stride.max(1)) {
            for u in (r..w - r).step_by(stride.max(1)) {
                let d = f64::from(self.depth[v * w + u]);
                if !(d.is_finite() && d > 0.0) {
                    tally.no_depth += 1;
                    continue;
                }
                match self.match_pixel((u, v), d, grid, &mut scratch) {
                    Ok(scale) => out.push(PixelMatch {
                        u,
                        v,
                        relative_depth: d,
                        scale,
                    }),
                    Err(miss) => tally.count(miss),
                }
            }
        }
        tally.matched = out.len();
        (out, tally)
    }
}

/// The scales `lo · step^k` up to `hi`.
fn log_grid(lo: f64, hi: f64, step: f64) -> Vec<f64> {
    let n = ((hi / lo).ln() / step.ln()).ceil().max(1.0) as usize;
    (0..=n).map(|k| lo * step.powi(k as i32)).collect()
}

fn quantile(sorted: &[f64], q: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

/// One matched pixel of frame t: where it is, its relative depth, and the scale at which
/// its patch matches the reference frame (metric depth = scale × relative depth there).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PixelMatch {
    pub u: usize,
    pub v: usize,
    pub relative_depth: f64,
    pub scale: f64,
}

/// The scale of frame t's relative `depth` (its own unit) from the kinematic motion
/// `t_to_j` (metres; a point in frame t's optical frame → the same point in frame j's)
/// and the two images. `prior`, a scale near the answer, skips the coarse pass. None
/// where too few pixels match (a still scope, a textureless or blurred frame).
pub fn frame_scale(
    cam: &Camera,
    target: &StereoImage,
    depth: &[f32],
    reference: &StereoImage,
    t_to_j: &Isometry3<f64>,
    prior: Option<f64>,
    cfg: &StereoConfig,
) -> Result<Option<StereoScale>, DdsoError> {
    Ok(frame_scale_or_miss(cam, target, depth, reference, t_to_j, prior, cfg)?.ok())
}

/// [`frame_scale`], and where it gives none, why ([`MatchMiss`]).
pub fn frame_scale_or_miss(
    cam: &Camera,
    target: &StereoImage,
    depth: &[f32],
    reference: &StereoImage,
    t_to_j: &Isometry3<f64>,
    prior: Option<f64>,
    cfg: &StereoConfig,
) -> Result<Result<StereoScale, MatchMiss>, DdsoError> {
    let (matched, m) =
        match frame_matches_or_miss(cam, target, depth, reference, t_to_j, prior, cfg)? {
            Ok(f) => (f.matched, f.median_depth),
            Err(miss) => return Ok(Err(miss)),
        };
    let w = cam.width as usize;
    let mut scales: Vec<f64> = matched.iter().map(|x| x.scale).collect();
    scales.sort_by(f64::total_cmp);
    let median = quantile(&scales, 0.5);
    let (at_median, slope) = scale_at_median(
        &matched
            .iter()
            .map(|x| (x.relative_depth, x.scale))
            .collect::<Vec<_>>(),
        m,
    );
    // The other models need three matches a term (21 at most; `min_pixels` is 100), and
    // their normal equations are regular by the ridge: the line is only a guard.
    let scale = match cfg.scale_model {
        ScaleModel::Line => at_median,
        model => {
            scale_over_frame(&matched, depth, w, model, cfg.position_ridge).unwrap_or(at_median)
        }
    };
    Ok(Ok(StereoScale {
        scale,
        median_ratio: median,
        relief_slope: slope,
        pixels: scales.len(),
        spread: (quantile(&scales, 0.75) - quantile(&scales, 0.25)) / median,
    }))
}

/// [`frame_scale`]'s matched pixels (at least `cfg.min_pixels`, else None) and the
/// depth's median, for diagnostics: what each pixel read, where.
pub fn frame_matches(
    cam: &Camera,
    target: &StereoImage,
    depth: &[f32],
    reference: &StereoImage,
    t_to_j: &Isometry3<f64>,
    prior: Option<f64>,
    cfg: &StereoConfig,
) -> Result<Option<(Vec<PixelMatch>, f64)>, DdsoError> {
    Ok(
        frame_matches_or_miss(cam, target, depth, reference, t_to_j, prior, cfg)?
            .ok()
            .map(|f| (f.matched, f.median_depth)),
    )
}

/// A frame's matched pixels ([`frame_matches_or_miss`]).
#[derive(Debug, Clone, PartialEq)]
pub struct FrameMatches {
    pub matched: Vec<PixelMatch>,
    /// The relative depth's median over the frame.
    pub median_depth: f64,
    /// What became of every pixel the search tried.
    pub tally: PixelTally,
}

/// [`frame_matches`] with the search's [`PixelTally`], and where too few pixels match,
/// why ([`MatchMiss`]).
pub fn frame_matches_or_miss(
    cam: &Camera,
    target: &StereoImage,
    depth: &[f32],
    reference: &StereoImage,
    t_to_j: &Isometry3<f64>,
    prior: Option<f64>,
    cfg: &StereoConfig,
) -> Result<Result<FrameMatches, MatchMiss>, DdsoError> {
    let (w, h) = (cam.width as usize, cam.height as usize);
    for (what, img) in [("image", target), ("reference image", reference)] {
        if img.width != w || img.height != h {
            return Err(DdsoError::Config(format!(
                "kinematic stereo: the {what} is {}×{}, the camera {w}×{h}",
                img.width, img.height
            )));
        }
    }
    if depth.len() != w * h {
        return Err(DdsoError::Config(format!(
            "kinematic stereo: the depth has {} pixels, the camera {w}×{h}",
            depth.len()
        )));
    }
    if !(cfg.step > 1.0 && cfg.coarse_step > 1.0 && cfg.search_range > 1.0) {
        return Err(DdsoError::Config(
            "kinematic stereo: step, coarse_step and search_range must be above 1".into(),
        ));
    }
    if !(cfg.position_ridge.is_finite() && cfg.position_ridge >= 0.0) {
        return Err(DdsoError::Config(format!(
            "kinematic stereo: position_ridge must be at least 0, not {}",
            cfg.position_ridge
        )));
    }
    if cfg.stride == 0 || cfg.coarse_stride == 0 || 2 * cfg.patch_radius + 2 > w.min(h) {
        return Err(DdsoError::Config(format!(
            "kinematic stereo: strides must be at least 1 and a patch of radius {} must fit \
             a {w}×{h} image",
            cfg.patch_radius
        )));
    }
    let sweep = Sweep {
        cam,
        target,
        depth,
        reference,
        motion: t_to_j,
        cfg,
    };
    let Some(m) = crate::median_depth(depth) else {
        return Ok(Err(MatchMiss::NoDepth));
    };
    let centre = match prior {
        Some(c) if c.is_finite() && c > 0.0 => c,
        _ => {
            let (lo, hi) = cfg.depth_range_m;
            let grid = log_grid(lo / m, hi / m, cfg.coarse_step);
            let (coarse, tally) = sweep.run(&grid, cfg.coarse_stride);
            let mut coarse: Vec<f64> = coarse.into_iter().map(|x| x.scale).collect();
            if coarse.len() < 10 {
                return Ok(Err(MatchMiss::Coarse(tally)));
            }
            coarse.sort_by(f64::total_cmp);
            quantile(&coarse, 0.5)
        }
    };
    let grid = log_grid(
        centre / cfg.search_range,
        centre * cfg.search_range,
        cfg.step,
    );
    let (matched, tally) = sweep.run(&grid, cfg.stride);
    if matched.len() < cfg.min_pixels {
        return Ok(Err(MatchMiss::TooFewPixels(tally)));
    }
    Ok(Ok(FrameMatches {
        matched,
        median_depth: m,
        tally,
    }))
}

/// Ridge on the slope of [`scale_at_median`]'s line, in (log units)² per pixel: it halves the
/// slope only where the matched pixels' log relative depths spread by 0.1 % or less (a
/// slope the depths cannot determine then falls to 0, and the line's level is their mean
/// scale). Not more: the matched pixels may cover a narrow band of depths (the texture
/// resolves less further away), and a slope shrunk there misplaces the level at the
/// median.
const SLOPE_RIDGE: f64 = 1e-6;

/// The scale at relative depth `m`, and the slope: the line log c = α + β·log(d / m)
/// through the matched pixels (d, c), fitted by least squares twice, the second time
/// without the pixels whose residual is beyond 3 robust σ of the first (false matches).
/// Why at the median: the frame's scale is defined as median metric depth / median
/// relative depth, and for a relief that is off by a power law (metric ∝ dˢ) that is
/// exactly the pixels' scale at the median relative depth, wherever the matched
/// (textured) pixels happen to lie; their own median scale is not, when they lie nearer
/// or further than the frame's median. NaN for no pixels.
pub fn scale_at_median(matched: &[(f64, f64)], m: f64) -> (f64, f64) {
    let pts: Vec<(f64, f64)> = matched
        .iter()
        .map(|&(d, c)| ((d / m).ln(), c.ln()))
        .collect();
    let fit = |keep: &dyn Fn(&(f64, f64)) -> bool| -> (f64, f64) {
        let kept: Vec<&(f64, f64)> = pts.iter().filter(|p| keep(p)).collect();
        let n = kept.len() as f64;
        let (mx, my) = (
            kept.iter().map(|p| p.0).sum::<f64>() / n,
            kept.iter().map(|p| p.1).sum::<f64>() / n,
        );
        let sxy: f64 = kept.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
        let sxx: f64 = kept.iter().map(|p| (p.0 - mx).powi(2)).sum();
        let beta = sxy / (sxx + SLOPE_RIDGE * n);
        (my - beta * mx, beta)
    };
    let (a, b) = fit(&|_| true);
    let mut res: Vec<f64> = pts.iter().map(|p| (p.1 - a - b * p.0).abs()).collect();
    res.sort_by(f64::total_cmp);
    let limit = 3.0 * 1.4826 * quantile(&res, 0.5);
    let (a, b) = fit(&|p| (p.1 - a - b * p.0).abs() <= limit);
    (a.exp(), b)
}

/// The frame's scale, median metric depth / median relative depth, from the matched
/// pixels through `model`: log c = θ·basis(p) with basis 1, log(d/m), x, y, x², xy, y²
/// (the first `model.terms()`; x, y the pixel's place, −1…1 across the image; m the
/// median relative depth), fitted by least squares twice, the second time without the
/// pixels beyond 3 robust σ of the first (false matches). The position terms carry a
/// ridge of `position_ridge` per pixel, so that matches bunched in one part of the image
/// do not extrapolate a steep tilt to the rest; the slope carries the line's. Then
/// every other pixel of the frame (both ways) gets its metric depth exp(θ·basis)·d, and
/// the scale is their median over the median d. For [`ScaleModel::Line`] that is the
/// line's level at the median, as [`scale_at_median`] reads it (up to the medians being
/// taken over every other pixel), which is why [`frame_scale`] calls that one for the
/// line. None for an empty `depth` or too few matches to fit (three per term).
///
/// Why over the image: the network's relative depth errs differently in different parts
/// of a view (a wall's tilt, one fold's depth), and the pixels that match, the textured
/// ones, bunch where the texture is. On the 34 tuning scenes, reading the pixels' *true*
/// scales through the line left the scene's stereo frames 2.35 % rms off the frame's true
/// scale; through the quadratic 0.96 % (ADR 0022).
pub fn scale_over_frame(
    matched: &[PixelMatch],
    depth: &[f32],
    width: usize,
    model: ScaleModel,
    position_ridge: f64,
) -> Option<f64> {
    use nalgebra::{SMatrix, SVector};
    const MAX: usize = 7;
    if width == 0 || !depth.len().is_multiple_of(width) {
        return None;
    }
    let height = depth.len() / width;
    let terms = model.terms();
    let valid: Vec<(usize, usize, f64)> = (0..height)
        .step_by(2)
        .flat_map(|v| (0..width).step_by(2).map(move |u| (u, v)))
        .filter_map(|(u, v)| {
            let d = f64::from(depth[v * width + u]);
            (d.is_finite() && d > 0.0).then_some((u, v, d))
        })
        .collect();
    if valid.is_empty() {
        return None;
    }
    let median_of = |mut v: Vec<f64>| {
        let mid = v.len() / 2;
        *v.select_nth_unstable_by(mid, f64::total_cmp).1
    };
    let m = median_of(valid.iter().map(|p| p.2).collect());
    let (half_w, half_h) = (width as f64 / 2.0, height as f64 / 2.0);
    let basis = |u: usize, v: usize, d: f64| -> SVector<f64, MAX> {
        let x = (u as f64 - half_w) / half_w;
        let y = (v as f64 - half_h) / half_h;
        let all = SVector::<f64, MAX>::from([1.0, (d / m).ln(), x, y, x * x, x * y, y * y]);
        // Terms beyond the model's are zero; their ridge keeps the system regular.
        SVector::from_fn(|k, _| if k < terms { all[k] } else { 0.0 })
    };
    // A matched pixel's basis and log scale.
    type Row = (SVector<f64, MAX>, f64);
    let pts: Vec<Row> = matched
        .iter()
        .filter(|p| p.scale.is_finite() && p.scale > 0.0 && p.relative_depth > 0.0)
        .map(|p| (basis(p.u, p.v, p.relative_depth), p.scale.ln()))
        .collect();
    if pts.len() < 3 * terms {
        return None;
    }
    let fit = |keep: &dyn Fn(&Row) -> bool| {
        let mut a = SMatrix::<f64, MAX, MAX>::zeros();
        let mut b = SVector::<f64, MAX>::zeros();
        let mut n = 0.0;
        for (z, y) in pts.iter().filter(|p| keep(p)) {
            a += z * z.transpose();
            b += z * *y;
            n += 1.0;
        }
        a[(1, 1)] += SLOPE_RIDGE * n;
        for k in 2..MAX {
            a[(k, k)] += if k < terms { position_ridge * n } else { 1.0 };
        }
        a.cholesky().map(|c| c.solve(&b))
    };
    let theta = fit(&|_| true)?;
    let residual = |p: &Row| (p.1 - theta.dot(&p.0)).abs();
    let limit = 3.0 * 1.4826 * median_of(pts.iter().map(residual).collect());
    let theta = fit(&|p| residual(p) <= limit)?;
    let metric: Vec<f64> = valid
        .iter()
        .map(|&(u, v, d)| theta.dot(&basis(u, v, d)).exp() * d)
        .collect();
    Some(median_of(metric) / m).filter(|s| s.is_finite() && *s > 0.0)
}
