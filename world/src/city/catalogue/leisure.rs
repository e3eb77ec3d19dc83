//! Park and square attractions, monuments and sculptures, plus the two tallest landmarks a park
//! or square can hold (a tower crane on a building site, a wind turbine).

use std::f32::consts::{FRAC_PI_2, FRAC_PI_4, PI, TAU};

use super::Footing::Land;
use super::Group::Leisure;
use super::{Category, entry};
use crate::city::colours::detail::{CANVAS, DARK_METAL, STONE, WATER, WINDOW, WOOD};
use crate::city::colours::{self as col, Named, shade};
use crate::city::model::Model;
use crate::scene::Placement::{Park, Square, Waterfront};
use crate::scene::Shape;

const FOUNTAINS: &[Named] = &[col::WHITE, col::GOLD, col::TEAL, col::PINK];
const STATUES: &[Named] = &[col::GOLD, col::BRONZE, col::WHITE, col::GREEN];
const PAVILIONS: &[Named] = &[col::WHITE, col::GREEN, col::RED, col::BROWN];
const PLAY: &[Named] = &[col::RED, col::YELLOW, col::BLUE, col::GREEN, col::ORANGE, col::PURPLE];
const SWINGS: &[Named] = &[col::RED, col::BLUE, col::YELLOW, col::GREEN];
const TENTS: &[Named] = &[col::ORANGE, col::GREEN, col::BLUE, col::RED, col::YELLOW];
const BALLOONS: &[Named] = &[col::RED, col::YELLOW, col::ORANGE, col::PURPLE, col::BLUE, col::PINK, col::GREEN];
const TABLES: &[Named] = &[col::RED, col::GREEN, col::BROWN, col::BLUE];
const RIDES: &[Named] = &[col::RED, col::PINK, col::YELLOW, col::BLUE, col::PURPLE];
const WHEELS: &[Named] = &[col::WHITE, col::RED, col::BLUE, col::YELLOW];
const MILLS: &[Named] = &[col::WHITE, col::RED, col::BROWN];
const OBELISKS: &[Named] = &[col::WHITE, col::GOLD, col::BLACK];
const TOWERS: &[Named] = &[col::RED, col::WHITE, col::BLUE, col::YELLOW];
const STALLS: &[Named] = &[col::RED, col::GREEN, col::BLUE, col::YELLOW, col::ORANGE];
const PARASOLS: &[Named] = &[col::RED, col::YELLOW, col::BLUE, col::GREEN, col::WHITE, col::ORANGE];
const CASTLES: &[Named] = &[col::RED, col::BLUE, col::PINK, col::GREEN, col::PURPLE];
const STAGES: &[Named] = &[col::RED, col::BLUE, col::BLACK, col::WHITE];
const RAMPS: &[Named] = &[col::ORANGE, col::BLUE, col::RED, col::PURPLE];
const GOALS: &[Named] = &[col::WHITE, col::YELLOW];
const GLOBES: &[Named] = &[col::SILVER, col::GOLD, col::BLUE, col::GREEN];
const ROCKETS: &[Named] = &[col::WHITE, col::RED, col::SILVER];
const CRANES: &[Named] = &[col::YELLOW, col::ORANGE, col::RED, col::WHITE];
const TURBINES: &[Named] = &[col::WHITE, col::SILVER];

