//! From the raw TOML to a `Profile`, refusing what cannot be built or driven.
//! Every problem found is reported, not only the first, each with its line.

use super::raw::{
    RawArm, RawDrives, RawDynamixel, RawFrame, RawGripper, RawMotor, RawProfile, RawSection, RawSpindle, RawTool,
    RawWarnings,
};
use super::{
    Arm, Cable, Drives, Dynamixel, Gripper, Invalid, Motor, MotorId, Problem, Profile, ProfileError, Section, Servo,
    Spindle, SpindleServo, Tool, Warnings,
};
use crate::link::protocol::{MOTORS, OVER_TEMPERATURE_DEGC};
use crate::math::{Pose, Rotation, Vec3, rad};
use crate::shape::{ArmShape, CABLES_PER_SECTION, SECTION_NAMES, SECTIONS};
use nalgebra::Translation3;
use std::collections::BTreeMap;
use std::ops::Range;
use toml::Spanned;

/// How far from 120 degrees apart a section's cables may be, in degrees.
const SPACING_TOLERANCE_DEG: f64 = 0.01;
/// The reference design is dual-arm; the console is built for exactly two.
const ARMS: usize = 2;

struct Checker<'a> {
    text: &'a str,
    problems: Vec<Invalid>,
}

impl Checker<'_> {
    fn refuse(&mut self, span: Range<usize>, field: &str, problem: Problem) {
        let (line, column) = super::line_column(self.text, span.start);
        self.problems.push(Invalid { line, column, field: field.to_string(), problem });
    }

    fn positive(&mut self, value: &Spanned<f64>, field: &str, unit: &'static str) -> f64 {
        let v = *value.get_ref();
        if !v.is_finite() {
            self.refuse(value.span(), field, Problem::NotFinite);
        } else if v <= 0.0 {
            self.refuse(value.span(), field, Problem::NotPositive { value: v, unit });
        }
        v
    }

    fn within(&mut self, value: &Spanned<f64>, field: &str, min: f64, max: f64, unit: &'static str) -> f64 {
        let v = *value.get_ref();
        if !v.is_finite() {
            self.refuse(value.span(), field, Problem::NotFinite);
        } else if !(min..=max).contains(&v) {
            self.refuse(value.span(), field, Problem::OutOfRange { value: v, min, max, unit });
        }
        v
    }

    fn integer_within(&mut self, value: &Spanned<i64>, field: &str, min: i64, max: i64, unit: &'static str) -> i64 {
        let v = *value.get_ref();
        if !(min..=max).contains(&v) {
            let problem = Problem::OutOfRange { value: v as f64, min: min as f64, max: max as f64, unit };
            self.refuse(value.span(), field, problem);
        }
        v.clamp(min, max)
    }

    fn all_finite(&mut self, values: &[f64], span: Range<usize>, field: &str) {
        if values.iter().any(|v| !v.is_finite()) {
            self.refuse(span, field, Problem::NotFinite);
        }
    }
}

/// Who drives each motor, for "used twice" and "unused".
type Usage = BTreeMap<MotorId, String>;

