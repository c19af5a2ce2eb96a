//! `cargo xtask reproduce`: the paper's Section 4 end to end (hopper-model does the work; this
//! file draws the figures and writes the files).
//!
//! Writes `fig2.png`, `fig3.png`, `report.md`, `report.json` and the generated data
//! `hopper_data.csv` (columns `trial, t, u, h, hdot, mode`: what `pwa identify` and the Python
//! package read) into `--out` (default `target/reproduce/` under the workspace root).

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;

use anyhow::Context;
use hopper_model::experiment::{ErrorBand, FiveNumbers, Phase, Progress, ReproConfig, ReproOutput};
use hopper_model::{GROUND, reproduce};
use indicatif::{ProgressBar, ProgressStyle};
use plotters::prelude::*;

/// Options of this task.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Reduced run for CI (8 trials, 8 segments); a few seconds in release.
    #[arg(long)]
    pub quick: bool,
    /// Seed of the data generation.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output directory (default: target/reproduce under the workspace root).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

struct Bars {
    enabled: bool,
    bar: Mutex<Option<ProgressBar>>,
}

impl Progress for Bars {
    fn start(&self, phase: Phase) {
        let mut g = self.bar.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(b) = g.take() {
            b.finish_and_clear();
        }
        match phase {
            Phase::Data => eprintln!("generating data ..."),
            Phase::Identification => {
                eprintln!("identifying (n = 2, s = 2, K = 20) ...");
                // The pipeline has no per-step callback: a spinner with elapsed time shows it runs.
                if self.enabled {
                    let b = ProgressBar::new_spinner();
                    if let Ok(st) = ProgressStyle::with_template(
                        "{spinner} candidates, losses, selection, partition [{elapsed_precise}]",
                    ) {
                        b.set_style(st);
                    }
                    b.enable_steady_tick(std::time::Duration::from_millis(200));
                    *g = Some(b);
                }
            }
            Phase::Control(n) => {
                eprintln!("control: {n} segments from maximum compression ...");
                if self.enabled {
                    let b = ProgressBar::new(n as u64);
                    if let Ok(st) = ProgressStyle::with_template(
                        "{bar:40} {pos}/{len} segments [{elapsed_precise} < {eta_precise}]",
                    ) {
                        b.set_style(st);
                    }
                    *g = Some(b);
                }
            }
        }
    }
    fn tick(&self) {
        if let Some(b) = self.bar.lock().unwrap_or_else(|e| e.into_inner()).as_ref() {
            b.inc(1);
        }
    }
}

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from("."))
}

/// Runs the task.
pub fn run(args: Args) -> anyhow::Result<()> {
    plotters::style::register_font("sans-serif", FontStyle::Normal, dejavu::sans::regular())
        .map_err(|_| anyhow::anyhow!("could not register the DejaVu Sans font"))?;
    let out_dir = args
        .out
        .clone()
        .unwrap_or_else(|| workspace_root().join("target").join("reproduce"));
    std::fs::create_dir_all(&out_dir)
        .with_context(|| format!("creating the output directory {}", out_dir.display()))?;
    let cfg = if args.quick {
        ReproConfig::quick(args.seed)
    } else {
        ReproConfig::full(args.seed)
    };
    let bars = Bars {
        enabled: std::io::stderr().is_terminal(),
        bar: Mutex::new(None),
    };
    let clock = Instant::now();
    let out = reproduce(&cfg, &bars)?;
    if let Some(b) = bars.bar.lock().unwrap_or_else(|e| e.into_inner()).take() {
        b.finish_and_clear();
    }
    let fig2 = out_dir.join("fig2.png");
    let fig3 = out_dir.join("fig3.png");
    draw_fig2(&out, &fig2).with_context(|| format!("drawing {}", fig2.display()))?;
    draw_fig3(&out, &fig3).with_context(|| format!("drawing {}", fig3.display()))?;
    let wall = clock.elapsed().as_secs_f64();
    let json = serde_json::to_string_pretty(&out.report)?;
    std::fs::write(out_dir.join("report.json"), json + "\n")?;
    let md = markdown(&out, wall);
    std::fs::write(out_dir.join("report.md"), &md)?;
    let data = out_dir.join("hopper_data.csv");
    std::fs::write(&data, data_csv(&out)).with_context(|| format!("writing {}", data.display()))?;
    println!("{}", table(&out));
    println!(
        "wrote {} (fig2.png, fig3.png, report.md, report.json, hopper_data.csv) in {wall:.1} s",
        out_dir.display()
    );
    Ok(())
}

