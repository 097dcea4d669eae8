//! The segmenter service's logic: one B-mode frame and an attention heatmap in; the predicted
//! vessel mask, the target vessel and the frame's scan-line confidence result out.
//!
//! Per frame: the frame is resized bilinearly to the model's `seg x seg`, the network runs
//! (the gaze-guided segmenter on image + attention, or the image-only U-Net baseline), its
//! probabilities are thresholded at 0.5 and the components of the mask labelled
//! (8-connectivity). The target is the component with the most attention mass, or the largest
//! one (config `models.target`, and always when the attention map is empty). The confidence map
//! (paper III-C) is computed on the full-size frame.
//!
//! The published mask holds **every predicted pixel**, not only the target's: it is what the
//! network said, which with a non-zero attention map is already the attended vessel (the
//! estimator's mask history is built from these, as in the paper), and with an empty one every
//! vessel. The header's `target` names the component the controller follows.

use crate::config::{ModelsSection, SegmenterMode, TargetRule};
use russ_config::Sizes;
use russ_core::messages::{ConfidenceSummary, TargetVessel};
use russ_infer::{InferError, InferParams, Manifest, Model, Runtime};
use russ_vision::{
    Component, ComponentLabeler, ConfidenceMapper, Connectivity, VisionError, resize_bilinear,
};
use thiserror::Error;

/// Why the segmenter could not start or could not process a frame.
#[derive(Debug, Error)]
pub enum SegmenterError {
    #[error(transparent)]
    Infer(#[from] InferError),
    #[error(transparent)]
    Vision(#[from] VisionError),
    #[error(
        "model `{model}` does not fit the config: {what} (sizes.segmenter_size = {seg}, models.segmenter = {mode:?})"
    )]
    ModelShape {
        model: String,
        what: String,
        seg: usize,
        mode: SegmenterMode,
    },
    #[error("frame pixel spacing {0:?} mm is not finite and positive")]
    PixelSpacing([f32; 2]),
    #[error("{what} has {got} values, {expected} expected")]
    Length {
        what: &'static str,
        expected: usize,
        got: usize,
    },
}

/// The result of one frame, for the mask header.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segmentation {
    pub target: TargetVessel,
    pub confidence: ConfidenceSummary,
    /// Pixel size of the mask, `[lateral, axial]`, mm (the frame's, scaled to `seg x seg`).
    pub mask_spacing_mm: [f32; 2],
}

/// A loaded segmentation network with every per-frame buffer.
#[derive(Debug)]
pub struct Segmenter {
    model: Model,
    mode: SegmenterMode,
    target_rule: TargetRule,
    seg: usize,
    /// Frame size, `[height, width]`, px.
    frame_hw: [usize; 2],
    image: Vec<f32>,
    /// All-zero heatmap for a frame without attention ("segment every vessel").
    no_attention: Vec<f32>,
    probability: Vec<f32>,
    labeler: ComponentLabeler,
    /// Attention mass per component (index `label - 1`).
    attention_mass: Vec<f32>,
    confidence: ConfidenceMapper,
    /// While set, the target is the component nearest this mask point `[x, y]`, px, whatever
    /// the attention says (see [`Segmenter::hold_target_near`]).
    hold_near_px: Option<[f32; 2]>,
}

impl Segmenter {
    /// Loads the model the config names (see `models.segmenter`, `models.segmenter_model`) in
    /// a runtime with `params` (the segmenter's or the vessel-map process's threads), checks it
    /// against the config's sizes and warms it up.
    pub fn from_config(
        models: &ModelsSection,
        params: &InferParams,
        sizes: &Sizes,
    ) -> Result<Self, SegmenterError> {
        let runtime = Runtime::init(params)?;
        let manifest = Manifest::load(&params.manifest)?;
        let model = Model::from_entry(&runtime, &manifest, models.segmenter_entry(&manifest)?)?;
        let frame_hw = [sizes.frame_height as usize, sizes.frame_width as usize];
        let mut segmenter = Segmenter::new(
            model,
            models.segmenter,
            models.target,
            sizes.segmenter_size as usize,
            frame_hw,
            &models.confidence,
        )?;
        segmenter.model.warm_up()?;
        Ok(segmenter)
    }

