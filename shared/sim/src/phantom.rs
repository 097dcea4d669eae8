//! Parametric forearm phantom: skin surface, tissue layers, bone and vessels.
//!
//! # Phantom frame
//! Right-handed, metres. `y` runs along the arm axis from `y = 0` (elbow end) to
//! `y = length` (wrist end) and is the scan direction; `z` points up, out of the skin; `x` is
//! lateral across the arm with `x = 0` on the crest of the arm. The skin crest at `y = 0` is at
//! `z = 0`, so tissue has `z < 0`.
//!
//! The top of the arm is the upper half of an ellipse in every cross-section (lateral semi-axis
//! `a(y)`, vertical semi-axis `height_ratio * a(y)`), narrowing toward the wrist, plus smooth
//! Gaussian skin bumps. Depth below the skin is measured vertically; for the shallow slopes
//! under a probe that differs from the normal depth by well under 1 %.
//!
//! # Vessel ids
//! Stable small integers, the same in every frame, mask and dataset:
//! - [`SUPERFICIAL_ID`] = 1: superficial, radial-artery-like vessel (2-6 mm deep);
//! - [`DEEP_ID`] = 2: deeper, interosseous-like vessel (8-15 mm deep);
//! - [`BRANCH_ID`] = 3: branch that splits off vessel 1 at the bifurcation and diverges from it
//!   laterally (and slightly deeper) along the scan. It exists only distal of the split.

use nalgebra::{Point3, Unit, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use russ_core::validate::{Problems, Validate, key};
use serde::{Deserialize, Serialize};

use crate::error::{SimError, check};
use crate::noise::value_noise;

/// Id of the superficial (radial-like) vessel.
pub const SUPERFICIAL_ID: u8 = 1;
/// Id of the deep (interosseous-like) vessel.
pub const DEEP_ID: u8 = 2;
/// Id of the branch splitting off the superficial vessel.
pub const BRANCH_ID: u8 = 3;
/// Number of vessel instances in every phantom (ids 1..=3).
pub const VESSEL_COUNT: usize = 3;

const MM: f64 = 1e-3;
/// Beyond this fraction of the lateral semi-axis the ellipse is continued by its tangent, so the
/// surface and its normal stay finite and continuous on the flanks.
const FLANK_START: f64 = 0.95;
/// Vessel radii allowed, mm (the paper's limb vessels are 1.7-3.3 mm wide).
const VESSEL_RADIUS_RANGE_MM: (f64, f64) = (0.85, 1.65);

/// Placement of one vessel in the cross-section at `y = 0`.
#[derive(Debug, Clone, Copy, Deserialize, Serialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct VesselParams {
    /// Lateral position of the centre, mm (phantom `x`).
    pub lateral_mm: f64,
    /// Depth of the centre below the smooth skin surface, mm.
    pub depth_mm: f64,
    /// Lumen radius, mm, in [0.85, 1.65].
    pub radius_mm: f64,
}

impl Default for VesselParams {
    fn default() -> Self {
        VesselParams {
            lateral_mm: -6.0,
            depth_mm: 4.0,
            radius_mm: 1.25,
        }
    }
}

impl VesselParams {
    fn validate_depth(&self, at: &str, depth_range_mm: (f64, f64), problems: &mut Problems) {
        problems.range(key(at, "lateral_mm"), self.lateral_mm, -25.0, 25.0);
        problems.range(
            key(at, "depth_mm"),
            self.depth_mm,
            depth_range_mm.0,
            depth_range_mm.1,
        );
        problems.range(
            key(at, "radius_mm"),
            self.radius_mm,
            VESSEL_RADIUS_RANGE_MM.0,
            VESSEL_RADIUS_RANGE_MM.1,
        );
    }
}

