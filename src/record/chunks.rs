//! A recording chunk by chunk, read from the file as it is needed rather than
//! all at once: the file's top-level records are walked by their lengths, each
//! chunk noted with its place and time span, and any one chunk read back later
//! by its place. Ours is a chunked MCAP file (the recorder closes a chunk every
//! second), so a chunk is about a second of the session.
//!
//! A file cut short (the console killed) ends the walk at its last complete
//! record; a damaged chunk (bad compression, a bad record inside) is skipped
//! and counted, since its length still says where the next one starts.

use super::read::ReadError;
use std::collections::BTreeMap;
use std::io::{Read, Seek, SeekFrom};
use std::path::Path;

const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";
/// A chunk's uncompressed size beyond this is not one our recorder wrote
/// (it closes chunks of well under a megabyte): the header is damaged.
const MAX_CHUNK: u64 = 256 << 20;

/// Where one chunk is and what span of log time it holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ChunkSpan {
    /// Offset of the chunk record's body in the file.
    pub offset: u64,
    pub len: u64,
    /// Log times, ns since the UNIX epoch, of its first and last message.
    pub start: u64,
    pub end: u64,
}

/// One message of a chunk: its channel, log time and JSON.
pub type RawMessage = (u16, u64, Vec<u8>);

/// What happens at each top-level record of the walk.
pub enum Step<'a> {
    /// A chunk and its messages; the channels it declares are in `channels`.
    Chunk(ChunkSpan, &'a [RawMessage]),
    /// A chunk that cannot be read, and why.
    Damaged { offset: u64, reason: String },
}

/// How a walk ended.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Ending {
    /// The file ended inside a record (the console did not close it): the
    /// offset of that record.
    pub cut_at: Option<u64>,
    /// Chunks skipped as damaged.
    pub damaged: u64,
}

/// An open recording: the file and the channels seen so far, by id.
#[derive(Debug)]
pub struct ChunkFile {
    file: std::fs::File,
    pub path: String,
    pub size: u64,
    pub channels: BTreeMap<u16, String>,
}

impl ChunkFile {
    /// Open `path` and check that it is an MCAP file.
    pub fn open(path: &Path) -> Result<ChunkFile, ReadError> {
        let shown = path.display().to_string();
        let io = |e: std::io::Error| ReadError::Io { path: shown.clone(), reason: e.to_string() };
        let mut file = std::fs::File::open(path).map_err(io)?;
        let size = file.metadata().map_err(io)?.len();
        let mut magic = [0u8; 8];
        if file.read_exact(&mut magic).is_err() || &magic != MAGIC {
            return Err(ReadError::NotMcap { path: shown, reason: "no MCAP magic at its start".into() });
        }
        Ok(ChunkFile { file, path: shown, size, channels: BTreeMap::new() })
    }

    fn io(&self, e: &std::io::Error) -> ReadError {
        ReadError::Io { path: self.path.clone(), reason: e.to_string() }
    }

    fn too_long(&self, len: u64) -> ReadError {
        ReadError::NotMcap { path: self.path.clone(), reason: format!("a record claims {len} bytes") }
    }

