//! Behaviour tests of the simulator: geometry of the rendered lumens, determinism, contact
//! loss under tilt, the contact model, sweeps, the dataset writer and the realism check.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use russ_sim::image::{GrayImage, write_png_gray};
use russ_sim::{
    BRANCH_ID, ContactModel, ContactParams, DEEP_ID, FrameTruth, Phantom, PhantomParams,
    ProbeParams, RenderParams, RenderScratch, SUPERFICIAL_ID, SimError, Sweep, SweepParams, Twist,
    render, resting_pose,
};

const MM: f64 = 1e-3;

fn phantom(seed: u64) -> Phantom {
    Phantom::new(&PhantomParams {
        seed,
        ..PhantomParams::default()
    })
    .unwrap()
}

/// Upright probe (rotation pi about phantom y), image plane exactly `y = y0`, face centre
/// `press` below the skin at `(x0, y0)`.
fn upright_pose(ph: &Phantom, x0: f64, y0: f64, press: f64) -> Isometry3<f64> {
    let h = ph.skin_height_m(x0, y0).unwrap();
    Isometry3::from_parts(
        Translation3::new(x0, y0, h - press),
        UnitQuaternion::from_axis_angle(&Vector3::y_axis(), std::f64::consts::PI),
    )
}

struct Rendered {
    frame: Vec<u8>,
    truth: FrameTruth,
}

fn render_at(ph: &Phantom, pose: &Isometry3<f64>) -> Rendered {
    let probe = ProbeParams::default();
    let mut scratch = RenderScratch::new(&probe, &RenderParams::default()).unwrap();
    let mut truth = FrameTruth::new(&probe);
    let mut frame = vec![0u8; probe.width_px * probe.height_px];
    render(ph, pose, &mut frame, &mut truth, &mut scratch).unwrap();
    Rendered { frame, truth }
}

#[test]
fn lumen_lies_where_centre_curve_projects_and_is_dark() {
    let ph = phantom(1);
    let y0 = 0.12; // past the bifurcation: all three vessels in view
    let pose = upright_pose(&ph, -MM, y0, 2.0 * MM);
    let r = render_at(&ph, &pose);
    let probe = ProbeParams::default();
    let ids: Vec<u8> = r.truth.vessels().iter().map(|v| v.id).collect();
    assert_eq!(ids, vec![SUPERFICIAL_ID, DEEP_ID, BRANCH_ID]);
    for (slot, v) in r.truth.vessels().iter().enumerate() {
        // Independent projection: the image plane is y = y0, probe x = -phantom x.
        let c = ph.vessel_centre_m(v.id, y0).unwrap();
        let local = pose.inverse() * c;
        let err = ((v.centroid_mm[0] - local.x / MM).powi(2)
            + (v.centroid_mm[1] - local.z / MM).powi(2))
        .sqrt();
        assert!(err < 0.1, "vessel {} centroid off by {err:.3} mm", v.id);
        let radius_mm = ph.vessel(v.id).unwrap().radius_m / MM;
        let expected_area = std::f64::consts::PI * radius_mm * radius_mm;
        assert!((v.area_mm2 / expected_area - 1.0).abs() < 0.1, "{v:?}");

        // Dark lumen: mean inside the mask versus a ring 0.5-1.5 mm outside the wall.
        let mask = r.truth.mask(slot);
        let (cx, cz) = (local.x / MM, local.z / MM);
        let outer = radius_mm + ph.params().vessel_wall_mm;
        let (mut inside, mut n_in, mut ring, mut n_ring) = (0.0, 0, 0.0, 0);
        for row in 0..probe.height_px {
            for col in 0..probe.width_px {
                let (x, z) = probe.px_to_mm(col as f64 + 0.5, row as f64 + 0.5);
                let d = (x - cx).hypot(z - cz);
                let value = r.frame[row * probe.width_px + col] as f64;
                if mask[row * probe.width_px + col] == 1 {
                    assert!(d < radius_mm + 0.1, "mask pixel {d:.2} mm from centre");
                    inside += value;
                    n_in += 1;
                } else if d > outer + 0.5 && d < outer + 1.5 {
                    ring += value;
                    n_ring += 1;
                }
            }
        }
        let (inside, ring) = (inside / n_in as f64, ring / n_ring as f64);
        assert!(
            inside < 0.5 * ring,
            "vessel {}: lumen mean {inside:.1} vs ring {ring:.1}",
            v.id
        );
    }
}

