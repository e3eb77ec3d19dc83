//! Instructions on a real generated city: they verify, tampering breaks them, templates are all
//! reachable and well-formed, and generation is deterministic yet varied.

use std::collections::BTreeSet;
use std::f64::consts::{PI, TAU};
use std::sync::OnceLock;

use nalgebra::Vector3;
use openvln_schemas::{Pose, Vec3};
use openvln_world::city::{CityConfig, generate_scene};
use openvln_world::route;
use openvln_world::scene::{Instance, InstanceKind, Scene};
use openvln_world::world::World;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::geometry::Rect;
use super::lexicon::Lex;
use super::templates::{Parts, render};
use super::*;

fn scene() -> &'static Scene {
    static SCENE: OnceLock<Scene> = OnceLock::new();
    SCENE.get_or_init(|| generate_scene(0, &CityConfig::default()).expect("scene 0 generates"))
}

/// A random object and a start 40-300 m from it, outside every building and object footprint
/// (or, with a world, on open ground), facing a random way.
fn random_start(world: Option<&World>, rng: &mut ChaCha8Rng) -> Option<(Pose, &'static Instance)> {
    let scene = scene();
    let objects: Vec<&Instance> = scene.objects().collect();
    let t = objects[rng.random_range(0..objects.len())];
    let blocked: Vec<Rect> = scene
        .instances
        .iter()
        .filter(|i| matches!(i.kind, InstanceKind::Building | InstanceKind::Object))
        .map(Rect::of)
        .collect();
    for _ in 0..32 {
        let (d, b) = (rng.random_range(40.0..300.0), rng.random_range(0.0..TAU));
        let p = [t.position[0] as f64 + d * b.cos(), t.position[1] as f64 + d * b.sin()];
        if p[0] < 0.0 || p[1] < 0.0 || p[0] > scene.size[0] as f64 || p[1] > scene.size[1] as f64 {
            continue;
        }
        let open = match world {
            Some(w) => {
                let v = Vector3::new(p[0], p[1], 0.0);
                route::max_height_along(w, &v, &v) <= 0.5
            }
            None => blocked.iter().all(|r| !r.contains(p)),
        };
        if open {
            return Some((Pose::level([p[0], p[1], 0.5], rng.random_range(-PI..PI)), t));
        }
    }
    None
}

/// Climb straight up, cruise at 70 m, descend onto the target.
fn straight_path(start: &Pose, t: &Instance) -> Vec<Vec3> {
    let [x, y, _] = start.position;
    let (tx, ty, top) = (t.position[0] as f64, t.position[1] as f64, (t.position[2] + t.size[2] / 2.0) as f64);
    route::densify(
        &[
            Vector3::new(x, y, 0.5),
            Vector3::new(x, y, 70.0),
            Vector3::new(tx, ty, 70.0),
            Vector3::new(tx, ty, top + route::VIEWPOINT_HEIGHT_M),
        ],
        2.0,
    )
}

struct Case {
    start: Pose,
    path: Vec<Vec3>,
    target: u32,
}

/// `n` random episodes on scene 0 with straight reference paths.
fn straight_cases(n: usize, seed: u64) -> Vec<Case> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::new();
    while out.len() < n {
        if let Some((start, t)) = random_start(None, &mut rng) {
            out.push(Case { path: straight_path(&start, t), start, target: t.id });
        }
    }
    out
}

fn assert_grammatical(text: &str) {
    let first = text.chars().next().expect("non-empty");
    assert!(first.is_uppercase(), "not capitalised: {text}");
    assert!(text.ends_with('.'), "no full stop: {text}");
    assert!(!text.contains('{') && !text.contains('}'), "placeholder left: {text}");
    for bad in ["  ", " ,", " .", "..", ",,", ", .", " :", " ;", "( ", " )", ",.", ":."] {
        assert!(!text.contains(bad), "{bad:?} in: {text}");
    }
    for sep in [". ", "? ", ": "] {
        for part in text.split(sep).skip(1) {
            let c = part.chars().next().expect("text after separator");
            assert!(sep == ": " || c.is_uppercase(), "sentence not capitalised after {sep:?}: {text}");
        }
    }
}

