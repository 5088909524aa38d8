//! Data: the authors' MAT format, samples, the dataset schema, the feature pipeline, the
//! synthetic benchmark.

pub mod augment;
pub mod balance;
pub mod compare;
pub mod dataset;
pub mod features;
pub mod mat;
pub mod moments;
pub mod real;
pub mod sample;
pub mod schema;
pub mod synthetic;