#[rustfmt::skip]
pub(super) const ENTRIES: &[Category] = &[
    entry("fountain", Leisure, Land, &[Park, Square], FOUNTAINS, [0.8, 1.3], 1.2, false, fountain),
    entry("statue", Leisure, Land, &[Park, Square], STATUES, [1.1, 1.5], 1.2, false, statue),
    entry("gazebo", Leisure, Land, &[Park], PAVILIONS, [0.9, 1.2], 1.0, false, gazebo),
    entry("playground slide", Leisure, Land, &[Park], PLAY, [1.6, 1.9], 1.0, false, playground_slide),
    entry("swing set", Leisure, Land, &[Park], SWINGS, [2.0, 2.3], 0.8, false, swing_set),
    entry("tent", Leisure, Land, &[Park, Square], TENTS, [1.0, 1.4], 1.0, false, tent),
    entry("hot-air balloon", Leisure, Land, &[Park, Square], BALLOONS, [0.8, 1.15], 0.6, false, hot_air_balloon),
    entry("picnic shelter", Leisure, Land, &[Park], TABLES, [1.0, 1.3], 1.0, false, picnic_shelter),
    entry("carousel", Leisure, Land, &[Park, Square], RIDES, [0.9, 1.2], 0.5, true, carousel),
    entry("ferris wheel", Leisure, Land, &[Park, Square], WHEELS, [0.8, 1.1], 0.3, false, ferris_wheel),
    entry("windmill", Leisure, Land, &[Park], MILLS, [0.9, 1.2], 0.4, true, windmill),
    entry("obelisk", Leisure, Land, &[Square, Park], OBELISKS, [0.8, 1.2], 0.6, false, obelisk),
    entry("clock tower", Leisure, Land, &[Square], TOWERS, [0.9, 1.2], 0.5, false, clock_tower),
    entry("market stall", Leisure, Land, &[Square, Park], STALLS, [1.5, 1.7], 1.0, false, market_stall),
    entry("parasol", Leisure, Land, &[Square, Park, Waterfront], PARASOLS, [2.2, 2.5], 1.0, false, parasol),
    entry("bouncy castle", Leisure, Land, &[Park], CASTLES, [0.9, 1.3], 0.5, true, bouncy_castle),
    entry("stage", Leisure, Land, &[Square, Park], STAGES, [0.9, 1.2], 0.4, false, stage),
    entry("skate ramp", Leisure, Land, &[Park, Square], RAMPS, [1.0, 1.3], 0.8, false, skate_ramp),
    entry("soccer goal", Leisure, Land, &[Park], GOALS, [1.0, 1.0], 0.6, false, soccer_goal),
    entry("globe sculpture", Leisure, Land, &[Square, Park], GLOBES, [0.8, 1.3], 0.5, true, globe_sculpture),
    entry("rocket sculpture", Leisure, Land, &[Square, Park], ROCKETS, [0.8, 1.2], 0.4, false, rocket_sculpture),
    entry("tower crane", Leisure, Land, &[Square, Waterfront], CRANES, [0.8, 1.1], 0.4, false, tower_crane),
    entry("wind turbine", Leisure, Land, &[Park, Waterfront], TURBINES, [0.8, 1.15], 0.4, false, wind_turbine),
];

/// A colour that stands out against `c` for trim.
fn contrast(c: [u8; 3]) -> [u8; 3] {
    if c == col::WHITE.1 || c == col::YELLOW.1 || c == col::SILVER.1 { col::RED.1 } else { col::WHITE.1 }
}

/// A straight beam of `width` between two points in the `x`-`z` plane at height-lateral `y`.
fn strut_xz(m: &mut Model, c: [u8; 3], from: [f32; 2], to: [f32; 2], y: f32, width: f32) {
    let (dx, dz) = (to[0] - from[0], to[1] - from[1]);
    let len = (dx * dx + dz * dz).sqrt();
    // Ry(pitch) turns the box's local z onto (sin pitch, 0, cos pitch).
    let pitch = dx.atan2(dz);
    let center = [(from[0] + to[0]) * 0.5, y, (from[1] + to[1]) * 0.5];
    m.tilted(c, center, [width, width, len], [0.0, pitch, 0.0]);
}

/// Lifts a tilted beam from the ground so its lowest corner is exactly at `z = 0`.
fn grounded_strut(m: &mut Model, c: [u8; 3], foot_x: f32, top: [f32; 2], y: f32, width: f32) {
    strut_xz(m, c, [foot_x, 0.0], top, y, width);
    let last = m.parts.len() - 1;
    let pitch = m.parts[last].rot[1];
    let lift = 0.5 * width * pitch.sin().abs();
    m.parts[last].center[2] += lift;
}

