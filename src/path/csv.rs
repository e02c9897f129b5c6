//! A plain waypoint list, one point a line: `x, y, z` or `x, y, z, ax, ay, az`
//! (mm, robot frame; the tool axis optional). A header line of names and `#`
//! comments are allowed. It becomes one cut stage for one arm.

use super::{ListOptions, Motion, Sequence, SequenceError, Stage, StageKind, Waypoint, unit};
use crate::math::Vec3;

pub(super) fn read(text: &str, source: &str, options: &ListOptions) -> Result<Sequence, SequenceError> {
    let mut problems = Vec::new();
    let mut waypoints = Vec::new();
    let mut first_line = None;
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        let content = raw.split('#').next().unwrap_or("").trim();
        if content.is_empty() {
            continue;
        }
        let fields: Vec<&str> = content.split(',').map(str::trim).collect();
        let numbers: Result<Vec<f64>, _> = fields.iter().map(|f| f.parse::<f64>()).collect();
        let Ok(numbers) = numbers else {
            // A header is allowed once, before the first point.
            if waypoints.is_empty() && first_line.is_none() && fields.iter().all(|f| f.chars().all(char::is_alphabetic))
            {
                first_line = Some(line);
                continue;
            }
            problems.push(format!("{source}:{line}: \"{content}\" is not x, y, z[, ax, ay, az] in numbers"));
            continue;
        };
        if !(numbers.len() == 3 || numbers.len() == 6) || !numbers.iter().all(|v| v.is_finite()) {
            problems.push(format!(
                "{source}:{line}: {} values; write x, y, z (mm) or x, y, z, ax, ay, az (with the tool axis)",
                numbers.len()
            ));
            continue;
        }
        let axis = if numbers.len() == 6 {
            let a = unit(Vec3::new(numbers[3], numbers[4], numbers[5]));
            if a.is_none() {
                problems.push(format!("{source}:{line}: the tool axis is zero; give a direction or leave it out"));
            }
            a
        } else {
            None
        };
        waypoints.push(Waypoint { position: Vec3::new(numbers[0], numbers[1], numbers[2]), axis, line });
    }
    if waypoints.is_empty() && problems.is_empty() {
        problems.push(format!("{source}: no waypoints; write one x, y, z per line"));
    }
    if !problems.is_empty() {
        return Err(SequenceError::Invalid { problems });
    }
    let line = waypoints[0].line;
    let stage = Stage {
        kind: StageKind::Motion {
            motion: Motion::Cut,
            arm: options.arm.clone(),
            feed: options.feed,
            waypoints,
            home: false,
        },
        line,
    };
    Ok(Sequence::list(source, vec![stage]))
}
