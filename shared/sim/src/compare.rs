//! Realism check: simulated frames beside real B-mode images, with speckle statistics.
//!
//! All statistics are computed on the displayed 8-bit images after resizing to the panel size
//! (256 x 256; real images first lose their black letterbox margins, [`crop_letterbox`]), because the real images exist only log-compressed. So "SNR" here is the
//! mean/std of displayed intensity in homogeneous patches (for raw Rayleigh envelopes it would
//! be 1.91; log compression raises it), and the grain size is in panel pixels.
//!
//! Homogeneous patches are chosen automatically: 16 x 16 windows on a grid, excluding dark ones
//! (mean below 20: lumen, shadow, background), ranked by how much their four 8 x 8 quadrant
//! means differ (a gradient measure); the most uniform quarter is used.

use std::path::{Path, PathBuf};

use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};

use crate::error::SimError;
use crate::image::{GrayImage, read_png_gray, resize_bilinear, write_png_rgb};
use crate::phantom::{Phantom, PhantomParams};
use crate::probe::ProbeParams;
use crate::render::{FrameTruth, RenderParams, RenderScratch, render};
use crate::sweep::{Sweep, SweepParams};

/// Side of the square panel tiles and of the images the statistics are computed on, pixels.
pub const PANEL_SIZE: usize = 256;
/// Histogram bins over 0..=255 (8 grey levels each).
pub const HISTOGRAM_BINS: usize = 32;
const PATCH: usize = 16;

/// What to render and how many real images to take.
#[derive(Debug, Clone, Default)]
pub struct CompareOptions {
    /// Number of simulated frames and of real images in the panel.
    pub frames: usize,
    pub phantom: PhantomParams,
    pub probe: ProbeParams,
    pub render: RenderParams,
    /// The sweep the simulated frames are taken from (evenly spaced in time).
    pub sweep: SweepParams,
}

/// Speckle and intensity statistics of one set of images.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct SpeckleStats {
    /// Number of images.
    pub images: usize,
    /// Mean displayed intensity, grey levels.
    pub mean_intensity: f64,
    /// Standard deviation of the displayed intensity over all pixels, grey levels.
    pub std_intensity: f64,
    /// Fraction of pixels per bin of 8 grey levels.
    pub histogram: Vec<f64>,
    /// Number of homogeneous patches used.
    pub patches: usize,
    /// Mean of mean/std over the homogeneous patches, 1.
    pub patch_snr: f64,
    /// Mean intensity of the homogeneous patches, grey levels.
    pub patch_mean: f64,
    /// Speckle grain: autocorrelation FWHM in the patches, panel pixels, lateral.
    pub grain_lateral_px: f64,
    /// Speckle grain: autocorrelation FWHM in the patches, panel pixels, axial.
    pub grain_axial_px: f64,
}

/// Result of [`compare`]; also written as `compare.json`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct CompareReport {
    pub simulated: SpeckleStats,
    pub real: SpeckleStats,
    /// The real images used.
    pub real_files: Vec<PathBuf>,
    pub panel_png: PathBuf,
    pub report_json: PathBuf,
}

/// Renders `options.frames` frames along the sweep, loads as many real PNGs from `real_dir`
/// (evenly spread over the sorted file list), writes `compare.png` (simulated row above the
/// real row) and `compare.json` into `out_dir`, and returns the statistics (the caller plots
/// their histograms).
pub fn compare(
    real_dir: &Path,
    out_dir: &Path,
    options: &CompareOptions,
) -> Result<CompareReport, SimError> {
    let frames = options.frames.max(1);
    let phantom = Phantom::new(&options.phantom)?;
    let sweep = Sweep::new(&options.sweep, &phantom)?;
    let mut scratch = RenderScratch::new(&options.probe, &options.render)?;
    let mut truth = FrameTruth::new(&options.probe);
    let mut frame = vec![0u8; options.probe.width_px * options.probe.height_px];
    let mut simulated = Vec::with_capacity(frames);
    for k in 0..frames {
        let t = sweep.duration_s() * (k as f64 + 0.5) / frames as f64;
        let pose: Isometry3<f64> = sweep.pose_at(&phantom, t);
        render(&phantom, &pose, &mut frame, &mut truth, &mut scratch)?;
        let image = GrayImage {
            width: options.probe.width_px,
            height: options.probe.height_px,
            pixels: frame.clone(),
        };
        simulated.push(resize_bilinear(&image, PANEL_SIZE, PANEL_SIZE)?);
    }

    let real_files = pick_pngs(real_dir, frames)?;
    let real = real_files
        .iter()
        .map(|p| {
            read_png_gray(p)
                .and_then(|im| resize_bilinear(&crop_letterbox(&im), PANEL_SIZE, PANEL_SIZE))
        })
        .collect::<Result<Vec<_>, _>>()?;

    let sim_stats = speckle_stats(&simulated);
    let real_stats = speckle_stats(&real);
    std::fs::create_dir_all(out_dir).map_err(|e| SimError::io(out_dir, e))?;
    let panel_png = out_dir.join("compare.png");
    write_tiles(&panel_png, &simulated, &real)?;
    let report_json = out_dir.join("compare.json");
    let report = CompareReport {
        simulated: sim_stats,
        real: real_stats,
        real_files,
        panel_png,
        report_json: report_json.clone(),
    };
    let text = serde_json::to_string_pretty(&report).map_err(|source| SimError::Json {
        path: report_json.clone(),
        source,
    })?;
    std::fs::write(&report_json, text).map_err(|e| SimError::io(&report_json, e))?;
    Ok(report)
}