fn fountain(m: &mut Model, c: [u8; 3]) {
    m.cylinder(c, [0.0, 0.0, 0.0], 3.5, 0.6);
    m.cylinder(WATER, [0.0, 0.0, 0.6], 3.2, 0.05);
    m.cylinder(STONE, [0.0, 0.0, 0.6], 0.4, 1.9);
    m.cylinder(c, [0.0, 0.0, 2.5], 1.4, 0.3);
    m.ball(WATER, [0.0, 0.0, 3.2], 0.45);
}

fn statue(m: &mut Model, c: [u8; 3]) {
    m.cuboid(STONE, [0.0, 0.0, 0.0], [2.2, 2.2, 2.0]);
    m.cylinder(c, [0.0, 0.0, 2.0], 0.5, 2.3);
    m.ball(c, [0.0, 0.0, 4.7], 0.4);
    m.tilted(c, [0.5, 0.0, 4.6], [0.25, 0.25, 1.4], [0.0, 0.5, 0.0]);
}

fn gazebo(m: &mut Model, c: [u8; 3]) {
    m.cylinder(shade(c, 0.8), [0.0, 0.0, 0.0], 3.5, 0.4);
    for k in 0..6 {
        let a = k as f32 * TAU / 6.0;
        m.cylinder(col::WHITE.1, [3.0 * a.cos(), 3.0 * a.sin(), 0.4], 0.12, 2.6);
    }
    m.cone(c, [0.0, 0.0, 3.0], 4.0, 1.8);
    m.ball(c, [0.0, 0.0, 4.9], 0.25);
}

fn playground_slide(m: &mut Model, c: [u8; 3]) {
    for (x, y) in [(-0.75, -0.75), (-0.75, 0.75), (0.75, -0.75), (0.75, 0.75)] {
        m.cuboid(c, [x, y, 0.0], [0.15, 0.15, 2.8]);
    }
    m.cuboid(shade(c, 0.8), [0.0, 0.0, 1.8], [1.6, 1.6, 0.15]);
    m.cone(contrast(c), [0.0, 0.0, 2.8], 1.3, 1.0);
    m.tilted(c, [2.3, 0.0, 0.95], [3.45, 0.7, 0.1], [0.0, 0.516, 0.0]);
    m.tilted(DARK_METAL, [-1.2, 0.0, 0.93], [1.97, 0.6, 0.1], [0.0, -1.15, 0.0]);
}

fn swing_set(m: &mut Model, c: [u8; 3]) {
    let lean: f32 = 0.3;
    let (half_len, half_w) = (1.45, 0.1);
    let z = half_len * lean.cos() + half_w * lean.sin();
    for x in [-1.8, 1.8] {
        for (y, roll) in [(0.42, lean), (-0.42, -lean)] {
            m.tilted(c, [x, y, z], [0.2, 0.2, 2.9], [roll, 0.0, 0.0]);
        }
    }
    m.cylinder_x(col::SILVER.1, [0.0, 0.0, 2.8], 0.15, 4.0);
    for x in [-0.7, 0.7] {
        m.cuboid(DARK_METAL, [x, 0.0, 0.6], [0.08, 0.08, 2.2]);
        m.cuboid(shade(c, 0.7), [x, 0.0, 0.5], [0.7, 0.45, 0.12]);
    }
}

fn tent(m: &mut Model, c: [u8; 3]) {
    m.cuboid(shade(c, 0.6), [0.0, 0.0, 0.0], [4.2, 3.4, 0.05]);
    // Each side is a slab from the ridge (y = 0, z = 2) down to an eave (|y| = 1.5, z = 0).
    let a = (2.0f32).atan2(1.5);
    let z = 1.25 * a.sin() + 0.03 * a.cos();
    m.tilted(c, [0.0, 0.75, z], [4.0, 2.5, 0.06], [-a, 0.0, 0.0]);
    m.tilted(c, [0.0, -0.75, z], [4.0, 2.5, 0.06], [a, 0.0, 0.0]);
}

