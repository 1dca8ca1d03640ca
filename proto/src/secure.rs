//! Secured zenoh runs: who each role is, what it may do, and the zenoh configuration that says
//! so.
//!
//! A secured run's links are TLS with client authentication (mTLS): a session opens only with
//! a certificate signed by the run's certificate authority, and every process knows its peers
//! by the common name (CN) of theirs ([`common_name`]: `world`, `observer`, `launcher`,
//! `robot-K`). Every process enforces the same access-control list ([`access_control`]) on what
//! arrives from its peers, so a message is refused by zenoh itself, before our decoder sees
//! it, unless its sender's role may send it:
//!
//! | role      | may put                                          | may subscribe to                          |
//! |-----------|--------------------------------------------------|-------------------------------------------|
//! | world     | `setup/world`, `sense/*`, `frame/world`, `truth/world`, `control/world` | `state/*`, `command/*`, `ready/*` |
//! | robot K   | `state/K`, `command/K`, `ready/K`               | `setup/*`, `control/*`, `sense/K`, `frame/*` |
//! | observer  | nothing                                          | `setup/*`, `truth/*`, `control/*`         |
//! | launcher  | `control/launcher`                               | `truth/*`                                 |
//! | bridge A-B | what robots A..=B may put, and `batch/{state,command,ready}/A-B` | what they may, and `batch/sense/A-B` |
//!
//! (The world also puts `batch/sense/*` and subscribes to the robots' batches.) Bridges are
//! roles only if `swarm secure init --bridge A-B` named them: the run's directory then holds
//! [`BRIDGES`], from which every process adds them to its access list. A changed file cannot
//! give a certificate more than its name says: a bridge's rights follow from its common name
//! (`bridge-A-B`), which only the authority can sign.
//!
//! (keys under `orca-swarm/<any run>/`). Each may also declare its own liveliness token
//! (`alive/<peer>/<process>`) and barrier queryable (`sync/<peer>`), watch `alive/**` and query `sync/**`;
//! the world alone may answer `setup/world` queries, which every role but the launcher may ask.
//! Secured runs take the relay medium, so a robot hears the others' States only as the world
//! relays them in its Frames (which carry no robot's header, so no robot learns another's
//! process incarnation). Everything else is denied, for a session of any other name too.
//! And a message on a key must name that key's sender (`proto::codec::DecodeError::Impostor`):
//! robot 3 cannot speak for robot 5 on its own keys either.
//!
//! The rules are written out per robot (a robot's keys cannot be named by a pattern), so a
//! configuration file grows with the roster: about 0.5 KB per robot.

use std::io::Write;
use std::ops::RangeInclusive;
use std::path::{Path, PathBuf};

use rcgen::{
    BasicConstraints, CertificateParams, DistinguishedName, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair,
    KeyUsagePurpose,
};
use serde_json::{Value, json};

use crate::codec::MAX_ROBOTS;
use crate::message::Peer;
use crate::route::{KeyedBy, ROUTES, Senders};

/// The certificate authority's certificate in a secured run's directory.
pub const AUTHORITY_CERTIFICATE: &str = "ca.pem";

/// The certificate authority's private key: needed only to make more certificates; keep it
/// off the robots.
pub const AUTHORITY_KEY: &str = "ca-key.pem";