pub(super) fn validate(raw: RawProfile, text: &str, source: &str) -> Result<Profile, ProfileError> {
    let mut c = Checker { text, problems: Vec::new() };
    if raw.name.get_ref().trim().is_empty() {
        c.refuse(raw.name.span(), "name", Problem::Empty);
    }
    let hole = c.positive(&raw.cable_hole_diameter_mm, "cable_hole_diameter_mm", "mm");
    let clearance_margin = c.within(&raw.clearance_margin_mm, "clearance_margin_mm", 0.0, 100.0, "mm");
    let motors = motors(&mut c, &raw.motors);
    let mut usage = Usage::new();

    if raw.arms.get_ref().len() != ARMS {
        let found = raw.arms.get_ref().len();
        c.refuse(raw.arms.span(), "arms", Problem::WrongCount { expected: ARMS, found, what: "arms" });
    }
    let mut arms: Vec<Arm> = Vec::new();
    let mut incomplete = false;
    for raw_arm in raw.arms.get_ref() {
        let built = arm(&mut c, raw_arm, hole, &motors, &mut usage);
        incomplete |= built.is_none();
        if let Some(arm) = built {
            if arms.iter().any(|a| a.name == arm.name) {
                let problem = Problem::DuplicateArm { name: arm.name.clone() };
                c.refuse(raw_arm.get_ref().name.span(), "arms / name", problem);
            }
            arms.push(arm);
        }
    }
    // Every arm named in the file, built or not, so that one broken arm does not
    // also make the gripper and spindle "name a missing arm".
    let known: Vec<String> = raw.arms.get_ref().iter().map(|a| a.get_ref().name.get_ref().trim().to_string()).collect();

    let gripper = raw.gripper.as_ref().map(|g| gripper(&mut c, g, &arms, &known, &motors, &mut usage));
    let spindle = raw.spindle.as_ref().map(|s| spindle(&mut c, s, &arms, &known, &motors, &usage));
    let drives = drives(&mut c, raw.drives.get_ref());
    let warnings = warnings(&mut c, raw.warnings.get_ref(), &drives);
    let dynamixel = raw.dynamixel.as_ref().map(|d| dynamixel(&mut c, d, &motors, &raw.motors, spindle.as_ref()));

    // An arm that could not be read has claimed none of its motors: saying they
    // drive nothing would only bury the real problem.
    for (motor, raw_motor) in motors.iter().zip(raw.motors.get_ref()) {
        if !incomplete && !usage.contains_key(&motor.id) {
            let problem = Problem::MotorUnused { motor: i64::from(motor.id) };
            c.refuse(raw_motor.get_ref().id.span(), "motors / id", problem);
        }
    }

    if !c.problems.is_empty() {
        let mut problems = c.problems;
        problems.sort_by_key(|p| (p.line, p.column));
        return Err(ProfileError::Invalid { path: source.to_string(), problems });
    }
    let mut motors = motors;
    motors.sort_by_key(|m| m.id);
    Ok(Profile {
        name: raw.name.into_inner(),
        description: raw.description,
        source: source.to_string(),
        cable_hole_diameter: hole,
        clearance_margin,
        arms,
        motors,
        gripper,
        spindle,
        dynamixel,
        drives,
        warnings,
    })
}

fn motors(c: &mut Checker, raw: &Spanned<Vec<Spanned<RawMotor>>>) -> Vec<Motor> {
    let mut motors: Vec<Motor> = Vec::new();
    for raw_motor in raw.get_ref() {
        let m = raw_motor.get_ref();
        // Ids index the pack's position array (docs/protocol.md): 1 to 19.
        let raw_id = *m.id.get_ref();
        let in_range = (1..=MOTORS as i64).contains(&raw_id);
        if !in_range {
            c.refuse(m.id.span(), "motors / id", Problem::MotorIdBeyondPack { motor: raw_id, max: MOTORS });
        }
        let id = raw_id.clamp(1, MOTORS as i64) as MotorId;
        // Named as written: an id out of range is not also "listed twice".
        let field = |key: &str| format!("motor {raw_id} / {key}");
        if in_range && motors.iter().any(|other| other.id == id) {
            c.refuse(m.id.span(), &field("id"), Problem::DuplicateMotorId { motor: i64::from(id) });
        }
        let drum_radius = c.positive(&m.drum_radius_mm, &field("drum_radius_mm"), "mm");
        let counts_per_rev =
            c.integer_within(&m.counts_per_rev, &field("counts_per_rev"), 1, i64::from(u32::MAX), "counts") as u32;
        let direction = *m.direction.get_ref();
        if direction != 1 && direction != -1 {
            c.refuse(m.direction.span(), &field("direction"), Problem::NotADirection { value: direction });
        }
        let travel = *m.travel_mm.get_ref();
        c.all_finite(&travel, m.travel_mm.span(), &field("travel_mm"));
        if !(travel[0] < 0.0 && travel[1] > 0.0) {
            let problem = Problem::TravelExcludesStraight { min: travel[0], max: travel[1] };
            c.refuse(m.travel_mm.span(), &field("travel_mm"), problem);
        }
        let speed_limit = c.positive(&m.speed_mm_s, &field("speed_mm_s"), "mm/s");
        let accel_limit = c.positive(&m.accel_mm_s2, &field("accel_mm_s2"), "mm/s^2");
        // Positions travel as i32 counts on the wire: the travel must fit.
        let per_mm = f64::from(counts_per_rev) / (std::f64::consts::TAU * drum_radius);
        let widest = travel[0].abs().max(travel[1].abs()) * per_mm;
        if widest.is_finite() && widest > f64::from(i32::MAX) {
            let problem = Problem::TravelBeyondCounts { counts: widest, max: f64::from(i32::MAX) };
            c.refuse(m.travel_mm.span(), &field("travel_mm"), problem);
        }
        motors.push(Motor {
            id,
            drum_radius,
            counts_per_rev,
            direction: direction.signum() as f64,
            travel,
            speed_limit,
            accel_limit,
        });
    }
    motors
}

