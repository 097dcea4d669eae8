//! The report's figures, drawn with plotters as SVG (embedded in the HTML as they are, so the
//! report is one self-contained file).

use super::analysis::{Analysis, MaskPoint};
use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use russ_core::Stage;

/// A plot that could not be drawn (plotters' backend error, as text).
#[derive(Debug, thiserror::Error)]
#[error("cannot draw the {plot} plot: {reason}")]
pub struct PlotError {
    pub plot: &'static str,
    pub reason: String,
}

/// One named figure of the report.
pub struct Plot {
    /// File-name stem and anchor: `latency`, `tracking`, ...
    pub name: &'static str,
    pub title: &'static str,
    pub svg: String,
}

const SIZE: (u32, u32) = (960, 420);
const TALL: (u32, u32) = (960, 640);
const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(23, 190, 207),
];

fn vessel_colour(id: u8) -> RGBColor {
    PALETTE[usize::from(id) % PALETTE.len()]
}

type Area<'a> = DrawingArea<SVGBackend<'a>, Shift>;
type Chart<'a, 'b> = ChartContext<'a, SVGBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;
type Drawn<T = ()> = Result<T, Box<dyn std::error::Error>>;

/// A chart on `area` over `x` and `y`, captioned (unless `caption` is empty), its mesh and
/// axis labels `(x, y)` drawn.
fn new_chart<'a, 'b>(
    area: &'a Area<'b>,
    caption: &str,
    x: std::ops::Range<f64>,
    y: std::ops::Range<f64>,
    (x_desc, y_desc): (&str, &str),
) -> Drawn<Chart<'a, 'b>> {
    let mut builder = ChartBuilder::on(area);
    builder
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(60);
    if !caption.is_empty() {
        builder.caption(caption, ("sans-serif", 20));
    }
    let mut chart = builder.build_cartesian_2d(x, y)?;
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc(y_desc)
        .draw()?;
    Ok(chart)
}

/// The chart's legend, top right.
fn legend<'a, 'b: 'a>(chart: &mut Chart<'a, 'b>) -> Drawn {
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()?;
    Ok(())
}

fn draw(
    name: &'static str,
    title: &'static str,
    size: (u32, u32),
    paint: impl FnOnce(&Area) -> Drawn,
) -> Result<Plot, PlotError> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        let error = |e: &dyn std::fmt::Display| PlotError {
            plot: name,
            reason: e.to_string(),
        };
        root.fill(&WHITE).map_err(|e| error(&e))?;
        paint(&root).map_err(|e| error(&e))?;
        root.present().map_err(|e| error(&e))?;
    }
    Ok(Plot { name, title, svg })
}

fn range(values: impl Iterator<Item = f64>, pad: f64) -> (f64, f64) {
    let (lo, hi) = values.fold((f64::MAX, f64::MIN), |(a, b), v| (a.min(v), b.max(v)));
    if lo > hi {
        return (0.0, 1.0);
    }
    let span = (hi - lo).max(1e-9);
    (lo - pad * span, hi + pad * span)
}

/// Every figure of the report, in its order.
pub fn all(analysis: &Analysis) -> Result<Vec<Plot>, PlotError> {
    Ok(vec![
        latency(analysis)?,
        tracking(analysis)?,
        centring(analysis)?,
        confidence(analysis)?,
        reconstruction(analysis)?,
        control(analysis)?,
    ])
}