#[test]
fn same_seed_same_frame_different_seed_differs() {
    let pose = upright_pose(&phantom(5), 0.0, 0.08, 2.0 * MM);
    let a = render_at(&phantom(5), &pose);
    let b = render_at(&phantom(5), &pose);
    assert_eq!(a.frame, b.frame);
    let c = render_at(&phantom(6), &pose);
    let differing = a.frame.iter().zip(&c.frame).filter(|(x, y)| x != y).count();
    assert!(
        differing > a.frame.len() / 2,
        "only {differing} pixels differ"
    );
}

/// Pearson correlation of the speckle of two frames (rows of `width` pixels): each row's mean
/// is removed first, so the depth profile that attenuation and TGC give every frame alike does
/// not count as correlated speckle.
fn speckle_correlation(a: &[u8], b: &[u8], width: usize) -> f64 {
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (ra, rb) in a.chunks(width).zip(b.chunks(width)) {
        let mean = |r: &[u8]| r.iter().map(|&v| v as f64).sum::<f64>() / r.len() as f64;
        let (ma, mb) = (mean(ra), mean(rb));
        for (&x, &y) in ra.iter().zip(rb) {
            let (x, y) = (x as f64 - ma, y as f64 - mb);
            sab += x * y;
            saa += x * x;
            sbb += y * y;
        }
    }
    sab / (saa * sbb).sqrt()
}

#[test]
fn speckle_is_fixed_in_the_phantom() {
    // No texture and no bone: what is left below the vessels is speckle alone.
    let ph = Phantom::new(&PhantomParams {
        muscle_texture: 0.0,
        bone: false,
        ..PhantomParams::default()
    })
    .unwrap();
    let w = ProbeParams::default().width_px;
    let muscle = |r: &Rendered| r.frame[120 * w..200 * w].to_vec();
    let a = render_at(&ph, &upright_pose(&ph, 0.0, 0.08, 2.0 * MM));
    let near = render_at(&ph, &upright_pose(&ph, 0.0, 0.08 + 0.03 * MM, 2.0 * MM));
    let far = render_at(&ph, &upright_pose(&ph, 0.0, 0.08 + 3.0 * MM, 2.0 * MM));
    let (c_near, c_far) = (
        speckle_correlation(&muscle(&a), &muscle(&near), w),
        speckle_correlation(&muscle(&a), &muscle(&far), w),
    );
    assert!(c_near > 0.9, "adjacent frames decorrelated: {c_near:.3}");
    assert!(
        c_far < 0.3,
        "speckle 3 mm away still correlates: {c_far:.3}"
    );
}

fn column_means(frame: &[u8], cols: std::ops::Range<usize>) -> f64 {
    let w = ProbeParams::default().width_px;
    let h = frame.len() / w;
    let sum: f64 = (0..h)
        .flat_map(|row| cols.clone().map(move |col| frame[row * w + col] as f64))
        .sum();
    sum / (h * cols.len()) as f64
}

#[test]
fn tilt_darkens_only_the_lifted_side() {
    let ph = phantom(1);
    let level = resting_pose(&ph, 0.0, 0.07, [0.0, 1.0], 2.0 * MM, 0.0).unwrap();
    // Positive tilt lifts the probe's +x edge: the high columns.
    let tilted = resting_pose(&ph, 0.0, 0.07, [0.0, 1.0], 2.0 * MM, 7f64.to_radians()).unwrap();
    let a = render_at(&ph, &level);
    let b = render_at(&ph, &tilted);
    assert!(a.truth.contact().iter().all(|&c| c == 1.0));
    let contact = b.truth.contact();
    assert!(
        contact[..128].iter().all(|&c| c == 1.0),
        "pressed side lost contact"
    );
    assert!(
        contact[230..].iter().all(|&c| c == 0.0),
        "lifted edge still touching"
    );
    let lifted = (
        column_means(&a.frame, 230..256),
        column_means(&b.frame, 230..256),
    );
    let pressed = (
        column_means(&a.frame, 0..100),
        column_means(&b.frame, 0..100),
    );
    assert!(lifted.1 < 0.25 * lifted.0, "lifted side {lifted:?}");
    assert!(
        (pressed.1 / pressed.0 - 1.0).abs() < 0.2,
        "pressed side changed: {pressed:?}"
    );
}