    /// Walk every top-level record from the start, handing each chunk (with
    /// its messages, decompressed) to `each`; `each` returns false to stop.
    pub fn walk(&mut self, mut each: impl FnMut(Step, &ChunkFile) -> bool) -> Result<Ending, ReadError> {
        let mut ending = Ending::default();
        let mut at = MAGIC.len() as u64;
        self.file.seek(SeekFrom::Start(at)).map_err(|e| self.io(&e))?;
        let mut reader = std::io::BufReader::with_capacity(1 << 20, self.file.try_clone().map_err(|e| self.io(&e))?);
        let mut messages = Vec::new();
        loop {
            let mut head = [0u8; 9];
            match read_full(&mut reader, &mut head) {
                Ok(0) => return Ok(ending),
                Ok(9) => {}
                Ok(_) => {
                    ending.cut_at = Some(at);
                    return Ok(ending);
                }
                Err(e) => return Err(self.io(&e)),
            }
            let opcode = head[0];
            let len = u64::from_le_bytes(head[1..].try_into().unwrap_or_default());
            let body_at = at + 9;
            if len > self.size.saturating_sub(body_at) {
                // Its length runs past the end: the file was cut inside it.
                ending.cut_at = Some(at);
                return Ok(ending);
            }
            at = body_at + len;
            match opcode {
                mcap::records::op::CHUNK => {
                    let mut body = vec![0u8; usize::try_from(len).map_err(|_| self.too_long(len))?];
                    reader.read_exact(&mut body).map_err(|e| self.io(&e))?;
                    messages.clear();
                    let go_on = match self.messages(&body, &mut messages) {
                        Ok((start, end)) => {
                            let span = ChunkSpan { offset: body_at, len, start, end };
                            each(Step::Chunk(span, &messages), self)
                        }
                        Err(reason) => {
                            ending.damaged += 1;
                            each(Step::Damaged { offset: body_at, reason }, self)
                        }
                    };
                    if !go_on {
                        return Ok(ending);
                    }
                }
                mcap::records::op::FOOTER | mcap::records::op::DATA_END => return Ok(ending),
                mcap::records::op::CHANNEL => {
                    // A writer without chunks declares its channels at the top.
                    let mut body = vec![0u8; usize::try_from(len).map_err(|_| self.too_long(len))?];
                    reader.read_exact(&mut body).map_err(|e| self.io(&e))?;
                    if let Ok(mcap::records::Record::Channel(c)) = mcap::parse_record(opcode, &body) {
                        self.channels.insert(c.id, c.topic);
                    }
                }
                _ => {
                    // Indexes and the summary: the walk makes its own.
                    let skip = i64::try_from(len).map_err(|_| self.too_long(len))?;
                    reader.seek_relative(skip).map_err(|e| self.io(&e))?;
                }
            }
        }
    }

    /// The messages of the chunk at `span`, read from the file now.
    pub fn chunk(&mut self, span: &ChunkSpan) -> Result<Vec<RawMessage>, ReadError> {
        let len = usize::try_from(span.len.min(self.size)).map_err(|_| self.too_long(span.len))?;
        let mut body = vec![0u8; len];
        self.file.seek(SeekFrom::Start(span.offset)).map_err(|e| self.io(&e))?;
        self.file.read_exact(&mut body).map_err(|e| self.io(&e))?;
        let mut messages = Vec::new();
        self.messages(&body, &mut messages).map_err(|reason| ReadError::NotMcap {
            path: self.path.clone(),
            reason: format!("its chunk at byte {} cannot be read: {reason}", span.offset),
        })?;
        Ok(messages)
    }

    /// Decompress a chunk record's body into its messages, noting the
    /// channels it declares; its messages' first and last log times.
    fn messages(&mut self, body: &[u8], out: &mut Vec<RawMessage>) -> Result<(u64, u64), String> {
        let record = mcap::parse_record(mcap::records::op::CHUNK, body).map_err(|e| e.to_string())?;
        let mcap::records::Record::Chunk { header, data } = record else {
            return Err("not a chunk".into());
        };
        if header.uncompressed_size > MAX_CHUNK {
            return Err(format!("it claims {} bytes uncompressed", header.uncompressed_size));
        }
        let (start, end) = (header.message_start_time, header.message_end_time);
        let reader = mcap::read::ChunkReader::new(header, &data).map_err(|e| e.to_string())?;
        for record in reader {
            match record.map_err(|e| e.to_string())? {
                mcap::records::Record::Channel(c) => {
                    self.channels.insert(c.id, c.topic);
                }
                mcap::records::Record::Message { header, data } => {
                    out.push((header.channel_id, header.log_time, data.into_owned()));
                }
                _ => {}
            }
        }
        Ok((start, end))
    }
}