fn hot_air_balloon(m: &mut Model, c: [u8; 3]) {
    m.cuboid(col::BROWN.1, [0.0, 0.0, 0.0], [1.6, 1.6, 1.1]);
    // The skirt is a cone turned upside down, apex just above the basket.
    m.push(Shape::Cone { radius: 3.0, half_height: 1.75 }, [0.0, 0.0, 3.85], [PI, 0.0, 0.0], shade(c, 0.8));
    m.ball(c, [0.0, 0.0, 9.6], 5.5);
}

fn picnic_shelter(m: &mut Model, c: [u8; 3]) {
    for (x, y) in [(-2.2, -1.7), (-2.2, 1.7), (2.2, -1.7), (2.2, 1.7)] {
        m.cuboid(WOOD, [x, y, 0.0], [0.3, 0.3, 2.7]);
    }
    m.cuboid(WOOD, [0.0, 0.0, 0.0], [2.4, 1.0, 0.8]);
    // Two roof slabs from the ridge (z = 4.2) down to the eaves (|y| = 2.4, z = 2.6).
    let a = (1.6f32).atan2(2.4);
    let len = (1.6f32 * 1.6 + 2.4 * 2.4).sqrt();
    let z = 2.6 + 0.8 + 0.075 * a.cos();
    m.tilted(c, [0.0, 1.2, z], [5.2, len, 0.15], [-a, 0.0, 0.0]);
    m.tilted(c, [0.0, -1.2, z], [5.2, len, 0.15], [a, 0.0, 0.0]);
}

fn carousel(m: &mut Model, c: [u8; 3]) {
    m.cylinder(STONE, [0.0, 0.0, 0.0], 5.0, 0.5);
    m.cylinder(c, [0.0, 0.0, 0.5], 0.7, 3.8);
    m.cylinder(shade(c, 0.8), [0.0, 0.0, 3.8], 5.5, 0.5);
    m.cone(c, [0.0, 0.0, 4.3], 5.5, 2.0);
    for k in 0..6 {
        let a = k as f32 * TAU / 6.0;
        m.tilted(col::WHITE.1, [3.8 * a.cos(), 3.8 * a.sin(), 1.4], [1.2, 0.35, 0.8], [0.0, 0.0, a + FRAC_PI_2]);
    }
}

fn ferris_wheel(m: &mut Model, c: [u8; 3]) {
    let hub = 13.0;
    for y in [-1.5, 1.5] {
        grounded_strut(m, shade(c, 0.75), -5.0, [0.0, hub], y, 0.5);
        grounded_strut(m, shade(c, 0.75), 5.0, [0.0, hub], y, 0.5);
    }
    m.cylinder_y(c, [0.0, 0.0, hub], 11.0, 0.5);
    m.cylinder_y(DARK_METAL, [0.0, 0.0, hub], 1.0, 3.4);
    for k in 0..8 {
        let a = k as f32 * TAU / 8.0 + FRAC_PI_4 * 0.5;
        let gondola = if k % 2 == 0 { contrast(c) } else { col::YELLOW.1 };
        m.cuboid(gondola, [10.5 * a.cos(), 0.0, hub + 10.5 * a.sin() - 1.6], [1.6, 2.0, 1.6]);
    }
}

fn windmill(m: &mut Model, c: [u8; 3]) {
    m.cylinder(c, [0.0, 0.0, 0.0], 3.0, 8.0);
    m.cone(shade(c, 0.6), [0.0, 0.0, 8.0], 3.4, 3.0);
    let hub = [3.4, 0.0, 9.5];
    m.ball(DARK_METAL, [3.3, 0.0, 9.5], 0.5);
    for k in 0..4 {
        let a = FRAC_PI_4 + k as f32 * FRAC_PI_2;
        let center = [hub[0], hub[1] - 3.7 * a.sin(), hub[2] + 3.7 * a.cos()];
        m.tilted(CANVAS, center, [0.3, 1.6, 7.0], [a, 0.0, 0.0]);
    }
}