/// Parameters of the arm phantom. Same parameters (including `seed`) give the same phantom.
#[derive(Debug, Clone, Deserialize, Serialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct PhantomParams {
    /// Seed of the bumps, wander, texture and speckle (rand_chacha / lattice hash).
    pub seed: u64,
    /// Length of the forearm segment along `y`, mm (>= 150).
    pub length_mm: f64,
    /// Lateral semi-axis of the cross-section at the elbow end, mm.
    pub radius_mm: f64,
    /// Vertical / lateral semi-axis ratio of the cross-section (flatness of the top), 1.
    /// 0.28 with 38 mm gives a crest curvature radius of about 136 mm.
    pub height_ratio: f64,
    /// Fractional narrowing of the arm from the elbow end to the wrist end, 1.
    pub radius_variation: f64,
    /// Peak height of the skin bumps, mm (negative bumps are dents).
    pub bump_height_mm: f64,
    /// Number of skin bumps on the segment.
    pub bump_count: usize,
    /// Epidermis + dermis thickness, mm.
    pub skin_thickness_mm: f64,
    /// Subcutaneous fat thickness, mm: the "BMI" knob.
    pub fat_thickness_mm: f64,
    /// Thickness of the bright muscle fascia under the fat, mm.
    pub fascia_thickness_mm: f64,
    /// Strength of the fibre striation texture in muscle and fat septa, 0 (none) to 1.
    pub muscle_texture: f64,
    /// Whether the phantom has a bone (radius-like) that casts an acoustic shadow.
    pub bone: bool,
    /// Depth of the bone axis below the smooth skin, mm.
    pub bone_depth_mm: f64,
    /// Bone radius, mm.
    pub bone_radius_mm: f64,
    /// Lateral position of the bone axis, mm.
    pub bone_lateral_mm: f64,
    /// Superficial vessel (id 1), depth 2-6 mm.
    pub superficial: VesselParams,
    /// Deep vessel (id 2), depth 8-15 mm.
    pub deep: VesselParams,
    /// Lumen radius of the branch (id 3), mm, in [0.85, 1.65].
    pub branch_radius_mm: f64,
    /// Position of the bifurcation along the arm as a fraction of the length, 1.
    pub bifurcation_fraction: f64,
    /// Lateral separation the branch reaches from its parent, mm (sign: direction in `x`).
    pub branch_separation_mm: f64,
    /// Length along `y` over which the branch diverges to its full separation, mm.
    pub branch_divergence_mm: f64,
    /// Amplitude of the slow lateral and depth wander of the vessel centre curves, mm.
    pub vessel_wander_mm: f64,
    /// Thickness of the bright vessel wall, mm.
    pub vessel_wall_mm: f64,
}

impl Default for PhantomParams {
    fn default() -> Self {
        PhantomParams {
            seed: 1,
            length_mm: 200.0,
            radius_mm: 38.0,
            height_ratio: 0.28,
            radius_variation: 0.12,
            bump_height_mm: 0.4,
            bump_count: 10,
            skin_thickness_mm: 1.5,
            fat_thickness_mm: 2.5,
            fascia_thickness_mm: 0.5,
            muscle_texture: 0.6,
            bone: true,
            bone_depth_mm: 28.0,
            bone_radius_mm: 6.0,
            bone_lateral_mm: 12.0,
            superficial: VesselParams {
                lateral_mm: -6.0,
                depth_mm: 4.0,
                radius_mm: 1.25,
            },
            deep: VesselParams {
                lateral_mm: 5.0,
                depth_mm: 11.0,
                radius_mm: 1.05,
            },
            branch_radius_mm: 0.95,
            bifurcation_fraction: 0.45,
            branch_separation_mm: -8.0,
            branch_divergence_mm: 50.0,
            vessel_wander_mm: 1.5,
            vessel_wall_mm: 0.35,
        }
    }
}

impl Validate for PhantomParams {
    fn validate(&self, at: &str, p: &mut Problems) {
        p.range(key(at, "length_mm"), self.length_mm, 150.0, 400.0);
        p.range(key(at, "radius_mm"), self.radius_mm, 20.0, 80.0);
        p.range(key(at, "height_ratio"), self.height_ratio, 0.1, 1.0);
        p.range(key(at, "radius_variation"), self.radius_variation, 0.0, 0.4);
        p.range(key(at, "bump_height_mm"), self.bump_height_mm, 0.0, 2.0);
        p.range(key(at, "bump_count"), self.bump_count, 0, 64);
        p.range(
            key(at, "skin_thickness_mm"),
            self.skin_thickness_mm,
            0.5,
            3.0,
        );
        p.range(
            key(at, "fat_thickness_mm"),
            self.fat_thickness_mm,
            0.5,
            15.0,
        );
        p.range(
            key(at, "fascia_thickness_mm"),
            self.fascia_thickness_mm,
            0.1,
            2.0,
        );
        p.range(key(at, "muscle_texture"), self.muscle_texture, 0.0, 1.0);
        p.range(key(at, "bone_depth_mm"), self.bone_depth_mm, 10.0, 60.0);
        p.range(key(at, "bone_radius_mm"), self.bone_radius_mm, 2.0, 15.0);
        p.range(
            key(at, "bone_lateral_mm"),
            self.bone_lateral_mm,
            -30.0,
            30.0,
        );
        if self.bone && self.bone_radius_mm >= self.bone_depth_mm - 3.0 {
            p.push(
                key(at, "bone_radius_mm"),
                self.bone_radius_mm,
                "at least 3 mm less than bone_depth_mm",
            );
        }
        self.superficial
            .validate_depth(&key(at, "superficial"), (2.0, 6.0), p);
        self.deep.validate_depth(&key(at, "deep"), (8.0, 15.0), p);
        p.range(
            key(at, "branch_radius_mm"),
            self.branch_radius_mm,
            VESSEL_RADIUS_RANGE_MM.0,
            VESSEL_RADIUS_RANGE_MM.1,
        );
        p.range(
            key(at, "bifurcation_fraction"),
            self.bifurcation_fraction,
            0.1,
            0.9,
        );
        p.range(
            key(at, "branch_separation_mm"),
            self.branch_separation_mm,
            -20.0,
            20.0,
        );
        p.range(
            key(at, "branch_divergence_mm"),
            self.branch_divergence_mm,
            10.0,
            200.0,
        );
        p.range(key(at, "vessel_wander_mm"), self.vessel_wander_mm, 0.0, 5.0);
        p.range(key(at, "vessel_wall_mm"), self.vessel_wall_mm, 0.1, 1.0);
    }
}

