//! The G-code a CAM tool writes for a 3-axis cut, the subset that means the
//! same on this robot: G0 (rapid: a move stage at the rapid feed) and G1 (feed:
//! a cut stage at F, mm/min) with X Y Z F, G17 (XY plane), G21 (mm), G90
//! (absolute), M3 S (spindle on), M5 (spindle off), N line numbers, and
//! comments in parentheses or after `;`. Anything else is refused with its line.

use super::{Act, ListOptions, Motion, Sequence, SequenceError, Stage, StageKind, Waypoint};
use crate::math::Vec3;

pub(super) fn read(text: &str, source: &str, options: &ListOptions) -> Result<Sequence, SequenceError> {
    let mut problems = Vec::new();
    let mut stages: Vec<Stage> = Vec::new();
    let mut position: [Option<f64>; 3] = [None; 3];
    let mut mode: Option<Motion> = None;
    let mut feed_mm_min: Option<f64> = None;
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        let Some(content) = strip_comments(raw) else {
            problems.push(format!("{source}:{line}: a comment opened with ( is not closed on its line"));
            continue;
        };
        let mut words = Vec::new();
        let mut bad = false;
        for word in content.split_whitespace().flat_map(split_words) {
            let mut chars = word.chars();
            let letter = chars.next().map(|c| c.to_ascii_uppercase());
            match (letter, chars.as_str().parse::<f64>()) {
                (Some(l), Ok(v)) if l.is_ascii_alphabetic() && v.is_finite() => words.push((l, v)),
                _ => {
                    problems.push(format!("{source}:{line}: \"{word}\" is not a G-code word (a letter and a number)"));
                    bad = true;
                }
            }
        }
        if bad || words.is_empty() {
            continue;
        }
        let mut moved = [None; 3];
        let mut spindle: Option<Act> = None;
        let mut rpm = None;
        for &(letter, value) in &words {
            match (letter, value) {
                ('G', 0.0) => mode = Some(Motion::Move),
                ('G', 1.0) => mode = Some(Motion::Cut),
                ('G', 17.0 | 21.0 | 90.0) => {}
                ('G', 2.0 | 3.0) => problems.push(format!(
                    "{source}:{line}: arcs (G2, G3) are not supported; have the CAM tool write lines (G1)"
                )),
                ('G', 20.0) => {
                    problems.push(format!("{source}:{line}: inches (G20) are not supported; write mm (G21)"))
                }
                ('G', 91.0) => problems.push(format!(
                    "{source}:{line}: relative moves (G91) are not supported; write absolute ones (G90)"
                )),
                ('X', v) => moved[0] = Some(v),
                ('Y', v) => moved[1] = Some(v),
                ('Z', v) => moved[2] = Some(v),
                ('F', v) if v > 0.0 => feed_mm_min = Some(v),
                ('F', v) => problems.push(format!("{source}:{line}: feed F{v} must be above 0 (mm/min)")),
                ('S', v) if v > 0.0 => rpm = Some(v),
                ('M', 3.0) => spindle = Some(Act::SpindleOn { rpm: 0.0 }),
                ('M', 5.0) => spindle = Some(Act::SpindleOff),
                ('N', _) => {}
                (l, v) => problems.push(format!(
                    "{source}:{line}: {l}{v} is not in the supported subset (G0 G1 G17 G21 G90 X Y Z F M3 S M5)"
                )),
            }
        }
        if let Some(act) = spindle {
            let act = match act {
                Act::SpindleOn { .. } => match rpm {
                    Some(rpm) => Act::SpindleOn { rpm },
                    None => {
                        problems.push(format!("{source}:{line}: M3 needs the spindle speed: S8000 (rpm)"));
                        continue;
                    }
                },
                other => other,
            };
            stages.push(Stage { kind: StageKind::Action(act), line });
        }
        if moved.iter().all(Option::is_none) {
            continue;
        }
        for (p, m) in position.iter_mut().zip(moved) {
            if m.is_some() {
                *p = m;
            }
        }
        let Some(motion) = mode else {
            problems.push(format!("{source}:{line}: a move before any G0 or G1; say which"));
            continue;
        };
        let [Some(x), Some(y), Some(z)] = position else {
            problems
                .push(format!("{source}:{line}: the first move needs X, Y and Z; later ones keep what is not given"));
            continue;
        };
        let feed = match motion {
            Motion::Cut => match feed_mm_min {
                Some(f) => f / 60.0,
                None => {
                    problems.push(format!("{source}:{line}: G1 needs a feed: F (mm/min)"));
                    continue;
                }
            },
            _ => options.rapid,
        };
        let waypoint = Waypoint { position: Vec3::new(x, y, z), axis: None, line };
        // Consecutive moves of one kind and feed make one stage.
        match stages.last_mut() {
            Some(Stage { kind: StageKind::Motion { motion: m, feed: f, waypoints, .. }, .. })
                if *m == motion && *f == feed =>
            {
                waypoints.push(waypoint)
            }
            _ => stages.push(Stage {
                kind: StageKind::Motion {
                    motion,
                    arm: options.arm.clone(),
                    feed,
                    waypoints: vec![waypoint],
                    home: false,
                },
                line,
            }),
        }
    }
    if stages.is_empty() && problems.is_empty() {
        problems.push(format!("{source}: no moves; a cut needs G0/G1 lines with X Y Z"));
    }
    if !problems.is_empty() {
        return Err(SequenceError::Invalid { problems });
    }
    Ok(Sequence::list(source, stages))
}

/// The line without its comments; `None` for a parenthesis left open.
fn strip_comments(line: &str) -> Option<String> {
    let line = line.split(';').next().unwrap_or("");
    let mut out = String::new();
    let mut depth = 0;
    for c in line.chars() {
        match c {
            '(' => depth += 1,
            ')' if depth > 0 => depth -= 1,
            _ if depth == 0 => out.push(c),
            _ => {}
        }
    }
    (depth == 0).then_some(out)
}

/// "G1X10Y5" is three words: split before every letter.
fn split_words(token: &str) -> Vec<String> {
    let mut words: Vec<String> = Vec::new();
    for c in token.chars() {
        if c.is_ascii_alphabetic() || words.is_empty() {
            words.push(String::new());
        }
        if let Some(w) = words.last_mut() {
            w.push(c);
        }
    }
    words
}
