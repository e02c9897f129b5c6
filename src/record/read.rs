//! Reading a recording back: every message in file order, as records. A file
//! cut short (the console killed) is read up to its last complete chunk.

use super::{Record, topic};
use enumset::enum_set;
use std::path::Path;

#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    #[error("cannot read recording {path}: {reason}; check the path")]
    Io { path: String, reason: String },
    #[error("{path} is not an MCAP recording ({reason})")]
    NotMcap { path: String, reason: String },
}

/// What was read.
#[derive(Debug, Default)]
pub struct Recording {
    /// (log time, ns since the UNIX epoch; record), in file order.
    pub records: Vec<(u64, Record)>,
    /// Messages of a channel this version does not know, or that did not parse.
    pub skipped: u64,
    /// The file ended inside a chunk (the console did not close it).
    pub truncated: bool,
}

pub fn parse(topic: &str, data: &[u8]) -> Option<Record> {
    fn json<T: serde::de::DeserializeOwned>(d: &[u8]) -> Option<T> {
        serde_json::from_slice(d).ok()
    }
    Some(match topic {
        topic::SESSION => Record::Session(json(data)?),
        topic::SETPOINT => Record::Setpoint(json(data)?),
        topic::TELEMETRY => Record::Telemetry(json(data)?),
        topic::ACTION => Record::Action(json(data)?),
        topic::LOG => Record::Log(json(data)?),
        topic::LINK => Record::Link(json(data)?),
        topic::PLAN => Record::Plan(json(data)?),
        topic::RUN => Record::Run(json(data)?),
        _ => return None,
    })
}

/// Every message of the file at `path`, raw: its topic, log time and JSON,
/// in file order. Returns whether the file ended mid-chunk.
pub fn stream_raw(path: &Path, mut each: impl FnMut(&str, u64, &[u8])) -> Result<bool, ReadError> {
    let shown = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|e| ReadError::Io { path: shown.clone(), reason: e.to_string() })?;
    if !bytes.starts_with(b"\x89MCAP0\r\n") {
        return Err(ReadError::NotMcap { path: shown, reason: "no MCAP magic at its start".into() });
    }
    let options = enum_set!(mcap::read::Options::IgnoreEndMagic);
    let messages = mcap::MessageStream::new_with_options(&bytes, options)
        .map_err(|e| ReadError::NotMcap { path: shown.clone(), reason: e.to_string() })?;
    for message in messages {
        let Ok(message) = message else {
            // A half-written chunk or record: what came before it stands.
            return Ok(true);
        };
        each(message.channel.topic.as_str(), message.log_time, &message.data);
    }
    Ok(false)
}

/// Every record of the file at `path`, each handed to `each` as it is read;
/// `wanted` picks the topics worth parsing (parsing is most of the cost).
pub fn stream(
    path: &Path,
    mut wanted: impl FnMut(&str) -> bool,
    mut each: impl FnMut(u64, Record),
) -> Result<(u64, bool), ReadError> {
    let mut skipped = 0;
    let truncated = stream_raw(path, |topic, time, data| {
        // The view's messages are not records, nor skipped ones.
        if !wanted(topic) || crate::viewer::topic::is_view(topic) {
            return;
        }
        match parse(topic, data) {
            Some(record) => each(time, record),
            None => skipped += 1,
        }
    })?;
    Ok((skipped, truncated))
}

/// Every record of the file, in memory.
pub fn read(path: &Path) -> Result<Recording, ReadError> {
    let mut records = Vec::new();
    let (skipped, truncated) = stream(path, |_| true, |t, r| records.push((t, r)))?;
    Ok(Recording { records, skipped, truncated })
}