/// Largest grey level still counted as the scanner's letterbox (the black display margin
/// around the ultrasound sector, not tissue).
const LETTERBOX_MAX: u8 = 2;

/// `image` without the border rows and columns that are letterbox (every pixel at most
/// [`LETTERBOX_MAX`]): scanner screenshots pad the sector with black, which is not tissue and
/// would otherwise dominate the darkest histogram bin. An all-black image is returned as is.
pub fn crop_letterbox(image: &GrayImage) -> GrayImage {
    let (w, h) = (image.width, image.height);
    let row_has_echo = |r: usize| {
        image.pixels[r * w..(r + 1) * w]
            .iter()
            .any(|&v| v > LETTERBOX_MAX)
    };
    let col_has_echo = |c: usize| (0..h).any(|r| image.pixels[r * w + c] > LETTERBOX_MAX);
    let (Some(top), Some(left)) = (
        (0..h).find(|&r| row_has_echo(r)),
        (0..w).find(|&c| col_has_echo(c)),
    ) else {
        return image.clone();
    };
    let bottom = (0..h).rev().find(|&r| row_has_echo(r)).unwrap_or(top);
    let right = (0..w).rev().find(|&c| col_has_echo(c)).unwrap_or(left);
    let (width, height) = (right - left + 1, bottom - top + 1);
    let mut pixels = Vec::with_capacity(width * height);
    for r in top..=bottom {
        pixels.extend_from_slice(&image.pixels[r * w + left..=r * w + right]);
    }
    GrayImage {
        width,
        height,
        pixels,
    }
}

/// `count` PNG paths spread evenly over the sorted `*.png` files of `dir`.
fn pick_pngs(dir: &Path, count: usize) -> Result<Vec<PathBuf>, SimError> {
    let mut all: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| SimError::io(dir, e))?
        .filter_map(|entry| entry.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e.eq_ignore_ascii_case("png")))
        .collect();
    if all.is_empty() {
        return Err(SimError::NoImages {
            path: dir.to_path_buf(),
        });
    }
    all.sort();
    let step = all.len() as f64 / count as f64;
    let mut picked: Vec<PathBuf> = (0..count)
        .map(|k| all[((k as f64 + 0.5) * step) as usize].clone())
        .collect();
    picked.dedup();
    Ok(picked)
}

/// Statistics over a set of images (see the module doc for the patch rule).
pub fn speckle_stats(images: &[GrayImage]) -> SpeckleStats {
    let mut histogram = vec![0.0; HISTOGRAM_BINS];
    let (mut sum, mut sum2, mut n) = (0.0, 0.0, 0usize);
    let (mut snr, mut patch_mean, mut grain_x, mut grain_z, mut patches) =
        (0.0, 0.0, 0.0, 0.0, 0usize);
    for image in images {
        for &v in &image.pixels {
            histogram[v as usize * HISTOGRAM_BINS / 256] += 1.0;
            sum += v as f64;
            sum2 += (v as f64).powi(2);
        }
        n += image.pixels.len();
        for (x, y) in homogeneous_patches(image) {
            let (m, s) = window_mean_std(image, x, y, PATCH);
            if s > 0.0 {
                snr += m / s;
                patch_mean += m;
                grain_x += autocorrelation_fwhm(image, x, y, (1, 0));
                grain_z += autocorrelation_fwhm(image, x, y, (0, 1));
                patches += 1;
            }
        }
    }
    let n = n.max(1) as f64;
    histogram.iter_mut().for_each(|h| *h /= n);
    let mean = sum / n;
    let per_patch = |v: f64| if patches > 0 { v / patches as f64 } else { 0.0 };
    SpeckleStats {
        images: images.len(),
        mean_intensity: mean,
        std_intensity: (sum2 / n - mean * mean).max(0.0).sqrt(),
        histogram,
        patches,
        patch_snr: per_patch(snr),
        patch_mean: per_patch(patch_mean),
        grain_lateral_px: per_patch(grain_x),
        grain_axial_px: per_patch(grain_z),
    }
}

