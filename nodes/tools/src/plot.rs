//! Per-episode returns like the paper's Figures 4-11: the left arm (agent 0) in orange, the
//! right arm (agent 1) in green, their total in blue; from bags (`.mcap`) or training CSVs
//! (`runs/<name>/returns.csv`, `agent<i>.csv`, or a run folder). Several inputs (seeds) are drawn
//! as the mean over runs with a band of one standard deviation either side.
//!
//! SVG is written as text elements; PNG text is rasterised from a TrueType font found at run
//! time: `$QVEC_PLOT_FONT`, else DejaVu Sans / Liberation Sans / any `.ttf` under the usual font
//! folders. With none, the error says so (SVG output needs the font only for layout metrics,
//! so it uses the same lookup).

use anyhow::{anyhow, bail, Context, Result};
use plotters::prelude::*;
use std::path::{Path, PathBuf};

#[derive(Clone, Debug, clap::Args)]
pub struct PlotArgs {
    /// Bags (.mcap), CSVs (returns.csv / agent<i>.csv) or run folders (runs/<name>). Several:
    /// mean and band over them.
    #[arg(required = true)]
    pub inputs: Vec<PathBuf>,
    /// Output file (.png or .svg), or a stem without extension for both.
    #[arg(long, short, default_value = "returns")]
    pub out: PathBuf,
    #[arg(long)]
    pub title: Option<String>,
    /// Moving average over this many episodes (1: none).
    #[arg(long, default_value_t = 1)]
    pub smooth: usize,
    /// Image size in pixels, "W,H".
    #[arg(long, default_value = "900,540")]
    pub size: String,
}

/// Per-episode returns of one run: `returns[i][e]` for agent i, and the total.
#[derive(Clone, Debug, PartialEq)]
pub struct Returns {
    pub episodes: Vec<u64>,
    pub agents: Vec<Vec<f64>>,
    pub total: Vec<f64>,
}

/// Read one input.
pub fn load(path: &Path) -> Result<Returns> {
    let p = if path.is_dir() { path.join("returns.csv") } else { path.to_path_buf() };
    if p.extension().and_then(|e| e.to_str()) == Some("mcap") {
        let bag = qvec_bag::Bag::open(&p)?;
        let rows = qvec_bag::summary::episodes(&bag)?;
        let n = rows.iter().map(|r| r.returns.len()).max().unwrap_or(0);
        return Ok(Returns {
            episodes: rows.iter().map(|r| r.episode).collect(),
            agents: (0..n).map(|i| rows.iter().map(|r| r.returns.get(i).copied().unwrap_or(0.0)).collect()).collect(),
            total: rows.iter().map(|r| r.total).collect(),
        });
    }
    let text = std::fs::read_to_string(&p).with_context(|| format!("cannot read {}", p.display()))?;
    parse_csv(&text).with_context(|| format!("{}", p.display()))
}

/// A CSV with columns `episode`, `return_<i>`... and optionally `total`.
pub fn parse_csv(text: &str) -> Result<Returns> {
    let mut lines = text.lines().filter(|l| !l.trim().is_empty());
    let header: Vec<&str> = lines.next().ok_or_else(|| anyhow!("empty CSV"))?.split(',').map(str::trim).collect();
    let col = |name: &str| header.iter().position(|h| *h == name);
    let ep = col("episode").ok_or_else(|| anyhow!("no `episode` column (header {:?})", header))?;
    let mut ret = Vec::new();
    while let Some(c) = col(&format!("return_{}", ret.len())) {
        ret.push(c);
    }
    if ret.is_empty() {
        bail!("no `return_0` column (header {:?})", header);
    }
    let tot = col("total");
    let mut r = Returns { episodes: vec![], agents: vec![vec![]; ret.len()], total: vec![] };
    for (n, line) in lines.enumerate() {
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        let num = |c: usize| -> Result<f64> {
            f.get(c).ok_or_else(|| anyhow!("line {}: too few fields", n + 2))?.parse::<f64>().map_err(|e| anyhow!("line {}: {e}", n + 2))
        };
        r.episodes.push(num(ep)? as u64);
        let mut sum = 0.0;
        for (i, &c) in ret.iter().enumerate() {
            let v = num(c)?;
            sum += v;
            r.agents[i].push(v);
        }
        r.total.push(match tot {
            Some(c) => num(c)?,
            None => sum,
        });
    }
    Ok(r)
}

fn smooth(v: &[f64], w: usize) -> Vec<f64> {
    if w <= 1 {
        return v.to_vec();
    }
    (0..v.len())
        .map(|i| {
            let lo = i.saturating_sub(w - 1);
            v[lo..=i].iter().sum::<f64>() / (i + 1 - lo) as f64
        })
        .collect()
}