/// Read as much of `buf` as the reader has: the count read (short only at the end).
fn read_full(reader: &mut impl Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut read = 0;
    while read < buf.len() {
        match reader.read(&mut buf[read..]) {
            Ok(0) => break,
            Ok(n) => read += n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(read)
}

/// One chunk's messages, decompressed, for `map_chunks`: walked in place, so a
/// message of a channel the caller does not want is never copied.
pub struct Decoded<'a> {
    records: &'a [u8],
    channels: &'a BTreeMap<u16, String>,
}

impl<'a> Decoded<'a> {
    /// Each message in chunk order: its topic (`""` for a channel not
    /// declared), log time and bytes.
    pub fn messages(&self) -> impl Iterator<Item = (&'a str, u64, &'a [u8])> + '_ {
        let channels = self.channels;
        records_of(self.records).filter_map(move |(op, body)| {
            if op != mcap::records::op::MESSAGE || body.len() < MESSAGE_HEADER {
                return None;
            }
            let channel = u16::from_le_bytes([body[0], body[1]]);
            let log_time = u64::from_le_bytes(body[6..14].try_into().unwrap_or_default());
            let topic = channels.get(&channel).map_or("", String::as_str);
            Some((topic, log_time, &body[MESSAGE_HEADER..]))
        })
    }
}

/// A message record's header: channel (2), sequence (4), log and publish time (8 each).
const MESSAGE_HEADER: usize = 22;

/// The records of a chunk's (decompressed) data: (opcode, body). Stops at a
/// record that runs past the end (`check` tells that apart beforehand).
fn records_of(mut data: &[u8]) -> impl Iterator<Item = (u8, &[u8])> {
    std::iter::from_fn(move || {
        let op = *data.first()?;
        let len = usize::try_from(u64::from_le_bytes(data.get(1..9)?.try_into().ok()?)).ok()?;
        let body = data.get(9..9usize.checked_add(len)?)?;
        data = &data[9 + len..];
        Some((op, body))
    })
}

/// Where a file's chunks are: from its summary's chunk index when it has one
/// (a file the console closed), else by walking its top-level records (a file
/// cut short), whose channels are then only known chunk by chunk.
struct Layout {
    /// (offset of the chunk record, its whole length), in file order.
    chunks: Vec<(u64, u64)>,
    /// Every channel, when the summary lists them.
    channels: Option<BTreeMap<u16, String>>,
    /// The file ends inside a record.
    cut: bool,
}

/// The summary of a closed file: its chunk index and channels, or None when
/// it has none (or none that reads).
/// The chunks of a closed file from its summary's chunk index, leaving out
/// those whose channels are all `passed_over` (the recorder writes the view's
/// messages in chunks of their own, so that readers of the rest skip them).
fn summary(file: &std::fs::File, size: u64, passed_over: &impl Fn(&str) -> bool) -> Option<Layout> {
    use std::os::unix::fs::FileExt;
    // The file ends with the footer record (opcode, length, 20 bytes) and the magic.
    let footer_at = size.checked_sub(8 + 9 + 20)?;
    let mut tail = [0u8; 37];
    file.read_exact_at(&mut tail, footer_at).ok()?;
    if &tail[29..] != MAGIC || tail[0] != mcap::records::op::FOOTER {
        return None;
    }
    let summary_start = u64::from_le_bytes(tail[9..17].try_into().ok()?);
    if summary_start == 0 || summary_start >= footer_at {
        return None;
    }
    let mut bytes = vec![0u8; usize::try_from(footer_at - summary_start).ok()?];
    file.read_exact_at(&mut bytes, summary_start).ok()?;
    let mut chunks = Vec::new();
    let mut channels = BTreeMap::new();
    for (op, body) in records_of(&bytes) {
        match mcap::parse_record(op, body).ok()? {
            mcap::records::Record::ChunkIndex(c) => {
                let ids: Vec<u16> = c.message_index_offsets.keys().copied().collect();
                chunks.push((c.chunk_start_offset, c.chunk_length, ids));
            }
            mcap::records::Record::Channel(c) => {
                channels.insert(c.id, c.topic);
            }
            _ => {}
        }
    }
    if chunks.is_empty() {
        // A closed file without a chunk index: walk it.
        return None;
    }
    let mut chunks: Vec<(u64, u64)> = chunks
        .into_iter()
        .filter(|(_, _, ids)| {
            ids.is_empty() || ids.iter().any(|id| channels.get(id).is_none_or(|topic| !passed_over(topic)))
        })
        .map(|(offset, len, _)| (offset, len))
        .collect();
    chunks.sort_unstable();
    Some(Layout { chunks, channels: Some(channels), cut: false })
}