fn window_mean_std(image: &GrayImage, x: usize, y: usize, size: usize) -> (f64, f64) {
    let (mut s, mut s2) = (0.0, 0.0);
    for row in y..y + size {
        for &v in &image.pixels[row * image.width + x..row * image.width + x + size] {
            s += v as f64;
            s2 += (v as f64).powi(2);
        }
    }
    let n = (size * size) as f64;
    let m = s / n;
    (m, (s2 / n - m * m).max(0.0).sqrt())
}

/// Top-left corners of the most uniform quarter of the bright-enough 16 x 16 windows.
fn homogeneous_patches(image: &GrayImage) -> Vec<(usize, usize)> {
    let mut scored = Vec::new();
    for y in (0..image.height.saturating_sub(PATCH - 1)).step_by(PATCH) {
        for x in (0..image.width.saturating_sub(PATCH - 1)).step_by(PATCH) {
            let (m, _) = window_mean_std(image, x, y, PATCH);
            if m < 20.0 {
                continue;
            }
            let half = PATCH / 2;
            let quads = [(x, y), (x + half, y), (x, y + half), (x + half, y + half)]
                .map(|(qx, qy)| window_mean_std(image, qx, qy, half).0);
            let spread = quads.iter().map(|q| (q - m).abs()).fold(0.0, f64::max) / m;
            scored.push((spread, x, y));
        }
    }
    scored.sort_by(|a, b| a.0.total_cmp(&b.0));
    let keep = scored.len().div_ceil(4);
    scored[..keep].iter().map(|&(_, x, y)| (x, y)).collect()
}

/// Full width at half maximum of the normalised autocorrelation of a patch along `step`
/// (`(1, 0)` lateral, `(0, 1)` axial), pixels, linearly interpolated between lags.
fn autocorrelation_fwhm(image: &GrayImage, x: usize, y: usize, step: (usize, usize)) -> f64 {
    let (m, s) = window_mean_std(image, x, y, PATCH);
    let var = s * s;
    let at = |c: usize, r: usize| image.pixels[r * image.width + c] as f64 - m;
    let mut previous = 1.0;
    for lag in 1..PATCH / 2 {
        let (mut acc, mut count) = (0.0, 0usize);
        for r in y..y + PATCH - lag * step.1 {
            for c in x..x + PATCH - lag * step.0 {
                acc += at(c, r) * at(c + lag * step.0, r + lag * step.1);
                count += 1;
            }
        }
        let rho = acc / (count as f64 * var);
        if rho < 0.5 {
            let frac = (previous - 0.5) / (previous - rho);
            return 2.0 * ((lag - 1) as f64 + frac);
        }
        previous = rho;
    }
    PATCH as f64
}

/// The images as tiles: simulated on top, real below.
fn write_tiles(path: &Path, simulated: &[GrayImage], real: &[GrayImage]) -> Result<(), SimError> {
    let tiles = simulated.len().max(real.len()).max(2);
    let width = tiles * PANEL_SIZE;
    let height = 2 * PANEL_SIZE;
    let mut rgb = vec![0u8; width * height * 3];
    for (band, images) in [simulated, real].iter().enumerate() {
        for (k, im) in images.iter().enumerate() {
            for y in 0..PANEL_SIZE {
                for x in 0..PANEL_SIZE {
                    let v = im.pixels[y * PANEL_SIZE + x];
                    let i = ((band * PANEL_SIZE + y) * width + k * PANEL_SIZE + x) * 3;
                    rgb[i..i + 3].copy_from_slice(&[v, v, v]);
                }
            }
        }
    }
    write_png_rgb(path, width, height, &rgb)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn letterbox_margins_are_cropped_and_tissue_is_kept() {
        // 6 x 5 image: a black margin of one row on top, two rows at the bottom, one column on
        // the left; inside, a dark (but not letterbox) pixel of grey 3 in the corner.
        let (w, h) = (6, 5);
        let mut pixels = vec![0u8; w * h];
        for row in 1..3 {
            for col in 1..w {
                pixels[row * w + col] = 40;
            }
        }
        pixels[w + 1] = 3;
        let cropped = crop_letterbox(&GrayImage {
            width: w,
            height: h,
            pixels,
        });
        assert_eq!((cropped.width, cropped.height), (5, 2));
        assert_eq!(cropped.pixels[0], 3);
        assert!(cropped.pixels[1..].iter().all(|&v| v == 40));
        let black = GrayImage {
            width: 2,
            height: 2,
            pixels: vec![0; 4],
        };
        assert_eq!(crop_letterbox(&black), black);
    }
}
