//! The part of a telemetry record the report reads, parsed without serde
//! where the record is as the recorder writes it: telemetry is nearly all of
//! a long recording, and serde's general parser was most of the report's time.
//! Anything the fast path is not sure of (whitespace, escapes, a nested value,
//! a number that is not a plain integer, a field twice or missing) goes to
//! serde, which decides, so the result is serde's either way.

#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
pub(super) struct TelemetryUsed {
    pub state: String,
    pub position: Vec<i32>,
    pub commanded: Vec<i32>,
    pub errors: Vec<u16>,
}

/// The fields the report reads, or None when the record does not parse.
pub(super) fn parse(data: &[u8]) -> Option<TelemetryUsed> {
    fast(data).or_else(|| serde_json::from_slice(data).ok())
}

/// A compact JSON object of numbers, strings without escapes and arrays of
/// numbers, as serde_json writes the record; None for anything else.
fn fast(data: &[u8]) -> Option<TelemetryUsed> {
    // What is not UTF-8 is not JSON: serde refuses it, whatever the scan skips.
    std::str::from_utf8(data).ok()?;
    let mut s = Scan { data, at: 0 };
    s.byte(b'{')?;
    let (mut state, mut position, mut commanded, mut errors) = (None, None, None, None);
    loop {
        let key = s.string()?;
        s.byte(b':')?;
        match key {
            b"state" => {
                if state.is_some() {
                    return None;
                }
                state = Some(std::str::from_utf8(s.string()?).ok()?.to_string());
            }
            b"position" => {
                if position.is_some() {
                    return None;
                }
                position = Some(s.integers()?);
            }
            b"commanded" => {
                if commanded.is_some() {
                    return None;
                }
                commanded = Some(s.integers()?);
            }
            b"errors" => {
                if errors.is_some() {
                    return None;
                }
                errors = Some(s.integers()?);
            }
            _ => s.skip_value()?,
        }
        match s.next()? {
            b',' => continue,
            b'}' if s.at == data.len() => break,
            _ => return None,
        }
    }
    Some(TelemetryUsed { state: state?, position: position?, commanded: commanded?, errors: errors? })
}

struct Scan<'a> {
    data: &'a [u8],
    at: usize,
}

impl<'a> Scan<'a> {
    fn next(&mut self) -> Option<u8> {
        let b = *self.data.get(self.at)?;
        self.at += 1;
        Some(b)
    }

    fn byte(&mut self, want: u8) -> Option<()> {
        (self.next()? == want).then_some(())
    }

