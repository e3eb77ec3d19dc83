//! Sentence frames and word choice.
//!
//! A template is a small function that arranges the same facts (the target's description, its
//! bearing and distance from the start, the landmarks in path order) into sentences: imperative
//! ("Fly towards ..."), descriptive ("The red car is ..."), TravelUAV-like ("There is a target in
//! the front-left of the drone ..."), terse ("Target: ..."). Within a frame the verbs, nouns and
//! phrasings are drawn from synonym lists, so two instructions with one template still differ.
//!
//! Every frame states the sector word and the whole degrees verbatim (so [`verify`] can find
//! them in the text) and names every landmark and the target by their mention words. Frames that
//! also state the distance say so, and only then does the bearing claim carry a distance.
//! Every frame works with zero, one or several landmarks.
//!
//! [`verify`]: super::verify

use super::lexicon::{Lex, indefinite, sentences};
use super::types::Side;

/// The facts a template arranges.
pub(crate) struct Parts<'a> {
    /// The target's noun phrase, without article.
    pub target: &'a str,
    /// Signed whole degrees, positive to the left.
    pub degrees: i32,
    pub sector: &'static str,
    pub distance_m: u32,
    /// Landmark words and sides, in path order.
    pub landmarks: &'a [(String, Side)],
}

/// A template: text, and whether it states the distance.
type Template = fn(&Parts, &mut Lex) -> (String, bool);

/// Number of sentence frames.
pub const TEMPLATE_COUNT: usize = 35;

const TEMPLATES: [Template; TEMPLATE_COUNT] = [
    t00, t01, t02, t03, t04, t05, t06, t07, t08, t09, t10, t11, t12, t13, t14, t15, t16, t17, t18, t19, t20, t21,
    t22, t23, t24, t25, t26, t27, t28, t29, t30, t31, t32, t33, t34,
];

/// Renders template `id` (which must be below [`TEMPLATE_COUNT`]).
pub(crate) fn render(id: usize, p: &Parts, l: &mut Lex) -> (String, bool) {
    TEMPLATES[id](p, l)
}

// ---- phrase helpers -------------------------------------------------------------------------

impl Parts<'_> {
    fn the(&self) -> String {
        format!("the {}", self.target)
    }

    fn a(&self) -> String {
        indefinite(self.target)
    }
}

/// "40 degrees to your left"; always contains "<n> degree".
fn angle(p: &Parts, l: &mut Lex) -> String {
    let n = p.degrees.unsigned_abs();
    let unit = if n == 1 { "degree" } else { "degrees" };
    let dir = if p.degrees > 0 { "left" } else { "right" };
    match n {
        0 => l.pick(&["0 degrees from your heading", "0 degrees, straight ahead"]).to_string(),
        180 => l.pick(&["180 degrees, directly behind you", "180 degrees, right behind you"]).to_string(),
        _ => match l.index(4) {
            0 => format!("{n} {unit} to your {dir}"),
            1 => format!("{n} {unit} to the {dir}"),
            2 => format!("{n} {unit} {dir} of your heading"),
            _ => format!("about {n} {unit} to your {dir}"),
        },
    }
}

/// Where the sector is, as an adverbial ("at your front-left"); always contains the sector word.
fn sector(p: &Parts, l: &mut Lex) -> String {
    let s = p.sector;
    match s {
        "front" => l.pick(&["in front of you", "to your front", "ahead of you, to the front"]).to_string(),
        "back" => l.pick(&["at your back", "to your back", "behind you, to the back"]).to_string(),
        "left" | "right" => format!("{} {s}", l.pick(&["to your", "on your", "off to your"])),
        _ => format!("{} {s}", l.pick(&["at your", "to your", "off to your"])),
    }
}

/// The sector as a direction of motion ("towards your front-left").
fn toward(p: &Parts, l: &mut Lex) -> String {
    format!("{} {}", l.pick(&["towards your", "in the direction of your"]), p.sector)
}

/// TravelUAV's phrasing: "in the front-left of the drone".
fn sector_of_drone(p: &Parts, l: &mut Lex) -> String {
    format!("in the {} of the {}", p.sector, l.pick(&["drone", "UAV"]))
}

