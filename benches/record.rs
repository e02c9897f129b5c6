//! Recording and reporting: the CPU the recorder takes at 1 kHz setpoints plus
//! 1 kHz telemetry (the same 1 kHz loop with and without it, ten seconds each,
//! from /proc), and `report` on a one-hour recording at those rates
//! (`TENDON_BENCH_MINUTES` to change its length). Prints its figures.
//!
//! The hour also carries a scene channel as the console records it for
//! Foxglove: `/tendon/view/left/commanded`, 20 KB of protobuf-like bytes
//! (random f32 values: little of them compresses) 30 times a second for the
//! whole hour, as if both arms never stopped moving (the recorder's worst
//! case is 2.2 GB an hour: `viewer` bench). It is written with the MCAP writer
//! the recorder uses, with the recorder's options and layout: each second the
//! chunk of the rest is closed and that second's scenes go into a chunk of
//! their own.

mod common;
use common::{records, session};
use std::collections::BTreeMap;
use std::time::{Duration, Instant};
use tendon::record::report::report;
use tendon::record::{QUEUE, Record, Recorder};

/// A record's JSON, as the recorder writes it.
fn json(record: &Record) -> Vec<u8> {
    match record {
        Record::Setpoint(r) => serde_json::to_vec(r),
        Record::Telemetry(r) => serde_json::to_vec(r),
        Record::Session(r) => serde_json::to_vec(r),
        _ => Ok(Vec::new()),
    }
    .expect("serialisable")
}

/// Bytes of one scene message.
const SCENE_BYTES: usize = 20_000;

/// A scene message's bytes: f32 values from a xorshift generator.
fn scene(state: &mut u64, out: &mut Vec<u8>) {
    out.clear();
    while out.len() < SCENE_BYTES {
        *state ^= *state << 13;
        *state ^= *state >> 7;
        *state ^= *state << 17;
        let v = (*state >> 40) as f32 / (1u64 << 24) as f32 * 600.0 - 300.0;
        out.extend_from_slice(&v.to_le_bytes());
    }
}

/// `minutes` of 1 kHz setpoints and telemetry and 30 Hz scenes in `path`.
fn write_hour(path: &std::path::Path, minutes: u64) -> u64 {
    let file = std::io::BufWriter::new(std::fs::File::create(path).expect("a file"));
    let mut w = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .profile("")
        .create(file)
        .expect("a writer");
    let schema = w.add_schema("tendon", "jsonschema", b"{}").expect("a schema");
    let scene_schema = w.add_schema("foxglove.SceneUpdate", "protobuf", b"").expect("a schema");
    let none = BTreeMap::new();
    let session_ch = w.add_channel(schema, "/tendon/session", "json", &none).expect("a channel");
    let setpoint_ch = w.add_channel(schema, "/tendon/setpoint", "json", &none).expect("a channel");
    let telemetry_ch = w.add_channel(schema, "/tendon/telemetry", "json", &none).expect("a channel");
    let scene_ch = w.add_channel(scene_schema, "/tendon/view/left/commanded", "protobuf", &none).expect("a channel");
    let t0 = 1_700_000_000_000_000_000u64;
    let mut sequence = 0u32;
    let mut put = |w: &mut mcap::Writer<_>, channel_id: u16, log_time: u64, data: &[u8]| {
        sequence += 1;
        let header = mcap::records::MessageHeader { channel_id, sequence, log_time, publish_time: log_time };
        w.write_to_known_channel(&header, data).expect("written");
    };
    put(&mut w, session_ch, t0, &json(&Record::Session(session())));
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut scenes: Vec<(u64, Vec<u8>)> = Vec::new();
    let total = minutes * 60 * 1000;
    for k in 0..total {
        let (s, t) = records(k);
        let at = t0 + k * 1_000_000;
        put(&mut w, setpoint_ch, at, &json(&s));
        put(&mut w, telemetry_ch, at, &json(&t));
        // 30 Hz: whenever k ms passes a multiple of 1/30 s.
        if (k * 30) / 1000 != ((k + 1) * 30) / 1000 {
            let mut bytes = Vec::new();
            scene(&mut state, &mut bytes);
            scenes.push((at, bytes));
        }
        // As the recorder does: each second the chunk of the rest is closed,
        // then the second's scenes go into a chunk of their own.
        if k % 1000 == 999 {
            w.flush().expect("flushed");
            for (at, bytes) in scenes.drain(..) {
                put(&mut w, scene_ch, at, &bytes);
            }
            w.flush().expect("flushed");
        }
    }
    w.finish().expect("closed");
    total
}

