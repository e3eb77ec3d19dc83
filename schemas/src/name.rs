//! Names that end up in file names and (once the bus lands) in Zenoh key expressions: episode ids,
//! method and run names. They are names, not paths, so one character set rules them all:
//! ASCII letters, digits, `-`, `_` and `.`, 1 to [`MAX_NAME_LEN`] characters, not starting with `.`
//! or `-` (no `..`, no hidden files, nothing a shell or clap reads as a flag).

/// Longest accepted name, in bytes.
pub const MAX_NAME_LEN: usize = 128;

/// Checks `name` against the rule above; the error says what is wrong with it (`what` names the
/// kind of name, e.g. "episode id").
pub fn check_name(what: &str, name: &str) -> Result<(), String> {
    if name.is_empty() {
        return Err(format!("{what} is empty"));
    }
    if name.len() > MAX_NAME_LEN {
        return Err(format!(
            "{what} '{}…' is {} bytes long; at most {MAX_NAME_LEN}",
            &name[..name.floor_char_boundary(32)],
            name.len()
        ));
    }
    if let Some(c) = name
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.')))
    {
        return Err(format!(
            "{what} {name:?} contains {c:?}; use only ASCII letters, digits, '-', '_' and '.'"
        ));
    }
    if name.starts_with(['.', '-']) {
        return Err(format!("{what} {name:?} must not start with '.' or '-'"));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn paths_and_odd_names_are_refused() {
        for bad in [
            "",
            "../../escaped",
            "/abs/id",
            "a/b",
            "..",
            ".hidden",
            "-flag",
            "a b",
            "é",
            "a\\b",
            "a*",
            "a\0",
        ] {
            assert!(check_name("episode id", bad).is_err(), "{bad:?}");
        }
        assert!(
            check_name("episode id", &"x".repeat(MAX_NAME_LEN + 1))
                .unwrap_err()
                .contains("at most")
        );
        for good in [
            "train-0-17",
            "e0",
            "SFT.v2",
            "oracle_x",
            &"x".repeat(MAX_NAME_LEN),
        ] {
            check_name("episode id", good).unwrap();
        }
    }

    proptest! {
        /// An accepted name is one path component that stays inside its directory.
        #[test]
        fn accepted_names_are_plain_file_names(s in "\\PC{0,40}") {
            if check_name("n", &s).is_ok() {
                let p = std::path::Path::new(&s);
                prop_assert_eq!(p.components().count(), 1);
                prop_assert!(matches!(p.components().next(), Some(std::path::Component::Normal(_))));
            }
        }
    }
}
