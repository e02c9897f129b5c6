//! Every kind of mistake in a profile is refused with the file, the line of the
//! mistake, the field, and what is wrong. Each case edits the shipped profile.

use tendon::profile::{BUILTIN_TEXT, Problem, Profile, ProfileError};

const FILE: &str = "robot.toml";

/// The shipped profile with the first occurrence of `from` replaced by `to`; the
/// 1-based line where the edit landed.
fn edited(edits: &[(&str, &str)]) -> (String, usize) {
    let mut text = BUILTIN_TEXT.to_string();
    let mut line = 0;
    for (from, to) in edits {
        let at = text.find(from).unwrap_or_else(|| panic!("the shipped profile has no {from:?}"));
        if line == 0 {
            line = text[..at].matches('\n').count() + 1;
        }
        text.replace_range(at..at + from.len(), to);
    }
    (text, line)
}

fn refused(edits: &[(&str, &str)]) -> (ProfileError, usize) {
    let (text, line) = edited(edits);
    match Profile::from_toml(&text, FILE) {
        Ok(_) => panic!("accepted a profile edited by {edits:?}"),
        Err(error) => (error, line),
    }
}

/// The one validation problem at `line`, with its field.
fn problem_at(error: &ProfileError, line: usize) -> (String, Problem) {
    let at: Vec<_> = error.problems().iter().filter(|p| p.line == line).collect();
    assert_eq!(at.len(), 1, "expected one problem at line {line}, got: {error}");
    (at[0].field.clone(), at[0].problem.clone())
}

