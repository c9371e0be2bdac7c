//! # control — calibrated contact and the controllers
//!
//! Will hold the contact channel (G_h, fingertip force, descriptors), the
//! compliant one-sided controller, steady grasp, handover, the task state
//! machine, policy inference and the trainers. Empty until its issue lands.
//!
//! Feature flags: none yet.
