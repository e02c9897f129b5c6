//! `tendon plan FILE`: plan a sequence and run its preflight; exit code 4 when
//! it fails. Text by default, `--json` for scripts, `--csv OUT` for every point.

use crate::path::{ListOptions, Plan, Planner, Sequence};
use crate::profile::Profile;
use anyhow::Context;
use clap::Args;
use serde_json::json;
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

/// The preflight failed.
pub const PREFLIGHT_FAILED: u8 = 4;

#[derive(Debug, Args)]
pub struct PlanArgs {
    /// Sequence file: TOML, CSV (x, y, z[, ax, ay, az]) or G-code (.gcode, .nc, .ngc).
    #[arg(value_name = "FILE")]
    pub file: PathBuf,
    /// Robot profile (TOML); default: the built-in profiles/ma2023.toml.
    #[arg(long, value_name = "FILE")]
    pub profile: Option<PathBuf>,
    /// The arm a CSV or G-code path is for.
    #[arg(long, default_value = "left")]
    pub arm: String,
    /// Feed of a CSV path, mm/s (G-code gives its own with F).
    #[arg(long, default_value_t = 5.0)]
    pub feed: f64,
    /// Feed of G-code rapid moves (G0), mm/s.
    #[arg(long, default_value_t = 20.0)]
    pub rapid: f64,
    /// One JSON object on stdout: the summary and every point.
    #[arg(long, conflicts_with = "csv")]
    pub json: bool,
    /// Write every point to this CSV file.
    #[arg(long, value_name = "OUT")]
    pub csv: Option<PathBuf>,
}

pub fn run(args: &PlanArgs) -> anyhow::Result<ExitCode> {
    for (value, name) in [(args.feed, "--feed"), (args.rapid, "--rapid")] {
        if !(value.is_finite() && value > 0.0) {
            anyhow::bail!("{name} {value}: give a feed above 0 mm/s");
        }
    }
    let profile = Profile::load_or_builtin(args.profile.as_deref())?;
    let options = ListOptions { arm: args.arm.clone(), feed: args.feed, rapid: args.rapid };
    let sequence = Sequence::load(&args.file, &options)?;
    let plan = Planner::new(&profile).plan(&sequence);
    if args.json {
        super::out(&(serde_json::to_string_pretty(&to_json(&profile, &sequence, &plan))? + "\n"))?;
    } else {
        super::out(&summary(&profile, &sequence, &plan))?;
    }
    if let Some(out) = &args.csv {
        write_csv(&profile, &sequence, &plan, out).with_context(|| format!("cannot write {}", out.display()))?;
    }
    Ok(if plan.passed() { ExitCode::SUCCESS } else { ExitCode::from(PREFLIGHT_FAILED) })
}

/// The preflight in words.
pub fn summary(profile: &Profile, sequence: &Sequence, plan: &Plan) -> String {
    let mut s = String::new();
    let verdict = if plan.passed() { "PASSED" } else { "FAILED" };
    s += &format!("preflight of \"{}\" ({}): {verdict}\n", sequence.name, sequence.source);
    for f in &plan.failures {
        s += &format!("  {f}\n");
    }
    let plural = |n: usize, one: &str, many: &str| format!("{n} {}", if n == 1 { one } else { many });
    s += &format!(
        "  {}, {} solved (+{} inserted to keep to the path), {}, {:.1} s in all\n",
        plural(sequence.stages.len(), "stage", "stages"),
        plural(plan.waypoints, "waypoint", "waypoints"),
        plan.inserted,
        plural(plan.points.len(), "point", "points"),
        plan.total_time
    );
    s += &format!(
        "  tip error at solved points {:.2e} mm; deviation from the drawn path {:.4} mm in cuts (tolerance {}), {:.3} mm elsewhere (tolerance {})\n",
        plan.max_solved_error, plan.max_cut_deviation, sequence.cut_tolerance, plan.max_deviation, sequence.tolerance
    );
    if sequence.tool_axis.is_some() {
        s += &format!(
            "  spindle axis within {:.4} degrees of the tool axis during cuts (limit 0.1)\n",
            plan.max_cut_axis_error
        );
    }
    let c = plan.max_cable_speed;
    if let Some(arm) = profile.arms.get(c.arm) {
        let motor = arm.cables[c.cable].motor;
        let limit = profile.motor(motor).map_or(f64::NAN, |m| m.speed_limit);
        s += &format!(
            "  fastest cable: {} arm cable {} (motor {motor}) at {:.2} mm/s (limit {limit} mm/s)\n",
            arm.name,
            c.cable + 1,
            c.mm_s
        );
    }
    let c = plan.max_cable_accel;
    if let Some(arm) = profile.arms.get(c.arm) {
        let motor = arm.cables[c.cable].motor;
        let limit = profile.motor(motor).map_or(f64::NAN, |m| m.accel_limit);
        s += &format!(
            "  hardest cable acceleration: {} arm cable {} (motor {motor}) at {:.1} mm/s^2 (limit {limit} mm/s^2)\n",
            arm.name,
            c.cable + 1,
            c.mm_s2
        );
    }
    if plan.min_clearance.is_finite() {
        s += &format!("  closest approach of the arms: {:.1} mm beyond the clearance margin\n", plan.min_clearance);
    }
    for e in &plan.events {
        s += &format!("  at {:7.1} s: {}\n", e.time, e.act.describe());
    }
    s
}

