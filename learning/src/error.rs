#[derive(Debug, thiserror::Error)]
pub enum LearnError {
    #[error(transparent)]
    Nn(#[from] openvln_nn::NnError),
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
    #[error(transparent)]
    Sim(#[from] openvln_world::env::SimError),
    #[error(transparent)]
    Policy(#[from] openvln_benchmark::policy::PolicyError),
    #[error(transparent)]
    Encoder(#[from] openvln_text_encoder::EncoderError),
    #[error("{path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("invalid training config ({origin}): {message}")]
    Config { origin: String, message: String },
    /// Settings outside their ranges (all of them, each with its key, value, range and origin).
    #[error("invalid training config:{}", .0.iter().map(|s| format!("\n  {s}")).collect::<String>())]
    Settings(Vec<crate::config::InvalidSetting>),
    /// A training stage met a non-finite loss, gradient or parameter and stopped (see `guard`).
    #[error("{} training stopped at {}: {source}; no checkpoint written", .at.stage, .at.counters())]
    NonFinite {
        at: crate::guard::TrainStep,
        source: openvln_nn::NnError,
    },
    #[error("{0}")]
    Data(String),
}

impl LearnError {
    pub(crate) fn io(path: &std::path::Path) -> impl FnOnce(std::io::Error) -> LearnError + '_ {
        move |source| LearnError::Io {
            path: path.display().to_string(),
            source,
        }
    }
}
