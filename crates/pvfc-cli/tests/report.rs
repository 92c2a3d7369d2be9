//! `pvfc report` and `pvfc animate` on real runs: the page is one self-contained file (nothing
//! fetched from the network), holds each run's data and scene, its script parses (and, where a
//! headless Chromium is installed, runs without errors); two runs overlay; the GIF is small;
//! bad run folders are errors that name the file.

use std::path::Path;
use std::process::{Command, Output};

fn temp_dir(name: &str) -> tempfile::TempDir {
    tempfile::Builder::new()
        .prefix(&format!("pvfc-report-{name}-"))
        .tempdir()
        .expect("a temporary folder")
}

fn pvfc() -> Command {
    Command::new(env!("CARGO_BIN_EXE_pvfc"))
}

fn run_ok(cmd: &mut Command) -> Output {
    let o = cmd.output().expect("runs pvfc");
    assert!(
        o.status.success(),
        "{cmd:?} failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

fn simulate(out: &Path, args: &[&str]) {
    run_ok(
        pvfc()
            .args(["simulate", "--no-plots", "--duration", "0.3", "--out"])
            .arg(out)
            .args(args),
    );
}

/// The text between `open` and the next `close` after it.
fn between<'a>(text: &'a str, open: &str, close: &str) -> &'a str {
    let start = text.find(open).unwrap_or_else(|| panic!("no `{open}`")) + open.len();
    let len = text[start..]
        .find(close)
        .unwrap_or_else(|| panic!("no `{close}` after `{open}`"));
    &text[start..start + len]
}

/// Checks the page is self-contained and well formed, and returns its data.
fn check_page(html: &str) -> serde_json::Value {
    assert!(html.starts_with("<!DOCTYPE html>"), "not an HTML page");
    assert!(html.trim_end().ends_with("</html>"), "page not closed");
    for needle in ["http://", "https://", "src=", "<link", "@import", "url("] {
        assert!(
            !html.contains(needle),
            "the page refers to something outside itself: `{needle}`"
        );
    }
    for tag in [
        "section", "script", "style", "figure", "main", "header", "canvas",
    ] {
        let opened = html.matches(&format!("<{tag}")).count();
        let closed = html.matches(&format!("</{tag}>")).count();
        assert_eq!(opened, closed, "<{tag}> opened {opened}, closed {closed}");
        assert!(opened > 0, "no <{tag}>");
    }
    let data = between(
        html,
        "<script type=\"application/json\" id=\"pvfc-data\">",
        "</script>",
    );
    serde_json::from_str(data).expect("the embedded data is JSON")
}

/// The page's script, as a file `node --check` can read.
fn check_script_parses(html: &str, dir: &Path) {
    let data_end = html.find("id=\"pvfc-data\">").expect("data") + 15;
    let rest = &html[data_end..];
    let script = between(
        &rest[rest.find("</script>").expect("end") + 9..],
        "<script>",
        "</script>",
    );
    assert!(script.contains("function"), "no script");
    let js = dir.join("report.js");
    std::fs::write(&js, script).expect("writes");
    match Command::new("node").arg("--check").arg(&js).output() {
        Ok(o) => assert!(
            o.status.success(),
            "the report's script does not parse: {}",
            String::from_utf8_lossy(&o.stderr)
        ),
        Err(_) => eprintln!("node not found: the script's syntax was not checked"),
    }
}

fn first_row(csv: &str, column: &str) -> f64 {
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    let i = header.iter().position(|h| *h == column).expect("column");
    lines
        .next()
        .expect("a row")
        .split(',')
        .nth(i)
        .expect("field")
        .parse()
        .expect("number")
}

