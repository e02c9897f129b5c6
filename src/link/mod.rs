//! The actuation link: the wire protocol (`docs/protocol.md`), serial framing,
//! sequence checking and the statistics the console shows. Transports and the
//! mock pack build on these.

pub mod auth;
pub mod framing;
pub mod limits;
pub mod line;
pub mod protocol;
pub mod session;
pub mod stats;
pub mod transport;
