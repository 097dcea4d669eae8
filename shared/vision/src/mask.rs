//! Binary masks: the Dice coefficient, and connected-component labelling to pick the target
//! vessel instance out of a predicted mask.

use crate::error::{VisionError, check_len, check_size};
use crate::pixel::BinaryPixel;

/// Dice coefficient `2 |A n B| / (|A| + |B|)` of two masks of equal length (u8 non-zero or f32
/// probability > 0.5). Two empty masks agree perfectly: 1.
pub fn dice<A: BinaryPixel, B: BinaryPixel>(a: &[A], b: &[B]) -> Result<f32, VisionError> {
    check_len("dice second mask", a.len(), b.len())?;
    let (mut both, mut total) = (0u64, 0u64);
    for (&pa, &pb) in a.iter().zip(b) {
        let (sa, sb) = (pa.is_set(), pb.is_set());
        both += u64::from(sa && sb);
        total += u64::from(sa) + u64::from(sb);
    }
    Ok(if total == 0 {
        1.0
    } else {
        (2 * both) as f32 / total as f32
    })
}

/// Which neighbours join two foreground pixels into one component.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Connectivity {
    /// Left, right, up, down.
    Four,
    /// The four plus the diagonals.
    Eight,
}

/// One connected component of a mask.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Component {
    /// Label in [`ComponentLabeler::labels`], 1-based, in raster order of first pixel.
    pub label: u32,
    /// Number of pixels.
    pub area_px: u32,
    /// Mean of the pixel centres `[x, y]`, px (`x = column + 0.5`).
    pub centroid_px: [f32; 2],
    /// Bounding box `[min column, min row, max column, max row]`, inclusive, px.
    pub bbox_px: [u32; 4],
}

impl Component {
    /// Squared distance from the centroid to `point_px` (`[x, y]`), px^2.
    pub fn distance_sq_to(&self, point_px: [f32; 2]) -> f32 {
        let dx = self.centroid_px[0] - point_px[0];
        let dy = self.centroid_px[1] - point_px[1];
        dx * dx + dy * dy
    }
}

/// Per-component sums gathered in the second pass.
#[derive(Debug, Clone, Copy)]
struct Accumulator {
    area: u32,
    sum_x: f64,
    sum_y: f64,
    bbox: [u32; 4],
}

/// Two-pass union-find labelling of `height x width` masks; buffers are sized once, so labelling
/// never allocates.
#[derive(Debug, Clone)]
pub struct ComponentLabeler {
    height: usize,
    width: usize,
    /// Per pixel: provisional label in pass 1, final label (0 = background) after.
    labels: Vec<u32>,
    /// Union-find parents of provisional labels (index 0 unused).
    parent: Vec<u32>,
    /// Final label of each provisional root.
    final_label: Vec<u32>,
    accumulators: Vec<Accumulator>,
    components: Vec<Component>,
}

fn find(parent: &mut [u32], mut x: u32) -> u32 {
    while parent[x as usize] != x {
        // Path halving keeps the trees flat without recursion.
        let grandparent = parent[parent[x as usize] as usize];
        parent[x as usize] = grandparent;
        x = grandparent;
    }
    x
}

fn union(parent: &mut [u32], a: u32, b: u32) -> u32 {
    let (ra, rb) = (find(parent, a), find(parent, b));
    let (low, high) = if ra < rb { (ra, rb) } else { (rb, ra) };
    parent[high as usize] = low;
    low
}

impl ComponentLabeler {
    /// A labeller for `height x width` masks.
    pub fn new(height: usize, width: usize) -> Result<Self, VisionError> {
        check_size("component labelling", height, width)?;
        let n = height * width;
        // Every pixel may start a provisional label in the worst case (isolated pixels);
        // there are at most ceil(n / 2) final components (a checkerboard under 4-connectivity).
        let max_components = n.div_ceil(2);
        Ok(Self {
            height,
            width,
            labels: vec![0; n],
            parent: vec![0; n + 1],
            final_label: vec![0; n + 1],
            accumulators: Vec::with_capacity(max_components),
            components: Vec::with_capacity(max_components),
        })
    }

    /// Labels `mask` (row-major `height * width`) and returns its components in label order.
    pub fn label<P: BinaryPixel>(
        &mut self,
        mask: &[P],
        connectivity: Connectivity,
    ) -> Result<&[Component], VisionError> {
        check_len("component mask", self.height * self.width, mask.len())?;
        let w = self.width;
        let mut next = 1u32;
        for (i, pixel) in mask.iter().enumerate() {
            if !pixel.is_set() {
                self.labels[i] = 0;
                continue;
            }
            let (r, c) = (i / w, i % w);
            // Already-visited neighbours: left, then the row above (up-left, up, up-right).
            let mut neighbours = [0u32; 4];
            if c > 0 {
                neighbours[0] = self.labels[i - 1];
            }
            if r > 0 {
                neighbours[1] = self.labels[i - w];
                if connectivity == Connectivity::Eight {
                    if c > 0 {
                        neighbours[2] = self.labels[i - w - 1];
                    }
                    if c + 1 < w {
                        neighbours[3] = self.labels[i - w + 1];
                    }
                }
            }
            let mut label = 0;
            for &n in neighbours.iter().filter(|&&n| n != 0) {
                label = if label == 0 {
                    find(&mut self.parent, n)
                } else {
                    union(&mut self.parent, label, n)
                };
            }
            if label == 0 {
                label = next;
                self.parent[next as usize] = next;
                next += 1;
            }
            self.labels[i] = label;
        }

        self.final_label[..next as usize].fill(0);
        self.accumulators.clear();
        for i in 0..mask.len() {
            let provisional = self.labels[i];
            if provisional == 0 {
                continue;
            }
            let root = find(&mut self.parent, provisional) as usize;
            if self.final_label[root] == 0 {
                self.accumulators.push(Accumulator {
                    area: 0,
                    sum_x: 0.0,
                    sum_y: 0.0,
                    bbox: [u32::MAX, u32::MAX, 0, 0],
                });
                self.final_label[root] = self.accumulators.len() as u32;
            }
            let label = self.final_label[root];
            self.labels[i] = label;
            let (r, c) = ((i / w) as u32, (i % w) as u32);
            let acc = &mut self.accumulators[label as usize - 1];
            acc.area += 1;
            acc.sum_x += f64::from(c) + 0.5;
            acc.sum_y += f64::from(r) + 0.5;
            acc.bbox = [
                acc.bbox[0].min(c),
                acc.bbox[1].min(r),
                acc.bbox[2].max(c),
                acc.bbox[3].max(r),
            ];
        }
        self.components.clear();
        for (index, acc) in self.accumulators.iter().enumerate() {
            let area = f64::from(acc.area);
            self.components.push(Component {
                label: index as u32 + 1,
                area_px: acc.area,
                centroid_px: [(acc.sum_x / area) as f32, (acc.sum_y / area) as f32],
                bbox_px: acc.bbox,
            });
        }
        Ok(&self.components)
    }

