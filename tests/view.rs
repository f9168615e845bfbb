//! `flyloop view` in a real browser: headless Chromium, offline, from `file://`, loads the
//! generated page, steps the replay to given wingbeats through the page's hash API, and reads
//! the page's state back from the DOM (`--dump-dom`) and its pixels from screenshots.
//!
//! Checked: the page loads with no network; the timeline spans the run; at a stored sample the
//! drawn body sits where `timeseries.csv` puts it and the drawn wing tips where the sim's
//! conventions (recomputed here from the crate docs, not from the viewer) put them; the fly is
//! drawn (non-background pixels where it is); the wings move between two instants (state,
//! pixels and screenshots differ); playing moves the replay on; the frame strip renders.
//!
//! Skips with a message when `chromium` is not installed (CI installs it).

use flyloop_tests::{read_csv, run_err, run_ok, rundir, scratch};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn chromium_exe() -> Option<PathBuf> {
    let exe = std::env::var_os("FLYLOOP_CHROMIUM")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("chromium"));
    let ok = Command::new(&exe)
        .arg("--version")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    ok.then_some(exe)
}

/// Runs headless Chromium on `url` with the product's flags (`viewer::chromium`: a fresh
/// profile and every network path closed), waiting at most two minutes.
fn chromium(exe: &Path, scratch_dir: &Path, extra: &[String], url: &str) -> Output {
    let profile = scratch_dir.join(format!("profile-{}", extra.len() + url.len()));
    let _ = std::fs::remove_dir_all(&profile);
    std::fs::create_dir_all(&profile).unwrap();
    let child = viewer::chromium::command(exe, &profile)
        .args(extra)
        .arg(url)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start chromium");
    let pid = child.id();
    let start = Instant::now();
    let waiter = std::thread::spawn(move || child.wait_with_output());
    while !waiter.is_finished() {
        if start.elapsed() > Duration::from_secs(120) {
            let _ = Command::new("kill").arg(pid.to_string()).status();
            panic!("chromium did not finish within 120 s on {url}");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let out = waiter.join().unwrap().expect("chromium output");
    let _ = std::fs::remove_dir_all(&profile);
    out
}

fn file_url(p: &Path) -> String {
    format!("file://{}", std::fs::canonicalize(p).unwrap().display())
}

/// The JSON the page wrote into `<pre id="flyloop-state">`.
fn page_state(exe: &Path, dir: &Path, html: &Path, hash: &str) -> Value {
    let url = format!("{}#{hash}", file_url(html));
    let out = chromium(exe, dir, &["--dump-dom".to_string()], &url);
    let dom = String::from_utf8_lossy(&out.stdout);
    let start = dom
        .find("<pre id=\"flyloop-state\">")
        .unwrap_or_else(|| panic!("no state element in the dumped DOM of {url}"))
        + "<pre id=\"flyloop-state\">".len();
    let end = start
        + dom[start..]
            .find("</pre>")
            .expect("end of the state element");
    let text = dom[start..end]
        .replace("&lt;", "<")
        .replace("&gt;", ">")
        .replace("&nbsp;", " ")
        .replace("&amp;", "&");
    assert!(
        !text.is_empty(),
        "the page wrote no state for #{hash}:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_str(&text).unwrap_or_else(|e| panic!("{e}: {text}"));
    assert!(v.get("error").is_none(), "the page reported {v}");
    v
}

/// Width and height from a PNG's header.
fn png_size(bytes: &[u8]) -> (u32, u32) {
    assert!(
        bytes.len() > 24 && bytes[..8] == *b"\x89PNG\r\n\x1a\n" && &bytes[12..16] == b"IHDR",
        "not a PNG"
    );
    let be = |i: usize| u32::from_be_bytes(bytes[i..i + 4].try_into().unwrap());
    (be(16), be(20))
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

fn v3(v: &Value) -> [f64; 3] {
    [f(&v[0]), f(&v[1]), f(&v[2])]
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// `q v q*` for a unit quaternion `[w, x, y, z]`.
fn rotate(q: [f64; 4], v: [f64; 3]) -> [f64; 3] {
    let [w, x, y, z] = q;
    let u = [x, y, z];
    let cross = |a: [f64; 3], b: [f64; 3]| {
        [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ]
    };
    let t = cross(u, v).map(|c| 2.0 * c);
    let ut = cross(u, t);
    [0, 1, 2].map(|k| v[k] + w * t[k] + ut[k])
}

/// A number (`index` of an array) of section `[section]` of the default fly preset.
fn preset_number(section: &str, key: &str, index: usize) -> f64 {
    let text =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("flies/cornell.toml"))
            .unwrap();
    let body = text
        .split(&format!("\n[{section}]\n"))
        .nth(1)
        .unwrap_or_else(|| panic!("no [{section}] in the preset"));
    let line = body
        .lines()
        .take_while(|l| !l.starts_with('['))
        .find(|l| l.starts_with(&format!("{key} =")))
        .unwrap_or_else(|| panic!("no {key} in [{section}] of the preset"));
    let value = line.split_once('=').unwrap().1.trim();
    let value = value.trim_start_matches('[').trim_end_matches(']');
    value.split(',').nth(index).unwrap().trim().parse().unwrap()
}

/// Where the sim's conventions (its crate docs) put a point of a wing, world frame, mm: the
/// right wing is `P Rz(phi + pi) Ry(-theta) Rx(psi)` at its hinge, `P` the stroke plane tilted
/// nose-down by the preset's angle; the left wing is the mirror image through the body's x-z
/// plane. `v_wing_m` is in the wing frame (x span, y towards the leading edge). With
/// `direction`, `v` is a direction: no hinge, no body position.
fn expected_world_mm(
    row: &[f64],
    col: &dyn Fn(&str) -> usize,
    left: bool,
    v_wing_m: [f64; 3],
    direction: bool,
) -> [f64; 3] {
    let side = if left { "l" } else { "r" };
    let phi = row[col(&format!("stroke_{side}_rad"))];
    let theta = row[col(&format!("deviation_{side}_rad"))];
    let psi = row[col(&format!("wing_pitch_{side}_rad"))];
    let chi = preset_number("body", "stroke_plane_to_body_axis_deg", 0).to_radians();
    let [x, y, z] = v_wing_m;
    // Rx(psi), then Ry(-theta), then Rz(phi + pi), then P (columns: forward, left, normal).
    let (y, z) = (y * psi.cos() - z * psi.sin(), y * psi.sin() + z * psi.cos());
    let (x, z) = (
        x * theta.cos() - z * theta.sin(),
        x * theta.sin() + z * theta.cos(),
    );
    let b = phi + std::f64::consts::PI;
    let (x, y) = (x * b.cos() - y * b.sin(), x * b.sin() + y * b.cos());
    let mut v = [
        x * chi.cos() + z * chi.sin(),
        y,
        -x * chi.sin() + z * chi.cos(),
    ];
    if !direction {
        let hinge = [0, 1, 2].map(|k| preset_number("wing", "right_hinge_m", k));
        for k in 0..3 {
            v[k] += hinge[k];
        }
    }
    if left {
        v[1] = -v[1];
    }
    let q = [
        row[col("qw")],
        row[col("qx")],
        row[col("qy")],
        row[col("qz")],
    ];
    let r = rotate(q, v);
    if direction {
        return r;
    }
    let pos = [row[col("x_m")], row[col("y_m")], row[col("z_m")]];
    [0, 1, 2].map(|k| (pos[k] + r[k]) * 1e3)
}

#[test]
fn replay_page_draws_the_fly_moves_the_wings_and_spans_the_run() {
    let Some(exe) = chromium_exe() else {
        eprintln!(
            "SKIPPED view test: chromium is not installed (Debian: apt-get install -y chromium; \
             or set FLYLOOP_CHROMIUM to a Chromium executable)"
        );
        return;
    };
    let d = scratch("view");
    let run = d.join("run");
    run_ok(&[
        "run",
        "--set",
        "run.wingbeats=30",
        "--set",
        "perturbation.pitch_deg=30",
        "--in-process",
        "--out",
        run.to_str().unwrap(),
    ]);
    let html = d.join("view.html");
    run_ok(&[
        "view",
        run.to_str().unwrap(),
        "--out",
        html.to_str().unwrap(),
    ]);
    let page = std::fs::read_to_string(&html).unwrap();
    assert!(page.len() > 500_000, "the page embeds three.js");
    for external in ["<script src=", "<link ", "@import"] {
        assert!(!page.contains(external), "the page loads {external}...");
    }

    let (header, rows) = read_csv(&run.join("timeseries.csv"));
    let rows: Vec<Vec<f64>> = rows
        .iter()
        .map(|r| r.iter().map(|x| x.parse().unwrap()).collect())
        .collect();
    let col = |name: &str| header.iter().position(|h| h == name).unwrap();
    let sim: Value = rundir::read_json(&run.join(rundir::SIM_INFO)).unwrap();
    let freq = f(&sim["wingbeat_frequency_hz"]);
    let last_wb = rows.last().unwrap()[col("wingbeat")];

    let times = [10.0, 10.25, 10.5];
    let v = page_state(&exe, &d, &html, "test=10,10.25,10.5");
    let steps = v["steps"].as_array().expect("steps");
    assert_eq!(steps.len(), times.len());
    for (step, &wb) in steps.iter().zip(&times) {
        let s = &step["state"];
        // The timeline spans the run.
        let tl = &s["timeline"];
        assert_eq!(f(&tl["start_wingbeat"]), 0.0);
        assert_eq!(f(&tl["end_wingbeat"]), last_wb);
        assert_eq!(f(&tl["run_wingbeats"]), f(&sim["wingbeats"]));
        assert_eq!(f(&tl["slider_max"]), last_wb);
        assert!((f(&tl["duration_s"]) - last_wb / freq).abs() < 1e-9);
        assert_eq!(
            s["frames"].as_u64(),
            Some(rows.len() as u64),
            "no decimation"
        );
        // At a stored sample the page shows that sample exactly.
        let i = rows
            .iter()
            .position(|r| (r[col("wingbeat")] - wb).abs() < 1e-9)
            .expect("a sample at the wingbeat");
        assert_eq!(s["frame"].as_u64(), Some(i as u64));
        assert_eq!(s["interpolated"], Value::Bool(false));
        assert!((f(&s["wingbeat"]) - wb).abs() < 1e-9);
        let row = &rows[i];
        let pos = [row[col("x_m")], row[col("y_m")], row[col("z_m")]].map(|x| x * 1e3);
        assert!(
            dist(v3(&s["body"]["pos_mm"]), pos) < 1e-3,
            "body at {pos:?}: {s}"
        );
        for (n, side) in ["r", "l"].iter().enumerate() {
            let w = &s["wings"][n];
            let got = f(&w["angles_rad"]["stroke"]);
            assert!((got - row[col(&format!("stroke_{side}_rad"))]).abs() < 1e-3);
            let wing_len = preset_number("wing", "length_m", 0);
            let tip = v3(&w["tip_world_mm"]);
            let want = expected_world_mm(row, &col, n == 1, [wing_len, 0.0, 0.0], false);
            assert!(
                dist(tip, want) < 0.01,
                "{side} wing tip drawn at {tip:?}, the sim's conventions put it at {want:?}"
            );
            // The wing pitch: where the leading edge faces.
            let le = v3(&w["leading_edge_dir_world"]);
            let want = expected_world_mm(row, &col, n == 1, [0.0, 1.0, 0.0], true);
            assert!(
                dist(le, want) < 1e-3,
                "{side} leading edge drawn facing {le:?}, the sim's conventions say {want:?}"
            );
        }
        // The fly is drawn: its own pixels, and non-background pixels where it is.
        let p = &step["pixels"];
        let fly_px = f(&p["fly_pixels"]);
        assert!(fly_px > 1500.0, "only {fly_px} fly pixels: {p}");
        assert!(f(&p["wing_pixels"]) > 300.0, "wings not drawn: {p}");
        let box_px = f(&p["non_background_in_fly_box"]);
        assert!(
            box_px >= 0.9 * fly_px && box_px <= f(&p["fly_box_area"]),
            "{box_px} non-background pixels in the fly's box: {p}"
        );
    }
    // The wings move between the frames: angles, tips and their pixels.
    for k in 1..steps.len() {
        let (a, b) = (&steps[k - 1], &steps[k]);
        let stroke = |s: &Value| f(&s["state"]["wings"][0]["angles_rad"]["stroke"]);
        assert!((stroke(a) - stroke(b)).abs() > 0.3, "stroke did not change");
        let tip = |s: &Value| v3(&s["state"]["wings"][0]["tip_world_mm"]);
        assert!(dist(tip(a), tip(b)) > 0.5, "right wing tip did not move");
        let map = |s: &Value| s["pixels"]["wing_map"].as_str().unwrap().to_string();
        let differ = map(a)
            .bytes()
            .zip(map(b).bytes())
            .filter(|(x, y)| x != y)
            .count();
        assert!(
            differ >= 5,
            "wing pixels nearly the same ({differ} cells differ)"
        );
    }

    check_playing(&exe, &d, &html);
    check_screenshots(&exe, &d, &html);
    check_frame_strip(&exe, &d, &run);
}

/// Playing the replay moves it on at the speed asked.
fn check_playing(exe: &Path, d: &Path, html: &Path) {
    // Play: from wingbeat 10 at 1/250 of real time (one wingbeat a second) the replay moves
    // on by exactly the speed times the animation time it credited to playing. That time is
    // the wall clock's, at most a tenth of a second a frame, so it is positive and no more
    // than the time waited (plus the report's own delay); how much of it a headless
    // browser on a loaded machine gets to draw is not asserted.
    // A browser starved of CPU for the whole wait draws no frame and credits nothing: then
    // the same check once more with a longer wait (seen at a load average of 8 on 2 cores).
    let mut p = page_state(exe, d, html, "seek=10&speed=0.004&play=1500");
    let mut waited = 1.5;
    if f(&p["played_s"]) == 0.0 {
        p = page_state(exe, d, html, "seek=10&speed=0.004&play=6000");
        waited = 6.0;
    }
    assert_eq!(p["playing"], Value::Bool(true), "{p}");
    let (w, played) = (f(&p["wingbeat"]), f(&p["played_s"]));
    assert!(
        played > 0.0 && played < waited + 1.5,
        "played {played} s in {waited} s: {p}"
    );
    let expected = 10.0 + played * 0.004 * 250.0;
    assert!(
        (w - expected).abs() < 1e-3,
        "played {played} s at 1/250 of real time to wingbeat {w}, expected {expected}"
    );
}

/// Screenshots of two instants differ.
fn check_screenshots(exe: &Path, d: &Path, html: &Path) {
    // Screenshots of two instants: real PNGs of the window's size, not the same picture.
    let mut shots = Vec::new();
    for wb in ["10", "10.25"] {
        let png = d.join(format!("shot-{wb}.png"));
        let out = chromium(
            exe,
            d,
            &[
                "--window-size=1000,700".to_string(),
                format!("--screenshot={}", png.display()),
            ],
            &format!("{}#seek={wb}", file_url(html)),
        );
        assert!(
            png.is_file(),
            "no screenshot: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let bytes = std::fs::read(&png).unwrap();
        assert_eq!(png_size(&bytes), (1000, 700));
        shots.push(bytes);
    }
    assert!(shots[0] != shots[1], "the two instants look the same");
}

/// `flyloop view --frames` writes the strip of key moments.
fn check_frame_strip(exe: &Path, d: &Path, run: &Path) {
    // The frame strip through the command.
    let frames = d.join("frames");
    run_ok(&[
        "view",
        run.to_str().unwrap(),
        "--out",
        d.join("strip-view.html").to_str().unwrap(),
        "--frames",
        frames.to_str().unwrap(),
        "--at",
        "1.25,5.25",
        "--chromium",
        exe.to_str().unwrap(),
    ]);
    let strip = std::fs::read(frames.join("strip.png")).expect("strip.png");
    assert_eq!(png_size(&strip), (2 * 320, 270));
}

/// Long runs are decimated to the frame cap, the timeline still ends at the run's end.
#[test]
fn long_runs_are_capped_and_keep_their_end() {
    let d = scratch("view-cap");
    let run = d.join("run");
    run_ok(&[
        "run",
        "--set",
        "run.wingbeats=60",
        "--in-process",
        "--out",
        run.to_str().unwrap(),
    ]);
    let html = d.join("v.html");
    run_ok(&[
        "view",
        run.to_str().unwrap(),
        "--out",
        html.to_str().unwrap(),
        "--max-frames",
        "300",
    ]);
    let page = std::fs::read_to_string(&html).unwrap();
    let start = page.find("\"decimation\":").unwrap();
    let dec: Value = serde_json::Deserializer::from_str(&page[start + 13..])
        .into_iter::<Value>()
        .next()
        .unwrap()
        .unwrap();
    // 60 wingbeats x 20 samples: 10 per wingbeat (the least kept) is still 601 frames, so
    // every 3rd wingbeat.
    assert_eq!(dec["row_stride"], 2, "{dec}");
    assert_eq!(dec["wingbeat_stride"], 3, "{dec}");
    assert!(dec["frames"].as_u64().unwrap() <= 300, "{dec}");
}

/// `flyloop view` on a sweep point flown at output.level = "summary" (a sweep's default) is
/// refused with an error that names the folder, the level and the two ways to get a time
/// series; the first of them, followed, gives a point the viewer replays; the sweep's folder
/// (or its points/) is named as such, with a point to view. They used to fail with
/// "cannot read .../timeseries.csv" (or ".../scenario.toml"): No such file or directory.
#[test]
fn a_summary_level_sweep_point_is_refused_naming_the_level_and_how_to_get_a_time_series() {
    let d = scratch("view-summary-level");
    let sweep = d.join("tiny.toml");
    std::fs::write(
        &sweep,
        "[sweep]\nname = \"tiny\"\n[base]\nrun.wingbeats = 4\n\
         [[axis]]\npath = \"schedule.delay_wingbeats\"\nvalues = [0.0, 0.5]\n",
    )
    .unwrap();
    let out = d.join("out");
    let (sweep_s, out_s) = (sweep.to_str().unwrap(), out.to_str().unwrap());
    run_ok(&[
        "sweep",
        sweep_s,
        "--in-process",
        "--no-plots",
        "--out",
        out_s,
    ]);
    let point = std::fs::read_dir(out.join("points"))
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .min()
        .unwrap();
    let label = point.file_name().unwrap().to_str().unwrap().to_string();
    assert!(!point.join(rundir::TIMESERIES).exists());
    // The sweep's folder, or its points/ folder, is named for what it is, with a point to view.
    for d in [out.clone(), out.join("points")] {
        let e = run_err(&["view", d.to_str().unwrap()]);
        assert!(
            e.contains("the output folder of a sweep")
                && e.contains(&format!("flyloop view {}", point.display())),
            "{e}"
        );
    }
    let e = run_err(&["view", point.to_str().unwrap()]);
    for part in [
        point.to_str().unwrap(),
        "output.level = \"summary\"",
        "no time series",
        &format!("flyloop sweep {sweep_s} --out {out_s} --keep-runs {label}"),
        &format!("flyloop run {}", point.join(rundir::SCENARIO).display()),
        "--set output.level=full",
    ] {
        assert!(e.contains(part), "the error does not say {part:?}: {e}");
    }
    // Following the first way: the sweep again, keeping that point's run.
    run_ok(&[
        "sweep",
        sweep_s,
        "--in-process",
        "--no-plots",
        "--out",
        out_s,
        "--keep-runs",
        &label,
    ]);
    assert!(point.join(rundir::TIMESERIES).is_file());
    run_ok(&["view", point.to_str().unwrap()]);
    assert!(point.join(rundir::VIEW).is_file());
}
