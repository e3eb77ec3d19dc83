//! Vehicles: long axis along model `x` (front at `+x`), all under 6 m tall so that streets stay
//! clear flight corridors. Roofs carry the main colour because drones mostly see them from above.

use super::Footing::{Land, Road};
use super::Group::Vehicle;
use super::{Category, entry};
use crate::city::colours::detail::{DARK_METAL, METAL, SIGNAL_RED, TYRE, WINDOW};
use crate::city::colours::{self as col, Named, shade};
use crate::city::model::Model;
use crate::scene::Placement::{Park, Square, Street, Waterfront};

const CARS: &[Named] = &[col::RED, col::BLUE, col::WHITE, col::BLACK, col::SILVER, col::YELLOW, col::GREEN];
const TAXIS: &[Named] = &[col::YELLOW, col::ORANGE, col::WHITE, col::BLACK];
const POLICE: &[Named] = &[col::WHITE, col::BLACK, col::BLUE];
const BUSES: &[Named] = &[col::RED, col::BLUE, col::GREEN, col::WHITE, col::ORANGE];
const DECKERS: &[Named] = &[col::RED, col::BLUE, col::GREEN];
const SCHOOL: &[Named] = &[col::YELLOW, col::ORANGE];
const WORK: &[Named] = &[col::WHITE, col::RED, col::BLUE, col::GREEN, col::ORANGE, col::SILVER];
const FIRE: &[Named] = &[col::RED, col::YELLOW];
const AMBULANCE: &[Named] = &[col::WHITE, col::YELLOW];
const TANKERS: &[Named] = &[col::SILVER, col::WHITE, col::RED, col::ORANGE];
const MACHINES: &[Named] = &[col::YELLOW, col::ORANGE];
const MIXERS: &[Named] = &[col::ORANGE, col::YELLOW, col::WHITE];
const BINS: &[Named] = &[col::GREEN, col::ORANGE, col::WHITE, col::BLUE];
const TRAMS: &[Named] = &[col::RED, col::WHITE, col::YELLOW, col::BLUE, col::GREEN];
const FOOD: &[Named] = &[col::PINK, col::ORANGE, col::TEAL, col::YELLOW, col::PURPLE];
const CAMPERS: &[Named] = &[col::WHITE, col::ORANGE, col::TEAL];
const TRACTORS: &[Named] = &[col::GREEN, col::RED, col::BLUE, col::ORANGE];
const FORKLIFTS: &[Named] = &[col::YELLOW, col::ORANGE, col::RED];

#[rustfmt::skip]
pub(super) const ENTRIES: &[Category] = &[
    entry("car", Vehicle, Road, &[Street], CARS, [1.4, 1.6], 4.0, false, car),
    entry("taxi", Vehicle, Road, &[Street], TAXIS, [1.35, 1.55], 2.0, false, taxi),
    entry("police car", Vehicle, Road, &[Street, Square], POLICE, [1.35, 1.55], 1.0, false, police_car),
    entry("bus", Vehicle, Road, &[Street], BUSES, [1.0, 1.15], 1.5, false, bus),
    entry("double-decker bus", Vehicle, Road, &[Street], DECKERS, [0.9, 1.05], 0.8, false, double_decker),
    entry("school bus", Vehicle, Road, &[Street], SCHOOL, [0.9, 1.1], 0.8, false, school_bus),
    entry("truck", Vehicle, Road, &[Street, Waterfront], WORK, [0.9, 1.15], 1.5, false, truck),
    entry("van", Vehicle, Road, &[Street, Square], WORK, [1.15, 1.35], 2.0, false, van),
    entry("pickup truck", Vehicle, Road, &[Street], CARS, [1.35, 1.55], 1.5, false, pickup),
    entry("fire truck", Vehicle, Road, &[Street, Square], FIRE, [0.9, 1.1], 0.8, false, fire_truck),
    entry("ambulance", Vehicle, Road, &[Street], AMBULANCE, [1.1, 1.3], 0.8, true, ambulance),
    entry("tanker truck", Vehicle, Road, &[Street, Waterfront], TANKERS, [0.9, 1.1], 0.7, false, tanker),
    entry("cement mixer", Vehicle, Road, &[Street, Square], MIXERS, [0.9, 1.1], 0.6, true, cement_mixer),
    entry("garbage truck", Vehicle, Road, &[Street], BINS, [1.1, 1.3], 1.0, false, garbage_truck),
    entry("tram", Vehicle, Road, &[Street], TRAMS, [0.9, 1.0], 0.6, true, tram),
    entry("food truck", Vehicle, Road, &[Street, Square, Park], FOOD, [1.0, 1.2], 1.0, false, food_truck),
    entry("camper van", Vehicle, Road, &[Street, Park, Waterfront], CAMPERS, [1.1, 1.25], 0.8, false, camper_van),
    entry("tractor", Vehicle, Road, &[Street, Park], TRACTORS, [1.35, 1.6], 0.5, false, tractor),
    entry("excavator", Vehicle, Road, &[Street, Square], MACHINES, [1.0, 1.2], 0.6, false, excavator),
    entry("bulldozer", Vehicle, Road, &[Square, Waterfront], MACHINES, [1.0, 1.3], 0.5, false, bulldozer),
    entry("forklift", Vehicle, Land, &[Waterfront], FORKLIFTS, [1.6, 1.9], 0.8, false, forklift),
];

