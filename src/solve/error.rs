//! What the stages say when they cannot produce coefficients ([`SolveError`]), and what a fit
//! inside a stage says when it gives nothing ([`FitError`]). Every file of `solve/` takes them
//! from here, so none of them imports `solve/mod.rs` (which imports them all).

/// Why a stage could not produce coefficients. Each says what the data lack.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SolveError {
    /// What the data lack, in the stage's words.
    #[error("{0}")]
    Unsolvable(String),
    /// A fit in the stage on the log at `place` gave nothing.
    #[error("{place}")]
    Fit {
        place: String,
        #[source]
        source: FitError,
    },
    #[error("bad settings: {0}")]
    Settings(String),
    /// The coefficients' derivative filter cannot be built.
    #[error("bad settings: the derivative filter")]
    Filter(#[from] crate::coefficients::savgol::SavgolError),
    #[error("cancelled")]
    Cancelled,
    /// The logs (or the coefficients and the log) are of two instruments: most likely why the
    /// stage refused.
    /// (The refusal is the source: a fit's own reason is its source in turn, which a
    /// refusal's words alone leave out.)
    #[error("{mismatch}: the coefficients of one instrument do not fit another. The solve refused")]
    OtherInstrument {
        mismatch: String,
        #[source]
        refusal: Box<SolveError>,
    },
    /// A log's heads' temperatures step ([`crate::log::temperature::Step`]), which the model
    /// cannot follow: perhaps why the stage refused.
    #[error("{step}; the solve refused, perhaps for that")]
    TemperatureStep {
        step: String,
        #[source]
        refusal: Box<SolveError>,
    },
}

impl SolveError {
    /// This refusal, said to come of `mismatch` (two instruments) when there is one.
    pub(crate) fn of_instruments(self, mismatch: Option<String>) -> SolveError {
        match (self, mismatch) {
            (SolveError::Cancelled, _) => SolveError::Cancelled,
            (e, Some(mismatch)) => SolveError::OtherInstrument {
                mismatch,
                refusal: Box::new(e),
            },
            (e, None) => e,
        }
    }

    /// This refusal, said to come perhaps of `step` (a step in a log's head temperatures, in
    /// words) when there is one. Only a refusal of what the data give: not a cancel, bad
    /// settings or two instruments.
    pub(crate) fn of_temperature_step(self, step: Option<String>) -> SolveError {
        match (self, step) {
            (e @ (SolveError::Unsolvable(_) | SolveError::Fit { .. }), Some(step)) => {
                SolveError::TemperatureStep {
                    step,
                    refusal: Box::new(e),
                }
            }
            (e, _) => e,
        }
    }

    /// A fit on the log at `place` gave nothing.
    pub(crate) fn failed_fit(place: impl std::fmt::Display, source: FitError) -> SolveError {
        let place = place.to_string();
        SolveError::Fit {
            place: if place.is_empty() {
                "the log".to_string()
            } else {
                place
            },
            source,
        }
    }
}

/// Why a fit inside a stage gave nothing. The stage says where ([`SolveError::Fit`]) or keeps
/// a weaker model with the words as a warning.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum FitError {
    /// The data do not determine what is fitted; the words say what they lack.
    #[error("{0}")]
    Undetermined(String),
    /// A reading it was given breaks its rule.
    #[error(transparent)]
    Input(#[from] crate::error::Invalid),
    /// The Levenberg-Marquardt iteration of `what` stopped before it converged.
    /// `words` say why in plain words, `termination` is the solver's own reason.
    #[error(
        "{what} did not settle: {words}; record a rotation through more orientations, with the instrument still between turns"
    )]
    NotConverged {
        what: String,
        words: &'static str,
        #[source]
        termination: crate::error::Details,
    },
}

impl From<String> for FitError {
    fn from(words: String) -> FitError {
        FitError::Undetermined(words)
    }
}

impl From<&str> for FitError {
    fn from(words: &str) -> FitError {
        FitError::Undetermined(words.to_string())
    }
}

/// Why an iteration stopped, in words.
fn settle_words(why: &levenberg_marquardt::TerminationReason) -> &'static str {
    use levenberg_marquardt::TerminationReason as T;
    match why {
        T::LostPatience => "it ran out of steps before it settled",
        T::NoImprovementPossible(_) => "no step improved it any further",
        T::Numerical(_) | T::User(_) => "a number in it went out of range",
        _ => "the data do not determine it",
    }
}

/// Why a Levenberg-Marquardt fit stopped without converging, in words, with the solver's own
/// reason as the detail.
pub(crate) fn not_converged(
    what: impl Into<String>,
    why: &levenberg_marquardt::TerminationReason,
) -> FitError {
    FitError::NotConverged {
        what: what.into(),
        words: settle_words(why),
        termination: crate::error::Details(format!("Levenberg-Marquardt {why:?}")),
    }
}