/// One curve: (episode, mean, mean - sd, mean + sd).
type Curve = Vec<(f64, f64, f64, f64)>;

fn mean_band(runs: &[&Vec<f64>], episodes: &[u64], w: usize) -> Curve {
    let len = runs.iter().map(|r| r.len()).min().unwrap_or(0);
    let sm: Vec<Vec<f64>> = runs.iter().map(|r| smooth(&r[..len], w)).collect();
    (0..len)
        .map(|e| {
            let xs: Vec<f64> = sm.iter().map(|r| r[e]).collect();
            let m = xs.iter().sum::<f64>() / xs.len() as f64;
            let sd = if xs.len() > 1 { (xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (xs.len() - 1) as f64).sqrt() } else { 0.0 };
            (episodes[e] as f64, m, m - sd, m + sd)
        })
        .collect()
}

const ORANGE: RGBColor = RGBColor(255, 127, 14);
const GREEN: RGBColor = RGBColor(44, 160, 44);
const BLUE: RGBColor = RGBColor(31, 119, 180);
const OTHERS: [RGBColor; 4] = [RGBColor(214, 39, 40), RGBColor(148, 103, 189), RGBColor(140, 86, 75), RGBColor(227, 119, 194)];

/// Agent i of n on every plot: its label and colour (two agents are the left and right arm).
fn agent_style(n: usize, i: usize) -> (String, RGBColor) {
    match (n, i) {
        (2, 0) => ("left arm".to_string(), ORANGE),
        (2, 1) => ("right arm".to_string(), GREEN),
        (_, 0) => ("agent 0".into(), ORANGE),
        (_, 1) => ("agent 1".into(), GREEN),
        _ => (format!("agent {i}"), OTHERS[(i - 2) % OTHERS.len()]),
    }
}

/// The curves to draw: (label, colour, curve).
pub fn curves(runs: &[Returns], w: usize) -> Result<Vec<(String, RGBColor, Curve)>> {
    let n = runs.iter().map(|r| r.agents.len()).min().unwrap_or(0);
    anyhow::ensure!(n > 0, "no returns to plot");
    let shortest = runs.iter().min_by_key(|r| r.episodes.len()).unwrap();
    let mut out = Vec::new();
    for i in 0..n {
        let (label, colour) = agent_style(n, i);
        let rs: Vec<&Vec<f64>> = runs.iter().map(|r| &r.agents[i]).collect();
        out.push((label, colour, mean_band(&rs, &shortest.episodes, w)));
    }
    let ts: Vec<&Vec<f64>> = runs.iter().map(|r| &r.total).collect();
    out.push(("total".into(), BLUE, mean_band(&ts, &shortest.episodes, w)));
    Ok(out)
}

/// A TrueType font for text: `$QVEC_PLOT_FONT`, else a common sans-serif, else any .ttf found.
pub fn find_font() -> Result<PathBuf> {
    if let Ok(p) = std::env::var("QVEC_PLOT_FONT") {
        let p = PathBuf::from(p);
        anyhow::ensure!(p.is_file(), "QVEC_PLOT_FONT={} is not a file", p.display());
        return Ok(p);
    }
    let dirs = ["/usr/share/fonts", "/usr/local/share/fonts", "/usr/share/fonts/truetype", "/Library/Fonts", "/System/Library/Fonts"];
    let preferred = ["DejaVuSans.ttf", "LiberationSans-Regular.ttf", "Arial.ttf", "NotoSans-Regular.ttf", "FreeSans.ttf"];
    let mut any = None;
    let mut stack: Vec<PathBuf> = dirs.iter().map(PathBuf::from).collect();
    let mut seen = 0;
    while let Some(d) = stack.pop() {
        let Ok(rd) = std::fs::read_dir(&d) else { continue };
        for e in rd.flatten() {
            let p = e.path();
            seen += 1;
            if seen > 20_000 {
                break;
            }
            if p.is_dir() {
                stack.push(p);
            } else if let Some(name) = p.file_name().and_then(|n| n.to_str()) {
                if preferred.contains(&name) {
                    return Ok(p);
                }
                if any.is_none() && name.to_ascii_lowercase().ends_with(".ttf") {
                    any = Some(p);
                }
            }
        }
    }
    any.ok_or_else(|| {
        anyhow!(
            "no TrueType font found for the plot's text (looked for DejaVuSans.ttf or any .ttf under /usr/share/fonts); \
             install one (e.g. `apt-get install fonts-dejavu-core`) or set QVEC_PLOT_FONT=/path/to/font.ttf"
        )
    })
}

