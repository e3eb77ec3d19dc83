//! The object catalogue: every kind of thing a drone can be sent to.
//!
//! A [`Category`] pairs a name with a small builder function (a few primitives at real-world
//! size), a uniform scale range, a palette of named colours and the places it may stand. Sizes are
//! chosen for the 64x64 cameras: at 50 m one pixel spans about 1.6 m, so every category is scaled
//! (and thin parts thickened) until it covers at least 4 pixels from 20-50 m in nearly every view
//! (see the `visibility` test). Cars, benches and traffic cones are therefore larger than life.
//!
//! A fixed subset is marked `held_out`: those categories are still placed in every scene (so the
//! world looks the same), but episode generation must never pick them as targets for training,
//! which lets evaluation ask for objects the policy has never been told to find.

mod harbour;
mod leisure;
mod rooftop;
mod street;
mod trees;
mod vehicles;
#[cfg(test)]
mod visibility;

use std::sync::OnceLock;

use super::colours::Named;
use super::model::Model;
use crate::scene::Placement;

/// Broad family of a category, for summaries and for instructions that speak loosely
/// ("the vehicle", "the tree").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Group {
    Vehicle,
    StreetFurniture,
    Rooftop,
    Leisure,
    Tree,
    Harbour,
}

/// How an object meets the surface it is placed on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Footing {
    /// Stands on land: sidewalks along streets, roofs, parks, squares, quays.
    Land,
    /// Drives: in streets it goes on the carriageway, aligned with a lane.
    Road,
    /// Floats: at the waterfront it goes on the water, never on the quay.
    Water,
}

/// One catalogue entry.
#[derive(Debug, Clone, Copy)]
pub struct Category {
    pub name: &'static str,
    pub group: Group,
    pub footing: Footing,
    /// Where it may be placed; never empty.
    pub placements: &'static [Placement],
    /// Colours it comes in; the first element of each pair names the instance's colour.
    pub palette: &'static [Named],
    /// Uniform scale range applied to the model (1 = the builder's nominal real-world size).
    pub scale: [f32; 2],
    /// Relative frequency when filling a scene with objects.
    pub weight: f32,
    /// Never a target in training episodes.
    pub held_out: bool,
    /// Appends the model's parts at scale 1, main colour given.
    pub build: fn(&mut Model, [u8; 3]),
}

impl Category {
    /// The model in the given main colour.
    pub fn model(&self, color: [u8; 3]) -> Model {
        let mut m = Model::new();
        (self.build)(&mut m, color);
        m
    }

    /// Bounding-box extents at scale 1, metres.
    pub fn nominal_size(&self) -> [f32; 3] {
        self.model(self.palette[0].1).aabb().size()
    }

    pub fn allows(&self, placement: Placement) -> bool {
        self.placements.contains(&placement)
    }
}

/// Shorthand for the group tables.
#[allow(clippy::too_many_arguments)]
const fn entry(
    name: &'static str,
    group: Group,
    footing: Footing,
    placements: &'static [Placement],
    palette: &'static [Named],
    scale: [f32; 2],
    weight: f32,
    held_out: bool,
    build: fn(&mut Model, [u8; 3]),
) -> Category {
    Category { name, group, footing, placements, palette, scale, weight, held_out, build }
}

/// Every category, in a fixed order (group by group).
pub fn catalogue() -> &'static [Category] {
    static ALL: OnceLock<Vec<Category>> = OnceLock::new();
    ALL.get_or_init(|| {
        [vehicles::ENTRIES, street::ENTRIES, rooftop::ENTRIES, leisure::ENTRIES, trees::ENTRIES, harbour::ENTRIES]
            .concat()
    })
}

/// Looks a category up by name.
pub fn category(name: &str) -> Option<&'static Category> {
    catalogue().iter().find(|c| c.name == name)
}

/// Whether `name` is a held-out category (unknown names are not).
pub fn is_held_out(name: &str) -> bool {
    category(name).is_some_and(|c| c.held_out)
}

/// Names of the held-out categories, in catalogue order.
pub fn held_out_categories() -> Vec<&'static str> {
    catalogue().iter().filter(|c| c.held_out).map(|c| c.name).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashSet;

    #[test]
    fn catalogue_is_large_with_a_held_out_group() {
        let names: HashSet<_> = catalogue().iter().map(|c| c.name).collect();
        assert_eq!(names.len(), catalogue().len(), "category names are unique");
        assert!(names.len() >= 60, "{} categories", names.len());
        assert!(held_out_categories().len() >= 12);
        assert!(is_held_out(held_out_categories()[0]));
        assert!(!is_held_out("car") && !is_held_out("no such thing"));
        // Every group keeps categories for training.
        for g in [Group::Vehicle, Group::StreetFurniture, Group::Rooftop, Group::Leisure, Group::Tree, Group::Harbour] {
            assert!(catalogue().iter().any(|c| c.group == g && !c.held_out), "{g:?}");
        }
    }

    #[test]
    fn entries_are_complete_and_consistent() {
        for c in catalogue() {
            assert!(!c.palette.is_empty() && !c.placements.is_empty(), "{}", c.name);
            assert!(c.scale[0] > 0.0 && c.scale[0] <= c.scale[1] && c.weight > 0.0, "{}", c.name);
            if c.footing == Footing::Water {
                assert_eq!(c.placements, &[Placement::Waterfront], "{} floats", c.name);
            }
            let names: HashSet<_> = c.palette.iter().map(|p| p.0).collect();
            assert_eq!(names.len(), c.palette.len(), "{} palette names unique", c.name);
        }
    }

    #[test]
    fn models_stand_on_the_ground_and_are_visible_sizes() {
        for c in catalogue() {
            let m = c.model(c.palette[0].1);
            assert!((1..=20).contains(&m.parts.len()), "{}: {} parts", c.name, m.parts.len());
            let b = m.aabb();
            assert!(b.min[2].abs() < 1e-3, "{} bottom at {}", c.name, b.min[2]);
            let s = b.size();
            let largest = s.iter().cloned().fold(0.0, f32::max);
            assert!(largest * c.scale[0] >= 1.5, "{} too small: {s:?}", c.name);
            assert!(largest * c.scale[1] <= 40.0, "{} too large: {s:?}", c.name);
            assert!((b.center()[0].abs() < s[0]) && (b.center()[1].abs() < s[1]), "{} off-centre", c.name);
            if c.footing == Footing::Road {
                assert!(s[2] * c.scale[1] <= 6.0, "{} too tall for a street: {}", c.name, s[2]);
            }
        }
    }
}