/// The share of masks per 0.5 ms of each stage's processing time and of capture to mask,
/// against the frame-to-command budget.
fn latency(analysis: &Analysis) -> Result<Plot, PlotError> {
    const BIN_MS: f64 = 0.5;
    let masks = &analysis.series.masks;
    let budget = analysis.summary.latency_ms.budget_ms;
    // A stage the masks' traces seldom carry (the estimator's chain, off the critical path)
    // would draw a histogram of a handful of frames: it is left to the table. The controller and
    // the display stamp their own copies of a trace, never a mask's.
    let mut series: Vec<(String, Vec<f64>)> = Stage::ALL
        .iter()
        .filter(|s| !matches!(s, Stage::Controller | Stage::Display))
        .map(|&s| {
            let v: Vec<f64> = masks
                .iter()
                .filter_map(|m| m.stage_ms[s as usize])
                .collect();
            (s.name().to_string(), v)
        })
        .filter(|(_, v)| v.len() * 10 >= masks.len())
        .collect();
    series.push((
        "capture -> mask".into(),
        masks.iter().filter_map(|m| m.capture_to_mask_ms).collect(),
    ));
    let x_max = series
        .iter()
        .flat_map(|(_, v)| v.iter().copied())
        .fold(budget * 1.2, f64::max)
        .min(budget * 4.0);
    let bins = (x_max / BIN_MS).ceil() as usize + 1;
    let histograms: Vec<(String, Vec<(f64, f64)>)> = series
        .into_iter()
        .map(|(name, v)| {
            let mut counts = vec![0u64; bins];
            for x in &v {
                counts[((x / BIN_MS) as usize).min(bins - 1)] += 1;
            }
            let n = v.len().max(1) as f64;
            let points = counts
                .iter()
                .enumerate()
                .map(|(i, &c)| ((i as f64 + 0.5) * BIN_MS, c as f64 / n))
                .collect();
            (name, points)
        })
        .collect();
    let y_max = histograms
        .iter()
        .flat_map(|(_, p)| p.iter().map(|q| q.1))
        .fold(0.05, f64::max)
        * 1.1;
    draw(
        "latency",
        "Latency per stage and capture to mask",
        SIZE,
        |root| {
            let mut chart = new_chart(
                root,
                "Processing time per mask (share per 0.5 ms)",
                0.0..x_max,
                0.0..y_max,
                ("ms", "share of masks"),
            )?;
            for (i, (name, points)) in histograms.into_iter().enumerate() {
                let colour = PALETTE[i % PALETTE.len()];
                chart
                    .draw_series(LineSeries::new(points, colour.stroke_width(2)))?
                    .label(name)
                    .legend(move |(x, y)| PathElement::new([(x, y), (x + 16, y)], colour));
            }
            chart
                .draw_series(LineSeries::new(
                    [(budget, 0.0), (budget, y_max)],
                    RED.stroke_width(2),
                ))?
                .label(format!("budget {budget} ms"))
                .legend(|(x, y)| PathElement::new([(x, y), (x + 16, y)], RED));
            legend(&mut chart)?;
            Ok(())
        },
    )
}

/// The followed vessel against the operator's intention over the scan.
fn tracking(analysis: &Analysis) -> Result<Plot, PlotError> {
    let masks = &analysis.series.masks;
    let (t_lo, t_hi) = range(masks.iter().map(|m| m.t_s), 0.0);
    let top = masks
        .iter()
        .map(|m| m.intended.max(m.followed))
        .max()
        .unwrap_or(1)
        .max(2);
    let y_hi = f64::from(top) + 0.5;
    draw("tracking", "Followed vessel and intention", SIZE, |root| {
        let mut chart = new_chart(
            root,
            "Followed vessel (dots) and the operator's intention (line)",
            t_lo..t_hi,
            -0.5..y_hi,
            ("s since the scan started", "vessel (0: none)"),
        )?;
        for &(from, to, phase) in &analysis.series.phases {
            if phase != russ_robot::control::ScanPhase::Scan {
                continue;
            }
            chart.draw_series(std::iter::once(Rectangle::new(
                [(from, -0.5), (to, y_hi)],
                RGBColor(235, 245, 235).filled(),
            )))?;
        }
        chart
            .draw_series(masks.iter().filter(|m| m.glancing).map(|m| {
                Rectangle::new(
                    [(m.t_s, -0.5), (m.t_s + 0.033, y_hi)],
                    RGBColor(255, 230, 200).filled(),
                )
            }))?
            .label("operator glancing")
            .legend(|(x, y)| {
                Rectangle::new(
                    [(x, y - 5), (x + 16, y + 5)],
                    RGBColor(255, 230, 200).filled(),
                )
            });
        chart
            .draw_series(LineSeries::new(
                masks.iter().map(|m| (m.t_s, f64::from(m.intended))),
                BLACK.stroke_width(2),
            ))?
            .label("intended")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 16, y)], BLACK));
        chart
            .draw_series(masks.iter().map(|m: &MaskPoint| {
                Circle::new(
                    (m.t_s, f64::from(m.followed)),
                    2,
                    vessel_colour(m.followed).filled(),
                )
            }))?
            .label("followed")
            .legend(|(x, y)| Circle::new((x + 8, y), 3, PALETTE[1].filled()));
        for &t in &analysis.series.intention_switches_s {
            chart.draw_series(LineSeries::new(
                [(t, -0.5), (t, y_hi)],
                BLUE.stroke_width(1),
            ))?;
        }
        chart
            .draw_series(
                analysis
                    .series
                    .false_switches_s
                    .iter()
                    .map(|&t| Cross::new((t, y_hi - 0.25), 6, RED.stroke_width(2))),
            )?
            .label("false switch")
            .legend(|(x, y)| Cross::new((x + 8, y), 5, RED));
        legend(&mut chart)?;
        Ok(())
    })
}