#[test]
fn contact_force_grows_with_penetration_and_vanishes_when_lifted() {
    let ph = phantom(1);
    let model = ContactModel::new(&ProbeParams::default(), &ContactParams::default()).unwrap();
    let still = Twist::default();
    let mut previous = 0.0;
    for press_mm in [0.5, 1.0, 2.0, 3.0, 4.0] {
        let pose = resting_pose(&ph, 0.0, 0.1, [0.0, 1.0], press_mm * MM, 0.0).unwrap();
        let s = model.wrench(&ph, &pose, &still);
        assert!(s.normal_force_n > previous, "{press_mm} mm: {s:?}");
        assert!(
            s.force_n.z > 0.95 * s.force_n.norm(),
            "skin pushes the probe up"
        );
        previous = s.normal_force_n;
    }
    assert!((1.0..15.0).contains(&previous), "4 mm gives {previous} N");
    let lifted = resting_pose(&ph, 0.0, 0.1, [0.0, 1.0], -MM, 0.0).unwrap();
    let s = model.wrench(&ph, &lifted, &still);
    assert_eq!(s.normal_force_n, 0.0);
    assert_eq!(s.force_n, Vector3::zeros());
    assert_eq!(s.contact_fraction, 0.0);
    assert!(s.max_penetration_m < 0.0);

    // Sliding along +y: friction opposes it; pressing in: damping adds force.
    let pose = resting_pose(&ph, 0.0, 0.1, [0.0, 1.0], 2.0 * MM, 0.0).unwrap();
    let at_rest = model.wrench(&ph, &pose, &still);
    let sliding = Twist {
        linear_m_s: Vector3::new(0.0, 0.02, 0.0),
        ..Twist::default()
    };
    let s = model.wrench(&ph, &pose, &sliding);
    assert!(s.force_n.y < -0.2 * at_rest.normal_force_n, "{s:?}");
    let pressing = Twist {
        linear_m_s: Vector3::new(0.0, 0.0, -0.01),
        ..Twist::default()
    };
    assert!(model.wrench(&ph, &pose, &pressing).normal_force_n > at_rest.normal_force_n);
    // A tilted probe feels a torque that rotates it back toward the surface.
    let tilted = resting_pose(&ph, 0.0, 0.1, [0.0, 1.0], 2.0 * MM, 5f64.to_radians()).unwrap();
    let s = model.wrench(&ph, &tilted, &still);
    let probe_y = tilted.rotation * Vector3::y();
    assert!(s.torque_nm.dot(&probe_y) < 0.0, "{s:?}");
}

#[test]
fn sweep_rests_on_the_surface() {
    let ph = phantom(3);
    let params = SweepParams::default();
    let sweep = Sweep::new(&params, &ph).unwrap();
    assert!((sweep.duration_s() - 13.0).abs() < 1e-9);
    let probe = ProbeParams::default();
    let mut contact = vec![0.0f32; probe.width_px];
    for k in 0..=50 {
        let t = sweep.duration_s() * k as f64 / 50.0;
        let pose = sweep.pose_at(&ph, t);
        let tip = Point3::from(pose.translation.vector);
        let depth = ph.skin_height_m(tip.x, tip.y).unwrap() - tip.z;
        assert!(
            (depth - params.press_depth_mm * MM).abs() < 0.05 * MM,
            "t = {t}: face centre {:.3} mm below skin",
            depth / MM
        );
        russ_sim::contact_profile(&ph, &probe, &pose, &mut contact);
        let mean = contact.iter().sum::<f32>() / contact.len() as f32;
        assert!(mean > 0.95, "t = {t}: contact {mean}");
    }
    let off = SweepParams {
        end_mm: [0.0, 250.0],
        ..SweepParams::default()
    };
    assert!(matches!(
        Sweep::new(&off, &ph),
        Err(SimError::OffPhantom { .. })
    ));
}

