//! One arm's state as a person and as another program read it: the same report
//! printed as text or as JSON (fields documented in README.md).

use crate::cables::{cable_lengths, straight_lengths};
use crate::kinematics::forward;
use crate::math::{Pose, deg};
use crate::motors::{arm_motors, to_counts};
use crate::profile::{Arm, Profile};
use crate::shape::{ArmShape, CABLES_PER_SECTION, SECTION_NAMES, SECTIONS};
use anyhow::anyhow;
use serde::Serialize;
use std::fmt::Write;
use std::path::Path;
use std::process::ExitCode;

#[derive(Debug, Serialize)]
pub struct FkReport {
    pub profile: String,
    pub source: String,
    pub arm: String,
    pub tool: String,
    pub shape: Vec<SectionShape>,
    /// The tool frame in the robot frame.
    pub tip: Frame,
    /// The last disk of each section, in the robot frame.
    pub section_ends: Vec<Frame>,
    pub cables: Vec<CableState>,
    pub geometry: Geometry,
}

#[derive(Debug, Serialize)]
pub struct SectionShape {
    pub section: usize,
    pub name: &'static str,
    pub theta_deg: f64,
    pub phi_deg: f64,
    pub u_rad: f64,
    pub v_rad: f64,
}

#[derive(Debug, Serialize)]
pub struct Frame {
    pub position_mm: [f64; 3],
    /// Row-major 3x3 rotation matrix; its columns are the frame's axes.
    pub rotation: [[f64; 3]; 3],
}

impl From<&Pose> for Frame {
    fn from(pose: &Pose) -> Self {
        let r = pose.rotation.to_rotation_matrix();
        let m = r.matrix();
        let t = pose.translation.vector;
        Frame { position_mm: [t.x, t.y, t.z], rotation: std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)])) }
    }
}

#[derive(Debug, Serialize)]
pub struct CableState {
    /// 1-9, the base section's three first.
    pub cable: usize,
    /// The section it ends at, 1 = base.
    pub section: usize,
    pub motor: u8,
    pub length_mm: f64,
    pub straight_mm: f64,
    pub change_mm: f64,
    pub counts: i64,
    pub travel_mm: [f64; 2],
    pub within_travel: bool,
}

#[derive(Debug, Serialize)]
pub struct Geometry {
    /// The arm's base in the robot frame.
    pub base: Frame,
    /// The tool point in the frame of the tip section's last disk.
    pub tool_frame: Frame,
    pub sections: Vec<SectionGeometry>,
}

#[derive(Debug, Serialize)]
pub struct SectionGeometry {
    pub section: usize,
    pub name: &'static str,
    pub length_mm: f64,
    pub segments: u32,
    pub pitch_mm: f64,
    pub disk_diameter_mm: f64,
    pub theta_max_deg: f64,
    pub cable_radius_mm: f64,
    pub cable_angles_deg: Vec<f64>,
    pub cable_motors: Vec<u8>,
}

impl FkReport {
    pub fn new(profile: &Profile, arm: &Arm, shape: &ArmShape) -> anyhow::Result<Self> {
        let motors =
            arm_motors(profile, arm).ok_or_else(|| anyhow!("arm \"{}\" has a cable without a motor", arm.name))?;
        let frames = forward(arm, shape);
        let lengths = cable_lengths(arm, shape);
        let straight = straight_lengths(arm);
        let changes = lengths - straight;
        let counts = to_counts(&motors, &changes);
        let shape_rows = Self::shape_rows(shape);
        let cables = arm
            .cables
            .iter()
            .enumerate()
            .map(|(c, cable)| CableState {
                cable: c + 1,
                section: cable.section + 1,
                motor: cable.motor,
                length_mm: lengths[c],
                straight_mm: straight[c],
                change_mm: changes[c],
                counts: counts[c],
                travel_mm: motors[c].travel,
                within_travel: motors[c].within_travel(changes[c]),
            })
            .collect();
        let sections = arm
            .sections
            .iter()
            .enumerate()
            .map(|(i, s)| {
                let own = &arm.cables[i * CABLES_PER_SECTION..(i + 1) * CABLES_PER_SECTION];
                SectionGeometry {
                    section: i + 1,
                    name: SECTION_NAMES[i],
                    length_mm: s.length,
                    segments: s.segments,
                    pitch_mm: s.pitch(),
                    disk_diameter_mm: 2.0 * s.disk_radius,
                    theta_max_deg: deg(s.theta_max),
                    cable_radius_mm: own[0].radius,
                    cable_angles_deg: own.iter().map(|c| deg(c.angle)).collect(),
                    cable_motors: own.iter().map(|c| c.motor).collect(),
                }
            })
            .collect();
        Ok(FkReport {
            profile: profile.name.clone(),
            source: profile.source.clone(),
            arm: arm.name.clone(),
            tool: arm.tool.name().to_string(),
            shape: shape_rows,
            tip: Frame::from(&frames.tool),
            section_ends: frames.section_end.iter().map(Frame::from).collect(),
            cables,
            geometry: Geometry {
                base: Frame::from(&arm.t_robot_base),
                tool_frame: Frame::from(&arm.t_tip_tool),
                sections,
            },
        })
    }