/// The noisy measurements with their true modes, one row per sample (floats round-trip exactly).
fn data_csv(out: &ReproOutput) -> String {
    use std::fmt::Write as _;
    let mut csv = String::from("trial,t,u,h,hdot,mode\n");
    for (k, (trial, truth)) in out
        .data
        .dataset
        .trials()
        .iter()
        .zip(&out.data.truth)
        .enumerate()
    {
        let dt = trial.dt();
        for i in 0..trial.len() {
            let (u, y) = (trial.u(), trial.y());
            let _ = writeln!(
                csv,
                "{k},{:?},{:?},{:?},{:?},{}",
                i as f64 * dt,
                u[[i, 0]],
                y[[i, 0]],
                y[[i, 1]],
                truth.modes[i]
            );
        }
    }
    csv
}

fn pct(v: f64) -> String {
    format!("{:.2}%", 100.0 * v)
}

fn table(out: &ReproOutput) -> String {
    let r = &out.report;
    let p = &r.paper;
    let i = &r.identification;
    let c = &r.control;
    let rows = vec![
        (
            "observations (ground / aerial)".to_string(),
            format!("{} / {}", i.n_ground, i.n_aerial),
            format!("{} / {}", p.n_ground, p.n_aerial),
        ),
        (
            "misclassification (selection assignment)".into(),
            pct(i.misclassification),
            pct(p.misclassification),
        ),
        (
            "misclassification (learned partition)".into(),
            pct(i.partition_misclassification),
            "-".into(),
        ),
        (
            "separating line at hdot = 0 [mm] (true guard: l)".into(),
            format!("{:.3}", i.line_height_at_zero_velocity_mm),
            "1 (true guard y1 = 1)".into(),
        ),
        (
            "segments at maximum compression (used)".into(),
            format!("{} ({})", c.n_segments, c.n_used),
            format!("{}", p.n_segments),
        ),
        (
            "failed segments".into(),
            format!("{}", c.n_failed),
            "-".into(),
        ),
        (
            "share improved on the true model".into(),
            pct(c.improved_share_true),
            format!("> {}", pct(p.improved_share_true_at_least)),
        ),
        (
            "median improvement, true model [mm]".into(),
            format!("{:.2}", c.improvement_true_mm.median),
            format!("{}", p.median_improvement_true_mm),
        ),
        (
            "median improvement, identified model [mm]".into(),
            format!("{:.2}", c.improvement_identified_mm.median),
            "-".into(),
        ),
        (
            "min improvement, identified model [mm] (>= 0)".into(),
            format!("{:.3}", c.improvement_identified_mm.min),
            "-".into(),
        ),
        (
            "height prediction error at 100 / 200 ms, mean [mm]".into(),
            format!(
                "{:.2} / {:.2}",
                at(&c.height_error, 100.0),
                at(&c.height_error, 200.0)
            ),
            "Fig. 3 left".into(),
        ),
    ];
    let mut s = String::from("| quantity | this run | paper |\n|---|---|---|\n");
    for (a, b, cc) in rows {
        s += &format!("| {a} | {b} | {cc} |\n");
    }
    s
}

fn at(b: &ErrorBand, t_ms: f64) -> f64 {
    b.time_ms
        .iter()
        .position(|t| (t - t_ms).abs() < 1e-6)
        .map_or(f64::NAN, |k| b.mean[k])
}

fn five(f: &FiveNumbers) -> String {
    format!(
        "min {:.2}, q1 {:.2}, median {:.2}, q3 {:.2}, max {:.2}",
        f.min, f.q1, f.median, f.q3, f.max
    )
}

