//! How the library says what went wrong, one way everywhere.
//!
//! - Each module that can fail has its own `thiserror` enum (`LogError`, `CoefficientError`,
//!   `SolveError`, `LinkError`, ...); a check of one value against its rule gives [`Invalid`].
//! - A variant that wraps another error keeps it as its `#[source]` and does not repeat its
//!   words: the outer error says where or what, the source says why.
//! - Only the edges (`cli`, `terminal`, `gui`) use `anyhow`; they print an error with its
//!   sources as one line, `outer: inner: innermost` (`{:#}` of an `anyhow::Error`, or
//!   [`chain`]), so nothing is said twice and nothing is lost.
//!
//! `tests/layers.rs` checks that no library module returns `Result<_, String>` or uses
//! `anyhow`.

/// Where a message's technical detail begins: the app shows what comes before it and keeps the
/// rest behind a "Details" expander; the terminal prints it all.
pub const DETAILS: &str = " [details: ";

/// A value that breaks the rule it was checked against; the words name the rule and the value.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct Invalid(pub String);

impl From<String> for Invalid {
    fn from(words: String) -> Invalid {
        Invalid(words)
    }
}

impl From<&str> for Invalid {
    fn from(words: &str) -> Invalid {
        Invalid(words.to_string())
    }
}

/// An error and its sources as one line, `outer: inner: innermost`, the way the command line
/// prints them.
pub fn chain(error: &dyn std::error::Error) -> String {
    let mut line = error.to_string();
    let mut source = error.source();
    while let Some(e) = source {
        line.push_str(": ");
        line.push_str(&e.to_string());
        source = e.source();
    }
    line
}

/// Text from outside (an instrument's serial, a file's words, a path) as a terminal may show
/// it: every control character, the escape that starts a terminal's commands among them,
/// written as `\u{..}`, so such text can neither clear the screen nor forge a line.
pub fn printable(text: &str) -> std::borrow::Cow<'_, str> {
    if !text.chars().any(char::is_control) {
        return std::borrow::Cow::Borrowed(text);
    }
    let mut out = String::with_capacity(text.len() + 8);
    for c in text.chars() {
        if c.is_control() {
            out.push_str(&format!("\\u{{{:x}}}", c as u32));
        } else {
            out.push(c);
        }
    }
    std::borrow::Cow::Owned(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, thiserror::Error)]
    #[error("reading x.mcap")]
    struct Outer(#[source] std::io::Error);

    #[test]
    fn a_chain_says_each_part_once_as_the_command_line_does() {
        let e = Outer(std::io::Error::new(std::io::ErrorKind::NotFound, "gone"));
        assert_eq!(chain(&e), "reading x.mcap: gone");
        assert_eq!(
            format!("{:#}", anyhow::Error::new(e)),
            "reading x.mcap: gone"
        );
    }

    #[test]
    fn control_characters_are_written_out() {
        assert_eq!(printable("SIM-0001"), "SIM-0001");
        assert_eq!(
            printable("A\u{1b}[2J\nerror: x"),
            "A\\u{1b}[2J\\u{a}error: x"
        );
    }
}
