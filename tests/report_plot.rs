//! `tendon report FILE --plot DIR`: the figures parse as SVG and hold what
//! they say. A recorded run of the shipped sample-removal sequence draws its
//! cut as the square the file draws, at its size (read back from the drawn
//! polylines through the axes' tick labels); a hand-made recording with no run
//! draws what it can and says what it cannot; a file cut short still reports.

mod common;
use common::live::Live;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;
use tendon::console::sequence::RunState;
use tendon::link::protocol::{MOTORS, MotorReport, MotorState, PackState, Telemetry};
use tendon::pack::serve::{Impairments, in_process};
use tendon::pack::{Pack, PackConfig};
use tendon::profile::{BUILTIN_TEXT, Profile};
use tendon::record::report::report;
use tendon::record::{LinkRecord, QUEUE, Record, Recorder, SessionRecord};

fn temp(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("tendon-plot-{}-{name}", std::process::id()))
}

fn tendon(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_tendon")).args(args).output().expect("the binary runs")
}

/// `report --json --plot DIR`: the report's JSON.
fn report_json(file: &Path, dir: &Path) -> serde_json::Value {
    let out = tendon(&["report", &file.display().to_string(), "--json", "--plot", &dir.display().to_string()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("JSON")
}

/// A linear map from pixels to values, fitted (least squares) to tick labels.
struct Axis {
    slope: f64,
    offset: f64,
}

impl Axis {
    fn fit(ticks: &[(f64, f64)]) -> Axis {
        assert!(ticks.len() >= 3, "too few tick labels: {ticks:?}");
        let n = ticks.len() as f64;
        let (mp, mv) = (ticks.iter().map(|t| t.0).sum::<f64>() / n, ticks.iter().map(|t| t.1).sum::<f64>() / n);
        let spp: f64 = ticks.iter().map(|t| (t.0 - mp) * (t.0 - mp)).sum();
        let spv: f64 = ticks.iter().map(|t| (t.0 - mp) * (t.1 - mv)).sum();
        let slope = spv / spp;
        let axis = Axis { slope, offset: mv - slope * mp };
        for &(p, v) in ticks {
            // Pixels are whole: half a pixel off at most.
            assert!((axis.at(p) - v).abs() <= 0.6 * slope.abs(), "tick {v} at {p} off the line: {ticks:?}");
        }
        axis
    }

    fn at(&self, pixel: f64) -> f64 {
        self.slope * pixel + self.offset
    }
}

/// One view of a path figure, read back: the drawn polylines in data units.
struct View {
    /// Polylines stroked in the error's colours (the measured path).
    measured: Vec<Vec<(f64, f64)>>,
    /// Black polylines (the planned path's dashes).
    planned: Vec<Vec<(f64, f64)>>,
    /// mm per pixel along x and y.
    scale: (f64, f64),
}

fn number(s: &str) -> Option<f64> {
    s.trim().parse().ok()
}

/// The view whose caption is `caption` in a path figure: its region runs half
/// the distance to the neighbouring view's caption either side of its own.
fn read_view(svg: &roxmltree::Document, caption: &str, other: &str) -> View {
    let texts: Vec<roxmltree::Node> = svg.descendants().filter(|n| n.has_tag_name("text")).collect();
    let caption_x = |c: &str| {
        texts
            .iter()
            .find(|t| t.text().map(str::trim) == Some(c))
            .and_then(|t| number(t.attribute("x")?))
            .unwrap_or_else(|| panic!("no caption {c}"))
    };
    let (cx, ox) = (caption_x(caption), caption_x(other));
    let half = (ox - cx).abs() / 2.0;
    let inside = |x: f64| (x - cx).abs() < half;
    let mut xs = Vec::new();
    let mut ys = Vec::new();
    for t in &texts {
        let (Some(x), Some(y), Some(v)) =
            (t.attribute("x").and_then(number), t.attribute("y").and_then(number), t.text().and_then(number))
        else {
            continue;
        };
        if !inside(x) {
            continue;
        }
        match t.attribute("text-anchor") {
            Some("middle") => xs.push((x, v)),
            Some("end") => ys.push((y, v)),
            _ => {}
        }
    }
    let (ax, ay) = (Axis::fit(&xs), Axis::fit(&ys));
    let mut view = View { measured: Vec::new(), planned: Vec::new(), scale: (ax.slope.abs(), ay.slope.abs()) };
    for line in svg.descendants().filter(|n| n.has_tag_name("polyline")) {
        let points: Vec<(f64, f64)> = line
            .attribute("points")
            .unwrap_or_default()
            .split_whitespace()
            .filter_map(|p| {
                let (x, y) = p.split_once(',')?;
                Some((number(x)?, number(y)?))
            })
            .collect();
        if points.is_empty() || !points.iter().all(|p| inside(p.0)) {
            continue;
        }
        let data = points.iter().map(|&(x, y)| (ax.at(x), ay.at(y))).collect();
        match line.attribute("stroke") {
            Some("#000000") if line.attribute("opacity") == Some("1") => view.planned.push(data),
            Some("#000000") | Some("#FFFFFF") | None => {}
            Some(_) => view.measured.push(data),
        }
    }
    view
}

/// The shipped sample-removal sequence, run on the mock pack with its cut and
/// exit at 8 mm/s (1 and 2 in the file: over three minutes) and recorded; the
/// report's figure of the cut shows the square its waypoints draw.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_sample_removal_cut_is_drawn_as_its_square() {
    let shipped = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/profiles/paths/sample-removal.toml"))
        .expect("the shipped sequence");
    let faster = shipped.replace("feed_mm_s = 1.0", "feed_mm_s = 8.0").replace("feed_mm_s = 2.0", "feed_mm_s = 8.0");
    assert_ne!(faster, shipped, "the cut's feed is where this test expects it");
    let sequence = temp("sample-removal.toml");
    std::fs::write(&sequence, &faster).expect("written");

    // The square from the file: the cut stage's waypoints, drawn on the
    // surface; the tool goes cut_depth_mm deeper along the tool axis (+z).
    let file: toml::Table = toml::from_str(&shipped).expect("TOML");
    let stages = file["stages"].as_array().expect("stages");
    let cut_index = stages.iter().position(|s| s["kind"].as_str() == Some("cut")).expect("a cut stage");
    let corners: Vec<[f64; 3]> = stages[cut_index]["waypoints"]
        .as_array()
        .expect("waypoints")
        .iter()
        .map(|w| {
            let w = w.as_array().expect("a waypoint");
            std::array::from_fn(|i| w[i].as_float().expect("mm"))
        })
        .collect();
    let depth = file["cut_depth_mm"].as_float().expect("cut depth");
    let (x_lo, x_hi) = corners.iter().fold((f64::MAX, f64::MIN), |(lo, hi), c| (lo.min(c[0]), hi.max(c[0])));
    let (y_lo, y_hi) = corners.iter().fold((f64::MAX, f64::MIN), |(lo, hi), c| (lo.min(c[1]), hi.max(c[1])));
    let cut_z = corners[0][2] + depth;
    assert!((x_hi - x_lo - 40.0).abs() < 1e-9 && (y_hi - y_lo - 40.0).abs() < 1e-9, "the README's 40 mm square");

    let profile = Profile::builtin().expect("valid");
    let (link, _running) = in_process(Pack::new(PackConfig::from_profile(&profile)), Impairments::default());
    let recording = temp("sample-removal.mcap");
    let mut live = Live::start(link, 1000.0, Some(&recording));
    live.until("telemetry", 2.0, |c| c.pack.is_some()).await;
    live.char('A');
    live.until("arming", 2.0, |c| c.armed()).await;
    live.load(&sequence).await;
    live.char('r');
    live.until("the sequence", 150.0, |c| c.sequence.as_ref().is_some_and(|r| r.state == RunState::Finished)).await;
    live.for_a_while(0.3, |_| {}).await;
    live.quit().await;

    let dir = temp("sample-removal-figures");
    let _ = std::fs::remove_dir_all(&dir);
    let json = report_json(&recording, &dir);
    assert_eq!(json["runs"][0]["outcome"], "finished", "{:#}", json["runs"]);
    let written = json["figures"]["written"].as_array().expect("figures");
    let stage = cut_index + 1;
    let path_figure = written
        .iter()
        .find(|f| f["what"].as_str().is_some_and(|w| w.starts_with(&format!("run 1 stage {stage} "))))
        .unwrap_or_else(|| panic!("no figure of stage {stage}: {written:#?}"));
    for f in written {
        let text = std::fs::read_to_string(f["file"].as_str().expect("a path")).expect("written");
        roxmltree::Document::parse(&text).unwrap_or_else(|e| panic!("{f}: not SVG: {e}"));
    }
    let names: Vec<&str> = written.iter().filter_map(|f| f["file"].as_str()).collect();
    for name in ["run1-tip-error.svg", "following-error.svg", "link.svg"] {
        assert!(names.iter().any(|n| n.ends_with(name)), "{name} missing: {names:?}");
    }

    let text = std::fs::read_to_string(path_figure["file"].as_str().expect("a path")).expect("written");
    let svg = roxmltree::Document::parse(&text).expect("SVG");
    let top = read_view(&svg, "top view (x-y)", "side view (x-z)");
    let side = read_view(&svg, "side view (x-z)", "top view (x-y)");
    // Equal scales: a square looks square.
    for view in [&top, &side] {
        assert!((view.scale.0 - view.scale.1).abs() < 0.02 * view.scale.0, "{:?}", view.scale);
        assert!(!view.planned.is_empty() && !view.measured.is_empty());
    }
    // Every measured point of the cut lies on the square's outline, within
    // the mock's following error and a pixel; together they reach its corners.
    let tolerance = 0.5 + top.scale.0;
    let points: Vec<(f64, f64)> = top.measured.iter().flatten().copied().collect();
    for &(x, y) in &points {
        let off_outline = [(x - x_lo).abs(), (x - x_hi).abs(), (y - y_lo).abs(), (y - y_hi).abs()]
            .into_iter()
            .fold(f64::MAX, f64::min);
        let inside = x > x_lo - tolerance && x < x_hi + tolerance && y > y_lo - tolerance && y < y_hi + tolerance;
        assert!(inside && off_outline < tolerance, "({x:.2}, {y:.2}) is off the square");
    }
    for corner in [(x_lo, y_lo), (x_hi, y_lo), (x_hi, y_hi), (x_lo, y_hi)] {
        let nearest = points.iter().map(|p| (p.0 - corner.0).hypot(p.1 - corner.1)).fold(f64::MAX, f64::min);
        assert!(nearest < 2.0 * tolerance, "corner {corner:?}: nearest drawn point {nearest:.2} mm away");
    }
    // From the side the cut runs at the cut's depth below the surface (after
    // its plunge from above the plate).
    let zs: Vec<f64> = side.measured.iter().flatten().map(|p| p.1).collect();
    let at_depth = zs.iter().filter(|z| (**z - cut_z).abs() < tolerance).count();
    assert!(at_depth * 10 > zs.len() * 8, "{at_depth} of {} points at z = {cut_z}", zs.len());
    assert!(zs.iter().all(|z| *z < cut_z + tolerance), "no point deeper than the cut");

    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_file(recording);
    let _ = std::fs::remove_file(sequence);
}

fn session() -> SessionRecord {
    SessionRecord {
        version: "test".into(),
        link: "test".into(),
        profile_source: "built-in".into(),
        profile_toml: BUILTIN_TEXT.into(),
    }
}

/// Ten seconds at 1 kHz: armed, motor 3 lagging 5 counts but 40 at 6 s; the
/// link's statistics once a second, its round trip 1 ms but 4 ms at 6 s and
/// 20 frames lost in the seventh second.
fn hand_made(file: &Path) {
    let _ = std::fs::remove_file(file);
    let recorder = Recorder::start(file, session(), QUEUE).expect("a recording");
    // After the session record, which the recorder stamps now.
    let now = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).expect("after 1970");
    let t0 = u64::try_from(now.as_nanos()).expect("before 2554") + 1_000_000_000;
    for k in 0..10_000u64 {
        let commanded = [1000i32; MOTORS];
        let mut motors = [MotorReport { state: MotorState::Enabled, ..MotorReport::default() }; MOTORS];
        for (m, r) in motors.iter_mut().enumerate() {
            r.position = 1000 - if m == 2 { if k == 6000 { 40 } else { 5 } } else { 0 };
        }
        let t = Telemetry {
            time_us: k * 1000,
            last_setpoint: k,
            state: PackState::Armed,
            flags: 0,
            spindle_rpm: 0,
            refused: 0,
            motors,
        };
        recorder.record_at(t0 + k * 1_000_000, Record::telemetry(k, &t, &commanded));
        if k % 1000 == 999 {
            let s = (k + 1) / 1000;
            recorder.record_at(
                t0 + k * 1_000_000,
                Record::Link(LinkRecord {
                    event: "stats".into(),
                    sent: s * 1000,
                    received: s * 1000,
                    lost: if s >= 7 { 20 } else { 0 },
                    stale: 0,
                    sessions: 1,
                    errors: Default::default(),
                    round_trip_ms: Some(if s == 6 { 4.0 } else { 1.0 }),
                }),
            );
        }
        // Slower than the writer: nothing dropped.
        if k % 2000 == 0 {
            std::thread::sleep(Duration::from_millis(30));
        }
    }
    recorder.finish();
    assert_eq!(recorder.view().dropped, 0);
}