fn dist(p: &Parts, l: &mut Lex) -> String {
    let d = p.distance_m;
    match l.index(5) {
        0 => format!("about {d} metres away"),
        1 => format!("roughly {d} m away"),
        2 => format!("some {d} metres off"),
        3 => format!("around {d} metres from you"),
        _ => format!("{d} metres or so away"),
    }
}

fn dist_bare(p: &Parts, l: &mut Lex) -> String {
    let d = p.distance_m;
    match l.index(4) {
        0 => format!("about {d} metres"),
        1 => format!("roughly {d} m"),
        2 => format!("around {d} metres"),
        _ => format!("some {d} metres"),
    }
}

fn fly(l: &mut Lex) -> &'static str {
    l.pick(&["fly", "head", "go", "travel", "make your way"])
}

fn goal(l: &mut Lex) -> &'static str {
    l.pick(&["target", "goal", "destination"])
}

fn find(l: &mut Lex) -> &'static str {
    l.pick(&["find", "locate", "look for", "search for"])
}

fn stop(l: &mut Lex) -> &'static str {
    l.pick(&[
        "Stop right above it.",
        "Hover above it once you arrive.",
        "Stop when you are directly above it.",
        "Stop and hover over it.",
        "Come to a stop just above it.",
    ])
}

fn side(s: Side, l: &mut Lex) -> &'static str {
    match s {
        Side::Left => l.pick(&["on your left", "to your left", "on the left"]),
        Side::Right => l.pick(&["on your right", "to your right", "on the right"]),
        Side::Below => l.pick(&["below you", "beneath you", "under you"]),
    }
}

/// "the blue bus on your left and the park below you".
fn landmark_list(p: &Parts, l: &mut Lex) -> String {
    let items: Vec<String> = p.landmarks.iter().map(|(w, s)| format!("the {w} {}", side(*s, l))).collect();
    match items.as_slice() {
        [] => String::new(),
        [a] => a.clone(),
        [a, b] => match l.index(3) {
            0 => format!("{a} and {b}"),
            1 => format!("{a}, then {b}"),
            _ => format!("{a} and later {b}"),
        },
        [init @ .., last] => format!("{} and {last}", init.join(", ")),
    }
}

/// A declarative sentence about the landmarks, or nothing.
fn route_decl(p: &Parts, l: &mut Lex) -> String {
    if p.landmarks.is_empty() {
        return String::new();
    }
    let list = landmark_list(p, l);
    match l.index(5) {
        0 => format!("On the way you will pass {list}."),
        1 => format!("Along the way you will go by {list}."),
        2 => format!("You will pass {list} on the way."),
        3 => format!("Your route takes you past {list}."),
        _ => format!("On your way there you will see {list}."),
    }
}

/// An imperative sentence about the landmarks, or nothing.
fn route_imp(p: &Parts, l: &mut Lex) -> String {
    if p.landmarks.is_empty() {
        return String::new();
    }
    let list = landmark_list(p, l);
    match l.index(4) {
        0 => format!("Pass {list}."),
        1 => format!("Go past {list}."),
        2 => format!("Fly past {list}."),
        _ => format!("Keep {list} as you go."),
    }
}

/// A participle clause (", passing ..."), or nothing.
fn route_part(p: &Parts, l: &mut Lex) -> String {
    if p.landmarks.is_empty() {
        return String::new();
    }
    let list = landmark_list(p, l);
    format!("{} {list}", l.pick(&[", passing", ", going past", ", flying by"]))
}

/// A sequencing word for the sentence after an imperative landmark sentence.
fn then(p: &Parts, l: &mut Lex) -> &'static str {
    if p.landmarks.is_empty() { "" } else { l.pick(&["then ", "after that, ", "finally, "]) }
}

// ---- the frames -----------------------------------------------------------------------------