/// Wheels as one cylinder per axle: from above and the side it reads as two wheels.
fn axles(m: &mut Model, xs: &[f32], radius: f32, track: f32) {
    for &x in xs {
        m.cylinder_y(TYRE, [x, 0.0, radius], radius, track);
    }
}

fn sedan(m: &mut Model, c: [u8; 3]) {
    m.cuboid(c, [0.0, 0.0, 0.35], [4.5, 1.8, 0.75]);
    m.cuboid(WINDOW, [-0.3, 0.0, 1.1], [2.4, 1.62, 0.45]);
    m.cuboid(c, [-0.3, 0.0, 1.55], [2.3, 1.6, 0.1]);
    axles(m, &[-1.45, 1.45], 0.35, 1.9);
}

fn car(m: &mut Model, c: [u8; 3]) {
    sedan(m, c);
}

fn taxi(m: &mut Model, c: [u8; 3]) {
    sedan(m, c);
    m.cuboid(col::WHITE.1, [-0.3, 0.0, 1.65], [0.4, 0.9, 0.3]);
}

fn police_car(m: &mut Model, c: [u8; 3]) {
    sedan(m, c);
    m.cuboid(col::BLUE.1, [-0.2, 0.35, 1.65], [0.35, 0.7, 0.2]);
    m.cuboid(SIGNAL_RED, [-0.2, -0.35, 1.65], [0.35, 0.7, 0.2]);
}

fn bus(m: &mut Model, c: [u8; 3]) {
    m.cuboid(c, [0.0, 0.0, 0.4], [12.0, 2.55, 2.8]);
    m.cuboid(WINDOW, [0.0, 0.0, 1.7], [11.4, 2.6, 0.9]);
    axles(m, &[-4.0, 4.0], 0.5, 2.4);
}

fn double_decker(m: &mut Model, c: [u8; 3]) {
    m.cuboid(c, [0.0, 0.0, 0.4], [11.0, 2.55, 3.9]);
    m.cuboid(WINDOW, [0.0, 0.0, 1.5], [10.6, 2.6, 0.8]);
    m.cuboid(WINDOW, [0.0, 0.0, 3.1], [10.6, 2.6, 0.8]);
    axles(m, &[-3.8, 3.8], 0.5, 2.4);
}

fn school_bus(m: &mut Model, c: [u8; 3]) {
    m.cuboid(c, [-0.6, 0.0, 0.45], [11.0, 2.45, 2.6]);
    m.cuboid(c, [5.5, 0.0, 0.45], [1.2, 2.3, 1.2]);
    m.cuboid(WINDOW, [-0.6, 0.0, 1.8], [10.6, 2.5, 0.8]);
    m.cuboid(col::BLACK.1, [-0.6, 0.0, 1.2], [11.05, 2.5, 0.15]);
    axles(m, &[-4.2, 4.3], 0.5, 2.3);
}

fn truck(m: &mut Model, c: [u8; 3]) {
    m.cuboid(shade(c, 0.85), [3.6, 0.0, 0.5], [2.2, 2.5, 2.6]);
    m.cuboid(WINDOW, [4.7, 0.0, 1.8], [0.1, 2.2, 1.0]);
    m.cuboid(c, [-1.2, 0.0, 0.7], [7.0, 2.55, 3.3]);
    axles(m, &[-3.9, -2.5, 3.6], 0.5, 2.4);
}

fn van(m: &mut Model, c: [u8; 3]) {
    m.cuboid(c, [0.0, 0.0, 0.35], [5.2, 2.0, 1.95]);
    m.cuboid(WINDOW, [2.6, 0.0, 1.35], [0.1, 1.8, 0.7]);
    axles(m, &[-1.8, 1.8], 0.35, 2.05);
}

