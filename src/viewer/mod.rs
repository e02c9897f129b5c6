//! The robot for people who watch rather than drive: a 3D scene, plots and the
//! operator's messages in Foxglove's well-known schemas, live over the
//! Foxglove SDK's WebSocket server and in the session's recording.
//!
//! - `sample`: what the stream's thread hands over, 30 times a second;
//! - `scene`: pure, the scene's messages built from samples;
//! - `live`: the viewer's thread, which builds them, serves them and records them.

pub mod live;
pub mod sample;
pub mod scene;

use foxglove::Encode;
use serde::Serialize;

/// The view's channels. Each arm's groups are under its name:
/// `/tendon/view/left/commanded`, `.../measured`, `.../clearance`.
pub mod topic {
    /// Every topic of the view starts so; `report` and `replay` skip them.
    pub const PREFIX: &str = "/tendon/view/";
    pub const FRAMES: &str = "/tendon/view/frames";
    pub const PLAN: &str = "/tendon/view/plan";
    pub const TRAIL: &str = "/tendon/view/trail";
    pub const TARGET: &str = "/tendon/view/target";
    pub const PLOT: &str = "/tendon/view/plot";
    pub const LOG: &str = "/tendon/view/log";

    pub fn arm(arm: &str, group: &str) -> String {
        format!("{PREFIX}{arm}/{group}")
    }

    /// A topic of the view's, which readers of the session pass over.
    pub fn is_view(topic: &str) -> bool {
        topic.starts_with(PREFIX)
    }
}

/// The schema a view channel's messages follow.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    FrameTransforms,
    SceneUpdate,
    Log,
    /// Ours, in JSON: `scene::ViewPlot`.
    Plot,
}

impl Kind {
    pub fn schema(self) -> Option<foxglove::Schema> {
        match self {
            Kind::FrameTransforms => foxglove::messages::FrameTransforms::get_schema(),
            Kind::SceneUpdate => foxglove::messages::SceneUpdate::get_schema(),
            Kind::Log => foxglove::messages::Log::get_schema(),
            Kind::Plot => {
                let schema = schemars::schema_for!(scene::ViewPlot);
                let data = serde_json::to_vec(&schema).ok()?;
                Some(foxglove::Schema::new("tendon.ViewPlot", "jsonschema", data))
            }
        }
    }

    pub fn encoding(self) -> &'static str {
        match self {
            Kind::Plot => "json",
            _ => "protobuf",
        }
    }
}

/// One message of the view, encoded: what the live server sends and the
/// recording keeps, the same bytes.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewMessage {
    pub topic: String,
    pub kind: Kind,
    /// ns since the UNIX epoch.
    pub time_ns: u64,
    pub data: Vec<u8>,
}

impl ViewMessage {
    fn encode(topic: String, kind: Kind, time_ns: u64, message: &impl Encode) -> ViewMessage {
        ViewMessage { topic, kind, time_ns, data: scene::encoded(message) }
    }

    fn json(topic: String, kind: Kind, time_ns: u64, value: &impl Serialize) -> ViewMessage {
        ViewMessage { topic, kind, time_ns, data: serde_json::to_vec(value).unwrap_or_default() }
    }
}