/// Tissue class at a point.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Tissue {
    /// Above the skin or beyond the ends of the segment.
    Air,
    /// Epidermis and dermis.
    Skin,
    /// Subcutaneous fat.
    Fat,
    /// Muscle fascia (bright band).
    Fascia,
    /// Muscle.
    Muscle,
    /// Outer shell of the bone (very bright, strongly attenuating).
    BoneCortex,
    /// Inside the bone (in the acoustic shadow).
    Bone,
    /// Wall of the vessel with this id.
    VesselWall(u8),
    /// Lumen (blood) of the vessel with this id.
    Lumen(u8),
}

/// A smooth Gaussian bump (or dent) on the skin.
#[derive(Debug, Clone, Copy)]
struct Bump {
    x_m: f64,
    y_m: f64,
    inv_two_sigma2: f64,
    height_m: f64,
}

/// The skin surface: elliptic cross-section narrowing along the arm, plus bumps.
#[derive(Debug, Clone)]
pub struct SkinSurface {
    length_m: f64,
    radius_m: f64,
    height_ratio: f64,
    radius_variation: f64,
    /// Slow bulge of the radius along the arm (muscle belly), fraction and phase.
    bulge: f64,
    bulge_phase: f64,
    bumps: Vec<Bump>,
    crest_m: f64,
}

impl SkinSurface {
    /// Lateral semi-axis of the cross-section at `y`, m.
    fn semi_axis_m(&self, y: f64) -> f64 {
        let s = y / self.length_m;
        self.radius_m
            * (1.0 - self.radius_variation * s)
            * (1.0 + self.bulge * (std::f64::consts::TAU * 0.7 * s + self.bulge_phase).sin())
    }

    /// Height of the smooth surface (no bumps), m. Defined for every `(x, y)`.
    pub fn smooth_height_m(&self, x: f64, y: f64) -> f64 {
        let a = self.semi_axis_m(y);
        let b = self.height_ratio * a;
        let u = (x / a).abs();
        let top = if u <= FLANK_START {
            b * (1.0 - u * u).sqrt()
        } else {
            let root = (1.0 - FLANK_START * FLANK_START).sqrt();
            let slope = -b * FLANK_START / (a * root);
            b * root + slope * (u - FLANK_START) * a
        };
        top - self.crest_m
    }

    /// Height of the skin at `(x, y)`, m; `None` beyond the ends of the segment.
    pub fn height_m(&self, x: f64, y: f64) -> Option<f64> {
        if !(0.0..=self.length_m).contains(&y) {
            return None;
        }
        let mut bumps = 0.0;
        for b in &self.bumps {
            let e = ((x - b.x_m).powi(2) + (y - b.y_m).powi(2)) * b.inv_two_sigma2;
            // Beyond 4 sigma a bump adds < 3.4e-4 of its height (< 0.3 um): skip the exp.
            if e < 8.0 {
                bumps += b.height_m * (-e).exp();
            }
        }
        Some(self.smooth_height_m(x, y) + bumps)
    }

    /// Outward unit normal of the skin at `(x, y)`; `None` beyond the ends of the segment.
    pub fn normal(&self, x: f64, y: f64) -> Option<Unit<Vector3<f64>>> {
        // Forward differences over 0.05 mm (backward at the wrist end): the surface curves over
        // millimetres, so the slope error is far below what the contact model resolves.
        let e = 0.05 * MM;
        let h = self.height_m(x, y)?;
        let dx = (self.height_m(x + e, y)? - h) / e;
        let ey = if y + e <= self.length_m { e } else { -e };
        let dy = (self.height_m(x, y + ey)? - h) / ey;
        Some(Unit::new_normalize(Vector3::new(-dx, -dy, 1.0)))
    }