/// The followed vessel's lateral position in the image (the centring error) and the contact
/// force against its set point.
fn centring(analysis: &Analysis) -> Result<Plot, PlotError> {
    let s = &analysis.series;
    let (t_lo, t_hi) = range(s.force.iter().map(|f| f.0), 0.0);
    let lateral: Vec<(f64, f64)> = s
        .masks
        .iter()
        .filter_map(|m| m.lateral_mm.map(|x| (m.t_s, x)))
        .collect();
    let (e_lo, e_hi) = range(lateral.iter().map(|p| p.1).chain([-1.0, 1.0]), 0.05);
    let (f_lo, f_hi) = range(s.force.iter().flat_map(|f| [f.1, f.2]), 0.05);
    draw(
        "centring",
        "Centring error and contact force",
        TALL,
        |root| {
            let (upper, lower) = root.split_vertically(TALL.1 / 2);
            let mut chart = new_chart(
                &upper,
                "Lateral position of the followed vessel in the image",
                t_lo..t_hi,
                e_lo..e_hi,
                ("", "e_x, mm"),
            )?;
            chart.draw_series(LineSeries::new([(t_lo, 0.0), (t_hi, 0.0)], BLACK.mix(0.5)))?;
            chart.draw_series(
                lateral
                    .iter()
                    .map(|&p| Circle::new(p, 2, PALETTE[0].filled())),
            )?;
            let mut chart = new_chart(
                &lower,
                "Contact force",
                t_lo..t_hi,
                f_lo..f_hi,
                ("s since the scan started", "N"),
            )?;
            chart
                .draw_series(LineSeries::new(
                    s.force.iter().map(|f| (f.0, f.1)),
                    PALETTE[2],
                ))?
                .label("measured")
                .legend(|(x, y)| PathElement::new([(x, y), (x + 16, y)], PALETTE[2]));
            chart
                .draw_series(LineSeries::new(
                    s.force.iter().map(|f| (f.0, f.2)),
                    BLACK.stroke_width(1),
                ))?
                .label("set point")
                .legend(|(x, y)| PathElement::new([(x, y), (x + 16, y)], BLACK));
            legend(&mut chart)?;
            Ok(())
        },
    )
}

/// `d_c` (the confidence map's lateral offset, the orientation law's input) over the sweep.
fn confidence(analysis: &Analysis) -> Result<Plot, PlotError> {
    let points: Vec<(f64, f64)> = analysis
        .series
        .masks
        .iter()
        .filter(|m| m.phase == Some(russ_robot::control::ScanPhase::Scan))
        .map(|m| (m.scanned_mm, m.d_c_mm))
        .collect();
    let (x_lo, x_hi) = range(points.iter().map(|p| p.0), 0.0);
    let (y_lo, y_hi) = range(points.iter().map(|p| p.1).chain([-1.0, 1.0]), 0.05);
    let dc = analysis.summary.confidence.dc_mm;
    draw("confidence", "d_c over the sweep", SIZE, |root| {
        let mut chart = new_chart(
            root,
            &format!(
                "d_c over the sweep (|d_c|: mean {:.2} mm, std {:.2} mm)",
                dc.mean, dc.std
            ),
            x_lo..x_hi,
            y_lo..y_hi,
            ("scanned, mm", "d_c, mm"),
        )?;
        chart.draw_series(LineSeries::new([(x_lo, 0.0), (x_hi, 0.0)], BLACK.mix(0.5)))?;
        chart.draw_series(LineSeries::new(points, PALETTE[3].stroke_width(2)))?;
        Ok(())
    })
}