fn markdown(out: &ReproOutput, wall: f64) -> String {
    let r = &out.report;
    let cfg = &r.config;
    let mut s = String::new();
    s += "# Reproduction of Section 4 (jumping robot)\n\n";
    s += &format!(
        "Command: `cargo xtask reproduce{}{}` (seed {}). Every number in the \"this run\" column is computed by this run; the paper column is typed from the paper.\n\n",
        if cfg.quick { " --quick" } else { "" },
        if cfg.seed != 1 {
            format!(" --seed {}", cfg.seed)
        } else {
            String::new()
        },
        cfg.seed
    );
    s += &table(out);
    s += "\n## Details\n\n";
    s += &format!(
        "- data: {} trials x {} samples at {} Hz, {} observations in the loss matrix ({} ground, {} aerial); {} redraws\n",
        cfg.data.n_trials,
        cfg.data.samples_per_trial,
        cfg.data.rate_hz,
        r.identification.n_observations,
        r.identification.n_ground,
        r.identification.n_aerial,
        r.data.redraws
    );
    s += &format!(
        "- candidates: {} (skipped segments: {}); selection integer cost {:.4e}, lower bound {:.4e}, gap {:.2e}\n",
        r.identification.n_candidates,
        r.identification.skipped_segments,
        r.identification.selection_cost_bound_gap[0],
        r.identification.selection_cost_bound_gap[1],
        r.identification.selection_cost_bound_gap[2]
    );
    s += &format!(
        "- separating line a_h h + a_v hdot + b = 0 (ground side > 0): a_h = {:.4e}, a_v = {:.4e}, b = {:.4e}\n",
        r.identification.separating_line[0],
        r.identification.separating_line[1],
        r.identification.separating_line[2]
    );
    s += &format!(
        "- improvement, true model [mm]: {}\n- improvement, identified model [mm]: {}\n",
        five(&r.control.improvement_true_mm),
        five(&r.control.improvement_identified_mm)
    );
    s += &format!(
        "- perturbation bound {:.3} N per 5 ms piece, actuator limit {:.3} N; free-flight gain bound {:.2} mm; optimizer (L-BFGS-B) mean iterations {:.1}, ended above its start in {} segments (nominal kept)\n",
        cfg.control.perturbation_limit_n,
        cfg.params.force_limit_n,
        r.control.free_flight_gain_bound_mm,
        r.control.mean_iterations,
        r.control.optimizer_worse
    );
    if let Some(f) = &r.control.first_failure {
        s += &format!("- first failed segment: {f}\n");
    }
    let t = &out.timings;
    s += &format!(
        "- wall time: data {:.2} s, identification {:.2} s, control {:.2} s, total with figures {:.1} s\n",
        t.data_s, t.identification_s, t.control_s, wall
    );
    s += "\n## Configuration\n\n```json\n";
    s += &serde_json::to_string_pretty(cfg).unwrap_or_default();
    s += "\n```\n";
    s
}

fn range_of(v: impl Iterator<Item = f64>, pad: f64) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for x in v.filter(|x| x.is_finite()) {
        lo = lo.min(x);
        hi = hi.max(x);
    }
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    let w = (hi - lo).max(1e-9);
    (lo - pad * w, hi + pad * w)
}