fn t00(p: &Parts, l: &mut Lex) -> (String, bool) {
    let g = goal(l);
    let s = sector_of_drone(p, l);
    let a = angle(p, l);
    let r = route_decl(p, l);
    let text = sentences(&[
        format!("There is a {g} {s}"),
        format!("Using your front as the x-axis, the {g} is at a yaw angle of {a}"),
        format!("It is {}", p.the()),
        r,
        format!("Please control the drone and find the {g}"),
    ]);
    (text, false)
}

fn t01(p: &Parts, l: &mut Lex) -> (String, bool) {
    let (s, a, d) = (sector(p, l), angle(p, l), dist(p, l));
    let r = route_decl(p, l);
    let f = find(l);
    (sentences(&[format!("There is {} {s}, {a} and {d}", p.a()), r, format!("{f} it and stop above it")]), true)
}

fn t02(p: &Parts, l: &mut Lex) -> (String, bool) {
    let (f, d, s, a) = (fly(l), dist(p, l), sector(p, l), angle(p, l));
    let r = route_part(p, l);
    (sentences(&[format!("{f} towards {}, {d} {s} ({a}){r}", p.the())]), true)
}

fn t03(p: &Parts, l: &mut Lex) -> (String, bool) {
    let f = fly(l);
    let (s, a, d) = (sector(p, l), angle(p, l), dist(p, l));
    let r = route_decl(p, l);
    (sentences(&[format!("Take off and {f} to {}", p.the()), format!("It is {s}, {a}, {d}"), r]), true)
}

fn t04(p: &Parts, l: &mut Lex) -> (String, bool) {
    let (g, s, a) = (goal(l), sector(p, l), angle(p, l));
    let r = route_imp(p, l);
    let st = stop(l);
    (sentences(&[format!("Your {g} is {}, {s} at {a}", p.the()), r, st.to_string()]), false)
}

fn t05(p: &Parts, l: &mut Lex) -> (String, bool) {
    let (s, a, f, d) = (sector(p, l), angle(p, l), fly(l), dist_bare(p, l));
    let r = route_part(p, l);
    let st = stop(l);
    let text = sentences(&[format!("{} is {s}, {a}", p.the()), format!("Turn towards it and {f} {d}{r}"), st.to_string()]);
    (text, true)
}

fn t06(p: &Parts, l: &mut Lex) -> (String, bool) {
    let (s, a, d) = (sector(p, l), angle(p, l), dist(p, l));
    let r = route_decl(p, l);
    let f = fly(l);
    (sentences(&[format!("Look {s}: {} is {a}, {d}", p.the()), r, format!("{f} there and stop above it")]), true)
}

fn t07(p: &Parts, l: &mut Lex) -> (String, bool) {
    let f = find(l);
    let (d, s, a) = (dist(p, l), sector(p, l), angle(p, l));
    let r = route_imp(p, l);
    (sentences(&[format!("{f} {}", p.the()), format!("It is {d}, {s}, {a}"), r]), true)
}

fn t08(p: &Parts, l: &mut Lex) -> (String, bool) {
    let r = route_part(p, l);
    let (s, a, d) = (sector(p, l), angle(p, l), dist(p, l));
    (sentences(&[format!("Head for {}{r}", p.the()), format!("It is {s}, {a}, {d}")]), true)
}

fn t09(p: &Parts, l: &mut Lex) -> (String, bool) {
    let (s, a, d) = (sector(p, l), angle(p, l), dist(p, l));
    let r = route_decl(p, l);
    let st = stop(l);
    (sentences(&[format!("Starting from here, {} lies {s}, {a}, {d}", p.the()), r, st.to_string()]), true)
}

fn t10(p: &Parts, l: &mut Lex) -> (String, bool) {
    let r = route_imp(p, l);
    let (t, f) = (then(p, l), fly(l));
    let (s, a, d) = (sector(p, l), angle(p, l), dist(p, l));
    (sentences(&[r, format!("{t}{f} to {}, which is {s}, {a}, {d}", p.the())]), true)
}

fn t11(p: &Parts, l: &mut Lex) -> (String, bool) {
    let (g, d, s, a) = (goal(l), dist(p, l), sector(p, l), angle(p, l));
    let r = route_decl(p, l);
    (sentences(&[format!("The {g} is {d} {s}, at {a}"), format!("It is {}", p.the()), r]), true)
}

