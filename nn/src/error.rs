#[derive(Debug, thiserror::Error)]
pub enum NnError {
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
    #[error("{path}: {source}")]
    Io { path: String, source: std::io::Error },
    #[error("{path}: invalid checkpoint sidecar: {message}")]
    Sidecar { path: String, message: String },
    #[error("checkpoint {path} holds a {found} model, expected {expected}")]
    WrongKind { path: String, found: String, expected: String },
    #[error("invalid input: {0}")]
    Input(String),
}

impl NnError {
    pub(crate) fn io(path: &std::path::Path) -> impl FnOnce(std::io::Error) -> NnError + '_ {
        move |source| NnError::Io { path: path.display().to_string(), source }
    }
}
