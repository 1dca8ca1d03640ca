//! The zenoh transport from the command line's endpoints.

use proto::message::Peer;
use proto::zenoh::{Endpoint, ZenohOptions};
use proto::{RunId, Sizing, Transport};

use crate::link::LinkError;
use crate::options::LinkArgs;

/// Opens a zenoh endpoint with the arguments' listen / connect endpoints.
pub fn connect(args: &LinkArgs, run: &RunId, peer: Peer, sizing: Sizing) -> Result<Box<dyn Transport>, LinkError> {
    endpoint(args, run, peer, sizing).map(|endpoint| Box::new(endpoint) as Box<dyn Transport>)
}

/// As [`connect`], the endpoint itself.
pub fn endpoint(args: &LinkArgs, run: &RunId, peer: Peer, sizing: Sizing) -> Result<Endpoint, LinkError> {
    let options = ZenohOptions {
        listen: args.listen.clone(),
        connect: args.connect.clone(),
        multicast_scouting: args.multicast_scouting,
        secure: args.secure.clone(),
    };
    proto::zenoh::connect(run, peer, sizing, &options).map_err(|source| LinkError::Connect { peer, source })
}