    /// Outward unit normal of the smooth surface (no bumps), used to orient a resting probe:
    /// the 38 mm probe face bridges bumps that are much narrower than itself.
    pub fn smooth_normal(&self, x: f64, y: f64) -> Unit<Vector3<f64>> {
        let e = 0.05 * MM;
        let dx = (self.smooth_height_m(x + e, y) - self.smooth_height_m(x - e, y)) / (2.0 * e);
        let dy = (self.smooth_height_m(x, y + e) - self.smooth_height_m(x, y - e)) / (2.0 * e);
        Unit::new_normalize(Vector3::new(-dx, -dy, 1.0))
    }

    /// Length of the segment, m.
    pub fn length_m(&self) -> f64 {
        self.length_m
    }
}

/// How a branch departs from its parent's centre curve.
#[derive(Debug, Clone, Copy)]
struct BranchOffset {
    y_split_m: f64,
    separation_m: f64,
    divergence_m: f64,
    extra_depth_m: f64,
}

/// One vessel: a tube of constant radius around a smooth centre curve parametrised by `y`.
#[derive(Debug, Clone)]
pub struct Vessel {
    /// Stable instance id (see the module doc).
    pub id: u8,
    /// Lumen radius, m.
    pub radius_m: f64,
    /// Wall thickness, m.
    pub wall_m: f64,
    y_start_m: f64,
    y_end_m: f64,
    lateral_m: f64,
    depth_m: f64,
    wander_m: f64,
    wander_period_m: f64,
    wander_phase: f64,
    depth_phase: f64,
    branch: Option<BranchOffset>,
}

impl Vessel {
    /// Range of `y` over which the vessel exists, m.
    pub fn y_range_m(&self) -> (f64, f64) {
        (self.y_start_m, self.y_end_m)
    }

    /// Lateral position and depth below the smooth skin of the centre at `y`, m.
    fn lateral_and_depth_m(&self, y: f64) -> (f64, f64) {
        let w = std::f64::consts::TAU * y / self.wander_period_m;
        let mut x = self.lateral_m + self.wander_m * (w + self.wander_phase).sin();
        let mut d = self.depth_m + 0.4 * self.wander_m * (0.6 * w + self.depth_phase).sin();
        if let Some(b) = self.branch {
            let s = ((y - b.y_split_m) / b.divergence_m).clamp(0.0, 1.0);
            // Smoothstep: the branch leaves its parent tangentially, as a real bifurcation does.
            let ease = s * s * (3.0 - 2.0 * s);
            x += b.separation_m * ease;
            d += b.extra_depth_m * ease;
        }
        (x, d)
    }

    /// Centre of the vessel at `y` in the phantom frame, m; `None` where the vessel does not exist.
    pub fn centre_m(&self, skin: &SkinSurface, y: f64) -> Option<Point3<f64>> {
        if !(self.y_start_m..=self.y_end_m).contains(&y) {
            return None;
        }
        let (x, d) = self.lateral_and_depth_m(y);
        Some(Point3::new(x, y, skin.smooth_height_m(x, y) - d))
    }

    /// Unit tangent of the centre curve at `y` (pointing toward increasing `y`).
    pub fn tangent(&self, skin: &SkinSurface, y: f64) -> Unit<Vector3<f64>> {
        let e = 0.1 * MM;
        let at = |y: f64| {
            let (x, d) = self.lateral_and_depth_m(y);
            Vector3::new(x, y, skin.smooth_height_m(x, y) - d)
        };
        Unit::new_normalize(at(y + e) - at(y - e))
    }

    /// Distance of `p` from the centre curve, m, using the curve's local tangent at `p.y`
    /// (exact for a straight tube; the curves bend over tens of mm, so the error is negligible
    /// within a few radii). `None` where the vessel does not exist.
    pub fn distance_m(&self, skin: &SkinSurface, p: &Point3<f64>) -> Option<f64> {
        let c = self.centre_m(skin, p.y)?;
        let t = self.tangent(skin, p.y);
        let q = p - c;
        let along = q.dot(&t);
        Some((q.norm_squared() - along * along).max(0.0).sqrt())
    }
}

/// A straight bone along the arm.
#[derive(Debug, Clone, Copy)]
pub struct Bone {
    /// Lateral position of the axis, m.
    pub lateral_m: f64,
    /// Depth of the axis below the smooth skin, m.
    pub depth_m: f64,
    /// Radius, m.
    pub radius_m: f64,
    /// Thickness of the bright cortex shell, m.
    pub cortex_m: f64,
}

/// Thickness of the tissue layers at one point of the arm, m.
#[derive(Debug, Clone, Copy)]
pub struct Layers {
    pub skin_m: f64,
    pub fat_m: f64,
    pub fascia_m: f64,
}