fn t12(p: &Parts, l: &mut Lex) -> (String, bool) {
    let (f, d, s, a) = (fly(l), dist_bare(p, l), toward(p, l), angle(p, l));
    let r = route_decl(p, l);
    (sentences(&[format!("{f} {d} {s}, {a}, to reach {}", p.the()), r]), true)
}

fn t13(p: &Parts, l: &mut Lex) -> (String, bool) {
    let (a, s, d) = (angle(p, l), sector(p, l), dist_bare(p, l));
    let r = route_decl(p, l);
    let text = sentences(&[
        format!("Your destination: {}", p.the()),
        format!("Bearing: {a}, {s}"),
        format!("Distance: {d}"),
        r,
    ]);
    (text, true)
}

fn t14(p: &Parts, l: &mut Lex) -> (String, bool) {
    let (s, a, d) = (sector(p, l), angle(p, l), dist(p, l));
    let r = route_decl(p, l);
    (sentences(&[format!("Go and find {}", p.the()), format!("You will see it {s}, {a}, {d}"), r]), true)
}

fn t15(p: &Parts, l: &mut Lex) -> (String, bool) {
    let f = fly(l);
    let r = route_part(p, l);
    let (a, s, d) = (angle(p, l), sector(p, l), dist(p, l));
    (sentences(&[format!("Please {f} to {}{r}", p.the()), format!("It is {a}, {s}, {d}")]), true)
}

fn t16(p: &Parts, l: &mut Lex) -> (String, bool) {
    let (s, a, d, g) = (sector(p, l), angle(p, l), dist(p, l), goal(l));
    let r = route_imp(p, l);
    (sentences(&[format!("{}, {s} at {a} and {d}, is your {g}", p.the()), r]), true)
}

fn t17(p: &Parts, l: &mut Lex) -> (String, bool) {
    let (a, s, f, d) = (angle(p, l), sector(p, l), fly(l), dist_bare(p, l));
    let r = route_part(p, l);
    let st = stop(l);
    let text =
        sentences(&[format!("Rotate {a} to face {}, which is {s}", p.the()), format!("{f} {d}{r}"), st.to_string()]);
    (text, true)
}

fn t18(p: &Parts, l: &mut Lex) -> (String, bool) {
    let (a, s, d) = (angle(p, l), sector(p, l), dist(p, l));
    let r = route_decl(p, l);
    (sentences(&[format!("Search for {}", p.the()), format!("Start by turning {a}; it is {s}, {d}"), r]), true)
}

fn t19(p: &Parts, l: &mut Lex) -> (String, bool) {
    let (s, a) = (sector(p, l), angle(p, l));
    let r = route_decl(p, l);
    let f = fly(l);
    let text =
        sentences(&[format!("From your starting point, {} is {s}, {a}", p.the()), r, format!("{f} over to it and stop above it")]);
    (text, false)
}

fn t20(p: &Parts, l: &mut Lex) -> (String, bool) {
    let (s, a, d) = (sector(p, l), angle(p, l), dist(p, l));
    let r = route_decl(p, l);
    (sentences(&[format!("Mission: reach {}", p.the()), format!("It lies {s}, {a}, {d}"), r]), true)
}

fn t21(p: &Parts, l: &mut Lex) -> (String, bool) {
    let f = fly(l);
    let (a, s, d) = (angle(p, l), sector(p, l), dist(p, l));
    let r = route_imp(p, l);
    (sentences(&[format!("{f} to {}", p.the()), format!("To find it, turn {a}: it is {s}, {d}"), r]), true)
}

fn t22(p: &Parts, l: &mut Lex) -> (String, bool) {
    let f = fly(l);
    let (s, a, d) = (sector(p, l), angle(p, l), dist(p, l));
    let r = route_decl(p, l);
    (sentences(&[format!("I need you to {f} to {}", p.the()), format!("It should be {s}, {a}, {d}"), r]), true)
}

