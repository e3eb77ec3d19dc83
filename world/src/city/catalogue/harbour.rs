//! Boats (which float, bow at `+x`) and the quayside: containers, cranes, tanks, lighthouses.

use std::f32::consts::{FRAC_PI_4, SQRT_2};

use super::Footing::{Land, Water};
use super::Group::Harbour;
use super::{Category, entry};
use crate::city::colours::detail::{CANVAS, DARK_METAL, LAMP, STONE, WINDOW};
use crate::city::colours::{self as col, Named, ROOF_TILES, shade};
use crate::city::model::Model;
use crate::scene::Placement::{Square, Waterfront};

const SAILS: &[Named] = &[col::WHITE, col::BLUE, col::RED, col::NAVY];
const BOATS: &[Named] = &[col::WHITE, col::RED, col::BLUE, col::YELLOW];
const TRAWLERS: &[Named] = &[col::BLUE, col::RED, col::GREEN, col::ORANGE];
const FERRIES: &[Named] = &[col::WHITE, col::BLUE, col::RED, col::YELLOW];
const YACHTS: &[Named] = &[col::WHITE, col::BLACK, col::NAVY, col::SILVER];
const TUGS: &[Named] = &[col::RED, col::BLACK, col::ORANGE, col::YELLOW];
const BUOYS: &[Named] = &[col::RED, col::YELLOW, col::GREEN, col::ORANGE];
const LIGHTHOUSES: &[Named] = &[col::RED, col::WHITE, col::BLACK];
const CONTAINERS: &[Named] = &[col::RED, col::BLUE, col::GREEN, col::ORANGE, col::YELLOW, col::BROWN];
const STACKS: &[Named] = &[col::RED, col::BLUE, col::GREEN, col::ORANGE];
const CRANES: &[Named] = &[col::YELLOW, col::RED, col::BLUE, col::ORANGE];
const SHEDS: &[Named] = &[col::RED, col::BLUE, col::GREEN, col::YELLOW, col::WHITE];
const TANKS: &[Named] = &[col::WHITE, col::SILVER, col::GREEN, col::ORANGE];

#[rustfmt::skip]
pub(super) const ENTRIES: &[Category] = &[
    entry("sailboat", Harbour, Water, &[Waterfront], SAILS, [1.05, 1.3], 1.5, false, sailboat),
    entry("motorboat", Harbour, Water, &[Waterfront], BOATS, [1.15, 1.4], 1.5, false, motorboat),
    entry("fishing boat", Harbour, Water, &[Waterfront], TRAWLERS, [0.9, 1.2], 1.0, false, fishing_boat),
    entry("ferry", Harbour, Water, &[Waterfront], FERRIES, [0.8, 1.0], 0.5, false, ferry),
    entry("yacht", Harbour, Water, &[Waterfront], YACHTS, [0.9, 1.2], 0.8, true, yacht),
    entry("tugboat", Harbour, Water, &[Waterfront], TUGS, [0.9, 1.2], 0.8, false, tugboat),
    entry("buoy", Harbour, Water, &[Waterfront], BUOYS, [1.5, 1.8], 1.0, false, buoy),
    entry("lighthouse", Harbour, Land, &[Waterfront], LIGHTHOUSES, [0.8, 1.2], 0.4, true, lighthouse),
    entry("shipping container", Harbour, Land, &[Waterfront, Square], CONTAINERS, [1.0, 1.0], 1.5, false, container),
    entry("container stack", Harbour, Land, &[Waterfront], STACKS, [1.0, 1.0], 1.0, false, container_stack),
    entry("harbour crane", Harbour, Land, &[Waterfront], CRANES, [0.8, 1.1], 0.6, false, harbour_crane),
    entry("boathouse", Harbour, Land, &[Waterfront], SHEDS, [0.9, 1.2], 0.8, false, boathouse),
    entry("storage tank", Harbour, Land, &[Waterfront], TANKS, [0.8, 1.2], 0.6, true, storage_tank),
];

/// A hull: a box from the stern to `x_bow`, plus a square prism turned 45 degrees whose front
/// corner makes a pointed bow.
fn hull(m: &mut Model, c: [u8; 3], stern: f32, x_bow: f32, width: f32, height: f32) {
    let len = x_bow - stern;
    m.cuboid(c, [stern + len * 0.5, 0.0, 0.0], [len, width, height]);
    let side = width / SQRT_2;
    m.tilted(c, [x_bow, 0.0, height * 0.5], [side, side, height], [0.0, 0.0, FRAC_PI_4]);
}

fn sailboat(m: &mut Model, c: [u8; 3]) {
    hull(m, c, -3.4, 2.6, 2.4, 1.0);
    m.cuboid(col::WHITE.1, [-0.6, 0.0, 1.0], [2.0, 1.4, 0.6]);
    m.cylinder(col::SILVER.1, [0.6, 0.0, 1.0], 0.08, 9.0);
    m.cuboid(CANVAS, [-0.9, 0.0, 1.8], [3.0, 0.05, 7.0]);
}

fn motorboat(m: &mut Model, c: [u8; 3]) {
    hull(m, c, -3.0, 2.0, 2.2, 0.9);
    m.cuboid(col::WHITE.1, [0.2, 0.0, 0.9], [1.4, 1.6, 0.7]);
    m.cuboid(WINDOW, [0.95, 0.0, 1.3], [0.1, 1.6, 0.4]);
}

fn fishing_boat(m: &mut Model, c: [u8; 3]) {
    hull(m, c, -6.0, 4.0, 4.0, 1.8);
    m.cuboid(col::WHITE.1, [1.0, 0.0, 1.8], [3.0, 2.6, 2.4]);
    m.cylinder(DARK_METAL, [-2.5, 0.0, 1.8], 0.12, 6.0);
    m.cylinder_y(col::ORANGE.1, [-4.5, 0.0, 2.3], 0.5, 2.0);
}