fn frame(c: &mut Checker, raw: &RawFrame, field: &str) -> Pose {
    let p = *raw.position_mm.get_ref();
    c.all_finite(&p, raw.position_mm.span(), &format!("{field} / position_mm"));
    let [roll, pitch, yaw] = *raw.rpy_deg.get_ref();
    c.all_finite(&[roll, pitch, yaw], raw.rpy_deg.span(), &format!("{field} / rpy_deg"));
    Pose::from_parts(
        Translation3::from(Vec3::new(p[0], p[1], p[2])),
        Rotation::from_euler_angles(rad(roll), rad(pitch), rad(yaw)),
    )
}

fn arm(c: &mut Checker, raw: &Spanned<RawArm>, hole: f64, motors: &[Motor], usage: &mut Usage) -> Option<Arm> {
    let a = raw.get_ref();
    let name = a.name.get_ref().trim().to_string();
    if name.is_empty() {
        c.refuse(a.name.span(), "arms / name", Problem::Empty);
    }
    let at = |key: &str| format!("arm \"{name}\" / {key}");
    let tool = match *a.tool.get_ref() {
        RawTool::Grinder => Tool::Grinder,
        RawTool::Gripper => Tool::Gripper,
        RawTool::None => Tool::None,
    };
    let t_robot_base = frame(c, &a.base, &at("base"));
    let t_tip_tool = frame(c, &a.tool_frame, &at("tool_frame"));
    let tool_radius = c.positive(&a.tool_radius_mm, &at("tool_radius_mm"), "mm");

    let raw_sections = a.sections.get_ref();
    if raw_sections.len() != SECTIONS {
        let problem = Problem::WrongCount { expected: SECTIONS, found: raw_sections.len(), what: "sections" };
        c.refuse(a.sections.span(), &at("sections"), problem);
        return None;
    }
    let sections: [Section; SECTIONS] = std::array::from_fn(|i| section(c, raw_sections[i].get_ref(), &name, i));
    let cables = cables(c, &name, raw_sections, &sections, hole, motors, usage)?;

    let home = match &a.home_deg {
        None => ArmShape::straight(),
        Some(h) => home(c, h, &sections, &at("home_deg"))?,
    };
    Some(Arm { name, tool, t_robot_base, t_tip_tool, tool_radius, sections, cables, home })
}

fn section_field(arm: &str, i: usize, key: &str) -> String {
    format!("arm \"{arm}\" / section {} ({}) / {key}", i + 1, SECTION_NAMES[i])
}

