//! A small PNG of one gaze recording against its intended vessel.
//!
//! Two panels over the sweep's time: the top one is the gaze `x` (image column), the bottom
//! one the gaze `y` (image row, 0 at the top as in the image), each at the frame's full pixel
//! range. Per frame the intended vessel's mask centroid is a thick line coloured by vessel
//! (1 blue, 2 orange, 3 green), the other vessels in view thin grey lines; every valid tracker
//! sample is a black dot, so blinks and dropouts are gaps. Frames whose gaze was on another
//! target than the intended vessel (glances) are shaded yellow, and the intention switch is a
//! red vertical line.

use crate::recording::{GazeDatasetIndex, RecordingError, SweepRecordings, read_npy};
use ndarray::{Array1, Array4};
use std::path::Path;

/// Image size, px.
const WIDTH: usize = 720;
const PANEL_HEIGHT: usize = 170;
const MARGIN: usize = 10;
const HEIGHT: usize = 2 * PANEL_HEIGHT + 3 * MARGIN;

type Rgb = [u8; 3];
const WHITE: Rgb = [255, 255, 255];
const FRAME_GREY: Rgb = [150, 150, 150];
const OTHER_VESSEL: Rgb = [200, 200, 200];
const GLANCE: Rgb = [255, 240, 170];
const SWITCH: Rgb = [220, 30, 30];
const SAMPLE: Rgb = [0, 0, 0];
/// Colours of vessels 1, 2 and 3.
const VESSEL: [Rgb; 3] = [[40, 90, 220], [240, 140, 20], [30, 160, 60]];

/// What a plot shows, for the command's summary line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlotSummary {
    pub frames: usize,
    pub samples: usize,
    pub valid_samples: usize,
    /// Frames whose gaze target differs from the intended vessel.
    pub glance_frames: usize,
    pub switch_time_s: Option<f64>,
    /// Median distance of the valid samples from the intended vessel's centroid in the frame
    /// they belong to, px (NaN without valid samples in frames with the vessel in view).
    pub median_distance_px: f64,
}

/// An RGB canvas.
struct Canvas {
    pixels: Vec<u8>,
}

impl Canvas {
    fn new() -> Self {
        Self {
            pixels: WHITE.repeat(WIDTH * HEIGHT),
        }
    }

    fn set(&mut self, x: i64, y: i64, colour: Rgb) {
        if (0..WIDTH as i64).contains(&x) && (0..HEIGHT as i64).contains(&y) {
            let at = (y as usize * WIDTH + x as usize) * 3;
            self.pixels[at..at + 3].copy_from_slice(&colour);
        }
    }

    fn rect(&mut self, x0: i64, y0: i64, x1: i64, y1: i64, colour: Rgb) {
        for y in y0..=y1 {
            for x in x0..=x1 {
                self.set(x, y, colour);
            }
        }
    }

    /// A line of `thickness` px (a square brush) from `a` to `b`.
    fn line(&mut self, a: [f64; 2], b: [f64; 2], thickness: i64, colour: Rgb) {
        let steps = (b[0] - a[0]).abs().max((b[1] - a[1]).abs()).ceil().max(1.0) as usize;
        let half = thickness / 2;
        for i in 0..=steps {
            let s = i as f64 / steps as f64;
            let x = (a[0] + s * (b[0] - a[0])).round() as i64;
            let y = (a[1] + s * (b[1] - a[1])).round() as i64;
            self.rect(
                x - half,
                y - half,
                x - half + thickness - 1,
                y - half + thickness - 1,
                colour,
            );
        }
    }
}

/// Where the panels map time and pixel values.
struct Axes {
    duration_s: f64,
    /// Frame `[width, height]`, px.
    frame_px: [f64; 2],
}

impl Axes {
    fn x(&self, t_s: f64) -> f64 {
        let span = (WIDTH - 2 * MARGIN - 1) as f64;
        MARGIN as f64 + span * t_s / self.duration_s.max(1e-9)
    }

