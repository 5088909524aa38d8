//! # kinirl
//!
//! Maximum-entropy deep inverse reinforcement learning with kinematics, after Zhang, Wang,
//! Bonatti, Maturana and Scherer, *Integrating kinematics and environment context into deep
//! inverse reinforcement learning for predicting off-road vehicle trajectories* (CoRL 2018).

pub mod alloc;
pub mod autograd;
pub mod baselines;
pub mod calibration;
pub mod config;
pub mod error;
pub mod evaluate;
pub mod experiment;
pub mod figures;
pub mod fingerprint;
pub mod gemm;
pub mod inspect;
pub mod io;
pub mod irl;
pub mod mdp;
pub mod method;
pub mod metrics;
pub mod plot;
pub mod rng;
pub mod simd;
pub mod tensor;
pub mod trace;
pub mod train;
pub mod transfer;
pub mod viewer;
pub mod viz;

pub use error::{Error, Result};
pub use tensor::{Float, Tensor};
pub mod data;
pub mod nn;
pub mod predict;
pub mod progress;
pub mod realism;
pub mod recovery;
pub mod recycle;