/// Why `init` made no secured run directory.
#[derive(Debug, thiserror::Error)]
pub enum InitError {
    /// The directory holds files already (keys are never overwritten silently).
    #[error("{0} is not empty: make the keys in a new directory")]
    NotEmpty(PathBuf),
    /// The directory is another user's, or others may write to it.
    #[error("{0} is another user's or writable by others: make the keys in a directory only you can write to")]
    Unsafe(PathBuf),
    /// The roster is empty or beyond the protocol's limit.
    #[error("--robots must be 1 to {MAX_ROBOTS}, not {0}")]
    Robots(u64),
    /// The validity is zero or beyond a century.
    #[error("--days must be 1 to 36500, not {0}")]
    Days(u32),
    /// A file could not be written.
    #[error("cannot write {path}: {source}")]
    Write { path: PathBuf, source: std::io::Error },
    /// The certificate library refused.
    #[error("cannot make the certificate of {role}: {source}")]
    Certificate { role: String, source: rcgen::Error },
    /// The bridges asked for do not fit the roster.
    #[error(transparent)]
    Roster(#[from] RosterError),
}

/// The file of a secured run's directory that names the robots of each bridge (`swarm secure
/// init --bridge A-B`): a JSON list of `[first, last]` pairs.
pub const BRIDGES: &str = "bridges.json";

/// Why a secured run's bridges cannot be.
#[derive(Debug, thiserror::Error)]
pub enum RosterError {
    /// A bridge's robots are not all in the roster.
    #[error("bridge {first}-{last}: robots 0 to {} only", .robots.saturating_sub(1))]
    Outside {
        /// Its first robot.
        first: u32,
        /// Its last robot.
        last: u32,
        /// Robots in the roster.
        robots: u32,
    },
    /// Two bridges speak for one robot.
    #[error("bridges {0} and {1} both speak for robot {2}")]
    Overlap(String, String, u32),
    /// The directory's bridges file is not what `swarm secure init` writes.
    #[error("{}: {message}", path.display())]
    File {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
}

/// Who the roles of a secured run are: robots `0..robots`, and the bridges that speak for
/// ranges of them (one host's robots each, over its shared memory).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Roster {
    robots: u32,
    bridges: Vec<RangeInclusive<u32>>,
}

impl Roster {
    /// Robots `0..robots` and `bridges` (in any order; within the roster, none sharing a
    /// robot).
    pub fn new(robots: u32, mut bridges: Vec<RangeInclusive<u32>>) -> Result<Self, RosterError> {
        bridges.sort_by_key(|range| *range.start());
        for range in &bridges {
            if range.start() > range.end() || *range.end() >= robots {
                return Err(RosterError::Outside {
                    first: *range.start(),
                    last: *range.end(),
                    robots,
                });
            }
        }
        if let Some(pair) = bridges.windows(2).find(|pair| pair[1].start() <= pair[0].end()) {
            let name = |range: &RangeInclusive<u32>| format!("{}-{}", range.start(), range.end());
            return Err(RosterError::Overlap(name(&pair[0]), name(&pair[1]), *pair[1].start()));
        }
        Ok(Self { robots, bridges })
    }

    /// The roster of a secured run's `directory` for a run of `robots`: its bridges file's
    /// bridges (none if it has no such file, as directories made before bridges). The keys
    /// may be of a larger roster than the run, as its robots' are: a bridge is checked against
    /// the protocol's limit here, not the run's size.
    pub fn of_directory(directory: &Path, robots: u32) -> Result<Self, RosterError> {
        let path = directory.join(BRIDGES);
        let bridges = match std::fs::read(&path) {
            Ok(bytes) => {
                let pairs: Vec<[u32; 2]> = serde_json::from_slice(&bytes).map_err(|error| RosterError::File {
                    path: path.clone(),
                    message: error.to_string(),
                })?;
                pairs.into_iter().map(|[first, last]| first..=last).collect()
            }
            Err(error) if error.kind() == std::io::ErrorKind::NotFound => Vec::new(),
            Err(error) => {
                return Err(RosterError::File {
                    path,
                    message: error.to_string(),
                });
            }
        };
        let bridges = Self::new(MAX_ROBOTS as u32, bridges)?.bridges;
        Ok(Self { robots, bridges })
    }

    /// Robots in the run.
    pub fn robots(&self) -> u32 {
        self.robots
    }

    /// The bridges' robots, in increasing order.
    pub fn bridges(&self) -> &[RangeInclusive<u32>] {
        &self.bridges
    }

    /// Every role: world, observer, launcher, the robots, the bridges.
    pub fn roles(&self) -> impl Iterator<Item = Peer> + '_ {
        roles(self.robots).chain(self.bridges.iter().map(|range| Peer::Bridge {
            first: *range.start(),
            last: *range.end(),
        }))
    }
}

/// Every role of a run of `robots` robots but its bridges.
pub fn roles(robots: u32) -> impl Iterator<Item = Peer> {
    [Peer::World, Peer::Observer, Peer::Launcher]
        .into_iter()
        .chain((0..robots).map(Peer::Robot))
}

