//! Things on flat roofs. Footprints stay modest (most under 8 m) so they fit on tower tops.

use std::f32::consts::{FRAC_PI_2, FRAC_PI_4};

use super::Footing::Land;
use super::Group::Rooftop;
use super::{Category, entry};
use crate::city::colours::detail::{DARK_METAL, SIGNAL_RED, STONE, WINDOW};
use crate::city::colours::{self as col, Named, shade};
use crate::city::model::Model;
use crate::scene::Placement::{Park, Roof, Square, Waterfront};
use crate::scene::Shape;

const TANKS: &[Named] = &[col::BROWN, col::SILVER, col::RED, col::WHITE, col::BLUE];
const MASTS: &[Named] = &[col::RED, col::WHITE, col::SILVER];
const DISHES: &[Named] = &[col::WHITE, col::SILVER, col::BLACK];
const PANELS: &[Named] = &[col::NAVY, col::BLACK];
const PADS: &[Named] = &[col::GREEN, col::ORANGE, col::BLUE, col::RED];
const CHIMNEYS: &[Named] = &[col::RED, col::WHITE, col::SILVER, col::BLACK];
const UNITS: &[Named] = &[col::WHITE, col::SILVER, col::BLUE];
const FRAMES: &[Named] = &[col::WHITE, col::GREEN, col::TEAL];
const DOMES: &[Named] = &[col::WHITE, col::SILVER, col::YELLOW];
const CHOPPERS: &[Named] = &[col::RED, col::YELLOW, col::BLUE, col::WHITE, col::BLACK];
const FLAGS: &[Named] = &[col::RED, col::BLUE, col::GREEN, col::YELLOW, col::WHITE];

#[rustfmt::skip]
pub(super) const ENTRIES: &[Category] = &[
    entry("water tower", Rooftop, Land, &[Roof], TANKS, [0.8, 1.2], 1.5, false, water_tower),
    entry("radio mast", Rooftop, Land, &[Roof], MASTS, [0.9, 1.2], 1.0, false, radio_mast),
    entry("satellite dish", Rooftop, Land, &[Roof], DISHES, [2.0, 2.4], 1.2, false, satellite_dish),
    entry("solar panels", Rooftop, Land, &[Roof], PANELS, [1.4, 1.7], 1.2, false, solar_panels),
    entry("helipad", Rooftop, Land, &[Roof], PADS, [0.85, 1.15], 0.7, false, helipad),
    entry("chimney", Rooftop, Land, &[Roof], CHIMNEYS, [0.9, 1.3], 1.0, false, chimney),
    entry("air conditioner", Rooftop, Land, &[Roof], UNITS, [1.25, 1.6], 1.2, false, air_conditioner),
    entry("greenhouse", Rooftop, Land, &[Roof, Park], FRAMES, [0.9, 1.3], 0.7, true, greenhouse),
    entry("radar dome", Rooftop, Land, &[Roof, Waterfront], DOMES, [0.9, 1.3], 0.6, true, radar_dome),
    entry("helicopter", Rooftop, Land, &[Roof, Square], CHOPPERS, [0.9, 1.1], 0.6, false, helicopter),
    entry("flag pole", Rooftop, Land, &[Roof, Square, Park], FLAGS, [0.95, 1.2], 1.0, false, flag_pole),
];

fn water_tower(m: &mut Model, c: [u8; 3]) {
    for (x, y) in [(-1.6, -1.6), (-1.6, 1.6), (1.6, -1.6), (1.6, 1.6)] {
        m.cylinder(DARK_METAL, [x, y, 0.0], 0.15, 5.0);
    }
    m.cylinder(c, [0.0, 0.0, 5.0], 2.2, 3.5);
    m.cone(shade(c, 0.75), [0.0, 0.0, 8.5], 2.4, 1.3);
}

fn radio_mast(m: &mut Model, c: [u8; 3]) {
    m.cuboid(c, [0.0, 0.0, 0.0], [1.6, 1.6, 14.0]);
    m.cuboid(c, [0.0, 0.0, 8.0], [4.0, 0.4, 0.4]);
    m.cuboid(c, [0.0, 0.0, 11.0], [0.4, 4.0, 0.4]);
    m.ball(SIGNAL_RED, [0.0, 0.0, 14.3], 0.5);
}