#[test]
fn every_template_renders_well_formed_sentences() {
    let landmark_sets: Vec<Vec<(String, Side)>> = vec![
        vec![],
        vec![("blue bus".into(), Side::Left)],
        vec![("park".into(), Side::Below), ("tall beige building".into(), Side::Right)],
        vec![("red kiosk".into(), Side::Left), ("square".into(), Side::Below), ("white van".into(), Side::Right)],
    ];
    for id in 0..TEMPLATE_COUNT {
        for (k, lm) in landmark_sets.iter().enumerate() {
            for (j, degrees) in [0, 1, -1, 45, -100, 180, 37, -150].into_iter().enumerate() {
                let sector = sector_of(degrees as f64);
                let parts = Parts { target: "orange water tower", degrees, sector, distance_m: 150, landmarks: lm };
                let mut lex = Lex::new((id * 100 + k * 10 + j) as u64);
                let (text, says_distance) = render(id, &parts, &mut lex);
                assert_grammatical(&text);
                assert!(text.contains("orange water tower"), "{text}");
                assert!(text.contains(sector) && text.contains(&format!("{} degree", degrees.abs())), "{text}");
                assert_eq!(says_distance, text.contains("150 m"), "template {id}: {text}");
                for (w, _) in lm {
                    assert!(text.contains(w.as_str()), "template {id} drops landmark {w}: {text}");
                }
            }
        }
    }
}

#[test]
fn every_template_is_reachable_and_verifies_on_the_scene() {
    let cfg = InstructionConfig::default();
    let cases = straight_cases(6, 11);
    let mut seen = BTreeSet::new();
    for seed in 0..400u64 {
        let c = &cases[seed as usize % cases.len()];
        match generate_instruction(scene(), &c.start, &c.path, c.target, &cfg, seed) {
            Ok(i) => {
                seen.insert(i.template_id);
            }
            Err(InstructionError::NotDistinguishable { .. }) => {}
            Err(e) => panic!("{e}"),
        }
    }
    assert_eq!(seen.len(), TEMPLATE_COUNT, "templates never drawn: {:?}", (0..TEMPLATE_COUNT).filter(|t| !seen.contains(t)).collect::<Vec<_>>());
    let good: Vec<&Case> = cases
        .iter()
        .filter(|c| generate_instruction(scene(), &c.start, &c.path, c.target, &cfg, 0).is_ok())
        .collect();
    assert!(!good.is_empty());
    for id in 0..TEMPLATE_COUNT {
        let c = good[id % good.len()];
        let i = generate_instruction_with_template(scene(), &c.start, &c.path, c.target, &cfg, id as u64, id).unwrap();
        assert_eq!(i.template_id, id);
        assert_grammatical(&i.text);
        verify(scene(), &c.start, &c.path, &i).unwrap_or_else(|e| panic!("template {id}: {}\n{e:#?}", i.text));
        println!("template {id}: {}", i.text);
    }
    assert!(matches!(
        generate_instruction_with_template(scene(), &good[0].start, &good[0].path, good[0].target, &cfg, 0, TEMPLATE_COUNT),
        Err(InstructionError::UnknownTemplate { .. })
    ));
}