/// Writes a secured run's keys and configurations into `directory` (made if missing, and
/// refused if not empty): a certificate authority (`ca.pem`, `ca-key.pem`) and, for each
/// role, its certificate (`ROLE.pem`), private key (`ROLE-key.pem`, readable by its owner
/// only) and zenoh configuration (`ROLE.json5`, naming the others by absolute path). The
/// certificates are valid from a day ago for `days` days. Returns the directory's absolute
/// path.
///
/// With `bridges`, also a role for the bridge of each range of robots (`bridge-A-B`), and the
/// file [`BRIDGES`] that every process of the run reads its access list's bridges from.
pub fn init(directory: &Path, robots: u64, bridges: &[RangeInclusive<u32>], days: u32) -> Result<PathBuf, InitError> {
    if robots == 0 || robots > MAX_ROBOTS as u64 {
        return Err(InitError::Robots(robots));
    }
    let roster = Roster::new(robots as u32, bridges.to_vec())?;
    if days == 0 || days > 36_500 {
        return Err(InitError::Days(days));
    }
    let write_error = |path: &Path| {
        let path = path.to_path_buf();
        move |source| InitError::Write { path, source }
    };
    let mut builder = std::fs::DirBuilder::new();
    builder.recursive(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::DirBuilderExt;
        // Only its owner may add or replace files (another user could swap in an authority).
        builder.mode(0o700);
    }
    builder.create(directory).map_err(write_error(directory))?;
    if std::fs::read_dir(directory)
        .map_err(write_error(directory))?
        .next()
        .is_some()
    {
        return Err(InitError::NotEmpty(directory.to_path_buf()));
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::{MetadataExt, PermissionsExt};
        let metadata = std::fs::metadata(directory).map_err(write_error(directory))?;
        // SAFETY: geteuid has no preconditions.
        let me = unsafe { libc::geteuid() };
        if metadata.uid() != me || metadata.permissions().mode() & 0o022 != 0 {
            return Err(InitError::Unsafe(directory.to_path_buf()));
        }
    }
    let directory = std::fs::canonicalize(directory).map_err(write_error(directory))?;
    let not_before = time::OffsetDateTime::now_utc() - time::Duration::days(1);
    let not_after = not_before + time::Duration::days(i64::from(days) + 1);
    let certificate_error = |role: &str| {
        let role = role.to_string();
        move |source| InitError::Certificate { role, source }
    };

    let authority_key = KeyPair::generate().map_err(certificate_error("the authority"))?;
    let mut authority = CertificateParams::default();
    authority.distinguished_name = distinguished_name("orca-swarm run authority");
    authority.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
    authority.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign];
    authority.not_before = not_before;
    authority.not_after = not_after;
    let authority_certificate = authority
        .self_signed(&authority_key)
        .map_err(certificate_error("the authority"))?;
    let authority_path = directory.join(AUTHORITY_CERTIFICATE);
    write_file(&authority_path, authority_certificate.pem().as_bytes(), false).map_err(write_error(&authority_path))?;
    let key_path = directory.join(AUTHORITY_KEY);
    write_file(&key_path, authority_key.serialize_pem().as_bytes(), true).map_err(write_error(&key_path))?;
    let issuer = Issuer::new(authority, authority_key);

    let bridges_path = directory.join(BRIDGES);
    let pairs: Vec<[u32; 2]> = roster
        .bridges()
        .iter()
        .map(|range| [*range.start(), *range.end()])
        .collect();
    let pairs = serde_json::to_string(&pairs).unwrap_or_default();
    write_file(&bridges_path, pairs.as_bytes(), false).map_err(write_error(&bridges_path))?;
    for peer in roster.roles() {
        let name = common_name(peer);
        let key = KeyPair::generate().map_err(certificate_error(&name))?;
        // The name as a DNS name too, and loopback: a client that checks names can still
        // reach a role on its own machine.
        let mut params =
            CertificateParams::new(vec![name.clone(), "localhost".into(), "127.0.0.1".into(), "::1".into()])
                .map_err(certificate_error(&name))?;
        params.distinguished_name = distinguished_name(&name);
        params.is_ca = IsCa::ExplicitNoCa;
        params.key_usages = vec![KeyUsagePurpose::DigitalSignature];
        // Every role both listens and connects.
        params.extended_key_usages = vec![ExtendedKeyUsagePurpose::ServerAuth, ExtendedKeyUsagePurpose::ClientAuth];
        params.not_before = not_before;
        params.not_after = not_after;
        let certificate = params.signed_by(&key, &issuer).map_err(certificate_error(&name))?;
        let certificate_path = directory.join(format!("{name}.pem"));
        write_file(&certificate_path, certificate.pem().as_bytes(), false).map_err(write_error(&certificate_path))?;
        let private_key = directory.join(format!("{name}-key.pem"));
        write_file(&private_key, key.serialize_pem().as_bytes(), true).map_err(write_error(&private_key))?;
        let identity = Identity {
            authority: &authority_path,
            certificate: &certificate_path,
            private_key: &private_key,
        };
        let config = serde_json::to_string(&role_config(&identity, &roster)).unwrap_or_default();
        let config_file = config_path(&directory, peer);
        write_file(&config_file, config.as_bytes(), false).map_err(write_error(&config_file))?;
    }
    Ok(directory)
}