#[test]
fn the_shipped_profile_is_valid_and_is_the_paper_prototype() {
    let profile = Profile::builtin().expect("valid");
    assert_eq!(profile.name, "ma2023");
    let left = profile.arm("left").expect("left arm");
    let right = profile.arm("right").expect("right arm");
    assert_eq!(left.t_robot_base.translation.x, -80.0);
    assert_eq!(right.t_robot_base.translation.x, 80.0);
    let lengths: Vec<f64> = left.sections.iter().map(|s| s.length).collect();
    assert_eq!(lengths, [210.0, 180.0, 150.0]);
    let disks: Vec<f64> = left.sections.iter().map(|s| 2.0 * s.disk_radius).collect();
    assert_eq!(disks, [46.0, 43.0, 40.0]);
    let segments: Vec<u32> = left.sections.iter().map(|s| s.segments).collect();
    assert_eq!(segments, [14, 12, 10]);
    let motors: Vec<u8> = left.cables.iter().chain(&right.cables).map(|c| c.motor).collect();
    assert_eq!(motors, (1..=18).collect::<Vec<u8>>());
    assert_eq!(profile.gripper.as_ref().map(|g| g.motor), Some(19));
    assert_eq!(profile.spindle.as_ref().map(|s| s.motor), Some(20));
    // The file on disk is the one built in.
    let on_disk = Profile::load(std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/profiles/ma2023.toml")));
    assert!(on_disk.is_ok(), "{:?}", on_disk.err());
}

#[test]
fn unknown_field_names_the_line_and_the_field() {
    let (error, line) = refused(&[("hinge_width_mm = 6.0", "hinge_widht_mm = 6.0")]);
    let ProfileError::Syntax { line: at, message, path, .. } = &error else { panic!("{error:?}") };
    assert_eq!((*at, path.as_str()), (line, FILE));
    assert!(message.contains("unknown field `hinge_widht_mm`"), "{message}");
    assert!(error.to_string().starts_with(&format!("{FILE}:{line}:")), "{error}");
}

#[test]
fn missing_field_is_named() {
    let (error, _) = refused(&[("segments = 14\n", "")]);
    let ProfileError::Syntax { message, .. } = &error else { panic!("{error:?}") };
    assert!(message.contains("missing field `segments`"), "{message}");
}

#[test]
fn wrong_type_and_bad_syntax_and_unknown_tool_are_syntax_errors() {
    for (from, to, says) in [
        ("segments = 14", "segments = \"14\"", "invalid type: string \"14\""),
        ("length_mm = 210.0", "length_mm = 210.0.0", ""),
        ("tool = \"grinder\"", "tool = \"laser\"", "laser"),
    ] {
        let (error, line) = refused(&[(from, to)]);
        let ProfileError::Syntax { line: at, message, .. } = &error else { panic!("{error:?}") };
        assert_eq!(*at, line, "{error}");
        assert!(message.contains(says), "{message}");
    }
}

#[test]
fn negative_length_is_refused_at_its_line() {
    let (error, line) = refused(&[("length_mm = 210.0", "length_mm = -210.0")]);
    let (field, problem) = problem_at(&error, line);
    assert_eq!(field, "arm \"left\" / section 1 (base) / length_mm");
    assert_eq!(problem, Problem::NotPositive { value: -210.0, unit: "mm" });
    let text = error.to_string();
    assert!(text.contains(&format!("{FILE}:{line}:")), "{text}");
    assert!(text.contains("is -210 mm; it must be greater than zero"), "{text}");
}

#[test]
fn not_a_number_is_refused() {
    let (error, line) = refused(&[("disk_diameter_mm = 43.0", "disk_diameter_mm = nan")]);
    let (field, problem) = problem_at(&error, line);
    assert!(field.ends_with("section 2 (middle) / disk_diameter_mm"), "{field}");
    assert_eq!(problem, Problem::NotFinite);
}

#[test]
fn bending_limit_outside_its_range() {
    let (error, line) = refused(&[("theta_max_deg = 90.0", "theta_max_deg = 200.0")]);
    let (_, problem) = problem_at(&error, line);
    assert!(matches!(problem, Problem::OutOfRange { value: 200.0, min: 0.0, max: 179.0, .. }), "{problem:?}");
}

#[test]
fn two_cables_on_one_motor() {
    let (error, line) = refused(&[("cable_motors = [4, 5, 6]", "cable_motors = [4, 5, 1]")]);
    let problems = error.problems();
    assert!(problems.iter().any(|p| p.line == line
        && matches!(&p.problem, Problem::MotorUsedTwice { motor: 1, first } if first == "arm \"left\" section 1 cable 1")));
    // The motor that lost its cable is reported too.
    assert!(problems.iter().any(|p| p.problem == Problem::MotorUnused { motor: 6 }), "{error}");
}

#[test]
fn motor_not_in_the_map() {
    let (error, line) = refused(&[("cable_motors = [1, 2, 3]", "cable_motors = [1, 2, 33]")]);
    let (_, problem) = problem_at(&error, line);
    assert_eq!(problem, Problem::UnknownMotor { motor: 33 });
}

#[test]
fn overlapping_holes() {
    // Move the left tip section's holes next to the base section's.
    let (error, line) = refused(&[
        ("cable_angles_deg = [0.0, 120.0, 240.0]", "cable_angles_deg = [80.0, 200.0, 320.0]"),
        ("cable_radius_mm = 15.0", "cable_radius_mm = 17.0"),
    ]);
    let overlaps: Vec<_> = error.problems().iter().filter(|p| p.line == line).map(|p| p.problem.clone()).collect();
    assert_eq!(overlaps.len(), 3, "{error}");
    assert!(matches!(&overlaps[0], Problem::HolesOverlap { other, distance_mm, .. }
        if other == "section 1 cable 1" && (distance_mm - 1.0).abs() < 1e-9));
}

#[test]
fn hole_outside_the_disk() {
    let (error, line) = refused(&[("cable_radius_mm = 15.0", "cable_radius_mm = 19.5")]);
    let (_, problem) = problem_at(&error, line);
    assert!(matches!(problem, Problem::HoleOutsideDisk { section: 3, disk_radius_mm: 20.0, .. }), "{problem:?}");
}

#[test]
fn cables_not_120_degrees_apart() {
    let (error, line) =
        refused(&[("cable_angles_deg = [0.0, 120.0, 240.0]", "cable_angles_deg = [0.0, 120.0, 250.0]")]);
    let (_, problem) = problem_at(&error, line);
    assert!(matches!(problem, Problem::CablesNotEvenlySpaced { .. }), "{problem:?}");
}

#[test]
fn disks_that_would_touch_at_the_bending_limit() {
    // A 30 mm base section of 14 disks 46 mm wide cannot bend 90 degrees.
    let (text, _) = edited(&[("length_mm = 210.0", "length_mm = 30.0")]);
    let error = Profile::from_toml(&text, FILE).expect_err("refused");
    let touch = error.problems().iter().find(|p| matches!(p.problem, Problem::DisksTouch { .. }));
    let Some(touch) = touch else { panic!("{error}") };
    assert!(touch.field.ends_with("section 1 (base) / theta_max_deg"), "{}", touch.field);
    assert!(error.to_string().contains("lower theta_max_deg, use more segments, or check the disk diameter"));
}

#[test]
fn motor_direction_and_travel() {
    let first_motor = "direction = 1, travel_mm = [-40.0, 40.0]";
    let (error, line) = refused(&[(first_motor, "direction = 2, travel_mm = [5.0, 40.0]")]);
    let at: Vec<_> = error.problems().iter().filter(|p| p.line == line).map(|p| p.problem.clone()).collect();
    assert!(at.contains(&Problem::NotADirection { value: 2 }), "{error}");
    assert!(at.contains(&Problem::TravelExcludesStraight { min: 5.0, max: 40.0 }), "{error}");
}

#[test]
fn duplicate_arm_names_and_a_gripper_on_a_missing_arm() {
    let (error, line) = refused(&[("name = \"right\"", "name = \"left\"")]);
    let problems = error.problems();
    assert!(problems.iter().any(|p| p.line == line && p.problem == Problem::DuplicateArm { name: "left".into() }));
    // The gripper's arm "right" is gone now.
    assert!(problems.iter().any(|p| matches!(&p.problem, Problem::UnknownArm { name, .. } if name == "right")));
}

#[test]
fn spindle_on_the_gripper_arm_and_on_a_taken_motor() {
    let (error, _) = refused(&[("arm = \"left\"\nmotor = 20", "arm = \"right\"\nmotor = 19")]);
    let problems = error.problems();
    assert!(problems.iter().any(|p| matches!(&p.problem, Problem::WrongTool { carries, .. } if carries == "gripper")));
    assert!(
        problems
            .iter()
            .any(|p| matches!(&p.problem, Problem::MotorUsedTwice { motor: 19, first } if first == "the gripper"))
    );
}

#[test]
fn an_arm_needs_three_sections() {
    let (mut text, _) = edited(&[]);
    let start = text.find("[[arms.sections]] # tip").expect("tip section");
    let end = text.find("# --- Right arm").expect("right arm");
    text.replace_range(start..end, "");
    let error = Profile::from_toml(&text, FILE).expect_err("refused");
    let problems = error.problems();
    // Only the real problem: not "motor N drives nothing" for the arm's unread
    // motors, nor "the spindle names a missing arm".
    assert_eq!(problems.len(), 1, "{error}");
    assert_eq!(problems[0].problem, Problem::WrongCount { expected: 3, found: 2, what: "sections" });
}

#[test]
fn home_shape_beyond_the_bending_limit() {
    let (error, line) =
        refused(&[("home_deg = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]", "home_deg = [0.0, 0.0, 95.0, 0.0, 0.0, 0.0]")]);
    let (field, problem) = problem_at(&error, line);
    assert!(field.ends_with("home_deg / theta of section 2"), "{field}");
    assert!(matches!(problem, Problem::OutOfRange { value: 95.0, .. }));
}

#[test]
fn every_problem_is_reported_in_line_order() {
    let (error, _) = refused(&[
        ("length_mm = 180.0", "length_mm = 0.0"),
        ("length_mm = 210.0", "length_mm = -1.0"),
        ("max_rpm = 12000.0", "max_rpm = -5.0"),
    ]);
    let lines: Vec<usize> = error.problems().iter().map(|p| p.line).collect();
    assert_eq!(lines.len(), 3, "{error}");
    assert!(lines.windows(2).all(|w| w[0] <= w[1]));
    assert_eq!(error.to_string().lines().count(), 3);
}

#[test]
fn unreadable_file_names_the_path_in_words() {
    let error = Profile::load(std::path::Path::new("/nonexistent/robot.toml")).expect_err("refused");
    assert!(matches!(error, ProfileError::Read { .. }));
    let text = error.to_string();
    assert!(text.contains("/nonexistent/robot.toml: there is no such file"), "{text}");
    assert!(!text.contains("os error"), "{text}");
    let error = Profile::load(std::path::Path::new("/tmp")).expect_err("refused");
    assert!(error.to_string().contains("it is a directory"), "{error}");
}

#[test]
fn syntax_errors_speak_plainly_and_quote_the_line() {
    let (error, _) = refused(&[("length_mm = 210.0", "length_mm = \"210\"")]);
    let text = error.to_string();
    assert!(text.contains("expected a number") && text.contains("(in `length_mm = \"210\"`)"), "{text}");
    let (error, _) = refused(&[("hinge_width_mm = 6.0", "hinge_widht_mm = 6.0")]);
    assert!(error.to_string().contains("check the spelling"), "{error}");
}

#[test]
fn a_position_motor_id_beyond_the_packs_19_is_refused_at_its_line() {
    // The setpoint carries 19 positions (docs/protocol.md): id 20 has no place in it.
    let (error, line) = refused(&[("id = 19, drum_radius_mm = 6.0", "id = 20, drum_radius_mm = 6.0")]);
    let (field, problem) = problem_at(&error, line);
    assert_eq!(field, "motors / id");
    assert_eq!(problem, Problem::MotorIdBeyondPack { motor: 20, max: 19 });
    let text = error.to_string();
    assert!(text.contains(&format!("{FILE}:{line}:")), "{text}");
    assert!(text.contains("is 20; position motors are numbered 1 to 19"), "{text}");
    // Not also "listed twice", nor its other fields named as another motor's.
    assert!(!text.contains("listed twice") && !text.contains("motor 19 /"), "{text}");
    // So no console and no replay is ever built on it.
    assert!(Profile::from_toml(&edited(&[("id = 19,", "id = 20,")]).0, FILE).is_err());
}

#[test]
fn a_travel_beyond_the_encoder_counts_is_refused_naming_travel_mm() {
    // 85 mm on a 10 mm drum at 4e9 counts a turn: 85 x 4e9 / (2 pi 10) = 5.4e9
    // counts, beyond the 2^31 - 1 an i32 position holds.
    let motor7 = "{ id = 7, drum_radius_mm = 10.0, counts_per_rev = 16384,";
    let (error, line) = refused(&[(motor7, "{ id = 7, drum_radius_mm = 10.0, counts_per_rev = 4000000000,")]);
    let (field, problem) = problem_at(&error, line);
    assert_eq!(field, "motor 7 / travel_mm");
    let Problem::TravelBeyondCounts { counts, max } = problem else { panic!("{problem:?}") };
    approx::assert_relative_eq!(counts, 85.0 * 4.0e9 / (std::f64::consts::TAU * 10.0), max_relative = 1e-12);
    assert_eq!(max, f64::from(i32::MAX));
    let text = error.to_string();
    assert!(text.contains("travel_mm: reaches"), "{text}");
    assert!(text.contains("shorten the travel, or check counts_per_rev and drum_radius_mm"), "{text}");
}

#[test]
fn a_missing_accel_mm_s2_is_named_with_its_line_and_what_to_write() {
    let (error, line) = refused(&[(", accel_mm_s2 = 300.0 },", " },")]);
    let ProfileError::Syntax { line: at, message, .. } = &error else { panic!("{error:?}") };
    assert_eq!(*at, line, "{error}");
    assert!(message.contains("missing field `accel_mm_s2`"), "{message}");
    assert!(message.contains("largest cable acceleration in mm/s^2"), "{message}");
    assert_eq!(error.to_string().lines().count(), 1, "{error}");
}

#[test]
fn a_non_positive_accel_mm_s2_is_refused() {
    for (value, shown) in [("0.0", 0.0), ("-200.0", -200.0)] {
        let (error, line) = refused(&[("accel_mm_s2 = 200.0", &format!("accel_mm_s2 = {value}"))]);
        let (field, problem) = problem_at(&error, line);
        assert_eq!(field, "motor 1 / accel_mm_s2");
        assert_eq!(problem, Problem::NotPositive { value: shown, unit: "mm/s^2" });
    }
}

#[test]
fn load_with_text_gives_the_very_text_it_validated() {
    let dir = std::env::temp_dir().join(format!("tendon-profile-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join("robot.toml");
    let text = format!("# this copy, and no other\n{BUILTIN_TEXT}");
    std::fs::write(&path, &text).expect("written");
    let (profile, read) = Profile::load_with_text(&path).expect("valid");
    assert_eq!(read, text);
    assert_eq!(profile.source, path.display().to_string());
    let (_, builtin) = Profile::load_or_builtin_with_text(None).expect("valid");
    assert_eq!(builtin, BUILTIN_TEXT);
    // An unreadable file is an error, never an empty profile text.
    std::fs::remove_file(&path).expect("removed");
    assert!(matches!(Profile::load_with_text(&path), Err(ProfileError::Read { .. })));
    let _ = std::fs::remove_dir(dir);
}

#[test]
fn a_missing_spindle_accel_rpm_s_is_named_with_its_line_and_what_to_write() {
    let (text, _) = edited(&[("accel_rpm_s = 3000.0\n", "")]);
    let error = Profile::from_toml(&text, FILE).expect_err("refused");
    let ProfileError::Syntax { line, message, path, .. } = &error else { panic!("{error:?}") };
    // The table that lacks it: its header's line.
    let table = text.lines().position(|l| l == "[spindle]").expect("the [spindle] table") + 1;
    assert_eq!((*line, path.as_str()), (table, FILE), "{error}");
    assert!(message.contains("missing field `accel_rpm_s`"), "{message}");
    assert!(message.contains("ramp in rpm/s under [spindle]"), "{message}");
    assert_eq!(error.to_string().lines().count(), 1, "{error}");
}

#[test]
fn a_non_positive_or_non_finite_spindle_accel_rpm_s_is_refused_at_its_line() {
    for (value, problem) in [
        ("0.0", Problem::NotPositive { value: 0.0, unit: "rpm/s" }),
        ("-3000.0", Problem::NotPositive { value: -3000.0, unit: "rpm/s" }),
        ("nan", Problem::NotFinite),
    ] {
        let (error, line) = refused(&[("accel_rpm_s = 3000.0", &format!("accel_rpm_s = {value}"))]);
        let (field, found) = problem_at(&error, line);
        assert_eq!(field, "spindle / accel_rpm_s");
        assert_eq!(found, problem);
        let text = error.to_string();
        assert!(text.starts_with(&format!("{FILE}:{line}:")), "{text}");
    }
    let spindle = Profile::builtin().expect("valid").spindle.expect("a spindle");
    assert_eq!(spindle.accel_rpm_s, 3000.0);
}

#[test]
fn the_shipped_warnings_each_lie_below_the_fault_they_warn_of() {
    let profile = Profile::builtin().expect("valid");
    let (d, w) = (profile.drives, profile.warnings);
    assert_eq!((d.continuous_current_ma, d.following_error_mm, d.ambient_degc), (2500.0, 2.0, 25.0));
    // 80 degC: docs/protocol.md's over-temperature.
    assert!(d.ambient_degc < w.temperature_degc && w.temperature_degc < 80.0);
    assert!(0.0 < w.current_ma && w.current_ma < d.continuous_current_ma);
    assert!(0.0 < w.following_error_mm && w.following_error_mm < d.following_error_mm);
    assert_eq!((w.travel, w.bend), (0.9, 0.9), "written as 90 %");
}

#[test]
fn a_missing_warnings_or_drives_table_or_field_says_what_to_write() {
    let start = BUILTIN_TEXT.find("[warnings]").expect("a [warnings] table");
    let without = &BUILTIN_TEXT[..start];
    for (text, says) in [
        (without.to_string(), ["missing field `warnings`", "add a [warnings] table with temperature_degc"]),
        (without.replace("[drives]", "[drives_]"), ["unknown field `drives_`", "check the spelling"]),
    ] {
        let error = Profile::from_toml(&text, FILE).expect_err("refused");
        let ProfileError::Syntax { message, path, .. } = &error else { panic!("{error:?}") };
        assert_eq!(path, FILE);
        for part in says {
            assert!(message.contains(part), "{message}");
        }
    }
    let start = BUILTIN_TEXT.find("[drives]").expect("a [drives] table");
    let error = Profile::from_toml(&BUILTIN_TEXT[..start], FILE).expect_err("refused");
    assert!(error.to_string().contains("add a [drives] table"), "{error}");
    // A field of the table: named, at the table's line.
    let (text, _) = edited(&[("bend_percent = 90.0", "")]);
    let error = Profile::from_toml(&text, FILE).expect_err("refused");
    let ProfileError::Syntax { line, message, .. } = &error else { panic!("{error:?}") };
    let table = text.lines().position(|l| l == "[warnings]").expect("the table") + 1;
    assert_eq!(*line, table, "{error}");
    assert!(message.contains("missing field `bend_percent`"), "{message}");
}

#[test]
fn a_warning_at_or_past_its_fault_is_refused_at_its_line_naming_the_fault() {
    for (from, to, field, fault, unit) in [
        ("temperature_degc = 65.0", "temperature_degc = 80.0", "warnings / temperature_degc", 80.0, "degC"),
        ("temperature_degc = 65.0", "temperature_degc = 94.0", "warnings / temperature_degc", 80.0, "degC"),
        ("current_ma = 2000.0", "current_ma = 2500.0", "warnings / current_ma", 2500.0, "mA"),
        ("following_error_mm = 1.5", "following_error_mm = 2.5", "warnings / following_error_mm", 2.0, "mm"),
        ("travel_percent = 90.0", "travel_percent = 100.0", "warnings / travel_percent", 100.0, "%"),
        ("bend_percent = 90.0", "bend_percent = 120.0", "warnings / bend_percent", 100.0, "%"),
    ] {
        let (error, line) = refused(&[(from, to)]);
        let (found, problem) = problem_at(&error, line);
        assert_eq!(found, field);
        let Problem::WarningNotBelowFault { fault: f, unit: u, .. } = &problem else { panic!("{problem:?}") };
        assert_eq!((*f, *u), (fault, unit));
        let text = error.to_string();
        assert!(text.starts_with(&format!("{FILE}:{line}:")), "{text}");
        assert!(text.contains(&format!("not below the {fault} {unit}")) && text.contains("set it lower"), "{text}");
    }
    // The warning follows the fault it is measured against.
    let (error, line) = refused(&[("continuous_current_ma = 2500.0", "continuous_current_ma = 1800.0")]);
    let warning = error.problems().iter().find(|p| p.field == "warnings / current_ma").expect("the warning refused");
    assert!(warning.line > line);
    assert!(error.to_string().contains("continuous current of [drives]"), "{error}");
}

#[test]
fn a_warning_that_could_never_be_quiet_or_is_no_number_is_refused() {
    for (from, to, field, problem) in [
        (
            "bend_percent = 90.0",
            "bend_percent = 0.0",
            "warnings / bend_percent",
            Problem::NotPositive { value: 0.0, unit: "%" },
        ),
        (
            "current_ma = 2000.0",
            "current_ma = -5.0",
            "warnings / current_ma",
            Problem::NotPositive { value: -5.0, unit: "mA" },
        ),
        ("following_error_mm = 1.5", "following_error_mm = nan", "warnings / following_error_mm", Problem::NotFinite),
        // At or below the cold winding it would always warn.
        (
            "temperature_degc = 65.0",
            "temperature_degc = 20.0",
            "warnings / temperature_degc",
            Problem::OutOfRange { value: 20.0, min: 25.0, max: 80.0, unit: "degC" },
        ),
        (
            "continuous_current_ma = 2500.0",
            "continuous_current_ma = 40000.0",
            "drives / continuous_current_ma",
            Problem::OutOfRange { value: 40000.0, min: 0.0, max: 32767.0, unit: "mA" },
        ),
        (
            "continuous_current_ma = 2500.0",
            "continuous_current_ma = 0.0",
            "drives / continuous_current_ma",
            Problem::NotPositive { value: 0.0, unit: "mA" },
        ),
        (
            "following_error_mm = 2.0",
            "following_error_mm = 0.0",
            "drives / following_error_mm",
            Problem::NotPositive { value: 0.0, unit: "mm" },
        ),
        (
            "ambient_degc = 25.0",
            "ambient_degc = 75.0",
            "drives / ambient_degc",
            Problem::OutOfRange { value: 75.0, min: -50.0, max: 70.0, unit: "degC" },
        ),
    ] {
        let (error, line) = refused(&[(from, to)]);
        let at: Vec<_> = error.problems().iter().filter(|p| p.line == line).collect();
        assert!(at.iter().any(|p| p.field == field && p.problem == problem), "{to}: {error}");
        assert!(error.to_string().contains(&format!("{FILE}:{line}:")), "{error}");
    }
}

/// The DYNAMIXEL servo map: each mistake a lab engineer could make is refused
/// with its line, its field and what to do.
#[test]
fn the_dynamixel_servo_map_refuses_what_the_servos_cannot_do() {
    const DXL: &str = include_str!("../profiles/ma2023-dynamixel.toml");
    let profile = Profile::from_toml(DXL, "ma2023-dynamixel.toml").expect("the shipped DYNAMIXEL profile is valid");
    let d = profile.dynamixel.as_ref().expect("a [dynamixel] section");
    assert_eq!(d.servos.len(), 19);
    assert_eq!((d.return_delay_us, d.bus_watchdog_ms), (0, 100));
    let line_of = |text: &str, needle: &str| text.lines().position(|l| l.contains(needle)).expect("in the file") + 1;
    let cases: [(&str, &str, &str, &str); 5] = [
        ("{ motor = 7, id = 7,", "{ motor = 7, id = 3,", "servos / motor 7 / id", "servo id 3 is used twice"),
        (
            "{ motor = 12, id = 12, model = \"XM430-W350\" }",
            "{ motor = 12, id = 12, model = \"XM999\" }",
            "motor 12 / model",
            "use one of XM430-W350",
        ),
        ("bus_watchdog_ms = 100", "bus_watchdog_ms = 110", "dynamixel / bus_watchdog_ms", "write a multiple of 20"),
        ("{ motor = 19, id = 19, model = \"XM430-W350\" },", "", "dynamixel / servos", "motor 19 has no servo"),
        (
            "{ id = 3, drum_radius_mm = 10.0, counts_per_rev = 4096",
            "{ id = 3, drum_radius_mm = 10.0, counts_per_rev = 16384",
            "motor 3 / counts_per_rev",
            "set counts_per_rev = 4096",
        ),
    ];
    for (from, to, field, says) in cases {
        assert!(DXL.contains(from), "{from}");
        let text = DXL.replacen(from, to, 1);
        let error = Profile::from_toml(&text, "dxl.toml").expect_err("refused");
        let message = error.to_string();
        let line = line_of(&text, if to.is_empty() { "servos = [" } else { to });
        let wanted = format!("dxl.toml:{line}:");
        let hit = message.lines().find(|l| l.contains(field) && l.contains(says));
        assert!(hit.is_some(), "{field} / {says} not in:\n{message}");
        // The line is the edited one, except for a servo missing from the list
        // (named at the list).
        if to.contains("counts_per_rev") {
            assert_eq!(message.lines().count(), 1, "one mistake, said once: {message}");
        }
        if !to.is_empty() {
            assert!(hit.is_some_and(|l| l.starts_with(&wanted)), "{wanted} in {message}");
        }
    }
}