fn section(c: &mut Checker, s: &RawSection, arm: &str, i: usize) -> Section {
    let field = |key: &str| section_field(arm, i, key);
    let length = c.positive(&s.length_mm, &field("length_mm"), "mm");
    let segments = c.integer_within(&s.segments, &field("segments"), 1, 1000, "segments");
    let disk_radius = 0.5 * c.positive(&s.disk_diameter_mm, &field("disk_diameter_mm"), "mm");
    let hinge_width = c.positive(&s.hinge_width_mm, &field("hinge_width_mm"), "mm");
    let hinge_thickness = c.positive(&s.hinge_thickness_mm, &field("hinge_thickness_mm"), "mm");
    // Below 180: at 180 degrees a one-segment section folds back on itself.
    let theta_max_deg = c.within(&s.theta_max_deg, &field("theta_max_deg"), 0.0, 179.0, "degrees");
    if theta_max_deg == 0.0 {
        c.refuse(s.theta_max_deg.span(), &field("theta_max_deg"), Problem::NotPositive { value: 0.0, unit: "degrees" });
    }
    let section = Section {
        length,
        segments: segments as u32,
        disk_radius,
        hinge_width,
        hinge_thickness,
        theta_max: rad(theta_max_deg),
    };
    // Seed eq. (5) at the disk rim: the rims meet when d cos(a/2) = 2 R sin(a/2).
    let per_segment = theta_max_deg / segments as f64;
    let touch_deg = (2.0 * (section.pitch() / (2.0 * disk_radius)).atan()).to_degrees();
    if length > 0.0 && disk_radius > 0.0 && per_segment >= touch_deg {
        let problem = Problem::DisksTouch { per_segment_deg: per_segment, touch_deg, segments };
        c.refuse(s.theta_max_deg.span(), &field("theta_max_deg"), problem);
    }
    section
}

#[allow(clippy::too_many_arguments)]
fn cables(
    c: &mut Checker,
    arm: &str,
    raw_sections: &[Spanned<RawSection>],
    sections: &[Section; SECTIONS],
    hole: f64,
    motors: &[Motor],
    usage: &mut Usage,
) -> Option<[Cable; SECTIONS * CABLES_PER_SECTION]> {
    let mut cables = Vec::with_capacity(SECTIONS * CABLES_PER_SECTION);
    let mut complete = true;
    for (i, raw) in raw_sections.iter().enumerate() {
        let s = raw.get_ref();
        let field = |key: &str| section_field(arm, i, key);
        let radius = c.positive(&s.cable_radius_mm, &field("cable_radius_mm"), "mm");
        let angles = s.cable_angles_deg.get_ref();
        let ids = s.cable_motors.get_ref();
        for (values, span, key, what) in [
            (angles.len(), s.cable_angles_deg.span(), "cable_angles_deg", "angles"),
            (ids.len(), s.cable_motors.span(), "cable_motors", "motors"),
        ] {
            if values != CABLES_PER_SECTION {
                let problem = Problem::WrongCount { expected: CABLES_PER_SECTION, found: values, what };
                c.refuse(span, &field(key), problem);
                complete = false;
            }
        }
        if !complete {
            continue;
        }
        c.all_finite(angles, s.cable_angles_deg.span(), &field("cable_angles_deg"));
        if !evenly_spaced(angles) {
            let problem = Problem::CablesNotEvenlySpaced { angles_deg: angles.clone() };
            c.refuse(s.cable_angles_deg.span(), &field("cable_angles_deg"), problem);
        }
        // A cable ending at section i threads the disks of every section up to i.
        for (j, inner) in sections.iter().enumerate().take(i + 1) {
            let reach = radius + 0.5 * hole;
            if reach > inner.disk_radius {
                let problem =
                    Problem::HoleOutsideDisk { reach_mm: reach, disk_radius_mm: inner.disk_radius, section: j + 1 };
                c.refuse(s.cable_radius_mm.span(), &field("cable_radius_mm"), problem);
            }
        }
        for (k, (&angle, &id)) in angles.iter().zip(ids).enumerate() {
            let who = format!("arm \"{arm}\" section {} cable {}", i + 1, k + 1);
            let motor = claim(c, id, s.cable_motors.span(), &field("cable_motors"), &who, motors, usage);
            let cable = Cable::new(i, radius, rad(angle), motor);
            for (other_index, other) in cables.iter().enumerate() {
                let distance = hole_distance(&cable, other);
                if distance < hole {
                    let other_name = format!("section {} cable {}", other_index / 3 + 1, other_index % 3 + 1);
                    let problem = Problem::HolesOverlap {
                        other: other_name,
                        section: 1,
                        distance_mm: distance,
                        minimum_mm: hole,
                    };
                    c.refuse(s.cable_angles_deg.span(), &field("cable_angles_deg"), problem);
                }
            }
            cables.push(cable);
        }
    }
    if !complete {
        return None;
    }
    cables.try_into().ok()
}

