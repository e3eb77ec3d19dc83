//! `openvln report`: training curves (`curves.csv` of one or more runs) drawn as PNG plots.
//!
//! `curves.csv` has a header `step,<metric>,...` and one line per logged step; an empty cell
//! means the metric was not measured at that step, and non-finite values are left out of the plot.

use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use anyhow::{Context, Result, anyhow, bail};
use plotters::prelude::*;

#[derive(clap::Args)]
pub struct ReportArgs {
    /// Run directories (each holding curves.csv) or curves.csv files
    #[arg(long, required = true, num_args = 1..)]
    runs: Vec<PathBuf>,
    /// Output directory
    #[arg(long, default_value = "out/report")]
    out: PathBuf,
}

/// Size of every plot, pixels.
const WIDTH: u32 = 800;
const HEIGHT: u32 = 500;

/// Vendored so that text never depends on the machine's fonts or fontconfig (see cli/assets/README.md).
static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// One run's curves: for each metric (in header order), its finite `(step, value)` points.
#[derive(Debug, Clone, PartialEq)]
pub struct Curves {
    /// The legend name: the run directory's name.
    pub name: String,
    pub columns: Vec<(String, Vec<(u64, f64)>)>,
}

/// One line of a plot: colour index, legend name, points.
pub type Series<'a> = (usize, &'a str, &'a [(u64, f64)]);

pub fn run(args: ReportArgs) -> Result<()> {
    let mut runs = args.runs.iter().map(|p| load(p)).collect::<Result<Vec<_>>>()?;
    disambiguate(&mut runs, &args.runs);

    // Every metric of any run, in order of first appearance.
    let mut metrics: Vec<&str> = Vec::new();
    for (name, _) in runs.iter().flat_map(|r| &r.columns) {
        if !metrics.contains(&name.as_str()) {
            metrics.push(name);
        }
    }

    std::fs::create_dir_all(&args.out).with_context(|| format!("cannot create {}", args.out.display()))?;
    let mut index = String::from("# Training curves\n\nRuns:\n\n");
    for (run, path) in runs.iter().zip(&args.runs) {
        writeln!(index, "- {}: `{}`", run.name, path.display())?;
    }
    for metric in &metrics {
        // Colours follow the run's position on the command line, so a run has one colour in every plot.
        let series: Vec<Series> = runs
            .iter()
            .enumerate()
            .filter_map(|(i, r)| {
                let (_, points) = r.columns.iter().find(|(m, _)| m == metric)?;
                Some((i, r.name.as_str(), points.as_slice()))
            })
            .collect();
        let file = format!("{}.png", file_stem(metric));
        let path = args.out.join(&file);
        write_png(&path, &render(metric, &series)?)?;
        println!("{}", path.display());
        write!(index, "\n## {metric}\n\n![{metric}]({file})\n")?;
    }
    let index_path = args.out.join("index.md");
    std::fs::write(&index_path, index).with_context(|| format!("cannot write {}", index_path.display()))?;
    println!("{}", index_path.display());
    Ok(())
}

/// Reads a run: a directory holding `curves.csv`, or the CSV file itself.
pub fn load(path: &Path) -> Result<Curves> {
    if !path.exists() {
        bail!("{}: no such run directory or curves.csv file", path.display());
    }
    let (dir, file) = if path.is_dir() { (path, path.join("curves.csv")) } else { (path.parent().unwrap_or(Path::new(".")), path.to_path_buf()) };
    let text = std::fs::read_to_string(&file).with_context(|| format!("cannot read curves file {}", file.display()))?;
    // `Path::file_name` of "." or "run/.." is None, hence the canonical path.
    let name = std::fs::canonicalize(dir)
        .ok()
        .and_then(|d| d.file_name().map(|n| n.to_string_lossy().into_owned()))
        .unwrap_or_else(|| dir.display().to_string());
    parse(&name, &text, &file)
}

/// Parses the text of a `curves.csv`; `file` is only used in error messages.
pub fn parse(name: &str, text: &str, file: &Path) -> Result<Curves> {
    let mut lines = text.lines().enumerate().map(|(i, l)| (i + 1, l.trim())).filter(|(_, l)| !l.is_empty());
    let (hn, header) = lines.next().ok_or_else(|| anyhow!("{}: empty file, expected a header `step,<metric>,...`", file.display()))?;
    let mut names = header.split(',').map(str::trim);
    if names.next() != Some("step") {
        bail!("{}:{hn}: the header must start with `step`, found `{header}`", file.display());
    }
    let mut columns: Vec<(String, Vec<(u64, f64)>)> = Vec::new();
    for metric in names {
        if metric.is_empty() || columns.iter().any(|(m, _)| m == metric) {
            bail!("{}:{hn}: empty or repeated metric name `{metric}` in the header", file.display());
        }
        columns.push((metric.to_string(), Vec::new()));
    }
    for (n, line) in lines {
        let at = || format!("{}:{n}", file.display());
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        if cells.len() != columns.len() + 1 {
            bail!("{}: expected {} cells (step and {} metrics), found {}", at(), columns.len() + 1, columns.len(), cells.len());
        }
        let step: u64 = cells[0].parse().with_context(|| format!("{}: step `{}` is not a non-negative integer", at(), cells[0]))?;
        for ((metric, points), cell) in columns.iter_mut().zip(&cells[1..]) {
            if cell.is_empty() {
                continue; // not measured at this step
            }
            let value: f64 = cell.parse().with_context(|| format!("{}: {metric} `{cell}` is not a number", at()))?;
            if value.is_finite() {
                points.push((step, value));
            }
        }
    }
    Ok(Curves { name: name.to_string(), columns })
}

