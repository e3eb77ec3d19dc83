//! Street furniture: things on sidewalks and squares. Long axes run along model `x`, which the
//! placer aligns with the street, so shelters and billboards stand parallel to the kerb.

use super::Footing::Land;
use super::Group::StreetFurniture;
use super::{Category, entry};
use crate::city::colours::detail::{DARK_METAL, LAMP, SIGNAL_AMBER, SIGNAL_GREEN, SIGNAL_RED, TYRE, WINDOW};
use crate::city::colours::{self as col, Named, shade};
use crate::city::model::Model;
use crate::scene::Placement::{Park, Square, Street};

const POSTS: &[Named] = &[col::BLACK, col::SILVER, col::DARK_GREEN];
const SIGNALS: &[Named] = &[col::BLACK, col::YELLOW, col::SILVER];
const SHELTERS: &[Named] = &[col::RED, col::BLUE, col::GREEN, col::SILVER];
const BOOTHS: &[Named] = &[col::RED, col::BLUE, col::YELLOW, col::GREEN];
const CONES: &[Named] = &[col::ORANGE, col::RED, col::YELLOW];
const KIOSKS: &[Named] = &[col::GREEN, col::RED, col::BLUE, col::YELLOW];
const ADS: &[Named] = &[col::RED, col::YELLOW, col::BLUE, col::WHITE, col::PINK, col::ORANGE];
const MACHINES: &[Named] = &[col::RED, col::BLUE, col::WHITE, col::GREEN];
const BENCHES: &[Named] = &[col::BROWN, col::GREEN, col::RED, col::BLUE];
const CLOCKS: &[Named] = &[col::BLACK, col::GREEN, col::GOLD];
const BINS: &[Named] = &[col::GREEN, col::BLUE, col::ORANGE, col::YELLOW];
const TOILETS: &[Named] = &[col::GREEN, col::BLUE, col::TEAL, col::SILVER];

#[rustfmt::skip]
pub(super) const ENTRIES: &[Category] = &[
    entry("lamp post", StreetFurniture, Land, &[Street, Park, Square], POSTS, [1.0, 1.25], 2.0, false, lamp_post),
    entry("traffic light", StreetFurniture, Land, &[Street], SIGNALS, [1.5, 1.7], 1.5, false, traffic_light),
    entry("bus stop", StreetFurniture, Land, &[Street], SHELTERS, [1.4, 1.6], 1.5, false, bus_stop),
    entry("telephone booth", StreetFurniture, Land, &[Street, Square], BOOTHS, [1.5, 1.7], 0.8, true, phone_booth),
    entry("traffic cone", StreetFurniture, Land, &[Street, Square], CONES, [2.4, 2.8], 1.0, false, traffic_cone),
    entry("kiosk", StreetFurniture, Land, &[Street, Square, Park], KIOSKS, [0.9, 1.2], 1.0, false, kiosk),
    entry("billboard", StreetFurniture, Land, &[Street, Square], ADS, [0.8, 1.1], 1.2, false, billboard),
    entry("vending machine", StreetFurniture, Land, &[Street, Square], MACHINES, [1.5, 1.7], 0.8, false, vending_machine),
    entry("bench", StreetFurniture, Land, &[Park, Square, Street], BENCHES, [2.1, 2.4], 1.5, false, bench),
    entry("street clock", StreetFurniture, Land, &[Street, Square], CLOCKS, [1.5, 1.7], 0.6, true, street_clock),
    entry("dumpster", StreetFurniture, Land, &[Street], BINS, [1.5, 1.7], 1.0, false, dumpster),
    entry("public toilet", StreetFurniture, Land, &[Street, Park, Square], TOILETS, [1.1, 1.3], 0.8, false, public_toilet),
];

fn lamp_post(m: &mut Model, c: [u8; 3]) {
    // Chunkier than a real one: a thin pole is invisible to a 64x64 camera beyond 20 m.
    m.cylinder(shade(c, 0.8), [0.0, 0.0, 0.0], 0.45, 1.0);
    m.cylinder(c, [0.0, 0.0, 0.0], 0.35, 7.0);
    m.cuboid(LAMP, [0.0, 0.0, 7.0], [1.8, 1.8, 1.6]);
    m.cone(c, [0.0, 0.0, 8.6], 1.4, 0.9);
}

fn traffic_light(m: &mut Model, c: [u8; 3]) {
    m.cylinder(c, [0.0, 0.0, 0.0], 0.28, 5.0);
    m.cuboid(c, [1.8, 0.0, 4.65], [3.6, 0.35, 0.35]);
    m.cuboid(c, [3.2, 0.0, 2.4], [1.0, 0.9, 2.6]);
    for (k, light) in [SIGNAL_RED, SIGNAL_AMBER, SIGNAL_GREEN].into_iter().enumerate() {
        m.ball(light, [3.2, -0.4, 4.5 - 0.8 * k as f32], 0.32);
    }
}

