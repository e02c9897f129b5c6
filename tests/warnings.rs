//! Warnings before faults and the tools' state, on the screen as an operator
//! reads it (ratatui's TestBackend), from the mock pack's own simulation: a
//! winding heated between its warning and its fault, a gripper holding its
//! object, a spindle spinning down, a tip moving at a path's feed.

mod common;
use common::Rig;
use ratatui::Terminal;
use ratatui::backend::TestBackend;
use ratatui::buffer::Buffer;
use ratatui::style::{Color, Modifier};
use tendon::console::action::Action;
use tendon::console::keymap::Keymap;
use tendon::console::state::Panel;
use tendon::console::view::{Theme, draw};
use tendon::profile::{BUILTIN_TEXT, Profile};

const COLOR: Theme = Theme { color: true };
const PLAIN: Theme = Theme { color: false };
/// docs/protocol.md, "Faults": over-temperature above 80.0 degC.
const OVER_TEMPERATURE: f64 = 80.0;

fn buffer(rig: &mut Rig, width: u16, height: u16, theme: Theme) -> Buffer {
    rig.console.refresh_measured();
    let keymap = Keymap::builtin().expect("valid");
    let mut terminal = Terminal::new(TestBackend::new(width, height)).expect("a test terminal");
    terminal.draw(|f| draw(f, &rig.console, &keymap, &theme)).expect("drawn");
    terminal.backend().buffer().clone()
}

fn lines(buffer: &Buffer) -> Vec<String> {
    let area = buffer.area;
    (0..area.height).map(|y| (0..area.width).map(|x| buffer[(x, y)].symbol()).collect()).collect()
}

fn draw_at(rig: &mut Rig, width: u16, height: u16) -> Vec<String> {
    lines(&buffer(rig, width, height, COLOR))
}

fn row_starting(screen: &[String], text: &str) -> usize {
    screen
        .iter()
        .position(|l| l.starts_with(text))
        .unwrap_or_else(|| panic!("no line starting {text:?}:\n{}", screen.join("\n")))
}

fn row_with(screen: &[String], text: &str) -> usize {
    screen
        .iter()
        .position(|l| l.contains(text))
        .unwrap_or_else(|| panic!("no line with {text:?}:\n{}", screen.join("\n")))
}

/// The column where `text` starts in `line`, in cells.
fn column(line: &str, text: &str) -> u16 {
    let at = line.find(text).unwrap_or_else(|| panic!("{text:?} not in {line:?}"));
    line[..at].chars().count() as u16
}

/// An armed rig whose motor 5 (left middle 2) the mock's winding model has at
/// `degrees`, cooling from there.
fn heated(degrees: f64) -> Rig {
    let mut rig = Rig::armed();
    rig.pack.bus.axes[4].heat_to(degrees);
    rig.run(0.05);
    rig
}

fn shown_temperature(rig: &Rig, motor: usize) -> f64 {
    f64::from(rig.measured().motors[motor].temperature_decidegrees) / 10.0
}

#[test]
fn a_warm_winding_is_marked_in_warning_with_a_symbol_and_the_warn_colour() {
    let mut rig = heated(72.0);
    let profile = rig.console.profile.clone();
    let degrees = shown_temperature(&rig, 4);
    assert!(degrees > profile.warnings.temperature_degc && degrees < OVER_TEMPERATURE, "{degrees}");
    rig.console.panel = Panel::Motors;
    for (w, h) in [(80, 24), (200, 60)] {
        for theme in [COLOR, PLAIN] {
            let buffer = buffer(&mut rig, w, h, theme);
            let screen = lines(&buffer);
            let row = row_with(&screen, "5  left middle 2");
            let line = &screen[row];
            // The row's mark, and the temperature that warns marked too.
            let cell = format!("{degrees:.1}!");
            assert!(line.contains(&cell), "{w}x{h}: {line}");
            let mark = column(line, "5  left middle 2") - 2;
            assert_eq!(buffer[(mark, row as u16)].symbol(), "!", "{w}x{h}: {line}");
            assert!(!line.contains("FAULT"), "{line}");
            let at = &buffer[(column(line, &cell), row as u16)];
            if theme.color {
                assert_eq!(at.fg, Color::Yellow, "{w}x{h}");
            } else {
                assert_eq!(at.fg, Color::Reset);
                assert!(at.modifier.contains(Modifier::BOLD) && !at.modifier.contains(Modifier::REVERSED));
            }
            // A motor at the ambient temperature is not marked.
            let healthy = &screen[row_with(&screen, "left middle 1")];
            assert!(!healthy.contains('!'), "{healthy}");
        }
    }
}