    /// Canvas row of value `v` (px of the frame) in panel `panel` (0: x, 1: y).
    fn y(&self, panel: usize, v: f64) -> f64 {
        let top = (MARGIN + panel * (PANEL_HEIGHT + MARGIN)) as f64;
        let range = self.frame_px[panel];
        if panel == 0 {
            // Column: larger x upwards.
            top + (PANEL_HEIGHT - 1) as f64 * (1.0 - v / range)
        } else {
            // Row: depth downwards, as in the image.
            top + (PANEL_HEIGHT - 1) as f64 * v / range
        }
    }
}

/// Centroids `[x, y]` (px, pixel centres at +0.5) of each vessel's mask per frame; `None` when
/// the mask is empty.
fn mask_centroids(masks: &Array4<u8>) -> Vec<Vec<Option<[f64; 2]>>> {
    let (n, v, h, w) = masks.dim();
    (0..n)
        .map(|k| {
            (0..v)
                .map(|j| {
                    let (mut sx, mut sy, mut count) = (0.0, 0.0, 0usize);
                    for row in 0..h {
                        for col in 0..w {
                            if masks[[k, j, row, col]] != 0 {
                                sx += col as f64 + 0.5;
                                sy += row as f64 + 0.5;
                                count += 1;
                            }
                        }
                    }
                    (count > 0).then(|| [sx / count as f64, sy / count as f64])
                })
                .collect()
        })
        .collect()
}

