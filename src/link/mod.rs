//! The actuation link: the wire protocol (`docs/protocol.md`), serial framing,
//! sequence checking and the statistics the console shows. Transports and the
//! mock pack build on these.

pub mod framing;
pub mod protocol;
pub mod sequence;
pub mod stats;
pub mod transport;