fn t23(p: &Parts, l: &mut Lex) -> (String, bool) {
    let f = find(l);
    let (s, a, d) = (sector(p, l), angle(p, l), dist(p, l));
    let r = route_decl(p, l);
    let st = stop(l);
    (sentences(&[format!("Can you {f} {}? It is {s}, {a}, {d}", p.the()), r, st.to_string()]), true)
}

fn t24(p: &Parts, l: &mut Lex) -> (String, bool) {
    let r = route_part(p, l);
    let (s, a) = (sector(p, l), angle(p, l));
    (sentences(&[format!("Make your way to {}{r}", p.the()), format!("You will find it {s}, {a}")]), false)
}

fn t25(p: &Parts, l: &mut Lex) -> (String, bool) {
    let g = goal(l);
    let (d, s, a) = (dist(p, l), sector(p, l), angle(p, l));
    let r = route_imp(p, l);
    let st = stop(l);
    let text = sentences(&[
        format!("The {g} for this flight is {}", p.the()),
        format!("It is {d}, {s}, {a}"),
        r,
        st.to_string(),
    ]);
    (text, true)
}

fn t26(p: &Parts, l: &mut Lex) -> (String, bool) {
    let (g, s, a, d) = (goal(l), sector(p, l), angle(p, l), dist(p, l));
    let r = route_decl(p, l);
    (sentences(&[format!("{g}: {}, {s}, {a}, {d}", p.the()), r]), true)
}

fn t27(p: &Parts, l: &mut Lex) -> (String, bool) {
    let (f, d, s, a) = (fly(l), dist_bare(p, l), toward(p, l), angle(p, l));
    let r = route_decl(p, l);
    (sentences(&[format!("{f} {d} {s}, at {a}"), r, format!("Stop above {}", p.the())]), true)
}

fn t28(p: &Parts, l: &mut Lex) -> (String, bool) {
    let (s, a, f, d) = (sector(p, l), angle(p, l), fly(l), dist_bare(p, l));
    let r = route_part(p, l);
    (sentences(&[format!("With {} {s} at {a}, {f} towards it for {d}{r}", p.the())]), true)
}

fn t29(p: &Parts, l: &mut Lex) -> (String, bool) {
    let (d, s, a) = (dist(p, l), sector(p, l), angle(p, l));
    let r = route_decl(p, l);
    let g = goal(l);
    (sentences(&[format!("There is {} {d} {s}", p.a()), format!("It is {a}"), r, format!("That is your {g}")]), true)
}

fn t30(p: &Parts, l: &mut Lex) -> (String, bool) {
    let (f, d, s, a) = (fly(l), dist(p, l), sector(p, l), angle(p, l));
    let r = route_decl(p, l);
    (sentences(&[format!("Your task is to {f} to {}, {d} {s} ({a})", p.the()), r]), true)
}

fn t31(p: &Parts, l: &mut Lex) -> (String, bool) {
    let (s, a, d) = (sector(p, l), angle(p, l), dist(p, l));
    let r = route_imp(p, l);
    (sentences(&[format!("Locate {}: it is {s}, {a}, {d}", p.the()), r, "Stop right above it".to_string()]), true)
}

fn t32(p: &Parts, l: &mut Lex) -> (String, bool) {
    let r = route_part(p, l);
    let (a, s, d) = (angle(p, l), sector(p, l), dist_bare(p, l));
    (sentences(&[format!("Navigate to {}{r}", p.the()), format!("Bearing {a}, {s}; distance {d}")]), true)
}

fn t33(p: &Parts, l: &mut Lex) -> (String, bool) {
    let (a, s, d) = (angle(p, l), sector(p, l), dist(p, l));
    let r = route_imp(p, l);
    (sentences(&[format!("Lift off and turn {a}: {} is {s}, {d}", p.the()), r]), true)
}

fn t34(p: &Parts, l: &mut Lex) -> (String, bool) {
    let (s, a, d) = (toward(p, l), angle(p, l), dist(p, l));
    let r = route_decl(p, l);
    (sentences(&[format!("Head {s}, {a}, and look for {} {d}", p.the()), r]), true)
}
