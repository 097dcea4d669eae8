//! Pseudo attention heatmaps from vessel labels (paper III-B, eqs. 1-2), used to train the
//! gaze-guided segmenter and to make reference attention in simulation.
//!
//! ```text
//! (X_m, Y_m) ~ N((X_l, Y_l), Sigma_c)      Sigma_c = diag(15, 15) px^2 at 256 x 256
//! (x_m, y_m) ~ N((X_m, Y_m), Sigma_m)      Sigma_m = diag(25, 25) px^2 at 256 x 256, N points
//! ```
//! The paper writes `Sigma` as covariance matrices, so 15 and 25 are **variances** (standard
//! deviations sqrt(15) = 3.87 px and sqrt(25) = 5 px). At another resolution the standard
//! deviations scale with the image side (variance with its square), so a map at 128 x 128 is the
//! 256 x 256 map shrunk. The N points are then rendered exactly like a raw gaze heatmap
//! ([`crate::heatmap`]): set to one, box kernel (30 px at 256), normalised to `[0, 1]`.
//! The paper does not state N; the default is 20.
//!
//! The training recipe's 10 % of all-zero maps is the dataset builder's choice, not drawn here.
//!
//! # Random draw order (for reimplementations)
//! With `rng` a `rand_chacha::ChaCha8Rng`, [`PseudoHeatmapGenerator::generate`] draws exactly
//! `2 + 2N` values of `rand_distr::StandardNormal` as `f64`, in this order:
//! `z_cx, z_cy, z_x0, z_y0, z_x1, z_y1, ...`, and forms
//! `X_m = X_l + s_c z_cx`, `Y_m = Y_l + s_c z_cy`, `x_i = X_m + s_m z_xi`, `y_i = Y_m + s_m z_yi`
//! in f64 (`s` the scaled standard deviations), then rounds each point to f32. Points falling
//! outside the image are dropped before rendering (the renderer would put the part of their
//! kernel that overlaps the image on the map, as it does for real gaze; the pseudo maps keep
//! the paper's points on the image, as the training code draws them) but still consume their
//! draws.
//! `tests/fixtures/pseudo_heatmap_seed7.json` holds one such draw with the resulting map's sum
//! and sample pixels, so a second implementation can check its renderer against the points.

use crate::error::{VisionError, check_params};
use crate::heatmap::{GazeHeatmapper, HeatmapParams, REFERENCE_SIDE_PX};
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;

pub use rand_chacha::ChaCha8Rng;
use russ_core::validate::{Problems, Validate, key};

/// The random stream of the reference draws: `ChaCha8Rng::seed_from_u64(seed)`.
pub fn seeded_rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

/// Largest number of points per pseudo heatmap accepted.
const MAX_POINTS: usize = 100_000;

/// Parameters of eqs. 1-2, defined at 256 x 256 (config section `vision.pseudo`).
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PseudoHeatmapParams {
    /// Number of sampled gaze points N. Default 20 (the paper does not state it).
    pub points: usize,
    /// Variance of the heatmap centroid around the label centre, per axis, px^2 at 256 x 256.
    /// Default 15 (the paper's `Sigma_c = diag(15, 15)`).
    pub centroid_variance_px2: f64,
    /// Variance of each point around the centroid, per axis, px^2 at 256 x 256. Default 25
    /// (the paper's `Sigma_m = diag(25, 25)`).
    pub point_variance_px2: f64,
}

impl Default for PseudoHeatmapParams {
    fn default() -> Self {
        Self {
            points: 20,
            centroid_variance_px2: 15.0,
            point_variance_px2: 25.0,
        }
    }
}

impl Validate for PseudoHeatmapParams {
    fn validate(&self, at: &str, problems: &mut Problems) {
        problems.range(key(at, "points"), self.points, 1, MAX_POINTS);
        problems.range(
            key(at, "centroid_variance_px2"),
            self.centroid_variance_px2,
            0.0,
            1e6,
        );
        problems.range(
            key(at, "point_variance_px2"),
            self.point_variance_px2,
            0.0,
            1e6,
        );
    }
}