    /// theta, phi, u and v of each section.
    pub fn shape_rows(shape: &ArmShape) -> Vec<SectionShape> {
        (0..SECTIONS)
            .map(|i| SectionShape {
                section: i + 1,
                name: SECTION_NAMES[i],
                theta_deg: deg(shape.theta(i)),
                phi_deg: deg(shape.phi(i)),
                u_rad: shape.0[2 * i],
                v_rad: shape.0[2 * i + 1],
            })
            .collect()
    }

    /// The report for a person, in mm and degrees.
    pub fn text(&self) -> String {
        let mut out = String::new();
        // Writing to a String cannot fail.
        let _ = self.write_text(&mut out);
        out
    }

    fn write_text(&self, out: &mut String) -> std::fmt::Result {
        writeln!(out, "arm {} ({}), profile {} ({})", self.arm, self.tool, self.profile, self.source)?;
        writeln!(out, "shape      theta deg    phi deg      u rad      v rad")?;
        for s in &self.shape {
            writeln!(
                out,
                "  {} {:<6} {:>9.3} {:>10.3} {:>10.5} {:>10.5}",
                s.section, s.name, s.theta_deg, s.phi_deg, s.u_rad, s.v_rad
            )?;
        }
        let p = self.tip.position_mm;
        writeln!(out, "tool frame in the robot frame")?;
        writeln!(out, "  position mm   x {:>9.3}   y {:>9.3}   z {:>9.3}", p[0], p[1], p[2])?;
        for (i, row) in self.tip.rotation.iter().enumerate() {
            let label = if i == 0 { "  rotation   " } else { "             " };
            writeln!(out, "{label} [{:>8.5} {:>8.5} {:>8.5} ]", row[0], row[1], row[2])?;
        }
        writeln!(out, "cable section motor  length mm  change mm     counts  travel mm")?;
        for c in &self.cables {
            let flag = if c.within_travel { "" } else { "  BEYOND TRAVEL" };
            writeln!(
                out,
                "  {:>3} {:>4} {:<6} {:>5} {:>10.3} {:>+10.3} {:>10} [{}, {}]{flag}",
                c.cable,
                c.section,
                SECTION_NAMES[c.section - 1],
                c.motor,
                c.length_mm,
                c.change_mm,
                c.counts,
                c.travel_mm[0],
                c.travel_mm[1]
            )?;
        }
        Ok(())
    }
}

/// `tendon` and `tendon state`: every arm at its home shape.
pub fn print_state(profile: Option<&Path>) -> anyhow::Result<ExitCode> {
    let profile = Profile::load_or_builtin(profile)?;
    println!("tendon {}: robot \"{}\": {}", env!("CARGO_PKG_VERSION"), profile.name, profile.description);
    for arm in &profile.arms {
        println!();
        print!("{}", FkReport::new(&profile, arm, &arm.home)?.text());
    }
    if let Some(g) = &profile.gripper {
        println!(
            "\ngripper on arm {}: motor {}, open at {} mm, closed at {} mm of cable",
            g.arm, g.motor, g.open, g.closed
        );
    }
    if let Some(s) = &profile.spindle {
        println!("spindle on arm {}: motor {}, up to {} rpm", s.arm, s.motor, s.max_rpm);
    }
    Ok(ExitCode::SUCCESS)
}