fn register_font() -> Result<()> {
    static DONE: std::sync::OnceLock<std::result::Result<(), String>> = std::sync::OnceLock::new();
    DONE.get_or_init(|| {
        let p = find_font().map_err(|e| format!("{e:#}"))?;
        let bytes: &'static [u8] = Box::leak(std::fs::read(&p).map_err(|e| format!("cannot read font {}: {e}", p.display()))?.into_boxed_slice());
        plotters::style::register_font("sans-serif", FontStyle::Normal, bytes)
            .map_err(|_| format!("{} is not a usable TrueType font; set QVEC_PLOT_FONT", p.display()))
    })
    .clone()
    .map_err(|e| anyhow!(e))
}

fn draw<DB: DrawingBackend>(root: DrawingArea<DB, plotters::coord::Shift>, title: &str, cs: &[(String, RGBColor, Curve)]) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("drawing: {e:?}");
    root.fill(&WHITE).map_err(e)?;
    let pts = cs.iter().flat_map(|c| c.2.iter());
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &(x, _, lo, hi) in pts {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(lo);
        y1 = y1.max(hi);
    }
    if x0 > x1 {
        bail!("no episodes to plot");
    }
    if x1 - x0 < 1.0 {
        x1 = x0 + 1.0;
    }
    let pad = ((y1 - y0) * 0.05).max(1e-3);
    let (y0, y1) = (y0 - pad, y1 + pad);
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(42)
        .y_label_area_size(64)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(e)?;
    chart.configure_mesh().x_desc("episode").y_desc("return").label_style(("sans-serif", 14)).draw().map_err(e)?;
    for (_, colour, c) in cs {
        if c.iter().any(|p| p.3 > p.2) {
            let mut poly: Vec<(f64, f64)> = c.iter().map(|p| (p.0, p.3)).collect();
            poly.extend(c.iter().rev().map(|p| (p.0, p.2)));
            chart.draw_series(std::iter::once(Polygon::new(poly, colour.mix(0.2).filled()))).map_err(e)?;
        }
    }
    for (label, colour, c) in cs {
        let col = *colour;
        chart
            .draw_series(LineSeries::new(c.iter().map(|p| (p.0, p.1)), col.stroke_width(2)))
            .map_err(e)?
            .label(label.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2)));
    }
    legend(&mut chart, SeriesLabelPosition::LowerRight, 14)?;
    root.present().map_err(e)?;
    Ok(())
}

/// The legend box every plot of ours draws.
fn legend<'a, DB: DrawingBackend + 'a>(
    chart: &mut ChartContext<'a, DB, plotters::coord::cartesian::Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>>,
    position: SeriesLabelPosition,
    size: u32,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    chart
        .configure_series_labels()
        .position(position)
        .label_font(("sans-serif", size))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(|e| anyhow!("drawing: {e:?}"))
}

/// Draw the figure; returns the files written.
pub fn plot(args: &PlotArgs) -> Result<Vec<PathBuf>> {
    let runs: Vec<Returns> = args.inputs.iter().map(|p| load(p)).collect::<Result<_>>()?;
    let cs = curves(&runs, args.smooth.max(1))?;
    let (w, h) = args
        .size
        .split_once(',')
        .and_then(|(a, b)| Some((a.trim().parse::<u32>().ok()?, b.trim().parse::<u32>().ok()?)))
        .ok_or_else(|| anyhow!("--size {:?}: expected W,H in pixels", args.size))?;
    let title = args.title.clone().unwrap_or_else(|| {
        let names: Vec<String> = args.inputs.iter().map(|p| p.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default()).collect();
        if runs.len() > 1 {
            format!("returns per episode, mean and sd of {} runs", runs.len())
        } else {
            format!("returns per episode: {}", names.join(", "))
        }
    });
    register_font()?;
    let ext = args.out.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
    let targets: Vec<PathBuf> = match ext.as_deref() {
        Some("png") | Some("svg") => vec![args.out.clone()],
        _ => vec![args.out.with_extension("png"), args.out.with_extension("svg")],
    };
    for t in &targets {
        if let Some(d) = t.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(d).with_context(|| format!("cannot create {}", d.display()))?;
        }
        if t.extension().and_then(|e| e.to_str()) == Some("svg") {
            draw(SVGBackend::new(t, (w, h)).into_drawing_area(), &title, &cs)?;
        } else {
            draw(BitMapBackend::new(t, (w, h)).into_drawing_area(), &title, &cs)?;
        }
    }
    Ok(targets)
}