#[test]
fn an_overheated_winding_is_a_fault_marked_apart_from_a_warning() {
    // The mock's injected over-temperature: 85 degC, above the 80 degC fault.
    let mut rig = Rig::armed();
    rig.pack.inject(4, tendon::link::protocol::errors::OVER_TEMPERATURE);
    rig.run(0.2);
    rig.console.panel = Panel::Motors;
    for theme in [COLOR, PLAIN] {
        let buffer = buffer(&mut rig, 80, 24, theme);
        let screen = lines(&buffer);
        let row = row_with(&screen, "left middle 2");
        assert!(screen[row].starts_with('X') && screen[row].contains("TEMP"), "{}", screen[row]);
        let cell = &buffer[(0, row as u16)];
        if theme.color {
            assert_eq!(cell.fg, Color::Red);
        } else {
            assert!(cell.modifier.contains(Modifier::REVERSED));
        }
    }
    rig.console.panel = Panel::Overview;
    let screen = draw_at(&mut rig, 80, 24);
    let degrees = shown_temperature(&rig, 4);
    let ambient = rig.console.profile.drives.ambient_degc;
    let percent = 100.0 * (degrees - ambient) / (OVER_TEMPERATURE - ambient);
    assert!(percent > 100.0, "{percent}");
    let line = &screen[row_starting(&screen, "limit X")];
    assert!(line.contains(&format!("left middle 2 temperature {percent:.0}%: {degrees:.1} degC")), "{line}");
}

#[test]
fn the_closest_limit_line_names_the_limit_and_how_near_it_is() {
    // Temperature counts from the cold winding to the fault: (T - 25) / (80 - 25).
    let mut rig = heated(72.0);
    let screen = draw_at(&mut rig, 80, 24);
    let degrees = shown_temperature(&rig, 4);
    let percent = 100.0 * (degrees - 25.0) / (OVER_TEMPERATURE - 25.0);
    let line = &screen[row_starting(&screen, "limit !")];
    assert_eq!(
        line.trim_end(),
        format!("limit ! left middle 2 temperature {percent:.0}%: {degrees:.1} degC (warns 65, fault 80)")
    );

    // A bent arm, nothing warm: the most bent section, as a share of its 90
    // degree limit (profiles/ma2023.toml), commanded.
    let mut rig = Rig::armed();
    rig.bend(3);
    // Long enough for the jogs' accelerations to leave the current's RMS.
    rig.run(5.0);
    let screen = draw_at(&mut rig, 80, 24);
    let shape = rig.console.arms[0].shape;
    let (section, theta) =
        (0..3).map(|s| (s, shape.theta(s).to_degrees())).max_by(|a, b| a.1.total_cmp(&b.1)).expect("three");
    assert_eq!(section, 1, "the jogs bend the middle section most");
    let line = &screen[row_starting(&screen, "limit")];
    let expected = format!("left middle bend {:.0}%: {theta:.1} deg (warns 81.0, limit 90.0)", 100.0 * theta / 90.0);
    assert!(line.contains(&expected), "{line}\n{expected}");
    assert!(!line.starts_with("limit !"), "52% of the bend is no warning: {line}");
}

/// The shipped profile, warning of the current from 1200 mA RMS.
fn touchy() -> Profile {
    let text = BUILTIN_TEXT.replace("current_ma = 2000.0", "current_ma = 1200.0");
    Profile::from_toml(&text, "touchy.toml").expect("valid")
}

#[test]
fn a_gripper_holding_its_object_shows_gripping_with_its_current_and_warns_of_a_steady_push() {
    let mut rig = Rig::with(touchy());
    rig.run(0.005);
    rig.act(Action::Arm);
    rig.run(0.01);
    rig.act(Action::SelectRight);
    rig.act(Action::GripperClose);
    // Ten times the RMS's one-second time constant: the RMS of the mock's
    // steady 1500 mA push is 1500 mA.
    rig.run(10.0);
    let push = rig.measured().motors[18].current_ma;
    assert_eq!(push, 1500, "the mock pushes on its object with 1.5 A");
    let screen = draw_at(&mut rig, 80, 24);
    let tools = &screen[row_with(&screen, "tools")];
    assert!(tools.contains("gripper GRIPPING 1500 mA"), "{tools}");
    let limit = &screen[row_starting(&screen, "limit")];
    // Of the 2500 mA continuous current ([drives]).
    assert!(limit.starts_with("limit ! gripper RMS current 60%: 1500 mA (warns 1200, limit 2500)"), "{limit}");

    rig.console.panel = Panel::Motors;
    for theme in [COLOR, PLAIN] {
        let buffer = buffer(&mut rig, 80, 24, theme);
        let screen = lines(&buffer);
        let row = row_with(&screen, "19 gripper");
        assert!(screen[row].starts_with('!') && screen[row].contains("1500!"), "{}", screen[row]);
        let cell = &buffer[(column(&screen[row], "1500!"), row as u16)];
        assert!(if theme.color { cell.fg == Color::Yellow } else { cell.modifier.contains(Modifier::BOLD) });
    }
    rig.console.panel = Panel::Link;
    let screen = draw_at(&mut rig, 80, 24);
    assert!(screen[row_with(&screen, "gripper ")].contains("GRIPPING 1500 mA (set closed)"));
}

