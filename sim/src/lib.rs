//! # flyloop-sim
//!
//! The physics of flyloop: a fruit fly's body and two wings in air. Fly presets
//! ([`fly`]), wing kinematics and control modes ([`kinematics`], [`legendre`]), quasi-steady
//! blade-element aerodynamics ([`aero`]), the coupled body-and-wings equations of motion
//! ([`model`]), free flight ([`FlightSim`]), tethered averages ([`tethered_average`]) and the
//! hover trim ([`trim_hover`]).
//!
//! ## Conventions (the one place they are written down)
//! - SI units everywhere inside (kg, m, s, rad, N, N m); preset and kinematics files give
//!   angles in degrees, as the published tables do. Names carry units (`_rad`, `_m_s`, `_nm`).
//! - World frame: z up, gravity along -z. Body frame: origin at the body's centre of mass,
//!   x forward along the long body axis (towards the head), y to the fly's left, z up
//!   (dorsal). Attitude is a unit quaternion `[w, x, y, z]` rotating body-frame vectors into the
//!   world frame; the body's angular velocity is in body-frame components.
//! - Euler angles: the attitude is `Rz(yaw) Ry(-pitch) Rx(roll)`. Body pitch is the long body
//!   axis above the horizontal, nose up positive (a rotation about -y); roll is positive right
//!   wing down (about +x); yaw is positive nose left (about +z).
//! - Stroke plane: fixed in the body, its forward direction is the long axis turned nose-down
//!   by the preset's `stroke_plane_to_body_axis_deg` (45 deg for the default fly), so at a body
//!   pitch of 45 deg the stroke plane is horizontal. `stroke_plane_to_horizontal_deg` = body
//!   pitch - that angle.
//! - Wing angles (per wing, relative to the body; the left wing is the mirror image of the
//!   right through the body's x-z plane): stroke `phi` in the stroke plane measured from the
//!   body's rear (90 deg: the wing sticks out sideways; increasing `phi` moves the wing forward,
//!   the downstroke); deviation `theta` out of the stroke plane, towards its normal positive;
//!   wing pitch `psi`, the chord's angle from the forward stroke direction towards the
//!   stroke-plane normal, about the span (90 deg: chord perpendicular to the stroke plane;
//!   below 90 deg the leading edge leads on the downstroke, above 90 on the upstroke). The
//!   wing frame is x along the span (root to tip), y towards the leading edge, z = x cross y.
//! - Time: `t = j * dt` for global step `j` (never accumulated). Time zero and every whole
//!   wingbeat is the dorsal stroke reversal (stroke at its rearmost); the ventral reversal is
//!   at half a wingbeat. The review's eqs 11-13 have time zero at mid-downstroke, so they are
//!   evaluated at `t - T/4` and a file's phases mean what they mean in the review. With these
//!   angles the advanced wing rotation of Chang and Wang 2014 has pitch phase -72.4 deg.
//! - Torques are about the body's centre of mass; "pitch torque" is nose-up positive
//!   (`-T_y` in the body frame).
//!
//! ## Example
//! ```no_run
//! use sim::{FlightSetup, FlightSim};
//! let mut fly = FlightSim::new(&FlightSetup { initial_pitch_offset_deg: 1.0, ..Default::default() }).unwrap();
//! fly.run_wingbeats(10);
//! println!("pitch, roll, yaw = {:?} deg", fly.euler_deg());
//! ```
//!
//! ## Reproducibility
//! No fast-math and no `mul_add`: the same setup gives the same bits every run of one build.
//! The element loop also has an AVX2 build, chosen at run time, that performs the same IEEE
//! operations in the same order and gives the same bits as the baseline (tested). Library
//! trigonometry is used only outside the element loop (kinematics tables, set-up), so a
//! different math library could change the last bits between machines.

pub mod aero;
pub mod analysis;
pub mod basis;
pub mod bench;
pub mod config;
pub mod error;
pub mod flight;
pub mod fly;
pub mod kinematics;
pub mod legendre;
pub mod memo;
pub mod model;
pub mod orbit;
pub mod pitch;
pub mod process;
pub mod record;
pub mod tethered;
pub mod trim;

pub use aero::{AeroOptions, CoefficientSet};
pub use error::SimError;
pub use flight::{
    euler_rad, BodyState, FlightSetup, FlightSim, GustPulse, Gusts, HoverStart, HoverStartUsed,
    TorquePulse,
};
pub use fly::{Fly, FlySpec};
pub use kinematics::{Kinematics, KinematicsFile, ModeSet, ModeShape};
pub use tethered::{tethered_average, TetheredOptions, TetheredResult, TetheredSample};
pub use trim::{
    hover_pitch_for, trim_hover, trim_kinematics, trim_kinematics_fresh, TrimOptions, TrimResult,
};