fn evenly_spaced(angles: &[f64]) -> bool {
    let mut sorted: Vec<f64> = angles.iter().map(|a| a.rem_euclid(360.0)).collect();
    sorted.sort_by(f64::total_cmp);
    let n = sorted.len();
    (0..n).all(|i| {
        let next = if i + 1 == n { sorted[0] + 360.0 } else { sorted[i + 1] };
        ((next - sorted[i]) - 360.0 / n as f64).abs() <= SPACING_TOLERANCE_DEG
    })
}

/// Distance between the centres of two cable holes in one disk.
fn hole_distance(a: &Cable, b: &Cable) -> f64 {
    (a.direction * a.radius - b.direction * b.radius).norm()
}

/// Give motor `id` to `who`, refusing unknown and shared motors.
fn claim(
    c: &mut Checker,
    id: i64,
    span: Range<usize>,
    field: &str,
    who: &str,
    motors: &[Motor],
    usage: &mut Usage,
) -> MotorId {
    let Some(motor) = motors.iter().find(|m| i64::from(m.id) == id) else {
        c.refuse(span, field, Problem::UnknownMotor { motor: id });
        return 0;
    };
    if let Some(first) = usage.get(&motor.id) {
        let problem = Problem::MotorUsedTwice { motor: id, first: first.clone() };
        c.refuse(span, field, problem);
    } else {
        usage.insert(motor.id, who.to_string());
    }
    motor.id
}

fn home(c: &mut Checker, raw: &Spanned<Vec<f64>>, sections: &[Section; SECTIONS], field: &str) -> Option<ArmShape> {
    let values = raw.get_ref();
    if values.len() != 2 * SECTIONS {
        let problem =
            Problem::WrongCount { expected: 2 * SECTIONS, found: values.len(), what: "angles (T1,P1,T2,P2,T3,P3)" };
        c.refuse(raw.span(), field, problem);
        return None;
    }
    c.all_finite(values, raw.span(), field);
    let angles: [(f64, f64); SECTIONS] = std::array::from_fn(|i| (rad(values[2 * i]), rad(values[2 * i + 1])));
    for (i, ((theta, _), section)) in angles.iter().zip(sections).enumerate() {
        let max = section.theta_max.to_degrees();
        if !(0.0..=section.theta_max).contains(theta) {
            let problem = Problem::OutOfRange { value: values[2 * i], min: 0.0, max, unit: "degrees" };
            c.refuse(raw.span(), &format!("{field} / theta of section {}", i + 1), problem);
        }
    }
    Some(ArmShape::from_theta_phi(angles))
}

fn named_arm<'a>(
    c: &mut Checker,
    name: &Spanned<String>,
    field: &str,
    arms: &'a [Arm],
    known: &[String],
    needs: Tool,
) -> Option<&'a Arm> {
    let Some(arm) = arms.iter().find(|a| a.name == *name.get_ref()) else {
        if !known.contains(name.get_ref()) {
            c.refuse(name.span(), field, Problem::UnknownArm { name: name.get_ref().clone(), known: known.to_vec() });
        }
        return None;
    };
    if arm.tool != needs {
        let problem = Problem::WrongTool {
            arm: arm.name.clone(),
            carries: arm.tool.name().to_string(),
            needs: needs.name().to_string(),
        };
        c.refuse(name.span(), field, problem);
    }
    Some(arm)
}

