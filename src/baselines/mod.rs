//! The paper's baselines: an EKF with a kinematic bicycle model and behaviour cloning. (The
//! random policy is [`crate::mdp::Policy::uniform`]; deep IRL without kinematics is max-ent IRL
//! with the environment-only network; see [`crate::method::MethodKind`].)

pub mod bc;
pub mod ekf;
