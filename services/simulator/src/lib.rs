//! The openvln simulator: procedural cities, rapier flight, ray-cast RGB-D cameras and episodes.

pub mod scene;
pub mod trajectory;
pub mod city;
pub mod world;
pub mod camera;
pub mod flight;
pub mod planner;
pub mod assistance;
pub mod config;
pub mod settings;
pub mod env;
pub mod route;
pub mod image_io;
pub mod scripted;
pub mod bench;
