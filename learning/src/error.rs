#[derive(Debug, thiserror::Error)]
pub enum LearnError {
    #[error(transparent)]
    Nn(#[from] openvln_nn::NnError),
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
    #[error(transparent)]
    Sim(#[from] openvln_simulator::env::SimError),
    #[error(transparent)]
    Encoder(#[from] openvln_text_encoder::EncoderError),
    #[error("{path}: {source}")]
    Io { path: String, source: std::io::Error },
    #[error("invalid training config ({origin}): {message}")]
    Config { origin: String, message: String },
    #[error("{0}")]
    Data(String),
}

impl LearnError {
    pub(crate) fn io(path: &std::path::Path) -> impl FnOnce(std::io::Error) -> LearnError + '_ {
        move |source| LearnError::Io { path: path.display().to_string(), source }
    }
}