#[test]
fn a_run_and_two_overlaid_runs_make_self_contained_reports() {
    let dir = temp_dir("two");
    let (rhc, passivity) = (dir.path().join("rhc"), dir.path().join("passivity"));
    simulate(&rhc, &["--report"]);
    simulate(&passivity, &["--controller", "passivity"]);
    assert!(
        rhc.join("scenario.toml").exists(),
        "simulate writes the scenario as run"
    );

    let html = std::fs::read_to_string(rhc.join("report.html")).expect("simulate --report");
    let data = check_page(&html);
    let runs = data.as_array().expect("one entry per run");
    assert_eq!(runs.len(), 1);
    check_script_parses(&html, dir.path());

    let out = dir.path().join("both.html");
    let o = run_ok(
        pvfc()
            .arg("report")
            .arg(&rhc)
            .arg(&passivity)
            .arg("--out")
            .arg(&out),
    );
    assert!(String::from_utf8_lossy(&o.stdout).contains("2 runs"));
    let html = std::fs::read_to_string(&out).expect("report");
    let data = check_page(&html);
    let runs = data.as_array().expect("runs");
    assert_eq!(runs.len(), 2);
    assert_eq!(runs[0]["controller"], "rhc");
    assert_eq!(runs[1]["controller"], "passivity");
    for (run, folder) in runs.iter().zip([&rhc, &passivity]) {
        // The data is the run's: rows, the first row's values, the summary's J_I.
        let csv = std::fs::read_to_string(folder.join("trajectory.csv")).expect("csv");
        let rows = csv.lines().count() - 1;
        assert_eq!(run["rows"], rows);
        let t = run["columns"]["t"].as_array().expect("t");
        assert_eq!(t.len(), rows, "a short run is embedded whole");
        for col in ["q1", "tau2", "er_px", "f1_u", "fbar4_v", "energy"] {
            let want = first_row(&csv, col);
            let got = run["columns"][col][0].as_f64().expect(col);
            assert!(
                (got - want).abs() <= 1e-5 * want.abs().max(1e-12),
                "{col}: {got} in the page, {want} in the CSV"
            );
        }
        let summary: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(folder.join("summary.json")).expect("summary"),
        )
        .expect("json");
        let table = run["table"].as_array().expect("table");
        let j_i = table
            .iter()
            .find(|r| r[0] == "J_I (33)")
            .expect("a J_I row")[1]
            .as_str()
            .expect("text")
            .parse::<f64>()
            .expect("a number");
        let want = summary["integral_cost"].as_f64().expect("J_I");
        assert!((j_i - want).abs() <= 1e-3 * want, "{j_i} vs {want}");
        // The scene: the planar arm, drawn at different places at the start and the end.
        let frames = run["scene"]["frames"].as_array().expect("scene frames");
        assert!(frames.len() >= 2 && frames.len() <= 400, "{}", frames.len());
        assert_eq!(run["scene"]["static"]["planar"], true);
        let elbow = |f: &serde_json::Value| f["joints"][1].clone();
        assert_ne!(elbow(&frames[0]), elbow(frames.last().expect("last")));
        assert_eq!(frames[0]["joints"].as_array().expect("joints").len(), 3);
    }
    assert_eq!(runs[0]["label"], "rhc");
    assert_eq!(runs[1]["label"], "passivity");
}

#[test]
fn a_pixels_mode_report_holds_the_camera_frames() {
    let dir = temp_dir("pixels");
    let run = dir.path().join("pixels");
    simulate(&run, &["--vision", "pixels", "--report"]);
    let html = std::fs::read_to_string(run.join("report.html")).expect("report");
    let data = check_page(&html);
    let frames = data[0]["camera_frames"]["frames"]
        .as_array()
        .expect("camera frames in pixels mode");
    assert!((2..=30).contains(&frames.len()), "{} frames", frames.len());
    for f in frames {
        // Base64 of the PNG signature.
        assert!(f["png"].as_str().expect("png").starts_with("iVBORw0KGgo"));
    }
    // A points-mode run has none.
    let points = dir.path().join("points");
    simulate(&points, &["--report"]);
    let html = std::fs::read_to_string(points.join("report.html")).expect("report");
    assert!(check_page(&html)[0]["camera_frames"].is_null());
}

/// A headless Chromium, if one is installed.
fn browser() -> Option<&'static str> {
    ["chromium", "chromium-browser", "google-chrome"]
        .into_iter()
        .find(|b| {
            Command::new(b)
                .arg("--version")
                .output()
                .is_ok_and(|o| o.status.success())
        })
}