/// The chunks of a file by its top-level records' lengths, seeking past each.
fn walk_layout(file: &std::fs::File, size: u64, path: &str) -> Result<Layout, ReadError> {
    use std::os::unix::fs::FileExt;
    let mut layout = Layout { chunks: Vec::new(), channels: None, cut: false };
    let mut top_channels = BTreeMap::new();
    let mut at = MAGIC.len() as u64;
    loop {
        let mut head = [0u8; 9];
        if at == size {
            break;
        }
        if at + 9 > size {
            layout.cut = true;
            break;
        }
        file.read_exact_at(&mut head, at).map_err(|e| ReadError::Io { path: path.into(), reason: e.to_string() })?;
        let len = u64::from_le_bytes(head[1..].try_into().unwrap_or_default());
        if len > size - at - 9 {
            layout.cut = true;
            break;
        }
        match head[0] {
            mcap::records::op::CHUNK => layout.chunks.push((at, 9 + len)),
            mcap::records::op::CHANNEL => {
                // A writer without chunks declares its channels at the top.
                let mut body = vec![0u8; usize::try_from(len).unwrap_or(0)];
                if file.read_exact_at(&mut body, at + 9).is_ok()
                    && let Ok(mcap::records::Record::Channel(c)) = mcap::parse_record(head[0], &body)
                {
                    top_channels.insert(c.id, c.topic);
                }
            }
            mcap::records::op::FOOTER | mcap::records::op::DATA_END => break,
            _ => {}
        }
        at += 9 + len;
    }
    if !top_channels.is_empty() {
        layout.channels = Some(top_channels);
    }
    Ok(layout)
}

/// Read the chunk record at `offset` (`len` bytes, header included) and
/// decompress its records into `out`; `Err` says why it cannot be read.
fn decompress(
    file: &std::fs::File,
    (offset, len): (u64, u64),
    raw: &mut Vec<u8>,
    out: &mut Vec<u8>,
    zstd: &mut Option<zstd::bulk::Decompressor<'static>>,
) -> Result<(), String> {
    use std::os::unix::fs::FileExt;
    let body_len = usize::try_from(len.saturating_sub(9)).map_err(|e| e.to_string())?;
    raw.resize(body_len, 0);
    file.read_exact_at(raw, offset + 9).map_err(|e| e.to_string())?;
    let mcap::records::Record::Chunk { header, data } =
        mcap::parse_record(mcap::records::op::CHUNK, raw).map_err(|e| e.to_string())?
    else {
        return Err("not a chunk".into());
    };
    if header.uncompressed_size > MAX_CHUNK {
        return Err(format!("it claims {} bytes uncompressed", header.uncompressed_size));
    }
    out.clear();
    match header.compression.as_str() {
        "" => out.extend_from_slice(&data),
        "zstd" => {
            let z = match zstd {
                Some(z) => z,
                None => zstd.insert(zstd::bulk::Decompressor::new().map_err(|e| e.to_string())?),
            };
            out.reserve(header.uncompressed_size as usize);
            z.decompress_to_buffer(&data[..], out).map_err(|e| format!("zstd: {e}"))?;
        }
        other => return Err(format!("its compression {other:?} is not one this build reads")),
    }
    if out.len() as u64 != header.uncompressed_size {
        return Err(format!("{} bytes uncompressed, not the {} it claims", out.len(), header.uncompressed_size));
    }
    // Every record must end inside the chunk.
    let mut rest: &[u8] = out;
    while !rest.is_empty() {
        let len = rest.get(1..9).and_then(|l| usize::try_from(u64::from_le_bytes(l.try_into().ok()?)).ok());
        match len.and_then(|l| l.checked_add(9)).filter(|&l| l <= rest.len()) {
            Some(l) => rest = &rest[l..],
            None => return Err("a record runs past its chunk's end".into()),
        }
    }
    Ok(())
}