impl Layers {
    /// Layer tissue at `depth_m` below the skin (ignoring vessels and bone).
    #[inline]
    pub fn tissue_at_depth(&self, depth_m: f64) -> Tissue {
        if depth_m < 0.0 {
            Tissue::Air
        } else if depth_m < self.skin_m {
            Tissue::Skin
        } else if depth_m < self.skin_m + self.fat_m {
            Tissue::Fat
        } else if depth_m < self.skin_m + self.fat_m + self.fascia_m {
            Tissue::Fascia
        } else {
            Tissue::Muscle
        }
    }
}

/// The arm phantom, built once from [`PhantomParams`]; all queries are read-only.
#[derive(Debug, Clone)]
pub struct Phantom {
    params: PhantomParams,
    skin: SkinSurface,
    vessels: Vec<Vessel>,
    bone: Option<Bone>,
    fat_phase: (f64, f64),
    texture_seed: u64,
    speckle_seed: u64,
}

impl Phantom {
    /// Builds the phantom; invalid parameters give [`SimError::InvalidParams`] naming each key.
    pub fn new(params: &PhantomParams) -> Result<Phantom, SimError> {
        let mut problems = Problems::default();
        params.validate("phantom", &mut problems);
        check(problems)?;
        let mut rng = ChaCha8Rng::seed_from_u64(params.seed);
        let tau = std::f64::consts::TAU;
        let length_m = params.length_mm * MM;
        let radius_m = params.radius_mm * MM;
        let bumps = (0..params.bump_count)
            .map(|_| {
                let sigma = rng.random_range(4.0..12.0) * MM;
                let sign = if rng.random_bool(0.75) { 1.0 } else { -1.0 };
                Bump {
                    x_m: rng.random_range(-0.7..0.7) * radius_m,
                    y_m: rng.random_range(0.0..length_m),
                    inv_two_sigma2: 1.0 / (2.0 * sigma * sigma),
                    height_m: sign * params.bump_height_mm * MM * rng.random_range(0.4..1.0),
                }
            })
            .collect();
        let mut skin = SkinSurface {
            length_m,
            radius_m,
            height_ratio: params.height_ratio,
            radius_variation: params.radius_variation,
            bulge: 0.03,
            bulge_phase: rng.random_range(0.0..tau),
            bumps,
            crest_m: 0.0,
        };
        skin.crest_m = skin.smooth_height_m(0.0, 0.0);

        let wander_m = params.vessel_wander_mm * MM;
        let wall_m = params.vessel_wall_mm * MM;
        let mut vessel = |id: u8, v: &VesselParams, y_start_m: f64| Vessel {
            id,
            radius_m: v.radius_mm * MM,
            wall_m,
            y_start_m,
            y_end_m: length_m,
            lateral_m: v.lateral_mm * MM,
            depth_m: v.depth_mm * MM,
            wander_m,
            wander_period_m: rng.random_range(90.0..160.0) * MM,
            wander_phase: rng.random_range(0.0..tau),
            depth_phase: rng.random_range(0.0..tau),
            branch: None,
        };
        let superficial = vessel(SUPERFICIAL_ID, &params.superficial, 0.0);
        let deep = vessel(DEEP_ID, &params.deep, 0.0);
        let y_split_m = params.bifurcation_fraction * length_m;
        let branch = Vessel {
            id: BRANCH_ID,
            radius_m: params.branch_radius_mm * MM,
            y_start_m: y_split_m,
            branch: Some(BranchOffset {
                y_split_m,
                separation_m: params.branch_separation_mm * MM,
                divergence_m: params.branch_divergence_mm * MM,
                extra_depth_m: 1.5 * MM,
            }),
            ..superficial.clone()
        };
        let bone = params.bone.then_some(Bone {
            lateral_m: params.bone_lateral_mm * MM,
            depth_m: params.bone_depth_mm * MM,
            radius_m: params.bone_radius_mm * MM,
            cortex_m: 0.8 * MM,
        });
        let fat_phase = (rng.random_range(0.0..tau), rng.random_range(0.0..tau));
        let texture_seed = rng.random();
        let speckle_seed = rng.random();
        Ok(Phantom {
            params: params.clone(),
            skin,
            vessels: vec![superficial, deep, branch],
            bone,
            fat_phase,
            texture_seed,
            speckle_seed,
        })
    }

    /// The parameters this phantom was built from.
    pub fn params(&self) -> &PhantomParams {
        &self.params
    }

    /// The skin surface.
    pub fn skin(&self) -> &SkinSurface {
        &self.skin
    }

    /// Skin height at `(x, y)`, m; `None` beyond the segment ends.
    pub fn skin_height_m(&self, x: f64, y: f64) -> Option<f64> {
        self.skin.height_m(x, y)
    }

