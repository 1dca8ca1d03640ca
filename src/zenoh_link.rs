//! The zenoh transport from the command line's endpoints.

use proto::message::Peer;
use proto::zenoh::ZenohOptions;
use proto::{RunId, Sizing, Transport};

use crate::options::LinkArgs;

/// Opens a zenoh endpoint with the arguments' listen / connect endpoints.
pub fn connect(args: &LinkArgs, run: &RunId, peer: Peer, sizing: Sizing) -> Result<Box<dyn Transport>, String> {
    for endpoint in args.listen.iter().filter(|endpoint| !is_loopback(endpoint)) {
        tracing::warn!(
            "listening on {endpoint} without authentication or encryption: anyone who can reach it can read the run, \
             drive its robots and stop it (unsecured zenoh is for loopback experiments)"
        );
    }
    let options = ZenohOptions {
        listen: args.listen.clone(),
        connect: args.connect.clone(),
        multicast_scouting: args.multicast_scouting,
    };
    proto::zenoh::connect(run, peer, sizing, &options)
        .map(|endpoint| Box::new(endpoint) as Box<dyn Transport>)
        .map_err(|error| error.to_string())
}

/// Whether a zenoh endpoint (`tcp/127.0.0.1:7447`, `udp/[::1]:7447`, `tcp/localhost:7447`)
/// listens on the loopback interface only.
pub fn is_loopback(endpoint: &str) -> bool {
    let address = endpoint.split_once('/').map_or(endpoint, |(_, rest)| rest);
    let address = address.split('#').next().unwrap_or(address);
    let host = match address.rsplit_once(':') {
        Some((host, _port)) => host,
        None => address,
    };
    let host = host.trim_start_matches('[').trim_end_matches(']');
    host == "localhost" || host.parse::<std::net::IpAddr>().is_ok_and(|ip| ip.is_loopback())
}

#[cfg(test)]
mod tests {
    use super::is_loopback;

    #[test]
    fn loopback_endpoints_are_told_from_the_others() {
        for endpoint in ["tcp/127.0.0.1:7447", "udp/127.0.0.2:1", "tcp/[::1]:7447", "tcp/localhost:7447"] {
            assert!(is_loopback(endpoint), "{endpoint}");
        }
        for endpoint in ["tcp/0.0.0.0:7447", "tcp/192.168.1.10:7447", "tcp/[::]:7447", "tcp/example.org:7447"] {
            assert!(!is_loopback(endpoint), "{endpoint}");
        }
    }
}