fn obelisk(m: &mut Model, c: [u8; 3]) {
    m.cuboid(STONE, [0.0, 0.0, 0.0], [3.2, 3.2, 1.0]);
    m.cuboid(c, [0.0, 0.0, 1.0], [1.8, 1.8, 14.0]);
    m.cone(shade(c, 0.85), [0.0, 0.0, 15.0], 1.27, 2.0);
}

fn clock_tower(m: &mut Model, c: [u8; 3]) {
    m.cuboid(c, [0.0, 0.0, 0.0], [4.0, 4.0, 16.0]);
    m.cylinder_x(col::WHITE.1, [0.0, 0.0, 13.0], 1.3, 4.2);
    m.cylinder_y(col::WHITE.1, [0.0, 0.0, 13.0], 1.3, 4.2);
    m.cone(shade(c, 0.6), [0.0, 0.0, 16.0], 3.2, 4.0);
    m.ball(col::GOLD.1, [0.0, 0.0, 20.1], 0.3);
}

fn market_stall(m: &mut Model, c: [u8; 3]) {
    m.cuboid(shade(c, 0.7), [0.0, 0.0, 0.0], [3.0, 1.5, 0.9]);
    for (x, y) in [(-1.45, -0.7), (-1.45, 0.7), (1.45, -0.7), (1.45, 0.7)] {
        m.cuboid(DARK_METAL, [x, y, 0.0], [0.1, 0.1, 2.4]);
    }
    m.tilted(c, [0.0, 0.0, 2.5], [3.4, 2.0, 0.08], [0.15, 0.0, 0.0]);
}

fn parasol(m: &mut Model, c: [u8; 3]) {
    m.cylinder(DARK_METAL, [0.0, 0.0, 0.0], 0.35, 0.1);
    m.cylinder(col::SILVER.1, [0.0, 0.0, 0.0], 0.06, 2.6);
    m.cone(c, [0.0, 0.0, 2.2], 1.6, 0.7);
}

fn bouncy_castle(m: &mut Model, c: [u8; 3]) {
    let trim = if c == col::BLUE.1 { col::YELLOW.1 } else { col::BLUE.1 };
    m.cuboid(c, [0.0, 0.0, 0.0], [5.0, 5.0, 1.2]);
    m.cuboid(c, [0.0, -2.15, 1.2], [5.0, 0.7, 2.2]);
    for (x, y) in [(-2.3, -2.3), (-2.3, 2.3), (2.3, -2.3), (2.3, 2.3)] {
        m.cylinder(col::YELLOW.1, [x, y, 0.0], 0.7, 3.6);
        m.cone(trim, [x, y, 3.6], 0.8, 1.2);
    }
}

fn stage(m: &mut Model, c: [u8; 3]) {
    m.cuboid(DARK_METAL, [0.0, 0.0, 0.0], [10.0, 6.0, 1.2]);
    m.cuboid(shade(c, 0.7), [0.0, -2.85, 1.2], [10.0, 0.3, 4.8]);
    for (x, y) in [(-4.8, -2.8), (-4.8, 2.8), (4.8, -2.8), (4.8, 2.8)] {
        m.cylinder(DARK_METAL, [x, y, 1.2], 0.15, 4.8);
    }
    m.cuboid(c, [0.0, 0.0, 6.0], [10.6, 6.6, 0.4]);
    for x in [-4.3, 4.3] {
        m.cuboid(col::BLACK.1, [x, 2.3, 1.2], [1.0, 1.0, 2.0]);
    }
}

