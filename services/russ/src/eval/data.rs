//! The evaluation's inputs: held-out sweeps of a `russ dataset sim` folder (with their gaze
//! recordings when the dataset has them) and the real validation split of usgra-seg, both at the
//! segmenter's size.
//!
//! The real split follows `models/training/russ_models/data.py` exactly: frames sorted by id,
//! position `i` validates iff `i % 5 == 4`; images resized bilinearly the way PIL does it (an
//! antialiasing triangle filter whose support grows with the downscale factor, 8-bit fixed-point
//! weights, see [`resize_like_pil`]), labels with PIL's nearest rule; label 2 is vessel and each
//! 4-connected component (SciPy's `ndimage.label` default) of at least [`MIN_INSTANCE_PX`] px is
//! one vessel instance.

use super::EvalError;
use ndarray::{Array1, Array2, Array3, Array4};
use russ_gaze::OperatorParams;
use russ_gaze::recording::{GazeDatasetIndex, GazeIndex, GazeRecorder, RecordingParams};
use russ_sim::dataset::{DatasetIndex, RenderedSweep};
use russ_sim::render::VesselTruth;
use russ_vision::{ComponentLabeler, Connectivity, resize_like_pil, resize_nearest};
use std::path::{Path, PathBuf};

/// Smallest vessel instance (or visible simulated vessel) at the segmenter's size, px: smaller
/// components are label noise (the training code's `MIN_INSTANCE_PX`).
pub const MIN_INSTANCE_PX: usize = 4;
/// Label of vessel pixels in usgra-seg masks.
const REAL_VESSEL_LABEL: u8 = 2;
/// Every `VALIDATION_EVERY`-th real frame (sorted by id, the last of each group) validates.
const VALIDATION_EVERY: usize = 5;

/// Simulated vessel class of Table I.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum VesselClass {
    /// Vessel 1 and its branch, vessel 3.
    Superficial,
    /// Vessel 2.
    Deep,
}

impl VesselClass {
    /// The class of a simulated vessel id (DATASET.md: 1 superficial, 2 deep, 3 branch of 1).
    pub fn of(vessel_id: u8) -> Option<Self> {
        match vessel_id {
            1 | 3 => Some(VesselClass::Superficial),
            2 => Some(VesselClass::Deep),
            _ => None,
        }
    }
}

/// The held-out volunteers when none are named: the last quarter, at least one (of 8: 6 and 7).
/// The training code (`holdout_volunteers` in `russ_models/data.py`) holds out the same.
pub fn default_holdout(volunteers: usize) -> Vec<usize> {
    let held = (volunteers / 4).max(1).min(volunteers);
    (volunteers - held..volunteers).collect()
}

/// A simulated dataset's index: where its sweeps are.
#[derive(Debug)]
pub struct SimIndex {
    root: PathBuf,
    index: DatasetIndex,
    /// How the dataset's gaze recordings were made (`None`: version 1, no gaze).
    gaze: Option<GazeIndex>,
    /// Number of volunteers in the dataset.
    pub volunteers: usize,
}

/// Gaze recordings of one sweep (dataset version 2): `R` recordings of its `N` frames.
#[derive(Debug)]
pub struct GazeRecordings {
    /// `[R, N]` intended vessel id per frame (1, 2, 3; 0 none).
    pub intention: Array2<u8>,
    /// `[R, N]` vessel actually looked at per frame (differs from the intention in glances).
    pub target: Array2<u8>,
    /// `[R, N, S, S]` raw gaze heatmap per frame, value * 255.
    pub heatmaps: Array4<u8>,
    /// The calibration offset of each recording's operator, `[x, y]` mm of the image: what a
    /// perfect drift correction takes off (`--drift-correction known`).
    pub calibration_offset_mm: Vec<[f64; 2]>,
}

/// One sweep, loaded: frames at full size, vessel masks at the segmenter's size.
#[derive(Debug)]
pub struct SimSweep {
    pub volunteer: usize,
    pub sweep: usize,
    /// `[N, H, W]` B-mode frames.
    pub frames: Array3<u8>,
    /// `[N, V, s, s]` 0/1 vessel masks at the segmenter's size `s` (nearest, PIL's rule).
    pub masks: Array4<u8>,
    /// Vessel id of each `V` index.
    pub vessel_ids: Vec<u8>,
    /// `[N]` frame times from the sweep start, s.
    pub times_s: Array1<f64>,
    pub gaze: Option<GazeRecordings>,
}

