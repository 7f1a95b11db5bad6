//! Pure-Rust core of `forearm_push`: the UR5 kinematic and timing model, the forearm-push
//! physics, the sorting task and its planners. Knows nothing of Python.
#![warn(missing_docs)]

pub mod arm_memo;
pub mod batch;
pub mod config;
pub mod execute;
pub mod footprint;
pub mod physics;
pub mod physics3d;
pub mod planner;
pub mod pool;
pub mod push;
pub mod push_memo;
pub mod render;
pub mod robot;
pub mod scene;
pub mod sweep_screen;
pub mod task;