    /// Outward skin normal at `(x, y)`; `None` beyond the segment ends.
    pub fn skin_normal(&self, x: f64, y: f64) -> Option<Unit<Vector3<f64>>> {
        self.skin.normal(x, y)
    }

    /// All vessels, ordered by id.
    pub fn vessels(&self) -> &[Vessel] {
        &self.vessels
    }

    /// The vessel with this id, if there is one.
    pub fn vessel(&self, id: u8) -> Option<&Vessel> {
        self.vessels.iter().find(|v| v.id == id)
    }

    /// Centre of vessel `id` at `y`, m; `None` for an unknown id or where it does not exist.
    pub fn vessel_centre_m(&self, id: u8, y: f64) -> Option<Point3<f64>> {
        self.vessel(id)?.centre_m(&self.skin, y)
    }

    /// The bone, if the phantom has one.
    pub fn bone(&self) -> Option<&Bone> {
        self.bone.as_ref()
    }

    /// Layer thicknesses at `(x, y)`. The fat thickness varies by +/-25 % in a smooth pattern.
    pub fn layers(&self, x: f64, y: f64) -> Layers {
        let tau = std::f64::consts::TAU;
        let wave = (tau * x / (22.0 * MM) + self.fat_phase.0).sin()
            * (tau * y / (37.0 * MM) + self.fat_phase.1).sin();
        Layers {
            skin_m: self.params.skin_thickness_mm * MM,
            fat_m: self.params.fat_thickness_mm * MM * (1.0 + 0.25 * wave),
            fascia_m: self.params.fascia_thickness_mm * MM,
        }
    }

    /// Height `z` of the bone axis at `y`, m, if the phantom has a bone.
    pub fn bone_axis_z_m(&self, y: f64) -> Option<f64> {
        let b = self.bone.as_ref()?;
        Some(self.skin.smooth_height_m(b.lateral_m, y) - b.depth_m)
    }

    /// Bone tissue at `p` (cortex or interior), if `p` is inside the bone.
    pub fn bone_at(&self, p: &Point3<f64>) -> Option<Tissue> {
        self.bone_at_axis(p, self.bone_axis_z_m(p.y)?)
    }

    /// [`Phantom::bone_at`] with the axis height at `p.y` already known (the renderer
    /// evaluates it once per knot of a scan line, not per pixel).
    #[inline]
    pub fn bone_at_axis(&self, p: &Point3<f64>, axis_z: f64) -> Option<Tissue> {
        let b = self.bone.as_ref()?;
        let r = ((p.x - b.lateral_m).powi(2) + (p.z - axis_z).powi(2)).sqrt();
        if r < b.radius_m - b.cortex_m {
            Some(Tissue::Bone)
        } else if r < b.radius_m {
            Some(Tissue::BoneCortex)
        } else {
            None
        }
    }

    /// Tissue class at a point of the phantom frame (m). Vessels take precedence over bone,
    /// bone over the layers.
    pub fn tissue_at(&self, p: &Point3<f64>) -> Tissue {
        let Some(h) = self.skin.height_m(p.x, p.y) else {
            return Tissue::Air;
        };
        let depth = h - p.z;
        if depth < 0.0 {
            return Tissue::Air;
        }
        for v in &self.vessels {
            if let Some(d) = v.distance_m(&self.skin, p) {
                if d < v.radius_m {
                    return Tissue::Lumen(v.id);
                }
                if d < v.radius_m + v.wall_m {
                    return Tissue::VesselWall(v.id);
                }
            }
        }
        if let Some(t) = self.bone_at(p) {
            return t;
        }
        self.layers(p.x, p.y).tissue_at_depth(depth)
    }

    /// Seed of the scatterer lattice.
    pub(crate) fn speckle_seed(&self) -> u64 {
        self.speckle_seed
    }
}

/// Echo structure of one layer, as it appears in B-mode: bands roughly parallel to the skin
/// (muscle fascicle bundles, fat lobules) of different brightness, separated by thin bright
/// connective-tissue sheets (perimysium and intermuscular fascia, fat septa) that are wavy and
/// broken into segments of random brightness. So the layer is mostly dark with sparse bright
/// lines, and neighbouring bands differ, as real muscle and fat do.
#[derive(Debug, Clone, Copy)]
struct Sheets {
    /// Mean distance between sheets along the depth, m.
    spacing_m: f64,
    /// Half thickness of a sheet (the brightness falls to 0 there), m.
    half_width_m: f64,
    /// Depth excursion of the sheets, in sheet spacings, and its lateral / along-arm scales, m.
    warp: f64,
    warp_scale_m: [f64; 2],
    /// Lateral / along-arm length of the bright segments of a sheet and of the brightness
    /// patches of a band, m.
    segment_scale_m: [f64; 2],
    /// Fraction of a sheet's length that is bright, 0..1.
    fill: f32,
    /// Peak amplitude added on a sheet at full texture strength, times the layer echogenicity.
    gain: f32,
    /// Brightness spread of the bands between sheets: a band's amplitude is
    /// `2^(band_contrast * n)` with `n` smooth noise in about [-0.5, 0.5], at full strength.
    band_contrast: f32,
    /// `1 / spacing_m` and `spacing_m / half_width_m`, so that the per-pixel lookup multiplies
    /// instead of dividing (see [`Sheets::derived`]).
    sheets_per_m: f64,
    spacings_per_half_width: f64,
}