/// One evaluation episode's course for the episode plot: per control step.
pub struct EpisodeCourse {
    pub episode: u64,
    pub pot_height: Vec<f64>,
    pub tilt_deg: Vec<f64>,
    /// Each arm's joint-2 travel, [arm][step].
    pub j2: Vec<Vec<f64>>,
}

/// The episodes of a run's bag, from its SimState diagnostics.
pub fn courses_of_bag(bag: &qvec_bag::Bag) -> Result<Vec<EpisodeCourse>> {
    Ok(crate::episodes_from_bag(bag)?
        .into_iter()
        .map(|e| EpisodeCourse {
            episode: e.episode,
            pot_height: e.series.pot_height.clone(),
            tilt_deg: e.series.tilt_deg.clone(),
            j2: e.series.j2.clone(),
        })
        .collect())
}

/// Episode plot: pot height, tilt and each arm's joint-2 travel over the control steps, one
/// line per episode (the return plots' colours: left arm orange, right green; the pot blue),
/// three panels one above the other. PNG or SVG by the extension of `out`.
pub fn plot_episodes(courses: &[EpisodeCourse], title: &str, out: &Path, (w, h): (u32, u32)) -> Result<()> {
    anyhow::ensure!(!courses.is_empty(), "no episodes to plot");
    register_font()?;
    if let Some(d) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(d).with_context(|| format!("cannot create {}", d.display()))?;
    }
    if out.extension().and_then(|e| e.to_str()) == Some("svg") {
        draw_episodes(SVGBackend::new(out, (w, h)).into_drawing_area(), title, courses)
    } else {
        draw_episodes(BitMapBackend::new(out, (w, h)).into_drawing_area(), title, courses)
    }
}

fn draw_episodes<DB: DrawingBackend>(root: DrawingArea<DB, plotters::coord::Shift>, title: &str, courses: &[EpisodeCourse]) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("drawing: {e:?}");
    root.fill(&WHITE).map_err(e)?;
    let root = root.titled(title, ("sans-serif", 20)).map_err(e)?;
    let panels = root.split_evenly((3, 1));
    type Pick = fn(&EpisodeCourse) -> Vec<(&[f64], RGBColor, String)>;
    let specs: [(&str, Pick); 3] = [
        ("pot height (m)", |c| vec![(&c.pot_height[..], BLUE, "pot".into())]),
        ("tilt (deg)", |c| vec![(&c.tilt_deg[..], BLUE, "pot".into())]),
        ("joint-2 travel (rad)", |c| {
            c.j2.iter().enumerate().map(|(i, v)| {
                let (label, colour) = agent_style(c.j2.len(), i);
                (&v[..], colour, label)
            }).collect()
        }),
    ];
    for (k, (panel, (ylabel, pick))) in panels.iter().zip(specs).enumerate() {
        let series: Vec<(&[f64], RGBColor, String)> = courses.iter().flat_map(pick).collect();
        let n = series.iter().map(|s| s.0.len()).max().unwrap_or(1).max(2);
        let (mut y0, mut y1) = series.iter().flat_map(|s| s.0.iter()).fold((f64::MAX, f64::MIN), |(a, b), &v| (a.min(v), b.max(v)));
        if y0 > y1 {
            (y0, y1) = (0.0, 1.0);
        }
        let pad = ((y1 - y0) * 0.08).max(1e-3);
        let mut chart = ChartBuilder::on(panel)
            .margin(8)
            .x_label_area_size(if k == 2 { 36 } else { 20 })
            .y_label_area_size(64)
            .build_cartesian_2d(0f64..(n - 1) as f64, (y0 - pad)..(y1 + pad))
            .map_err(e)?;
        chart
            .configure_mesh()
            .x_desc(if k == 2 { "control step" } else { "" })
            .y_desc(ylabel)
            .x_label_formatter(&|x| format!("{x:.0}"))
            .label_style(("sans-serif", 13))
            .draw()
            .map_err(e)?;
        let mut labelled = std::collections::BTreeSet::new();
        for (values, colour, label) in series {
            let col = colour;
            let s = chart.draw_series(LineSeries::new(values.iter().enumerate().map(|(t, &v)| (t as f64, v)), col.mix(0.8).stroke_width(2))).map_err(e)?;
            if labelled.insert(label.clone()) {
                s.label(label).legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2)));
            }
        }
        legend(&mut chart, SeriesLabelPosition::UpperLeft, 13)?;
    }
    root.present().map_err(e)?;
    Ok(())
}