fn skate_ramp(m: &mut Model, c: [u8; 3]) {
    m.cuboid(shade(c, 0.75), [-1.5, 0.0, 0.0], [3.0, 6.0, 3.0]);
    // A quarter pipe approximated by one slab from the deck edge (x = 0, z = 3) to the ground.
    let a = (3.0f32).atan2(4.0);
    let z = 2.5 * a.sin() + 0.15 * a.cos();
    m.tilted(c, [2.0, 0.0, z], [5.0, 6.0, 0.3], [0.0, a, 0.0]);
    m.cuboid(col::SILVER.1, [-2.9, 0.0, 3.0], [0.2, 6.0, 1.0]);
}

fn soccer_goal(m: &mut Model, c: [u8; 3]) {
    let net = [215, 215, 210];
    for y in [-3.66, 3.66] {
        m.cylinder(c, [0.0, y, 0.0], 0.08, 2.44);
        m.cuboid(net, [-0.75, y, 0.0], [1.5, 0.03, 2.4]);
    }
    m.cylinder_y(c, [0.0, 0.0, 2.44], 0.08, 7.48);
    m.cuboid(net, [-1.5, 0.0, 0.0], [0.03, 7.32, 2.4]);
    m.cuboid(net, [-0.75, 0.0, 2.37], [1.5, 7.32, 0.03]);
}

fn globe_sculpture(m: &mut Model, c: [u8; 3]) {
    m.cylinder(STONE, [0.0, 0.0, 0.0], 1.5, 2.0);
    m.ball(c, [0.0, 0.0, 4.7], 2.8);
    m.push(Shape::Cylinder { radius: 3.5, half_height: 0.08 }, [0.0, 0.0, 4.7], [0.0, 0.4, 0.0], col::GOLD.1);
}

fn rocket_sculpture(m: &mut Model, c: [u8; 3]) {
    for k in 0..4 {
        let a = k as f32 * FRAC_PI_2;
        m.tilted(shade(c, 0.8), [1.5 * a.cos(), 1.5 * a.sin(), 1.3], [2.2, 0.15, 2.6], [0.0, 0.0, a]);
    }
    m.cylinder(c, [0.0, 0.0, 0.0], 1.2, 9.0);
    m.cone(contrast(c), [0.0, 0.0, 9.0], 1.2, 3.5);
    m.ball(WINDOW, [1.0, 0.0, 6.5], 0.5);
}

fn tower_crane(m: &mut Model, c: [u8; 3]) {
    m.cuboid(STONE, [0.0, 0.0, 0.0], [4.0, 4.0, 1.0]);
    m.cuboid(c, [0.0, 0.0, 1.0], [1.8, 1.8, 30.0]);
    m.cuboid(c, [7.0, 0.0, 31.0], [30.0, 1.2, 1.5]);
    m.cuboid(STONE, [-6.5, 0.0, 29.3], [3.0, 2.4, 2.0]);
    m.cuboid(WINDOW, [1.6, 0.0, 29.0], [2.2, 2.0, 2.0]);
    m.cuboid(DARK_METAL, [16.0, 0.0, 19.0], [0.15, 0.15, 12.0]);
    m.cuboid(shade(c, 0.7), [16.0, 0.0, 18.2], [0.8, 0.8, 0.8]);
}

fn wind_turbine(m: &mut Model, c: [u8; 3]) {
    m.cylinder(shade(c, 0.9), [0.0, 0.0, 0.0], 1.0, 4.0);
    m.cylinder(c, [0.0, 0.0, 0.0], 0.7, 20.0);
    m.cuboid(c, [0.4, 0.0, 20.0], [3.0, 1.4, 1.4]);
    let hub = [2.1, 0.0, 20.7];
    m.ball(shade(c, 0.8), hub, 0.6);
    for k in 0..3 {
        let a = 0.3 + k as f32 * TAU / 3.0;
        let center = [hub[0], hub[1] - 5.6 * a.sin(), hub[2] + 5.6 * a.cos()];
        m.tilted(c, center, [0.3, 1.0, 10.0], [a, 0.0, 0.0]);
    }
}
