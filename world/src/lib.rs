//! `openvln-world`: procedural cities, rapier flight, ray-cast RGB-D cameras, the planner and episodes.
//! It knows nothing of transport; the simulator service and the in-process commands both run it.

pub mod assistance;
pub mod bench;
pub mod camera;
pub mod city;
pub mod config;
pub mod driver;
pub mod env;
pub mod episode_loop;
pub mod flight;
pub mod image_io;
pub mod planner;
pub mod route;
pub mod scene;
pub mod scripted;
pub mod settings;
pub mod tracer;
pub mod trajectory;
pub mod world;
