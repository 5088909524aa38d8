//! Data: the authors' MAT format, samples, the feature pipeline, the synthetic benchmark.

pub mod augment;
pub mod balance;
pub mod compare;
pub mod dataset;
pub mod features;
pub mod mat;
pub mod real;
pub mod sample;
pub mod synthetic;