/// Every chunk of the file at `path`, decompressed and handed to `map` on
/// `workers` threads (a closed file's chunks are found in its summary, so
/// they can be read in any order), and `map`'s results to `fold` on this
/// thread in file order. Reading stops at a chunk that cannot be read, as at
/// the end of a file cut short: returns whether either happened.
///
/// A file cut short has no summary: its channels are declared inside its
/// chunks, before their first message, so it is read on one thread, in order.
pub fn map_chunks<T: Send>(
    path: &Path,
    workers: usize,
    passed_over: impl Fn(&str) -> bool,
    map: impl Fn(&Decoded) -> T + Sync,
    mut fold: impl FnMut(T),
) -> Result<bool, ReadError> {
    let shown = path.display().to_string();
    let io = |e: std::io::Error| ReadError::Io { path: shown.clone(), reason: e.to_string() };
    let file = std::fs::File::open(path).map_err(io)?;
    let size = file.metadata().map_err(io)?.len();
    let mut magic = [0u8; 8];
    if std::os::unix::fs::FileExt::read_exact_at(&file, &mut magic, 0).is_err() || &magic != MAGIC {
        return Err(ReadError::NotMcap { path: shown, reason: "no MCAP magic at its start".into() });
    }
    let layout = match summary(&file, size, &passed_over) {
        Some(layout) => layout,
        None => walk_layout(&file, size, &shown)?,
    };
    let known = layout.channels.is_some();
    let workers = if known { workers.clamp(1, layout.chunks.len().max(1)) } else { 1 };
    let chunks = &layout.chunks;
    let (file, map) = (&file, &map);
    let mut damaged = false;
    std::thread::scope(|scope| {
        let mut results = Vec::new();
        for w in 0..workers {
            // Two chunks ahead at most per worker: memory stays a few MB.
            let (tx, rx) = std::sync::mpsc::sync_channel::<Option<T>>(2);
            results.push(rx);
            let mut channels = layout.channels.clone().unwrap_or_default();
            scope.spawn(move || {
                let (mut raw, mut out, mut zstd) = (Vec::new(), Vec::new(), None);
                for &chunk in chunks.iter().skip(w).step_by(workers) {
                    let result = decompress(file, chunk, &mut raw, &mut out, &mut zstd).ok().map(|()| {
                        for (op, body) in records_of(&out) {
                            if op == mcap::records::op::CHANNEL
                                && let Ok(mcap::records::Record::Channel(c)) = mcap::parse_record(op, body)
                            {
                                channels.insert(c.id, c.topic);
                            }
                        }
                        map(&Decoded { records: &out, channels: &channels })
                    });
                    let stop = result.is_none();
                    if tx.send(result).is_err() || stop {
                        return;
                    }
                }
            });
        }
        for i in 0..chunks.len() {
            match results[i % workers].recv() {
                Ok(Some(result)) => fold(result),
                _ => {
                    damaged = true;
                    break;
                }
            }
        }
        // Dropping the receivers ends workers still reading.
        drop(results);
    });
    Ok(layout.cut || damaged)
}