#[test]
fn without_telemetry_the_tools_are_unknown_and_say_so() {
    let mut rig = Rig::new();
    let screen = draw_at(&mut rig, 80, 24);
    let tools = &screen[row_with(&screen, "tools")];
    assert_eq!(tools.trim_end(), "tools   tip - mm/s  spindle unknown  gripper unknown (no telemetry)");
    rig.console.panel = Panel::Link;
    let screen = draw_at(&mut rig, 80, 24);
    let line = &screen[row_with(&screen, "gripper ")];
    assert!(line.starts_with("gripper  unknown: no telemetry"), "{line}");
}

/// A path that turns the spindle on and takes the grinder 59 mm at 10 mm/s.
const APPROACH: &str = r#"
name = "approach"
tool_axis = [0.0, 0.0, 1.0]
cut_depth_mm = 2.0
cut_tolerance_mm = 0.05
tolerance_mm = 1.0

[[stages]]
kind = "spindle_on"
rpm = 8000

[[stages]]
kind = "approach"
arm = "left"
feed_mm_s = 10.0
waypoints = [[-100.0, -20.0, 526.0]]
"#;

fn number_before(line: &str, unit: &str) -> f64 {
    let at = line.find(unit).unwrap_or_else(|| panic!("no {unit:?} in {line:?}"));
    line[..at].split_whitespace().last().and_then(|v| v.parse().ok()).unwrap_or_else(|| panic!("{line}"))
}

#[test]
fn the_tip_speed_is_the_paths_feed_while_it_runs_and_zero_at_rest() {
    let mut rig = Rig::armed();
    rig.run(1.0);
    let screen = draw_at(&mut rig, 80, 24);
    let tools = &screen[row_with(&screen, "tools")];
    assert!(tools.starts_with("tools   tip 0.0 mm/s"), "{tools}");
    rig.load_sequence(APPROACH, "approach.toml");
    rig.act(Action::RunPause);
    // Past the ramp up, well before the end (59 mm at 10 mm/s: about 6 s).
    rig.run(1.5);
    for _ in 0..8 {
        rig.run(0.5);
        let screen = draw_at(&mut rig, 80, 24);
        let tools = &screen[row_with(&screen, "tools")];
        let speed = number_before(tools, "mm/s");
        assert!((speed - 10.0).abs() < 1.5, "the feed is 10 mm/s: {tools}");
    }
}

#[test]
fn after_an_abort_the_spindle_is_shown_off_and_spinning_down_until_it_stops() {
    let mut rig = Rig::armed();
    rig.load_sequence(APPROACH, "approach.toml");
    rig.act(Action::RunPause);
    rig.run(2.0);
    let screen = draw_at(&mut rig, 80, 24);
    let tools = &screen[row_with(&screen, "tools")];
    assert!(tools.contains("spindle ON") && tools.contains("/8000 rpm"), "{tools}");
    let before = f64::from(rig.measured().spindle_rpm);
    assert!(before > 3000.0, "{before}");
    // Abort asks for a second press, which comes at once.
    rig.act(Action::Abort);
    rig.act(Action::Abort);
    rig.run(0.5);
    let screen = draw_at(&mut rig, 80, 24);
    let tools = &screen[row_with(&screen, "tools")];
    // Down at the profile's 3000 rpm/s ramp for 0.5 s.
    let rpm = number_before(tools, "rpm");
    assert!(tools.contains("spindle OFF, still"), "{tools}");
    assert!((rpm - (before - 1500.0)).abs() <= 10.0, "{before} then {tools}");
    rig.run(before / 3000.0);
    let screen = draw_at(&mut rig, 80, 24);
    assert!(screen[row_with(&screen, "tools")].contains("spindle off"));
}

