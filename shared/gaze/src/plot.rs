//! One gaze recording against its intended vessel, as data for a plot (`russ gaze plot` draws
//! it with the report's plotting code).
//!
//! Over the sweep's time: the gaze `x` (image column) and `y` (image row, 0 at the top as in the
//! image) of every valid tracker sample (blinks and dropouts are gaps); per frame each vessel's
//! mask centroid, marked where it is the intended vessel; the frames whose gaze was on another
//! target than the intended vessel (glances); and the intention switch.

use crate::recording::{GazeDatasetIndex, RecordingError, SweepRecordings, read_npy};
use ndarray::{Array1, Array4};
use std::path::Path;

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

/// One vessel's mask centroid at one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CentroidPoint {
    pub t_s: f64,
    /// `[x, y]`, px of the frame.
    pub xy_px: [f64; 2],
    /// Whether the vessel is the intended one in this frame.
    pub intended: bool,
}

/// Everything a plot of one recording draws.
#[derive(Debug, Clone, PartialEq)]
pub struct GazeTrace {
    pub duration_s: f64,
    /// Frame `[width, height]`, px.
    pub frame_px: [f64; 2],
    /// Glance frames as `(from, to)` s: the frame's interval.
    pub glances: Vec<(f64, f64)>,
    /// Per vessel (id = index + 1), its centroid in the frames where it is in view.
    pub vessels: Vec<Vec<CentroidPoint>>,
    /// Valid samples: `(t s, x px, y px)`.
    pub samples: Vec<(f64, f64, f64)>,
    pub summary: PlotSummary,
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

/// The trace of recording `recording` of sweep `sweep` of `volunteer` of the dataset at `root`.
pub fn gaze_trace(
    root: &Path,
    volunteer: usize,
    sweep: usize,
    recording: usize,
) -> Result<GazeTrace, RecordingError> {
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
    let glances: Vec<(f64, f64)> = (0..n)
        .filter(|&k| {
            recordings.target[row(k)] != recordings.intention[row(k)]
                && recordings.heatmap(recording, k).iter().any(|&v| v > 0)
        })
        .map(|k| (if k == 0 { 0.0 } else { times[k - 1] }, times[k]))
        .collect();
    let vessels = (0..masks.dim().1)
        .map(|j| {
            (0..n)
                .filter_map(|k| {
                    centroids[k][j].map(|xy_px| CentroidPoint {
                        t_s: times[k],
                        xy_px,
                        intended: usize::from(recordings.intention[row(k)]) == j + 1,
                    })
                })
                .collect()
        })
        .collect();
    let mut samples = Vec::new();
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
        samples.push((t, x, y));
        let intended = usize::from(recordings.intention[row(frame)]);
        if let Some(Some(c)) = intended
            .checked_sub(1)
            .and_then(|j| centroids[frame].get(j))
        {
            distances.push((x - c[0]).hypot(y - c[1]));
        }
    }
    distances.sort_by(f64::total_cmp);
    let median_distance_px = distances
        .get(distances.len() / 2)
        .copied()
        .unwrap_or(f64::NAN);
    let summary = PlotSummary {
        frames: n,
        samples: recordings.samples,
        valid_samples: samples.len(),
        glance_frames: glances.len(),
        switch_time_s: schedule.and_then(|s| s.switch_time_s),
        median_distance_px,
    };
    Ok(GazeTrace {
        duration_s: times.last().copied().unwrap_or(0.0),
        frame_px: [
            index.dataset.probe.width_px as f64,
            index.dataset.probe.height_px as f64,
        ],
        glances,
        vessels,
        samples,
        summary,
    })
}