fn bus_stop(m: &mut Model, c: [u8; 3]) {
    m.cuboid(c, [0.0, 0.0, 2.5], [4.4, 1.8, 0.15]);
    m.cuboid(WINDOW, [0.0, -0.8, 0.0], [4.2, 0.1, 2.5]);
    m.cuboid(DARK_METAL, [0.0, -0.5, 0.42], [3.0, 0.45, 0.1]);
    m.cylinder(DARK_METAL, [2.6, 0.6, 0.0], 0.06, 2.5);
    m.cuboid(c, [2.6, 0.6, 2.3], [0.6, 0.08, 0.6]);
}

fn phone_booth(m: &mut Model, c: [u8; 3]) {
    m.cuboid(c, [0.0, 0.0, 0.0], [1.0, 1.0, 2.4]);
    m.cuboid(WINDOW, [0.0, 0.0, 0.7], [0.7, 1.02, 1.3]);
    m.cuboid(WINDOW, [0.0, 0.0, 0.7], [1.02, 0.7, 1.3]);
    m.cuboid(shade(c, 0.85), [0.0, 0.0, 2.4], [1.15, 1.15, 0.2]);
}

fn traffic_cone(m: &mut Model, c: [u8; 3]) {
    m.cuboid(TYRE, [0.0, 0.0, 0.0], [1.2, 1.2, 0.1]);
    m.cone(c, [0.0, 0.0, 0.1], 0.55, 1.6);
    m.cylinder(col::WHITE.1, [0.0, 0.0, 0.8], 0.33, 0.2);
}

fn kiosk(m: &mut Model, c: [u8; 3]) {
    m.cylinder(c, [0.0, 0.0, 0.0], 1.6, 2.6);
    m.cylinder(WINDOW, [0.0, 0.0, 1.2], 1.62, 0.8);
    m.cone(shade(c, 0.8), [0.0, 0.0, 2.6], 2.0, 1.2);
    m.ball(col::GOLD.1, [0.0, 0.0, 3.85], 0.2);
}

fn billboard(m: &mut Model, c: [u8; 3]) {
    for x in [-2.5, 2.5] {
        m.cylinder(DARK_METAL, [x, 0.0, 0.0], 0.35, 6.0);
    }
    m.cuboid(c, [0.0, 0.0, 6.0], [8.0, 1.0, 4.0]);
}

fn vending_machine(m: &mut Model, c: [u8; 3]) {
    m.cuboid(c, [0.0, 0.0, 0.0], [1.1, 0.9, 1.9]);
    m.cuboid(WINDOW, [0.0, 0.45, 0.7], [0.9, 0.05, 1.0]);
    m.cuboid(col::WHITE.1, [0.0, 0.0, 1.9], [1.12, 0.92, 0.12]);
}

fn bench(m: &mut Model, c: [u8; 3]) {
    m.cuboid(c, [0.0, 0.0, 0.45], [2.4, 0.9, 0.25]);
    m.cuboid(c, [0.0, -0.35, 0.7], [2.4, 0.25, 0.8]);
    for x in [-1.05, 1.05] {
        m.cuboid(DARK_METAL, [x, 0.0, 0.0], [0.3, 0.9, 0.7]);
    }
}

fn street_clock(m: &mut Model, c: [u8; 3]) {
    m.cylinder(c, [0.0, 0.0, 0.0], 0.3, 3.6);
    m.cuboid(c, [0.0, 0.0, 3.6], [1.6, 1.6, 1.6]);
    m.cylinder_x(col::WHITE.1, [0.0, 0.0, 4.4], 0.62, 1.66);
    m.cylinder_y(col::WHITE.1, [0.0, 0.0, 4.4], 0.62, 1.66);
    m.cone(c, [0.0, 0.0, 5.2], 1.0, 0.8);
}

fn dumpster(m: &mut Model, c: [u8; 3]) {
    m.cuboid(TYRE, [0.0, 0.0, 0.0], [1.8, 1.3, 0.15]);
    m.cuboid(c, [0.0, 0.0, 0.15], [2.0, 1.5, 1.3]);
    m.cuboid(shade(c, 0.7), [0.0, 0.0, 1.45], [2.05, 1.55, 0.08]);
}

fn public_toilet(m: &mut Model, c: [u8; 3]) {
    m.cuboid(c, [0.0, 0.0, 0.0], [2.6, 2.0, 2.8]);
    m.cuboid(shade(c, 0.75), [0.0, 0.0, 2.8], [2.9, 2.3, 0.25]);
    m.cuboid(DARK_METAL, [1.3, 0.0, 0.0], [0.05, 0.9, 2.0]);
    m.cuboid(col::WHITE.1, [1.3, 0.0, 2.2], [0.06, 0.8, 0.4]);
}