fn distinguished_name(common_name: &str) -> DistinguishedName {
    let mut name = DistinguishedName::new();
    name.push(DnType::CommonName, common_name);
    name
}

/// Writes a new file (never over an old one); `secret`: readable by its owner only.
fn write_file(path: &Path, contents: &[u8], secret: bool) -> std::io::Result<()> {
    let mut options = std::fs::OpenOptions::new();
    options.write(true).create_new(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        options.mode(if secret { 0o600 } else { 0o644 });
    }
    let mut file = options.open(path)?;
    file.write_all(contents)?;
    file.sync_all()
}

/// The first chunk of every key, then any run.
const RUN_KEYS: &str = "orca-swarm/*";

/// The certificate common name of a role: also its files' stem (`robot-3.json5`).
pub fn common_name(peer: Peer) -> String {
    match peer {
        Peer::World => "world".into(),
        Peer::Observer => "observer".into(),
        Peer::Launcher => "launcher".into(),
        Peer::Robot(id) => format!("robot-{id}"),
        Peer::Bridge { first, last } => format!("bridge-{first}-{last}"),
    }
}

/// Where a role's zenoh configuration lies in a secured run's directory.
pub fn config_path(directory: &Path, peer: Peer) -> PathBuf {
    directory.join(format!("{}.json5", common_name(peer)))
}

/// The files of one role's identity, as absolute paths.
#[derive(Clone, Debug)]
pub struct Identity<'a> {
    /// The certificate authority's certificate (PEM).
    pub authority: &'a Path,
    /// The role's certificate (PEM).
    pub certificate: &'a Path,
    /// The role's private key (PEM).
    pub private_key: &'a Path,
}

fn keys(relative: &[&str]) -> Value {
    Value::Array(
        relative
            .iter()
            .map(|key| Value::String(format!("{RUN_KEYS}/{key}")))
            .collect(),
    )
}

/// One rule: what its subjects may send (`ingress`, checked by whoever receives it) or be
/// sent (`egress`, checked by whoever would send it to them).
fn rule(id: &str, flow: &str, messages: &[&str], relative_keys: &[&str]) -> Value {
    json!({
        "id": id,
        "messages": messages,
        "flows": [flow],
        "permission": "allow",
        "key_exprs": keys(relative_keys),
    })
}

fn subject(id: &str, peer: Peer) -> Value {
    json!({ "id": id, "cert_common_names": [common_name(peer)] })
}

