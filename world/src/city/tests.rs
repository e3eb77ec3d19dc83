//! Scene-level properties of the whole scene set.

use std::collections::HashSet;
use std::sync::OnceLock;

use proptest::prelude::*;

use super::geometry::{Aabb, Rect};
use super::*;
use crate::scene::{GROUND_INSTANCE, Instance, InstanceKind, Placement, Scene, Style};

/// All 22 scenes under the default config, generated once for every test here.
fn scene_set() -> &'static [Scene] {
    static SET: OnceLock<Vec<Scene>> = OnceLock::new();
    SET.get_or_init(|| (0..SCENE_COUNT).map(|id| generate_scene(id, &CityConfig::default()).unwrap()).collect())
}

fn footprint(i: &Instance) -> Rect {
    let (c, s) = (i.position, i.size);
    Rect::new(c[0] - s[0] * 0.5, c[1] - s[1] * 0.5, c[0] + s[0] * 0.5, c[1] + s[1] * 0.5)
}

fn bottom(i: &Instance) -> f32 {
    i.position[2] - i.size[2] * 0.5
}

fn top(i: &Instance) -> f32 {
    i.position[2] + i.size[2] * 0.5
}

fn of_kind(s: &Scene, kind: InstanceKind) -> Vec<&Instance> {
    s.instances.iter().filter(|i| i.kind == kind).collect()
}

/// Checks every structural invariant; used for the scene set and for random configs.
fn check_scene(s: &Scene, cfg: &CityConfig) {
    let id = s.id;
    assert!(s.primitives.len() <= cfg.max_primitives as usize, "map {id}: {} primitives", s.primitives.len());
    // Instances sorted, unique, starting with the ground; every primitive's instance exists.
    assert_eq!(s.instances[0].id, GROUND_INSTANCE);
    assert_eq!(s.instances[0].kind, InstanceKind::Ground);
    assert!(s.instances.windows(2).all(|w| w[0].id < w[1].id), "map {id}: instances not sorted");
    let mut used = HashSet::new();
    for p in &s.primitives {
        assert!(s.instance(p.instance).is_some(), "map {id}: primitive names missing instance {}", p.instance);
        used.insert(p.instance);
    }
    assert_eq!(used.len(), s.instances.len(), "map {id}: an instance without geometry");
    // Instance boxes are the boxes of their primitives.
    for i in &s.instances {
        let b = Aabb::of_primitives(s.primitives.iter().filter(|p| p.instance == i.id));
        for k in 0..3 {
            assert!((b.center()[k] - i.position[k]).abs() < 1e-3 && (b.size()[k] - i.size[k]).abs() < 1e-3);
        }
    }

    let bounds = Rect::new(0.0, 0.0, cfg.size_m[0], cfg.size_m[1]).shrink(-1e-3);
    let [lo, hi] = cfg.building_height_m;
    let buildings = of_kind(s, InstanceKind::Building);
    assert!(!buildings.is_empty(), "map {id}: no buildings");
    let rects: Vec<Rect> = buildings.iter().map(|b| footprint(b)).collect();
    for (k, b) in buildings.iter().enumerate() {
        assert_eq!(b.category, "building");
        assert!(bounds.contains(&rects[k]), "map {id}: building {} outside the scene", b.id);
        assert!(bottom(b).abs() < 1e-3);
        let h = top(b);
        assert!(h >= lo - 1e-3 && h <= hi + 1e-3, "map {id}: building {} is {h} m tall", b.id);
        for (j, r) in rects.iter().enumerate().skip(k + 1) {
            assert!(!rects[k].overlaps(r), "map {id}: buildings {} and {} overlap", b.id, buildings[j].id);
        }
    }

    // Roads stay clear: no building on a road, nothing taller than 6 m in a street's middle.
    let roads: Vec<Rect> = s
        .primitives
        .iter()
        .filter(|p| s.instance(p.instance).is_some_and(|i| i.kind == InstanceKind::Road))
        .map(|p| Aabb::of_primitive(p).footprint())
        .collect();
    // The middle half of each carriageway, across the direction it runs in.
    let middles: Vec<Rect> = roads
        .iter()
        .map(|r| {
            if r.width() < r.depth() { r.shrink_xy(r.width() * 0.25, 0.0) } else { r.shrink_xy(0.0, r.depth() * 0.25) }
        })
        .collect();
    for r in &roads {
        assert!(rects.iter().all(|b| !b.overlaps(r)), "map {id}: a building stands on a road");
    }
    for o in s.objects() {
        if o.size[2] > 6.0 {
            let f = footprint(o);
            assert!(middles.iter().all(|m| !m.overlaps(&f)), "map {id}: tall {} in a street", o.category);
        }
    }

    // Objects: known categories, palette colours, allowed placements, standing on something.
    for o in s.objects() {
        let cat = category(&o.category).unwrap_or_else(|| panic!("unknown category {}", o.category));
        assert!(cat.palette.iter().any(|p| p.0 == o.colour), "{} in {}", o.category, o.colour);
        let pl = o.placement.expect("objects have a placement");
        assert!(cat.allows(pl), "{} placed at {pl:?}", o.category);
        let f = footprint(o);
        assert!(f.width().max(f.depth()).max(o.size[2]) >= 1.5 - 1e-3, "{} too small", o.category);
        match pl {
            Placement::Roof => {
                let on = buildings
                    .iter()
                    .zip(&rects)
                    .any(|(b, r)| r.shrink(-1e-3).contains(&f) && bottom(o) <= top(b) + 1e-3 && bottom(o) > 1.0);
                assert!(on, "map {id}: roof {} {} is on no roof", o.category, o.id);
            }
            _ => assert!(bottom(o) < 0.2 && bottom(o) > -1.0, "{} floats at {}", o.category, bottom(o)),
        }
        // Objects never cut into buildings (box test against building masses).
        for p in
            s.primitives.iter().filter(|p| s.instance(p.instance).is_some_and(|i| i.kind == InstanceKind::Building))
        {
            let b = Aabb::of_primitive(p);
            let ob = Aabb { min: [f.min[0], f.min[1], bottom(o)], max: [f.max[0], f.max[1], top(o)] };
            assert!(!b.clashes(&ob, 0.0), "map {id}: {} {} cuts into a building", o.category, o.id);
        }
    }
}

