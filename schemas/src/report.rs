//! How an error is shown to a person: its message and then each cause, once. Library errors often
//! embed their source in their own message (`cannot read {path}: {source}`) and also expose it as
//! `source()`; printing the chain naively (`{:#}`) would then say the same thing twice.

use std::error::Error;

/// `message: cause: cause ...`, leaving out a cause whose text the line already contains.
pub fn error_chain(error: &(dyn Error + 'static)) -> String {
    let mut line = error.to_string();
    let mut cause = error.source();
    while let Some(c) = cause {
        let text = c.to_string();
        if !line.contains(&text) {
            line.push_str(": ");
            line.push_str(&text);
        }
        cause = c.source();
    }
    line
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, thiserror::Error)]
    #[error("cannot read config file x.toml: {source}")]
    struct Embeds {
        source: std::io::Error,
    }

    #[derive(Debug, thiserror::Error)]
    #[error("loading the simulator")]
    struct Wraps {
        source: Embeds,
    }

    #[test]
    fn each_cause_is_said_once() {
        let io = || std::io::Error::new(std::io::ErrorKind::NotFound, "no such file");
        assert_eq!(
            error_chain(&Embeds { source: io() }),
            "cannot read config file x.toml: no such file"
        );
        assert_eq!(
            error_chain(&Wraps {
                source: Embeds { source: io() }
            }),
            "loading the simulator: cannot read config file x.toml: no such file"
        );
    }
}