/// Two runs from different parents may share a directory name (`a/ppo`, `b/ppo`); then the
/// legend shows the paths as given instead.
fn disambiguate(runs: &mut [Curves], paths: &[PathBuf]) {
    let mut count: HashMap<String, usize> = HashMap::new();
    for r in runs.iter() {
        *count.entry(r.name.clone()).or_default() += 1;
    }
    for (r, p) in runs.iter_mut().zip(paths) {
        if count[&r.name] > 1 {
            r.name = p.display().to_string();
        }
    }
}

/// A metric name made safe as a file name (it comes from a CSV header, so it could hold `/`).
fn file_stem(metric: &str) -> String {
    metric.chars().map(|c| if c.is_ascii_alphanumeric() || "_-.".contains(c) { c } else { '_' }).collect()
}

/// Draws one metric, one line per series; returns RGB8 pixels.
pub fn render(metric: &str, series: &[Series]) -> Result<Vec<u8>> {
    register_font()?;
    let series: Vec<_> = series.iter().filter(|(_, _, p)| !p.is_empty()).collect();
    let points = || series.iter().flat_map(|(_, _, p)| p.iter());
    let (x0, x1) = points().fold((u64::MAX, 0), |(lo, hi), &(x, _)| (lo.min(x), hi.max(x)));
    let (y0, y1) = points().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &(_, y)| (lo.min(y), hi.max(y)));
    let title = if series.is_empty() { format!("{metric} (no finite values)") } else { metric.to_string() };
    // Plotters needs non-empty ranges: pad a flat curve, and fall back to the unit square without data.
    let (x0, x1) = if series.is_empty() { (0, 1) } else { (x0, x1.max(x0 + 1)) };
    let (y0, y1) = match y1 - y0 {
        _ if series.is_empty() => (0.0, 1.0),
        span if span > 0.0 => (y0 - 0.05 * span, y1 + 0.05 * span),
        _ => {
            let pad = if y0 == 0.0 { 1.0 } else { 0.1 * y0.abs() };
            (y0 - pad, y1 + pad)
        }
    };

    let mut buf = vec![0u8; (WIDTH * HEIGHT * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (WIDTH, HEIGHT)).into_drawing_area();
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(&title, ("sans-serif", 22))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d(x0..x1, y0..y1)?;
        chart
            .configure_mesh()
            .x_desc("step")
            .y_desc(metric)
            .label_style(("sans-serif", 13))
            .axis_desc_style(("sans-serif", 15))
            .draw()?;
        for &&(colour, name, points) in &series {
            let style = ShapeStyle::from(Palette99::pick(colour).to_rgba()).stroke_width(2);
            chart
                .draw_series(LineSeries::new(points.iter().copied(), style))?
                .label(name)
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], style));
            if let [p] = points {
                // A line through one point draws nothing, so mark it.
                chart.draw_series(std::iter::once(Circle::new(*p, 4, style.filled())))?;
            }
        }
        if !series.is_empty() {
            // Keep the legend off the curves' ends: a falling metric (loss) leaves the upper right
            // empty, a rising one (success rate) the lower right.
            let ends = series.iter().map(|(_, _, p)| p[p.len() - 1].1).sum::<f64>() / series.len() as f64;
            let corner = if ends > 0.5 * (y0 + y1) { SeriesLabelPosition::LowerRight } else { SeriesLabelPosition::UpperRight };
            chart
                .configure_series_labels()
                .position(corner)
                .label_font(("sans-serif", 13))
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()?;
        }
        root.present()?;
    }
    Ok(buf)
}

/// Plotters' own `bitmap_encoder` would pull in the `image` crate; `png` is already a dependency.
fn write_png(path: &Path, rgb: &[u8]) -> Result<()> {
    let file = std::fs::File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
    let mut encoder = png::Encoder::new(std::io::BufWriter::new(file), WIDTH, HEIGHT);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder.write_header()?;
    writer.write_image_data(rgb)?;
    writer.finish().with_context(|| format!("cannot write {}", path.display()))
}

