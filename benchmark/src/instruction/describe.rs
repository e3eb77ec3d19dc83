//! A description of the target that singles it out among the objects around it.
//!
//! A description is a conjunction of predicates ([`Spec`]): category and colour, optionally a
//! relation to an anchor (on the roof of a building of some colour, next to an object of some
//! category and colour, in a park or on a square), optionally a size word that picks the
//! extreme one among the objects that fit the rest. Relations are read the way a listener would
//! read them, existentially: "the red car next to the blue bus" fits every red car next to any
//! blue bus. The generator takes the simplest description that fits only the target within the
//! distinguishing radius; [`verify`](super::verify) re-evaluates the same predicates.

use openvln_world::scene::{Instance, InstanceKind, Placement};

use super::geometry::{Rect, SceneIndex, height, volume, xy};
use super::lexicon::{Lex, noun};
use super::types::{Claim, Mention, Role, SizeWord};
use super::{InstructionConfig, InstructionError};

/// Relation predicates, as the text states them (by the anchor's description, not its id).
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum RelSpec {
    /// On the roof of a building of this colour (at least `tall_min` metres tall, if said).
    OnRoof { colour: String, tall_min: Option<f64> },
    /// Within `within_m` of an object of this category and colour.
    NextTo { category: String, colour: String, within_m: f64 },
    /// Standing (not on a roof) in an area of this category ("park", "square", "basin").
    InArea { category: String },
}

impl RelSpec {
    pub fn holds(&self, ix: &SceneIndex, c: &Instance) -> bool {
        match self {
            RelSpec::OnRoof { colour, tall_min } => ix
                .building_under(c)
                .is_some_and(|b| &b.colour == colour && tall_min.is_none_or(|h| height(b) >= h)),
            RelSpec::NextTo { category, colour, within_m } => ix.objects.iter().any(|o| {
                o.id != c.id && &o.category == category && &o.colour == colour && Rect::of(o).gap(&Rect::of(c)) <= *within_m
            }),
            RelSpec::InArea { category } => {
                c.placement != Some(Placement::Roof) && ix.areas_containing(xy(c)).any(|a| &a.category == category)
            }
        }
    }
}

/// A description without its size word.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Spec {
    pub category: String,
    pub colour: Option<String>,
    pub relation: Option<RelSpec>,
}

impl Spec {
    pub fn matches(&self, ix: &SceneIndex, c: &Instance) -> bool {
        c.kind == InstanceKind::Object
            && c.category == self.category
            && self.colour.as_ref().is_none_or(|col| &c.colour == col)
            && self.relation.as_ref().is_none_or(|r| r.holds(ix, c))
    }
}

fn size_metric(word: SizeWord, i: &Instance) -> f64 {
    match word {
        SizeWord::Tall => height(i),
        SizeWord::Large | SizeWord::Small => volume(i),
    }
}

/// Whether `target` is the `word` one among `others` by `margin` (false when there are none:
/// a size word needs something to compare with).
pub(crate) fn size_holds(word: SizeWord, target: &Instance, others: &[&Instance], margin: f64) -> bool {
    let t = size_metric(word, target);
    let m = others.iter().map(|o| size_metric(word, o));
    match word {
        _ if others.is_empty() => false,
        SizeWord::Large | SizeWord::Tall => t >= margin * m.fold(0.0, f64::max),
        SizeWord::Small => t * margin <= m.fold(f64::INFINITY, f64::min),
    }
}

/// Objects other than `target` within `radius` of it that fit `spec`.
pub(crate) fn rivals<'a>(ix: &SceneIndex<'a>, target: &Instance, spec: &Spec, radius: f64) -> Vec<&'a Instance> {
    ix.objects_near(xy(target), radius).filter(|o| o.id != target.id && spec.matches(ix, o)).collect()
}

/// The area phrase for an area category ("in the park", "on the square").
pub(crate) fn area_phrase(category: &str) -> String {
    let prep = match category {
        "square" | "quay" | "pier" => "on",
        _ => "in",
    };
    format!("{prep} the {category}")
}

/// A relation the target could be described by.
struct RelOption {
    spec: RelSpec,
    phrase: String,
    claim: Claim,
    anchors: Vec<Mention>,
}

fn anchor(i: &Instance, words: &str, colour: bool, claim: Claim) -> Mention {
    Mention {
        instance_id: i.id,
        role: Role::Anchor,
        words: words.to_string(),
        category: i.category.clone(),
        colour: colour.then(|| i.colour.clone()),
        claim,
    }
}

/// Most next-to anchors considered, nearest first.
const NEXT_TO_OPTIONS: usize = 3;