/// Plots recording `recording` of sweep `sweep` of `volunteer` of the dataset at `root` into
/// `out_png`.
pub fn plot_recording(
    root: &Path,
    volunteer: usize,
    sweep: usize,
    recording: usize,
    out_png: &Path,
) -> Result<PlotSummary, RecordingError> {
    let index = GazeDatasetIndex::load(root)?;
    let record = index.sweep(volunteer, sweep)?;
    let recordings = SweepRecordings::load(root, record)?;
    if recording >= recordings.recordings {
        return Err(RecordingError::Dataset(format!(
            "recording {recording} does not exist: the sweep has {}",
            recordings.recordings
        )));
    }
    let schedule = index
        .gaze
        .as_ref()
        .and_then(|g| g.schedule(volunteer, sweep, recording))
        .copied();
    let times: Array1<f64> = read_npy(&root.join(&record.times_file))?;
    let masks: Array4<u8> = read_npy(&root.join(&record.masks_file))?;
    if times.len() != recordings.frames || masks.dim().0 != recordings.frames {
        return Err(RecordingError::Dataset(format!(
            "{} frame times and {} masks for {} gaze frames",
            times.len(),
            masks.dim().0,
            recordings.frames
        )));
    }
    let centroids = mask_centroids(&masks);
    let n = recordings.frames;
    let row = |k: usize| recording * n + k;
    let duration_s = times.last().copied().unwrap_or(0.0);
    let axes = Axes {
        duration_s,
        frame_px: [
            index.dataset.probe.width_px as f64,
            index.dataset.probe.height_px as f64,
        ],
    };
    let mut canvas = Canvas::new();
    // Glance frames: shaded from the previous frame's time (their interval) to theirs.
    let mut glance_frames = 0;
    for k in 0..n {
        let (target, intended) = (recordings.target[row(k)], recordings.intention[row(k)]);
        if target != intended && recordings.heatmap(recording, k).iter().any(|&v| v > 0) {
            glance_frames += 1;
            let t0 = if k == 0 { 0.0 } else { times[k - 1] };
            for panel in 0..2 {
                let top = (MARGIN + panel * (PANEL_HEIGHT + MARGIN)) as i64;
                let (x0, x1) = (axes.x(t0).round() as i64, axes.x(times[k]).round() as i64);
                canvas.rect(x0, top, x1, top + PANEL_HEIGHT as i64 - 1, GLANCE);
            }
        }
    }
    for panel in 0..2 {
        let top = (MARGIN + panel * (PANEL_HEIGHT + MARGIN)) as f64;
        let bottom = top + (PANEL_HEIGHT - 1) as f64;
        let (left, right) = (MARGIN as f64, (WIDTH - MARGIN - 1) as f64);
        for (a, b) in [
            ([left, top], [right, top]),
            ([left, bottom], [right, bottom]),
            ([left, top], [left, bottom]),
            ([right, top], [right, bottom]),
        ] {
            canvas.line(a, b, 1, FRAME_GREY);
        }
    }
    // Vessel centroids: the others thin, then the intended one thick on top.
    for intended_pass in [false, true] {
        for k in 1..n {
            for (j, colour) in VESSEL.iter().enumerate().take(masks.dim().1) {
                let id = j as u8 + 1;
                let intended =
                    recordings.intention[row(k)] == id && recordings.intention[row(k - 1)] == id;
                if intended != intended_pass {
                    continue;
                }
                let (Some(a), Some(b)) = (centroids[k - 1][j], centroids[k][j]) else {
                    continue;
                };
                let (thickness, colour) = if intended {
                    (3, *colour)
                } else {
                    (1, OTHER_VESSEL)
                };
                for panel in 0..2 {
                    canvas.line(
                        [axes.x(times[k - 1]), axes.y(panel, a[panel])],
                        [axes.x(times[k]), axes.y(panel, b[panel])],
                        thickness,
                        colour,
                    );
                }
            }
        }
    }
    if let Some(t) = schedule.and_then(|s| s.switch_time_s) {
        let x = axes.x(t);
        for panel in 0..2 {
            let top = (MARGIN + panel * (PANEL_HEIGHT + MARGIN)) as f64;
            canvas.line([x, top], [x, top + (PANEL_HEIGHT - 1) as f64], 2, SWITCH);
        }
    }
    let mut valid_samples = 0;
    let mut distances = Vec::new();
    let mut frame = 0;
    for i in 0..recordings.samples {
        let [t, x, y, valid] = recordings.sample(recording, i);
        // The frame whose interval (t[k-1], t[k]] holds the sample.
        while frame + 1 < n && t > times[frame] {
            frame += 1;
        }
        if valid == 0.0 {
            continue;
        }
        valid_samples += 1;
        let intended = usize::from(recordings.intention[row(frame)]);
        if let Some(Some(c)) = intended
            .checked_sub(1)
            .and_then(|j| centroids[frame].get(j))
        {
            distances.push((x - c[0]).hypot(y - c[1]));
        }
        for (panel, v) in [x, y].into_iter().enumerate() {
            let (cx, cy) = (axes.x(t).round() as i64, axes.y(panel, v).round() as i64);
            canvas.rect(cx, cy, cx + 1, cy + 1, SAMPLE);
        }
    }
    distances.sort_by(f64::total_cmp);
    let median_distance_px = distances
        .get(distances.len() / 2)
        .copied()
        .unwrap_or(f64::NAN);
    write_png(out_png, &canvas)?;
    Ok(PlotSummary {
        frames: n,
        samples: recordings.samples,
        valid_samples,
        glance_frames,
        switch_time_s: schedule.and_then(|s| s.switch_time_s),
        median_distance_px,
    })
}

fn write_png(path: &Path, canvas: &Canvas) -> Result<(), RecordingError> {
    let png_error = |reason: String| RecordingError::Png {
        path: path.to_path_buf(),
        reason,
    };
    let file = std::fs::File::create(path).map_err(|source| RecordingError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let mut encoder = png::Encoder::new(std::io::BufWriter::new(file), WIDTH as u32, HEIGHT as u32);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder
        .write_header()
        .map_err(|e| png_error(e.to_string()))?;
    writer
        .write_image_data(&canvas.pixels)
        .map_err(|e| png_error(e.to_string()))?;
    writer.finish().map_err(|e| png_error(e.to_string()))
}
