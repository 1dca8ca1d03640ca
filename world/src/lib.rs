//! The world's side of orca-swarm: scenarios ([`scenario`]), the physics of robots and moving
//! obstacles ([`physics`]) and the geometry they share ([`geometry`]).

pub mod claims;
pub mod geometry;
pub mod physics;
pub mod scenario;
pub mod sensing;