fn cpu_seconds() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let rest = stat.rsplit_once(')').map_or("", |(_, r)| r);
    let f: Vec<&str> = rest.split_whitespace().collect();
    let field = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    // utime and stime, in clock ticks of 1/100 s.
    (field(11) + field(12)) / 100.0
}

/// CPU of ten seconds of a 1 kHz loop that makes both records, recording them or not.
fn loop_cpu(recorder: Option<&Recorder>) -> f64 {
    let seconds = 10.0;
    let before = cpu_seconds();
    let start = Instant::now();
    let mut k = 0u64;
    while start.elapsed().as_secs_f64() < seconds {
        let (s, t) = records(k);
        if let Some(r) = recorder {
            r.record(s);
            r.record(t);
        }
        k += 1;
        let next = start + Duration::from_millis(k);
        if let Some(wait) = next.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
    }
    100.0 * (cpu_seconds() - before) / start.elapsed().as_secs_f64()
}

fn main() {
    let dir = std::env::temp_dir();
    let file = dir.join("tendon-bench-cpu.mcap");
    let bare = loop_cpu(None);
    // A recording is never overwritten: clear what an interrupted run left.
    let _ = std::fs::remove_file(&file);
    let recorder = Recorder::start(&file, session(), QUEUE).expect("a recording");
    let recording = loop_cpu(Some(&recorder));
    recorder.finish();
    let view = recorder.view();
    println!(
        "recording 1 kHz setpoints + 1 kHz telemetry: {:.1}% of one core ({:.1}% with the loop that makes them, {:.1}% without); {} written, {} dropped",
        recording - bare,
        recording,
        bare,
        view.written,
        view.dropped
    );
    let _ = std::fs::remove_file(&file);

    let minutes: u64 = std::env::var("TENDON_BENCH_MINUTES").ok().and_then(|m| m.parse().ok()).unwrap_or(60);
    let long = dir.join("tendon-bench-hour.mcap");
    let _ = std::fs::remove_file(&long);
    let made = Instant::now();
    let total = write_hour(&long, minutes);
    let size = std::fs::metadata(&long).map_or(0, |m| m.len());
    println!(
        "wrote a {minutes}-minute recording ({} setpoints, as many telemetry frames, {} scenes of {} KB, {:.0} MB) in {:.1} s",
        total,
        total * 30 / 1000,
        SCENE_BYTES / 1000,
        size as f64 / 1e6,
        made.elapsed().as_secs_f64(),
    );
    // Once to bring the file into the page cache, then the median of three.
    let mut times = Vec::new();
    let mut r = report(&long).expect("a report");
    for _ in 0..3 {
        let timed = Instant::now();
        r = report(&long).expect("a report");
        times.push(timed.elapsed().as_secs_f64());
    }
    times.sort_by(f64::total_cmp);
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    println!(
        "report on the {minutes}-minute recording: {:.2} s (median of 3: {:.2}-{:.2} s; {} telemetry frames, {} setpoints; load average {})",
        times[1],
        times[0],
        times[2],
        r.telemetry,
        r.setpoints,
        load.split_whitespace().take(3).collect::<Vec<_>>().join(" ")
    );
    if std::env::var_os("TENDON_BENCH_KEEP").is_none() {
        let _ = std::fs::remove_file(&long);
    }
}
