//! Seeded word choice and small English helpers.
//!
//! All randomness of an instruction flows through one [`Lex`] (a ChaCha8 stream seeded by the
//! caller), and the scene is always walked in instance order, so a seed fixes the text.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

pub(crate) struct Lex {
    rng: ChaCha8Rng,
}

impl Lex {
    pub fn new(seed: u64) -> Self {
        Self { rng: ChaCha8Rng::seed_from_u64(seed) }
    }

    /// One of `words`, uniformly.
    pub fn pick<'w>(&mut self, words: &[&'w str]) -> &'w str {
        words[self.rng.random_range(0..words.len())]
    }

    pub fn index(&mut self, n: usize) -> usize {
        self.rng.random_range(0..n)
    }

    pub fn chance(&mut self, p: f64) -> bool {
        self.rng.random::<f64>() < p
    }

    /// A small random perturbation for tie-breaking scores.
    pub fn jitter(&mut self) -> f64 {
        self.rng.random::<f64>()
    }
}

/// The noun phrase for a thing of `category` in `colour`. Plural category names ("solar
/// panels") become "set of ..." so that every phrase takes "is" and "it".
pub(crate) fn noun(category: &str, colour: Option<&str>) -> String {
    let plural = category.ends_with('s') && !category.ends_with("ss") && !category.ends_with("us");
    let set = if plural { "set of " } else { "" };
    match colour {
        Some(c) => format!("{set}{c} {category}"),
        None => format!("{set}{category}"),
    }
}

/// `np` with "a" or "an" in front.
pub(crate) fn indefinite(np: &str) -> String {
    let vowel = np.chars().next().is_some_and(|c| "aeiou".contains(c.to_ascii_lowercase()));
    format!("{} {np}", if vowel { "an" } else { "a" })
}

/// Upper-cases the first letter.
pub(crate) fn capitalise(s: &str) -> String {
    let mut c = s.chars();
    match c.next() {
        Some(f) => f.to_uppercase().chain(c).collect(),
        None => String::new(),
    }
}

/// Joins sentences (skipping empty ones) with single spaces, each capitalised and ended with a
/// full stop unless it already ends in punctuation.
pub(crate) fn sentences<S: AsRef<str>>(parts: &[S]) -> String {
    let mut out: Vec<String> = Vec::new();
    for p in parts {
        let s = p.as_ref().trim();
        if s.is_empty() {
            continue;
        }
        let mut s = capitalise(s);
        if !s.ends_with(['.', '?', '!']) {
            s.push('.');
        }
        out.push(s);
    }
    out.join(" ")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn phrases() {
        assert_eq!(noun("solar panels", Some("blue")), "set of blue solar panels");
        assert_eq!(noun("bus", Some("red")), "red bus");
        assert_eq!(indefinite("orange car"), "an orange car");
        assert_eq!(indefinite("red car"), "a red car");
        assert_eq!(sentences(&["go there", "", "then stop."]), "Go there. Then stop.");
    }
}