    /// Per-pixel labels of the last [`label`](Self::label): 0 background, else the component's
    /// `label`.
    pub fn labels(&self) -> &[u32] {
        &self.labels
    }

    /// Components of the last [`label`](Self::label).
    pub fn components(&self) -> &[Component] {
        &self.components
    }

    /// The largest component of the last labelling (the first one on a tie).
    pub fn largest(&self) -> Option<&Component> {
        self.components
            .iter()
            .reduce(|best, c| if c.area_px > best.area_px { c } else { best })
    }

    /// The component of the last labelling whose centroid is nearest to `point_px` (`[x, y]`),
    /// for example the attention heatmap's peak: the instance the operator means.
    pub fn nearest_to(&self, point_px: [f32; 2]) -> Option<&Component> {
        self.components.iter().reduce(|best, c| {
            if c.distance_sq_to(point_px) < best.distance_sq_to(point_px) {
                c
            } else {
                best
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dice_of_known_overlap() {
        let a = [1u8, 1, 0, 0];
        let b = [0.9f32, 0.2, 0.7, 0.5];
        // A = {0, 1}, B = {0, 2}: 2 * 1 / 4.
        assert_eq!(dice(&a, &b).unwrap(), 0.5);
        assert_eq!(dice(&a, &a).unwrap(), 1.0);
        assert_eq!(dice(&[0u8; 4], &[0.0f32; 4]).unwrap(), 1.0);
        assert_eq!(dice(&[1u8, 0], &[0u8, 1]).unwrap(), 0.0);
        assert!(dice(&a, &[0u8; 3]).is_err());
    }

    #[test]
    fn diagonal_pixels_join_only_under_eight_connectivity() {
        #[rustfmt::skip]
        let mask = [
            1u8, 0, 0,
            0,   1, 0,
            0,   0, 1,
        ];
        let mut labeler = ComponentLabeler::new(3, 3).unwrap();
        assert_eq!(labeler.label(&mask, Connectivity::Four).unwrap().len(), 3);
        let comps = labeler.label(&mask, Connectivity::Eight).unwrap();
        assert_eq!(comps.len(), 1);
        assert_eq!(comps[0].area_px, 3);
        assert_eq!(comps[0].centroid_px, [1.5, 1.5]);
        assert_eq!(comps[0].bbox_px, [0, 0, 2, 2]);
    }

    #[test]
    fn u_shape_merges_labels_met_late() {
        // Two arms that only meet in the bottom row get two provisional labels, merged later.
        #[rustfmt::skip]
        let mask = [
            1u8, 0, 1, 0, 1,
            1,   0, 1, 0, 1,
            1,   1, 1, 0, 1,
        ];
        let mut labeler = ComponentLabeler::new(3, 5).unwrap();
        let comps = labeler.label(&mask, Connectivity::Four).unwrap().to_vec();
        assert_eq!(comps.len(), 2);
        assert_eq!(comps[0].area_px, 7);
        assert_eq!(comps[1].area_px, 3);
        assert_eq!(comps[1].centroid_px, [4.5, 1.5]);
        assert_eq!(labeler.largest().unwrap().label, 1);
        assert_eq!(labeler.nearest_to([4.0, 0.0]).unwrap().label, 2);
        let labels = labeler.labels();
        assert_eq!(labels[0], labels[2]);
        assert_eq!(labels[4], 2);
        assert_eq!(labels[3], 0);
    }

    #[test]
    fn checkerboard_worst_case_fits_the_buffers() {
        let (h, w) = (7, 9);
        let mask: Vec<u8> = (0..h * w)
            .map(|i| u8::from((i / w + i % w) % 2 == 0))
            .collect();
        let mut labeler = ComponentLabeler::new(h, w).unwrap();
        let n = labeler.label(&mask, Connectivity::Four).unwrap().len();
        assert_eq!(n, (h * w).div_ceil(2));
        assert_eq!(labeler.label(&mask, Connectivity::Eight).unwrap().len(), 1);
        assert!(labeler.label(&[0u8; 3], Connectivity::Four).is_err());
    }

    #[test]
    fn empty_mask_has_no_components() {
        let mut labeler = ComponentLabeler::new(4, 4).unwrap();
        assert!(
            labeler
                .label(&[0.2f32; 16], Connectivity::Eight)
                .unwrap()
                .is_empty()
        );
        assert!(labeler.largest().is_none());
    }
}