impl Sheets {
    /// Fills in the derived reciprocals (at compile time for the constants below).
    const fn derived(self) -> Sheets {
        Sheets {
            sheets_per_m: 1.0 / self.spacing_m,
            spacings_per_half_width: self.spacing_m / self.half_width_m,
            ..self
        }
    }
}

const MUSCLE_SHEETS: Sheets = Sheets {
    spacing_m: 2.2 * MM,
    half_width_m: 0.3 * MM,
    warp: 0.6,
    warp_scale_m: [8.0 * MM, 25.0 * MM],
    segment_scale_m: [5.0 * MM, 12.0 * MM],
    fill: 0.4,
    gain: 30.0,
    band_contrast: 2.0,
    sheets_per_m: 0.0,
    spacings_per_half_width: 0.0,
}
.derived();

const FAT_SHEETS: Sheets = Sheets {
    spacing_m: 1.0 * MM,
    half_width_m: 0.2 * MM,
    warp: 1.0,
    warp_scale_m: [3.0 * MM, 10.0 * MM],
    segment_scale_m: [2.0 * MM, 6.0 * MM],
    fill: 0.35,
    gain: 20.0,
    band_contrast: 1.5,
    sheets_per_m: 0.0,
    spacings_per_half_width: 0.0,
}
.derived();

/// Layers that carry sheets, in the order of [`LineTexture`]'s per-layer state.
const SHEET_LAYERS: [(Tissue, Sheets); 2] =
    [(Tissue::Fat, FAT_SHEETS), (Tissue::Muscle, MUSCLE_SHEETS)];

/// Per-layer state of [`LineTexture`]: the sheets' depth offset at the current scan-line
/// position (in spacings), the brightness of the sheet last looked up and the amplitude of the
/// band last looked up.
#[derive(Debug, Clone, Copy, Default)]
struct SheetState {
    offset: f64,
    sheet: i64,
    brightness: f32,
    band: i64,
    band_amplitude: f32,
}

/// The echo texture along one scan line: a factor on the tissue echogenicity, around 1 for the
/// tissue background, larger on connective-tissue sheets and fibre streaks (fat, muscle).
///
/// Sheets are functions of the depth below the skin and of the lateral and along-arm position,
/// which changes slowly along a scan line, so [`LineTexture::move_to`] evaluates everything
/// that depends on the position once per few rows and [`LineTexture::factor`] does a few
/// multiplications per pixel. Everything is a function of phantom coordinates: frames at nearby
/// poses see the same sheets.
#[derive(Debug, Clone)]
pub struct LineTexture {
    seed: u64,
    strength: f32,
    x_m: f64,
    y_m: f64,
    layers: [SheetState; 2],
}

impl LineTexture {
    /// Texture of `phantom`, positioned at `(x_m, y_m)` (phantom frame, m).
    pub fn new(phantom: &Phantom, x_m: f64, y_m: f64) -> LineTexture {
        let mut texture = LineTexture {
            seed: phantom.texture_seed,
            strength: phantom.params.muscle_texture as f32,
            x_m,
            y_m,
            layers: [SheetState::default(); 2],
        };
        texture.move_to(x_m, y_m);
        texture
    }

    /// Moves the scan line's reference position (phantom `x`, `y`, m).
    pub fn move_to(&mut self, x_m: f64, y_m: f64) {
        self.x_m = x_m;
        self.y_m = y_m;
        for (k, ((_, sheets), state)) in SHEET_LAYERS.iter().zip(&mut self.layers).enumerate() {
            let warp = value_noise(
                self.seed ^ k as u64,
                [
                    x_m / sheets.warp_scale_m[0],
                    y_m / sheets.warp_scale_m[1],
                    0.0,
                ],
            );
            *state = SheetState {
                offset: sheets.warp * warp as f64,
                // No index is this small: the first lookups refresh the brightness.
                sheet: i64::MIN,
                brightness: 0.0,
                band: i64::MIN,
                band_amplitude: 1.0,
            };
        }
    }

