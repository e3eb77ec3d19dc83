//! Trees: a trunk and one or two crowns. Parks are filled with these on top of the scene's
//! object budget, so they are both scenery and targets ("the red maple tree").

use super::Footing::Land;
use super::Group::Tree;
use super::{Category, entry};
use crate::city::colours::detail::{BIRCH_BARK, TRUNK};
use crate::city::colours::{self as col, Named, shade};
use crate::city::model::Model;
use crate::scene::Placement::{Park, Square, Waterfront};

const BROADLEAF: &[Named] = &[col::LEAF_GREEN, col::DARK_GREEN, col::LIGHT_GREEN];
const CONIFER: &[Named] = &[col::DARK_GREEN, col::LEAF_GREEN];
const PALMS: &[Named] = &[col::LEAF_GREEN, col::LIME];
const BIRCHES: &[Named] = &[col::LIGHT_GREEN, col::AUTUMN_YELLOW];
const CYPRESSES: &[Named] = &[col::DARK_GREEN];
const MAPLES: &[Named] = &[col::AUTUMN_RED, col::AUTUMN_ORANGE, col::AUTUMN_YELLOW, col::LEAF_GREEN];

#[rustfmt::skip]
pub(super) const ENTRIES: &[Category] = &[
    entry("oak tree", Tree, Land, &[Park, Square], BROADLEAF, [0.8, 1.3], 1.0, false, oak),
    entry("pine tree", Tree, Land, &[Park], CONIFER, [0.8, 1.4], 1.0, false, pine),
    entry("palm tree", Tree, Land, &[Park, Square, Waterfront], PALMS, [1.0, 1.3], 0.8, false, palm),
    entry("birch tree", Tree, Land, &[Park], BIRCHES, [0.8, 1.3], 0.8, true, birch),
    entry("cypress tree", Tree, Land, &[Park, Square], CYPRESSES, [1.1, 1.4], 0.6, false, cypress),
    entry("maple tree", Tree, Land, &[Park, Square], MAPLES, [0.8, 1.3], 0.8, false, maple),
];

fn oak(m: &mut Model, c: [u8; 3]) {
    m.cylinder(TRUNK, [0.0, 0.0, 0.0], 0.35, 3.5);
    m.ball(c, [0.0, 0.0, 5.8], 3.0);
    m.ball(shade(c, 0.85), [1.2, 0.8, 5.0], 2.2);
}

fn pine(m: &mut Model, c: [u8; 3]) {
    m.cylinder(TRUNK, [0.0, 0.0, 0.0], 0.3, 2.0);
    m.cone(c, [0.0, 0.0, 1.5], 2.6, 5.5);
    m.cone(shade(c, 0.9), [0.0, 0.0, 5.0], 1.8, 4.0);
}

fn palm(m: &mut Model, c: [u8; 3]) {
    m.cylinder(TRUNK, [0.0, 0.0, 0.0], 0.35, 8.0);
    m.ball(c, [0.0, 0.0, 8.0], 1.1);
    for k in 0..5 {
        let a = k as f32 * std::f32::consts::TAU / 5.0;
        m.tilted(c, [1.8 * a.cos(), 1.8 * a.sin(), 7.8], [3.8, 1.2, 0.35], [0.0, 0.35, a]);
    }
}

fn birch(m: &mut Model, c: [u8; 3]) {
    m.cylinder(BIRCH_BARK, [0.0, 0.0, 0.0], 0.22, 5.5);
    m.ball(c, [0.0, 0.0, 6.5], 1.9);
    m.ball(shade(c, 0.9), [0.3, -0.5, 8.0], 1.5);
}

fn cypress(m: &mut Model, c: [u8; 3]) {
    m.cylinder(TRUNK, [0.0, 0.0, 0.0], 0.25, 1.0);
    m.cone(c, [0.0, 0.0, 0.6], 1.1, 9.0);
}

fn maple(m: &mut Model, c: [u8; 3]) {
    m.cylinder(TRUNK, [0.0, 0.0, 0.0], 0.35, 3.0);
    m.ball(c, [0.0, 0.0, 5.8], 3.3);
    m.ball(shade(c, 0.85), [-1.3, 0.6, 6.6], 2.4);
}