fn satellite_dish(m: &mut Model, c: [u8; 3]) {
    m.cylinder(DARK_METAL, [0.0, 0.0, 0.0], 0.25, 1.4);
    m.push(Shape::Cylinder { radius: 1.6, half_height: 0.2 }, [0.0, 0.0, 2.25], [0.0, -0.8, 0.0], c);
    m.ball(DARK_METAL, [-0.65, 0.0, 2.88], 0.25);
}

fn solar_panels(m: &mut Model, c: [u8; 3]) {
    for x in [-2.0, 2.0] {
        m.cuboid(DARK_METAL, [x, 0.0, 0.0], [0.15, 7.0, 0.3]);
    }
    for y in [-2.4, 0.0, 2.4] {
        m.tilted(c, [0.0, y, 0.77], [5.0, 1.8, 0.08], [0.5, 0.0, 0.0]);
    }
}

fn helipad(m: &mut Model, c: [u8; 3]) {
    m.cylinder(c, [0.0, 0.0, 0.0], 7.0, 0.3);
    for x in [-1.6, 1.6] {
        m.cuboid(col::WHITE.1, [x, 0.0, 0.3], [0.8, 5.0, 0.04]);
    }
    m.cuboid(col::WHITE.1, [0.0, 0.0, 0.3], [2.4, 0.8, 0.04]);
}

fn chimney(m: &mut Model, c: [u8; 3]) {
    m.cuboid(shade(c, 0.8), [0.0, 0.0, 0.0], [2.2, 2.2, 1.0]);
    m.cylinder(c, [0.0, 0.0, 0.0], 0.9, 7.0);
    m.cylinder(shade(c, 0.6), [0.0, 0.0, 6.8], 1.1, 0.5);
}

fn air_conditioner(m: &mut Model, c: [u8; 3]) {
    m.cuboid(c, [0.0, 0.0, 0.0], [3.0, 2.0, 1.6]);
    for x in [-0.7, 0.7] {
        m.cylinder(DARK_METAL, [x, 0.0, 1.6], 0.6, 0.12);
    }
}

/// Glass tinted towards the frame colour, so the colour name describes what the camera sees.
fn tinted_glass(c: [u8; 3]) -> [u8; 3] {
    let glass = [200, 225, 220];
    [0, 1, 2].map(|k| ((c[k] as u16 + 2 * glass[k] as u16) / 3) as u8)
}

fn greenhouse(m: &mut Model, c: [u8; 3]) {
    let g = tinted_glass(c);
    m.cuboid(c, [0.0, 0.0, 0.0], [6.0, 4.0, 0.3]);
    m.cuboid(g, [0.0, 0.0, 0.3], [6.0, 4.0, 2.2]);
    // A square prism turned 45 degrees about x: its upper half is a closed gable roof.
    let side = 4.0 / 2f32.sqrt();
    m.tilted(g, [0.0, 0.0, 2.5], [6.0, side, side], [FRAC_PI_4, 0.0, 0.0]);
}

fn radar_dome(m: &mut Model, c: [u8; 3]) {
    m.cylinder(shade(c, 0.75), [0.0, 0.0, 0.0], 2.5, 2.0);
    m.ball(c, [0.0, 0.0, 4.3], 2.8);
}

fn helicopter(m: &mut Model, c: [u8; 3]) {
    for y in [-0.9, 0.9] {
        m.cuboid(DARK_METAL, [0.0, y, 0.0], [3.0, 0.12, 0.5]);
    }
    m.cuboid(c, [0.0, 0.0, 0.5], [3.5, 1.7, 1.6]);
    m.ball(WINDOW, [1.8, 0.0, 1.3], 0.8);
    m.cuboid(c, [-3.8, 0.0, 1.3], [4.5, 0.35, 0.4]);
    m.cuboid(c, [-5.8, 0.0, 1.3], [0.8, 0.12, 1.2]);
    m.cylinder(DARK_METAL, [0.0, 0.0, 2.1], 0.12, 0.4);
    for yaw in [0.0, FRAC_PI_2] {
        m.tilted(DARK_METAL, [0.0, 0.0, 2.53], [10.0, 0.3, 0.06], [0.0, 0.0, yaw]);
    }
}

fn flag_pole(m: &mut Model, c: [u8; 3]) {
    m.cuboid(STONE, [0.0, 0.0, 0.0], [2.4, 2.4, 1.2]);
    m.cylinder(col::SILVER.1, [0.0, 0.0, 0.0], 0.25, 12.0);
    m.cuboid(c, [2.2, 0.0, 9.2], [4.0, 0.25, 2.6]);
    m.ball(col::GOLD.1, [0.0, 0.0, 12.2], 0.45);
}
