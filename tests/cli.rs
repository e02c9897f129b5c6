//! The `tendon` binary as a user runs it: outputs, exit codes, one-line errors.

use std::path::PathBuf;
use std::process::{Command, Output};
use tendon::kinematics::tool_pose;
use tendon::math::rad;
use tendon::profile::{BUILTIN_TEXT, Profile};
use tendon::shape::ArmShape;

fn tendon(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_tendon")).args(args).output().expect("the binary runs")
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A refusal: exit code 1 and one line on stderr, no panic, no backtrace.
fn assert_refused(o: &Output, says: &str) {
    let err = stderr(o);
    assert_eq!(o.status.code(), Some(1), "stderr: {err}");
    assert!(!err.contains("panicked") && !err.contains("backtrace"), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(err.starts_with("tendon: "), "{err}");
    assert!(err.contains(says), "expected {says:?} in {err}");
}

fn temp_file(name: &str, text: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("tendon-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join(name);
    std::fs::write(&path, text).expect("write temp file");
    path
}

#[test]
fn fk_json_is_one_object_with_the_documented_fields() {
    let o = tendon(&["fk", "--arm", "left", "--angles", "30,0,20,90,10,-45", "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_str(&stdout(&o)).expect("JSON");
    assert_eq!(v["arm"], "left");
    assert_eq!(v["tool"], "grinder");
    assert_eq!(v["shape"].as_array().map(Vec::len), Some(3));
    assert_eq!(v["shape"][2]["phi_deg"].as_f64().map(|p| (p + 45.0).abs() < 1e-9), Some(true));
    assert_eq!(v["cables"].as_array().map(Vec::len), Some(9));
    assert_eq!(v["section_ends"].as_array().map(Vec::len), Some(3));
    // The geometry it used is echoed.
    assert_eq!(v["geometry"]["base"]["position_mm"][0], -80.0);
    assert_eq!(v["geometry"]["sections"][0]["segments"], 14);
    let angle = v["geometry"]["sections"][2]["cable_angles_deg"][1].as_f64().expect("number");
    assert!((angle - 120.0).abs() < 1e-9, "{angle}");
    assert_eq!(v["geometry"]["tool_frame"]["position_mm"][2], 40.0);
    // Degrees on the command line are the radians of the model.
    let profile = Profile::builtin().expect("valid");
    let arm = profile.arm("left").expect("left");
    let shape = ArmShape::from_theta_phi([(rad(30.0), 0.0), (rad(20.0), rad(90.0)), (rad(10.0), rad(-45.0))]);
    let expected = tool_pose(arm, &shape).translation.vector;
    for k in 0..3 {
        let got = v["tip"]["position_mm"][k].as_f64().expect("number");
        assert!((got - expected[k]).abs() < 1e-9, "{got} vs {}", expected[k]);
    }
    // Every change is length minus straight, and counts follow the motor map.
    for c in v["cables"].as_array().expect("cables") {
        let (l, s, d) = (c["length_mm"].as_f64(), c["straight_mm"].as_f64(), c["change_mm"].as_f64());
        let (Some(l), Some(s), Some(d)) = (l, s, d) else { panic!("{c}") };
        assert!((l - s - d).abs() < 1e-9);
        let counts = c["counts"].as_i64().expect("counts");
        let expected_counts = (d * 16384.0 / (2.0 * std::f64::consts::PI * 10.0)).round() as i64;
        assert_eq!(counts, expected_counts);
    }
}

#[test]
fn fk_straight_arm_text() {
    let o = tendon(&["fk", "--arm", "right", "--angles", "0,0,0,0,0,0"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = stdout(&o);
    // Right base at x = +80, 540 mm of arm plus the 30 mm gripper frame.
    assert!(out.contains("x    80.000   y     0.000   z   570.000"), "{out}");
    assert!(out.contains("arm right (gripper)"));
}

#[test]
fn fk_accepts_negative_first_angle_values_as_numbers() {
    // A negative theta is refused as out of range, not misread as a flag.
    let o = tendon(&["fk", "--arm", "left", "--angles", "-5,0,0,0,0,0"]);
    assert_refused(&o, "theta of section 1 (base) is -5 degrees");
}

#[test]
fn fk_bad_input_is_one_line_and_exit_code_one() {
    assert_refused(&tendon(&["fk", "--arm", "middle", "--angles", "0,0,0,0,0,0"]), "no arm named \"middle\"");
    assert_refused(&tendon(&["fk", "--arm", "left", "--angles", "0,0,0"]), "expected 6 comma-separated angles");
    assert_refused(&tendon(&["fk", "--arm", "left", "--angles", "0,0,95,0,0,0"]), "between 0 and 90 degrees");
    assert_refused(&tendon(&["fk", "--arm", "left", "--angles", "0,0,a,0,0,0"]), "is not a number");
    assert_refused(
        &tendon(&["fk", "--arm", "left", "--angles", "0,0,0,0,0,0", "--profile", "/nonexistent.toml"]),
        "cannot read profile /nonexistent.toml",
    );
}

#[test]
fn fk_with_a_broken_profile_names_file_and_line() {
    let path = temp_file("broken.toml", &BUILTIN_TEXT.replacen("segments = 12", "segments = 0", 1));
    let shown = path.display().to_string();
    let o = tendon(&["fk", "--arm", "left", "--angles", "0,0,0,0,0,0", "--profile", &shown]);
    let line = BUILTIN_TEXT.lines().position(|l| l == "segments = 12").expect("line") + 1;
    assert_refused(&o, &format!("{shown}:{line}:"));
    assert!(stderr(&o).contains("section 2 (middle) / segments"));
}

#[test]
fn check_accepts_the_shipped_profile_and_refuses_a_broken_one() {
    let shipped = concat!(env!("CARGO_MANIFEST_DIR"), "/profiles/ma2023.toml");
    let o = tendon(&["check", shipped]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("ok: profile \"ma2023\", 2 arms, 19 position motors and a spindle"));

    let broken = temp_file("two-problems.toml", &BUILTIN_TEXT.replacen("length_mm = 210.0", "length_mm = -1", 2));
    let o = tendon(&["check", shipped, &broken.display().to_string()]);
    assert_eq!(o.status.code(), Some(1));
    let err = stderr(&o);
    assert_eq!(err.matches("length_mm: is -1 mm").count(), 2, "{err}");
    assert!(err.contains("1 of 2 files refused"));
}

#[test]
fn state_prints_both_arms_at_home() {
    let o = tendon(&["state"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = stdout(&o);
    assert!(out.contains("arm left (grinder)") && out.contains("arm right (gripper)"), "{out}");
    assert!(out.contains("spindle on arm left: motor 20"));
}

#[test]
fn the_console_without_a_terminal_says_what_to_do() {
    // No command opens the console; with no terminal it must refuse, not scribble.
    let log = std::env::temp_dir().join(format!("tendon-cli-{}.log", std::process::id()));
    let log_arg = log.to_str().expect("utf-8 temp dir");
    let o = tendon(&["--log", log_arg]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("the console needs a terminal") && stderr(&o).contains("tendon state"),
        "{}",
        stderr(&o)
    );
    let o = tendon(&["--log", log_arg, "console", "--link", "tcp://x:1"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("--link: unknown link"), "{}", stderr(&o));
    let o = tendon(&["--log", log_arg, "console", "--timeout-ms", "0"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("--timeout-ms 0: give a link timeout"), "{}", stderr(&o));
    // Issue 22, finding 9: a link timeout beyond five times the pack's 100 ms
    // watchdog is refused (10 s was taken: a run went on that long with only
    // the way back lost); 500 ms is the most, and the message says why.
    let o = tendon(&["--log", log_arg, "console", "--timeout-ms", "501"]);
    assert_eq!(o.status.code(), Some(1));
    let e = stderr(&o);
    assert!(e.contains("--timeout-ms 501: give a link timeout from 20 to 500 ms") && e.contains("watchdog"), "{e}");
    let o = tendon(&["--log", log_arg, "console", "--timeout-ms", "500"]);
    assert!(stderr(&o).contains("the console needs a terminal"), "500 ms is taken: {}", stderr(&o));
    let keymap = temp_file("bad-keys.toml", "name = \"x\"\n[bindings]\n\"space\" = \"stop\"\n\"q\" = \"fly\"\n");
    let o = tendon(&["--log", log_arg, "console", "--keymap", keymap.to_str().expect("utf-8 temp dir")]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("bad-keys.toml:4"), "{}", stderr(&o));
    let _ = std::fs::remove_file(log);
}

#[test]
fn malformed_command_line_is_exit_code_two() {
    let o = tendon(&["fk", "--arm"]);
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn ik_reaches_what_fk_printed_from_a_nearby_shape() {
    let fk = tendon(&["fk", "--arm", "left", "--angles", "30,10,40,150,35,-20", "--json"]);
    let v: serde_json::Value = serde_json::from_str(&stdout(&fk)).expect("JSON");
    let p: Vec<f64> = (0..3).map(|k| v["tip"]["position_mm"][k].as_f64().expect("number")).collect();
    let target = format!("{},{},{}", p[0], p[1], p[2]);
    let o = tendon(&[
        "ik",
        "--arm",
        "left",
        "--target",
        &target,
        "--mode",
        "position",
        "--from",
        "28,12,38,148,33,-18",
        "--json",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let r: serde_json::Value = serde_json::from_str(&stdout(&o)).expect("JSON");
    assert_eq!(r["reached"], true);
    assert_eq!(r["reason"], serde_json::Value::Null);
    assert!(r["position_error_mm"].as_f64().is_some_and(|e| e <= 1e-6), "{r}");
    for k in 0..3 {
        let got = r["tip"]["position_mm"][k].as_f64().expect("number");
        assert!((got - p[k]).abs() <= 1e-6, "{got} vs {}", p[k]);
    }
    assert_eq!(r["mode"], "position");
    assert_eq!(r["from"][0]["theta_deg"].as_f64().map(|t| (t - 28.0).abs() < 1e-9), Some(true));
    assert_eq!(r["cables"].as_array().map(Vec::len), Some(9));
}

#[test]
fn ik_out_of_reach_prints_the_reason_and_exits_three() {
    let o = tendon(&["ik", "--arm", "left", "--target", "0,0,700"]);
    assert_eq!(o.status.code(), Some(3), "{}", stderr(&o));
    let out = stdout(&o);
    assert!(out.contains("NOT reached: target out of reach"), "{out}");
}

#[test]
fn ik_bad_input_is_one_line_and_exit_code_one() {
    assert_refused(&tendon(&["ik", "--arm", "left", "--target", "1,2"]), "expected X,Y,Z or X,Y,Z,RX,RY,RZ");
    assert_refused(&tendon(&["ik", "--arm", "left", "--target", "1,2,x"]), "value 3 (\"x\") is not a finite number");
    assert_refused(&tendon(&["ik", "--arm", "left", "--target", "1,2,3", "--mode", "fast"]), "unknown mode \"fast\"");
    assert_refused(&tendon(&["ik", "--arm", "left", "--target", "1,2,3,0,0,0", "--mode", "axis"]), "must not be zero");
    assert_refused(
        &tendon(&["ik", "--arm", "left", "--target", "1,2,3", "--from", "95,0,0,0,0,0"]),
        "--from: theta of section 1",
    );
    assert_refused(&tendon(&["ik", "--arm", "torso", "--target", "1,2,3"]), "no arm named \"torso\"");
}

#[test]
fn ik_refuses_absurd_rotations_and_positions() {
    assert_refused(
        &tendon(&["ik", "--arm", "left", "--target", "-80,0,560,1e300,0,0", "--mode", "pose"]),
        "more than 360 degrees",
    );
    assert_refused(&tendon(&["ik", "--arm", "left", "--target", "1e300,0,0"]), "more than 10000 mm");
    // A huge axis is still a direction.
    let o = tendon(&["ik", "--arm", "left", "--target", "-80,0,570,0,0,1e300", "--mode", "axis", "--json"]);
    let r: serde_json::Value = serde_json::from_str(&stdout(&o)).expect("JSON");
    assert_eq!(r["target"]["axis"][2], 1.0, "{r}");
}

#[test]
fn ik_keeps_the_grinder_out_of_the_other_arm() {
    // The right arm stands straight at x = +80: a tool point 5 mm from its axis is inside it.
    let o = tendon(&["ik", "--arm", "left", "--target", "75,0,400", "--mode", "position"]);
    assert_eq!(o.status.code(), Some(3), "{}", stdout(&o));
    assert!(stdout(&o).contains("NOT reached: 5.0 mm from right arm"), "{}", stdout(&o));
}

#[test]
fn plan_passes_the_example_and_fails_a_bad_path_with_exit_code_four() {
    let o = tendon(&["plan", "profiles/paths/sample-removal.toml"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("PASSED") && stdout(&o).contains("spindle on at 8000 rpm"), "{}", stdout(&o));
    let o = tendon(&["plan", "profiles/paths/sample-removal.toml", "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("one JSON object");
    assert_eq!(v["passed"], true);
    let points = v["points"].as_array().expect("points");
    let first = &points[0];
    for field in ["time_s", "arm", "stage", "kind", "target_mm", "tip_error_mm", "shape", "cables_mm", "counts"] {
        assert!(!first[field].is_null(), "no {field} in {first}");
    }
    assert_eq!(first["shape"].as_array().map(Vec::len), Some(3));
    assert_eq!(first["counts"].as_array().map(Vec::len), Some(9));
    let out = std::env::temp_dir().join(format!("tendon-plan-{}.csv", std::process::id()));
    let o = tendon(&["plan", "profiles/paths/sample-removal.toml", "--csv", out.to_str().expect("utf-8")]);
    assert!(o.status.success());
    let csv = std::fs::read_to_string(&out).expect("written");
    assert_eq!(csv.lines().count(), points.len() + 1, "a header and a row per point");
    assert!(csv.starts_with("time_s,arm,stage,kind,"));
    let _ = std::fs::remove_file(out);

    let bad = temp_file("far.csv", "-80, 0, 560\n-80, 0, 700\n");
    let o = tendon(&["plan", bad.to_str().expect("utf-8")]);
    assert_eq!(o.status.code(), Some(4), "{}", stdout(&o));
    assert!(
        stdout(&o).contains("far.csv:2: stage 1 (cut (left arm)), waypoint 2: target out of reach"),
        "{}",
        stdout(&o)
    );
    let o = tendon(&["check", bad.to_str().expect("utf-8")]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("preflight failed"), "{}", stderr(&o));
    let broken = temp_file("broken.nc", "G0 X0 Y0 Z500\nG2 X1 Y1\n");
    let o = tendon(&["check", broken.to_str().expect("utf-8")]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("broken.nc:2: arcs"), "{}", stderr(&o));
}

#[test]
fn the_console_refuses_to_overwrite_a_recording_before_taking_the_terminal() {
    let log = std::env::temp_dir().join(format!("tendon-cli-record-{}.log", std::process::id()));
    let existing = temp_file("last-session.mcap", "the last session, up to its crash");
    let o = tendon(&["--log", log.to_str().expect("utf-8"), "console", "--record", existing.to_str().expect("utf-8")]);
    assert_refused(&o, "the file exists already");
    assert!(stderr(&o).contains("choose another name, or remove that file first"), "{}", stderr(&o));
    assert_eq!(std::fs::read_to_string(&existing).expect("still there"), "the last session, up to its crash");
    let _ = std::fs::remove_file(log);
}

/// The profile is read once, and the text validated is the text recorded: a
/// file that can be read only once (a pipe) is enough for the console.
#[cfg(unix)]
#[test]
fn the_console_reads_its_profile_once() {
    let dir = std::env::temp_dir().join(format!("tendon-cli-fifo-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let fifo = dir.join("profile.toml");
    let _ = std::fs::remove_file(&fifo);
    if !Command::new("mkfifo").arg(&fifo).status().is_ok_and(|s| s.success()) {
        eprintln!("skipped: no mkfifo");
        return;
    }
    let writing = fifo.clone();
    // Blocks until the console opens the pipe; the console reads it to its end.
    std::thread::spawn(move || std::fs::write(writing, BUILTIN_TEXT));
    let log = dir.join("console.log");
    let mut child = Command::new(env!("CARGO_BIN_EXE_tendon"))
        .args(["--log", log.to_str().expect("utf-8"), "console", "--no-record", "--profile"])
        .arg(&fifo)
        .stderr(std::process::Stdio::piped())
        .stdin(std::process::Stdio::null())
        .spawn()
        .expect("runs");
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(20);
    while child.try_wait().expect("waits").is_none() {
        if std::time::Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            panic!("the console is still waiting on its profile: it read the file a second time");
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let o = child.wait_with_output().expect("output");
    // Read once and valid: on to the next check, the terminal.
    assert_refused(&o, "the console needs a terminal");
    let _ = std::fs::remove_dir_all(dir);
}