#[test]
fn the_tool_and_limit_lines_fit_at_80x24_and_on_the_big_screen() {
    let mut rig = Rig::with(touchy());
    rig.run(0.005);
    rig.act(Action::Arm);
    rig.run(0.01);
    rig.pack.bus.axes[4].heat_to(72.0);
    rig.act(Action::SpindleToggle);
    rig.act(Action::GripperClose);
    rig.run(3.0);
    let small = draw_at(&mut rig, 80, 24);
    let big = draw_at(&mut rig, 200, 60);
    for screen in [&small, &big] {
        let text = screen.join("\n");
        for item in
            ["tip 0.0 mm/s", "spindle ON 3000/3000 rpm", "gripper GRIPPING 1500 mA", "left middle 2 temperature"]
        {
            assert!(text.contains(item), "{item:?} whole on:\n{text}");
        }
    }
    // At 80 columns every line of the overview ends inside the screen.
    for line in &small {
        assert!(line.chars().count() <= 80);
    }
    let limit = &small[row_starting(&small, "limit !")];
    assert!(limit.trim_end().ends_with("(warns 65, fault 80)"), "{limit}");
}

/// The readings alone, from a known shape and known counts, without a terminal.
mod readings {
    use tendon::console::watch::{CurrentRms, Inputs, Level, Quantity, Subject, closest, describe, readings};
    use tendon::link::protocol::{MOTORS, MotorReport, PackState, Telemetry};
    use tendon::profile::Profile;
    use tendon::shape::ArmShape;

    fn inputs<'a>(profile: &'a Profile, rms: &'a CurrentRms, commanded: &'a [i32; MOTORS]) -> Inputs<'a> {
        Inputs { profile, pack: None, rms, commanded, shapes: vec![ArmShape::straight(); 2] }
    }

    #[test]
    fn the_middle_section_at_93_percent_of_its_bend_is_the_closest_and_warns() {
        let profile = Profile::builtin().expect("valid");
        let (rms, commanded) = (CurrentRms::default(), [0; MOTORS]);
        let mut inputs = inputs(&profile, &rms, &commanded);
        // 83.7 of the middle section's 90 degrees (profiles/ma2023.toml) is 93%.
        let rad = |d: f64| d.to_radians();
        inputs.shapes[0] = ArmShape::from_theta_phi([(rad(20.0), 0.0), (rad(83.7), rad(40.0)), (0.0, 0.0)]);
        let all = readings(&inputs);
        let r = closest(&all).expect("a reading");
        assert_eq!(
            (r.subject, r.quantity, r.level),
            (Subject::Section { arm: 0, section: 1 }, Quantity::Bend, Level::Warning)
        );
        approx::assert_relative_eq!(r.used, 0.93, epsilon = 1e-9);
        let text = describe(r, &profile, |id| format!("motor {id}"), true);
        assert_eq!(text, "left middle bend 93%: 83.7 deg (warns 81.0, limit 90.0)");
    }

    #[test]
    fn travel_counts_through_the_drum_and_a_following_error_past_its_fault_is_a_fault() {
        let profile = Profile::builtin().expect("valid");
        let rms = CurrentRms::default();
        // Motor 1: 16384 counts a turn of a 10 mm drum; 38 mm out is 95% of its +40 mm.
        let per_mm = 16384.0 / (std::f64::consts::TAU * 10.0);
        let mut commanded = [0; MOTORS];
        commanded[0] = (38.0 * per_mm).round() as i32;
        // Motor 4 (direction +1) commanded 2.3 mm beyond where it is measured.
        commanded[3] = (2.3 * per_mm).round() as i32;
        let mut inputs = inputs(&profile, &rms, &commanded);
        let telemetry = Telemetry {
            time_us: 1,
            last_setpoint: 0,
            state: PackState::Armed,
            flags: 0,
            spindle_rpm: 0,
            refused: 0,
            motors: std::array::from_fn(|m| MotorReport {
                position: if m == 3 { 0 } else { commanded[m] },
                temperature_decidegrees: 250,
                ..MotorReport::default()
            }),
        };
        inputs.pack = Some(&telemetry);
        let all = readings(&inputs);
        let find = |id: u8, q: Quantity| {
            *all.iter().find(|r| r.subject == Subject::Motor(id) && r.quantity == q).expect("read")
        };
        let travel = find(1, Quantity::Travel);
        approx::assert_relative_eq!(travel.used, 0.95, epsilon = 1e-4);
        assert_eq!(travel.level, Level::Warning);
        let following = find(4, Quantity::Following);
        approx::assert_relative_eq!(following.value, 2.3, epsilon = 1e-2);
        assert_eq!(following.level, Level::Fault, "past the 2 mm of [drives]");
        assert_eq!(closest(&all).map(|r| r.subject), Some(Subject::Motor(4)));
        // The gripper's following error is not watched: holding, it stands short.
        assert!(all.iter().all(|r| !(r.subject == Subject::Motor(19) && r.quantity == Quantity::Following)));
    }
}
