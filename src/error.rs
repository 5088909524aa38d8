//! The crate's typed error.
//!
//! Every variant names what went wrong and where: the op and the shapes, the file and the
//! variable, the JSON path, the index in a path. Library code returns [`Error`]; only the
//! binary wraps it in `anyhow` for printing.

use std::path::PathBuf;

/// Result alias used throughout the library.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Everything that can go wrong in kinirl.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// An op received tensors whose shapes do not fit together.
    #[error("shape error in {op}: {detail} (shapes {shapes:?})")]
    Shape {
        /// The op or function that checked the shapes.
        op: &'static str,
        /// The offending shapes, in argument order.
        shapes: Vec<Vec<usize>>,
        /// What was expected.
        detail: String,
    },
    /// Reading or writing a file failed at the operating-system level.
    #[error("{}: {cause}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error: part of the message, not a `source`, so that a printed chain
        /// (`{:#}`) does not repeat it.
        cause: std::io::Error,
    },
    /// A file exists but its contents are not what they should be.
    #[error("{}: {what}: {detail}", path.display())]
    Format {
        /// The file.
        path: PathBuf,
        /// The variable, field, tensor or byte offset concerned.
        what: String,
        /// What is wrong with it.
        detail: String,
    },
    /// A value is out of its domain (a NaN feature, a non-4-connected path, a bad parameter).
    #[error("invalid {what}: {detail}")]
    Invalid {
        /// The thing that is invalid, with its index where one exists.
        what: String,
        /// Why.
        detail: String,
    },
    /// An experiment or configuration file could not be accepted.
    #[error("{}: at `{json_path}`: {detail}", path.display())]
    Config {
        /// The configuration file.
        path: PathBuf,
        /// Dotted JSON path of the offending key.
        json_path: String,
        /// What is wrong.
        detail: String,
    },
}

impl Error {
    /// Shorthand for [`Error::Shape`].
    pub fn shape(op: &'static str, shapes: &[&[usize]], detail: impl Into<String>) -> Self {
        Error::Shape { op, shapes: shapes.iter().map(|s| s.to_vec()).collect(), detail: detail.into() }
    }

    /// Shorthand for [`Error::Io`].
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io { path: path.into(), cause: source }
    }

    /// Shorthand for [`Error::Format`].
    pub fn format(path: impl Into<PathBuf>, what: impl Into<String>, detail: impl Into<String>) -> Self {
        Error::Format { path: path.into(), what: what.into(), detail: detail.into() }
    }

    /// Shorthand for [`Error::Invalid`].
    pub fn invalid(what: impl Into<String>, detail: impl Into<String>) -> Self {
        Error::Invalid { what: what.into(), detail: detail.into() }
    }
}