fn pickup(m: &mut Model, c: [u8; 3]) {
    m.cuboid(c, [0.0, 0.0, 0.45], [5.4, 1.95, 0.7]);
    m.cuboid(WINDOW, [0.6, 0.0, 1.15], [2.0, 1.92, 0.4]);
    m.cuboid(c, [0.6, 0.0, 1.55], [1.9, 1.9, 0.35]);
    m.cuboid(DARK_METAL, [-1.5, 0.0, 1.15], [2.2, 1.7, 0.05]);
    axles(m, &[-1.75, 1.75], 0.4, 2.0);
}

fn fire_truck(m: &mut Model, c: [u8; 3]) {
    m.cuboid(c, [0.0, 0.0, 0.5], [10.0, 2.5, 2.4]);
    m.cuboid(WINDOW, [4.98, 0.0, 1.7], [0.1, 2.2, 1.0]);
    m.cuboid(METAL, [-0.5, 0.0, 2.9], [8.0, 0.8, 0.3]);
    m.cuboid(col::BLUE.1, [4.3, 0.0, 2.9], [0.3, 1.5, 0.2]);
    axles(m, &[-3.8, -2.5, 3.5], 0.55, 2.4);
}

fn ambulance(m: &mut Model, c: [u8; 3]) {
    m.cuboid(c, [2.4, 0.0, 0.4], [1.8, 2.1, 1.6]);
    m.cuboid(WINDOW, [3.0, 0.0, 1.4], [0.62, 2.12, 0.5]);
    m.cuboid(c, [-0.8, 0.0, 0.4], [4.6, 2.3, 2.4]);
    m.cuboid(SIGNAL_RED, [-0.8, 0.0, 1.2], [4.62, 2.32, 0.3]);
    m.cuboid(col::BLUE.1, [1.3, 0.0, 2.8], [0.3, 1.2, 0.2]);
    axles(m, &[-2.0, 2.2], 0.4, 2.1);
}

fn tanker(m: &mut Model, c: [u8; 3]) {
    m.cuboid(shade(c, 0.8), [4.0, 0.0, 0.5], [2.2, 2.5, 2.7]);
    m.cuboid(WINDOW, [5.1, 0.0, 1.9], [0.1, 2.2, 1.0]);
    m.cuboid(DARK_METAL, [-0.6, 0.0, 0.55], [8.5, 2.2, 0.4]);
    m.cylinder_x(c, [-1.0, 0.0, 2.15], 1.2, 7.0);
    axles(m, &[-4.0, -2.6, 4.0], 0.5, 2.4);
}

fn cement_mixer(m: &mut Model, c: [u8; 3]) {
    m.cuboid(shade(c, 0.85), [3.3, 0.0, 0.5], [2.0, 2.5, 2.7]);
    m.cuboid(WINDOW, [4.3, 0.0, 1.9], [0.1, 2.2, 1.0]);
    m.cuboid(DARK_METAL, [-0.8, 0.0, 0.55], [7.5, 2.2, 0.4]);
    m.push(
        crate::scene::Shape::Cylinder { radius: 1.2, half_height: 2.3 },
        [-1.0, 0.0, 2.4],
        [0.0, std::f32::consts::FRAC_PI_2 + 0.3, 0.0],
        c,
    );
    axles(m, &[-3.6, -2.3, 3.3], 0.5, 2.4);
}

fn garbage_truck(m: &mut Model, c: [u8; 3]) {
    m.cuboid(shade(c, 0.85), [3.4, 0.0, 0.5], [2.2, 2.5, 2.7]);
    m.cuboid(WINDOW, [4.5, 0.0, 1.9], [0.1, 2.2, 1.0]);
    m.cuboid(c, [-0.9, 0.0, 0.7], [6.5, 2.5, 3.0]);
    m.cuboid(shade(c, 0.7), [-4.6, 0.0, 0.6], [1.0, 2.4, 2.4]);
    axles(m, &[-3.4, -2.0, 3.4], 0.5, 2.4);
}

fn tram(m: &mut Model, c: [u8; 3]) {
    m.cuboid(c, [0.0, 0.0, 0.5], [18.0, 2.6, 2.9]);
    m.cuboid(WINDOW, [0.0, 0.0, 1.8], [17.2, 2.65, 1.0]);
    m.cuboid(DARK_METAL, [0.0, 0.0, 3.4], [1.6, 0.9, 0.5]);
    for x in [-6.0, 6.0] {
        m.cuboid(TYRE, [x, 0.0, 0.0], [2.5, 2.2, 0.5]);
    }
}

