#[derive(Debug, thiserror::Error)]
pub enum NnError {
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
    #[error("{path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: invalid checkpoint sidecar: {message}")]
    Sidecar { path: String, message: String },
    #[error("{what}: {message}")]
    Weights { what: String, message: String },
    #[error("checkpoint {path} holds a {found} model, expected {expected}")]
    WrongKind {
        path: String,
        found: String,
        expected: String,
    },
    #[error("invalid input: {0}")]
    Input(String),
    /// A loss, gradient, parameter or optimiser moment holds NaN or an infinity.
    #[error("{kind} `{tensor}` is not finite ({detail})")]
    NonFinite {
        kind: NonFiniteKind,
        tensor: String,
        detail: String,
    },
}

/// What [`NnError::NonFinite`] found non-finite.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NonFiniteKind {
    /// A loss scalar, before backpropagation.
    Loss,
    /// The gradient of a parameter, before the optimiser step (nothing was updated).
    Gradient,
    /// A parameter as the optimiser step would have set it (nothing was updated).
    UpdatedParameter,
    /// A parameter, e.g. when saving a checkpoint.
    Parameter,
    /// An Adam moment.
    OptimizerState,
    /// A value measured during training (a reward, a validation loss).
    Value,
}

impl std::fmt::Display for NonFiniteKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Loss => "loss",
            Self::Gradient => "gradient of parameter",
            Self::UpdatedParameter => "updated parameter",
            Self::Parameter => "parameter",
            Self::OptimizerState => "optimizer state",
            Self::Value => "value",
        })
    }
}

impl NnError {
    pub(crate) fn io(path: &std::path::Path) -> impl FnOnce(std::io::Error) -> NnError + '_ {
        move |source| NnError::Io {
            path: path.display().to_string(),
            source,
        }
    }
}