#[test]
fn a_recording_without_a_run_draws_what_it_can_and_says_what_it_cannot() {
    let file = temp("hand-made.mcap");
    hand_made(&file);
    let dir = temp("hand-made-figures").join("new");
    let _ = std::fs::remove_dir_all(&dir);
    let json = report_json(&file, &dir);
    let written: Vec<&str> =
        json["figures"]["written"].as_array().expect("figures").iter().filter_map(|f| f["file"].as_str()).collect();
    assert_eq!(written.len(), 2, "{written:?}");
    let not_drawn = json["figures"]["not_drawn"].as_array().expect("not drawn");
    assert!(not_drawn.iter().any(|n| n["why"] == "the recording holds no run of a sequence"), "{not_drawn:#?}");
    // The text names them too.
    let out = tendon(&["report", &file.display().to_string(), "--plot", &dir.display().to_string()]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("figures: 2 written"), "{text}");
    assert!(text.contains("not drawn: planned against measured tip path"), "{text}");

    // The following error: motor 3's peak of 40 counts, at 6 s.
    let following = std::fs::read_to_string(dir.join("following-error.svg")).expect("written");
    let svg = roxmltree::Document::parse(&following).expect("SVG");
    let texts: Vec<&str> =
        svg.descendants().filter_map(|n| n.has_tag_name("text").then(|| n.text().map(str::trim)).flatten()).collect();
    for want in ["motor 3", "motor 19 (gripper", "time (s)", "counts"] {
        assert!(texts.iter().any(|t| t.starts_with(want)), "{want} missing: {texts:?}");
    }
    let lines = svg.descendants().filter(|n| n.has_tag_name("polyline") && n.attribute("stroke") == Some("#000000"));
    assert!(lines.count() >= MOTORS, "a line per motor");

    // The link: both panels, named axes, a legend.
    let link = std::fs::read_to_string(dir.join("link.svg")).expect("written");
    let svg = roxmltree::Document::parse(&link).expect("SVG");
    let texts: Vec<&str> =
        svg.descendants().filter_map(|n| n.has_tag_name("text").then(|| n.text().map(str::trim)).flatten()).collect();
    for want in ["round trip (ms)", "frames lost (% of sent)", "time from the recording's start (s)"] {
        assert!(texts.contains(&want), "{want} missing: {texts:?}");
    }
    assert!(texts.iter().any(|t| t.starts_with("round trip, once a second")), "{texts:?}");

    // The library agrees on the numbers the figures show.
    let (r, series) = tendon::record::report::report_with_series(&file).expect("a report");
    assert_eq!(r.following[2].max_counts, 40);
    let peak = series.following.motor(2).find(|&(_, e)| e == 40).expect("the peak in a bin");
    // 6 s after the first frame (the recording starts with its session, before).
    let first = series.following.motor(2).next().expect("a first bin");
    let width = series.following.width_s;
    assert!((peak.0 - first.0 - 6.0).abs() <= width, "{peak:?} {first:?} {width}");
    assert_eq!(series.link.iter().filter(|l| l.event == "stats").count(), 10);

    let _ = std::fs::remove_dir_all(dir.parent().expect("a parent"));
    let _ = std::fs::remove_file(file);
}