/// What one pseudo heatmap was drawn from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PseudoSample {
    /// The sampled centroid `(X_m, Y_m)`, px of the heatmap.
    pub centroid_px: [f64; 2],
    /// How many of the N points fell on the image.
    pub points_inside: usize,
}

/// Draws pseudo attention heatmaps of one size; reuses its buffers.
#[derive(Debug, Clone)]
pub struct PseudoHeatmapGenerator {
    renderer: GazeHeatmapper,
    /// N, the number of points per map.
    point_count: usize,
    points: Vec<[f32; 2]>,
    /// The points that fell on the image, rendered.
    inside: Vec<[f32; 2]>,
    /// Standard deviations `[x, y]` of the centroid at this size, px.
    centroid_std_px: [f64; 2],
    /// Standard deviations `[x, y]` of the points at this size, px.
    point_std_px: [f64; 2],
}

impl PseudoHeatmapGenerator {
    /// A generator for maps of `heatmap` size with `params` (both validated here).
    pub fn new(heatmap: &HeatmapParams, params: &PseudoHeatmapParams) -> Result<Self, VisionError> {
        check_params(params, "pseudo")?;
        let renderer = GazeHeatmapper::new(heatmap)?;
        let scale = [
            heatmap.width_px as f64 / REFERENCE_SIDE_PX as f64,
            heatmap.height_px as f64 / REFERENCE_SIDE_PX as f64,
        ];
        let std = |variance: f64| [variance.sqrt() * scale[0], variance.sqrt() * scale[1]];
        Ok(Self {
            renderer,
            point_count: params.points,
            points: Vec::with_capacity(params.points),
            inside: Vec::with_capacity(params.points),
            centroid_std_px: std(params.centroid_variance_px2),
            point_std_px: std(params.point_variance_px2),
        })
    }

    /// Draws the centroid and the N points around the label centre `label_centre_px` (`[x, y]`,
    /// px of the heatmap) without rendering; returns the centroid. The points are then in
    /// [`points`](Self::points). See the module doc for the draw order.
    pub fn sample_points<R: Rng + ?Sized>(
        &mut self,
        rng: &mut R,
        label_centre_px: [f64; 2],
    ) -> [f64; 2] {
        let mut normal = || -> f64 { rng.sample(StandardNormal) };
        let centroid = [
            label_centre_px[0] + self.centroid_std_px[0] * normal(),
            label_centre_px[1] + self.centroid_std_px[1] * normal(),
        ];
        self.points.clear();
        for _ in 0..self.point_count {
            let x = centroid[0] + self.point_std_px[0] * normal();
            let y = centroid[1] + self.point_std_px[1] * normal();
            self.points.push([x as f32, y as f32]);
        }
        centroid
    }

    /// Draws one map around the label centre `label_centre_px` (`[x, y]`, px of the heatmap)
    /// into `out` (`height * width`): [`sample_points`](Self::sample_points), then rendered.
    pub fn generate<R: Rng + ?Sized>(
        &mut self,
        rng: &mut R,
        label_centre_px: [f64; 2],
        out: &mut [f32],
    ) -> Result<PseudoSample, VisionError> {
        let centroid_px = self.sample_points(rng, label_centre_px);
        let [w, h] = [self.renderer.width() as f32, self.renderer.height() as f32];
        self.inside.clear();
        self.inside.extend(
            self.points
                .iter()
                .filter(|&&[x, y]| (0.0..w).contains(&x) && (0.0..h).contains(&y)),
        );
        let points_inside = self.renderer.render(&self.inside, out)?;
        Ok(PseudoSample {
            centroid_px,
            points_inside,
        })
    }

    /// The N points of the last [`generate`](Self::generate), `[x, y]` px, in draw order.
    pub fn points(&self) -> &[[f32; 2]] {
        &self.points
    }
}