fn gripper(
    c: &mut Checker,
    raw: &Spanned<RawGripper>,
    arms: &[Arm],
    known: &[String],
    motors: &[Motor],
    usage: &mut Usage,
) -> Gripper {
    let g = raw.get_ref();
    named_arm(c, &g.arm, "gripper / arm", arms, known, Tool::Gripper);
    let motor = claim(c, *g.motor.get_ref(), g.motor.span(), "gripper / motor", "the gripper", motors, usage);
    let travel = motors.iter().find(|m| m.id == motor).map_or([f64::MIN, f64::MAX], |m| m.travel);
    let open = c.within(&g.open_mm, "gripper / open_mm", travel[0], travel[1], "mm");
    let closed = c.within(&g.closed_mm, "gripper / closed_mm", travel[0], travel[1], "mm");
    Gripper { arm: g.arm.get_ref().clone(), motor, open, closed }
}

fn spindle(
    c: &mut Checker,
    raw: &Spanned<RawSpindle>,
    arms: &[Arm],
    known: &[String],
    motors: &[Motor],
    usage: &Usage,
) -> Spindle {
    let s = raw.get_ref();
    named_arm(c, &s.arm, "spindle / arm", arms, known, Tool::Grinder);
    let id = c.integer_within(&s.motor, "spindle / motor", 1, i64::from(MotorId::MAX), "") as MotorId;
    // The spindle is speed-controlled: it has no drum and no place in [[motors]].
    if let Some(first) = usage.get(&id) {
        c.refuse(
            s.motor.span(),
            "spindle / motor",
            Problem::MotorUsedTwice { motor: i64::from(id), first: first.clone() },
        );
    } else if motors.iter().any(|m| m.id == id) {
        let first = "a position motor under [[motors]] (the spindle is speed-controlled; remove it there)".to_string();
        c.refuse(s.motor.span(), "spindle / motor", Problem::MotorUsedTwice { motor: i64::from(id), first });
    }
    let max_rpm = c.positive(&s.max_rpm, "spindle / max_rpm", "rpm");
    let accel_rpm_s = c.positive(&s.accel_rpm_s, "spindle / accel_rpm_s", "rpm/s");
    Spindle { arm: s.arm.get_ref().clone(), motor: id, max_rpm, accel_rpm_s }
}

/// The drives' fault levels: positive, and within what the wire can carry.
fn drives(c: &mut Checker, d: &RawDrives) -> Drives {
    // Telemetry carries current as i16 mA.
    let continuous_current_ma =
        c.within(&d.continuous_current_ma, "drives / continuous_current_ma", 0.0, f64::from(i16::MAX), "mA");
    if continuous_current_ma == 0.0 {
        let problem = Problem::NotPositive { value: 0.0, unit: "mA" };
        c.refuse(d.continuous_current_ma.span(), "drives / continuous_current_ma", problem);
    }
    let following_error_mm = c.positive(&d.following_error_mm, "drives / following_error_mm", "mm");
    // A cold winding must be below the protocol's 70 degC reset, or an
    // over-temperature would never clear.
    let ambient_degc = c.within(&d.ambient_degc, "drives / ambient_degc", -50.0, 70.0, "degC");
    Drives { continuous_current_ma, following_error_mm, ambient_degc }
}

/// Each warning between what cannot warn (zero, or the cold winding) and the fault it warns of.
fn warnings(c: &mut Checker, w: &RawWarnings, drives: &Drives) -> Warnings {
    let field = |key: &str| format!("warnings / {key}");
    let temperature_degc = below(
        c,
        &w.temperature_degc,
        &field("temperature_degc"),
        drives.ambient_degc,
        OVER_TEMPERATURE_DEGC,
        "degC",
        "over-temperature fault (docs/protocol.md)",
    );
    let current_ma = below(
        c,
        &w.current_ma,
        &field("current_ma"),
        0.0,
        drives.continuous_current_ma,
        "mA",
        "continuous current of [drives]",
    );
    let following_error_mm = below(
        c,
        &w.following_error_mm,
        &field("following_error_mm"),
        0.0,
        drives.following_error_mm,
        "mm",
        "following error fault of [drives]",
    );
    let travel = below(c, &w.travel_percent, &field("travel_percent"), 0.0, 100.0, "%", "of each motor's travel_mm");
    let bend = below(c, &w.bend_percent, &field("bend_percent"), 0.0, 100.0, "%", "of each section's theta_max_deg");
    Warnings { temperature_degc, current_ma, following_error_mm, travel: travel / 100.0, bend: bend / 100.0 }
}

