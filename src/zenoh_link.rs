//! The zenoh transport from the command line's endpoints.

use proto::message::Peer;
use proto::{RunId, Sizing, Transport};

use crate::options::LinkArgs;

/// Opens a zenoh endpoint with the arguments' listen / connect endpoints.
pub fn connect(args: &LinkArgs, run: &RunId, peer: Peer, sizing: Sizing) -> Result<Box<dyn Transport>, String> {
    let _ = (args, run, peer, sizing);
    Err("the zenoh transport is not built yet".into())
}