    /// Echogenicity factor of `tissue` at `depth_m` below the skin on this scan line.
    #[inline]
    pub fn factor(&mut self, tissue: Tissue, depth_m: f64) -> f32 {
        let k = match tissue {
            Tissue::Fat => 0,
            Tissue::Muscle => 1,
            _ => return 1.0,
        };
        let sheets = &SHEET_LAYERS[k].1;
        let noise = |purpose: u64, index: i64| {
            value_noise(
                self.seed ^ purpose ^ (index as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15),
                [
                    self.x_m / sheets.segment_scale_m[0],
                    self.y_m / sheets.segment_scale_m[1],
                    k as f64,
                ],
            )
        };
        let state = &mut self.layers[k];
        let u = depth_m * sheets.sheets_per_m + state.offset;
        let band = (u as i64) - (u < 0.0) as i64;
        if band != state.band {
            let n = noise(0xBA4D, band);
            state.band = band;
            state.band_amplitude = (self.strength * sheets.band_contrast * n).exp2();
        }
        // Nearest sheet (band boundary) and the distance to it in half widths.
        let nearest = band + (u - band as f64 >= 0.5) as i64;
        let distance = (u - nearest as f64).abs() * sheets.spacings_per_half_width;
        let profile = (1.0 - distance as f32).max(0.0);
        if profile == 0.0 {
            return state.band_amplitude;
        }
        if nearest != state.sheet {
            let n = noise(0x5EE7, nearest);
            // The noise is symmetric about 0 with most of its mass within +/-0.5: the
            // threshold keeps `fill` of the sheet's length bright.
            let threshold = 0.5 - sheets.fill;
            state.sheet = nearest;
            state.brightness = ((n - threshold) * 2.5).clamp(0.0, 1.0);
        }
        state.band_amplitude + self.strength * sheets.gain * state.brightness * profile * profile
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn surface_and_tissue_queries() {
        let ph = Phantom::new(&PhantomParams::default()).unwrap();
        let h = ph.skin_height_m(0.0, 0.05).unwrap();
        assert!(h.abs() < 3e-3, "crest near z = 0, got {h}");
        assert!(ph.skin_height_m(0.0, -0.01).is_none());
        let n = ph.skin_normal(0.02, 0.05).unwrap();
        assert!(n.x > 0.0 && n.z > 0.9, "flank normal leans outward: {n:?}");
        let c = ph.vessel_centre_m(SUPERFICIAL_ID, 0.05).unwrap();
        assert_eq!(ph.tissue_at(&c), Tissue::Lumen(SUPERFICIAL_ID));
        let above = Point3::new(0.0, 0.05, h + 1e-3);
        assert_eq!(ph.tissue_at(&above), Tissue::Air);
        let in_skin = Point3::new(0.0, 0.05, h - 0.5e-3);
        assert_eq!(ph.tissue_at(&in_skin), Tissue::Skin);
        assert!(ph.vessel_centre_m(BRANCH_ID, 0.02).is_none());
        assert!(ph.vessel_centre_m(BRANCH_ID, 0.15).is_some());
    }

    #[test]
    fn branch_diverges_from_parent() {
        let ph = Phantom::new(&PhantomParams::default()).unwrap();
        let y_split = 0.45 * 0.2;
        let at_split = ph.vessel_centre_m(BRANCH_ID, y_split).unwrap();
        let parent = ph.vessel_centre_m(SUPERFICIAL_ID, y_split).unwrap();
        assert!((at_split - parent).norm() < 1e-6);
        let later = ph.vessel_centre_m(BRANCH_ID, y_split + 0.06).unwrap();
        let parent_later = ph.vessel_centre_m(SUPERFICIAL_ID, y_split + 0.06).unwrap();
        assert!((later.x - parent_later.x).abs() > 7e-3);
    }

    #[test]
    fn invalid_params_name_the_key() {
        let params = PhantomParams {
            length_mm: 100.0,
            deep: VesselParams {
                radius_mm: 3.0,
                ..PhantomParams::default().deep
            },
            ..PhantomParams::default()
        };
        let err = Phantom::new(&params).unwrap_err().to_string();
        assert!(err.contains("phantom.length_mm"), "{err}");
        assert!(err.contains("phantom.deep.radius_mm"), "{err}");
    }

    #[test]
    fn same_seed_same_phantom() {
        let a = Phantom::new(&PhantomParams::default()).unwrap();
        let b = Phantom::new(&PhantomParams::default()).unwrap();
        let c = Phantom::new(&PhantomParams {
            seed: 2,
            ..PhantomParams::default()
        })
        .unwrap();
        let p = (0.003, 0.1);
        assert_eq!(a.skin_height_m(p.0, p.1), b.skin_height_m(p.0, p.1));
        assert_ne!(a.skin_height_m(p.0, p.1), c.skin_height_m(p.0, p.1));
    }
}