/// The paper's Fig. 3(b): the segmented vessel placed by the probe poses, over the phantom's
/// true centre lines, from above and from the side.
fn reconstruction(analysis: &Analysis) -> Result<Plot, PlotError> {
    let s = &analysis.series;
    let all = || {
        s.points
            .iter()
            .map(|p| p.p_mm)
            .chain(s.centre_lines.values().flatten().copied())
    };
    let (y_lo, y_hi) = range(all().map(|p| p[1]), 0.02);
    let (x_lo, x_hi) = range(all().map(|p| p[0]), 0.1);
    let (z_lo, z_hi) = range(all().map(|p| p[2]), 0.1);
    let r = analysis.summary.reconstruction;
    let caption = match (r.mean_error_mm, r.coverage) {
        (Some(e), Some(c)) => format!(
            "Reconstruction: mean error {e:.2} mm, coverage {:.0} %",
            c * 100.0
        ),
        _ => "Reconstruction: no simulator truth in this recording".to_string(),
    };
    draw(
        "reconstruction",
        "Reconstruction (Fig. 3(b))",
        TALL,
        |root| {
            let root = root.titled(&caption, ("sans-serif", 20))?;
            let (upper, lower) = root.split_vertically((TALL.1 - 30) / 2);
            for (area, axis, lo, hi, label) in [
                (&upper, 0usize, x_lo, x_hi, "x (lateral), mm"),
                (&lower, 2, z_lo, z_hi, "z (height), mm"),
            ] {
                let mut chart = new_chart(
                    area,
                    "",
                    y_lo..y_hi,
                    lo..hi,
                    ("y (along the arm), mm", label),
                )?;
                for (&id, line) in &s.centre_lines {
                    let colour = vessel_colour(id);
                    chart
                        .draw_series(LineSeries::new(
                            line.iter().map(|p| (p[1], p[axis])),
                            colour.stroke_width(2),
                        ))?
                        .label(format!("vessel {id}: true centre line"))
                        .legend(move |(x, y)| PathElement::new([(x, y), (x + 16, y)], colour));
                }
                chart
                    .draw_series(s.points.iter().map(|p| {
                        Circle::new(
                            (p.p_mm[1], p.p_mm[axis]),
                            2,
                            vessel_colour(p.vessel).mix(0.6).filled(),
                        )
                    }))?
                    .label("segmented centroids")
                    .legend(|(x, y)| Circle::new((x + 8, y), 3, BLACK.filled()));
                legend(&mut chart)?;
            }
            Ok(())
        },
    )
}

/// The 1 kHz loop: FRI period and receive-to-send, from the controller's table.
fn control(analysis: &Analysis) -> Result<Plot, PlotError> {
    let c = &analysis.summary.control;
    let groups = [
        ("FRI period", c.period_us),
        ("receive -> send", c.rx_to_tx_us),
    ];
    let y_hi = groups
        .iter()
        .map(|g| g.1.max)
        .fold(1.0, f64::max)
        .max(1100.0)
        * 1.1;
    draw("control", "Control loop", SIZE, |root| {
        let mut chart = ChartBuilder::on(root)
            .caption(
                format!(
                    "1 kHz loop: {} cycles, {} lost, {} session drops (p50 / p99 / max)",
                    c.cycles, c.lost_cycles, c.session_drops
                ),
                ("sans-serif", 20),
            )
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..8.0, 0.0..y_hi)?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(0)
            .y_desc("µs")
            .draw()?;
        for (g, (name, spread)) in groups.iter().enumerate() {
            let x0 = 0.5 + 4.0 * g as f64;
            for (i, (label, v)) in [
                ("p50", spread.p50),
                ("p99", spread.p99),
                ("max", spread.max),
            ]
            .into_iter()
            .enumerate()
            {
                let x = x0 + i as f64;
                chart.draw_series(std::iter::once(Rectangle::new(
                    [(x, 0.0), (x + 0.8, v)],
                    PALETTE[i].filled(),
                )))?;
                chart.draw_series(std::iter::once(Text::new(
                    format!("{label} {v:.0}"),
                    (x, v + y_hi * 0.02),
                    ("sans-serif", 14),
                )))?;
            }
            chart.draw_series(std::iter::once(Text::new(
                name.to_string(),
                (x0, y_hi * 0.95),
                ("sans-serif", 16),
            )))?;
        }
        Ok(())
    })
}