fn draw_fig2(out: &ReproOutput, path: &Path) -> anyhow::Result<()> {
    let root = BitMapBackend::new(path, (1500, 620)).into_drawing_area();
    root.fill(&WHITE)?;
    let (left, right) = root.split_horizontally(720);
    let sc = &out.ident.scatter;
    let (h0, h1) = range_of(sc.iter().map(|p| p.0), 0.05);
    let (v0, v1) = range_of(sc.iter().map(|p| p.1), 0.05);
    let mut ch = ChartBuilder::on(&left)
        .caption("Height-velocity, true modes", ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(h0..h1, v0..v1)?;
    ch.configure_mesh()
        .x_desc("height h [mm]")
        .y_desc("velocity dh/dt [mm/s]")
        .label_style(("sans-serif", 15))
        .draw()?;
    ch.draw_series(
        sc.iter()
            .filter(|p| p.2 == GROUND)
            .map(|p| Circle::new((p.0, p.1), 3, BLUE.stroke_width(1))),
    )?
    .label("mode 1 (ground)")
    .legend(|(x, y)| Circle::new((x, y), 4, BLUE.stroke_width(1)));
    ch.draw_series(
        sc.iter()
            .filter(|p| p.2 != GROUND)
            .map(|p| Cross::new((p.0, p.1), 3, RED.stroke_width(1))),
    )?
    .label("mode 2 (aerial)")
    .legend(|(x, y)| Cross::new((x, y), 4, RED.stroke_width(1)));
    // Learned line a_h h + a_v v + b = 0, drawn dashed.
    let [ah, av, b] = out.report.identification.separating_line;
    let n = 60;
    let pts: Vec<(f64, f64)> = if ah.abs() * (h1 - h0) < av.abs() * (v1 - v0) {
        (0..=n)
            .map(|k| {
                let h = h0 + (h1 - h0) * k as f64 / n as f64;
                (h, -(ah * h + b) / av)
            })
            .collect()
    } else {
        (0..=n)
            .map(|k| {
                let v = v0 + (v1 - v0) * k as f64 / n as f64;
                (-(av * v + b) / ah, v)
            })
            .collect()
    };
    let pts: Vec<(f64, f64)> = pts
        .into_iter()
        .filter(|(h, v)| *h >= h0 && *h <= h1 && *v >= v0 && *v <= v1)
        .collect();
    ch.draw_series(
        pts.chunks(2)
            .filter(|c| c.len() == 2)
            .map(|c| PathElement::new(vec![c[0], c[1]], BLACK.stroke_width(2))),
    )?
    .label("learned separating line")
    .legend(|(x, y)| PathElement::new(vec![(x - 10, y), (x + 10, y)], BLACK.stroke_width(2)));
    let l = out.report.config.params.rest_length_mm;
    ch.draw_series(std::iter::once(PathElement::new(
        vec![(l, v0), (l, v1)],
        RGBColor(150, 150, 150).stroke_width(1),
    )))?
    .label("true guard h = l")
    .legend(|(x, y)| {
        PathElement::new(
            vec![(x - 10, y), (x + 10, y)],
            RGBColor(150, 150, 150).stroke_width(1),
        )
    });
    ch.configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 15))
        .position(SeriesLabelPosition::UpperRight)
        .draw()?;

    // Right: representation errors, ground observations first.
    let truth: Vec<usize> = sc.iter().map(|p| p.2).collect();
    let mut order: Vec<usize> = (0..truth.len()).filter(|&o| truth[o] == GROUND).collect();
    let n_ground = order.len();
    order.extend((0..truth.len()).filter(|&o| truth[o] != GROUND));
    let rep = &out.ident.representation_error;
    let floor = 1e-6;
    let ymax = rep
        .iter()
        .flat_map(|r| r.iter().copied())
        .fold(floor, f64::max)
        * 2.0;
    let mut ch = ChartBuilder::on(&right)
        .caption(
            "Representation error of the selected submodels",
            ("sans-serif", 22),
        )
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..order.len() as f64, (floor..ymax).log_scale())?;
    ch.configure_mesh()
        .x_desc(format!(
            "observation (reordered: first {n_ground} ground, then {} aerial)",
            order.len() - n_ground
        ))
        .y_desc("representation error (normalized squared residual)")
        .label_style(("sans-serif", 15))
        .draw()?;
    for (k, (color, name)) in [(BLUE, "submodel 1 (ground)"), (RED, "submodel 2 (aerial)")]
        .into_iter()
        .enumerate()
    {
        ch.draw_series(
            order
                .iter()
                .enumerate()
                .map(|(x, &o)| Circle::new((x as f64, rep[k][o].max(floor)), 1, color.filled())),
        )?
        .label(name)
        .legend(move |(x, y)| Circle::new((x, y), 4, color.filled()));
    }
    ch.draw_series(std::iter::once(PathElement::new(
        vec![(n_ground as f64, floor), (n_ground as f64, ymax)],
        BLACK.stroke_width(1),
    )))?;
    ch.configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 15))
        .position(SeriesLabelPosition::UpperLeft)
        .draw()?;
    root.present()?;
    Ok(())
}

fn band_panel(
    area: &DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>,
    band: &ErrorBand,
    title: &str,
    ylabel: &str,
) -> anyhow::Result<()> {
    let (y0, y1) = range_of(
        band.q1.iter().chain(&band.q3).chain(&band.mean).copied(),
        0.08,
    );
    let t1 = band.time_ms.last().copied().unwrap_or(1.0);
    let mut ch = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..t1, y0..y1)?;
    ch.configure_mesh()
        .x_desc("time since maximum compression [ms]")
        .y_desc(ylabel)
        .label_style(("sans-serif", 14))
        .draw()?;
    let mut poly: Vec<(f64, f64)> = band
        .time_ms
        .iter()
        .copied()
        .zip(band.q3.iter().copied())
        .collect();
    poly.extend(
        band.time_ms
            .iter()
            .copied()
            .zip(band.q1.iter().copied())
            .rev(),
    );
    ch.draw_series(std::iter::once(Polygon::new(poly, BLUE.mix(0.25).filled())))?
        .label("interquartile range")
        .legend(|(x, y)| Rectangle::new([(x - 8, y - 5), (x + 8, y + 5)], BLUE.mix(0.25).filled()));
    ch.draw_series(LineSeries::new(
        band.time_ms.iter().copied().zip(band.mean.iter().copied()),
        BLUE.stroke_width(2),
    ))?
    .label("mean")
    .legend(|(x, y)| PathElement::new(vec![(x - 10, y), (x + 10, y)], BLUE.stroke_width(2)));
    ch.draw_series(std::iter::once(PathElement::new(
        vec![(0.0, 0.0), (t1, 0.0)],
        BLACK.stroke_width(1),
    )))?;
    ch.configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .position(SeriesLabelPosition::UpperLeft)
        .draw()?;
    Ok(())
}