#[test]
fn bad_buffers_and_params_are_typed_errors() {
    let ph = phantom(1);
    let probe = ProbeParams::default();
    let mut scratch = RenderScratch::new(&probe, &RenderParams::default()).unwrap();
    let mut truth = FrameTruth::new(&probe);
    let mut small = vec![0u8; 100];
    let pose = upright_pose(&ph, 0.0, 0.05, 2.0 * MM);
    let err = render(&ph, &pose, &mut small, &mut truth, &mut scratch).unwrap_err();
    assert!(
        matches!(err, SimError::BufferSize { name: "out", .. }),
        "{err}"
    );
    let bad = RenderParams {
        dynamic_range_db: 1.0,
        ..RenderParams::default()
    };
    let err = RenderScratch::new(&probe, &bad).unwrap_err().to_string();
    assert!(err.contains("sim.render.dynamic_range_db"), "{err}");
}

#[test]
fn dataset_is_complete_and_deterministic() {
    let dirs = [tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap()];
    let mut calls = 0;
    let index = russ_sim::dataset::write_sim_dataset(dirs[0].path(), 2, 1, 9, 3, |p| {
        calls += 1;
        assert_eq!(p.frames_total, 6);
    })
    .unwrap();
    assert_eq!(calls, 6);
    assert_eq!(index.sweeps.len(), 2);
    assert_ne!(index.volunteers[0].phantom, index.volunteers[1].phantom);
    russ_sim::dataset::write_sim_dataset(dirs[1].path(), 2, 1, 9, 3, |_| {}).unwrap();
    let sweep = &index.sweeps[1];
    for file in [
        &sweep.frames_file,
        &sweep.masks_file,
        &sweep.poses_file,
        &sweep.contact_file,
        &sweep.times_file,
    ] {
        let a = std::fs::read(dirs[0].path().join(file)).unwrap();
        let b = std::fs::read(dirs[1].path().join(file)).unwrap();
        assert_eq!(a, b, "{file} differs between runs");
    }
    let masks = std::fs::read(dirs[0].path().join(&sweep.masks_file)).unwrap();
    let header = String::from_utf8_lossy(&masks[..128]);
    assert!(header.contains("(3, 3, 256, 256)"), "{header}");
    let text = std::fs::read_to_string(dirs[0].path().join("index.json")).unwrap();
    let parsed: russ_sim::dataset::DatasetIndex = serde_json::from_str(&text).unwrap();
    assert_eq!(parsed.format, russ_sim::dataset::FORMAT);
    assert_eq!(parsed.sweeps.len(), 2);
    assert_eq!(parsed.sweeps[1].masks_file, sweep.masks_file);
    assert_eq!(parsed.sweeps[1].vessel_ids, vec![1, 2, 3]);
    assert_eq!(
        parsed.volunteers[1].phantom.seed,
        index.volunteers[1].phantom.seed
    );
}

#[test]
fn compare_writes_panel_and_statistics() {
    let real = tempfile::tempdir().unwrap();
    let out = tempfile::tempdir().unwrap();
    // Two synthetic "real" images of different sizes: a uniform 60 and a uniform 120.
    for (name, size, value) in [("a.png", 300, 60u8), ("b.png", 128, 120u8)] {
        let image = GrayImage {
            width: size,
            height: size,
            pixels: vec![value; size * size],
        };
        write_png_gray(&real.path().join(name), &image).unwrap();
    }
    let options = russ_sim::compare::CompareOptions {
        frames: 2,
        ..Default::default()
    };
    let report = russ_sim::compare::compare(real.path(), out.path(), &options).unwrap();
    assert!(
        (report.real.mean_intensity - 90.0).abs() < 0.5,
        "{report:?}"
    );
    assert_eq!(report.real.std_intensity.round(), 30.0);
    assert!(report.simulated.patches > 0 && report.simulated.patch_snr > 1.0);
    assert!(out.path().join("compare.png").exists());
    assert!(out.path().join("compare.json").exists());
    let empty = tempfile::tempdir().unwrap();
    let err = russ_sim::compare::compare(empty.path(), out.path(), &options).unwrap_err();
    assert!(matches!(err, SimError::NoImages { .. }));
}