fn relation_options(ix: &SceneIndex, target: &Instance, cfg: &InstructionConfig, lex: &mut Lex) -> Vec<RelOption> {
    let mut out = Vec::new();
    if let Some(b) = ix.building_under(target) {
        let tall = height(b) >= cfg.tall_building_m;
        let words = format!("{}{} building", if tall { "tall " } else { "" }, b.colour);
        let prep = lex.pick(&["on the roof of the", "on top of the", "on the rooftop of the"]);
        let mut anchors = vec![anchor(b, &words, true, Claim::Named)];
        if tall {
            anchors.push(anchor(b, &words, true, Claim::Tall { min_height_m: cfg.tall_building_m }));
        }
        out.push(RelOption {
            spec: RelSpec::OnRoof { colour: b.colour.clone(), tall_min: tall.then_some(cfg.tall_building_m) },
            phrase: format!("{prep} {words}"),
            claim: Claim::OnRoofOf { building_id: b.id },
            anchors,
        });
    }
    if target.placement != Some(Placement::Roof) {
        for a in ix.areas_containing(xy(target)) {
            out.push(RelOption {
                spec: RelSpec::InArea { category: a.category.clone() },
                phrase: area_phrase(&a.category),
                claim: Claim::InArea { area_id: a.id },
                anchors: vec![anchor(a, &a.category, false, Claim::Named)],
            });
        }
    }
    let fp = Rect::of(target);
    let mut near: Vec<(f64, &Instance)> = ix
        .objects
        .iter()
        .filter(|o| o.id != target.id && !(o.category == target.category && o.colour == target.colour))
        .filter(|o| !cfg.unnamed_categories.contains(&o.category))
        .map(|o| (Rect::of(o).gap(&fp), *o))
        .filter(|(g, _)| *g <= cfg.next_to_m)
        .collect();
    near.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.id.cmp(&b.1.id)));
    for (_, o) in near.into_iter().take(NEXT_TO_OPTIONS) {
        let words = noun(&o.category, Some(&o.colour));
        let prep = lex.pick(&["next to the", "beside the", "near the", "by the"]);
        out.push(RelOption {
            spec: RelSpec::NextTo { category: o.category.clone(), colour: o.colour.clone(), within_m: cfg.next_to_m },
            phrase: format!("{prep} {words}"),
            claim: Claim::NextTo { other_id: o.id, within_m: cfg.next_to_m },
            anchors: vec![anchor(o, &words, true, Claim::Named)],
        });
    }
    out
}

/// The chosen description: its noun phrase (no article), the target's description mentions
/// (size, relation, singles-out) and the anchors' mentions.
pub(crate) struct Described {
    pub words: String,
    pub mentions: Vec<Mention>,
}

impl Described {
    pub fn anchor_ids(&self) -> Vec<u32> {
        self.mentions.iter().filter(|m| m.role == Role::Anchor).map(|m| m.instance_id).collect()
    }
}

const SIZE_WORDS: [SizeWord; 3] = [SizeWord::Tall, SizeWord::Large, SizeWord::Small];

/// Describes `target` so that no other object within the distinguishing radius fits.
pub(crate) fn describe(
    ix: &SceneIndex,
    target: &Instance,
    cfg: &InstructionConfig,
    lex: &mut Lex,
) -> Result<Described, InstructionError> {
    let radius = cfg.distinguishing_radius_m;
    let base = Spec { category: target.category.clone(), colour: Some(target.colour.clone()), relation: None };
    let rels = relation_options(ix, target, cfg, lex);
    // Candidate descriptions by complexity: (relation, size word and how many compared).
    type Choice = (Option<usize>, Option<(SizeWord, usize)>);
    let mut simple: Vec<Choice> = Vec::new();
    let mut combined: Vec<Choice> = Vec::new();
    let base_rivals = rivals(ix, target, &base, radius);
    if base_rivals.is_empty() {
        simple.push((None, None));
        if !rels.is_empty() && lex.chance(cfg.extra_relation_probability) {
            // Unique already; a relation makes a richer (still unique) description.
            simple = (0..rels.len()).map(|k| (Some(k), None)).collect();
        }
    } else {
        for w in SIZE_WORDS {
            if size_holds(w, target, &base_rivals, cfg.size_margin) {
                simple.push((None, Some((w, base_rivals.len() + 1))));
            }
        }
        for (k, r) in rels.iter().enumerate() {
            let spec = Spec { relation: Some(r.spec.clone()), ..base.clone() };
            let rv = rivals(ix, target, &spec, radius);
            if rv.is_empty() {
                simple.push((Some(k), None));
                continue;
            }
            for w in SIZE_WORDS {
                if size_holds(w, target, &rv, cfg.size_margin) {
                    combined.push((Some(k), Some((w, rv.len() + 1))));
                }
            }
        }
    }
    let tier = if simple.is_empty() { &combined } else { &simple };
    if tier.is_empty() {
        return Err(InstructionError::NotDistinguishable { target_id: target.id, rivals: base_rivals.len() });
    }
    let (rel, size) = tier[lex.index(tier.len())];

    let mut words = String::new();
    if let Some((w, _)) = size {
        let adj = match w {
            SizeWord::Large => lex.pick(&["large", "big"]),
            SizeWord::Small => lex.pick(&["small", "little"]),
            SizeWord::Tall => "tall",
        };
        words.push_str(adj);
        words.push(' ');
    }
    words.push_str(&noun(&target.category, Some(&target.colour)));
    let mut mentions = Vec::new();
    let mut anchors = Vec::new();
    let mut claims = Vec::new();
    if let Some((word, among)) = size {
        claims.push(Claim::Size { word, among, margin: cfg.size_margin });
    }
    if let Some(k) = rel {
        let r = &rels[k];
        words.push(' ');
        words.push_str(&r.phrase);
        claims.push(r.claim.clone());
        anchors.extend(r.anchors.iter().cloned());
    }
    claims.push(Claim::SinglesOut { radius_m: radius });
    for claim in claims {
        mentions.push(Mention {
            instance_id: target.id,
            role: Role::Target,
            words: words.clone(),
            category: target.category.clone(),
            colour: Some(target.colour.clone()),
            claim,
        });
    }
    mentions.extend(anchors);
    Ok(Described { words, mentions })
}