    /// A string without escapes: its bytes.
    fn string(&mut self) -> Option<&'a [u8]> {
        self.byte(b'"')?;
        let from = self.at;
        let len = self.data[from..].iter().position(|&b| b == b'"' || b == b'\\' || b < 0x20)?;
        if self.data[from + len] != b'"' {
            return None;
        }
        self.at = from + len + 1;
        Some(&self.data[from..from + len])
    }

    /// A plain integer: `-`? digits, no leading zero but 0 itself.
    fn integer(&mut self) -> Option<i64> {
        let negative = self.data.get(self.at) == Some(&b'-');
        if negative {
            self.at += 1;
        }
        let from = self.at;
        let mut value: i64 = 0;
        while let Some(&b) = self.data.get(self.at).filter(|b| b.is_ascii_digit()) {
            value = value.checked_mul(10)?.checked_add(i64::from(b - b'0'))?;
            self.at += 1;
        }
        let digits = self.at - from;
        if digits == 0 || (digits > 1 && self.data[from] == b'0') {
            return None;
        }
        // A fraction or exponent: serde's to judge.
        if matches!(self.data.get(self.at), Some(b'.' | b'e' | b'E')) {
            return None;
        }
        Some(if negative { -value } else { value })
    }

    /// An array of integers, each within `T`.
    fn integers<T: TryFrom<i64>>(&mut self) -> Option<Vec<T>> {
        self.byte(b'[')?;
        let mut out = Vec::with_capacity(crate::link::protocol::MOTORS);
        if self.data.get(self.at) == Some(&b']') {
            self.at += 1;
            return Some(out);
        }
        loop {
            out.push(T::try_from(self.integer()?).ok()?);
            match self.next()? {
                b',' => continue,
                b']' => return Some(out),
                _ => return None,
            }
        }
    }

    /// Digits, at least one: how many.
    fn digits(&mut self) -> usize {
        let from = self.at;
        while self.data.get(self.at).is_some_and(u8::is_ascii_digit) {
            self.at += 1;
        }
        self.at - from
    }

    /// A JSON number, to its grammar: `-`? (0 | [1-9][0-9]*) (. digits)? ([eE] [+-]? digits)?
    fn number(&mut self) -> Option<()> {
        if self.data.get(self.at) == Some(&b'-') {
            self.at += 1;
        }
        let from = self.at;
        let whole = self.digits();
        if whole == 0 || (whole > 1 && self.data[from] == b'0') {
            return None;
        }
        if self.data.get(self.at) == Some(&b'.') {
            self.at += 1;
            (self.digits() > 0).then_some(())?;
        }
        if matches!(self.data.get(self.at), Some(b'e' | b'E')) {
            self.at += 1;
            if matches!(self.data.get(self.at), Some(b'+' | b'-')) {
                self.at += 1;
            }
            (self.digits() > 0).then_some(())?;
        }
        Some(())
    }

    /// A number, a string, or an array of numbers; anything else is None.
    fn skip_value(&mut self) -> Option<()> {
        match *self.data.get(self.at)? {
            b'"' => self.string().map(|_| ()),
            b'[' => {
                // Numbers only inside: no nesting, no strings.
                self.at += 1;
                if self.data.get(self.at) == Some(&b']') {
                    self.at += 1;
                    return Some(());
                }
                loop {
                    self.number()?;
                    match self.next()? {
                        b',' => continue,
                        b']' => return Some(()),
                        _ => return None,
                    }
                }
            }
            b'-' | b'0'..=b'9' => self.number(),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::protocol::{MOTORS, MotorReport, MotorState, PackState, Telemetry};
    use crate::record::Record;

    fn recorded(k: i32) -> Vec<u8> {
        let mut motors =
            [MotorReport { state: MotorState::Enabled, temperature_decidegrees: 265, ..Default::default() }; MOTORS];
        for (i, m) in motors.iter_mut().enumerate() {
            m.position = k * 37 - 5000 + i as i32;
            m.velocity = -k;
            m.current_ma = 310;
            m.errors = (k as u16) & 0x3;
        }
        let t = Telemetry {
            time_us: 7,
            last_setpoint: 3,
            state: PackState::Fault,
            flags: 0,
            spindle_rpm: 10,
            refused: 1,
            motors,
        };
        let Record::Telemetry(r) = Record::telemetry(9, &t, &[k; MOTORS]) else { unreachable!() };
        serde_json::to_vec(&r).expect("serialisable")
    }

    #[test]
    fn recorded_frames_parse_fast_and_as_serde_parses_them() {
        for k in [-3, 0, 1, 250, 99_999] {
            let data = recorded(k);
            let serde: TelemetryUsed = serde_json::from_slice(&data).expect("serde");
            assert_eq!(fast(&data), Some(serde));
        }
    }

    #[test]
    fn what_the_fast_path_is_not_sure_of_is_serdes_to_judge() {
        let frame = String::from_utf8(recorded(4)).expect("utf-8");
        let cases = [
            frame.replace(",\"position\"", ", \"position\""),
            frame.replace("\"position\":[", "\"position\":[1.0,"),
            frame.replace("\"position\":[", "\"position\":[1e3,"),
            frame.replace("\"position\":[", "\"position\":[99999999999,"),
            frame.replace("\"errors\":[", "\"errors\":[-1,"),
            frame.replace("\"state\":\"Fault\"", "\"state\":\"Fa\\u0075lt\""),
            frame.replace("\"commanded\"", "\"commanded\":[1],\"commanded\""),
            frame.replace("\"errors\"", "\"other\""),
            frame.replace("\"refused\":1", "\"refused\":{\"a\":1}"),
            frame.clone() + " ",
        ];
        for case in cases {
            let serde = serde_json::from_slice::<TelemetryUsed>(case.as_bytes()).ok();
            assert!(fast(case.as_bytes()).is_none(), "the fast path took {case}");
            assert_eq!(parse(case.as_bytes()), serde, "{case}");
        }
    }

    proptest::proptest! {
        /// Whatever the bytes (a frame with any byte changed, or noise), the
        /// fast path never panics, and what it takes serde takes the same.
        #[test]
        fn the_fast_path_agrees_with_serde_on_any_bytes(
            k in -100_000i32..100_000,
            at in 0usize..2000,
            byte in proptest::prelude::any::<u8>(),
            noise in proptest::collection::vec(proptest::prelude::any::<u8>(), 0..64),
        ) {
            let mut data = recorded(k);
            let at = at % data.len();
            data[at] = byte;
            for case in [data, noise] {
                if let Some(fast) = fast(&case) {
                    proptest::prop_assert_eq!(Some(fast), serde_json::from_slice::<TelemetryUsed>(&case).ok());
                }
            }
        }
    }
}