fn to_json(profile: &Profile, sequence: &Sequence, plan: &Plan) -> serde_json::Value {
    let points: Vec<serde_json::Value> = plan
        .points
        .iter()
        .map(|p| {
            let shape: Vec<serde_json::Value> = (0..crate::shape::SECTIONS)
                .map(|i| {
                    let uv = p.shape.uv(i);
                    json!({
                        "theta_deg": crate::math::deg(p.shape.theta(i)),
                        "phi_deg": crate::math::deg(p.shape.phi(i)),
                        "u_rad": uv.x,
                        "v_rad": uv.y,
                    })
                })
                .collect();
            json!({
                "time_s": p.time,
                "arm": profile.arms[p.arm].name,
                "stage": p.stage + 1,
                "kind": p.motion.name(),
                "waypoint": p.waypoint,
                "solved": p.solved,
                "target_mm": [p.target.x, p.target.y, p.target.z],
                "axis": [p.axis.x, p.axis.y, p.axis.z],
                "tip_mm": [p.tip.x, p.tip.y, p.tip.z],
                "tip_error_mm": p.error,
                "shape": shape,
                "cables_mm": p.cables.as_slice(),
                "counts": p.counts,
            })
        })
        .collect();
    let c = plan.max_cable_speed;
    let ca = plan.max_cable_accel;
    json!({
        "sequence": sequence.name,
        "source": sequence.source,
        "passed": plan.passed(),
        "failures": plan.failures.iter().map(|f| json!({
            "line": f.line, "stage": f.stage, "stage_name": f.stage_name, "waypoint": f.waypoint, "reason": f.reason,
            "message": f.to_string(),
        })).collect::<Vec<_>>(),
        "total_time_s": plan.total_time,
        "waypoints": plan.waypoints,
        "inserted": plan.inserted,
        "max_solved_error_mm": plan.max_solved_error,
        "max_cut_deviation_mm": plan.max_cut_deviation,
        "max_deviation_mm": plan.max_deviation,
        "max_cut_axis_error_deg": plan.max_cut_axis_error,
        "max_cable_speed": { "mm_s": c.mm_s, "arm": profile.arms.get(c.arm).map(|a| a.name.clone()), "cable": c.cable + 1 },
        "max_cable_accel": { "mm_s2": ca.mm_s2, "arm": profile.arms.get(ca.arm).map(|a| a.name.clone()), "cable": ca.cable + 1 },
        "min_clearance_mm": if plan.min_clearance.is_finite() { json!(plan.min_clearance) } else { json!(null) },
        "events": plan.events.iter().map(|e| json!({ "time_s": e.time, "stage": e.stage + 1, "action": e.act.describe() })).collect::<Vec<_>>(),
        "points": points,
    })
}

fn write_csv(profile: &Profile, sequence: &Sequence, plan: &Plan, out: &std::path::Path) -> std::io::Result<()> {
    let mut w = std::io::BufWriter::new(std::fs::File::create(out)?);
    write!(w, "time_s,arm,stage,kind,waypoint,solved,target_x,target_y,target_z,axis_x,axis_y,axis_z,tip_error_mm")?;
    for i in 1..=crate::shape::SECTIONS {
        write!(w, ",theta{i}_deg,phi{i}_deg,u{i}_rad,v{i}_rad")?;
    }
    for c in 1..=crate::shape::CABLES {
        write!(w, ",cable{c}_mm")?;
    }
    for c in 1..=crate::shape::CABLES {
        write!(w, ",counts{c}")?;
    }
    writeln!(w)?;
    for p in &plan.points {
        write!(
            w,
            "{:.4},{},{},{},{},{},{:.4},{:.4},{:.4},{:.6},{:.6},{:.6},{:.6}",
            p.time,
            profile.arms[p.arm].name,
            p.stage + 1,
            p.motion.name(),
            p.waypoint.map_or(String::new(), |w| w.to_string()),
            p.solved,
            p.target.x,
            p.target.y,
            p.target.z,
            p.axis.x,
            p.axis.y,
            p.axis.z,
            p.error
        )?;
        for i in 0..crate::shape::SECTIONS {
            let uv = p.shape.uv(i);
            write!(
                w,
                ",{:.5},{:.5},{:.7},{:.7}",
                crate::math::deg(p.shape.theta(i)),
                crate::math::deg(p.shape.phi(i)),
                uv.x,
                uv.y
            )?;
        }
        for c in p.cables.iter() {
            write!(w, ",{c:.4}")?;
        }
        for c in p.counts {
            write!(w, ",{c}")?;
        }
        writeln!(w)?;
    }
    let _ = sequence;
    w.flush()
}