/// The access-control list of a secured run of `roster`'s robots (ids `0..robots`) and
/// bridges: zenoh's `access_control` section, the same in every role's configuration.
pub fn access_control(roster: &Roster) -> Value {
    let robots = roster.robots();
    const IN: &str = "ingress";
    const OUT: &str = "egress";
    // What each role may put follows from who may send each kind (`route::ROUTES`); the
    // world reads every kind a robot sends.
    let keys_sent_by = |peer: Peer, chunk: &str| -> Vec<String> {
        let own = match peer {
            Peer::Robot(id) => Some(id),
            _ => None,
        };
        ROUTES
            .iter()
            .filter(|route| route.senders.allow(peer, own))
            .map(|route| match route.keyed_by {
                KeyedBy::Robot if route.senders != Senders::OwnRobot => format!("{}/*", route.name),
                _ => format!("{}/{chunk}", route.name),
            })
            .collect()
    };
    // A bridge's batches of what its robots send (`batch/state/8-15`), and the world's of
    // their Senses (`batch/sense/8-15`).
    let batches_of = |chunk: &str| -> Vec<String> {
        ROUTES
            .iter()
            .filter(|route| route.senders == Senders::OwnRobot)
            .map(|route| format!("batch/{}/{chunk}", route.name))
            .collect()
    };
    let mut world_puts = keys_sent_by(Peer::World, "world");
    world_puts.push("batch/sense/*".into());
    let mut robot_kinds: Vec<String> = keys_sent_by(Peer::Robot(0), "*");
    robot_kinds.extend(batches_of("*"));
    fn as_str(keys: &[String]) -> Vec<&str> {
        keys.iter().map(String::as_str).collect()
    }
    let mut rules = vec![
        // Every role: watch who is alive, pass the subscription barrier, and learn of the
        // others' declarations (which name keys, never carry data).
        rule(
            "everyone-liveliness",
            IN,
            &["declare_liveliness_subscriber", "liveliness_query"],
            &["alive/**"],
        ),
        rule("everyone-barrier", IN, &["query"], &["sync/**"]),
        rule(
            "everyone-hears-declarations",
            OUT,
            &[
                "declare_subscriber",
                "declare_queryable",
                "liveliness_token",
                "declare_liveliness_subscriber",
            ],
            &["**"],
        ),
        rule(
            "everyone-hears-liveliness",
            OUT,
            &["liveliness_query", "reply"],
            &["alive/**"],
        ),
        rule("everyone-hears-barrier", OUT, &["query", "reply"], &["sync/**"]),
        rule("setup-readers", IN, &["query"], &["setup/*"]),
        rule("setup-readers-hear", OUT, &["reply"], &["setup/world"]),
        rule("world-put", IN, &["put"], &as_str(&world_puts)),
        rule("world-subscribe", IN, &["declare_subscriber"], &as_str(&robot_kinds)),
        rule("world-hears", OUT, &["put"], &as_str(&robot_kinds)),
        rule("world-hears-setup-queries", OUT, &["query"], &["setup/*"]),
        rule(
            "world-answer",
            IN,
            &["declare_queryable", "reply"],
            &["setup/world", "sync/world"],
        ),
        rule("world-alive", IN, &["liveliness_token"], &["alive/world/*"]),
        rule(
            "robots-subscribe",
            IN,
            &["declare_subscriber"],
            &["setup/*", "control/*", "frame/*"],
        ),
        rule("robots-hear", OUT, &["put"], &["setup/*", "control/*", "frame/*"]),
        rule(
            "observer-subscribe",
            IN,
            &["declare_subscriber"],
            &["setup/*", "truth/*", "control/*"],
        ),
        rule("observer-hears", OUT, &["put"], &["setup/*", "truth/*", "control/*"]),
        rule(
            "observer-answer",
            IN,
            &["declare_queryable", "reply"],
            &["sync/observer"],
        ),
        rule("observer-alive", IN, &["liveliness_token"], &["alive/observer/*"]),
        rule(
            "launcher-put",
            IN,
            &["put"],
            &as_str(&keys_sent_by(Peer::Launcher, "launcher")),
        ),
        rule("launcher-subscribe", IN, &["declare_subscriber"], &["truth/*"]),
        rule("launcher-hears", OUT, &["put"], &["truth/*"]),
        rule(
            "launcher-answer",
            IN,
            &["declare_queryable", "reply"],
            &["sync/launcher"],
        ),
        rule("launcher-alive", IN, &["liveliness_token"], &["alive/launcher/*"]),
    ];
    let everyone = [
        "everyone-liveliness",
        "everyone-barrier",
        "everyone-hears-declarations",
        "everyone-hears-liveliness",
        "everyone-hears-barrier",
    ];
    let mut subjects = vec![
        subject("world", Peer::World),
        subject("observer", Peer::Observer),
        subject("launcher", Peer::Launcher),
    ];
    let mut policies = vec![
        json!({ "rules": everyone, "subjects": ["world", "observer", "launcher"] }),
        json!({ "rules": ["world-put", "world-subscribe", "world-hears", "world-hears-setup-queries", "world-answer",
                          "world-alive"],
                "subjects": ["world"] }),
        json!({ "rules": ["setup-readers", "setup-readers-hear", "observer-subscribe", "observer-hears",
                          "observer-answer", "observer-alive"],
                "subjects": ["observer"] }),
        json!({ "rules": ["launcher-put", "launcher-subscribe", "launcher-hears", "launcher-answer", "launcher-alive"],
                "subjects": ["launcher"] }),
    ];
    let mut robot_subjects = Vec::with_capacity(robots as usize);
    for id in 0..robots {
        let name = format!("r{id}");
        subjects.push(subject(&name, Peer::Robot(id)));
        let own = [
            format!("{name}-put"),
            format!("{name}-sense"),
            format!("{name}-hears-sense"),
            format!("{name}-answer"),
        ];
        let sense = format!("sense/{id}");
        rules.push(rule(
            &own[0],
            IN,
            &["put"],
            &as_str(&keys_sent_by(Peer::Robot(id), &id.to_string())),
        ));
        rules.push(rule(&own[1], IN, &["declare_subscriber"], &[&sense]));
        rules.push(rule(&own[2], OUT, &["put"], &[&sense]));
        rules.push(rule(
            &own[3],
            IN,
            &["declare_queryable", "reply", "liveliness_token"],
            &[&format!("sync/robot/{id}"), &format!("alive/robot/{id}/*")],
        ));
        policies.push(json!({ "rules": own, "subjects": [name] }));
        robot_subjects.push(Value::String(name));
    }
    // A bridge may do for its robots what each of them may, and send and hear their batches.
    for range in roster.bridges() {
        let (first, last) = (*range.start(), *range.end());
        let name = format!("b{first}-{last}");
        subjects.push(subject(&name, Peer::Bridge { first, last }));
        let own = [
            format!("{name}-put"),
            format!("{name}-sense"),
            format!("{name}-hears-sense"),
            format!("{name}-answer"),
        ];
        let chunk = format!("{first}-{last}");
        let mut puts = batches_of(&chunk);
        let mut senses = vec![format!("batch/sense/{chunk}")];
        let mut answers = vec![format!("sync/bridge/{chunk}"), format!("alive/bridge/{chunk}/*")];
        for id in range.clone() {
            puts.extend(keys_sent_by(Peer::Robot(id), &id.to_string()));
            senses.push(format!("sense/{id}"));
            answers.push(format!("alive/robot/{id}/*"));
        }
        rules.push(rule(&own[0], IN, &["put"], &as_str(&puts)));
        rules.push(rule(&own[1], IN, &["declare_subscriber"], &as_str(&senses)));
        rules.push(rule(&own[2], OUT, &["put"], &as_str(&senses)));
        rules.push(rule(
            &own[3],
            IN,
            &["declare_queryable", "reply", "liveliness_token"],
            &as_str(&answers),
        ));
        policies.push(json!({ "rules": own, "subjects": [name.clone()] }));
        robot_subjects.push(Value::String(name));
    }
    if !robot_subjects.is_empty() {
        let mut shared: Vec<&str> = everyone.to_vec();
        shared.extend(["setup-readers", "setup-readers-hear", "robots-subscribe", "robots-hear"]);
        policies.push(json!({ "rules": shared, "subjects": robot_subjects }));
    }
    json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    })
}

