//! The JSON schema of each channel, derived from the record types themselves,
//! so that the file's schemas cannot drift from what it holds.

use super::topic;
use super::{
    ActionRecord, LinkRecord, LogRecord, PlanRecord, RunRecord, SessionRecord, SetpointRecord, TelemetryRecord,
};
use std::collections::BTreeMap;

fn schema_of(topic: &str) -> (&'static str, schemars::Schema) {
    match topic {
        topic::SESSION => ("tendon.Session", schemars::schema_for!(SessionRecord)),
        topic::SETPOINT => ("tendon.Setpoint", schemars::schema_for!(SetpointRecord)),
        topic::TELEMETRY => ("tendon.Telemetry", schemars::schema_for!(TelemetryRecord)),
        topic::ACTION => ("tendon.Action", schemars::schema_for!(ActionRecord)),
        topic::LOG => ("tendon.Log", schemars::schema_for!(LogRecord)),
        topic::LINK => ("tendon.Link", schemars::schema_for!(LinkRecord)),
        topic::PLAN => ("tendon.Plan", schemars::schema_for!(PlanRecord)),
        _ => ("tendon.Run", schemars::schema_for!(RunRecord)),
    }
}

/// Add the schema and channel of `record`'s topic: ours are JSON messages with
/// JSON schemas; the view's are Foxglove's schemas as the SDK gives them.
pub(super) fn add_channel<W: std::io::Write + std::io::Seek>(
    writer: &mut mcap::Writer<W>,
    record: &super::Record,
) -> Result<u16, String> {
    let topic = record.topic();
    if let super::Record::View(m) = record {
        let schema = m.kind.schema().ok_or_else(|| format!("no schema for {topic}"))?;
        let schema_id = writer.add_schema(&schema.name, &schema.encoding, &schema.data).map_err(|e| e.to_string())?;
        return writer.add_channel(schema_id, topic, m.kind.encoding(), &BTreeMap::new()).map_err(|e| e.to_string());
    }
    let (name, schema) = schema_of(topic);
    let data = serde_json::to_vec(&schema).map_err(|e| e.to_string())?;
    let schema_id = writer.add_schema(name, "jsonschema", &data).map_err(|e| e.to_string())?;
    writer.add_channel(schema_id, topic, "json", &BTreeMap::new()).map_err(|e| e.to_string())
}