#[test]
fn a_figure_directory_that_cannot_be_made_is_a_clear_error() {
    let file = temp("unwritable.mcap");
    hand_made(&file);
    // A directory under a plain file cannot be made, root or not.
    let blocker = temp("a-file");
    std::fs::write(&blocker, "not a directory").expect("written");
    let dir = blocker.join("figures");
    let out = tendon(&["report", &file.display().to_string(), "--plot", &dir.display().to_string()]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains(&format!("cannot create the figure directory {}", dir.display())), "{err}");
    assert!(err.contains("give --plot a directory you may write to"), "{err}");
    let _ = std::fs::remove_file(blocker);
    let _ = std::fs::remove_file(file);
}

/// A file cut short has no summary: it is read chunk by chunk to its last
/// complete one, as the whole file is up to there.
#[test]
fn a_report_on_a_file_cut_short_counts_what_its_complete_chunks_hold() {
    let file = temp("to-cut.mcap");
    hand_made(&file);
    let whole = std::fs::read(&file).expect("written");
    let cut = temp("cut-short.mcap");
    std::fs::write(&cut, &whole[..whole.len() * 2 / 3]).expect("written");
    let full = report(&file).expect("a report");
    let partial = report(&cut).expect("a report");
    assert!(!full.truncated && partial.truncated);
    assert_eq!(full.telemetry, 10_000);
    // Replay's reader counts the complete chunks' frames on its own.
    let mut chunks = tendon::record::chunks::ChunkFile::open(&cut).expect("readable");
    let mut telemetry = 0u64;
    chunks
        .walk(|step, file| {
            if let tendon::record::chunks::Step::Chunk(_, messages) = step {
                let topic = |c: &u16| file.channels.get(c).map(String::as_str);
                telemetry += messages.iter().filter(|(c, _, _)| topic(c) == Some("/tendon/telemetry")).count() as u64;
            }
            true
        })
        .expect("walked");
    assert!(telemetry > 0 && telemetry < 10_000, "{telemetry}");
    assert_eq!(partial.telemetry, telemetry);
    assert_eq!(partial.following[2].max_counts, if telemetry > 6000 { 40 } else { 5 });
    let _ = std::fs::remove_file(file);
    let _ = std::fs::remove_file(cut);
}