/// `russ gaze plot`: one simulated gaze recording against its intended vessel. Two panels over
/// the sweep: gaze `x` (image column) and `y` (image row, 0 at the top, so depth goes down as in
/// the image), the samples as black dots over each vessel's mask centroid (the intended vessel
/// thick in its colour, the others thin grey), glance frames shaded, the switch in red.
pub fn gaze_trace(trace: &russ_gaze::plot::GazeTrace) -> Result<Plot, PlotError> {
    draw(
        "gaze-trace",
        "Gaze against the intended vessel",
        TALL,
        |root| {
            let panels = root.split_evenly((2, 1));
            for (axis, area) in panels.iter().enumerate() {
                let range = trace.frame_px[axis];
                // Rows grow downwards in the image: the y panel runs from its top down.
                let values = if axis == 0 { 0.0..range } else { range..0.0 };
                let mut chart = new_chart(
                    area,
                    "",
                    0.0..trace.duration_s.max(1e-3),
                    values,
                    (
                        "s since the sweep started",
                        if axis == 0 {
                            "gaze x, image column (px)"
                        } else {
                            "gaze y, image row (px)"
                        },
                    ),
                )?;
                let (lo, hi) = (0.0, range);
                chart
                    .draw_series(trace.glances.iter().map(|&(from, to)| {
                        Rectangle::new([(from, lo), (to, hi)], RGBColor(255, 240, 170).filled())
                    }))?
                    .label("glance")
                    .legend(|(x, y)| {
                        Rectangle::new(
                            [(x, y - 5), (x + 16, y + 5)],
                            RGBColor(255, 240, 170).filled(),
                        )
                    });
                for (j, points) in trace.vessels.iter().enumerate() {
                    let id = j as u8 + 1;
                    for intended in [false, true] {
                        // Consecutive frames of one kind as one line.
                        let mut runs: Vec<Vec<(f64, f64)>> = Vec::new();
                        let mut previous_in_run = false;
                        for p in points {
                            let in_run = p.intended == intended;
                            if in_run && !previous_in_run {
                                runs.push(Vec::new());
                            }
                            if in_run && let Some(run) = runs.last_mut() {
                                run.push((p.t_s, p.xy_px[axis]));
                            }
                            previous_in_run = in_run;
                        }
                        let style = if intended {
                            vessel_colour(id).stroke_width(3)
                        } else {
                            RGBColor(200, 200, 200).stroke_width(1)
                        };
                        for run in runs {
                            chart.draw_series(LineSeries::new(run, style))?;
                        }
                    }
                    if axis == 0 && points.iter().any(|p| p.intended) {
                        chart
                            .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())?
                            .label(format!("vessel {id}, intended"))
                            .legend(move |(x, y)| {
                                PathElement::new(
                                    [(x, y), (x + 16, y)],
                                    vessel_colour(id).stroke_width(3),
                                )
                            });
                    }
                }
                chart
                    .draw_series(trace.samples.iter().map(|&(t, x, y)| {
                        Circle::new((t, if axis == 0 { x } else { y }), 1, BLACK.filled())
                    }))?
                    .label("gaze sample")
                    .legend(|(x, y)| Circle::new((x + 8, y), 2, BLACK.filled()));
                if let Some(t) = trace.summary.switch_time_s {
                    chart
                        .draw_series(LineSeries::new([(t, lo), (t, hi)], RED.stroke_width(2)))?
                        .label("intention switch")
                        .legend(|(x, y)| PathElement::new([(x, y), (x + 16, y)], RED));
                }
                if axis == 0 {
                    legend(&mut chart)?;
                }
            }
            Ok(())
        },
    )
}

/// `russ sim compare`: the grey-level histograms of the simulated and the real images, as the
/// share of pixels per bin of equal width over 0-255.
pub fn intensity_histograms(simulated: &[f64], real: &[f64]) -> Result<Plot, PlotError> {
    draw("histogram", "Grey-level histograms", SIZE, |root| {
        let bins = simulated.len().max(real.len()).max(1);
        let width = 256.0 / bins as f64;
        let (_, top) = range(simulated.iter().chain(real).copied(), 0.0);
        let mut chart = new_chart(
            root,
            "Grey levels: simulated and real B-mode",
            0.0..256.0,
            0.0..top * 1.1,
            ("grey level", "share of pixels"),
        )?;
        for (values, colour, label, offset) in [
            (simulated, PALETTE[1], "simulated", 0.0),
            (real, PALETTE[0], "real", 0.5),
        ] {
            chart
                .draw_series(values.iter().enumerate().map(|(k, &h)| {
                    let x0 = k as f64 * width + offset * width;
                    Rectangle::new([(x0, 0.0), (x0 + 0.5 * width, h)], colour.filled())
                }))?
                .label(label)
                .legend(move |(x, y)| {
                    Rectangle::new([(x, y - 5), (x + 16, y + 5)], colour.filled())
                });
        }
        legend(&mut chart)?;
        Ok(())
    })
}