#[test]
fn instructions_of_episodes_match_their_scene() {
    let scene = scene();
    let world = World::new(scene.clone());
    let cfg = InstructionConfig::default();
    let mut rng = ChaCha8Rng::seed_from_u64(2024);
    let (mut verified, mut ambiguous, mut landmarks, mut relations) = (0, 0, 0, 0);
    let mut examples = Vec::new();
    while verified < 50 {
        assert!(ambiguous <= 25, "too many targets cannot be singled out: {ambiguous} for {verified} verified");
        let Some((start, t)) = random_start(Some(&world), &mut rng) else { continue };
        let path = route::climb_cruise_descend(&world, start.position, t, 2.0);
        let seed = rng.random();
        let i = match generate_instruction(scene, &start, &path, t.id, &cfg, seed) {
            Ok(i) => i,
            Err(InstructionError::NotDistinguishable { .. }) => {
                ambiguous += 1;
                continue;
            }
            Err(e) => panic!("{e}"),
        };
        assert_grammatical(&i.text);
        verify(scene, &start, &path, &i).unwrap_or_else(|e| panic!("{}\n{:#?}\n{e:#?}", i.text, i.mentions));
        verified += 1;
        landmarks += i.mentions.iter().filter(|m| m.role == Role::Landmark).count().min(1);
        relations += i.mentions.iter().any(|m| m.role == Role::Anchor) as usize;
        let anchored = i.mentions.iter().any(|m| m.role == Role::Anchor);
        if examples.len() < 10 || (anchored && examples.len() < 14) {
            examples.push(i.text.clone());
        }
    }
    println!("verified {verified}, not distinguishable {ambiguous}, with landmarks {landmarks}, with anchors {relations}");
    for (k, e) in examples.iter().enumerate() {
        println!("example {k}: {e}");
    }
    assert!(landmarks >= 10, "only {landmarks} of 50 instructions name a landmark");
    assert!(relations >= 5, "only {relations} of 50 descriptions use an anchor");
}

/// An instruction from scene 0 with at least one landmark.
fn instruction_with_landmark() -> (Case, Instruction) {
    let cfg = InstructionConfig::default();
    for (k, c) in straight_cases(60, 5).into_iter().enumerate() {
        if let Ok(i) = generate_instruction(scene(), &c.start, &c.path, c.target, &cfg, k as u64)
            && i.mentions.iter().any(|m| m.role == Role::Landmark && matches!(m.claim, Claim::PassedOnSide { side, .. } if side != Side::Below))
        {
            return (c, i);
        }
    }
    panic!("no instruction with a side landmark in 60 tries");
}

#[test]
fn tampered_mentions_fail_verification() {
    let (c, good) = instruction_with_landmark();
    verify(scene(), &c.start, &c.path, &good).expect("untampered instruction verifies");
    let check = |what: &str, f: &dyn Fn(&mut Instruction)| {
        let mut bad = good.clone();
        f(&mut bad);
        assert!(verify(scene(), &c.start, &c.path, &bad).is_err(), "{what} went unnoticed: {}", good.text);
    };
    check("wrong target colour", &|i| {
        for m in i.mentions.iter_mut().filter(|m| m.role == Role::Target) {
            let c = m.colour.take().unwrap();
            let other = if c == "red" { "blue" } else { "red" };
            m.words = m.words.replace(&c, other);
            m.colour = Some(other.to_string());
        }
        i.text = i.text.replace(&good.mentions[0].words, &i.mentions[0].words);
    });
    check("wrong side", &|i| {
        for m in &mut i.mentions {
            if let Claim::PassedOnSide { side, .. } = &mut m.claim {
                *side = match side {
                    Side::Left => Side::Right,
                    Side::Right => Side::Left,
                    Side::Below => Side::Left,
                };
            }
        }
    });
    check("wrong bearing", &|i| {
        if let Claim::Bearing { degrees, sector, .. } = &mut i.mentions[0].claim {
            *degrees = round_degrees(*degrees as f64 + 40.0);
            *sector = sector_of(*degrees as f64).to_string();
        }
    });
    check("wrong sector", &|i| {
        if let Claim::Bearing { sector, degrees, .. } = &mut i.mentions[0].claim {
            *sector = sector_of(*degrees as f64 + 180.0).to_string();
        }
    });
    check("wrong along-path position", &|i| {
        for m in &mut i.mentions {
            if let Claim::PassedOnSide { along_path_fraction, .. } = &mut m.claim {
                *along_path_fraction = (*along_path_fraction + 0.5) % 1.0;
            }
        }
    });
    check("wrong category", &|i| {
        let other = if i.mentions[0].category == "helicopter" { "car" } else { "helicopter" };
        i.mentions[0].category = other.into();
    });
    check("target swapped", &|i| {
        let other = scene().objects().find(|o| o.id != i.mentions[0].instance_id).unwrap().id;
        i.mentions[0].instance_id = other;
    });
    check("words missing from the text", &|i| i.text = "Fly somewhere.".into());
    check("no singling out", &|i| i.mentions.retain(|m| !matches!(m.claim, Claim::SinglesOut { .. })));
}