fn food_truck(m: &mut Model, c: [u8; 3]) {
    m.cuboid(c, [0.0, 0.0, 0.4], [6.0, 2.3, 2.6]);
    m.cuboid(WINDOW, [3.0, 0.0, 1.6], [0.1, 2.1, 0.9]);
    m.cuboid(DARK_METAL, [-0.6, -1.16, 1.5], [2.6, 0.05, 1.0]);
    m.tilted(col::WHITE.1, [-0.6, -1.6, 2.55], [2.8, 1.0, 0.06], [0.25, 0.0, 0.0]);
    m.cuboid(col::WHITE.1, [-0.5, 0.0, 3.0], [2.2, 0.2, 0.6]);
    axles(m, &[-2.0, 2.0], 0.4, 2.3);
}

fn camper_van(m: &mut Model, c: [u8; 3]) {
    m.cuboid(c, [0.0, 0.0, 0.4], [6.5, 2.3, 2.5]);
    m.cuboid(WINDOW, [0.0, 0.0, 1.7], [6.2, 2.32, 0.6]);
    m.cuboid(col::WHITE.1, [-0.8, 0.0, 2.9], [3.0, 1.8, 0.3]);
    axles(m, &[-2.2, 2.2], 0.4, 2.2);
}

fn tractor(m: &mut Model, c: [u8; 3]) {
    m.cylinder_y(TYRE, [-0.8, 0.0, 0.8], 0.8, 2.0);
    m.cylinder_y(TYRE, [1.3, 0.0, 0.45], 0.45, 1.7);
    m.cuboid(c, [1.0, 0.0, 0.7], [1.8, 0.9, 0.9]);
    m.cuboid(WINDOW, [-0.6, 0.0, 1.2], [1.4, 1.3, 1.3]);
    m.cuboid(c, [-0.6, 0.0, 2.5], [1.5, 1.4, 0.12]);
    m.cylinder(DARK_METAL, [1.5, 0.0, 1.6], 0.07, 1.1);
}

fn excavator(m: &mut Model, c: [u8; 3]) {
    for y in [-1.1, 1.1] {
        m.cuboid(TYRE, [0.0, y, 0.0], [4.0, 0.7, 0.8]);
    }
    m.cuboid(c, [0.0, 0.0, 0.8], [3.2, 2.6, 1.2]);
    m.cuboid(WINDOW, [0.9, -0.8, 2.0], [1.2, 1.0, 1.5]);
    m.tilted(c, [3.0, 0.0, 3.25], [3.9, 0.45, 0.5], [0.0, -0.7, 0.0]);
    m.tilted(c, [4.9, 0.0, 2.85], [3.4, 0.4, 0.4], [0.0, 1.33, 0.0]);
    m.cuboid(DARK_METAL, [5.4, 0.0, 0.3], [0.9, 1.0, 0.8]);
}

fn bulldozer(m: &mut Model, c: [u8; 3]) {
    for y in [-1.0, 1.0] {
        m.cuboid(TYRE, [0.0, y, 0.0], [3.6, 0.6, 0.9]);
    }
    m.cuboid(c, [-0.2, 0.0, 0.9], [2.6, 1.6, 1.2]);
    m.cuboid(WINDOW, [-0.6, 0.0, 2.1], [1.3, 1.3, 1.4]);
    m.cuboid(c, [-0.6, 0.0, 3.5], [1.4, 1.4, 0.12]);
    m.cuboid(c, [2.2, 0.0, 0.1], [0.3, 3.0, 1.2]);
}

fn forklift(m: &mut Model, c: [u8; 3]) {
    m.cuboid(c, [0.0, 0.0, 0.3], [2.2, 1.2, 1.0]);
    for y in [-0.35, 0.35] {
        m.cuboid(DARK_METAL, [1.25, y, 0.1], [0.12, 0.12, 3.0]);
    }
    m.cuboid(DARK_METAL, [1.9, 0.0, 0.1], [1.1, 0.8, 0.08]);
    m.cuboid(DARK_METAL, [-0.3, 0.0, 2.1], [1.4, 1.1, 0.08]);
    m.cuboid(c, [-0.9, 0.0, 1.3], [0.3, 1.1, 0.8]);
    axles(m, &[-0.7, 0.7], 0.3, 1.2);
}