fn ferry(m: &mut Model, c: [u8; 3]) {
    hull(m, c, -14.5, 11.5, 8.0, 3.0);
    m.cuboid(col::WHITE.1, [-2.0, 0.0, 3.0], [22.0, 7.4, 3.0]);
    m.cuboid(WINDOW, [-3.0, 0.0, 6.0], [14.0, 6.6, 2.5]);
    m.cylinder(c, [-6.0, 0.0, 8.5], 1.1, 3.0);
}

fn yacht(m: &mut Model, c: [u8; 3]) {
    hull(m, c, -7.0, 5.0, 4.2, 2.0);
    m.cuboid(shade(c, 0.9), [-1.5, 0.0, 2.0], [7.0, 3.6, 1.8]);
    m.cuboid(WINDOW, [-1.5, 0.0, 3.8], [4.0, 3.0, 1.3]);
    m.cylinder(col::SILVER.1, [-1.5, 0.0, 5.1], 0.1, 1.5);
}

fn tugboat(m: &mut Model, c: [u8; 3]) {
    hull(m, c, -5.0, 4.0, 4.0, 1.8);
    m.cuboid(col::WHITE.1, [0.5, 0.0, 1.8], [3.5, 3.0, 2.2]);
    m.cuboid(WINDOW, [0.5, 0.0, 4.0], [2.5, 2.6, 1.2]);
    m.cylinder(col::YELLOW.1, [-2.0, 0.0, 1.8], 0.6, 3.0);
}

fn buoy(m: &mut Model, c: [u8; 3]) {
    m.cylinder(c, [0.0, 0.0, 0.0], 0.8, 0.9);
    m.cone(shade(c, 0.85), [0.0, 0.0, 0.9], 0.7, 1.3);
    m.ball(LAMP, [0.0, 0.0, 2.25], 0.18);
}

fn lighthouse(m: &mut Model, c: [u8; 3]) {
    let band = if c == col::WHITE.1 { col::RED.1 } else { col::WHITE.1 };
    m.cylinder(STONE, [0.0, 0.0, 0.0], 3.0, 1.5);
    m.cylinder(c, [0.0, 0.0, 1.5], 1.8, 16.0);
    for z in [5.5, 11.0] {
        m.cylinder(band, [0.0, 0.0, z], 1.82, 2.0);
    }
    m.cylinder(DARK_METAL, [0.0, 0.0, 17.5], 2.4, 0.4);
    m.cylinder(LAMP, [0.0, 0.0, 17.9], 1.3, 2.0);
    m.cone(shade(c, 0.7), [0.0, 0.0, 19.9], 1.6, 1.6);
}

fn container(m: &mut Model, c: [u8; 3]) {
    m.cuboid(c, [0.0, 0.0, 0.0], [6.1, 2.44, 2.6]);
    m.cuboid(shade(c, 0.7), [3.06, 0.0, 0.1], [0.05, 2.3, 2.4]);
}

fn container_stack(m: &mut Model, c: [u8; 3]) {
    let mut others = [col::BLUE.1, col::ORANGE.1, col::GREEN.1, col::RED.1].into_iter().filter(|o| *o != c);
    let (a, b) = (others.next().unwrap_or(c), others.next().unwrap_or(c));
    let size = [12.2, 2.44, 2.6];
    for (y, z, colour) in [(-2.5, 0.0, c), (0.0, 0.0, a), (2.5, 0.0, c), (-2.5, 2.6, b), (0.0, 2.6, c), (-2.5, 5.2, c)]
    {
        m.cuboid(colour, [0.0, y, z], size);
    }
}

fn harbour_crane(m: &mut Model, c: [u8; 3]) {
    for (x, y) in [(-5.0, -4.0), (-5.0, 4.0), (5.0, -4.0), (5.0, 4.0)] {
        m.cuboid(c, [x, y, 0.0], [0.8, 0.8, 18.0]);
    }
    for y in [-4.0, 4.0] {
        m.cuboid(c, [0.0, y, 18.0], [11.0, 1.0, 1.5]);
    }
    m.cuboid(shade(c, 0.8), [0.0, 0.0, 19.5], [6.0, 5.0, 4.0]);
    m.cuboid(WINDOW, [3.0, 0.0, 19.5], [2.0, 2.0, 2.0]);
    // The boom rises from the machinery house out over the water (towards +x).
    let (dx, dz): (f32, f32) = (14.0, 8.0);
    m.tilted(c, [9.0, 0.0, 26.0], [1.0, 1.0, (dx * dx + dz * dz).sqrt()], [0.0, dx.atan2(dz), 0.0]);
}

fn boathouse(m: &mut Model, c: [u8; 3]) {
    m.cuboid(c, [0.0, 0.0, 0.0], [8.0, 6.0, 4.0]);
    let side = 6.0 / SQRT_2;
    m.tilted(ROOF_TILES[0], [0.0, 0.0, 4.0], [8.0, side, side], [FRAC_PI_4, 0.0, 0.0]);
    m.cuboid(DARK_METAL, [4.0, 0.0, 0.0], [0.05, 3.0, 2.5]);
}

fn storage_tank(m: &mut Model, c: [u8; 3]) {
    m.cylinder(c, [0.0, 0.0, 0.0], 6.0, 10.0);
    m.cone(shade(c, 0.85), [0.0, 0.0, 10.0], 6.1, 1.2);
    m.cuboid(DARK_METAL, [6.1, 0.0, 0.0], [0.6, 0.3, 10.0]);
}