#[test]
fn every_map_generates_and_holds_its_invariants() {
    let cfg = CityConfig::default();
    for s in scene_set() {
        check_scene(s, &cfg);
        let categories: HashSet<&str> = s.objects().map(|o| o.category.as_str()).collect();
        assert!(categories.len() >= 30, "map {}: only {} object categories", s.id, categories.len());
        assert_eq!(s.style, style_of(s.id).unwrap());
        assert_eq!(s.size, cfg.size_m);
    }
}

#[test]
fn generation_is_deterministic_and_maps_differ() {
    let cfg = CityConfig::default();
    let a = generate_scene(5, &cfg).unwrap();
    let b = generate_scene(5, &cfg).unwrap();
    assert_eq!(a.content_hash(), b.content_hash());
    assert_eq!(a, b);
    assert_eq!(a.content_hash(), scene_set()[5].content_hash());
    let hashes: HashSet<String> = scene_set().iter().map(Scene::content_hash).collect();
    assert_eq!(hashes.len(), SCENE_COUNT as usize, "two maps are identical");
    let reseeded = generate_scene(5, &CityConfig { seed: 99, ..Default::default() }).unwrap();
    assert_ne!(reseeded.content_hash(), a.content_hash());
}

#[test]
fn training_maps_look_different() {
    let stats: Vec<(usize, f32)> = scene_set()[..TRAINING_SCENE_COUNT as usize]
        .iter()
        .map(|s| {
            let b = of_kind(s, InstanceKind::Building);
            (b.len(), b.iter().map(|i| top(i)).sum::<f32>() / b.len() as f32)
        })
        .collect();
    let counts: Vec<usize> = stats.iter().map(|s| s.0).collect();
    let means: Vec<f32> = stats.iter().map(|s| s.1).collect();
    let spread = |v: &[f32]| v.iter().cloned().fold(f32::MIN, f32::max) / v.iter().cloned().fold(f32::MAX, f32::min);
    let counts_f: Vec<f32> = counts.iter().map(|&c| c as f32).collect();
    assert!(spread(&counts_f) > 1.5, "building counts {counts:?}");
    assert!(spread(&means) > 1.5, "mean heights {means:?}");
}

