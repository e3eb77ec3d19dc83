//! The openvln simulator: procedural cities, rapier flight, ray-cast RGB-D cameras and episodes.

pub mod assistance;
pub mod bench;
pub mod camera;
pub mod city;
pub mod config;
pub mod env;
pub mod flight;
pub mod image_io;
pub mod planner;
pub mod route;
pub mod scene;
pub mod scripted;
pub mod settings;
pub mod trajectory;
pub mod world;