/// With the `ab_glyph` feature plotters knows no fonts until one is registered; every style above
/// asks for "sans-serif", which is also plotters' default family.
fn register_font() -> Result<()> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| plotters::style::register_font("sans-serif", FontStyle::Normal, FONT).is_ok());
    if ok { Ok(()) } else { bail!("the vendored font cli/assets/DejaVuSans.ttf does not parse") }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A fresh scratch directory per test (tests run in parallel).
    fn scratch(test: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("openvln-report-{}-{test}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    fn column<'a>(c: &'a Curves, metric: &str) -> &'a [(u64, f64)] {
        &c.columns.iter().find(|(m, _)| m == metric).unwrap().1
    }

    #[test]
    fn parse_skips_empty_cells_and_non_finite_values() {
        let text = "step,loss,val_sr\n0,1.5,\n10,NaN,0.25\n20,inf,\n\n30,0.5,-inf\n40,0.25,0.5\n";
        let c = parse("run", text, Path::new("curves.csv")).unwrap();
        assert_eq!(c.name, "run");
        assert_eq!(c.columns.iter().map(|(m, _)| m.as_str()).collect::<Vec<_>>(), ["loss", "val_sr"]);
        assert_eq!(column(&c, "loss"), [(0, 1.5), (30, 0.5), (40, 0.25)]);
        assert_eq!(column(&c, "val_sr"), [(10, 0.25), (40, 0.5)]);
    }

    #[test]
    fn malformed_lines_name_file_and_line() {
        let file = Path::new("runs/a/curves.csv");
        let err = parse("a", "step,loss\n0,1\n1,abc\n", file).unwrap_err();
        assert!(format!("{err:#}").contains("runs/a/curves.csv:3"), "{err:#}");
        let err = parse("a", "step,loss,kl\n0,1,2\n\n1,2\n", file).unwrap_err();
        assert!(format!("{err:#}").contains("runs/a/curves.csv:4"), "{err:#}");
        let err = parse("a", "step,loss\n-1,2\n", file).unwrap_err();
        assert!(format!("{err:#}").contains("runs/a/curves.csv:2"), "{err:#}");
        assert!(parse("a", "loss,step\n", file).is_err());
        assert!(parse("a", "", file).is_err());
    }

    #[test]
    fn missing_file_names_the_path() {
        let dir = scratch("missing");
        let err = load(&dir).unwrap_err();
        assert!(format!("{err:#}").contains(&dir.join("curves.csv").display().to_string()), "{err:#}");
        let err = load(&dir.join("nope")).unwrap_err();
        assert!(format!("{err:#}").contains(&dir.join("nope").display().to_string()), "{err:#}");
    }

    #[test]
    fn render_writes_an_800_by_500_png() {
        let dir = scratch("render");
        let a: Vec<(u64, f64)> = (0..50).map(|s| (s * 10, 1.0 / (1.0 + s as f64))).collect();
        let b = [(250, 0.3)];
        let rgb = render("loss", &[(0, "ppo", &a), (1, "grpo", &b)]).unwrap();
        // Something besides the white background was drawn.
        assert!(rgb.iter().any(|&v| v < 128));
        let path = dir.join("loss.png");
        write_png(&path, &rgb).unwrap();
        assert!(std::fs::metadata(&path).unwrap().len() > 0);
        let reader = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&path).unwrap())).read_info().unwrap();
        assert_eq!((reader.info().width, reader.info().height), (WIDTH, HEIGHT));
        // Degenerate inputs still draw: no data at all, and one flat point.
        render("val_sr", &[(0, "ppo", &[])]).unwrap();
        render("val_sr", &[(0, "ppo", &[(5, 0.0)])]).unwrap();
    }

    #[test]
    fn run_writes_one_png_per_metric_and_an_index() {
        let dir = scratch("run");
        for (run, csv) in [("ppo", "step,loss,kl\n0,1,0.1\n1,0.5,0.2\n"), ("grpo", "step,loss,val_sr\n0,2,\n2,1,0.5\n")] {
            std::fs::create_dir_all(dir.join(run)).unwrap();
            std::fs::write(dir.join(run).join("curves.csv"), csv).unwrap();
        }
        let out = dir.join("report");
        run(ReportArgs { runs: vec![dir.join("ppo"), dir.join("grpo/curves.csv")], out: out.clone() }).unwrap();
        for metric in ["loss", "kl", "val_sr"] {
            assert!(std::fs::metadata(out.join(format!("{metric}.png"))).unwrap().len() > 0, "{metric}");
        }
        let index = std::fs::read_to_string(out.join("index.md")).unwrap();
        assert!(index.contains("![loss](loss.png)") && index.contains("![val_sr](val_sr.png)"), "{index}");
        assert!(index.contains("- grpo: "), "{index}");
    }
}