fn box_panel(
    area: &DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>,
    values: &[f64],
    x_range: (f64, f64),
    title: &str,
    color: RGBColor,
) -> anyhow::Result<()> {
    let f = FiveNumbers::of(values);
    let iqr = f.q3 - f.q1;
    let (wl, wh) = (f.q1 - 1.5 * iqr, f.q3 + 1.5 * iqr);
    let lo_w = values
        .iter()
        .copied()
        .filter(|v| *v >= wl)
        .fold(f64::INFINITY, f64::min);
    let hi_w = values
        .iter()
        .copied()
        .filter(|v| *v <= wh)
        .fold(f64::NEG_INFINITY, f64::max);
    let mut ch = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(30)
        .build_cartesian_2d(x_range.0..x_range.1, 0.0..1.0)?;
    ch.configure_mesh()
        .x_desc("height improvement over nominal, 100 ms after maximum compression [mm]")
        .disable_y_mesh()
        .x_max_light_lines(1)
        .y_labels(0)
        .label_style(("sans-serif", 14))
        .draw()?;
    if values.is_empty() {
        return Ok(());
    }
    ch.draw_series(std::iter::once(Rectangle::new(
        [(f.q1, 0.35), (f.q3, 0.65)],
        color.mix(0.3).filled(),
    )))?
    .label(format!(
        "box: quartiles, line: median ({:.2} mm), n = {}",
        f.median,
        values.len()
    ))
    .legend(move |(x, y)| {
        Rectangle::new([(x - 8, y - 5), (x + 8, y + 5)], color.mix(0.3).filled())
    });
    ch.draw_series(std::iter::once(Rectangle::new(
        [(f.q1, 0.35), (f.q3, 0.65)],
        color.stroke_width(2),
    )))?;
    ch.draw_series(std::iter::once(PathElement::new(
        vec![(f.median, 0.35), (f.median, 0.65)],
        BLACK.stroke_width(3),
    )))?;
    for (a, b) in [(lo_w, f.q1), (f.q3, hi_w)] {
        ch.draw_series(std::iter::once(PathElement::new(
            vec![(a, 0.5), (b, 0.5)],
            color.stroke_width(1),
        )))?;
    }
    for w in [lo_w, hi_w] {
        ch.draw_series(std::iter::once(PathElement::new(
            vec![(w, 0.42), (w, 0.58)],
            color.stroke_width(1),
        )))?;
    }
    ch.draw_series(
        values
            .iter()
            .filter(|v| **v < wl || **v > wh)
            .map(|v| Cross::new((*v, 0.5), 4, color.stroke_width(1))),
    )?;
    ch.draw_series(std::iter::once(PathElement::new(
        vec![(0.0, 0.0), (0.0, 1.0)],
        RGBColor(120, 120, 120).stroke_width(1),
    )))?;
    ch.configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .position(SeriesLabelPosition::UpperLeft)
        .draw()?;
    Ok(())
}

fn draw_fig3(out: &ReproOutput, path: &Path) -> anyhow::Result<()> {
    let root = BitMapBackend::new(path, (1500, 820)).into_drawing_area();
    root.fill(&WHITE)?;
    let (left, right) = root.split_horizontally(760);
    let lp = left.split_evenly((2, 1));
    let c = &out.report.control;
    band_panel(
        &lp[0],
        &c.height_error,
        "Prediction error: height (identified - true)",
        "height error [mm]",
    )?;
    band_panel(
        &lp[1],
        &c.velocity_error,
        "Prediction error: velocity (identified - true)",
        "velocity error [mm/s]",
    )?;
    let rp = right.split_evenly((2, 1));
    let ii: Vec<f64> = out
        .control
        .segments
        .iter()
        .map(|s| s.improvement_identified_mm())
        .collect();
    let it: Vec<f64> = out
        .control
        .segments
        .iter()
        .map(|s| s.improvement_true_mm())
        .collect();
    let xr = range_of(ii.iter().chain(&it).copied().chain([0.0]), 0.06);
    box_panel(
        &rp[0],
        &ii,
        xr,
        "Jumping height improvement: identified model",
        BLUE,
    )?;
    box_panel(
        &rp[1],
        &it,
        xr,
        "Jumping height improvement: true model",
        RED,
    )?;
    root.present()?;
    Ok(())
}
