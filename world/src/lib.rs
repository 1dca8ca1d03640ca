//! The world's side of orca-swarm: scenarios ([`scenario`]), the physics of robots and moving
//! obstacles ([`physics`]), the geometry they share ([`geometry`]), what robots sense
//! ([`sensing`], by LIDAR against the [`walls`]), which agent process drives which robot ([`claims`]), and the world's state
//! machine over all of them ([`simulation`]).

pub mod claims;
pub mod geometry;
pub mod lidar;
pub mod map;
pub mod physics;
pub mod planning;
pub mod presence;
pub mod scenario;
pub mod sensing;
pub mod simulation;
pub mod walls;