#[test]
fn unseen_maps_have_their_styles() {
    let harbour = &scene_set()[20];
    assert_eq!(harbour.style, Style::Harbour);
    assert!(is_unseen_map(20) && is_unseen_map(21));
    assert!(!of_kind(harbour, InstanceKind::Water).is_empty());
    let waterfront: Vec<&Instance> = harbour.objects().filter(|o| o.placement == Some(Placement::Waterfront)).collect();
    assert!(waterfront.len() >= 60, "{} waterfront objects", waterfront.len());
    for needed in ["harbour crane", "container stack"] {
        assert!(waterfront.iter().any(|o| o.category == needed), "harbour lacks a {needed}");
    }
    let boats = waterfront.iter().filter(|o| category(&o.category).unwrap().footing == Footing::Water).count();
    assert!(boats >= 15, "{boats} boats");

    let town = &scene_set()[21];
    assert_eq!(town.style, Style::ParkTown);
    for b in of_kind(town, InstanceKind::Building) {
        assert!(top(b) <= 25.0 + 1e-3, "park town building {} m", top(b));
    }
    let park_area: f32 =
        of_kind(town, InstanceKind::Park).iter().filter(|p| p.category == "park").map(|p| p.size[0] * p.size[1]).sum();
    assert!(park_area > 0.3 * 1e6 * 0.5, "park area {park_area}");
    let trees = town.objects().filter(|o| category(&o.category).unwrap().group == Group::Tree).count();
    let downtown_trees =
        scene_set()[0].objects().filter(|o| category(&o.category).unwrap().group == Group::Tree).count();
    assert!(trees > 2 * downtown_trees, "{trees} trees vs {downtown_trees} downtown");
}

#[test]
fn held_out_categories_still_appear_in_scenes() {
    let placed: HashSet<&str> = scene_set().iter().flat_map(|s| s.objects().map(|o| o.category.as_str())).collect();
    for name in held_out_categories() {
        assert!(placed.contains(name), "held-out {name} never placed");
    }
    for c in catalogue() {
        assert!(placed.contains(c.name), "{} never placed in any map", c.name);
    }
}

#[test]
fn bad_ids_and_configs_are_errors() {
    let cfg = CityConfig::default();
    assert!(matches!(generate_scene(SCENE_COUNT, &cfg), Err(CityError::UnknownScene { id: 22, .. })));
    let bad = CityConfig { size_m: [-1.0, 1000.0], ..Default::default() };
    assert!(matches!(generate_scene(0, &bad), Err(CityError::InvalidConfig { field: "size_m", .. })));
    let bad = CityConfig { building_height_m: [120.0, 30.0], ..Default::default() };
    let err = generate_scene(0, &bad).unwrap_err();
    assert!(err.to_string().contains("building_height_m"), "{err}");
}

proptest! {
    // No regression file: a failure's inputs are printed, and the file would land outside `city/`.
    #![proptest_config(ProptestConfig { cases: 8, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn random_configs_give_valid_scenes(
        id in 0u32..SCENE_COUNT,
        seed in any::<u64>(),
        w in 200.0f32..1400.0,
        d in 200.0f32..1400.0,
        lo in 5.0f32..40.0,
        span in 0.0f32..150.0,
        objects in 0u32..500,
    ) {
        let cfg = CityConfig {
            seed,
            size_m: [w, d],
            building_height_m: [lo, lo + span],
            object_count: objects,
            ..Default::default()
        };
        let s = generate_scene(id, &cfg).unwrap();
        check_scene(&s, &cfg);
    }
}