#[test]
fn ambiguous_descriptions_fail_verification() {
    // A description stripped of whatever made it unique must fail the singling-out check.
    let cfg = InstructionConfig::default();
    let mut tested = 0;
    for (k, c) in straight_cases(80, 9).into_iter().enumerate() {
        let Ok(good) = generate_instruction(scene(), &c.start, &c.path, c.target, &cfg, k as u64) else { continue };
        let needs_more = good.mentions.iter().any(|m| m.role == Role::Target && matches!(m.claim, Claim::Size { .. }));
        if !needs_more {
            continue;
        }
        let mut bad = good.clone();
        bad.mentions.retain(|m| !matches!(m.claim, Claim::Size { .. }));
        let errs = verify(scene(), &c.start, &c.path, &bad).expect_err("size word was needed");
        assert!(errs.iter().any(|e| e.contains("also fits")), "{errs:?}");
        tested += 1;
    }
    assert!(tested > 0, "no description needed a size word");
}

#[test]
fn generation_is_deterministic_and_varied() {
    let cfg = InstructionConfig::default();
    let cases = straight_cases(40, 3);
    let (mut templates, mut texts) = (BTreeSet::new(), BTreeSet::new());
    let mut made = 0;
    for seed in 0..200u64 {
        let c = &cases[seed as usize % cases.len()];
        let a = generate_instruction(scene(), &c.start, &c.path, c.target, &cfg, seed);
        let b = generate_instruction(scene(), &c.start, &c.path, c.target, &cfg, seed);
        assert_eq!(a, b, "seed {seed} is not deterministic");
        if let Ok(i) = a {
            templates.insert(i.template_id);
            texts.insert(i.text);
            made += 1;
        }
    }
    assert!(made >= 150, "only {made} of 200 generated");
    assert!(templates.len() >= 20, "only {} templates used", templates.len());
    assert!(texts.len() >= made - 5, "only {} distinct texts of {made}", texts.len());
    // Same episode, different seeds: different wording.
    let c = &cases[0];
    let variants: BTreeSet<String> = (0..20)
        .filter_map(|s| generate_instruction(scene(), &c.start, &c.path, c.target, &cfg, s).ok())
        .map(|i| i.text)
        .collect();
    assert!(variants.len() >= 15 || variants.is_empty(), "{variants:?}");
}

#[test]
fn config_defaults_and_errors() {
    let cfg: InstructionConfig = serde_json::from_str("{}").unwrap();
    assert_eq!(cfg, InstructionConfig::default());
    let partial: InstructionConfig = serde_json::from_str(r#"{"max_landmarks": 3}"#).unwrap();
    assert_eq!(partial.max_landmarks, 3);
    assert_eq!(partial.landmark_radius_m, cfg.landmark_radius_m);
    cfg.validate().unwrap();
    let bad = InstructionConfig { size_margin: 1.0, ..cfg.clone() };
    assert!(matches!(bad.validate(), Err(InstructionError::InvalidConfig { field: "size_margin", .. })));

    let c = &straight_cases(1, 1)[0];
    let gen_for = |id: u32, path: &[Vec3]| generate_instruction(scene(), &c.start, path, id, &cfg, 0);
    assert!(matches!(gen_for(u32::MAX - 1, &c.path), Err(InstructionError::UnknownTarget { .. })));
    let building = scene().instances.iter().find(|i| i.kind == InstanceKind::Building).unwrap().id;
    assert!(matches!(gen_for(building, &c.path), Err(InstructionError::NotAnObject { .. })));
    assert!(matches!(gen_for(c.target, &[]), Err(InstructionError::EmptyPath)));
    // A path without horizontal extent names no landmarks but still works.
    if let Ok(i) = gen_for(c.target, &c.path[..1]) {
        assert!(i.mentions.iter().all(|m| m.role != Role::Landmark));
        verify(scene(), &c.start, &c.path[..1], &i).unwrap();
    }
    // Instructions round-trip through JSON.
    if let Ok(i) = gen_for(c.target, &c.path) {
        let back: Instruction = serde_json::from_str(&serde_json::to_string(&i).unwrap()).unwrap();
        assert_eq!(back, i);
    }
}