    /// Wraps a loaded model: `seg` is the model's square input size, `frame_hw` the frames'.
    pub fn new(
        model: Model,
        mode: SegmenterMode,
        target_rule: TargetRule,
        seg: usize,
        frame_hw: [usize; 2],
        confidence: &russ_vision::ConfidenceParams,
    ) -> Result<Self, SegmenterError> {
        let image_shape = vec![1, 1, seg, seg];
        let inputs = match mode {
            SegmenterMode::Guided => 2,
            SegmenterMode::Baseline => 1,
        };
        let misfit = |what: String| SegmenterError::ModelShape {
            model: model.entry().name.clone(),
            what,
            seg,
            mode,
        };
        if model.inputs().len() != inputs {
            return Err(misfit(format!(
                "it has {} inputs, the mode needs {inputs}",
                model.inputs().len()
            )));
        }
        for spec in model.inputs().iter().chain(model.outputs()) {
            if spec.shape != image_shape {
                return Err(misfit(format!(
                    "tensor `{}` has shape {:?}, not {image_shape:?}",
                    spec.name, spec.shape
                )));
            }
        }
        if model.outputs().len() != 1 {
            return Err(misfit(format!(
                "it has {} outputs, not one mask",
                model.outputs().len()
            )));
        }
        let n = seg * seg;
        Ok(Segmenter {
            model,
            mode,
            target_rule,
            seg,
            frame_hw,
            image: vec![0.0; n],
            no_attention: vec![0.0; n],
            hold_near_px: None,
            probability: vec![0.0; n],
            labeler: ComponentLabeler::new(seg, seg)?,
            attention_mass: vec![0.0; n.div_ceil(2)],
            confidence: ConfidenceMapper::new(frame_hw[0], frame_hw[1], confidence)?,
        })
    }

    /// Name of the loaded model and the mode, for the start-up message.
    pub fn describe(&self) -> String {
        let entry = self.model.entry();
        format!(
            "model `{}` ({:?}, validation Dice {})",
            entry.name,
            self.mode,
            entry
                .validation_dice
                .map_or_else(|| "none: untrained".to_string(), |d| format!("{d:.3}"))
        )
    }

    /// Keeps the target on the vessel nearest `at` (a mask point `[x, y]`, px: the previous
    /// target's centroid) from the next frame on, or, with `None`, picks it by the target rule
    /// again. While the operator's gaze is silent the attention says nothing of intention,
    /// and the vessel being followed is the best guess of it.
    pub fn hold_target_near(&mut self, at: Option<[f32; 2]>) {
        self.hold_near_px = at;
    }