/// A complete zenoh configuration for one role of a secured run of `robots` robots: peer mode,
/// TLS links with client authentication, and the run's access-control list. It names no
/// endpoint: the process that opens it adds where to listen and connect (`tls/...` ones).
pub fn role_config(identity: &Identity<'_>, roster: &Roster) -> Value {
    let path = |path: &Path| Value::String(path.display().to_string());
    json!({
        "mode": "peer",
        "listen": { "endpoints": [] },
        "connect": { "endpoints": [] },
        "scouting": { "multicast": { "enabled": false } },
        "transport": {
            "link": {
                "protocols": ["tls"],
                "tls": {
                    "root_ca_certificate": path(identity.authority),
                    "listen_certificate": path(identity.certificate),
                    "listen_private_key": path(identity.private_key),
                    "connect_certificate": path(identity.certificate),
                    "connect_private_key": path(identity.private_key),
                    "enable_mtls": true,
                    // Identity is the certificate's common name, checked against the
                    // authority and then by the access-control list at every receiver; the
                    // hosts' addresses are not known when the keys are made.
                    "verify_name_on_connect": false,
                    "close_link_on_expiration": true,
                },
            },
        },
        "access_control": access_control(roster),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The keys on which the role `name` may send (`ingress`) or be sent (`egress`) `message`.
    fn allowed(acl: &Value, name: &str, flow: &str, message: &str) -> Vec<String> {
        let subjects: Vec<&str> = acl["subjects"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|subject| {
                subject["cert_common_names"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .any(|cn| cn == name)
            })
            .map(|subject| subject["id"].as_str().unwrap())
            .collect();
        let rule_ids: Vec<&str> = acl["policies"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|policy| {
                policy["subjects"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .any(|s| subjects.contains(&s.as_str().unwrap()))
            })
            .flat_map(|policy| {
                policy["rules"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|rule| rule.as_str().unwrap())
            })
            .collect();
        let mut keys: Vec<String> = acl["rules"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|rule| rule_ids.contains(&rule["id"].as_str().unwrap()))
            .filter(|rule| rule["flows"].as_array().unwrap().iter().any(|f| f == flow))
            .filter(|rule| rule["messages"].as_array().unwrap().iter().any(|m| m == message))
            .flat_map(|rule| {
                rule["key_exprs"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|key| key.as_str().unwrap().to_string())
            })
            .collect();
        keys.sort();
        keys
    }

    #[test]
    fn a_robot_may_put_only_its_own_state_command_and_ready() {
        let acl = access_control(&Roster::new(8, Vec::new()).unwrap());
        let sent = |name, message| allowed(&acl, name, "ingress", message);
        let received = |name, message| allowed(&acl, name, "egress", message);
        assert_eq!(
            sent("robot-3", "put"),
            ["orca-swarm/*/command/3", "orca-swarm/*/ready/3", "orca-swarm/*/state/3"]
        );
        assert_eq!(
            sent("world", "declare_subscriber"),
            [
                "orca-swarm/*/batch/command/*",
                "orca-swarm/*/batch/ready/*",
                "orca-swarm/*/batch/state/*",
                "orca-swarm/*/command/*",
                "orca-swarm/*/ready/*",
                "orca-swarm/*/state/*"
            ]
        );
        let subscriptions = sent("robot-3", "declare_subscriber");
        assert_eq!(
            subscriptions
                .iter()
                .filter(|key| key.contains("sense"))
                .collect::<Vec<_>>(),
            ["orca-swarm/*/sense/3"]
        );
        assert!(
            !subscriptions
                .iter()
                .any(|key| key.contains("truth") || key.contains("command"))
        );
        let puts_heard = received("robot-3", "put");
        assert!(puts_heard.contains(&"orca-swarm/*/sense/3".to_string()));
        assert!(
            !puts_heard
                .iter()
                .any(|key| key.contains("sense/*") || key.contains("sense/5") || key.contains("truth"))
        );
        assert!(sent("observer", "put").is_empty());
        assert!(
            sent("world", "put")
                .iter()
                .all(|key| !key.contains("state") && !key.contains("command") && !key.contains("ready"))
        );
        assert_eq!(sent("launcher", "put"), ["orca-swarm/*/control/launcher"]);
        assert!(sent("robot-8", "put").is_empty(), "a robot beyond the roster is nobody");
        assert!(sent("stranger", "declare_subscriber").is_empty());
        assert!(received("stranger", "put").is_empty());
    }

    #[test]
    fn a_bridge_may_put_and_hear_only_for_its_own_robots() {
        let acl = access_control(&Roster::new(16, vec![8..=15, 0..=7]).unwrap());
        let sent = |name, message| allowed(&acl, name, "ingress", message);
        let received = |name, message| allowed(&acl, name, "egress", message);
        let puts = sent("bridge-8-15", "put");
        for key in [
            "orca-swarm/*/state/8",
            "orca-swarm/*/command/15",
            "orca-swarm/*/ready/12",
            "orca-swarm/*/batch/state/8-15",
            "orca-swarm/*/batch/command/8-15",
        ] {
            assert!(puts.contains(&key.to_string()), "{key} not in {puts:?}");
        }
        assert!(
            !puts.iter().any(|key| key.ends_with("/7")
                || key.contains("0-7")
                || key.contains("sense")
                || key.contains("frame")),
            "{puts:?}"
        );
        let heard = received("bridge-8-15", "put");
        assert!(heard.contains(&"orca-swarm/*/sense/9".to_string()));
        assert!(heard.contains(&"orca-swarm/*/batch/sense/8-15".to_string()));
        assert!(
            !heard
                .iter()
                .any(|key| key.ends_with("sense/3") || key.contains("sense/0-7") || key.contains("truth"))
        );
        let tokens = sent("bridge-8-15", "liveliness_token");
        assert!(tokens.contains(&"orca-swarm/*/alive/robot/9/*".to_string()));
        assert!(!tokens.contains(&"orca-swarm/*/alive/robot/3/*".to_string()));
        assert!(!tokens.contains(&"orca-swarm/*/alive/world/*".to_string()));
        // The world reads the bridges' batches and puts theirs of Senses; a robot, neither.
        assert!(sent("world", "declare_subscriber").contains(&"orca-swarm/*/batch/state/*".to_string()));
        assert!(sent("world", "put").contains(&"orca-swarm/*/batch/sense/*".to_string()));
        assert!(!sent("robot-9", "put").iter().any(|key| key.contains("batch")));
        // A bridge the roster does not name is nobody.
        assert!(sent("bridge-0-15", "put").is_empty());
    }

    #[test]
    fn a_roster_refuses_bridges_beyond_it_or_sharing_a_robot() {
        assert!(matches!(
            Roster::new(16, vec![8..=16]),
            Err(RosterError::Outside { last: 16, .. })
        ));
        assert!(matches!(
            Roster::new(16, vec![0..=8, 8..=15]),
            Err(RosterError::Overlap(..))
        ));
        let roster = Roster::new(16, vec![8..=15, 0..=7]).unwrap();
        assert_eq!(roster.bridges(), [0..=7, 8..=15]);
        assert_eq!(roster.roles().count(), 3 + 16 + 2);
    }

    #[test]
    fn ids_are_unique_and_every_policy_names_known_rules_and_subjects() {
        let acl = access_control(&Roster::new(5, vec![1..=2]).unwrap());
        let ids = |section: &str| -> Vec<String> {
            acl[section]
                .as_array()
                .unwrap()
                .iter()
                .map(|item| item["id"].as_str().unwrap().to_string())
                .collect()
        };
        for section in ["rules", "subjects"] {
            let mut list = ids(section);
            let count = list.len();
            list.sort();
            list.dedup();
            assert_eq!(list.len(), count, "{section} ids repeat");
        }
        let (rules, subjects) = (ids("rules"), ids("subjects"));
        for policy in acl["policies"].as_array().unwrap() {
            for rule in policy["rules"].as_array().unwrap() {
                assert!(rules.contains(&rule.as_str().unwrap().to_string()), "{rule}");
            }
            for subject in policy["subjects"].as_array().unwrap() {
                assert!(subjects.contains(&subject.as_str().unwrap().to_string()), "{subject}");
            }
        }
    }

    #[test]
    fn zenoh_takes_the_configuration() {
        let dir = Path::new("/nonexistent");
        let identity = Identity {
            authority: &dir.join("ca.pem"),
            certificate: &dir.join("w.pem"),
            private_key: &dir.join("w-key.pem"),
        };
        let text = serde_json::to_string(&role_config(&identity, &Roster::new(3, vec![0..=2]).unwrap())).unwrap();
        zenoh::Config::from_json5(&text).expect("zenoh parses the role configuration");
    }
}
