//! How the library says what went wrong, one way everywhere.
//!
//! - Each module that can fail has its own `thiserror` enum (`LogError`, `CoefficientError`,
//!   `SolveError`, `LinkError`, ...); a check of one value against its rule gives [`Invalid`].
//! - A variant that wraps another error keeps it as its `#[source]` and does not repeat its
//!   words: the outer error says where or what, the source says why.
//! - Only the edges (`cli`, `terminal`, `gui`) use `anyhow`; they print an error with its
//!   sources as one line, `outer: inner: innermost` ([`chain`]), so nothing is said twice and
//!   nothing is lost.
//! - A reader's or a solver's own words (a parser's message, an iteration's termination) are a
//!   [`Details`] source: the command line prints them last, in brackets; the app keeps them
//!   behind "Details" ([`Message`]).
//!
//! `tests/layers.rs` checks that no library module returns `Result<_, String>` or uses
//! `anyhow`.

/// The technical detail of an error (a parser's or a solver's own words), kept apart from its
/// words as the error's source: the app keeps it behind a "Details" expander, the terminal
/// prints it after the words in brackets ([`Message`]).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct Details(pub String);

/// What a person is told of an error: its words (the error and its sources, `outer: inner`)
/// and the [`Details`] among its sources, if one is.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Message {
    pub words: String,
    pub details: Option<String>,
}

impl Message {
    /// The message of `error` and its sources.
    pub fn of(error: &dyn std::error::Error) -> Message {
        let mut words = error.to_string();
        let mut details = None;
        let mut source = error.source();
        while let Some(e) = source {
            match e.downcast_ref::<Details>() {
                Some(d) => details = Some(d.0.clone()),
                None => {
                    words.push_str(": ");
                    words.push_str(&e.to_string());
                }
            }
            source = e.source();
        }
        Message { words, details }
    }

    /// The same message with `prefix` before its words.
    pub fn after(self, prefix: &str) -> Message {
        Message {
            words: format!("{prefix}{}", self.words),
            ..self
        }
    }
}

impl From<String> for Message {
    fn from(words: String) -> Message {
        Message {
            words,
            details: None,
        }
    }
}

impl From<&str> for Message {
    fn from(words: &str) -> Message {
        Message::from(words.to_string())
    }
}

/// As the command line prints it: the words, then the details in brackets.
impl std::fmt::Display for Message {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.words)?;
        if let Some(d) = &self.details {
            write!(f, " [details: {d}]")?;
        }
        Ok(())
    }
}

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

/// An error and its sources as one line, `outer: inner: innermost [details: ...]`, the way the
/// command line prints them.
pub fn chain(error: &dyn std::error::Error) -> String {
    Message::of(error).to_string()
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

/// A warning on standard error, for the terminal's commands; one that cannot be written (a
/// full disk, a closed pipe) is no reason to stop.
pub(crate) fn warn(words: &str) {
    use std::io::Write;
    let _ = writeln!(std::io::stderr(), "warning: {}", printable(words));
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

    #[derive(Debug, thiserror::Error)]
    #[error("x.json is not a coefficient file")]
    struct WithDetails(#[source] Details);

    #[test]
    fn details_are_a_source_kept_apart_from_the_words() {
        let e = Outer(std::io::Error::other(WithDetails(Details(
            "expected value at line 1 column 1".into(),
        ))));
        let m = Message::of(&e);
        assert_eq!(m.words, "reading x.mcap: x.json is not a coefficient file");
        assert_eq!(
            m.details.as_deref(),
            Some("expected value at line 1 column 1")
        );
        assert_eq!(
            chain(&e),
            "reading x.mcap: x.json is not a coefficient file [details: expected value at line 1 column 1]"
        );
        assert_eq!(
            Message::from("no log").after("importing: ").to_string(),
            "importing: no log"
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