    /// Segments `frame` (u8, `frame_hw`) guided by `attention` (`seg * seg`, `None`: none
    /// available, use an all-zero map), writes the 0/1 mask of every predicted pixel into
    /// `mask` (`seg * seg`) and returns the target and the confidence result.
    pub fn segment(
        &mut self,
        frame: &[u8],
        pixel_spacing_mm: [f32; 2],
        attention: Option<&[f32]>,
        mask: &mut [u8],
    ) -> Result<Segmentation, SegmenterError> {
        let seg = self.seg;
        let n = seg * seg;
        if !pixel_spacing_mm.iter().all(|s| s.is_finite() && *s > 0.0) {
            return Err(SegmenterError::PixelSpacing(pixel_spacing_mm));
        }
        for (what, got) in [
            ("mask buffer", mask.len()),
            ("attention map", attention.map_or(n, <[f32]>::len)),
        ] {
            if got != n {
                return Err(SegmenterError::Length {
                    what,
                    expected: n,
                    got,
                });
            }
        }
        resize_bilinear(frame, self.frame_hw, &mut self.image, [seg, seg])?;
        let attention = attention.unwrap_or(&self.no_attention);
        match self.mode {
            SegmenterMode::Guided => self
                .model
                .run(&[&self.image, attention], &mut [&mut self.probability])?,
            SegmenterMode::Baseline => self
                .model
                .run(&[&self.image], &mut [&mut self.probability])?,
        }
        for (m, &p) in mask.iter_mut().zip(&self.probability) {
            *m = u8::from(p > 0.5);
        }
        let n_components = self.labeler.label(mask, Connectivity::Eight)?.len();
        let target = match (self.hold_near_px, self.target_rule) {
            (Some([x, y]), _) => self.labeler.components().iter().min_by(|a, b| {
                let d = |c: &&Component| {
                    (c.centroid_px[0] - x).powi(2) + (c.centroid_px[1] - y).powi(2)
                };
                d(a).total_cmp(&d(b))
            }),
            (None, TargetRule::Attention) => {
                let masses = &mut self.attention_mass[..n_components];
                masses.fill(0.0);
                for (&label, &a) in self.labeler.labels().iter().zip(attention) {
                    if label != 0 && a > 0.0 {
                        masses[label as usize - 1] += a;
                    }
                }
                let best = masses
                    .iter()
                    .enumerate()
                    .filter(|&(_, &m)| m > 0.0)
                    .max_by(|a, b| a.1.total_cmp(b.1))
                    .map(|(i, _)| &self.labeler.components()[i]);
                best.or_else(|| self.labeler.largest())
            }
            (None, TargetRule::Largest) => self.labeler.largest(),
        };

        let [frame_h, frame_w] = self.frame_hw;
        let mask_spacing_mm = [
            pixel_spacing_mm[0] * frame_w as f32 / seg as f32,
            pixel_spacing_mm[1] * frame_h as f32 / seg as f32,
        ];
        let target = target.map_or_else(TargetVessel::default, |c| TargetVessel {
            found: 1,
            area_px: c.area_px,
            area_mm2: c.area_px as f32 * mask_spacing_mm[0] * mask_spacing_mm[1],
            centroid_px: c.centroid_px,
            centroid_mm: [
                (c.centroid_px[0] - seg as f32 / 2.0) * mask_spacing_mm[0],
                c.centroid_px[1] * mask_spacing_mm[1],
            ],
        });
        let result = self
            .confidence
            .compute(frame, f64::from(pixel_spacing_mm[0]))?;
        Ok(Segmentation {
            target,
            confidence: ConfidenceSummary {
                x_c_px: result.x_c_px,
                d_c_mm: result.d_c_mm,
                theta_c_rad: result.theta_c_rad,
                mean_confidence: result.mean_confidence,
            },
            mask_spacing_mm,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use russ_infer::InferParams;
    use russ_sim::{FrameTruth, Phantom, PhantomParams, ProbeParams, RenderParams, RenderScratch};
    use russ_sim::{Sweep, SweepParams, render};

    const SEG: usize = 128;

    fn load(name: &str, mode: SegmenterMode) -> Result<Segmenter, SegmenterError> {
        let params = InferParams::default();
        let runtime = Runtime::init(&params).expect("ONNX Runtime (set RUSS_ORT_LIB)");
        let manifest = Manifest::load(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../models/manifest.toml"
        ))?;
        let model = Model::load(&runtime, &manifest, name)?;
        Segmenter::new(
            model,
            mode,
            TargetRule::Attention,
            SEG,
            [256, 256],
            &russ_vision::ConfidenceParams::default(),
        )
    }

    /// A simulated frame 4 s into the default sweep and the truth centroids at 128 px.
    fn frame() -> (Vec<u8>, Vec<[f32; 2]>, [f32; 2]) {
        let probe = ProbeParams::default();
        let phantom = Phantom::new(&PhantomParams::default()).unwrap();
        let sweep = Sweep::new(&SweepParams::default(), &phantom).unwrap();
        let mut scratch = RenderScratch::new(&probe, &RenderParams::default()).unwrap();
        let mut truth = FrameTruth::new(&probe);
        let mut image = vec![0u8; probe.width_px * probe.height_px];
        render(
            &phantom,
            &sweep.pose_at(&phantom, 4.0),
            &mut image,
            &mut truth,
            &mut scratch,
        )
        .unwrap();
        let centroids = truth
            .vessels()
            .iter()
            .map(|v| [v.centroid_px[0] as f32 / 2.0, v.centroid_px[1] as f32 / 2.0])
            .collect();
        let spacing = [
            (probe.aperture_mm / probe.width_px as f64) as f32,
            (probe.depth_mm / probe.height_px as f64) as f32,
        ];
        (image, centroids, spacing)
    }

    #[test]
    fn attention_on_a_vessel_makes_it_the_target() {
        let mut segmenter = load("segmenter-lite", SegmenterMode::Guided).unwrap();
        let (image, centroids, spacing) = frame();
        assert!(centroids.len() >= 2, "the sweep shows two vessels here");
        let mut mask = vec![0u8; SEG * SEG];
        for [cx, cy] in centroids {
            let attention: Vec<f32> = (0..SEG * SEG)
                .map(|i| {
                    let (x, y) = ((i % SEG) as f32 + 0.5, (i / SEG) as f32 + 0.5);
                    f32::from((x - cx).abs() <= 8.0 && (y - cy).abs() <= 8.0)
                })
                .collect();
            let result = segmenter
                .segment(&image, spacing, Some(&attention), &mut mask)
                .unwrap();
            let t = result.target;
            assert_eq!(t.found, 1);
            let miss = (t.centroid_px[0] - cx).hypot(t.centroid_px[1] - cy);
            assert!(
                miss < 5.0,
                "target {:?} vs attended {:?}",
                t.centroid_px,
                [cx, cy]
            );
            // Mask pixels are 2x the frame's: 38 mm / 128 laterally.
            assert!((result.mask_spacing_mm[0] - 38.0 / 128.0).abs() < 1e-5);
            let expected_mm = (t.centroid_px[0] - 64.0) * result.mask_spacing_mm[0];
            assert!((t.centroid_mm[0] - expected_mm).abs() < 1e-4);
            assert!(t.area_mm2 > 0.5 && t.area_mm2 < 30.0, "{t:?}");
            assert!(result.confidence.mean_confidence > 0.0);
            assert!(mask.iter().filter(|&&m| m == 1).count() as u32 >= t.area_px);
        }
    }

    #[test]
    fn bad_inputs_are_errors_and_a_misfit_model_is_refused() {
        let mut segmenter = load("segmenter-lite", SegmenterMode::Guided).unwrap();
        let (image, _, spacing) = frame();
        let mut mask = vec![0u8; SEG * SEG];
        let err = segmenter
            .segment(&image, [0.0, spacing[1]], None, &mut mask)
            .unwrap_err();
        assert!(matches!(err, SegmenterError::PixelSpacing(_)), "{err}");
        let err = segmenter
            .segment(&image, spacing, Some(&[0.0; 10]), &mut mask)
            .unwrap_err();
        assert!(
            matches!(
                err,
                SegmenterError::Length {
                    what: "attention map",
                    ..
                }
            ),
            "{err}"
        );
        let err = segmenter
            .segment(&image[1..], spacing, None, &mut mask)
            .unwrap_err();
        assert!(matches!(err, SegmenterError::Vision(_)), "{err}");
        let err = load("unet-lite", SegmenterMode::Guided).unwrap_err();
        assert!(err.to_string().contains("unet-lite"), "{err}");
    }
}