/// Opens `page` in the browser: the script finishes without console errors, builds every
/// canvas, draws in under 2 s and passes its own interaction self-test; screenshots at the
/// start and later in the animation are drawn (not blank) and differ.
fn check_in_browser(browser: &str, page: &Path, later: f64, shots: &Path) {
    let o = Command::new(browser)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--enable-logging=stderr",
            "--v=0",
            "--window-size=1600,1400",
            "--dump-dom",
        ])
        .arg(format!("file://{}#selftest", page.display()))
        .output()
        .expect("runs the browser");
    let dom = String::from_utf8_lossy(&o.stdout);
    let log = String::from_utf8_lossy(&o.stderr);
    assert!(
        dom.contains("data-ready=\"1\""),
        "the script did not finish: {log}"
    );
    assert!(!dom.contains("<pre id=\"script-error\""), "{dom}");
    for line in log.lines().filter(|l| l.contains("CONSOLE")) {
        assert!(
            !line.contains("Uncaught") && !line.contains("Error"),
            "console error: {line}"
        );
    }
    assert!(dom.contains("<table class=\"summary\">"));
    assert!(
        dom.matches("<canvas").count() >= 2 + 2 * 15,
        "canvases missing"
    );
    let load_ms: f64 = between(&dom, "data-load-ms=\"", "\"")
        .parse()
        .expect("a time");
    assert!(load_ms < 2000.0, "the page took {load_ms} ms to draw");
    // Zoom, wheel, pan, reset, hover, legend toggles, seeking and orbiting, by the page's own
    // handlers.
    assert_eq!(between(&dom, "data-selftest=\"", "\""), "ok");
    let shot = |t: f64, name: &str| -> Vec<u8> {
        let png = shots.join(name);
        Command::new(browser)
            .args([
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--hide-scrollbars",
                "--window-size=1600,1400",
            ])
            .arg(format!("--screenshot={}", png.display()))
            .arg(format!("file://{}#t={t}", page.display()))
            .output()
            .expect("runs the browser");
        std::fs::read(&png).expect("a screenshot")
    };
    let (start, moved) = (shot(0.0, "start.png"), shot(later, "later.png"));
    assert!(
        start.len() > 50_000 && moved.len() > 50_000,
        "blank screenshots? {} and {} bytes",
        start.len(),
        moved.len()
    );
    assert_ne!(start, moved, "advancing the animation changed nothing");
}

#[test]
fn the_pages_run_in_a_headless_browser_without_errors() {
    let Some(browser) = browser() else {
        eprintln!("no headless Chromium: the page was not run in a browser");
        return;
    };
    let dir = temp_dir("browser");
    let (rhc, passivity) = (dir.path().join("rhc"), dir.path().join("passivity"));
    simulate(&rhc, &["--report"]);
    simulate(&passivity, &["--controller", "passivity"]);
    check_in_browser(browser, &rhc.join("report.html"), 0.25, &rhc);
    let both = dir.path().join("both.html");
    run_ok(
        pvfc()
            .arg("report")
            .arg(&rhc)
            .arg(&passivity)
            .arg("--out")
            .arg(&both),
    );
    check_in_browser(browser, &both, 0.25, &passivity);
}

#[test]
fn animate_writes_a_small_gif() {
    let dir = temp_dir("gif");
    let run = dir.path().join("run");
    simulate(&run, &[]);
    let gif = dir.path().join("run.gif");
    let o = run_ok(
        pvfc()
            .arg("animate")
            .arg(&run)
            .args(["--frames", "20", "--out"])
            .arg(&gif),
    );
    assert!(String::from_utf8_lossy(&o.stdout).contains("20 frames"));
    let bytes = std::fs::read(&gif).expect("gif");
    assert!(bytes.starts_with(b"GIF89a"), "not a GIF");
    assert!(bytes.len() < 2_000_000, "{} bytes", bytes.len());
    // 20 frames: 20 image descriptors (0x2C after a graphic control extension 0x21 0xF9 …).
    let frames = bytes.windows(2).filter(|w| w == &[0x21, 0xF9]).count();
    assert!(frames >= 20, "{frames} frames");
}

#[test]
fn bad_run_folders_are_errors_naming_the_file() {
    let dir = temp_dir("bad");
    let check = |args: &[&Path], wants: &str| {
        let mut cmd = pvfc();
        cmd.arg("report");
        for a in args {
            cmd.arg(a);
        }
        cmd.arg("--out").arg(dir.path().join("x.html"));
        let o = cmd.output().expect("runs pvfc");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "accepted: {args:?}");
        assert!(!err.contains("panicked"), "{err}");
        assert!(err.contains(wants), "`{wants}` not in: {err}");
    };
    let missing = dir.path().join("no-such-run");
    check(&[&missing], "no-such-run");
    let empty = dir.path().join("empty");
    std::fs::create_dir(&empty).expect("mkdir");
    check(&[&empty], "summary.json");
    std::fs::write(empty.join("summary.json"), "{\"scenario\": ").expect("writes");
    check(&[&empty], "summary.json");
    std::fs::write(
        empty.join("summary.json"),
        r#"{"scenario": "paper-sim", "controller": "rhc", "status": "complete"}"#,
    )
    .expect("writes");
    check(&[&empty], "trajectory.csv");
    std::fs::write(
        empty.join("trajectory.csv"),
        "t,q1,dq1,tau1,er_px,state_norm,energy\n0,1,2,x,4,5,6\n",
    )
    .expect("writes");
    check(&[&empty], "`x` is not a number");
    std::fs::write(empty.join("trajectory.csv"), "a,b\n1,2\n").expect("writes");
    check(&[&empty], "no column `t`");
    assert!(
        !dir.path().join("x.html").exists(),
        "no page from a bad run"
    );
    let o = pvfc().arg("animate").arg(&empty).output().expect("runs");
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("trajectory.csv"));
}