impl SimSweep {
    /// Number of frames.
    pub fn len(&self) -> usize {
        self.frames.shape()[0]
    }

    /// Whether the sweep has no frames.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Number of frames in the sweep's first `seconds`.
    pub fn frames_within(&self, seconds: f64) -> usize {
        let start = self.times_s.first().copied().unwrap_or(0.0);
        self.times_s
            .iter()
            .take_while(|&&t| t - start < seconds)
            .count()
    }

    /// The mask of vessel `vessel_id` in frame `t` if it is visible (>= [`MIN_INSTANCE_PX`]).
    pub fn visible_mask(&self, t: usize, vessel_id: u8) -> Option<&[u8]> {
        let v = self.vessel_ids.iter().position(|&id| id == vessel_id)?;
        let mask = self.masks.slice(ndarray::s![t, v, .., ..]).to_slice()?;
        (count_set(mask) >= MIN_INSTANCE_PX).then_some(mask)
    }
}

/// Number of non-zero pixels.
pub fn count_set(mask: &[u8]) -> usize {
    mask.iter().filter(|&&m| m != 0).count()
}

fn read_npy<T: ndarray_npy::ReadNpyExt>(path: &Path) -> Result<T, EvalError> {
    let file = std::fs::File::open(path).map_err(|source| EvalError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    T::read_npy(std::io::BufReader::new(file)).map_err(|e| EvalError::Npy {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })
}

impl SimIndex {
    /// Reads `root/index.json` (format `russ-sim-dataset`, version 1 or 2).
    pub fn open(root: &Path) -> Result<Self, EvalError> {
        let GazeDatasetIndex {
            dataset: index,
            gaze,
        } = GazeDatasetIndex::load(root).map_err(|e| EvalError::Dataset {
            path: root.join("index.json"),
            reason: e.to_string(),
        })?;
        Ok(SimIndex {
            root: root.to_path_buf(),
            volunteers: index.volunteers.len(),
            index,
            gaze,
        })
    }

    /// Pixel spacing `[lateral, axial]` of frames of `hw = [height, width]` px, mm.
    pub fn spacing_mm(&self, hw: [usize; 2]) -> [f32; 2] {
        [
            (self.index.probe.aperture_mm / hw[1] as f64) as f32,
            (self.index.probe.depth_mm / hw[0] as f64) as f32,
        ]
    }

    /// `(volunteer, sweep)` of every sweep of the given volunteers, in index order.
    pub fn sweeps_of(&self, volunteers: &[usize]) -> Vec<(usize, usize)> {
        self.index
            .sweeps
            .iter()
            .filter(|s| volunteers.contains(&s.volunteer))
            .map(|s| (s.volunteer, s.sweep))
            .collect()
    }

    /// Loads one sweep with its masks resized to `side x side`. With `operator`, its gaze
    /// recordings are simulated anew for that operator (same schedules, heatmap size and
    /// seeds as the stored ones, other habits) instead of read.
    pub fn load(
        &self,
        volunteer: usize,
        sweep: usize,
        side: usize,
        operator: Option<&OperatorParams>,
    ) -> Result<SimSweep, EvalError> {
        let entry = self
            .index
            .sweeps
            .iter()
            .find(|s| s.volunteer == volunteer && s.sweep == sweep)
            .ok_or_else(|| EvalError::Dataset {
                path: self.root.join("index.json"),
                reason: format!("no sweep {sweep} of volunteer {volunteer}"),
            })?;
        let path = |file: &str| self.root.join(file);
        let frames: Array3<u8> = read_npy(&path(&entry.frames_file))?;
        let full_masks: Array4<u8> = read_npy(&path(&entry.masks_file))?;
        let times_s: Array1<f64> = read_npy(&path(&entry.times_file))?;
        let n = frames.shape()[0];
        let bad = |file: &str, reason: String| EvalError::Dataset {
            path: path(file),
            reason,
        };
        if full_masks.shape()[..2] != [n, entry.vessel_ids.len()]
            || full_masks.shape()[2..] != frames.shape()[1..]
        {
            return Err(bad(
                &entry.masks_file,
                format!(
                    "shape {:?}, frames {:?} and {} vessel ids need [{n}, {}, H, W]",
                    full_masks.shape(),
                    frames.shape(),
                    entry.vessel_ids.len(),
                    entry.vessel_ids.len()
                ),
            ));
        }
        if times_s.len() != n {
            return Err(bad(
                &entry.times_file,
                format!("{} times for {n} frames", times_s.len()),
            ));
        }
        let [h, w] = [frames.shape()[1], frames.shape()[2]];
        let mut masks = Array4::<u8>::zeros((n, entry.vessel_ids.len(), side, side));
        for t in 0..n {
            for v in 0..entry.vessel_ids.len() {
                let full = full_masks.slice(ndarray::s![t, v, .., ..]);
                let mut small = masks.slice_mut(ndarray::s![t, v, .., ..]);
                let small = small.as_slice_mut().expect("a fresh array is contiguous");
                let full = full.as_standard_layout();
                let full = full.as_slice().expect("standard layout is contiguous");
                resize_nearest(full, [h, w], small, [side, side])?;
            }
        }
        let gaze = match operator {
            Some(operator) => Some(self.simulate_gaze(entry, &full_masks, &times_s, operator)?),
            None => self.read_gaze(entry, n)?,
        };
        Ok(SimSweep {
            volunteer,
            sweep,
            frames,
            masks,
            vessel_ids: entry.vessel_ids.clone(),
            times_s,
            gaze,
        })
    }

    /// The stored gaze recordings of a sweep (`None` when it has none).
    fn read_gaze(
        &self,
        entry: &russ_sim::dataset::SweepRecord,
        n: usize,
    ) -> Result<Option<GazeRecordings>, EvalError> {
        let path = |file: &str| self.root.join(file);
        let bad = |file: &str, reason: String| EvalError::Dataset {
            path: path(file),
            reason,
        };
        Ok(
            match (
                entry.extra_files.get("gaze_intention"),
                entry.extra_files.get("gaze_target"),
                entry.extra_files.get("gaze_heatmaps"),
            ) {
                (Some(i), Some(t), Some(hm)) => {
                    let intention: Array2<u8> = read_npy(&path(i))?;
                    let r = intention.shape()[0];
                    let gaze = GazeRecordings {
                        intention,
                        target: read_npy(&path(t))?,
                        heatmaps: read_npy(&path(hm))?,
                        calibration_offset_mm: self.recorded_offsets_mm(entry, r)?,
                    };
                    let hs = gaze.heatmaps.shape();
                    if gaze.intention.shape() != [r, n]
                        || gaze.target.shape() != [r, n]
                        || hs[..2] != [r, n]
                        || hs[2] != hs[3]
                        || hs[2] == 0
                    {
                        return Err(bad(
                            hm,
                            format!(
                                "gaze shapes intention {:?}, target {:?}, heatmaps {:?} do not \
                             fit [R, {n}] and [R, {n}, S, S]",
                                gaze.intention.shape(),
                                gaze.target.shape(),
                                hs
                            ),
                        ));
                    }
                    Some(gaze)
                }
                _ => None,
            },
        )
    }

    /// The calibration offset of each of the `r` stored recordings of a sweep: its habits'
    /// when drawn from a population, else the dataset's operator's.
    fn recorded_offsets_mm(
        &self,
        entry: &russ_sim::dataset::SweepRecord,
        r: usize,
    ) -> Result<Vec<[f64; 2]>, EvalError> {
        let failed = |reason: String| EvalError::Dataset {
            path: self.root.join("index.json"),
            reason,
        };
        let Some(gaze) = &self.gaze else {
            return Err(failed(format!(
                "v{:03}/s{:02} has gaze files but the index has no `gaze` object",
                entry.volunteer, entry.sweep
            )));
        };
        (0..r)
            .map(|k| {
                gaze.recordings
                    .iter()
                    .find(|s| {
                        s.volunteer == entry.volunteer && s.sweep == entry.sweep && s.recording == k
                    })
                    .map(|s| {
                        s.habits
                            .as_ref()
                            .map_or(gaze.operator.calibration_offset_mm, |h| {
                                h.calibration_offset_mm
                            })
                    })
                    .ok_or_else(|| {
                        failed(format!(
                            "`gaze.recordings` lists no recording {k} of v{:03}/s{:02}",
                            entry.volunteer, entry.sweep
                        ))
                    })
            })
            .collect()
    }

    /// The gaze recordings of a sweep as `operator` would have made them: the recorder of
    /// `russ dataset sim`, given the sweep's stored frame times and the vessels of its stored
    /// masks (the centroid and area the renderer takes from the same masks).
    fn simulate_gaze(
        &self,
        entry: &russ_sim::dataset::SweepRecord,
        full_masks: &Array4<u8>,
        times_s: &Array1<f64>,
        operator: &OperatorParams,
    ) -> Result<GazeRecordings, EvalError> {
        let index_path = self.root.join("index.json");
        let failed = |reason: String| EvalError::Dataset {
            path: index_path.clone(),
            reason,
        };
        let Some(gaze) = &self.gaze else {
            return Err(failed(
                "the dataset has no gaze recordings to simulate anew (dataset version 1)".into(),
            ));
        };
        let probe = &self.index.probe;
        let [n, _, h, w] = full_masks.shape().try_into().expect("a 4-d array");
        let vessels: Vec<Vec<VesselTruth>> = (0..n)
            .map(|t| {
                entry
                    .vessel_ids
                    .iter()
                    .enumerate()
                    .filter_map(|(v, &id)| {
                        let (mut count, mut cols, mut rows) = (0usize, 0.0f64, 0.0f64);
                        for r in 0..h {
                            for c in 0..w {
                                if full_masks[[t, v, r, c]] != 0 {
                                    count += 1;
                                    cols += c as f64;
                                    rows += r as f64;
                                }
                            }
                        }
                        (count > 0).then(|| {
                            let truth =
                                VesselTruth::from_mask_sums(id, probe, count, cols, rows, [0.0; 2]);
                            // The centre curve's crossing is not stored; the recorder reads only
                            // the id, centroid and area.
                            VesselTruth {
                                centre_mm: truth.centroid_mm,
                                ..truth
                            }
                        })
                    })
                    .collect()
            })
            .collect();
        let times: Vec<f64> = times_s.to_vec();
        let dir = self
            .root
            .join(format!("v{:03}/s{:02}", entry.volunteer, entry.sweep));
        let rendered = RenderedSweep {
            volunteer: entry.volunteer,
            sweep: entry.sweep,
            probe,
            times_s: &times,
            vessels: &vessels,
            dir: &dir,
            relative_dir: "",
        };
        let params = RecordingParams {
            recordings_per_sweep: gaze.recordings_per_sweep,
            heatmap_size_px: gaze.heatmap_size_px,
            reference_kernel_px: gaze.reference_kernel_px,
            operator: OperatorParams {
                tracker_rate_hz: gaze.tracker_rate_hz,
                ..operator.clone()
            },
            population: None,
        };
        let made = GazeRecorder::new(&params, self.index.seed)
            .and_then(|mut recorder| recorder.simulate(&rendered))
            .map_err(|e| {
                failed(format!(
                    "simulating the gaze of v{:03}/s{:02}: {e}",
                    entry.volunteer, entry.sweep
                ))
            })?;
        let (r, s) = (made.recordings, made.heatmap_px);
        let shaped = |e: ndarray::ShapeError| failed(format!("simulated gaze arrays: {e}"));
        Ok(GazeRecordings {
            intention: Array2::from_shape_vec((r, n), made.intention).map_err(shaped)?,
            target: Array2::from_shape_vec((r, n), made.target).map_err(shaped)?,
            heatmaps: Array4::from_shape_vec((r, n, s, s), made.heatmaps).map_err(shaped)?,
            calibration_offset_mm: vec![operator.calibration_offset_mm; r],
        })
    }
}

/// One real validation frame at the segmenter's size.
#[derive(Debug)]
pub struct RealFrame {
    /// File stem (the frame id).
    pub id: String,
    /// `side x side` grey image, PIL-resized.
    pub image: Vec<u8>,
    /// Each vessel instance's 0/1 mask, `side x side`.
    pub instances: Vec<Vec<u8>>,
}

/// Reads an 8-bit PNG's raw sample values (palette indices for an indexed PNG: the label ids
/// of a usgra-seg mask), one channel.
fn read_png_labels(path: &Path) -> Result<(Vec<u8>, [usize; 2]), EvalError> {
    let bad = |reason: String| EvalError::Dataset {
        path: path.to_path_buf(),
        reason,
    };
    let file = std::fs::File::open(path).map_err(|source| EvalError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let mut decoder = png::Decoder::new(std::io::BufReader::new(file));
    decoder.set_transformations(png::Transformations::IDENTITY);
    let mut reader = decoder.read_info().map_err(|e| bad(e.to_string()))?;
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| bad("image too large".into()))?;
    let mut buf = vec![0u8; size];
    let info = reader
        .next_frame(&mut buf)
        .map_err(|e| bad(e.to_string()))?;
    if info.bit_depth != png::BitDepth::Eight
        || !matches!(
            info.color_type,
            png::ColorType::Indexed | png::ColorType::Grayscale
        )
    {
        return Err(bad(format!(
            "label image is {:?} {:?}, expected 8-bit indexed or grayscale",
            info.color_type, info.bit_depth
        )));
    }
    let (w, h) = (info.width as usize, info.height as usize);
    let labels = buf
        .chunks(info.line_size)
        .take(h)
        .flat_map(|row| row[..w].iter().copied())
        .collect();
    Ok((labels, [h, w]))
}

/// The real validation split of usgra-seg at `root` (`images/*.png`, `masks/*.png`), resized
/// to `side x side` (see the module doc).
pub fn load_real_validation(root: &Path, side: usize) -> Result<Vec<RealFrame>, EvalError> {
    let images_dir = root.join("images");
    let read_dir = std::fs::read_dir(&images_dir).map_err(|source| EvalError::Io {
        path: images_dir.clone(),
        source,
    })?;
    let mut images: Vec<PathBuf> = read_dir
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "png"))
        .collect();
    images.sort();
    if images.is_empty() {
        return Err(EvalError::Dataset {
            path: images_dir,
            reason: "no PNG images".into(),
        });
    }
    let mut labeler = ComponentLabeler::new(side, side)?;
    let mut frames = Vec::new();
    for image_path in images
        .iter()
        .skip(VALIDATION_EVERY - 1)
        .step_by(VALIDATION_EVERY)
    {
        let grey = russ_sim::image::read_png_gray(image_path).map_err(|e| EvalError::Dataset {
            path: image_path.clone(),
            reason: e.to_string(),
        })?;
        let image = resize_like_pil(&grey.pixels, [grey.height, grey.width], [side, side])?;
        let name = image_path.file_name().expect("listed file");
        let (labels, hw) = read_png_labels(&root.join("masks").join(name))?;
        let mut vessel = vec![0u8; side * side];
        resize_nearest(&labels, hw, &mut vessel, [side, side])?;
        vessel
            .iter_mut()
            .for_each(|v| *v = u8::from(*v == REAL_VESSEL_LABEL));
        let components = labeler.label(&vessel, Connectivity::Four)?.to_vec();
        let instances = components
            .iter()
            .filter(|c| c.area_px as usize >= MIN_INSTANCE_PX)
            .map(|c| {
                labeler
                    .labels()
                    .iter()
                    .map(|&l| u8::from(l == c.label))
                    .collect()
            })
            .collect();
        frames.push(RealFrame {
            id: image_path
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default(),
            image,
            instances,
        });
    }
    Ok(frames)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn holdout_is_the_last_quarter_and_at_least_one() {
        assert_eq!(default_holdout(8), vec![6, 7]);
        assert_eq!(default_holdout(3), vec![2]);
        assert_eq!(default_holdout(1), vec![0]);
        assert_eq!(default_holdout(9), vec![7, 8]);
    }

    #[test]
    fn vessel_classes() {
        assert_eq!(VesselClass::of(1), Some(VesselClass::Superficial));
        assert_eq!(VesselClass::of(3), Some(VesselClass::Superficial));
        assert_eq!(VesselClass::of(2), Some(VesselClass::Deep));
        assert_eq!(VesselClass::of(0), None);
    }
}
