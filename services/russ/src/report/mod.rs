//! `russ report FILE.mcap --out DIR`: the scan report of any recording: `DIR/report.html`
//! (self-contained, its plots embedded as SVG), each plot as `DIR/<name>.svg`, and
//! `DIR/summary.json` (`docs/ARCHITECTURE.md`, scan report).

pub mod analysis;
pub mod plots;
pub mod recording;

pub use analysis::{Analysis, Summary, TableII, TableIIRow};
use base64::Engine as _;
use plots::Plot;
pub use recording::{ReadError, Recording};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Why a report could not be made.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error(transparent)]
    Read(#[from] ReadError),
    #[error(transparent)]
    Plot(#[from] plots::PlotError),
    #[error("cannot write {path}: {source}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// What a written report consists of.
pub struct Report {
    pub html: PathBuf,
    pub summary_json: PathBuf,
    pub plots: Vec<PathBuf>,
    pub summary: Summary,
}

fn write(path: PathBuf, contents: &[u8]) -> Result<PathBuf, ReportError> {
    std::fs::write(&path, contents).map_err(|source| ReportError::Write {
        path: path.clone(),
        source,
    })?;
    Ok(path)
}

/// What a report shows besides its recording (`russ demo` makes both).
#[derive(Debug, Clone, Copy, Default)]
pub struct Extras<'a> {
    /// The paper's Table II, of `--compare-no-correction`.
    pub table_ii: Option<&'a TableII>,
    /// Snapshots of the operator display, in scan order.
    pub display: &'a [DisplaySnapshot],
}

/// A PNG of what the operator display showed in one scan phase.
#[derive(Debug, Clone, PartialEq)]
pub struct DisplaySnapshot {
    pub phase: String,
    pub png: PathBuf,
}

/// Reads `recording` and writes its report into `out`, with `extras`.
pub fn make(recording: &Path, out: &Path, extras: Extras) -> Result<Report, ReportError> {
    let recording = Recording::read(recording)?;
    let mut analysis = analysis::analyse(&recording);
    analysis.summary.table_ii = extras.table_ii.cloned();
    let mut snapshots = Vec::new();
    for shot in extras.display {
        let bytes = std::fs::read(&shot.png).map_err(|source| ReportError::Write {
            path: shot.png.clone(),
            source,
        })?;
        snapshots.push((
            shot.phase.as_str(),
            base64::engine::general_purpose::STANDARD.encode(bytes),
        ));
    }
    std::fs::create_dir_all(out).map_err(|source| ReportError::Write {
        path: out.to_path_buf(),
        source,
    })?;
    let plots = plots::all(&analysis)?;
    let mut plot_files = Vec::new();
    for plot in &plots {
        plot_files.push(write(
            out.join(format!("{}.svg", plot.name)),
            plot.svg.as_bytes(),
        )?);
    }
    let json = serde_json::to_string_pretty(&analysis.summary).expect("plain data serialises");
    let summary_json = write(out.join("summary.json"), json.as_bytes())?;
    let html = write(
        out.join("report.html"),
        html(&recording, &analysis, &plots, &snapshots).as_bytes(),
    )?;
    Ok(Report {
        html,
        summary_json,
        plots: plot_files,
        summary: analysis.summary,
    })
}

fn optional(v: Option<f64>, unit: &str) -> String {
    v.map_or("n/a (no simulator truth)".into(), |v| {
        format!("{v:.2}{unit}")
    })
}

/// The few lines `russ demo` and `russ report` print.
pub fn summary_lines(s: &Summary) -> String {
    let t = &s.tracking;
    let lateral = t.lateral_error_mm.map_or("n/a".into(), |e| {
        format!("mean {:.2} mm, p95 {:.2} mm", e.mean, e.p95)
    });
    let display = s.latency_ms.capture_to_display.map_or(String::new(), |d| {
        format!(
            "\ndisplay: capture->display p50 {:.1} ms, p99 {:.1} ms",
            d.p50, d.p99
        )
    });
    format!(
        "scan: {} mm in {:.1} s ({})\n\
         end-to-end: p50 {:.1} ms, p99 {:.1} ms, max {:.1} ms; {} of {} over the {} ms budget\n\
         control: period p99 {:.0} us, receive->send p99 {:.0} us; {} lost cycles, {} session drops\n\
         tracking: lateral error {lateral}; switch delay {}; {} false switches\n\
         confidence |d_c|: mean {:.2} mm, std {:.2} mm\n\
         reconstruction: mean error {}, coverage {}\n\
         frames missing from the recording: {}; service restarts: {}{display}",
        s.scan.length_mm.round(),
        s.scan.duration_s,
        if s.scan.completed {
            "completed"
        } else {
            "not completed"
        },
        s.latency_ms.e2e.p50,
        s.latency_ms.e2e.p99,
        s.latency_ms.e2e.max,
        s.latency_ms.e2e.budget_misses,
        s.latency_ms.e2e.count,
        s.latency_ms.budget_ms,
        s.control.period_us.p99,
        s.control.rx_to_tx_us.p99,
        s.control.lost_cycles,
        s.control.session_drops,
        optional(t.switch_delay_s, " s"),
        t.false_switches,
        s.confidence.dc_mm.mean,
        s.confidence.dc_mm.std,
        optional(s.reconstruction.mean_error_mm, " mm"),
        s.reconstruction
            .coverage
            .map_or("n/a".into(), |c| format!("{:.0} %", c * 100.0)),
        s.recording.dropped,
        s.restarts,
    )
}

fn escape(text: &str) -> String {
    text.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// The page; `snapshots` are the display's, `(phase, PNG as base64)`.
fn html(
    recording: &Recording,
    analysis: &Analysis,
    plots: &[Plot],
    snapshots: &[(&str, String)],
) -> String {
    let s = &analysis.summary;
    let mut page = String::new();
    let _ = write!(
        page,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\
         <title>gaze-russ scan report</title><style>\
         body{{font-family:sans-serif;max-width:1000px;margin:1em auto;color:#222}}\
         table{{border-collapse:collapse}}td,th{{border:1px solid #ccc;padding:2px 8px;text-align:left}}\
         pre{{background:#f5f5f5;padding:8px;overflow-x:auto}}figure{{margin:1em 0}}\
         </style></head><body>\n<h1>gaze-russ scan report</h1>\n\
         <p>Recording <code>{}</code>: {} frames, {} masks, {} robot states.</p>\n\
         <h2>Summary</h2>\n<pre>{}</pre>\n<h2>Stages</h2>\n<table><tr><th>stage</th>\
         <th>p50 ms</th><th>p99 ms</th><th>max ms</th></tr>",
        escape(&recording.path.display().to_string()),
        s.recording.frames,
        s.recording.masks,
        s.control.cycles,
        escape(&summary_lines(s)),
    );
    for (stage, spread) in &s.latency_ms.stages {
        let _ = write!(
            page,
            "<tr><td>{stage}</td><td>{:.2}</td><td>{:.2}</td><td>{:.2}</td></tr>",
            spread.p50, spread.p99, spread.max
        );
    }
    page.push_str("</table>\n");
    if let Some(table) = &s.table_ii {
        page.push_str(
            "<h2 id=\"table-ii\">Table II: orientation correction</h2>\n<p>Mean and standard \
             deviation of |d_c| (how far the confidence map's centre line is off the image \
             centre) during the sweep of each scan, mm.</p>\n<table><tr><th>sweep</th>\
             <th>operator seed</th><th>without correction</th><th>with correction</th></tr>",
        );
        for (i, row) in table.sweeps.iter().enumerate() {
            let _ = write!(
                page,
                "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
                i + 1,
                row.seed,
                row.without_correction_mm.show("&plusmn;"),
                row.with_correction_mm.show("&plusmn;")
            );
        }
        page.push_str("</table>\n");
    }
    if !snapshots.is_empty() {
        page.push_str(
            "<h2 id=\"display\">Operator display</h2>\n<p>What the operator's screen showed in \
             each phase of the scan (<code>russ display --snapshot</code>): the B-mode image, \
             the raw gaze heatmap in red, the followed vessel's contour in green, the newest \
             gaze point as a yellow cross, and the status strip.</p>\n",
        );
        for (phase, png) in snapshots {
            let _ = writeln!(
                page,
                "<figure><figcaption>{}</figcaption><img alt=\"the display during {}\" \
                 style=\"max-width:100%\" src=\"data:image/png;base64,{png}\"></figure>",
                escape(phase),
                escape(phase)
            );
        }
    }
    page.push_str("<h2>Figures</h2>\n<ul>");
    for plot in plots {
        let _ = write!(
            page,
            "<li><a href=\"#{}\">{}</a></li>",
            plot.name, plot.title
        );
    }
    page.push_str("</ul>\n");
    for plot in plots {
        let _ = write!(
            page,
            "<figure id=\"{}\"><h3>{}</h3>\n{}\n</figure>\n",
            plot.name, plot.title, plot.svg
        );
    }
    let _ = write!(
        page,
        "<h2>Config</h2>\n<details><summary>the system config of the recording</summary>\
         <pre>{}</pre></details>\n</body></html>\n",
        escape(&recording.config_toml)
    );
    page
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_display_snapshot_is_embedded_in_the_page_under_its_phase() {
        let recording = Recording::empty(Path::new("empty.mcap"));
        let analysis = analysis::analyse(&recording);
        let shots = [
            ("contact", "QUJD".to_string()),
            ("scan", "REVG".to_string()),
        ];
        let page = html(&recording, &analysis, &[], &shots);
        assert!(page.contains("id=\"display\""));
        for (phase, png) in &shots {
            assert!(page.contains(&format!("<figcaption>{phase}</figcaption>")));
            assert!(page.contains(&format!("src=\"data:image/png;base64,{png}\"")));
        }
        let without = html(&recording, &analysis, &[], &[]);
        assert!(!without.contains("id=\"display\""));
    }
}