/// A level above `floor` and below `fault`.
fn below(
    c: &mut Checker,
    value: &Spanned<f64>,
    field: &str,
    floor: f64,
    fault: f64,
    unit: &'static str,
    fault_name: &str,
) -> f64 {
    let v = *value.get_ref();
    let problem = if !v.is_finite() {
        Some(Problem::NotFinite)
    } else if v >= fault {
        Some(Problem::WarningNotBelowFault { value: v, fault, unit, fault_name: fault_name.to_string() })
    } else if v <= floor && floor == 0.0 {
        Some(Problem::NotPositive { value: v, unit })
    } else if v <= floor {
        Some(Problem::OutOfRange { value: v, min: floor, max: fault, unit })
    } else {
        None
    };
    if let Some(problem) = problem {
        c.refuse(value.span(), field, problem);
    }
    v
}

/// The servo map: every position motor on exactly one servo of a known model
/// whose encoder the motor map describes, ids unique, and each motor's speed
/// and acceleration limits within what the servo can be told and can do.
fn dynamixel(
    c: &mut Checker,
    raw: &Spanned<RawDynamixel>,
    motors: &[Motor],
    raw_motors: &Spanned<Vec<Spanned<RawMotor>>>,
    spindle: Option<&Spindle>,
) -> Dynamixel {
    use crate::dynamixel::models;
    let d = raw.get_ref();
    let model = |c: &mut Checker, name: &Spanned<String>, field: &str| match models::by_name(name.get_ref()) {
        Some(m) => Some(m),
        None => {
            let known = models::MODELS.iter().map(|m| m.name.to_string()).collect();
            c.refuse(name.span(), field, Problem::UnknownServoModel { name: name.get_ref().clone(), known });
            None
        }
    };
    let mut servos: Vec<Servo> = Vec::new();
    let mut ids: Vec<u8> = Vec::new();
    let mut bus_id = |c: &mut Checker, raw_id: &Spanned<i64>, field: &str| -> u8 {
        // 253 to 255 are the protocol's (broadcast 254).
        let id = c.integer_within(raw_id, field, 0, 252, "") as u8;
        if ids.contains(&id) {
            c.refuse(raw_id.span(), field, Problem::DuplicateServoId { id: i64::from(id) });
        }
        ids.push(id);
        id
    };
    for raw_servo in d.servos.get_ref() {
        let s = raw_servo.get_ref();
        let field = |key: &str| format!("dynamixel / servos / motor {} / {key}", s.motor.get_ref());
        let id = bus_id(c, &s.id, &field("id"));
        let Some(motor) = motors.iter().find(|m| i64::from(m.id) == *s.motor.get_ref()) else {
            c.refuse(s.motor.span(), &field("motor"), Problem::UnknownMotor { motor: *s.motor.get_ref() });
            continue;
        };
        if servos.iter().any(|other| other.motor == motor.id) {
            let first = "another servo".to_string();
            c.refuse(s.motor.span(), &field("motor"), Problem::MotorUsedTwice { motor: i64::from(motor.id), first });
        }
        let Some(model) = model(c, &s.model, &field("model")) else { continue };
        if motor.counts_per_rev != model.counts_per_rev {
            let problem = Problem::CountsNotTheServos {
                counts: motor.counts_per_rev,
                servo: model.counts_per_rev,
                model: model.name,
            };
            // Named where it is written: the motor's own counts_per_rev.
            let raw_motor = raw_motors.get_ref().iter().find(|m| *m.get_ref().id.get_ref() == i64::from(motor.id));
            let span = raw_motor.map_or(s.model.span(), |m| m.get_ref().counts_per_rev.span());
            c.refuse(span, &format!("motor {} / counts_per_rev", motor.id), problem);
            // Its speed in the servo's terms would be wrong too: not said twice.
            servos.push(Servo { motor: motor.id, id, model });
            continue;
        }
        let per_mm = motor.counts_per_mm().abs();
        // The servo's own profile holds each cable to its limits, rounded
        // down; the console plans within 97 % of them, so a rounding that
        // takes off more would make the servo lag the plan.
        let speed = motor.speed_limit * per_mm;
        let accel = motor.accel_limit * per_mm;
        let (v, a) = (model.velocity_units(speed), model.accel_units(accel));
        if model.counts_per_s(f64::from(v)) < 0.97 * speed || model.counts_per_s2(f64::from(a)) < 0.97 * accel {
            let problem = Problem::ServoUnitsTooCoarse { model: model.name, speed_units: v, accel_units: a };
            c.refuse(s.model.span(), &field("model"), problem);
        }
        let rpm = speed / f64::from(model.counts_per_rev) * 60.0;
        if rpm > model.no_load_rpm {
            let problem = Problem::ServoTooSlow { model: model.name, rpm, no_load_rpm: model.no_load_rpm };
            c.refuse(s.model.span(), &field("model"), problem);
        }
        servos.push(Servo { motor: motor.id, id, model });
    }
    for m in motors {
        if !servos.iter().any(|s| s.motor == m.id)
            && !d.servos.get_ref().iter().any(|s| *s.get_ref().motor.get_ref() == i64::from(m.id))
        {
            c.refuse(d.servos.span(), "dynamixel / servos", Problem::MotorWithoutServo { motor: i64::from(m.id) });
        }
    }
    servos.sort_by_key(|s| s.motor);
    let spindle = d.spindle.as_ref().and_then(|raw| {
        let s = raw.get_ref();
        let id = bus_id(c, &s.id, "dynamixel / spindle / id");
        let gear_ratio = c.positive(&s.gear_ratio, "dynamixel / spindle / gear_ratio", "");
        let model = model(c, &s.model, "dynamixel / spindle / model")?;
        if let Some(sp) = spindle {
            let rpm = sp.max_rpm / gear_ratio;
            if gear_ratio > 0.0 && rpm > model.no_load_rpm {
                let problem = Problem::ServoTooSlow { model: model.name, rpm, no_load_rpm: model.no_load_rpm };
                c.refuse(s.gear_ratio.span(), "dynamixel / spindle / gear_ratio", problem);
            }
        }
        Some(SpindleServo { id, model, gear_ratio })
    });
    let return_delay_us = c.integer_within(&d.return_delay_us, "dynamixel / return_delay_us", 0, 508, "us") as u32;
    if !return_delay_us.is_multiple_of(2) {
        let problem = Problem::NotAMultiple { value: i64::from(return_delay_us), step: 2, unit: "us" };
        c.refuse(d.return_delay_us.span(), "dynamixel / return_delay_us", problem);
    }
    let bus_watchdog_ms = c.integer_within(&d.bus_watchdog_ms, "dynamixel / bus_watchdog_ms", 20, 2540, "ms") as u32;
    if !bus_watchdog_ms.is_multiple_of(20) {
        let problem = Problem::NotAMultiple { value: i64::from(bus_watchdog_ms), step: 20, unit: "ms" };
        c.refuse(d.bus_watchdog_ms.span(), "dynamixel / bus_watchdog_ms", problem);
    }
    Dynamixel { servos, spindle, return_delay_us, bus_watchdog_ms }
}

#[cfg(test)]
mod tests {
    use super::evenly_spaced;

    #[test]
    fn spacing_wraps_around_the_circle() {
        assert!(evenly_spaced(&[80.0, 200.0, 320.0]));
        assert!(evenly_spaced(&[320.0, 80.0, -160.0]));
        assert!(!evenly_spaced(&[0.0, 100.0, 240.0]));
    }
}
